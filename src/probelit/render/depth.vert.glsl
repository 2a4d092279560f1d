#version 330
// Positions in M -> a light's (or an AO direction's) orthographic clip space.
in vec3 in_pos;
uniform mat4 u_mvp;
void main() { gl_Position = u_mvp * vec4(in_pos, 1.0); }
