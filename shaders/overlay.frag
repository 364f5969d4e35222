#version 330 core
// The viewer's IC view (cbm.viewer.app.ComponentOverlay): the one-channel float texture u_grey drawn as
// grey over the view rectangle, drawn with screen.vert; u_origin and u_size are the viewport's.

uniform sampler2D u_grey;  // the view rectangle's size; row 0 at the bottom (GL order)
uniform ivec2 u_origin;    // lower-left corner of the view rectangle in the framebuffer
uniform ivec2 u_size;      // its width and height in pixels

out vec4 frag_colour;

void main() {
    vec2 uv = (gl_FragCoord.xy - vec2(u_origin)) / vec2(u_size);
    float g = texture(u_grey, uv).r;
    frag_colour = vec4(g, g, g, 1.0);
}
