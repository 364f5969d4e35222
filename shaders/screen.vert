#version 330 core
// One triangle covering the viewport (image passes such as unsharp.frag); no vertex buffers.

void main() {
    vec2 p = vec2((gl_VertexID << 1) & 2, gl_VertexID & 2);  // (0, 0), (2, 0), (0, 2)
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
