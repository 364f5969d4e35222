// RBF shading of one fragment: sum over lights of colour * rbf_value (render_rbf).  The capture's
// light directions, the PCA mean and its components are one RGB32F texture (rbf_basis: row 0 the
// directions, row 1 the mean, row 2 + p component p; a column per capture light); the per-pixel
// coefficients four to a texture.  RBF_PLANES and RBF_LIGHTS are injected by the renderer.

#include "surface.glsl"
#include "models.glsl"
#include "rbf_textures.glsl"

uniform sampler2D rbf_basis;
uniform bool u_rbf_display;  // fitted to display values: decode them (to_linear)

// The model's values to linear radiance (to_linear): decoded where they are display values.
vec3 rbf_to_linear(vec3 v) {
    return u_rbf_display ? decode_display(v, u_display_srgb) : v;
}
uniform float u_rbf_sigma;  // Gaussian width, chord distance between unit vectors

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

vec3 rbf_row(int row, int light) {
    return texelFetch(rbf_basis, ivec2(light, row), 0).rgb;
}

// m(node) + sum_p c_p E_p(node): the basis at one of its nodes (a capture light, or a grid node)
vec3 rbf_node_value(RbfTexel t, int i) {
    vec3 v = rbf_row(1, i);
    for (int p = 0; p < RBF_PLANES; ++p) {
        v += t.c[p / 4][p % 4] * rbf_row(2 + p, i);
    }
    return v;
}

#if defined(RBF_BILINEAR)
// relight's bilinear type: the basis on an RBF_RESOLUTION x RBF_RESOLUTION grid over an octahedral
// map of the light turned 45 degrees, interpolated bilinearly (rbf_value and
// cbm.fitting.models.rbf_basis.grid_weights)
vec3 rbf_value(RbfTexel t, vec3 l) {
    float s = abs(l.x) + abs(l.y) + abs(l.z);
    float last = float(RBF_RESOLUTION - 1);
    float x = ((l.x + l.y) / s + 1.0) * 0.5 * last;
    float y = ((l.y - l.x) / s + 1.0) * 0.5 * last;
    int sx = clamp(int(floor(x)), 0, RBF_RESOLUTION - 2);
    int sy = clamp(int(floor(y)), 0, RBF_RESOLUTION - 2);
    float dx = x - float(sx);
    float dy = y - float(sy);
    int i = sx + sy * RBF_RESOLUTION;
    vec3 v = (1.0 - dx) * (1.0 - dy) * rbf_node_value(t, i) + dx * (1.0 - dy) * rbf_node_value(t, i + 1)
           + (1.0 - dx) * dy * rbf_node_value(t, i + RBF_RESOLUTION) + dx * dy * rbf_node_value(t, i + RBF_RESOLUTION + 1);
    return max(v, 0.0);
}
#else
// max(0, m(L) + sum_p c_p E_p(L)) with relight's renormalised Gaussian weights of the capture's
// lights at the unit vector l (rbf_value and cbm.fitting.models.rbf.light_weights).
vec3 rbf_value(RbfTexel t, vec3 l) {
    float inv = 1.0 / (u_rbf_sigma * u_rbf_sigma);
    float total = 0.0;
    float nearest = 1e30;
    for (int i = 0; i < RBF_LIGHTS; ++i) {
        vec3 d = l - rbf_row(0, i);
        float d2 = dot(d, d);
        total += exp(-d2 * inv);
        nearest = min(nearest, d2);
    }
    vec3 sum = vec3(0.0);
    float kept = 0.0;
    for (int i = 0; i < RBF_LIGHTS; ++i) {
        vec3 d = l - rbf_row(0, i);
        float d2 = dot(d, d);
        // far from every light the weights underflow: the nearest light alone
        float w = total > 0.0 ? exp(-d2 * inv) / total : (d2 == nearest ? 1.0 : 0.0);
        if (w <= 0.001) continue;  // relight's cut of the normalised weights
        sum += w * rbf_node_value(t, i);
        kept += w;
    }
    return max(sum / kept, 0.0);
}
#endif

#if defined(RBF_PRECOMPUTED)
// Directional lights on the plane: every fragment sees each light from the same direction, so the
// renderer computes m(L) and E(L) once per light (RBFBasis.at) into rbf_lit: row i is light i,
// column 0 m(L), column 1 + p E_p(L).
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
