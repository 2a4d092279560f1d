#version 330
// Physically based shading: GGX split-sum image-based light + SH9 diffuse + main lights.
#include "shading_common.glsl"

// Light i's GGX + Lambert reflection, unshadowed (0 for a light behind the surface: no branch,
// llvmpipe runs both sides of one anyway).
vec3 direct_light(int i, vec3 N, vec3 V, float n_dot_v, float alpha, vec3 f0, float spec_scale, vec3 diffuse_albedo) {
    vec3 L = u_light_dir[i];
    float n_dot_l = max(dot(N, L), 0.0);
    vec3 H = normalize(L + V);
    float n_dot_h = max(dot(N, H), 0.0);
    float v_dot_h = max(dot(V, H), 0.0);
    float alpha_l = min(sqrt(alpha * alpha + u_light_t2[i]), 1.0);
    float fc = 1.0 - v_dot_h;
    float fc2 = fc * fc;
    vec3 F = f0 + (1.0 - f0) * (fc2 * fc2 * fc);
    vec3 spec = d_ggx(n_dot_h, alpha_l) * v_smith_ggx(n_dot_v, n_dot_l, alpha_l) * F * spec_scale;
    vec3 diff = diffuse_albedo * (1.0 - F * spec_scale) / PI;
    return (diff + spec) * u_light_color[i] * n_dot_l;
}

void main() {
    Surface sf = surface();
    vec3 N = sf.N, V = sf.V;
    float n_dot_v = max(dot(N, V), 1e-4);
    float alpha = sf.roughness * sf.roughness;
    float spec_scale = mix(u_specular_level, 1.0, sf.metallic);
    vec3 f0 = mix(vec3(0.04 * u_specular_level), sf.base, sf.metallic);
    vec3 diffuse_albedo = sf.base * (1.0 - sf.metallic);
    vec2 dfg = texture(u_dfg, vec2(n_dot_v, sf.roughness)).rg;
    vec3 spec_albedo = (f0 * dfg.x + dfg.y) * spec_scale;

    // Image-based light. Diffuse: irradiance from the ambient SH, occluded by AO.
    vec3 E = max(sh_irradiance(N), vec3(0.0));
    vec3 color = diffuse_albedo * (1.0 - spec_albedo) * E * (sf.ao / PI);
    vec3 R = reflect(-V, N);
    vec3 pre = textureLod(u_specular, R, sf.roughness * u_specular_max_lod).rgb;
    // Specular occlusion from AO (Lagarde & de Rousiers 2014).
    float so = clamp(pow(n_dot_v + sf.ao, exp2(-16.0 * alpha - 1.0)) - 1.0 + sf.ao, 0.0, 1.0);
    color += pre * spec_albedo * so;
    // What AO blocks is not black: it sees the neighbouring surfaces (the floor, the model),
    // taken as albedo 0.4 lit like the floor is (ambient + main lights from above).
    vec3 E_up = max(sh_irradiance(vec3(0.0, 0.0, 1.0)), vec3(0.0));
    for (int i = 0; i < N_LIGHTS; ++i) E_up += u_light_color[i] * max(u_light_dir[i].z, 0.0);
    vec3 bounce = 0.4 * E_up / PI;
    color += (diffuse_albedo * (1.0 - spec_albedo) * (1.0 - sf.ao) + spec_albedo * (1.0 - so)) * bounce;

    // Main lights, the strongest SHADOWED_LIGHTS shadowed; their highlight widened by the
    // light's angular size.
    mat2 rm = shadow_rotation();
    for (int i = 0; i < PCSS_LIGHTS; ++i)
        color += direct_light(i, N, V, n_dot_v, alpha, f0, spec_scale, diffuse_albedo) * shadow_factor(i, v_pos, N, rm);
    for (int i = PCSS_LIGHTS; i < SHADOWED_LIGHTS; ++i)
        color += direct_light(i, N, V, n_dot_v, alpha, f0, spec_scale, diffuse_albedo) * shadow_factor_pcf(i, v_pos, N, rm);
    for (int i = SHADOWED_LIGHTS; i < N_LIGHTS; ++i)
        color += direct_light(i, N, V, n_dot_v, alpha, f0, spec_scale, diffuse_albedo);
    frag = vec4(color, 1.0);  // premultiplied; alpha = coverage after the MSAA resolve
}
