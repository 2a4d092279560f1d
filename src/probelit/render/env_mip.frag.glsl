#version 330
// One mip level of the source cube from the level above (all six faces in one layered draw):
// the bilinear look-up at this texel's centre, on level u_lod - 1, is the box average of the
// 2 x 2 texels it covers (what glGenerateMipmap computes), in one draw instead of one per face.
#include "env_common.glsl"
uniform samplerCube u_source;
uniform float u_size;   // this level's face size, px
uniform float u_lod;    // this level
flat in int g_face;
out vec4 frag;

void main() {
    vec2 st = gl_FragCoord.xy / u_size * 2.0 - 1.0;
    frag = vec4(textureLod(u_source, cube_face_dir(g_face, st), u_lod - 1.0).rgb, 1.0);
}
