#version 330
in vec2 v_acc;
out vec4 frag;
void main() { frag = vec4(v_acc, 0.0, 1.0); }
