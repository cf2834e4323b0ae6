#version 330
// The normalised texture j(p) in one draw: each vertex sits at its place in
// the standard shape (tile of the atlas), and carries as texture coordinate
// its projection q(p) in the frame.  Rasterisation then does the piecewise
// affine warp.  Instance k reads its projected vertices from row k of
// `src_vertices`, so a training batch is one instanced draw into an atlas.

in vec2 in_std;      // normalised-frame position (c, r), pixel-centre coordinates
in float in_depth;   // standard-shape depth rank in [-0.9, 0.9], nearer is smaller

uniform sampler2D src_vertices;  // RG32F, width n_vertices, height K: frame pixels
uniform vec2 tile_size;          // (40, 42)
uniform int tiles_per_row;
uniform vec2 atlas_size;         // framebuffer size in pixels

noperspective out vec2 v_src;

void main() {
    int k = gl_InstanceID;
    vec2 tile = vec2(k % tiles_per_row, k / tiles_per_row) * tile_size;
    // window row 0 is read back first, so normalised row r lands in image row r
    vec2 window = tile + in_std + 0.5;
    gl_Position = vec4(2.0 * window / atlas_size - 1.0, in_depth, 1.0);
    v_src = texelFetch(src_vertices, ivec2(gl_VertexID, k), 0).rg;
}
