#version 330
// Resolve for aa = 'coverage': the model's silhouette from its multisampled coverage (SAMPLES
// per pixel, as MSAA's resolve would average them), the colour from the one-sample shaded
// layer. Where the pixel's centre missed the model but some samples hit it, the colour is that
// of the covered neighbours (edge-adjacent first, else diagonal), as MSAA would have shaded the
// same surface there. Premultiplied out.
in vec2 v_uv;
uniform sampler2D u_image;      // premultiplied, alpha 1 where the pixel centre is covered
uniform sampler2DMS u_coverage; // 1 on the samples the model covers
out vec4 frag;

vec4 at(ivec2 p, ivec2 hi) { return texelFetch(u_image, clamp(p, ivec2(0), hi), 0); }

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    ivec2 hi = textureSize(u_image, 0) - 1;
    float c = 0.0;
    for (int i = 0; i < SAMPLES; ++i) c += texelFetch(u_coverage, p, i).r;
    c *= 1.0 / float(SAMPLES);
    vec4 m = texelFetch(u_image, p, 0);
    vec4 side = at(p + ivec2(1, 0), hi) + at(p - ivec2(1, 0), hi) + at(p + ivec2(0, 1), hi) + at(p - ivec2(0, 1), hi);
    vec4 diag = at(p + ivec2(1, 1), hi) + at(p - ivec2(1, 1), hi) + at(p + ivec2(1, -1), hi) + at(p - ivec2(1, -1), hi);
    vec4 near = side.a > 0.0 ? side / side.a : (diag.a > 0.0 ? diag / diag.a : vec4(0.0));
    frag = (m.a > 0.0 ? m / m.a : near) * c;
}
