#version 330
// Model vertices (already in M, metres) -> camera clip space; attributes in M for shading.
in vec3 in_pos;
in vec3 in_normal;
in vec2 in_uv;
in float in_ao;
in vec4 in_color;
uniform mat4 u_mvp;  // projection * view (M -> clip)
out vec3 v_pos;
out vec3 v_normal;
out vec2 v_uv;
out float v_ao;
out vec4 v_color;
void main() {
    v_pos = in_pos;
    v_normal = in_normal;
    v_uv = in_uv;
    v_ao = in_ao;
    v_color = in_color;
    gl_Position = u_mvp * vec4(in_pos, 1.0);
}
