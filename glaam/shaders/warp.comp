#version 430
// j(p) without rasterising per call: the standard shape was rasterised once
// (NormalisedLayout: each normalised pixel's front-most triangle and its
// barycentric weights), so each invocation resolves one pixel of one warp,
// sum_k w_k q_k(p), and samples the frame there.  Same result as warp.vert /
// warp_*.frag; on Mesa llvmpipe it skips ~0.4 us of setup per triangle, and
// writing a buffer (the texture vector itself, in mask order) rather than an
// image halves the cost again.  CHANNELS (1 or 3) is defined by the loader.

layout(local_size_x = 256) in;

layout(std430, binding = 0) readonly buffer PixelVertices { ivec4 pixel_vertices[]; };  // xyz vertices
layout(std430, binding = 1) readonly buffer PixelWeights { vec4 pixel_weights[]; };   // xyz barycentric weights
layout(std430, binding = 2) readonly buffer SrcVertices { vec2 src_vertices[]; };     // K x n_vertices, frame pixels
#if CHANNELS == 1
layout(std430, binding = 3) writeonly buffer Samples { vec2 samples[]; };  // K x N: (gray, valid)
#else
layout(std430, binding = 3) writeonly buffer Samples { vec4 samples[]; };  // K x N: (r, g, b, valid)
#endif

#include "frame_sample.glsl"
uniform int n_pixels;
uniform int n_vertices;
uniform int n_warps;

void main() {
    int gid = int(gl_GlobalInvocationID.x);
    int k = gid / n_pixels;
    int i = gid - k * n_pixels;
    if (k >= n_warps) return;
    ivec4 v = pixel_vertices[i];
    vec3 w = pixel_weights[i].xyz;
    int base = k * n_vertices;
    vec2 s = w.x * src_vertices[base + v.x] + w.y * src_vertices[base + v.y] + w.z * src_vertices[base + v.z];
    float on_image = on_frame(s) ? 1.0 : 0.0;
    vec3 texel = frame_sample(s);
#if CHANNELS == 1
    samples[gid] = vec2(texel.r, on_image);
#else
    samples[gid] = vec4(texel, on_image);
#endif
}
