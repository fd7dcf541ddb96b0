#version 330 core
// Multisample resolve that keeps the ground truth exact while the colour is anti-aliased.
//
// Colour: the mean of the samples in linear light (averaging sRGB values darkens edges).
// Part label and metric depth are never averaged (a mean of two labels is a third part, a mean
// of hand and background depth is a point in mid-air): a pixel belongs to the hand when at
// least half its samples do, and then takes the label and depth of its nearest sample, so mask
// and depth agree pixel for pixel (Renderer.depth_at reads this depth after a multisampled
// render).
//
// Most pixels are covered by one fragment (inside the hand, or background): all samples hold
// the same values, which are their resolve. On llvmpipe both sides of a branch run for every
// pixel, so the full resolve is a second pass over the pixels that need it: pass 1 writes
// every pixel's first sample and marks, in the z-buffer, the pixels whose samples differ (z 1;
// the others z 0); pass 2 is drawn at z 0.5 with the depth test "<", so only marked pixels
// pass, and the rasteriser skips the shader for every 4x4 block with none of them.
//
// The renderer defines SAMPLES (one program per sample count) and PASS (1 or 2).
uniform sampler2DMS u_color;
uniform sampler2DMS u_depth_m;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth_m;

void main() {
    ivec2 p = ivec2(gl_FragCoord.xy);
#if PASS == 1
    vec4 first = texelFetch(u_color, p, 0);
    bool uniform_pixel = true;
    for (int i = 1; i < SAMPLES; ++i) {
        uniform_pixel = uniform_pixel && texelFetch(u_color, p, i) == first;
    }
    out_color = first;
    out_depth_m = texelFetch(u_depth_m, p, 0).r;
    gl_FragDepth = uniform_pixel ? 0.0 : 1.0;
#else
    vec3 linear = vec3(0.0);
    int on_hand = 0;
    float nearest_m = 1e30;
    float label = 0.0;
    for (int i = 0; i < SAMPLES; ++i) {
        vec4 c = texelFetch(u_color, p, i);
        linear += pow(c.rgb, vec3(2.2));
        float d = texelFetch(u_depth_m, p, i).r;
        if (d > 0.0) {
            on_hand += 1;
            if (d < nearest_m) {
                nearest_m = d;
                label = c.a;
            }
        }
    }
    bool hand = 2 * on_hand >= SAMPLES && on_hand > 0;
    out_color = vec4(pow(linear / float(SAMPLES), vec3(1.0 / 2.2)), hand ? label : 0.0);
    out_depth_m = hand ? nearest_m : 0.0;
#endif
}
