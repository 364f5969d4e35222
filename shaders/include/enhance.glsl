// RTIViewer-style enhancement functions: the GLSL twins of fitting/models/enhance.py, same names and
// formulas (tests/test_enhance.py compares each with its twin).  Six-coefficient PTMs are
// (vec4 a0..a3, vec2 a4..a5) as in models.glsl.

// Blinn-Phong on the fitted normal: kd * albedo * max(n.l, 0) + ks * max(n.h, 0)^exponent,
// h = normalize(l + v), v = (0, 0, 1)
vec3 specular_enhance_value(vec3 n, vec3 l, vec3 albedo, float kd, float ks, float exponent) {
    vec3 h = normalize(l + vec3(0.0, 0.0, 1.0));  // |l + v| > 0 for any light above the plane
    return kd * albedo * max(dot(n, l), 0.0) + ks * pow(max(dot(n, h), 0.0), exponent);
}

// Diffuse gain (Malzbender 2001 eq. 8): quadratic terms times g, value and gradient at (lu0, lv0) kept
void diffuse_gain_coeffs(inout vec4 a, inout vec2 b, float lu0, float lv0, float g) {
    float b3 = (1.0 - g) * (2.0 * a.x * lu0 + a.z * lv0) + a.w;
    float b4 = (1.0 - g) * (2.0 * a.y * lv0 + a.z * lu0) + b.x;
    float b5 = (1.0 - g) * (a.x * lu0 * lu0 + a.y * lv0 * lv0 + a.z * lu0 * lv0)
        + (a.w - b3) * lu0 + (b.x - b4) * lv0 + b.y;
    a = vec4(g * a.xyz, b3);
    b = vec2(b4, b5);
}
