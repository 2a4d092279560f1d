#version 330
// One point per model vertex, written to texel (id % width, id / width) of an accumulation
// target: r += cos weight if the direction is open, g += cos weight (AO = r / g).
in vec3 in_pos;
in vec3 in_normal;
uniform mat4 u_vp;            // M -> this direction's orthographic clip space
uniform vec3 u_dir;           // direction being tested, unit, in M
uniform float u_range;        // metres spanned by depth 0..1
uniform float u_texel_m;      // metres per depth-map texel
uniform float u_radius;       // occluders farther than this do not count, metres
uniform float u_floor;        // 1: the floor z = 0 occludes
uniform sampler2D u_depth;    // raw depth of the model seen from u_dir
uniform int u_width;
uniform vec2 u_target_size;
out vec2 v_acc;

void main() {
    vec3 n = normalize(in_normal);
    float w = max(dot(n, u_dir), 0.0);
    vec3 p = in_pos + n * (1.5 * u_texel_m) + u_dir * (0.5 * u_texel_m);
    vec4 c = u_vp * vec4(p, 1.0);
    vec3 s = c.xyz / c.w * 0.5 + 0.5;
    // One bilinear look-up of the depth (the many directions smooth the result), counting
    // only occluders nearer than u_radius.
    float d = texture(u_depth, s.xy).r;
    float dist = (s.z - d) * u_range;
    float open = (dist > 0.0 && dist < u_radius) ? 0.0 : 1.0;
    if (u_floor > 0.5 && u_dir.z < 0.0) {
        float hit = max(in_pos.z, 0.0) / -u_dir.z;  // distance to the floor along u_dir
        if (hit < u_radius) open = 0.0;
    }
    v_acc = vec2(w * open, w);
    int id = gl_VertexID;
    vec2 px = vec2(float(id % u_width), float(id / u_width)) + 0.5;
    gl_Position = vec4(px / u_target_size * 2.0 - 1.0, 0.0, 1.0);
    gl_PointSize = 1.0;
}
