#version 330
// GGX prefiltered radiance (split sum, N = V = R) for one face and roughness level, with
// filtered importance sampling (Krivanek & Colbert 2008): each sample reads the source cube at
// the mip whose texel solid angle matches the sample's share of the lobe.
#include "env_common.glsl"
uniform samplerCube u_source;
uniform int u_face;
uniform float u_size;         // this level's face size, px
uniform float u_source_size;  // source cube's level-0 face size, px
uniform float u_roughness;
uniform int u_samples;
out vec4 frag;

void main() {
    vec2 st = gl_FragCoord.xy / u_size * 2.0 - 1.0;
    vec3 N = cube_face_dir(u_face, st);
    if (u_roughness <= 0.0) {
        frag = vec4(textureLod(u_source, N, 0.0).rgb, 1.0);
        return;
    }
    float alpha = u_roughness * u_roughness;
    float omega_p = 4.0 * PI / (6.0 * u_source_size * u_source_size);
    vec3 sum = vec3(0.0);
    float wsum = 0.0;
    for (int i = 0; i < u_samples; ++i) {
        vec3 H = importance_sample_ggx(hammersley(i, u_samples), alpha, N);
        vec3 L = 2.0 * dot(N, H) * H - N;
        float n_dot_l = dot(N, L);
        if (n_dot_l > 0.0) {
            float n_dot_h = max(dot(N, H), 0.0);
            float pdf = d_ggx(n_dot_h, alpha) * 0.25;  // D NdotH / (4 VdotH) with V = N
            float omega_s = 1.0 / (float(u_samples) * pdf + 1e-6);
            float lod = max(0.5 * log2(omega_s / omega_p) + 1.0, 0.0);
            sum += textureLod(u_source, L, lod).rgb * n_dot_l;
            wsum += n_dot_l;
        }
    }
    frag = vec4(sum / max(wsum, 1e-6), 1.0);
}
