#version 330
// Sample the gray frame (frame_sample.glsl) at the interpolated frame position;
// the second channel says whether that position is on the image.

#define CHANNELS 1
#include "frame_sample.glsl"

noperspective in vec2 v_src;
layout(location = 0) out vec2 out_sample;

void main() {
    out_sample = vec2(frame_sample(v_src).r, on_frame(v_src) ? 1.0 : 0.0);
}
