#version 330 core
// HSH relighting (cbm.fitting.models.reference.render_hsh).

#include "hsh.glsl"

void main() {
    write_radiance(shade_hsh());
}
