#version 330 core
// One model relit, or one of its components or enhancement views: the model LEFT_<MODEL> names
// (its kind's include and shade_<name>(), through the generated pair.glsl); the numpy twin is
// cbm.fitting.models.reference.render.

#include "pair.glsl"

void main() {
    write_radiance(shade_left());
}
