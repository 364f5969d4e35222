// HSH shading of one fragment: sum over lights of colour * hsh_value (render_hsh), the coefficients
// of each colour four terms to a texture.  HSH_TERMS (4, 9 or 16, the file's terms per colour) is
// injected by the renderer; textures past it are neither uploaded nor sampled.

#include "surface.glsl"
#include "models.glsl"
#include "hsh_textures.glsl"

// The HSH coefficients of one texel: terms 4k..4k+3 of each colour in r[k], g[k], b[k].
struct HshTexel {
    vec4 r[4];
    vec4 g[4];
    vec4 b[4];
};

HshTexel hsh_texel() {
    HshTexel t;
    for (int k = 0; k < 4; ++k) {
        t.r[k] = vec4(0.0);
        t.g[k] = vec4(0.0);
        t.b[k] = vec4(0.0);
    }
    t.r[0] = texel(hsh_R0); t.g[0] = texel(hsh_G0); t.b[0] = texel(hsh_B0);
#if HSH_TERMS > 4
    t.r[1] = texel(hsh_R1); t.g[1] = texel(hsh_G1); t.b[1] = texel(hsh_B1);
    t.r[2] = texel(hsh_R2); t.g[2] = texel(hsh_G2); t.b[2] = texel(hsh_B2);
#endif
#if HSH_TERMS > 9
    t.r[3] = texel(hsh_R3); t.g[3] = texel(hsh_G3); t.b[3] = texel(hsh_B3);
#endif
    return t;
}

// Each colour's sum of coefficients times basis functions, clamped at zero (hsh_value).
vec3 hsh_value(HshTexel t, vec3 l) {
    vec4 h[4];
    hsh_weights(l, h);
    vec3 v = vec3(0.0);
    for (int k = 0; k < 4; ++k) {
        v += vec3(dot(t.r[k], h[k]), dot(t.g[k], h[k]), dot(t.b[k], h[k]));
    }
    return max(v, 0.0);
}

uniform bool u_hsh_display;  // fitted to display values: decode them (to_linear)

// The model's values to linear radiance (to_linear): decoded where they are display values.
vec3 hsh_to_linear(vec3 v) {
    return u_hsh_display ? decode_display(v, u_display_srgb) : v;
}
uniform float u_hsh_max_radius;  // largest |(lu, lv)| evaluated (hsh_max_radius): RTIViewer's zenith limit

// Add one light, l = (lu, lv, lz) in the tangent frame, to sum; its zenith angle limited (limit_zenith).
void hsh_light(HshTexel t, int i, vec3 l, vec3 rgb, inout vec3 sum) {
    if (l.z <= 0.0) return;  // lights at or below the surface plane contribute nothing
    float r = length(l.xy);
    if (r > u_hsh_max_radius) {
        l.xy *= u_hsh_max_radius / r;
        l.z = sqrt(max(1.0 - dot(l.xy, l.xy), 0.0));
    }
    vec3 v = hsh_value(t, l);
    sum += rgb * hsh_to_linear(v);
}

// Linear radiance of the texel at the unit light l, no zenith limit (hsh_surface_normals' value_at).
vec3 hsh_linear_value(HshTexel t, vec3 l) {
    return hsh_to_linear(hsh_value(t, l));
}

vec3 shade_hsh() {
    HshTexel t = hsh_texel();
#if defined(COMPONENT_NORMALS)
    vec3 n;
    LAMBERTIAN_NORMALS(hsh_linear_value, t, n);  // hsh_surface_normals
    return normals_rgb(n);
#endif
    mat3 tbn = tangent_frame();
    vec3 sum = vec3(0.0);
    SUM_LIGHTS(hsh_light, t, sum, tbn);
    return sum;
}
