#version 330 core
// Test harness: one function of models.glsl / colour.glsl / lights.glsl per pixel, chosen by a TWIN_<NAME>
// define, on coefficients and light vectors read from float textures; x (or xyz) of the output.

#include "models.glsl"
#include "colour.glsl"
#include "lights.glsl"

in vec2 v_uv;
out vec4 frag_colour;

uniform sampler2D coef0;    // four coefficients per pixel
uniform sampler2D coef1;    // two more (xy), for the six-coefficient functions
uniform sampler2D light;    // (lu, lv, lz) per pixel
uniform float u_softness;   // shadow_mask_value
uniform bool u_stereographic;  // shadow_mask_value, specular_value, global_value
uniform float u_lowest;     // within_fit

void main() {
    vec4 a = texture(coef0, v_uv);
    vec2 b = texture(coef1, v_uv).xy;
    vec3 l = texture(light, v_uv).xyz;
    vec4 r = vec4(0.0);
#if defined(TWIN_PTM_VALUE)
    r.x = ptm_value(a, b, l.x, l.y);
#elif defined(TWIN_SHADOW_MASK_VALUE)
    r.x = shadow_mask_value(a, b, light_coords(l, u_stereographic), u_softness);
#elif defined(TWIN_DIRECT_VALUE)
    r.x = direct_value(a.xyz, l.x, l.y, l.z);
#elif defined(TWIN_SPECULAR_VALUE)
    r.x = specular_value(a, light_coords(l, u_stereographic));
#elif defined(TWIN_GLOBAL_VALUE)
    r.x = global_value(a, b, light_coords(l, u_stereographic));
#elif defined(TWIN_CBM_NORMALS)
    r.xyz = cbm_normals(a.xyz);
#elif defined(TWIN_PTM_NORMALS)
    r.xyz = ptm_normals(a, b);
#elif defined(TWIN_NORMALS_RGB)
    r.xyz = normals_rgb(a.xyz);
#elif defined(TWIN_SRGB_TO_LINEAR)
    r.xyz = srgb_to_linear(a.xyz);
#elif defined(TWIN_LINEAR_TO_SRGB)
    r.xyz = linear_to_srgb(a.xyz);
#elif defined(TWIN_HSH_WEIGHTS)
    vec4 h[4];
    hsh_weights(l, h);
    r = h[HSH_GROUP];
#elif defined(TWIN_DIRECT_HSH_VALUE) || defined(TWIN_HSH_NORMALS)
    vec4 c[4] = vec4[4](vec4(0.0), vec4(0.0), vec4(0.0), vec4(0.0));
    c[HSH_GROUP] = a;  // terms 4 HSH_GROUP .. + 3; both functions are linear in the terms
#if defined(TWIN_DIRECT_HSH_VALUE)
    r.x = direct_hsh_value(c, l);
#else
    // colours from the light texture; the flag is the sRGB decoding here
    r.xyz = hsh_normals(c, l, texture(coef1, v_uv).xyz, u_stereographic);
#endif
#elif defined(TWIN_WITHIN_FIT)
    r = within_fit(l, u_lowest);
#elif defined(TWIN_HEAT_VALUE)
    r.xyz = heat_value(a.x);
#else
#error "define one TWIN_<function>"
#endif
    frag_colour = r;
}
