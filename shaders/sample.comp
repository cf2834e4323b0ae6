#version 430
// j(p) at sample positions the CPU already computed from p (one small
// product, glaam.candide.projector): each invocation reads its position and
// samples the frame.  The positions arrive in a uniform block, not a storage
// buffer: on Mesa llvmpipe a uniform read is a plain load where a storage
// read is a bounds-checked gather, which made the vertex-gathering kernel
// (warp.comp) three times slower per iteration.  N_VEC4 (ceil(N / 4)) and
// CHANNELS (1 or 3) are defined by the loader.

layout(local_size_x = 128) in;

layout(std140, binding = 0) uniform Positions {
    vec4 xs[N_VEC4];  // frame x of sample 4 i + c in xs[i][c]
    vec4 ys[N_VEC4];  // ... and y
};
#if CHANNELS == 1
layout(std430, binding = 3) writeonly buffer Samples { vec2 samples[]; };  // N: (gray, valid)
#else
layout(std430, binding = 3) writeonly buffer Samples { vec4 samples[]; };  // N: (r, g, b, valid)
#endif

uniform sampler2D frame;
uniform vec2 frame_size;   // (W, H) pixels
uniform int n_pixels;

void main() {
    int i = int(gl_GlobalInvocationID.x);
    if (i >= n_pixels) return;
    vec2 s = vec2(xs[i >> 2][i & 3], ys[i >> 2][i & 3]);
    bool on_image = all(greaterThanEqual(s, vec2(-0.5))) && all(lessThanEqual(s, frame_size - 0.5));
    vec4 texel = textureLod(frame, (s + 0.5) / frame_size, 0.0);
#if CHANNELS == 1
    samples[i] = vec2(texel.r, on_image ? 1.0 : 0.0);
#else
    samples[i] = vec4(texel.rgb, on_image ? 1.0 : 0.0);
#endif
}
