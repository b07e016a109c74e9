// The second pass of finishing a view (see composite.wgsl): eye-dome lighting of the grown
// image from the grown depth, one full-screen triangle. Branch-free on purpose (Mesa 22.3's
// llvmpipe leaks memory on every draw of shaders with much code under a branch).

struct Composite {
    // unused (xy); EDL strength; EDL radius (px)
    params: vec4<f32>,
    // background rgb, 1 when the projection is orthographic
    background: vec4<f32>,
    // splat size n in pixels (1: as drawn), 1 when round
    dilate: vec4<f32>,
};

@group(0) @binding(0) var grown_colour: texture_2d<f32>;
@group(0) @binding(1) var grown_depth: texture_2d<f32>;
@group(0) @binding(2) var<uniform> edl: Composite;

// Reverse-Z depth → a value that grows with distance, in log units.
fn log_distance(d: f32) -> f32 {
    return select(-log2(d), log2(2.0 - d), edl.background.w > 0.5);
}

// How much a neighbour at `q` darkens a point at log distance `centre`.
fn edl_response(centre: f32, q: vec2<i32>, size: vec2<i32>) -> f32 {
    let dn = textureLoad(grown_depth, clamp(q, vec2<i32>(0), size - vec2<i32>(1)), 0).r;
    return select(max(0.0, centre - log_distance(dn)), 1.0, dn <= 0.0);
}

@fragment
fn fs_edl(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let size = vec2<i32>(textureDimensions(grown_colour));
    let p = clamp(vec2<i32>(frag.xy), vec2<i32>(0), size - vec2<i32>(1));
    let c = textureLoad(grown_colour, p, 0);
    let d = textureLoad(grown_depth, p, 0).r;
    // Neighbours one splat away, so a point's own splat does not shade it.
    let r = i32(edl.params.w) * max(1, i32(edl.dilate.x));
    let centre = log_distance(d);
    let response = edl_response(centre, p + vec2<i32>(r, 0), size)
        + edl_response(centre, p - vec2<i32>(r, 0), size)
        + edl_response(centre, p + vec2<i32>(0, r), size)
        + edl_response(centre, p - vec2<i32>(0, r), size);
    let strength = edl.params.z;
    let shade = select(1.0, exp(-response * strength), strength > 0.0 && d > 0.0);
    return vec4<f32>(c.rgb * shade, c.a);
}

@vertex
fn vs_fullscreen(@builtin(vertex_index) vi: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((vi << 1u) & 2u), f32(vi & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}
