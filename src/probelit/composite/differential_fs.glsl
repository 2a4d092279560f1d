#version 330
// Differential rendering (Debevec 1998) of one frame, per pixel:
//   linear = decode(frame) * shadow_ratio(floor point seen here)
//   out    = encode(gain * object.rgb + (1 - object.a) * linear)      (object premultiplied)
// gain: the frame's exposure relative to the lighting the object was rendered with.
// Variants (#define, 0 or 1), so that llvmpipe, which runs both sides of a branch, does no
// work that a pass cannot need:
//   HAS_LAYER   read the object layer;  HAS_SHADOW  look up the floor shadow ratio;
//   RAYS        floor rays from the undistorted-ray texture (a camera with distortion),
//               else from the pixel through u_pix_to_m (no distortion: a homography);
//   FLOOR_UV    the floor-shadow look-up position comes interpolated from the vertex shader
//               (the shadow's cells drawn on z = 0: exact, perspective-correct);
//   COVERAGE    the layer is the renderer's one-sample shaded pass with its multisampled
//               coverage (aa = 'coverage'): resolved here (coverage_resolve.glsl), which
//               spares the renderer a pass over the object's rectangle;
//   ENCODE_LUT  decode and encode with the camera response u_lut (nearest code by search),
//               else the sRGB curve: the frame is an sRGB texture and the target an sRGB
//               framebuffer, so GL decodes on fetch and encodes on write.
// Either way a pixel with ratio 1 and no object round-trips to its own code exactly.
// Texture rows: row 0 = the top image row (as frames are uploaded), so window pixel
// (x, y) = image (col, row); OpenCV pixel centres are integers: gl_FragCoord - 0.5.

uniform sampler2D u_frame;   // the frame's B, G, R(, 255) bytes (SRGB8_ALPHA8: decoded on fetch; RGBA8)
uniform sampler2D u_rays;    // RG32F undistorted normalised camera coordinates per pixel
uniform sampler2D u_layer;   // RGBA float premultiplied linear object layer at frame size
uniform sampler2D u_ratio;   // RGBA32F floor shadow ratio (RGB), rows along +Y of M
uniform sampler2D u_lut;     // 256 x 1 RGB32F: linear value of each 8-bit code
uniform mat3 u_cam_to_m;     // rotation C -> M (R^T)
uniform mat3 u_pix_to_m;     // R^T K^-1: pixel (u, v, 1) -> ray direction in M
uniform vec3 u_eye;          // camera centre in M, metres
uniform vec4 u_rect;         // floor shadow square x0, y0, x1, y1 in M
uniform float u_layer_gain;  // the object layer times this (the frame's exposure over the rendered lighting's)
#if COVERAGE
uniform sampler2DMS u_coverage;  // R8, COVERAGE_SAMPLES a pixel: 1 where the model covers a sample
#endif
#include "coverage_resolve.glsl"

#if FLOOR_UV
in vec2 v_floor_uv;          // position in the floor shadow square, [0, 1]^2
#endif
out vec4 f_color;

#if ENCODE_LUT
vec3 decode(vec3 code01) {
    ivec3 c = ivec3(code01 * 255.0 + 0.5);
    return vec3(texelFetch(u_lut, ivec2(c.r, 0), 0).r,
                texelFetch(u_lut, ivec2(c.g, 0), 0).g,
                texelFetch(u_lut, ivec2(c.b, 0), 0).b);
}

// Nearest code of channel ch whose linear value is closest to v (LUT increasing).
float lut_encode(float v, int ch) {
    int lo = 0, hi = 255;
    for (int i = 0; i < 8; ++i) {
        int mid = (lo + hi + 1) / 2;
        if (texelFetch(u_lut, ivec2(mid, 0), 0)[ch] <= v) lo = mid; else hi = mid - 1;
    }
    int up = min(lo + 1, 255);
    float a = texelFetch(u_lut, ivec2(lo, 0), 0)[ch], b = texelFetch(u_lut, ivec2(up, 0), 0)[ch];
    return float(abs(v - a) <= abs(b - v) ? lo : up) / 255.0;
}

vec3 encode(vec3 lin) {
    return vec3(lut_encode(lin.r, 0), lut_encode(lin.g, 1), lut_encode(lin.b, 2));
}
#else  // SRGB_TEXTURES: GL decodes on fetch and encodes on write
vec3 decode(vec3 lin) { return lin; }
vec3 encode(vec3 lin) { return lin; }
#endif

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    vec3 bgr = texelFetch(u_frame, px, 0).rgb;

    vec3 ratio = vec3(1.0);
#if HAS_SHADOW && FLOOR_UV
    ratio = texture(u_ratio, v_floor_uv).rgb;
#elif HAS_SHADOW
#if RAYS
    vec3 d = u_cam_to_m * vec3(texelFetch(u_rays, px, 0).rg, 1.0);
#else
    vec3 d = u_pix_to_m * vec3(gl_FragCoord.xy - 0.5, 1.0);
#endif
    // The floor is seen from above, in front of the camera.
    if (u_eye.z > 0.0 && d.z < 0.0) {
        vec2 hit = u_eye.xy + d.xy * (-u_eye.z / d.z);
        vec2 uv = (hit - u_rect.xy) / (u_rect.zw - u_rect.xy);
        if (all(greaterThanEqual(uv, vec2(0.0))) && all(lessThanEqual(uv, vec2(1.0))))
            ratio = texture(u_ratio, uv).rgb;
    }
#endif
#if HAS_LAYER && COVERAGE
    vec4 obj = coverage_resolved(u_layer, u_coverage, px);
#elif HAS_LAYER
    vec4 obj = texelFetch(u_layer, px, 0);
#else
    vec4 obj = vec4(0.0);
#endif

#if ENCODE_LUT
    if (all(equal(ratio, vec3(1.0))) && all(equal(obj, vec4(0.0)))) {  // spare the search
        f_color = vec4(bgr, 1.0);
        return;
    }
#endif
    vec3 lin = decode(bgr.bgr) * ratio;
    vec3 rgb = encode(u_layer_gain * obj.rgb + (1.0 - obj.a) * lin);
    f_color = vec4(rgb.bgr, 1.0);
}
