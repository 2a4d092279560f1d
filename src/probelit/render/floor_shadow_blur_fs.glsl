#version 330
// One direction of a separable Gaussian blur. The weights come precomputed from Python, taps
// paired so that one bilinear fetch between two texels stands for both (half the fetches).
// Outside the texture reads the edge, which is zero: the floor square is padded.

#define MAX_PAIRS 48

uniform sampler2D u_src;
uniform vec2 u_step;                  // (1, 0) horizontal or (0, 1) vertical, texels
uniform float u_w0;                   // centre weight
uniform float u_offset[MAX_PAIRS];    // texel offsets of the pairs, > 0
uniform float u_weight[MAX_PAIRS];    // summed weight of each pair (both sides get it)
uniform int u_pairs;

out vec4 f_color;

void main() {
    vec2 size = vec2(textureSize(u_src, 0));
    vec2 uv = gl_FragCoord.xy / size;
    vec2 du = u_step / size;
    vec4 acc = u_w0 * texture(u_src, uv);
    for (int i = 0; i < u_pairs; ++i)
        acc += u_weight[i] * (texture(u_src, uv + u_offset[i] * du) + texture(u_src, uv - u_offset[i] * du));
    f_color = acc;
}
