// The enhancement views' per-fragment shading (ENHANCE_SPECULAR, ENHANCE_DIFFUSE_GAIN variants of
// ptm.glsl and cbm.glsl); parameters as uniforms (cbm.fitting.models.enhance.EnhanceParams).

#include "surface.glsl"
#include "enhance.glsl"

uniform float u_kd;        // specular enhancement: diffuse weight
uniform float u_ks;        // specular enhancement: specular weight
uniform float u_exponent;  // specular enhancement: Blinn-Phong exponent
uniform float u_gain;      // diffuse gain g

// What the specular enhancement shades: the normal and the albedo at it.
struct SpecularSurface {
    vec3 n;
    vec3 albedo;
};

// Add one light, l in the tangent frame, to the specular-enhancement sum.
void specular_enhance_light(SpecularSurface f, int i, vec3 l, vec3 rgb, inout vec3 sum) {
    if (l.z <= 0.0) return;  // lights at or below the surface plane contribute nothing
    sum += rgb * specular_enhance_value(f.n, l, f.albedo, u_kd, u_ks, u_exponent);
}

// Sum over lights of colour * specular_enhance_value (cbm.fitting.models.enhance.render_enhanced).
vec3 specular_enhance(vec3 n, vec3 albedo) {
    mat3 tbn = tangent_frame();
    vec3 sum = vec3(0.0);
    SUM_LIGHTS(specular_enhance_light, SpecularSurface(n, albedo), sum, tbn);
    return sum;
}
