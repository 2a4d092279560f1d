#version 330
// One per fragment, summed by additive blending: the depth complexity of a view.
out vec4 f_count;
void main() { f_count = vec4(1.0); }
