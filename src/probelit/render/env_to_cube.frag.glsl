#version 330
// Equirect environment (in M) -> one face of the source cube map; the main lights' regions
// are replaced by the ambient SH radiance so their highlight is not counted twice.
#include "env_common.glsl"
uniform sampler2D u_equirect;
#include "cube_face.glsl"
uniform float u_size;
uniform vec4 u_light_cone[4];   // xyz = direction in M, w = cos(extent)
uniform vec3 u_sh_ambient[9];   // radiance SH of the environment without the lights
layout(location = 0) out vec4 frag;
layout(location = 1) out vec4 frag_mirror;  // mip 0 of the specular cube: the same radiance

vec3 sh_radiance(vec3 d) {
    return u_sh_ambient[0] * 0.282095
         + u_sh_ambient[1] * (0.488603 * d.y) + u_sh_ambient[2] * (0.488603 * d.z)
         + u_sh_ambient[3] * (0.488603 * d.x) + u_sh_ambient[4] * (1.092548 * d.x * d.y)
         + u_sh_ambient[5] * (1.092548 * d.y * d.z) + u_sh_ambient[6] * (0.315392 * (3.0 * d.z * d.z - 1.0))
         + u_sh_ambient[7] * (1.092548 * d.x * d.z) + u_sh_ambient[8] * (0.546274 * (d.x * d.x - d.y * d.y));
}

void main() {
    FACE_AND_COORD
    vec2 st = fc / u_size * 2.0 - 1.0;
    vec3 d = cube_face_dir(g_face, st);
    vec3 c = textureLod(u_equirect, equirect_uv(d), 0.0).rgb;
    // Unused cones have w = 2 (never inside): a fixed loop, and the SH once (llvmpipe would
    // evaluate it in every branch).
    bool in_light = false;
    for (int i = 0; i < 4; ++i) in_light = in_light || dot(d, u_light_cone[i].xyz) > u_light_cone[i].w;
    frag = vec4(in_light ? max(sh_radiance(d), vec3(0.0)) : c, 1.0);
    frag_mirror = frag;
}
