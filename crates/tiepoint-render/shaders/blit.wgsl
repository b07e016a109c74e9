// Puts a view's finished image (splats and eye-dome lighting done by composite.wgsl when the
// view last changed) on the screen: a copy, drawn on every repaint of the window.

struct Blit {
    // top-left of the view in the destination, physical pixels (xy); zw unused
    origin: vec4<f32>,
};

@group(0) @binding(0) var finished: texture_2d<f32>;
@group(0) @binding(1) var<uniform> blit: Blit;

@vertex
fn vs_fullscreen(@builtin(vertex_index) vi: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((vi << 1u) & 2u), f32(vi & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}

@fragment
fn fs_blit(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let size = vec2<i32>(textureDimensions(finished));
    let p = clamp(vec2<i32>(frag.xy - blit.origin.xy), vec2<i32>(0), size - vec2<i32>(1));
    return textureLoad(finished, p, 0);
}
