#version 330 core
// Image unsharp masking (cbm.fitting.models.enhance.unsharp_value), two passes over a rendered image:
// UNSHARP_BLUR_X blurs u_image along x; UNSHARP_COMBINE blurs that (u_blurred_x) along y and
// writes u_image + u_amount * (u_image - blur).  Texel fetches are clamped to the image (edges
// repeated, scipy.ndimage mode "nearest").  MAX_BLUR_RADIUS is injected from cbm.fitting.models.enhance.

uniform sampler2D u_image;      // the render (display values, or linear radiance for float output)
uniform sampler2D u_blurred_x;  // UNSHARP_COMBINE: u_image blurred along x
uniform float u_weights[MAX_BLUR_RADIUS + 1];  // Gaussian weights at offsets 0..u_radius (symmetric)
uniform int u_radius;
uniform float u_amount;
uniform bool u_clamp;           // clip the result to [0, 1] (display values)
uniform ivec2 u_origin;         // lower-left corner of the output rectangle in the framebuffer

out vec4 frag_colour;

vec3 fetch(sampler2D s, ivec2 p) {
    return texelFetch(s, clamp(p, ivec2(0), textureSize(s, 0) - 1), 0).rgb;
}

// sum over k in [-r, r] of w_|k| * s(p + k step)
vec3 blur_1d(sampler2D s, ivec2 p, ivec2 step) {
    vec3 sum = u_weights[0] * fetch(s, p);
    for (int k = 1; k <= u_radius; ++k)
        sum += u_weights[k] * (fetch(s, p - k * step) + fetch(s, p + k * step));
    return sum;
}

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy) - u_origin;
#if defined(UNSHARP_BLUR_X)
    frag_colour = vec4(blur_1d(u_image, p, ivec2(1, 0)), 1.0);
#elif defined(UNSHARP_COMBINE)
    vec3 img = fetch(u_image, p);
    vec3 v = img + u_amount * (img - blur_1d(u_blurred_x, p, ivec2(0, 1)));
    frag_colour = vec4(u_clamp ? clamp(v, 0.0, 1.0) : v, 1.0);
#else
#error "define UNSHARP_BLUR_X or UNSHARP_COMBINE"
#endif
}
