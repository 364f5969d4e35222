#version 330 core
// A picture drawn over the view rectangle with screen.vert (cbm.viewer.component_overlay: the IC view, a
// one-channel texture swizzled to grey; cbm.viewer.view_cache: the last rendered view, RGB). u_origin and
// u_size are the viewport's. Numpy twin: the texture itself (a copy, texel for pixel).

uniform sampler2D u_image; // the view rectangle's size; row 0 at the bottom (GL order)
uniform ivec2 u_origin;    // lower-left corner of the view rectangle in the framebuffer
uniform ivec2 u_size;      // its width and height in pixels

out vec4 frag_colour;

void main() {
    vec2 uv = (gl_FragCoord.xy - vec2(u_origin)) / vec2(u_size);
    frag_colour = vec4(texture(u_image, uv).rgb, 1.0);
}
