// Colour conventions: the GLSL twins of fitting/core/colour.py (encode, linear_to_srgb, srgb_to_linear,
// decode_display) and of the
// diff view's heat map (cbm.viewer.renderer.heat_value).

// IEC 61966-2-1 sRGB encoding of linear values, clipped to [0, 1] first.
vec3 linear_to_srgb(vec3 v) {
    v = clamp(v, 0.0, 1.0);
    return mix(v * 12.92, 1.055 * pow(v, vec3(1.0 / 2.4)) - 0.055, greaterThan(v, vec3(0.0031308)));
}

// IEC 61966-2-1 sRGB decoding of values clipped to [0, 1] (srgb_to_linear).
vec3 srgb_to_linear(vec3 v) {
    v = clamp(v, 0.0, 1.0);
    return mix(v / 12.92, pow((v + 0.055) / 1.055, vec3(2.4)), greaterThan(v, vec3(0.04045)));
}

// A model's value fitted to display values -> linear radiance (decode_display).
vec3 decode_display(vec3 v, bool srgb) {
    return srgb ? srgb_to_linear(v) : v;
}

// Linear radiance -> display value in [0, 1] of the capture's colour space (sRGB or linear).
vec3 encode(vec3 v, bool srgb) {
    return srgb ? linear_to_srgb(v) : clamp(v, 0.0, 1.0);
}

// "Hot" colour map of t in [0, 1]: black -> red -> yellow -> white.
vec3 heat_value(float t) {
    return clamp(vec3(3.0 * t, 3.0 * t - 1.0, 3.0 * t - 2.0), 0.0, 1.0);
}
