#version 330 core
// PTM relighting (fitting.evaluate.render_ptm).

#include "ptm.glsl"

void main() {
    write_radiance(shade_ptm());
}
