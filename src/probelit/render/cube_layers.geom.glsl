#version 330
// Layered rendering of the six cube faces in one draw: the full-screen triangle is emitted
// once per face, into layer (= face 0..5: +X -X +Y -Y +Z -Z) of a layered cube attachment.
layout(triangles) in;
layout(triangle_strip, max_vertices = 18) out;
flat out int g_face;
void main() {
    for (int f = 0; f < 6; ++f) {
        for (int i = 0; i < 3; ++i) {
            gl_Layer = f;
            g_face = f;
            gl_Position = gl_in[i].gl_Position;
            EmitVertex();
        }
        EndPrimitive();
    }
}
