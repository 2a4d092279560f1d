#version 330
// Adds the irradiance a covered texel loses; the depth test (one depth per instance, LESS)
// lets each instance add at most once per texel however many triangles overlap there.

in vec3 v_weight;
flat in int v_kind;

layout(location = 0) out vec4 f_lights;
layout(location = 1) out vec4 f_ambient;

void main() {
    vec4 w = vec4(v_weight, 1.0);
    f_lights = (v_kind == 0) ? w : vec4(0.0);
    f_ambient = (v_kind == 0) ? vec4(0.0) : w;
}
