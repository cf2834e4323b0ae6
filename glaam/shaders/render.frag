#version 330 core
// Bilinear sample of the photo (GL_LINEAR, clamp to edge); alpha 1 marks
// the covered pixels (the mask).  A gray (R8) photo is read from .r.

uniform sampler2D tex;
uniform bool gray;

in vec2 v_uv;
out vec4 colour;

void main() {
    vec4 t = texture(tex, v_uv);
    colour = gray ? vec4(t.rrr, 1.0) : vec4(t.rgb, 1.0);
}
