#version 330 core
// Dual-quaternion skinning of the hand mesh (CPU reference: vhand_live/render/skinning.py).

const int NUM_NODES = 22;

uniform vec4 u_dq_real[NUM_NODES];
uniform vec4 u_dq_dual[NUM_NODES];
uniform mat4 u_view;        // world -> OpenGL eye (RUB)
uniform mat4 u_projection;  // eye -> clip, with the readback flip folded in when offscreen
uniform float u_point_size;
uniform int u_use_part_colors;    // 0 = skin colour, 1 = per-part palette
uniform vec3 u_skin_color;        // linear RGB
uniform vec3 u_nail_color;        // linear RGB
uniform vec3 u_part_colors[18];

in vec3 in_position;
in vec3 in_normal;
in vec4 in_joints;
in vec4 in_weights;
in float in_label;
in float in_nail;

out vec3 v_eye_position;
out vec3 v_eye_normal;
out vec3 v_base_color;
out float v_nail;
flat out int v_label;

vec3 rotate(vec4 q, vec3 v) {
    vec3 c = cross(q.yzw, v);
    return v + 2.0 * q.x * c + 2.0 * cross(q.yzw, c);
}

void main() {
    ivec4 j = ivec4(in_joints + 0.5);
    vec4 pivot = u_dq_real[j.x];
    vec4 real = vec4(0.0);
    vec4 dual = vec4(0.0);
    for (int i = 0; i < 4; ++i) {
        vec4 r = u_dq_real[j[i]];
        float w = in_weights[i] * (dot(r, pivot) < 0.0 ? -1.0 : 1.0);
        real += w * r;
        dual += w * u_dq_dual[j[i]];
    }
    float n = length(real);
    real /= n;
    dual /= n;
    vec3 t = 2.0 * (real.x * dual.yzw - dual.x * real.yzw + cross(real.yzw, dual.yzw));
    vec3 world = rotate(real, in_position) + t;
    vec3 normal = rotate(real, in_normal);

    vec4 eye = u_view * vec4(world, 1.0);
    v_eye_position = eye.xyz;
    v_eye_normal = mat3(u_view) * normal;
    v_label = int(in_label + 0.5);
    // colour per vertex: the fragment shader is the renderer's hot spot on a CPU rasteriser
    v_nail = u_use_part_colors == 1 ? 0.0 : in_nail;
    vec3 base = u_use_part_colors == 1 ? u_part_colors[v_label] : u_skin_color;
    v_base_color = mix(base, u_nail_color, v_nail);
    gl_PointSize = u_point_size;
    gl_Position = u_projection * eye;
}
