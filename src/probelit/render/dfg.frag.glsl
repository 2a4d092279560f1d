#version 330
// Split-sum DFG table (Karis 2013): x = NdotV, y = roughness -> (A, B) with
// specular albedo = F0 A + B, for the height-correlated Smith-GGX visibility.
#include "env_common.glsl"
in vec2 v_uv;
uniform int u_samples;
out vec4 frag;

void main() {
    float n_dot_v = max(v_uv.x, 1e-3);
    float rough = max(v_uv.y, 0.02);
    float alpha = rough * rough;
    vec3 V = vec3(sqrt(1.0 - n_dot_v * n_dot_v), 0.0, n_dot_v);
    vec3 N = vec3(0.0, 0.0, 1.0);
    float a = 0.0, b = 0.0;
    for (int i = 0; i < u_samples; ++i) {
        vec3 H = importance_sample_ggx(hammersley(i, u_samples), alpha, N);
        vec3 L = 2.0 * dot(V, H) * H - V;
        float n_dot_l = max(L.z, 0.0);
        float n_dot_h = max(H.z, 0.0);
        float v_dot_h = max(dot(V, H), 0.0);
        if (n_dot_l > 0.0) {
            // pdf = D NdotH / (4 VdotH); f cos / pdf = 4 Vis NdotL VdotH / NdotH
            float g = 4.0 * v_smith_ggx(n_dot_v, n_dot_l, alpha) * n_dot_l * v_dot_h / max(n_dot_h, 1e-6);
            float fc = pow(1.0 - v_dot_h, 5.0);
            a += (1.0 - fc) * g;
            b += fc * g;
        }
    }
    frag = vec4(a / float(u_samples), b / float(u_samples), 0.0, 1.0);
}
