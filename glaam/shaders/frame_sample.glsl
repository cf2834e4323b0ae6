// The frame's bilinear sample at frame pixel s, as the CPU reference samples
// it (cv2.remap on the float frame; glaam.tracking._jit._corner and
// _bilinear_*): s clamped to [-1, W] x [-1, H] and rounded to the nearest
// 1/32 pixel (ties to even), the four texels of its cell read with clamp to
// edge, interpolated in float32 in the kernel's order, then / 255.  The frame
// is an unsigned integer texture read texel by texel: R8UI gray, R32UI colour
// with each texel's channels packed r | g << 8 | b << 16, so that on GL 4 one
// gather reads a cell's four texels in either mode.  A texture unit's own
// bilinear filter would weigh with 8 bits (Mesa llvmpipe, and GPUs commonly),
// which parts GL's tracks from the CPU's within frames.
// CHANNELS (1 or 3) is defined by the includer.

#if __VERSION__ < 400
#define precise
#endif

#if CHANNELS == 1
#define VALUE float
#define UNPACK(t) float(t)
#else
#define VALUE vec3
#define UNPACK(t) vec3(uvec3(t, t >> 8u, t >> 16u) & 255u)
#endif

uniform usampler2D frame;
// (W, H) pixels, read from the texture: a uniform would be set again at each frame size
#define frame_size vec2(textureSize(frame, 0))

vec3 frame_sample(vec2 s) {
    if (any(isnan(s))) s = vec2(0.0);  // such a sample is marked invalid; read pixel 0
    vec2 at = roundEven(clamp(s, vec2(-1.0), frame_size) * 32.0) / 32.0;
    vec2 cell = floor(at);
    precise vec2 f = at - cell;
#if __VERSION__ >= 400
    // w = (x0, y0), z = (x1, y0), x = (x0, y1), y = (x1, y1); the sampler clamps to the edge
    uvec4 g = textureGather(frame, (cell + 1.0) / frame_size, 0);
    uint ta = g.w, tb = g.z, tc = g.x, td = g.y;
#else
    ivec2 last = ivec2(frame_size) - 1;
    ivec2 lo = clamp(ivec2(cell), ivec2(0), last), hi = clamp(ivec2(cell) + 1, ivec2(0), last);
    uint ta = texelFetch(frame, lo, 0).r, tb = texelFetch(frame, ivec2(hi.x, lo.y), 0).r;
    uint tc = texelFetch(frame, ivec2(lo.x, hi.y), 0).r, td = texelFetch(frame, hi, 0).r;
#endif
    precise VALUE a = UNPACK(ta), b = UNPACK(tb), c = UNPACK(tc), d = UNPACK(td);
    precise VALUE top = a + (b - a) * f.x, bottom = c + (d - c) * f.x;
    precise VALUE v = (top + (bottom - top) * f.y) * (1.0 / 255.0);
#if CHANNELS == 1
    return vec3(v, 0.0, 0.0);
#else
    return v;
#endif
}

// whether frame pixel s lies on the image (within half a pixel of its pixel centres)
bool on_frame(vec2 s) {
    return all(greaterThanEqual(s, vec2(-0.5))) && all(lessThanEqual(s, frame_size - 0.5));
}
