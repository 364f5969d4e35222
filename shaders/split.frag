#version 330 core
// The pair's left model left of the divider, its right model right of it (PTM | CBM unless the
// view says otherwise): same lights, camera and exposure.

#include "pair.glsl"

uniform float u_split_x;        // divider position, in framebuffer pixels (a pixel edge)
uniform float u_divider_width;  // divider line width, in pixels (0: no line), centred on u_split_x

void main() {
    float dx = gl_FragCoord.x - u_split_x;
    if (abs(dx) < 0.5 * u_divider_width) {
        write_display(vec3(1.0));
    } else {
        write_radiance(dx < 0.0 ? shade_left() : shade_right());
    }
}
