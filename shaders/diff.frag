#version 330 core
// Heat map of |right - left| of the pair (|CBM - PTM| unless the view says otherwise) in display
// units (largest channel difference), full scale at u_diff_range; twin: cbm.viewer.frame_spec.diff_value.

#include "pair.glsl"

uniform float u_diff_range;  // display-unit difference shown as white

void main() {
    vec3 right = encode(shade_right() * u_exposure, u_display_srgb);
    vec3 left = encode(shade_left() * u_exposure, u_display_srgb);
    vec3 d = abs(right - left);
    write_display(heat_value(max(max(d.r, d.g), d.b) / u_diff_range));
}
