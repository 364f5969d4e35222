// RBF shading of one fragment: sum over lights of colour * rbf_value (render_rbf): the per-pixel
// coefficients four to a texture weight the shared basis (rbf_basis.glsl) interpolated at the light.
// RBF_PLANES and RBF_LIGHTS are injected by the renderer.

#include "surface.glsl"
#include "models.glsl"
#include "rbf_textures.glsl"
#include "rbf_basis.glsl"

uniform bool u_rbf_display;  // fitted to display values: decode them (to_linear)

// The model's values to linear radiance (to_linear): decoded where they are display values.
vec3 rbf_to_linear(vec3 v) {
    return u_rbf_display ? decode_display(v, u_display_srgb) : v;
}

// The RBF coefficients of one texel: components 4k..4k+3 in c[k].
struct RbfTexel {
    vec4 c[(RBF_PLANES + 3) / 4];
};

RbfTexel rbf_texel() {
    RbfTexel t;
    t.c[0] = texel(rbf_c0);
#if RBF_PLANES > 4
    t.c[1] = texel(rbf_c1);
#endif
#if RBF_PLANES > 8
    t.c[2] = texel(rbf_c2);
#endif
#if RBF_PLANES > 12
    t.c[3] = texel(rbf_c3);
#endif
#if RBF_PLANES > 16
    t.c[4] = texel(rbf_c4);
#endif
#if RBF_PLANES > 20
    t.c[5] = texel(rbf_c5);
#endif
#if RBF_PLANES > 24
    t.c[6] = texel(rbf_c6);
#endif
#if RBF_PLANES > 28
    t.c[7] = texel(rbf_c7);
#endif
#if RBF_PLANES > 32
    t.c[8] = texel(rbf_c8);
#endif
#if RBF_PLANES > 36
    t.c[9] = texel(rbf_c9);
#endif
#if RBF_PLANES > 40
    t.c[10] = texel(rbf_c10);
#endif
#if RBF_PLANES > 44
    t.c[11] = texel(rbf_c11);
#endif
    return t;
}

// m(node) + sum_p c_p E_p(node): the basis at one of its nodes (a capture light, or a grid node)
vec3 rbf_node_value(RbfTexel t, int i) {
    vec3 v = rbf_row(1, i);
    for (int p = 0; p < RBF_PLANES; ++p) {
        v += t.c[p / 4][p % 4] * rbf_row(2 + p, i);
    }
    return v;
}

// max(0, the basis interpolated at the unit light l): its nodes' values (rbf_node_value) weighted as
// RBF_INTERPOLATE weights them (rbf_value)
vec3 rbf_value(RbfTexel t, vec3 l) {
    vec3 v;
    RBF_INTERPOLATE(rbf_node_value, t, l, v);
    return max(v, 0.0);
}

#if defined(RBF_PRECOMPUTED)
// Directional lights on the plane: every fragment sees each light from the same direction, so m(L)
// and E(L) are computed once per light into rbf_lit (the desktop renderer: RBFBasis.at on the CPU;
// the web page: the pass rbf_lit.frag): row i is light i, column 0 m(L), column 1 + p E_p(L).
uniform sampler2D rbf_lit;

vec3 rbf_value_at(RbfTexel t, int i) {
    vec3 v = texelFetch(rbf_lit, ivec2(0, i), 0).rgb;
    for (int p = 0; p < RBF_PLANES; ++p) {
        v += t.c[p / 4][p % 4] * texelFetch(rbf_lit, ivec2(1 + p, i), 0).rgb;
    }
    return max(v, 0.0);
}
#endif

// Add light i, l = (lu, lv, lz) in the tangent frame, to sum.
void rbf_light(RbfTexel t, int i, vec3 l, vec3 rgb, inout vec3 sum) {
    if (l.z <= 0.0) return;  // lights at or below the surface plane contribute nothing
#if defined(RBF_PRECOMPUTED)
    vec3 v = rbf_value_at(t, i);
#else
    vec3 v = rbf_value(t, l);
#endif
    sum += rgb * rbf_to_linear(v);
}

// Linear radiance of the texel at the unit light l (rbf_surface_normals' value_at).
vec3 rbf_linear_value(RbfTexel t, vec3 l) {
    return rbf_to_linear(rbf_value(t, l));
}

vec3 shade_rbf() {
    RbfTexel t = rbf_texel();
#if defined(COMPONENT_NORMALS)
    vec3 n;
    LAMBERTIAN_NORMALS(rbf_linear_value, t, n);  // rbf_surface_normals
    return normals_rgb(n);
#endif
    mat3 tbn = tangent_frame();
    vec3 sum = vec3(0.0);
    SUM_LIGHTS(rbf_light, t, sum, tbn);
    return sum;
}
