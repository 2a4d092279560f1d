// Which cube face and texel a fragment of a cube-building pass writes (included by
// env_to_cube.frag.glsl and prefilter.frag.glsl; they declare u_size, the face size in texels).
// Layered (default): the face is the layer from cube_layers.geom.glsl. ATLAS 1: the six faces
// side by side in a 2-D atlas (face f at x in [f S, (f + 1) S)), copied into the cube
// afterwards: wider than one 64 x 64 tile, so llvmpipe's threads share the work.
// FACE_AND_COORD declares g_face and fc, the texel's window coordinate within its face.
#ifndef ATLAS
#define ATLAS 0
#endif
#if ATLAS
#define FACE_AND_COORD int g_face = int(gl_FragCoord.x / u_size); vec2 fc = vec2(gl_FragCoord.x - float(g_face) * u_size, gl_FragCoord.y);
#else
flat in int g_face;
#define FACE_AND_COORD vec2 fc = gl_FragCoord.xy;
#endif
