#version 330
// Sample the frame (R32F, clamp to edge, bilinear) at the interpolated frame
// position; the second channel says whether that position is on the image.

uniform sampler2D frame;
uniform vec2 frame_size;   // (W, H) pixels

noperspective in vec2 v_src;
layout(location = 0) out vec2 out_sample;

void main() {
    vec2 uv = (v_src + 0.5) / frame_size;
    bool on_image = all(greaterThanEqual(v_src, vec2(-0.5))) && all(lessThanEqual(v_src, frame_size - 0.5));
    out_sample = vec2(texture(frame, uv).r, on_image ? 1.0 : 0.0);
}
