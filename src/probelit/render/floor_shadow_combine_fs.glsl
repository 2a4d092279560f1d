#version 330
// ratio = floor irradiance with the object / without it
//       = 1 - (blocked light + blocked ambient) / (E_lights + E_ambient), per channel.
// A ratio within RATIO_SNAP of 1 in every channel is 1: the faint far reach of the ambient
// occlusion changes no 8-bit code by more than a quarter (0.002 * 0.44 * 255), and the
// compositor need not shade the floor there (FloorShadow.active_cells_m).
#define RATIO_SNAP 0.002

uniform sampler2D u_lights;   // blocked main-light irradiance (RGB)
uniform sampler2D u_ambient;  // blocked ambient irradiance (RGB)
uniform vec3 u_total;         // unshadowed floor irradiance (RGB)

out vec4 f_ratio;

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    vec3 blocked = texelFetch(u_lights, px, 0).rgb + texelFetch(u_ambient, px, 0).rgb;
    vec3 ratio = vec3(1.0);
    for (int c = 0; c < 3; ++c)
        if (u_total[c] > 1e-12)
            ratio[c] = clamp(1.0 - blocked[c] / u_total[c], 0.0, 1.0);
    if (all(greaterThan(ratio, vec3(1.0 - RATIO_SNAP)))) ratio = vec3(1.0);
    f_ratio = vec4(ratio, 1.0);
}
