// The two models split and diff compare: LEFT_<MODEL> and RIGHT_<MODEL> (PTM, CBM, HSH, RBF) pick
// shade_left() and shade_right().  The shared includes come first, so that a model's own include,
// inside a block its defines switch off, never holds the only copy of one.

#include "surface.glsl"
#include "models.glsl"
#include "enhance_shading.glsl"

#if defined(LEFT_PTM) || defined(RIGHT_PTM)
#include "ptm.glsl"
#endif
#if defined(LEFT_CBM) || defined(RIGHT_CBM)
#include "cbm.glsl"
#endif
#if defined(LEFT_HSH) || defined(RIGHT_HSH)
#include "hsh.glsl"
#endif
#if defined(LEFT_RBF) || defined(RIGHT_RBF)
#include "rbf.glsl"
#endif

vec3 shade_left() {
#if defined(LEFT_PTM)
    return shade_ptm();
#elif defined(LEFT_CBM)
    return shade_cbm();
#elif defined(LEFT_HSH)
    return shade_hsh();
#elif defined(LEFT_RBF)
    return shade_rbf();
#else
#error "define one LEFT_<model>"
#endif
}

vec3 shade_right() {
#if defined(RIGHT_PTM)
    return shade_ptm();
#elif defined(RIGHT_CBM)
    return shade_cbm();
#elif defined(RIGHT_HSH)
    return shade_hsh();
#elif defined(RIGHT_RBF)
    return shade_rbf();
#else
#error "define one RIGHT_<model>"
#endif
}
