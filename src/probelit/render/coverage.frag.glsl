#version 330
// The model's coverage of each sample of the multisampled coverage target (aa = 'coverage').
out float frag;
void main() { frag = 1.0; }
