#version 330 core
// Dual-quaternion skinning of the hand mesh (CPU reference: vhand_live/render/skinning.py),
// plus, in the quality preset, an ambient-occlusion term per vertex and per pose.
//
// Run once per pose through transform feedback (no rasterisation): the skinned vertices are
// captured into a buffer that every camera's draw then reads (shaders/hand.vert). Skinning in
// each camera's vertex stage repeated this work per view, and on a CPU rasteriser the vertex
// stage runs on the one thread that also bins the triangles.
//
// The occlusion is analytic: each bone of the posed hand is a capsule (the segment between two
// keypoints, with the bone's radius), and the light a capsule hides from a surface point is
// that of the sphere at the capsule's nearest point, (r / d)^2 * cos(theta) for a sphere of
// radius r at distance d whose centre is theta off the normal (the closed form of the
// cosine-weighted visible solid angle of a sphere above the horizon). A point on its own bone
// faces away from that bone's axis, so its own capsule adds nothing. Computed per vertex, not
// per fragment: a CPU rasteriser's cost is in the fragments.

const int NUM_NODES = 22;
const int MAX_CAPSULES = 24;

uniform vec4 u_dq_real[NUM_NODES];
uniform vec4 u_dq_dual[NUM_NODES];
uniform int u_num_capsules;       // 0 = no ambient occlusion
uniform vec4 u_capsule_a[MAX_CAPSULES];  // xyz = one end (world, m), w = radius (m)
uniform vec3 u_capsule_b[MAX_CAPSULES];  // the other end
uniform float u_occlusion_strength;

in vec3 in_position;
in vec3 in_normal;
in vec4 in_joints;
in vec4 in_weights;

// captured (interleaved, in this order) into the skinned-vertex buffer
out vec3 out_world_m;
out vec3 out_world_normal;
out float out_occlusion;

vec3 rotate(vec4 q, vec3 v) {
    vec3 c = cross(q.yzw, v);
    return v + 2.0 * q.x * c + 2.0 * cross(q.yzw, c);
}

float occlusion(vec3 p, vec3 n) {
    float hidden = 0.0;
    for (int i = 0; i < u_num_capsules; ++i) {
        vec3 a = u_capsule_a[i].xyz;
        vec3 ab = u_capsule_b[i] - a;
        float t = clamp(dot(p - a, ab) / max(dot(ab, ab), 1e-12), 0.0, 1.0);
        vec3 to_bone = a + t * ab - p;
        float d2 = max(dot(to_bone, to_bone), 1e-10);
        float r = u_capsule_a[i].w;
        float cos_theta = dot(n, to_bone) * inversesqrt(d2);
        hidden += max(cos_theta, 0.0) * min(r * r / d2, 1.0);
    }
    return clamp(1.0 - u_occlusion_strength * hidden, 0.25, 1.0);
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
    out_world_m = world;
    out_world_normal = normal;
    out_occlusion = u_num_capsules > 0 ? occlusion(world, normalize(normal)) : 1.0;
}
