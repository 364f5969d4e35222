// PTM shading of one fragment: chroma * sum over lights of colour * ptm_value (render_ptm).
// Component variant: COMPONENT_NORMALS (the PTM-maximum normals as RGB).

#include "surface.glsl"
#include "models.glsl"
#include "ptm_textures.glsl"

// Add one light, (lu, lv, lz) = l in the tangent frame, to sum.
void ptm_light(vec4 a, vec2 b, vec3 l, vec3 rgb, inout vec3 sum) {
    if (l.z <= 0.0) return;  // lights at or below the surface plane contribute nothing
    sum += rgb * ptm_value(a, b, l.x, l.y);
}

vec3 shade_ptm() {
    vec4 a = texel(ptm_coef0);
    vec2 b = texel(ptm_coef1).xy;
#if defined(COMPONENT_NORMALS)
    return normals_rgb(ptm_normals(a, b));
#else
    mat3 tbn = tangent_frame();
    vec3 sum = vec3(0.0);
    FOR_LIGHTS(i, 0, u_directional_count)
        ptm_light(a, b, directional_in_frame(i, tbn), light_rgb(i), sum);
    FOR_LIGHTS(i, u_directional_count, u_light_count)
        ptm_light(a, b, point_in_frame(i, v_world, tbn), light_rgb(i), sum);
    return texel(ptm_rgb).rgb * sum;
#endif
}
