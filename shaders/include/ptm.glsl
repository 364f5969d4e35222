// PTM shading of one fragment: chroma * sum over lights of colour * ptm_value (render_ptm).
// Component variant: COMPONENT_NORMALS (the PTM-maximum normals as RGB).  Enhancement variants
// (cbm.fitting.enhance.render_enhanced): ENHANCE_SPECULAR (Blinn-Phong on the normals, albedo =
// chroma * ptm_value at the normal's light), ENHANCE_DIFFUSE_GAIN (the PTM with its curvature
// about the maximum times u_gain).

#include "surface.glsl"
#include "models.glsl"
#include "ptm_textures.glsl"
#include "enhance_shading.glsl"

// The PTM coefficients of one texel (a0..a3, a4..a5).
struct PtmTexel {
    vec4 a;
    vec2 b;
};

// Add one light, (lu, lv, lz) = l in the tangent frame, to sum.
void ptm_light(PtmTexel t, vec3 l, vec3 rgb, inout vec3 sum) {
    if (l.z <= 0.0) return;  // lights at or below the surface plane contribute nothing
    sum += rgb * ptm_value(t.a, t.b, l.x, l.y);
}

vec3 shade_ptm() {
    vec4 a = texel(ptm_coef0);
    vec2 b = texel(ptm_coef1).xy;
#if defined(COMPONENT_NORMALS)
    return normals_rgb(ptm_normals(a, b));
#elif defined(ENHANCE_SPECULAR)
    vec3 n = ptm_normals(a, b);
    return specular_enhance(n, texel(ptm_rgb).rgb * ptm_value(a, b, n.x, n.y));
#else
#if defined(ENHANCE_DIFFUSE_GAIN)
    vec3 n0 = ptm_normals(a, b);  // (lu0, lv0): the light of the PTM's maximum
    diffuse_gain_coeffs(a, b, n0.x, n0.y, u_gain);
#endif
    mat3 tbn = tangent_frame();
    vec3 sum = vec3(0.0);
    SUM_LIGHTS(ptm_light, PtmTexel(a, b), sum, tbn);
    return texel(ptm_rgb).rgb * sum;
#endif
}
