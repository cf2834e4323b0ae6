#version 430
// j(p) at sample positions the CPU already computed from p (one small
// product, glaam.candide.projector): each invocation reads four positions
// and samples the frame there (frame_sample.glsl).  The positions arrive in a uniform block, not
// a storage buffer: on Mesa llvmpipe a uniform read is a plain load where a
// storage read is a bounds-checked gather, which made the vertex-gathering
// kernel (warp.comp) three times slower per iteration.  Four samples an
// invocation: on llvmpipe the dispatch and round trip cost more than the
// gray sampling itself (benchmarks/iteration_floor.py, its DISPATCH_ONLY
// table), and a quarter of the invocations made gray sample_at 14% faster
// and RGB 7% (both kernels timed alternately in one process; the same
// samples, bit for bit).  N_VEC4 (ceil(N / 4)), GROUP
// (local_size_x) and CHANNELS (1 or 3) are defined by the loader;
// DISPATCH_ONLY (benchmarks/iteration_floor.py) leaves the sampling out, to
// time what the rest of the kernel and its round trip cost.

layout(local_size_x = GROUP) in;

layout(std140, binding = 0) uniform Positions {
    vec4 xs[N_VEC4];  // frame x of sample 4 i + c in xs[i][c]
    vec4 ys[N_VEC4];  // ... and y
};
// The texture vector as the residual reads it, then the validity as bytes, so that the read-back
// needs no reordering on the CPU (a strided copy of RGB samples out of vec4s took 13 us there):
// sample 4 q + c's channels at values[CHANNELS * (4 q + c) ...], its validity in byte c of valid[q]
layout(std430, binding = 3) writeonly buffer Samples {
    float values[CHANNELS * 4 * N_VEC4];
    uint valid[N_VEC4];
};

#include "frame_sample.glsl"

void main() {
    int q = int(gl_GlobalInvocationID.x);
    if (q >= N_VEC4) return;
    vec4 x = xs[q], y = ys[q];
    uint on = 0u;
    for (int c = 0; c < 4; ++c) {
        on |= uint(on_frame(vec2(x[c], y[c]))) << (8u * uint(c));
#ifdef DISPATCH_ONLY
        vec3 texel = vec3(float(textureSize(frame, 0).x == 0));  // 0; the size query keeps the sampler
#else
        vec3 texel = frame_sample(vec2(x[c], y[c]));
#endif
        for (int k = 0; k < CHANNELS; ++k)
            values[CHANNELS * (4 * q + c) + k] = texel[k];
    }
    valid[q] = on;
}
