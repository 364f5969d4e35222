#version 330 core
// PTM relighting (cbm.fitting.models.reference.render_ptm).

#include "ptm.glsl"

void main() {
    write_radiance(shade_ptm());
}
