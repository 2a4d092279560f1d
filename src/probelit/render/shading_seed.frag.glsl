#version 330
// The original system's model, per pixel:
//   ambient + Kd * diffuse map * Dm + Ks * Sl * max(N.H, 0)^n + Kr * reflection
// ambient   = Kd * E_ambient(N) / pi * AO   (the diffuse map: irradiance of the ambient SH)
// Dm        = sum over main lights of their shadowed irradiance max(N.L, 0) / pi
// Sl        = the lights' shadowed irradiance, Blinn-Phong lobe normalised by (n + 8) / (8 pi)
// reflection = the mirror (mip 0) of the cube map along R.
#include "shading_common.glsl"

// Light i's diffuse + Blinn-Phong terms, unshadowed (0 behind the surface, without a branch).
vec3 seed_light(int i, vec3 N, vec3 V, vec3 kd, float n) {
    vec3 L = u_light_dir[i];
    float n_dot_l = max(dot(N, L), 0.0);
    vec3 H = normalize(L + V);
    vec3 Sl = u_light_color[i];
    return kd * Sl * (n_dot_l / PI) + u_ks * Sl * pow(max(dot(N, H), 0.0), n) * ((n + 8.0) / (8.0 * PI)) * n_dot_l;
}

void main() {
    Surface sf = surface();
    vec3 N = sf.N, V = sf.V;
    vec3 kd = u_kd * sf.base / max(u_base_color.rgb, vec3(1e-4)); // texture and vertex colour modulate Kd
    if (u_base_color.r <= 1e-4 && u_base_color.g <= 1e-4 && u_base_color.b <= 1e-4) kd = u_kd;
    vec3 E = max(sh_irradiance(N), vec3(0.0));
    vec3 color = kd * E * (sf.ao / PI);
    float n = max(u_ns, 1.0);
    mat2 rm = shadow_rotation();
    for (int i = 0; i < PCSS_LIGHTS; ++i)
        color += seed_light(i, N, V, kd, n) * shadow_factor(i, v_pos, N, rm);
    for (int i = PCSS_LIGHTS; i < SHADOWED_LIGHTS; ++i)
        color += seed_light(i, N, V, kd, n) * shadow_factor_pcf(i, v_pos, N, rm);
    for (int i = SHADOWED_LIGHTS; i < N_LIGHTS; ++i)
        color += seed_light(i, N, V, kd, n);
    vec3 R = reflect(-V, N);
    color += u_kr * textureLod(u_specular, R, 0.0).rgb;
    frag = vec4(color, 1.0);
}
