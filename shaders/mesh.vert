#version 330 core
// Mesh vertices in world space (meshes are normalised on load): position, tangent frame, UV.

in vec3 in_position;
in vec3 in_normal;
in vec3 in_tangent;    // dP/du
in vec3 in_bitangent;  // dP/dv
in vec2 in_uv;

uniform mat4 u_view_projection;

out vec2 v_uv;
out vec3 v_world;
out vec3 v_normal;
out vec3 v_tangent;
out vec3 v_bitangent;

void main() {
    v_uv = in_uv;
    v_world = in_position;
    v_normal = in_normal;
    v_tangent = in_tangent;
    v_bitangent = in_bitangent;
    gl_Position = u_view_projection * vec4(in_position, 1.0);
}
