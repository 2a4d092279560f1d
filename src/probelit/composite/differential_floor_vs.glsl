#version 330
// The floor shadow's active cells: rectangles of z = 0 in M, through the camera (no distortion).
uniform mat4 u_mvp;   // M -> clip (probelit.render.camera: image row 0 at window y = 0)
uniform vec4 u_rect;  // floor shadow square x0, y0, x1, y1 in M
in vec2 in_xy_m;
out vec2 v_floor_uv;
void main() {
    v_floor_uv = (in_xy_m - u_rect.xy) / (u_rect.zw - u_rect.xy);
    gl_Position = u_mvp * vec4(in_xy_m, 0.0, 1.0);
}
