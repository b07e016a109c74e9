// Puts the rendered view on the screen (or an offscreen image): one full-screen triangle
// reading the colour target, with optional eye-dome lighting from the depth target.
//
// Small points are drawn as 1 px points and grown here ("dilated"): each pixel takes the
// front-most point whose n × n splat covers it. On a CPU rasterizer that costs a fraction
// of drawing two triangles per point, and occlusion stays right (nearest depth wins).

struct Composite {
    // top-left of the view in the destination, physical pixels; EDL strength; EDL radius (px)
    params: vec4<f32>,
    // background rgb, 1 when the projection is orthographic
    background: vec4<f32>,
    // splat size n in pixels (1: as drawn), 1 when round
    dilate: vec4<f32>,
};

struct Splat {
    depth: f32,
    at: vec2<i32>,
};

// The front-most point whose splat covers p (depth 0 when none: background or a line).
fn splat_at(p: vec2<i32>, size: vec2<i32>) -> Splat {
    let n = i32(composite.dilate.x);
    var best = Splat(0.0, p);
    if n <= 1 {
        if all(p >= vec2<i32>(0)) && all(p < size) {
            best.depth = textureLoad(depth_tex, p, 0);
        }
        return best;
    }
    // A point at q covers q + o for o in [-(n-1)/2, n/2]; its centre is at +0.5 for even n.
    let centre = select(0.0, 0.5, n % 2 == 0);
    let r2 = f32(n * n) * 0.25 + 0.01;
    for (var dy = -(n / 2); dy <= (n - 1) / 2; dy++) {
        for (var dx = -(n / 2); dx <= (n - 1) / 2; dx++) {
            let q = p + vec2<i32>(dx, dy);
            if any(q < vec2<i32>(0)) || any(q >= size) {
                continue;
            }
            if composite.dilate.y > 0.5 {
                let o = vec2<f32>(f32(-dx), f32(-dy)) - vec2<f32>(centre);
                if dot(o, o) > r2 {
                    continue;
                }
            }
            let d = textureLoad(depth_tex, q, 0);
            if d > best.depth {
                best = Splat(d, q);
            }
        }
    }
    return best;
}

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
    let s = splat_at(p, size);
    if s.depth <= 0.0 {
        return textureLoad(colour_tex, p, 0);
    }
    let c = textureLoad(colour_tex, s.at, 0);
    let strength = composite.params.z;
    if strength <= 0.0 {
        return c;
    }
    // Neighbours one splat away, so a point's own splat does not shade it.
    let r = i32(composite.params.w) * max(1, i32(composite.dilate.x));
    let centre = log_distance(s.depth);
    var response = 0.0;
    let offsets = array<vec2<i32>, 4>(vec2<i32>(1, 0), vec2<i32>(-1, 0), vec2<i32>(0, 1), vec2<i32>(0, -1));
    for (var k = 0; k < 4; k++) {
        let q = clamp(p + offsets[k] * r, vec2<i32>(0), size - vec2<i32>(1));
        let dn = splat_at(q, size).depth;
        if dn <= 0.0 {
            response += 1.0;
        } else {
            response += max(0.0, centre - log_distance(dn));
        }
    }
    let shade = exp(-response * 0.25 * strength * 4.0);
    return vec4<f32>(c.rgb * shade, c.a);
}
