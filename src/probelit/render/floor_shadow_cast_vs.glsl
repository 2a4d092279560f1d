#version 330
// Planar shadow projection: each instance is one jittered point light (or one ambient
// direction); the model's vertices slide along -d onto the floor z = 0, seen from above by an
// orthographic view framed on u_rect.

in vec3 in_pos;      // per vertex: position in M, metres
in vec3 in_dir;      // per instance: unit direction towards the light, in M (d.z > 0)
in vec3 in_weight;   // per instance: floor irradiance this sample gives (RGB, camera units)
in float in_kind;    // per instance: 0 = main light, 1 = ambient direction
in float in_depth;   // per instance: window depth, decreasing with the instance number
in vec2 in_jitter;   // per instance: sub-texel offset of this cast (floor_shadow.subtexel_jitter)

uniform vec4 u_rect; // x0, y0, x1, y1 of the floor region in M, metres
uniform float u_texel_ndc;  // one texel of the floor texture in NDC

out vec3 v_weight;
flat out int v_kind;

void main() {
    // Points below the floor cast from where they meet it.
    float z = max(in_pos.z, 0.0);
    vec2 p = in_pos.xy - in_dir.xy * (z / in_dir.z);
    vec2 ndc = 2.0 * (p - u_rect.xy) / (u_rect.zw - u_rect.xy) - 1.0;
    // Each sample is cast shifted by its own sub-texel offset: summed, a light's casts are a
    // box-filtered (anti-aliased) edge instead of a texel staircase, which a small light's
    // nearly hard shadow would show with the camera close.
    gl_Position = vec4(ndc + in_jitter * u_texel_ndc, 2.0 * in_depth - 1.0, 1.0);
    v_weight = in_weight;
    v_kind = int(in_kind + 0.5);
}
