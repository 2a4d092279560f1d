#version 330
// Post-process anti-aliasing of the object layer (FXAA, Lottes 2009, "console" variant), the
// cheapest of the renderer's aa modes (Renderer's aa = 'fxaa'). It works on the
// premultiplied RGBA, with a luma dominated by coverage, so the silhouette gets a fractional
// alpha as MSAA would give it, and colour and alpha are filtered together (premultiplied).
in vec2 v_uv;
uniform sampler2D u_image;
out vec4 frag;

float luma(vec4 c) {
    float l = dot(c.rgb, vec3(0.2126, 0.7152, 0.0722));
    return 0.75 * c.a + 0.25 * l / (1.0 + l);
}

void main() {
    ivec2 size = textureSize(u_image, 0);
    vec2 rcp = 1.0 / vec2(size);
    vec2 uv = gl_FragCoord.xy * rcp;
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 hi = size - 1;
    // Edge detection with unfiltered fetches of the diagonal neighbours (cheaper than the
    // original's bilinear half-pixel taps on a software rasteriser).
    vec4 cM = texelFetch(u_image, p, 0);
    float lNW = luma(texelFetch(u_image, clamp(p + ivec2(-1, -1), ivec2(0), hi), 0));
    float lNE = luma(texelFetch(u_image, clamp(p + ivec2(1, -1), ivec2(0), hi), 0));
    float lSW = luma(texelFetch(u_image, clamp(p + ivec2(-1, 1), ivec2(0), hi), 0));
    float lSE = luma(texelFetch(u_image, clamp(p + ivec2(1, 1), ivec2(0), hi), 0));
    float lM = luma(cM);
    float lmin = min(lM, min(min(lNW, lNE), min(lSW, lSE)));
    float lmax = max(lM, max(max(lNW, lNE), max(lSW, lSE)));
    if (lmax - lmin < max(0.05, 0.125 * lmax)) { frag = cM; return; }
    vec2 dir = vec2(-((lNW + lNE) - (lSW + lSE)), (lNW + lSW) - (lNE + lSE));
    float reduce = max((lNW + lNE + lSW + lSE) * (0.25 * 0.125), 1.0 / 128.0);
    float rcp_min = 1.0 / (min(abs(dir.x), abs(dir.y)) + reduce);
    dir = clamp(dir * rcp_min, vec2(-8.0), vec2(8.0)) * rcp;
    vec4 a = 0.5 * (texture(u_image, uv + dir * (1.0 / 3.0 - 0.5)) + texture(u_image, uv + dir * (2.0 / 3.0 - 0.5)));
    vec4 b = a * 0.5 + 0.25 * (texture(u_image, uv - dir * 0.5) + texture(u_image, uv + dir * 0.5));
    float lB = luma(b);
    frag = (lB < lmin || lB > lmax) ? a : b;
}
