#version 330 core
// The RBF's per-light table, once per frame for lights every fragment sees from one direction (the
// RBF_PRECOMPUTED path of rbf.glsl): texel (c, i), drawn over a (1 + RBF_PLANES) x lights target,
// is basis row 1 + c (the mean, then component c - 1) interpolated at light i of the Lights block,
// as the models see it (within_fit).
// The numpy twin: cbm.fitting.models.rbf_basis.RBFBasis.at (the desktop renderer's table).

#include "lights.glsl"
#include "rbf_basis.glsl"

out vec4 frag_colour;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
    vec3 l = within_fit(u_lights[p.y].vector.xyz, u_lowest_lz).xyz;  // SUM_LIGHTS dims it
    vec3 v;
    RBF_INTERPOLATE(rbf_row, p.x + 1, l, v);
    frag_colour = vec4(v, 1.0);
}
