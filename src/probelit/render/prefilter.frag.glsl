#version 330
// GGX prefiltered radiance (split sum, N = V = R) for one face and roughness level, with
// filtered importance sampling (Krivanek & Colbert 2008). With N = V every sample's direction
// in the tangent frame, its weight NdotL and its source mip depend only on the roughness, so
// the CPU computes them once (env_gpu.ggx_samples) and each texel only rotates them. They are
// compiled in, one program per level (N_SAMPLES, SAMPLES: a vec4[N_SAMPLES] constructor of
// xyz = L in the tangent frame (z = N), w = source lod), so that the loop unrolls.
#include "env_common.glsl"
uniform samplerCube u_source;
#include "cube_face.glsl"
uniform float u_size;                   // this level's face size, px
const vec4 SAMPLE[N_SAMPLES] = SAMPLES;
out vec4 frag;

void main() {
    FACE_AND_COORD
    vec2 st = fc / u_size * 2.0 - 1.0;
    vec3 N = cube_face_dir(g_face, st);
    vec3 up = abs(N.z) < 0.999 ? vec3(0.0, 0.0, 1.0) : vec3(1.0, 0.0, 0.0);
    vec3 tx = normalize(cross(up, N));
    vec3 ty = cross(N, tx);
    vec3 sum = vec3(0.0);
    float wsum = 0.0;
    for (int i = 0; i < N_SAMPLES; ++i) {
        vec4 s = SAMPLE[i];
        vec3 L = tx * s.x + ty * s.y + N * s.z;
        sum += textureLod(u_source, L, s.w).rgb * s.z;
        wsum += s.z;
    }
    frag = vec4(sum / max(wsum, 1e-6), 1.0);
}
