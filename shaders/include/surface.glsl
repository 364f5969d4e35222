// What every fragment program shares: the interpolated surface from mesh.vert, its tangent frame,
// the lights, texel fetches and the output encoding.

#include "lights.glsl"
#include "colour.glsl"

in vec2 v_uv;
in vec3 v_world;
in vec3 v_normal;
in vec3 v_tangent;
in vec3 v_bitangent;

out vec4 frag_colour;

uniform float u_exposure;     // multiplies linear radiance before encoding
uniform bool u_display_srgb;  // display values are sRGB (else linear), the capture's colour space
uniform bool u_encode;        // write display values (8-bit output); false: raw linear radiance

// The plane's uv -> the bound textures' uv: (offset, scale); the identity but while a region of a big
// model is drawn from its finer tiles (cbm.viewer.paging.Detail.uv_transform)
uniform vec4 u_uv_region;  // the renderer sets (0, 0, 1, 1) unless a detail region is drawn

// The coefficient texel of this fragment.  QUANTISED_TEXELS: the textures hold a web folder's stored
// units (cbm.web.planes), and texel(s) is the dequantising fetch each texture's name is defined as
// (<model>_textures.glsl).
#if defined(QUANTISED_TEXELS)
#define texel(s) s(v_uv * u_uv_region.zw + u_uv_region.xy)
#else
vec4 texel(sampler2D s) {
    return texture(s, v_uv * u_uv_region.zw + u_uv_region.xy);
}
#endif

// Orthonormal (T, B, N) frame of the fragment: T along +u, B along +v (the image's x right and
// y top), N the outward normal (flipped on back faces).  B keeps the mesh's handedness.
mat3 tangent_frame() {
    vec3 n = normalize(gl_FrontFacing ? v_normal : -v_normal);
    vec3 t = normalize(v_tangent - n * dot(n, v_tangent));
    vec3 b = cross(n, t);
    return mat3(t, dot(b, v_bitangent) < 0.0 ? -b : b, n);
}

// Write linear radiance: exposure, then the display encoding unless raw output is wanted.  A normal
// map (COMPONENT_NORMALS: RGB = (n + 1) / 2) is a colour as it is, as RTIViewer shows it and a
// normal map file stores it: neither exposed nor encoded.
void write_radiance(vec3 linear) {
#if defined(COMPONENT_NORMALS)
    frag_colour = vec4(linear, 1.0);
#else
    vec3 v = linear * u_exposure;
    frag_colour = vec4(u_encode ? encode(v, u_display_srgb) : v, 1.0);
#endif
}

// Write a value that is already a display colour (divider lines, heat maps).
void write_display(vec3 display) {
    frag_colour = vec4(display, 1.0);
}
