// Puts the rendered view on the screen (or an offscreen image): one full-screen triangle
// reading the colour target, with optional eye-dome lighting from the depth target.

struct Composite {
    // top-left of the view in the destination, physical pixels; EDL strength; EDL radius (px)
    params: vec4<f32>,
    // background rgb, 1 when the projection is orthographic
    background: vec4<f32>,
};

@group(0) @binding(0) var colour_tex: texture_2d<f32>;
@group(0) @binding(1) var depth_tex: texture_depth_2d;
@group(0) @binding(2) var<uniform> composite: Composite;

@vertex
fn vs_fullscreen(@builtin(vertex_index) vi: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((vi << 1u) & 2u), f32(vi & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}

// Reverse-Z depth → a value that grows with distance, in log units (0 = background).
fn log_distance(d: f32) -> f32 {
    if composite.background.w > 0.5 {
        return log2(2.0 - d);
    }
    return -log2(d);
}

@fragment
fn fs_composite(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let size = vec2<i32>(textureDimensions(colour_tex));
    let xy = vec2<i32>(frag.xy - composite.params.xy);
    let p = clamp(xy, vec2<i32>(0), size - vec2<i32>(1));
    let c = textureLoad(colour_tex, p, 0);
    let strength = composite.params.z;
    let d = textureLoad(depth_tex, p, 0);
    if strength <= 0.0 || d <= 0.0 {
        return c;
    }
    let r = i32(composite.params.w);
    let centre = log_distance(d);
    var response = 0.0;
    let offsets = array<vec2<i32>, 4>(vec2<i32>(1, 0), vec2<i32>(-1, 0), vec2<i32>(0, 1), vec2<i32>(0, -1));
    for (var k = 0; k < 4; k++) {
        let q = clamp(p + offsets[k] * r, vec2<i32>(0), size - vec2<i32>(1));
        let dn = textureLoad(depth_tex, q, 0);
        if dn <= 0.0 {
            response += 1.0;
        } else {
            response += max(0.0, centre - log_distance(dn));
        }
    }
    let shade = exp(-response * 0.25 * strength * 4.0);
    return vec4<f32>(c.rgb * shade, c.a);
}
