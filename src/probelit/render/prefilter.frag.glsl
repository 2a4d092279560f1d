#version 330
// GGX prefiltered radiance (split sum, N = V = R) for one face and roughness level, with
// filtered importance sampling (Krivanek & Colbert 2008). With N = V every sample's direction
// in the tangent frame, its weight NdotL and its source mip depend only on the roughness, so
// the CPU computes them once (env_gpu.ggx_samples) and each texel only rotates them.
#include "env_common.glsl"
#define MAX_SAMPLES 64
uniform samplerCube u_source;
flat in int g_face;            // the cube face (layer) drawn, from cube_layers.geom.glsl
uniform float u_size;                   // this level's face size, px
uniform int u_samples;                  // 0: copy the source's mip 0 (roughness 0)
uniform vec4 u_sample[MAX_SAMPLES];     // xyz = L in the tangent frame (z = N), w = source lod
out vec4 frag;

void main() {
    vec2 st = gl_FragCoord.xy / u_size * 2.0 - 1.0;
    vec3 N = cube_face_dir(g_face, st);
    if (u_samples == 0) {
        frag = vec4(textureLod(u_source, N, 0.0).rgb, 1.0);
        return;
    }
    vec3 up = abs(N.z) < 0.999 ? vec3(0.0, 0.0, 1.0) : vec3(1.0, 0.0, 0.0);
    vec3 tx = normalize(cross(up, N));
    vec3 ty = cross(N, tx);
    vec3 sum = vec3(0.0);
    float wsum = 0.0;
    for (int i = 0; i < u_samples; ++i) {
        vec4 s = u_sample[i];
        vec3 L = tx * s.x + ty * s.y + N * s.z;
        sum += textureLod(u_source, L, s.w).rgb * s.z;
        wsum += s.z;
    }
    frag = vec4(sum / max(wsum, 1e-6), 1.0);
}
