#version 330 core
// PTM left of the divider, CBM right of it: same lights, camera and exposure.

#include "ptm.glsl"
#include "cbm.glsl"

uniform float u_split_x;        // divider position, in framebuffer pixels (a pixel edge)
uniform float u_divider_width;  // divider line width, in pixels (0: no line), centred on u_split_x

void main() {
    float dx = gl_FragCoord.x - u_split_x;
    if (abs(dx) < 0.5 * u_divider_width) {
        write_display(vec3(1.0));
    } else {
        write_radiance(dx < 0.0 ? shade_ptm() : shade_cbm());
    }
}
