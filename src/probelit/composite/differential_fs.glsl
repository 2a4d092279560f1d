#version 330
// Differential rendering (Debevec 1998) of one frame, per pixel:
//   linear = decode(frame) * shadow_ratio(floor point seen here)
//   out    = encode(object.rgb + (1 - object.a) * linear)      (object premultiplied)
// Pixels with neither object nor shadow are copied through unchanged (bit-exact).
// Encoding: the sRGB curve, or with ENCODE_LUT defined the nearest code of the camera
// response u_lut (a camera response given by the user).
// Texture rows: row 0 = the top image row (as frames are uploaded), so window pixel
// (x, y) = image (col, row); OpenCV pixel centres are integers: gl_FragCoord - 0.5.

uniform sampler2D u_frame;   // RGB8 holding the frame's B, G, R bytes
uniform sampler2D u_rays;    // RG32F undistorted normalised camera coordinates per pixel
uniform sampler2D u_layer;   // RGBA float premultiplied linear object layer at frame size
uniform sampler2D u_ratio;   // RGBA32F floor shadow ratio (RGB), rows along +Y of M
uniform sampler2D u_lut;     // 256 x 1 RGB32F: linear value of each 8-bit code
uniform bool u_has_layer;
uniform bool u_has_shadow;
uniform mat3 u_cam_to_m;     // rotation C -> M (R^T)
uniform vec3 u_eye;          // camera centre in M, metres
uniform vec4 u_rect;         // floor shadow square x0, y0, x1, y1 in M

out vec4 f_color;

vec3 decode(vec3 code01) {
    ivec3 c = ivec3(code01 * 255.0 + 0.5);
    return vec3(texelFetch(u_lut, ivec2(c.r, 0), 0).r,
                texelFetch(u_lut, ivec2(c.g, 0), 0).g,
                texelFetch(u_lut, ivec2(c.b, 0), 0).b);
}

float srgb_encode(float v) {
    v = clamp(v, 0.0, 1.0);
    return v <= 0.0031308 ? v * 12.92 : 1.055 * pow(v, 1.0 / 2.4) - 0.055;
}

#ifdef ENCODE_LUT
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
#else
vec3 encode(vec3 lin) {
    return floor(vec3(srgb_encode(lin.r), srgb_encode(lin.g), srgb_encode(lin.b)) * 255.0 + 0.5) / 255.0;
}
#endif

void main() {
    ivec2 px = ivec2(gl_FragCoord.xy);
    vec3 bgr = texelFetch(u_frame, px, 0).rgb;

    vec3 ratio = vec3(1.0);
    if (u_has_shadow) {
        vec2 xy = texelFetch(u_rays, px, 0).rg;
        vec3 d = u_cam_to_m * vec3(xy, 1.0);
        // The floor is seen from above, in front of the camera.
        if (u_eye.z > 0.0 && d.z < 0.0) {
            vec2 hit = u_eye.xy + d.xy * (-u_eye.z / d.z);
            vec2 uv = (hit - u_rect.xy) / (u_rect.zw - u_rect.xy);
            if (all(greaterThanEqual(uv, vec2(0.0))) && all(lessThanEqual(uv, vec2(1.0))))
                ratio = texture(u_ratio, uv).rgb;
        }
    }
    vec4 obj = vec4(0.0);
    if (u_has_layer)
        obj = texelFetch(u_layer, px, 0);

    if (all(equal(ratio, vec3(1.0))) && all(equal(obj, vec4(0.0)))) {
        f_color = vec4(bgr, 1.0);
        return;
    }
    vec3 lin = decode(bgr.bgr) * ratio;
    vec3 rgb = encode(obj.rgb + (1.0 - obj.a) * lin);
    f_color = vec4(rgb.bgr, 1.0);
}
