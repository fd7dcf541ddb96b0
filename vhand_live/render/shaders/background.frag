#version 330 core
// What lies behind the hand: the background image, or one colour, as given (sRGB); part label
// 0, no depth (0 = background). Drawn at the far plane with the depth test always passing, it
// also resets the z-buffer: it is the tile's clear, in the framebuffer the hand is drawn into
// (on llvmpipe, clearing through other framebuffers splits a frame's work at each switch).
uniform sampler2D u_image;
uniform int u_use_image;   // 0: u_rgb everywhere
uniform vec3 u_rgb;
in vec2 v_uv;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth_m;

void main() {
    out_color = vec4(u_use_image == 1 ? texture(u_image, v_uv).rgb : u_rgb, 0.0);
    out_depth_m = 0.0;
}
