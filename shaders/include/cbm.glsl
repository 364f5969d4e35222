// CBM shading of one fragment (render_cbm): sum over lights of colour *
// (direct_rgb * m * D + spec_rgb * S + global_rgb * G); CBM_HSH_LOBE: the hsh-lobe variant.
// Component variants: COMPONENT_DIRECT (m * D), COMPONENT_GLOBAL, COMPONENT_SHADOW (m, grey),
// COMPONENT_SPECULAR, COMPONENT_NORMALS; none of them: the full model.  ENHANCE_SPECULAR: Blinn-Phong
// on the normals with albedo = direct_rgb * D + global_rgb * G at the normal's light (cbm_albedo).

#include "surface.glsl"
#include "models.glsl"
#include "cbm_textures.glsl"
#include "enhance_shading.glsl"

#if !defined(COMPONENT_DIRECT) && !defined(COMPONENT_GLOBAL) && !defined(COMPONENT_SHADOW) \
    && !defined(COMPONENT_SPECULAR) && !defined(COMPONENT_NORMALS)
#define CBM_ALL_TERMS
#endif

uniform float u_shadow_softness;  // CBMSettings.shadow_softness of the model file
uniform bool u_light_stereographic;  // CBMSettings.light_basis == "stereographic" (shadows, lobes, global)

// The light-dependent coefficients of one texel.
struct CbmTexel {
    vec4 shadow0, spec, global0;
    vec2 shadow1, global1;
    vec3 direct;
};

// Per-term sums over lights of colour * term; the chromas multiply them once at the end.
struct CbmSums {
    vec3 direct, spec, global;
};

// Add one light, (lu, lv, lz) = l in the tangent frame, to the sums of the terms shown.
void cbm_light(CbmTexel t, int i, vec3 l, vec3 rgb, inout CbmSums s) {
    if (l.z <= 0.0) return;  // lights at or below the surface plane contribute nothing
    vec2 lc = light_coords(l, u_light_stereographic);
#if defined(CBM_ALL_TERMS) || defined(COMPONENT_DIRECT) || defined(COMPONENT_SHADOW)
    float m = shadow_mask_value(t.shadow0, t.shadow1, lc, u_shadow_softness);
#endif
#if defined(COMPONENT_SHADOW)
    s.direct += rgb * m;
#endif
#if defined(CBM_ALL_TERMS) || defined(COMPONENT_DIRECT)
    if (m > 0.0) s.direct += rgb * (m * direct_value(t.direct, l.x, l.y, l.z));
#endif
#if defined(CBM_ALL_TERMS) || defined(COMPONENT_SPECULAR)
    if (t.spec.x != 0.0) s.spec += rgb * specular_value(t.spec, lc);  // eta = 0: no lobe
#endif
#if defined(CBM_ALL_TERMS) || defined(COMPONENT_GLOBAL)
    s.global += rgb * global_value(t.global0, t.global1, lc);
#endif
}

#if defined(CBM_HSH_LOBE)
// The hsh-lobe variant (render_cbm_lobe): per light, the display value max(0, direct_rgb * D +
// global_rgb + spec_rgb * S) decoded to linear radiance; it has no shadow term (COMPONENT_SHADOW:
// 1, all lit).  u_light_stereographic is true in its files.
struct CbmLobeTexel {
    vec4 direct[4];
    vec4 spec;
    vec3 direct_rgb, global_rgb, spec_rgb;
};

void cbm_lobe_light(CbmLobeTexel t, int i, vec3 l, vec3 rgb, inout vec3 sum) {
    if (l.z <= 0.0) return;  // lights at or below the surface plane contribute nothing
#if defined(COMPONENT_SHADOW)
    sum += rgb;
#else
    vec3 v = vec3(0.0);
#if defined(CBM_ALL_TERMS) || defined(COMPONENT_DIRECT)
    v += t.direct_rgb * direct_hsh_value(t.direct, l);
#endif
#if defined(CBM_ALL_TERMS) || defined(COMPONENT_SPECULAR)
    v += t.spec_rgb * specular_value(t.spec, light_coords(l, true));
#endif
#if defined(CBM_ALL_TERMS) || defined(COMPONENT_GLOBAL)
    v += t.global_rgb;
#endif
    sum += rgb * decode_display(max(v, 0.0), u_display_srgb);
#endif
}

vec3 shade_cbm() {
    CbmLobeTexel t;
    t.direct[0] = texel(cbm_direct_hsh0);
    t.direct[1] = texel(cbm_direct_hsh1);
    t.direct[2] = texel(cbm_direct_hsh2);
    t.direct[3] = texel(cbm_direct_hsh3);
    t.direct_rgb = texel(cbm_direct_rgb).rgb;
    t.global_rgb = texel(cbm_global_rgb).rgb;
#if defined(COMPONENT_NORMALS)
    return normals_rgb(hsh_normals(t.direct, t.direct_rgb, t.global_rgb, u_display_srgb));
#elif defined(ENHANCE_SPECULAR)
    vec3 n = hsh_normals(t.direct, t.direct_rgb, t.global_rgb, u_display_srgb);
    vec3 albedo = decode_display(max(t.direct_rgb * direct_hsh_value(t.direct, n) + t.global_rgb, 0.0),
                                 u_display_srgb);
    return specular_enhance(n, albedo);
#else
    t.spec = texel(cbm_spec);
    t.spec_rgb = texel(cbm_spec_rgb).rgb;
    mat3 tbn = tangent_frame();
    vec3 sum = vec3(0.0);
    SUM_LIGHTS(cbm_lobe_light, t, sum, tbn);
    return sum;
#endif
}
#else
vec3 shade_cbm() {
    vec3 direct = texel(cbm_direct).xyz;
#if defined(COMPONENT_NORMALS)
    return normals_rgb(cbm_normals(direct));
#elif defined(ENHANCE_SPECULAR)
    vec3 n = cbm_normals(direct);
    vec3 albedo = texel(cbm_direct_rgb).rgb * direct_value(direct, n.x, n.y, n.z)
        + texel(cbm_global_rgb).rgb * global_value(texel(cbm_global0), texel(cbm_global1).xy,
                                                   light_coords(n, u_light_stereographic));
    return specular_enhance(n, albedo);
#else
    CbmTexel t = CbmTexel(texel(cbm_shadow0), texel(cbm_spec), texel(cbm_global0),
                          texel(cbm_shadow1).xy, texel(cbm_global1).xy, direct);
    mat3 tbn = tangent_frame();
    CbmSums s = CbmSums(vec3(0.0), vec3(0.0), vec3(0.0));
    SUM_LIGHTS(cbm_light, t, s, tbn);
#if defined(COMPONENT_SHADOW)
    return s.direct;
#else
    return texel(cbm_direct_rgb).rgb * s.direct + texel(cbm_spec_rgb).rgb * s.spec
        + texel(cbm_global_rgb).rgb * s.global;
#endif
#endif
}
#endif
