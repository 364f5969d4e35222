#version 330 core
// CBM relighting (cbm.fitting.models.reference.render_cbm), or one of its components.

#include "cbm.glsl"

void main() {
    write_radiance(shade_cbm());
}
