#version 330 core
// Heat map of |CBM - PTM| in display units (largest channel difference), full scale at
// u_diff_range; twin: cbm.viewer.renderer.diff_value.

#include "ptm.glsl"
#include "cbm.glsl"

uniform float u_diff_range;  // display-unit difference shown as white

void main() {
    vec3 cbm = encode(shade_cbm() * u_exposure, u_display_srgb);
    vec3 ptm = encode(shade_ptm() * u_exposure, u_display_srgb);
    vec3 d = abs(cbm - ptm);
    write_display(heat_value(max(max(d.r, d.g), d.b) / u_diff_range));
}
