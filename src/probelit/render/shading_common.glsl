// Inputs and helpers shared by shading_pbr.frag.glsl and shading_seed.frag.glsl.
#include "env_common.glsl"
#define MAX_LIGHTS 4
// Compile-time counts (the renderer compiles one program per combination): a fixed loop
// bound keeps llvmpipe's SIMD lanes free of per-pixel loop control.
#ifndef N_LIGHTS
#define N_LIGHTS 0
#endif
#ifndef SHADOWS
#define SHADOWS 0
#endif
#ifndef SHADOWED_LIGHTS
#define SHADOWED_LIGHTS N_LIGHTS   // the first (strongest) lights that have a shadow map
#endif
#ifndef PCF_TAPS
#define PCF_TAPS 8
#endif
#ifndef BLOCKER_TAPS
#define BLOCKER_TAPS 4
#endif
#ifndef PCSS_LIGHTS
#define PCSS_LIGHTS SHADOWED_LIGHTS  // of the shadowed lights, the first get PCSS, the rest PCF
#endif
#ifndef SECONDARY_TAPS
#define SECONDARY_TAPS 4
#endif
in vec3 v_pos;
in vec3 v_normal;
in vec2 v_uv;
in float v_ao;
in vec4 v_color;
out vec4 frag;

uniform vec3 u_eye;                  // camera centre in M
uniform vec3 u_sh_irr[9];            // irradiance SH of the ambient light (band factors applied)
uniform samplerCube u_specular;      // prefiltered cube, sampled with directions in M
uniform float u_specular_max_lod;
uniform sampler2D u_dfg;

uniform vec3 u_light_dir[MAX_LIGHTS];    // unit, in M, towards the light
uniform vec3 u_light_color[MAX_LIGHTS];  // irradiance on a facing surface
uniform float u_light_ext[MAX_LIGHTS];   // angular radius, radians
uniform float u_light_t2[MAX_LIGHTS];    // tan^2(ext / 2): highlight widening
uniform float u_light_tan_ext[MAX_LIGHTS];  // tan(ext): penumbra per metre of occluder distance
uniform float u_light_search[MAX_LIGHTS];   // blocker-search radius, atlas texels
uniform mat4 u_light_vp[MAX_LIGHTS];     // M -> the light's shadow-map clip space
uniform vec4 u_light_tile[MAX_LIGHTS];   // atlas tile: xy offset, zw scale (uv)
uniform float u_light_depth_range[MAX_LIGHTS];  // metres spanned by depth 0..1
uniform float u_light_texel_m[MAX_LIGHTS];      // metres per shadow-map texel
uniform sampler2DShadow u_shadow;    // atlas, hardware compare (bilinear PCF)
uniform sampler2D u_shadow_depth;    // the same atlas, raw depth (blocker search)

uniform vec4 u_base_color;
uniform int u_has_base_tex;
uniform sampler2D u_base_tex;
uniform float u_metallic;
uniform float u_roughness;
uniform float u_specular_level;      // scales the dielectric F0 (0.04); 0 = purely diffuse
uniform int u_has_mr_tex;
uniform sampler2D u_mr_tex;
uniform vec3 u_kd;
uniform vec3 u_ks;
uniform float u_ns;
uniform float u_kr;

vec3 srgb_decode(vec3 c) {
    return mix(c / 12.92, pow((c + 0.055) / 1.055, vec3(2.4)), step(0.04045, c));
}

vec3 sh_irradiance(vec3 n) {
    return u_sh_irr[0] * 0.282095
         + u_sh_irr[1] * (0.488603 * n.y) + u_sh_irr[2] * (0.488603 * n.z) + u_sh_irr[3] * (0.488603 * n.x)
         + u_sh_irr[4] * (1.092548 * n.x * n.y) + u_sh_irr[5] * (1.092548 * n.y * n.z)
         + u_sh_irr[6] * (0.315392 * (3.0 * n.z * n.z - 1.0)) + u_sh_irr[7] * (1.092548 * n.x * n.z)
         + u_sh_irr[8] * (0.546274 * (n.x * n.x - n.y * n.y));
}

// Golden-angle discs (x, y, radius), constants from the renderer (BLOCKER_DISC, PCF_DISC):
// with the taps' trigonometry folded away, the per-pixel cost is the look-ups themselves.
#if SHADOWS
const vec3 BLOCKER_TAP[BLOCKER_TAPS] = BLOCKER_DISC;
const vec3 PCF_TAP[PCF_TAPS] = PCF_DISC;
const vec3 SECONDARY_TAP[SECONDARY_TAPS] = SECONDARY_DISC;
#endif

// The per-pixel rotation of the shadow discs (shared by all lights), so that few taps blur
// instead of banding: interleaved gradient noise (Jimenez 2014), whose residual noise is fine.
mat2 shadow_rotation() {
    float rot = fract(52.9829189 * fract(dot(gl_FragCoord.xy, vec2(0.06711056, 0.00583715)))) * 6.2831853;
    vec2 cs = vec2(cos(rot), sin(rot));
    return mat2(cs.x, cs.y, -cs.y, cs.x);
}

// Where light i's shadow map is read for the point P (normal N): the atlas uv, the depth and
// the receiver-slope bias per texel of kernel radius.
struct ShadowLookup {
    vec2 uv0;
    vec2 texel_uv;
    float z;
    float slope;
};

ShadowLookup shadow_lookup(int i, vec3 P, vec3 N) {
    ShadowLookup q;
    vec3 L = u_light_dir[i];
    float texel = u_light_texel_m[i];
    // Normal offset: move the look-up point off the surface by ~1.5 texels.
    vec3 Po = P + N * (1.5 * texel) + L * (0.5 * texel);
    vec3 s = (u_light_vp[i] * vec4(Po, 1.0)).xyz * 0.5 + 0.5;  // orthographic: w = 1
    vec4 tile = u_light_tile[i];
    q.uv0 = tile.xy + clamp(s.xy, vec2(0.0), vec2(1.0)) * tile.zw;
    q.texel_uv = 1.0 / vec2(textureSize(u_shadow_depth, 0));  // one atlas texel
    q.z = s.z;
    // Receiver slope bias: a tap r metres off the look-up point sees the receiver's own surface
    // r tan(theta) nearer the light (theta between N and L); without it wide kernels shadow a
    // curved lit surface by itself, in a per-pixel speckle.
    float ndl = clamp(dot(N, L), 0.05, 1.0);
    q.slope = min(sqrt(1.0 - ndl * ndl) / ndl, 8.0) * texel / u_light_depth_range[i];  // depth per texel
    return q;
}

// PCF: the mean of TAPS hardware-compared bilinear taps on a disc of radius penumbra_texels.
#define SHADOW_PCF(q, penumbra_texels, TAPS, DISC, rm, lit)                                      \
    for (int k = 0; k < TAPS; ++k) {                                                             \
        vec2 o = rm * DISC[k].xy * (penumbra_texels * q.texel_uv);                               \
        lit += texture(u_shadow, vec3(q.uv0 + o, q.z - q.slope * penumbra_texels * DISC[k].z));  \
    }                                                                                            \
    lit *= 1.0 / float(TAPS)

// Soft shadow of light i at P (normal N): 1 = lit. PCSS: a blocker search, then a PCF kernel
// (hardware-compared bilinear taps) as wide as the penumbra that a light of angular radius
// ext casts from the blockers' mean distance. rm: shadow_rotation().
float shadow_factor(int i, vec3 P, vec3 N, mat2 rm) {
#if SHADOWS
    ShadowLookup q = shadow_lookup(i, P, N);
    float blocker = 0.0;
    float nb = 0.0;
    float search = u_light_search[i];
    for (int k = 0; k < BLOCKER_TAPS; ++k) {
        vec2 o = rm * BLOCKER_TAP[k].xy * (search * q.texel_uv);
        float d = texture(u_shadow_depth, q.uv0 + o).r;
        float hit = step(d, q.z - 1e-4 - q.slope * search * BLOCKER_TAP[k].z);
        blocker += d * hit;
        nb += hit;
    }
    // No blocker found: the narrowest kernel, which then finds none either. (No early return:
    // llvmpipe pays more for a divergent return than for the taps it would skip.)
    blocker = nb > 0.0 ? blocker / nb : q.z;
    float penumbra_texels = clamp((q.z - blocker) * u_light_depth_range[i] * u_light_tan_ext[i] / u_light_texel_m[i],
                                  1.0, 40.0);
    float lit = 0.0;
    SHADOW_PCF(q, penumbra_texels, PCF_TAPS, PCF_TAP, rm, lit);
    return lit;
#else
    return 1.0;
#endif
}

// The cheaper soft shadow of a weaker light (index >= PCSS_LIGHTS): PCF with SECONDARY_TAPS
// taps and the penumbra of an occluder half the blocker-search distance away (no search).
float shadow_factor_pcf(int i, vec3 P, vec3 N, mat2 rm) {
#if SHADOWS
    ShadowLookup q = shadow_lookup(i, P, N);
    float penumbra_texels = clamp(0.5 * u_light_search[i], 1.0, 40.0);
    float lit = 0.0;
    SHADOW_PCF(q, penumbra_texels, SECONDARY_TAPS, SECONDARY_TAP, rm, lit);
    return lit;
#else
    return 1.0;
#endif
}

struct Surface {
    vec3 N;
    vec3 V;
    vec3 base;
    float metallic;
    float roughness;
    float ao;
};

Surface surface() {
    Surface sf;
    sf.V = normalize(u_eye - v_pos);
    vec3 N = normalize(v_normal);
    sf.N = dot(N, sf.V) < 0.0 ? -N : N;  // two-sided, independent of the winding
    vec3 base = u_base_color.rgb * v_color.rgb;
    if (u_has_base_tex != 0) base *= srgb_decode(texture(u_base_tex, v_uv).rgb);
    sf.base = base;
    float m = u_metallic, r = u_roughness;
    if (u_has_mr_tex != 0) {
        vec3 mr = texture(u_mr_tex, v_uv).rgb;
        r *= mr.g;
        m *= mr.b;
    }
    sf.metallic = clamp(m, 0.0, 1.0);
    sf.roughness = clamp(r, 0.02, 1.0);
    sf.ao = v_ao;
    return sf;
}
