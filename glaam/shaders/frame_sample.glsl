// The frame's bilinear sample at frame pixel s, as the CPU reference samples
// it (cv2.remap on the float frame; glaam.tracking._jit._corner and
// _bilinear_*): s clamped to [-1, W] x [-1, H] and rounded to the nearest
// 1/32 pixel (ties to even), the four texels of its cell read with clamp to
// edge, interpolated in float32 in the kernel's order, then / 255.  The frame
// is an 8-bit integer texture (R8UI gray, RGBA8UI colour) read texel by texel:
// a texture unit's own bilinear filter weighs with 8 bits (Mesa llvmpipe, and
// GPUs commonly), which parts GL's tracks from the CPU's within frames.
// CHANNELS (1 or 3) is defined by the includer.

#if __VERSION__ < 400
#define precise
#endif

uniform usampler2D frame;
uniform vec2 frame_size;   // (W, H) pixels

vec3 frame_sample(vec2 s) {
    if (any(isnan(s))) s = vec2(0.0);  // such a sample is marked invalid; read pixel 0
    vec2 at = roundEven(clamp(s, vec2(-1.0), frame_size) * 32.0) / 32.0;
    vec2 cell = floor(at);
    precise vec2 f = at - cell;
#if CHANNELS == 1 && __VERSION__ >= 400
    // one gather: w = (x0, y0), z = (x1, y0), x = (x0, y1), y = (x1, y1)
    precise vec4 g = vec4(textureGather(frame, (cell + 1.0) / frame_size, 0));
    precise float top = g.w + (g.z - g.w) * f.x, bottom = g.x + (g.y - g.x) * f.x;
    precise float v = (top + (bottom - top) * f.y) * (1.0 / 255.0);
    return vec3(v, 0.0, 0.0);
#else
    ivec2 last = ivec2(frame_size) - 1;
    ivec2 lo = clamp(ivec2(cell), ivec2(0), last), hi = clamp(ivec2(cell) + 1, ivec2(0), last);
    precise vec3 a = vec3(texelFetch(frame, lo, 0).rgb), b = vec3(texelFetch(frame, ivec2(hi.x, lo.y), 0).rgb);
    precise vec3 c = vec3(texelFetch(frame, ivec2(lo.x, hi.y), 0).rgb), d = vec3(texelFetch(frame, hi, 0).rgb);
    precise vec3 top = a + (b - a) * f.x, bottom = c + (d - c) * f.x;
    precise vec3 v = (top + (bottom - top) * f.y) * (1.0 / 255.0);
    return v;
#endif
}

// whether frame pixel s lies on the image (within half a pixel of its pixel centres)
bool on_frame(vec2 s) {
    return all(greaterThanEqual(s, vec2(-0.5))) && all(lessThanEqual(s, frame_size - 0.5));
}
