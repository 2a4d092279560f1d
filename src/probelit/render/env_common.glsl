// Shared environment helpers. Cube maps are sampled with directions in the marker frame M:
// GL face +X looks along M +X, -X along M -X, +Y along M +Y, ..., -Z along M -Z.
const float PI = 3.14159265358979;

// Direction in M of the texel at st in [-1, 1]^2 (s along the row, t down the rows in
// memory order) of cube face 0..5 (+X -X +Y -Y +Z -Z), per the GL spec's face table.
vec3 cube_face_dir(int face, vec2 st) {
    float s = st.x, t = st.y;
    vec3 d;
    if (face == 0) d = vec3(1.0, -t, -s);
    else if (face == 1) d = vec3(-1.0, -t, s);
    else if (face == 2) d = vec3(s, 1.0, t);
    else if (face == 3) d = vec3(s, -1.0, -t);
    else if (face == 4) d = vec3(s, -t, 1.0);
    else d = vec3(-s, -t, -1.0);
    return normalize(d);
}

// Equirect texture coordinate (CONVENTIONS layout; texture row 0 = the zenith row).
vec2 equirect_uv(vec3 d) {
    float theta = acos(clamp(d.z, -1.0, 1.0));
    float phi = atan(d.y, d.x);
    return vec2((phi + PI) / (2.0 * PI), theta / PI);
}

float radical_inverse_vdc(uint bits) {
    bits = (bits << 16u) | (bits >> 16u);
    bits = ((bits & 0x55555555u) << 1u) | ((bits & 0xAAAAAAAAu) >> 1u);
    bits = ((bits & 0x33333333u) << 2u) | ((bits & 0xCCCCCCCCu) >> 2u);
    bits = ((bits & 0x0F0F0F0Fu) << 4u) | ((bits & 0xF0F0F0F0u) >> 4u);
    bits = ((bits & 0x00FF00FFu) << 8u) | ((bits & 0xFF00FF00u) >> 8u);
    return float(bits) * 2.3283064365386963e-10;
}

vec2 hammersley(int i, int n) {
    return vec2(float(i) / float(n), radical_inverse_vdc(uint(i)));
}

// GGX half vector around N for roughness alpha = r^2 (Karis 2013).
vec3 importance_sample_ggx(vec2 xi, float alpha, vec3 N) {
    float phi = 2.0 * PI * xi.x;
    float cos_t = sqrt((1.0 - xi.y) / (1.0 + (alpha * alpha - 1.0) * xi.y));
    float sin_t = sqrt(1.0 - cos_t * cos_t);
    vec3 h = vec3(sin_t * cos(phi), sin_t * sin(phi), cos_t);
    vec3 up = abs(N.z) < 0.999 ? vec3(0.0, 0.0, 1.0) : vec3(1.0, 0.0, 0.0);
    vec3 tx = normalize(cross(up, N));
    vec3 ty = cross(N, tx);
    return normalize(tx * h.x + ty * h.y + N * h.z);
}

float d_ggx(float n_dot_h, float alpha) {
    float a2 = alpha * alpha;
    float d = n_dot_h * n_dot_h * (a2 - 1.0) + 1.0;
    return a2 / (PI * d * d);
}

// Smith-GGX visibility G / (4 NdotL NdotV), height-correlated approximation.
float v_smith_ggx(float n_dot_v, float n_dot_l, float alpha) {
    float a2 = alpha * alpha;
    float gv = n_dot_l * sqrt(n_dot_v * n_dot_v * (1.0 - a2) + a2);
    float gl = n_dot_v * sqrt(n_dot_l * n_dot_l * (1.0 - a2) + a2);
    return 0.5 / max(gv + gl, 1e-6);
}
