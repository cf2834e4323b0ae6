#version 430
// The per-iteration residual (glaam.texture.gl_residual), one work group:
// gather the masked texels of one atlas tile, normalise them (per-channel DC
// removal, unit variance over the valid values), d = n(j) - x with invalid
// values zeroed, then y = A d (A = [U (I - X X^T); X^T], row-major) and the
// error (|d|^2 - |X^T d|^2) / D.  The same steps, in the same order, as
// glaam.texture.residual.CpuResidual.
//
// Out = [dp (P), error, xi = X^T d (K)]: the host reads back the first P + 1.
// With write_residual, r = d - X xi (D,) goes to the Residual buffer too.

#define GROUP 256
#define MAX_D 4096  // floats of d in shared memory (rgb 40x42: 3840)

layout(local_size_x = GROUP) in;

uniform sampler2D j_tex;     // atlas: RG32F (sample, valid) or RGBA32F (r, g, b, valid)
uniform ivec2 origin;        // texel of the tile's normalised pixel (0, 0)
uniform bool write_residual;

layout(std430, binding = 0) readonly buffer Config {
    int channels;            // C: 1 gray, 3 rgb
    int n_pixels;            // N; D = N C
    int n_params;            // P rows of U' first in A
    int n_rows;              // P + K
    ivec2 coords[];          // (c, r) of the masked pixels, row-major order
};
layout(std430, binding = 1) readonly buffer Mean { float x[]; };     // (D,)
layout(std430, binding = 2) readonly buffer Matrix { vec4 A[]; };    // (P + K, D4): rows padded to 4
layout(std430, binding = 3) coherent buffer Out { float y_out[]; };  // (P + 1 + K,)
layout(std430, binding = 4) writeonly buffer Residual { float r_out[]; };  // (D,)

// d as vec4s, so that a row of A meets it four values at a time
shared vec4 d4[MAX_D / 4];
#define D_S(e) d4[(e) >> 2][(e) & 3]
shared vec4 partial[GROUP];
shared vec4 partial16[16];

// Sum of v over the group, returned to every invocation: GROUP -> 16 -> 1
// (two barriers instead of a tree's eight; barriers are dear on llvmpipe).
vec4 group_sum(vec4 v) {
    uint i = gl_LocalInvocationIndex;
    partial[i] = v;
    memoryBarrierShared();
    barrier();
    if (i < 16u) {
        vec4 s = vec4(0.0);
        for (uint k = 0u; k < uint(GROUP / 16); k++) s += partial[i * uint(GROUP / 16) + k];
        partial16[i] = s;
    }
    memoryBarrierShared();
    barrier();
    vec4 s = vec4(0.0);
    for (uint k = 0u; k < 16u; k++) s += partial16[k];
    return s;
}

void main() {
    int lid = int(gl_LocalInvocationIndex);
    int C = channels;
    int D = n_pixels * C;

    // 1. gather this invocation's pixels i = lid + k GROUP; bit k of `mine` = valid
    uint mine = 0u;
    vec4 acc = vec4(0.0);  // (sum per channel, valid count)
    int k = 0;
    for (int i = lid; i < n_pixels; i += GROUP, k++) {
        vec4 t = texelFetch(j_tex, origin + coords[i], 0);
        bool ok = (C == 1 ? t.g : t.a) > 0.5;
        vec3 v = C == 1 ? vec3(t.r, 0.0, 0.0) : t.rgb;
        for (int c = 0; c < C; c++) D_S(i * C + c) = v[c];
        if (ok) {
            mine |= 1u << uint(k);
            acc += vec4(v, 1.0);
        }
    }
    vec4 tot = group_sum(acc);
    float count = max(tot.w, 1.0);
    vec3 mean = tot.xyz / count;

    // 2. variance of the centred valid values, over all channels
    float ss = 0.0;
    k = 0;
    for (int i = lid; i < n_pixels; i += GROUP, k++) {
        bool ok = (mine & (1u << uint(k))) != 0u;
        for (int c = 0; c < C; c++) {
            float v = ok ? D_S(i * C + c) - mean[c] : 0.0;
            D_S(i * C + c) = v;
            ss += v * v;
        }
    }
    float var = group_sum(vec4(ss, 0.0, 0.0, 0.0)).x / (count * float(C));
    float scale = 1.0 / sqrt(var + 1e-6);

    // 3. d = n(j) - x, zero where invalid
    float dd = 0.0;
    k = 0;
    for (int i = lid; i < n_pixels; i += GROUP, k++) {
        bool ok = (mine & (1u << uint(k))) != 0u;
        for (int c = 0; c < C; c++) {
            int e = i * C + c;
            float v = ok ? D_S(e) * scale - x[e] : 0.0;
            D_S(e) = v;
            dd += v * v;
        }
    }
    if (lid < 3 && D + lid < MAX_D) D_S(D + lid) = 0.0;  // A's padding meets zeros
    memoryBarrierShared();
    barrier();

    // 4. y = A d, one invocation per row; |xi|^2 over the last K rows
    int P = n_params;
    float yy = 0.0;
    int D4 = (D + 3) / 4;
    for (int row = lid; row < n_rows; row += GROUP) {
        int base = row * D4;
        float s = 0.0;
        for (int e = 0; e < D4; e++) s += dot(A[base + e], d4[e]);
        if (row < P) {
            y_out[row] = s;
        } else {
            y_out[row + 1] = s;
            yy += s * s;
        }
    }
    memoryBarrierBuffer();  // xi visible to the group after group_sum's barriers
    vec4 sums = group_sum(vec4(dd, yy, 0.0, 0.0));
    if (lid == 0) y_out[P] = max((sums.x - sums.y) / float(D), 0.0);

    // 5. optionally r = d - X xi (X^T is A's last K rows)
    if (write_residual) {
        int K = n_rows - P;
        for (int e = lid; e < D; e += GROUP) {
            float s = D_S(e);
            for (int q = 0; q < K; q++) s -= A[(P + q) * D4 + e / 4][e % 4] * y_out[P + 1 + q];
            r_out[e] = s;
        }
    }
}
