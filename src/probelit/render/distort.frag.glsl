#version 330
// Distort the undistorted render: each output (distorted) pixel reads the undistorted image
// at the position cv2.undistortPoints gives for it (map precomputed once per camera).
in vec2 v_uv;
uniform sampler2D u_image;   // undistorted premultiplied layer
uniform sampler2D u_map;     // RG32F: undistorted pixel coordinates (OpenCV, centres at integers)
out vec4 frag;
void main() {
    vec2 src = texture(u_map, v_uv).rg;
    vec2 size = vec2(textureSize(u_image, 0));
    vec2 uv = (src + 0.5) / size;
    if (any(lessThan(uv, vec2(0.0))) || any(greaterThan(uv, vec2(1.0)))) { frag = vec4(0.0); return; }
    frag = texture(u_image, uv);
}
