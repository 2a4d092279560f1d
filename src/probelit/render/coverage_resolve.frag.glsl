#version 330
// The resolve pass of aa = 'coverage' (see coverage_resolve.glsl), for a layer that is read
// back or distorted rather than handed to the compositor as it is.
in vec2 v_uv;
uniform sampler2D u_image;      // premultiplied, alpha 1 where the pixel centre is covered
uniform sampler2DMS u_coverage; // 1 on the samples the model covers
out vec4 frag;

#include "coverage_resolve.glsl"

void main() { frag = coverage_resolved(u_image, u_coverage, ivec2(gl_FragCoord.xy)); }
