#version 330 core
// Forward render of the textured CANDIDE-3 model (glaam.render.gl).
//
// Convention: in_pos = (u, v, depth) frame pixels from pose_points (origin
// top-left, y down, pixel centres at integers, larger depth = nearer);
// in_tex = (x, y) pixels of the same vertex in the texture photo.
// Image row v is sent to NDC y = 2 (v + 0.5) / H - 1, i.e. the frame is drawn
// upside down in GL's bottom-left-origin framebuffer, so that glReadPixels
// (which returns the bottom row first) hands back image row 0 first: no flip.
// Depth: nearer must be smaller for GL_LESS, so z_ndc = -(depth - mid) / half.

uniform vec2 frame_size;   // (W, H) of the framebuffer
uniform vec2 tex_size;     // (w, h) of the photo
uniform vec2 depth_range;  // (mid, half) of this draw's depths; |z_ndc| < 1

in vec3 in_pos;
in vec2 in_tex;
out vec2 v_uv;

void main() {
    vec2 ndc = 2.0 * (in_pos.xy + 0.5) / frame_size - 1.0;
    float z = -(in_pos.z - depth_range.x) / depth_range.y;
    gl_Position = vec4(ndc, z, 1.0);
    v_uv = (in_tex + 0.5) / tex_size;  // texel centre convention
}
