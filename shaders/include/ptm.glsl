// PTM shading of one fragment: sum over lights of colour * ptm_colour (render_ptm), in LRGB form
// (chroma * ptm_value) or, with PTM_RGB, RGB form (a polynomial per colour).
// Component variant: COMPONENT_NORMALS (the PTM-maximum normals as RGB).  Enhancement variants
// (cbm.fitting.models.enhance.render_enhanced): ENHANCE_SPECULAR (Blinn-Phong on the normals, albedo =
// chroma * ptm_value at the normal's light), ENHANCE_DIFFUSE_GAIN (the PTM with its curvature
// about the maximum times u_gain).

#include "surface.glsl"
#include "models.glsl"
#include "ptm_textures.glsl"
#include "enhance_shading.glsl"

#if defined(PTM_RGB)
// The RGB form (PTM_FORMAT_RGB): a polynomial per colour, a[c] = a0..a3 and b[c] = a4..a5 of colour c.
struct PtmTexel {
    vec4 a[3];
    vec2 b[3];
};

PtmTexel ptm_texel() {
    PtmTexel t;
    t.a[0] = texel(ptm_R0); t.b[0] = texel(ptm_R1).xy;
    t.a[1] = texel(ptm_G0); t.b[1] = texel(ptm_G1).xy;
    t.a[2] = texel(ptm_B0); t.b[2] = texel(ptm_B1).xy;
    return t;
}

// The colour at (lu, lv) (ptm_colour): each colour's ptm_value.
vec3 ptm_colour(PtmTexel t, float lu, float lv) {
    return vec3(ptm_value(t.a[0], t.b[0], lu, lv), ptm_value(t.a[1], t.b[1], lu, lv), ptm_value(t.a[2], t.b[2], lu, lv));
}

// The luminance polynomial (ptm_luminance): the mean of the three, in place in slot 0.
PtmTexel ptm_luminance(PtmTexel t) {
    PtmTexel l = t;
    l.a[0] = (t.a[0] + t.a[1] + t.a[2]) / 3.0;
    l.b[0] = (t.b[0] + t.b[1] + t.b[2]) / 3.0;
    return l;
}

void ptm_diffuse_gain(inout PtmTexel t, float lu0, float lv0, float gain) {
    for (int c = 0; c < 3; ++c) diffuse_gain_coeffs(t.a[c], t.b[c], lu0, lv0, gain);
}
#else
// The LRGB form: one luminance polynomial (a0..a3, a4..a5) times the texel's chroma.
struct PtmTexel {
    vec4 a[1];
    vec2 b[1];
    vec3 chroma;
};

PtmTexel ptm_texel() {
    PtmTexel t;
    t.a[0] = texel(ptm_coef0);
    t.b[0] = texel(ptm_coef1).xy;
    t.chroma = texel(ptm_rgb).rgb;
    return t;
}

vec3 ptm_colour(PtmTexel t, float lu, float lv) {
    return t.chroma * ptm_value(t.a[0], t.b[0], lu, lv);
}

PtmTexel ptm_luminance(PtmTexel t) {
    return t;
}

void ptm_diffuse_gain(inout PtmTexel t, float lu0, float lv0, float gain) {
    diffuse_gain_coeffs(t.a[0], t.b[0], lu0, lv0, gain);
}
#endif

uniform bool u_ptm_display;  // the PTM was fitted to display values: decode them (to_linear)

// The PTM's value as linear radiance.
vec3 ptm_linear(vec3 v) {
    return u_ptm_display ? decode_display(v, u_display_srgb) : v;
}

// Add one light, (lu, lv, lz) = l in the tangent frame, to sum.
void ptm_light(PtmTexel t, int i, vec3 l, vec3 rgb, inout vec3 sum) {
    if (l.z <= 0.0) return;  // lights at or below the surface plane contribute nothing
    sum += rgb * ptm_linear(ptm_colour(t, l.x, l.y));
}

vec3 shade_ptm() {
    PtmTexel t = ptm_texel();
    PtmTexel lum = ptm_luminance(t);
#if defined(COMPONENT_NORMALS)
    return normals_rgb(ptm_normals(lum.a[0], lum.b[0]));
#elif defined(ENHANCE_SPECULAR)
    vec3 n = ptm_normals(lum.a[0], lum.b[0]);
    return specular_enhance(n, ptm_linear(ptm_colour(t, n.x, n.y)));
#else
#if defined(ENHANCE_DIFFUSE_GAIN)
    vec3 n0 = ptm_normals(lum.a[0], lum.b[0]);  // (lu0, lv0): the light of the luminance's maximum
    ptm_diffuse_gain(t, n0.x, n0.y, u_gain);
#endif
    mat3 tbn = tangent_frame();
    vec3 sum = vec3(0.0);
    SUM_LIGHTS(ptm_light, t, sum, tbn);
    return sum;
#endif
}
