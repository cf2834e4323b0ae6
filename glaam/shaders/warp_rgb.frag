#version 330
// As warp_gray.frag for an RGBA32F frame: rgb sampled, alpha = on the image.

uniform sampler2D frame;
uniform vec2 frame_size;   // (W, H) pixels

noperspective in vec2 v_src;
layout(location = 0) out vec4 out_sample;

void main() {
    vec2 uv = (v_src + 0.5) / frame_size;
    bool on_image = all(greaterThanEqual(v_src, vec2(-0.5))) && all(lessThanEqual(v_src, frame_size - 0.5));
    out_sample = vec4(texture(frame, uv).rgb, on_image ? 1.0 : 0.0);
}
