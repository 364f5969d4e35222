#version 330 core
// RBF relighting (cbm.fitting.models.reference.render_rbf).

#include "rbf.glsl"

void main() {
    write_radiance(shade_rbf());
}
