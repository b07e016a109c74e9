// Points: screen-aligned quads (6 vertices per point from the vertex index) for any size,
// and a 1 px point-list entry. Both colour a point the way `colour.rs` does on the CPU.

@group(1) @binding(0) var<storage, read> points: array<vec4<f32>>;
@group(1) @binding(1) var<storage, read> rgb: array<u32>;

struct VertexOut {
    @builtin(position) position: vec4<f32>,
    @location(0) colour: vec4<f32>,
    @location(1) corner: vec2<f32>,
};

fn turbo(x_in: f32) -> vec3<f32> {
    let x = clamp(x_in, 0.0, 1.0);
    let x2 = x * x;
    let x3 = x2 * x;
    let x4 = x2 * x2;
    let x5 = x2 * x3;
    let r = 0.13572138 + 4.6153926 * x - 42.660322 * x2 + 132.13108 * x3 - 152.94239 * x4 + 59.28638 * x5;
    let g = 0.09140261 + 2.1941884 * x + 4.8429666 * x2 - 14.185033 * x3 + 4.2772986 * x4 + 2.829566 * x5;
    let b = 0.1066733 + 12.641946 * x - 60.58205 * x2 + 110.36277 * x3 - 89.90311 * x4 + 27.34825 * x5;
    return clamp(vec3<f32>(r, g, b), vec3<f32>(0.0), vec3<f32>(1.0));
}

fn category(k: u32) -> vec3<f32> {
    let h = fract(f32(k) * 0.618034) * 6.0;
    let s = 0.65;
    let v = 0.95;
    let c = v * s;
    let x = c * (1.0 - abs((h % 2.0) - 1.0));
    let m = v - c;
    let sector = u32(h);
    var rgb_out = vec3<f32>(c, 0.0, x);
    if sector == 0u {
        rgb_out = vec3<f32>(c, x, 0.0);
    } else if sector == 1u {
        rgb_out = vec3<f32>(x, c, 0.0);
    } else if sector == 2u {
        rgb_out = vec3<f32>(0.0, c, x);
    } else if sector == 3u {
        rgb_out = vec3<f32>(0.0, x, c);
    } else if sector == 4u {
        rgb_out = vec3<f32>(x, 0.0, c);
    }
    return rgb_out + vec3<f32>(m);
}

// IEEE half float in the low 16 bits → f32 (by hand: unpack2x16float needs a capability
// some adapters lack).
fn half_to_f32(h: u32) -> f32 {
    let e = (h >> 10u) & 31u;
    let m = f32(h & 1023u);
    let s = select(1.0, -1.0, (h & 0x8000u) != 0u);
    if e == 0u {
        return s * m * exp2(-24.0);
    }
    if e == 31u {
        return s * 65504.0;
    }
    return s * (1.0 + m / 1024.0) * exp2(f32(e) - 15.0);
}

fn ramp(v: f32) -> vec3<f32> {
    let span = frame.range.y - frame.range.x;
    var x = 0.5;
    if abs(span) >= 1e-12 {
        x = (v - frame.range.x) / span;
    }
    return turbo(x);
}

// Branch-free on purpose: Mesa 22.3's llvmpipe (lavapipe) leaks memory on every draw of a
// shader that holds much code under a branch (issue 24, item 10), so every colouring is
// computed and the mode picks one with `select`.
fn point_colour(p: vec4<f32>, i: u32) -> vec3<f32> {
    let a = bitcast<u32>(p.w);
    let m = frame.mode.x;
    var v = half_to_f32(a & 0xffffu);
    v = select(v, p.z, m == 2u);
    v = select(v, distance(p.xyz, frame.sensor.xyz), m == 6u);
    var k = (a >> 16u) & 255u;
    k = select(k, (a >> 24u) & 7u, m == 4u);
    k = select(k, (a >> 27u) & 15u, m == 7u);
    let has_rgb = (frame.mode.y & 2u) != 0u;
    var c = frame.solid.rgb;
    c = select(c, ramp(v), m == 1u || m == 2u || m == 6u);
    c = select(c, category(k), m == 3u || m == 4u || m == 7u);
    c = select(c, unpack4x8unorm(rgb[i]).rgb, m == 5u && has_rgb);
    return c;
}

fn hidden(p: vec4<f32>) -> bool {
    let a = bitcast<u32>(p.w);
    let sensor_hidden = (frame.mode.z & (1u << ((a >> 27u) & 15u))) != 0u;
    let moving_hidden = (frame.mode.y & 4u) != 0u && (a >> 31u) != 0u;
    return sensor_hidden || moving_hidden;
}

const CORNERS = array<vec2<f32>, 6>(
    vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
    vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
);

@vertex
fn vs_quad(@builtin(vertex_index) vi: u32) -> VertexOut {
    let i = vi / 6u;
    let p = points[i];
    var out: VertexOut;
    out.corner = CORNERS[vi % 6u];
    if hidden(p) {
        out.position = vec4<f32>(0.0, 0.0, 0.0, 0.0);
        out.colour = vec4<f32>(0.0);
        return out;
    }
    let clip = frame.view_proj * vec4<f32>(p.xyz, 1.0);
    var size = frame.point.x;
    if frame.point.y > 0.5 {
        size = frame.point.x * frame.sensor.w / max(clip.w, 1e-6);
    }
    size = clamp(size, frame.point.z, frame.point.w);
    // Half the size in pixels, in clip units: 2 / width per pixel.
    let offset = out.corner * size * frame.viewport.zw * clip.w;
    out.position = vec4<f32>(clip.xy + offset, clip.zw);
    out.colour = vec4<f32>(point_colour(p, i), 1.0);
    return out;
}

@vertex
fn vs_point(@builtin(vertex_index) i: u32) -> VertexOut {
    let p = points[i];
    var out: VertexOut;
    out.corner = vec2<f32>(0.0);
    if hidden(p) {
        out.position = vec4<f32>(0.0, 0.0, 0.0, 0.0);
        out.colour = vec4<f32>(0.0);
        return out;
    }
    out.position = frame.view_proj * vec4<f32>(p.xyz, 1.0);
    out.colour = vec4<f32>(point_colour(p, i), 1.0);
    return out;
}

@fragment
fn fs_main(in: VertexOut) -> @location(0) vec4<f32> {
    if (frame.mode.y & 1u) != 0u && dot(in.corner, in.corner) > 1.0 {
        discard;
    }
    return in.colour;
}
