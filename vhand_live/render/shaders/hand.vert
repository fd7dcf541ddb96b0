#version 330 core
// One camera's view of the skinned hand: the vertices come already skinned (and their ambient
// occlusion computed) by shaders/skin.vert, once per pose for every camera.

uniform mat4 u_view;        // world -> OpenGL eye (RUB)
uniform mat4 u_projection;  // eye -> clip, with the readback flip folded in when offscreen
uniform float u_point_size;
uniform int u_use_part_colors;    // 0 = skin colour, 1 = per-part palette
uniform vec3 u_skin_color;        // linear RGB
uniform vec3 u_nail_color;        // linear RGB
uniform vec3 u_part_colors[18];
uniform int u_flat_color_on;      // 1: one colour for the whole draw (a sleeve)
uniform vec3 u_flat_color;        // linear RGB

in vec3 in_world_m;          // skinned (shaders/skin.vert)
in vec3 in_world_normal;
in float in_occlusion;
in float in_label;
in float in_nail;
in vec4 in_detail;    // chain coordinate, segment length (m), palm u, palm v
in float in_palmar;   // how much the skin faces the palm side, 0..1

out vec3 v_eye_position;
out vec3 v_eye_normal;
out vec3 v_base_color;
out float v_nail;
out float v_occlusion;
out vec4 v_detail;
out float v_palmar;
flat out int v_label;

void main() {
    vec4 eye = u_view * vec4(in_world_m, 1.0);
    v_eye_position = eye.xyz;
    v_eye_normal = mat3(u_view) * in_world_normal;
    v_label = int(in_label + 0.5);
    // colour per vertex: the fragment shader is the renderer's hot spot on a CPU rasteriser
    v_nail = u_use_part_colors == 1 ? 0.0 : in_nail;
    vec3 base = u_use_part_colors == 1 ? u_part_colors[v_label] : u_skin_color;
    v_base_color = u_flat_color_on == 1 ? u_flat_color : mix(base, u_nail_color, v_nail);
    v_occlusion = in_occlusion;
    v_detail = in_detail;
    v_palmar = in_palmar;
    gl_PointSize = u_point_size;
    gl_Position = u_projection * eye;
}
