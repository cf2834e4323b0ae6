#version 330
// As warp_gray.frag for a colour frame: rgb sampled, alpha = on the image.

#define CHANNELS 3
#include "frame_sample.glsl"

noperspective in vec2 v_src;
layout(location = 0) out vec4 out_sample;

void main() {
    out_sample = vec4(frame_sample(v_src), on_frame(v_src) ? 1.0 : 0.0);
}
