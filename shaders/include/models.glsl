// Per-pixel model functions: the GLSL twins of fitting/models/reference.py and fitting/models/ptm.py, with the
// same names and formulas (tests/test_shaders.py compares each with its twin).  Six-coefficient
// functions take them as (vec4 a0..a3, vec2 a4..a5), the packing of cbm.fitting.formats.exr.modelfile.TEXTURES.
// Variants: DIRECT_BILINEAR | DIRECT_LAMBERT, GLOBAL_GAUSSIAN | GLOBAL_BIQUADRATIC |
// GLOBAL_PARABOLOID select direct_value and global_value; MAX_EXPONENT is injected from
// cbm.fitting.models.settings.MAX_EXPONENT.

#include "colour.glsl"

// a0 lu^2 + a1 lv^2 + a2 lu lv + a3 lu + a4 lv + a5 (cbm.fitting.models.basis.biquadratic_value)
float biquadratic_value(vec4 a, vec2 b, float lu, float lv) {
    return a.x * lu * lu + a.y * lv * lv + a.z * lu * lv + a.w * lu + b.x * lv + b.y;
}

// PTM luminance, clamped at zero
float ptm_value(vec4 a, vec2 b, float lu, float lv) {
    return max(biquadratic_value(a, b, lu, lv), 0.0);
}

// The shadow classifier's, specular lobe's and global term's coordinates of the unit light vector l
// (cbm.fitting.models.basis.light_coords, which takes lz from lu, lv): l.xy, or with stereographic true
// l.xy / (1 + l.z).  Computed once per light and shared by the two terms.
vec2 light_coords(vec3 l, bool stereographic) {
    return stereographic ? l.xy / (1.0 + l.z) : l.xy;
}

// Soft shadow mask (eq. 3.4-3.5): m = clamp(1 + q / softness, 0, 1), q at c = light_coords
float shadow_mask_value(vec4 a, vec2 b, vec2 c, float softness) {
    return clamp(1.0 + biquadratic_value(a, b, c.x, c.y) / softness, 0.0, 1.0);
}

// Unshadowed direct luminance (eq. 3.6), c = (alpha, beta, gamma)
#if defined(DIRECT_LAMBERT)
float direct_value(vec3 c, float lu, float lv, float lz) {
    return max(c.x * lu + c.y * lv + c.z * lz, 0.0);
}
#elif defined(DIRECT_BILINEAR)
float direct_value(vec3 c, float lu, float lv, float lz) {
    return max(c.x * lu + c.y * lv + c.z, 0.0);
}
#endif

// Specular lobe (eq. 3.7) at lc = light_coords, c = (eta, mu_x, mu_y, delta); delta is stored > 0,
// the guard as in numpy
float specular_value(vec4 c, vec2 lc) {
    vec2 r = lc - c.yz;
    return c.x * exp(-dot(r, r) / max(c.w, 1e-6));
}

// Global luminance (eq. 3.8-3.11) at lc = light_coords, (a, b, c, d) = g.xyzw, (e, k) = h.xy
#if defined(GLOBAL_GAUSSIAN)
float global_value(vec4 g, vec2 h, vec2 lc) {
    float quad = g.x * lc.x * lc.x + g.y * lc.y * lc.y + g.z * lc.x * lc.y + g.w * lc.x + h.x * lc.y;
    return exp(min(h.y - quad, MAX_EXPONENT));
}
#elif defined(GLOBAL_BIQUADRATIC) || defined(GLOBAL_PARABOLOID)
float global_value(vec4 g, vec2 h, vec2 lc) {
    return max(biquadratic_value(g, h, lc.x, lc.y), 0.0);
}
#endif

// Normals from the CBM direct term: normalize(alpha, beta, max(gamma, 1e-6))
vec3 cbm_normals(vec3 direct) {
    return normalize(vec3(direct.xy, max(direct.z, 1e-6)));
}

// Normals from the light direction maximising the PTM (cbm.fitting.models.ptm.ptm_normals); where the
// biquadratic has no maximum, the Lambertian reading (a3, a4, a5) of the linear terms.
vec3 ptm_normals(vec4 a, vec2 b) {
    float det = 4.0 * a.x * a.y - a.z * a.z;
    if (!(a.x < 0.0 && det > 1e-12)) {
        vec3 lam = vec3(a.w, b.x, max(b.y, 1e-6));
        return lam / max(length(lam), 1e-12);
    }
    vec2 l0 = vec2(a.z * b.x - 2.0 * a.y * a.w, a.z * a.w - 2.0 * a.x * b.x) / det;
    float r2 = dot(l0, l0);
    // a maximum outside the unit disk is pulled onto its rim (a grazing normal, z = 0 exactly:
    // sqrt(1 - |l0|^2) of the rescaled l0 would amplify float32 rounding to ~1e-4)
    vec3 n = r2 > 1.0 ? vec3(l0 * inversesqrt(r2), 0.0) : vec3(l0, sqrt(max(1.0 - r2, 0.0)));
    return n / max(length(n), 1e-12);
}

// Normal map encoding, as a linear image: (n + 1) / 2
vec3 normals_rgb(vec3 n) {
    return (n + 1.0) * 0.5;
}

// Hemispherical harmonics (cbm.fitting.models.basis.hsh): the 16 basis functions at the unit light
// vector l, four to a vec4 (h[0] = h0..h3, ...).  cos(phi), sin(phi) from l.xy / r; straight
// overhead (r = 0) phi = 0, where every phi term is multiplied by s = 0.
void hsh_weights(vec3 l, out vec4 h[4]) {
    const float PI = 3.14159265358979;
    float r = length(l.xy);
    float c1 = r > 1e-12 ? l.x / r : 1.0;
    float s1 = r > 1e-12 ? l.y / r : 0.0;
    float c2 = c1 * c1 - s1 * s1, s2 = 2.0 * c1 * s1;
    float c3 = c1 * (4.0 * c1 * c1 - 3.0), s3 = s1 * (3.0 - 4.0 * s1 * s1);
    float z = sqrt(clamp(1.0 - dot(l.xy, l.xy), 0.0, 1.0));
    float s = sqrt(max(z - z * z, 0.0));
    float zz = z * z - z, t = 2.0 * z - 1.0;
    float q = 5.0 * z * z - 5.0 * z + 1.0;
    h[0] = vec4(1.0 / sqrt(2.0 * PI), sqrt(6.0 / PI) * c1 * s, sqrt(3.0 / (2.0 * PI)) * t, sqrt(6.0 / PI) * s1 * s);
    h[1] = vec4(sqrt(30.0 / PI) * c2 * zz, sqrt(30.0 / PI) * c1 * t * s,
                sqrt(5.0 / (2.0 * PI)) * (6.0 * z * z - 6.0 * z + 1.0), sqrt(30.0 / PI) * s1 * t * s);
    h[2] = vec4(sqrt(30.0 / PI) * s2 * zz, 2.0 * sqrt(35.0 / PI) * c3 * s * s * s,
                sqrt(210.0 / PI) * c2 * t * zz, 2.0 * sqrt(21.0 / PI) * c1 * s * q);
    h[3] = vec4(sqrt(7.0 / (2.0 * PI)) * (20.0 * z * z * z - 30.0 * z * z + 12.0 * z - 1.0),
                2.0 * sqrt(21.0 / PI) * s1 * s * q, sqrt(210.0 / PI) * s2 * t * zz,
                2.0 * sqrt(35.0 / PI) * s3 * s * s * s);
}

// The hsh-lobe variant's direct luminance (direct_hsh_value): sum of its 16 HSH terms c at the unit
// light vector l, not clamped (the variant clamps its sum of terms).
float direct_hsh_value(vec4 c[4], vec3 l) {
    vec4 h[4];
    hsh_weights(l, h);
    return dot(c[0], h[0]) + dot(c[1], h[1]) + dot(c[2], h[2]) + dot(c[3], h[3]);
}

// Normals by photometric stereo on a model's renders (lambertian_normals): value_at(data, l), the
// linear radiance at each of the NORMAL_LIGHT_COUNT lights NORMAL_LIGHTS, averaged over the colours
// and fitted by rho n . l through the pseudo-inverse's columns NORMAL_PINV (both injected from
// cbm.fitting.models.basis), then as cbm_normals; the result goes to n.
#define LAMBERTIAN_NORMALS(value_at, data, n) \
    { \
        const vec3 lights_[NORMAL_LIGHT_COUNT] = NORMAL_LIGHTS; \
        const vec3 pinv_[NORMAL_LIGHT_COUNT] = NORMAL_PINV; \
        vec3 sum_ = vec3(0.0); \
        for (int k_ = 0; k_ < NORMAL_LIGHT_COUNT; ++k_) { \
            vec3 v_ = value_at(data, lights_[k_]); \
            sum_ += pinv_[k_] * ((v_.r + v_.g + v_.b) * (1.0 / 3.0)); \
        } \
        n = cbm_normals(sum_); \
    }

// The hsh-lobe CBM's diffuse part at the unit light l: max(0, direct_rgb * D + global_rgb) decoded
// (srgb); c[4] its direct term's 16 coefficients, then direct_rgb and global_rgb.
struct LobeDiffuse {
    vec4 c[4];
    vec3 direct_rgb;
    vec3 global_rgb;
    bool srgb;
};

vec3 lobe_diffuse_value(LobeDiffuse d, vec3 l) {
    return decode_display(max(d.direct_rgb * direct_hsh_value(d.c, l) + d.global_rgb, 0.0), d.srgb);
}

// Normals of the hsh-lobe CBM (hsh_normals): LAMBERTIAN_NORMALS of its diffuse part.
vec3 hsh_normals(vec4 c[4], vec3 direct_rgb, vec3 global_rgb, bool srgb) {
    vec3 n;
    LAMBERTIAN_NORMALS(lobe_diffuse_value, LobeDiffuse(c, direct_rgb, global_rgb, srgb), n);
    return n;
}
