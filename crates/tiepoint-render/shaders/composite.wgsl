// Finishes the rendered view in two full-screen passes (this file and edl.wgsl), each one
// triangle:
// 1. `fs_splat` grows small points: they are drawn as 1 px points, and each pixel takes the
//    front-most point whose n × n splat covers it. On a CPU rasterizer that costs a fraction
//    of drawing two triangles per point, and occlusion stays right (nearest depth wins).
// 2. `fs_edl` shades the grown image with eye-dome lighting from the grown depth.
// Two passes rather than one: the EDL needs the grown depth at four neighbours, which one
// pass had to grow again for each (five n × n searches a pixel instead of one) — and that
// shader made Mesa 22.3's llvmpipe (lavapipe) leak about 1 MB of memory on every draw
// (issue 24, item 10). Keep the branches here small: the same driver leaks when a branch
// holds much code.

struct Composite {
    // unused (xy); EDL strength; EDL radius (px)
    params: vec4<f32>,
    // background rgb, 1 when the projection is orthographic
    background: vec4<f32>,
    // splat size n in pixels (1: as drawn), 1 when round
    dilate: vec4<f32>,
};

@group(0) @binding(0) var colour_tex: texture_2d<f32>;
// The depth target read as an unfilterable float texture (WebGPU allows it for depth32float),
// not as texture_depth_2d: OpenGL's shading language cannot textureLoad a depth texture.
@group(0) @binding(1) var depth_tex: texture_2d<f32>;
@group(0) @binding(2) var<uniform> composite: Composite;

@vertex
fn vs_fullscreen(@builtin(vertex_index) vi: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((vi << 1u) & 2u), f32(vi & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}

struct Grown {
    @location(0) colour: vec4<f32>,
    // reverse-Z depth of the covering point; 0 for background or a line
    @location(1) depth: f32,
};

@fragment
fn fs_splat(@builtin(position) frag: vec4<f32>) -> Grown {
    let size = vec2<i32>(textureDimensions(colour_tex));
    let p = clamp(vec2<i32>(frag.xy), vec2<i32>(0), size - vec2<i32>(1));
    let n = max(i32(composite.dilate.x), 1);
    // A point at q covers q + o for o in [-(n-1)/2, n/2]; its centre is at +0.5 for even n.
    let centre = select(0.0, 0.5, n % 2 == 0);
    let r2 = f32(n * n) * 0.25 + 0.01;
    let round = composite.dilate.y > 0.5;
    var depth = 0.0;
    var at = p;
    for (var dy = -(n / 2); dy <= (n - 1) / 2; dy++) {
        for (var dx = -(n / 2); dx <= (n - 1) / 2; dx++) {
            let q = p + vec2<i32>(dx, dy);
            let o = vec2<f32>(f32(-dx), f32(-dy)) - vec2<f32>(centre);
            let inside = all(q >= vec2<i32>(0)) && all(q < size) && (!round || dot(o, o) <= r2);
            let d = textureLoad(depth_tex, clamp(q, vec2<i32>(0), size - vec2<i32>(1)), 0).r;
            let nearer = inside && d > depth;
            depth = select(depth, d, nearer);
            at = select(at, q, nearer);
        }
    }
    return Grown(textureLoad(colour_tex, at, 0), depth);
}
