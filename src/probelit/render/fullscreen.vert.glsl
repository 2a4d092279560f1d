#version 330
// One oversized triangle covering the viewport; v_uv in [0, 1] over the viewport.
in vec2 in_pos;
out vec2 v_uv;
void main() {
    v_uv = in_pos * 0.5 + 0.5;
    gl_Position = vec4(in_pos, 0.0, 1.0);
}
