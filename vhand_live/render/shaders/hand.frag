#version 330 core
// Skin shading plus the metric depth and the part label, which rides in the colour's alpha
// offscreen (one render target fewer to write and one read gives colour and mask). Lights are
// fixed to the camera (eye-space directions), so every view is lit.
//
// The `fast` preset stays lean on purpose (on llvmpipe the fragment stage is most of a frame's
// cost): one wrapped diffuse term per light and a Blinn specular. The `quality` preset adds
// a per-channel wrap (red light travels farthest under the skin, so the terminator of real skin
// is soft and reddish: a cheap subsurface approximation), the per-vertex ambient occlusion, and
// procedural skin detail: flexion creases at the finger joints, the three main palm lines and
// nail beds.

const int MAX_LIGHTS = 4;

uniform int u_lighting;           // 0 = Phong, 1 = base colour with diffuse only
// NUM_LIGHTS (1..MAX_LIGHTS) and SPECULAR_LIGHTS (bit i: light i has a highlight) are constants
// the renderer defines (one program per set of lights: on llvmpipe a branch on a uniform runs
// both of its sides for every fragment).
uniform vec3 u_light_dir[MAX_LIGHTS];   // eye-space directions toward the lights
uniform vec3 u_light_rgb[MAX_LIGHTS];   // linear radiance (colour x intensity)
uniform float u_light_spec[MAX_LIGHTS]; // how much of a light shows as a highlight
uniform vec3 u_ambient_rgb;
uniform float u_specular;
uniform float u_shininess;
uniform int u_label_in_alpha;     // 1: alpha = part label / 255 (offscreen); 0: alpha = 1
uniform int u_subsurface;         // 1: per-channel wrap (quality)
// SKIN_DETAIL (1: creases, palm lines, nail beds; quality) is defined by the renderer, which
// compiles one program per value: on llvmpipe a branch on a uniform still runs both sides.
uniform vec2 u_hand_size_m;       // hand length, breadth: the palm-line coordinates' scale

in vec3 v_eye_position;
in vec3 v_eye_normal;
in vec3 v_base_color;
in float v_nail;
in float v_occlusion;
in vec4 v_detail;
in float v_palmar;
flat in int v_label;
uniform int u_label_offset;       // added to the label: 0, or the left hand's offset of a pair

layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth_m;

float line_profile(float distance_m, float half_width_m) {
    float x = distance_m / half_width_m;
    return exp(-x * x);
}

// How deep in a fold this point of the skin lies, 0..1.
float skin_folds() {
    float fold = 0.0;
    float segment_m = v_detail.y;
    if (segment_m > 0.0) {
        // flexion creases: a deep one at the joint and a fainter one beside it, palm side only;
        // fine wrinkles over the knuckles on the back
        float from_joint_m = abs(v_detail.x - floor(v_detail.x + 0.5)) * segment_m;
        float palm_side = smoothstep(0.2, 0.7, v_palmar);
        fold += palm_side * (line_profile(from_joint_m, 0.0007)
                             + 0.6 * line_profile(from_joint_m - 0.0026, 0.0005));
        float knuckle = (1.0 - palm_side) * exp(-from_joint_m / 0.004);
        float ripple = sin(from_joint_m * 3500.0);
        fold += 0.25 * knuckle * ripple * ripple;
        // none at the chain's first joint (a finger's MCP, the thumb's CMC): its skin is the
        // palm's (label 1, no digit coordinate), so a crease there would end at the mesh's
        // triangle edges, a saw-tooth seam; the thumb's CMC has no skin crease at all
        fold *= smoothstep(0.3, 0.5, v_detail.x);
    } else if (v_label == 1 && v_palmar > 0.3) {
        // palm lines in the palm frame: x radial (breadth), y distal (length) from the wrist
        vec2 p = v_detail.zw * u_hand_size_m.yx;   // metres
        float hl = u_hand_size_m.x;
        float hb = u_hand_size_m.y;
        float u = v_detail.z;
        // distal transverse crease, from the ulnar edge to between index and middle
        float heart = p.y - hl * (0.385 + 0.05 * (u + 0.45) + 0.04 * (u + 0.45) * (u + 0.45));
        fold += line_profile(heart, 0.0008) * smoothstep(-0.52, -0.42, u) * (1.0 - smoothstep(0.02, 0.12, u));
        // proximal transverse crease, from the radial edge obliquely across
        float head = p.y - hl * (0.33 + 0.06 * u);
        fold += line_profile(head, 0.0007) * smoothstep(-0.35, -0.2, u) * (1.0 - smoothstep(0.4, 0.5, u));
        // thenar crease: an arc around the ball of the thumb
        vec2 centre = vec2(0.5 * hb, 0.12 * hl);
        float thenar = length(p - centre) - 0.36 * hb;
        float on_arc = (1.0 - smoothstep(0.25 * hb, 0.45 * hb, p.x)) * smoothstep(0.05 * hl, 0.1 * hl, p.y)
                       * (1.0 - smoothstep(0.3 * hl, 0.36 * hl, p.y));
        fold += 0.8 * line_profile(thenar, 0.0008) * on_arc;
    }
    return clamp(fold, 0.0, 1.0) * v_palmar * (1.0 - v_nail) + (1.0 - v_palmar) * clamp(fold, 0.0, 0.3);
}

// The part label of this fragment. Labels are flat per triangle, so a border between two
// parts would follow the mesh's edges (a saw-tooth); inside a digit the border is instead drawn
// where the chain coordinate (continuous along the digit's bones, whole at each joint) crosses
// the joint, a smooth line through the triangles.
int part_label() {
    if (v_label < 2 || v_label > 16 || v_detail.y <= 0.0) return v_label;
    int digit = (v_label - 2) / 3;
    int bone = clamp(int(floor(v_detail.x)), 0, 2);
    return 2 + 3 * digit + bone;
}

vec3 diffuse(vec3 n, vec3 l) {
    float ndl = dot(n, l);
    if (u_subsurface == 1) {
        const vec3 wrap = vec3(0.55, 0.33, 0.25);
        return max((vec3(ndl) + wrap) / (1.0 + wrap), vec3(0.0));
    }
    const float wrap = 0.35;
    return vec3(max((ndl + wrap) * (1.0 / (1.0 + wrap)), 0.0));
}

void main() {
    vec3 n = normalize(v_eye_normal);
    if (!gl_FrontFacing) n = -n;   // wireframe and points show inner sides too
    vec3 base = v_base_color;
#if SKIN_DETAIL
    {
        float fold = skin_folds();
        // a fold is darker and a little redder than the skin around it
        base *= mix(vec3(1.0), vec3(0.62, 0.5, 0.5), fold);
        // the nail bed shows pink through the nail, the free edge is paler
        base = mix(base, base * vec3(1.05, 0.88, 0.88), smoothstep(0.2, 0.8, v_nail) * (1.0 - smoothstep(0.9, 1.0, v_nail)));
    }
#endif
    vec3 color;
    if (u_lighting == 0) {
        vec3 lit = u_ambient_rgb * v_occlusion;
        vec3 highlight = vec3(0.0);
        vec3 view = normalize(-v_eye_position);
        for (int i = 0; i < NUM_LIGHTS; ++i) {
            lit += u_light_rgb[i] * diffuse(n, u_light_dir[i]) * mix(1.0, v_occlusion, 0.5);
            if (((SPECULAR_LIGHTS >> i) & 1) != 0) {
                vec3 h = normalize(u_light_dir[i] + view);
                float spec = pow(max(dot(n, h), 0.0), u_shininess * (1.0 + 3.0 * v_nail));
                highlight += u_light_spec[i] * u_light_rgb[i] * (1.0 / 0.75) * spec;
            }
        }
        color = base * lit + u_specular * (1.0 + 2.0 * v_nail) * highlight * v_occlusion;
    } else {
        color = base * (0.15 + 0.85 * diffuse(n, u_light_dir[0]).g);
    }
    float alpha = u_label_in_alpha == 1 ? float(part_label()) * (1.0 / 255.0) : 1.0;
    out_color = vec4(pow(clamp(color, 0.0, 1.0), vec3(1.0 / 2.2)), alpha);
    out_depth_m = -v_eye_position.z;
    if (u_label_in_alpha == 1) out_color.a += float(u_label_offset) * (1.0 / 255.0);
}
