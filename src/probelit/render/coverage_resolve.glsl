// The resolve of aa = 'coverage' at pixel p (included by coverage_resolve.frag.glsl and by the
// compositor, which resolves while it composites): the model's silhouette from its
// multisampled coverage (COVERAGE_SAMPLES per pixel, averaged as MSAA's resolve averages
// them), the colour from the one-sample shaded layer. Where the pixel's centre missed the
// model but some samples hit it, the colour is that of the covered neighbours (edge-adjacent
// first, else diagonal), as MSAA would have shaded the same surface there. Premultiplied.

vec4 coverage_layer_at(sampler2D image, ivec2 p, ivec2 hi) { return texelFetch(image, clamp(p, ivec2(0), hi), 0); }

vec4 coverage_resolved(sampler2D image, sampler2DMS coverage, ivec2 p) {
    float c = 0.0;
    for (int i = 0; i < COVERAGE_SAMPLES; ++i) c += texelFetch(coverage, p, i).r;
    c *= 1.0 / float(COVERAGE_SAMPLES);
    vec4 m = texelFetch(image, p, 0);  // alpha 1 where the centre is covered, else 0
    vec4 resolved = m * c;
    if (m.a == 0.0 && c > 0.0) {
        ivec2 hi = textureSize(image, 0) - 1;
        vec4 side = coverage_layer_at(image, p + ivec2(1, 0), hi) + coverage_layer_at(image, p - ivec2(1, 0), hi)
                  + coverage_layer_at(image, p + ivec2(0, 1), hi) + coverage_layer_at(image, p - ivec2(0, 1), hi);
        vec4 diag = coverage_layer_at(image, p + ivec2(1, 1), hi) + coverage_layer_at(image, p - ivec2(1, 1), hi)
                  + coverage_layer_at(image, p + ivec2(1, -1), hi) + coverage_layer_at(image, p - ivec2(1, -1), hi);
        resolved = (side.a > 0.0 ? side / side.a : (diag.a > 0.0 ? diag / diag.a : vec4(0.0))) * c;
    }
    return resolved;
}
