// Shared by every pass that draws in 3-D: the per-view uniform.
// Written by `gpu::FrameUniform` (same field order, 16-byte aligned).
struct Frame {
    view_proj: mat4x4<f32>,
    // width, height (physical pixels), 1/width, 1/height
    viewport: vec4<f32>,
    // sensor position (xyz, about the render origin); w: pixels per metre at clip w = 1
    sensor: vec4<f32>,
    // size (px or m), 1 = size in metres, min px, max px
    point: vec4<f32>,
    // colour mode, flags (1 round, 2 has rgb, 4 hide moving), hidden-sensor mask, unused
    mode: vec4<u32>,
    // ramp min, ramp max, unused, unused
    range: vec4<f32>,
    // solid colour (rgb) and alpha
    solid: vec4<f32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
