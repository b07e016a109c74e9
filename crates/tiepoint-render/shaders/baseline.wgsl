// The benchmark's yardstick: the bare minimum that draws the same point buffer — a vertex
// buffer read as positions, a point list, one colour.

struct Baseline {
    view_proj: mat4x4<f32>,
};

@group(0) @binding(0) var<uniform> baseline: Baseline;

@vertex
fn vs_bare(@location(0) position: vec3<f32>) -> @builtin(position) vec4<f32> {
    return baseline.view_proj * vec4<f32>(position, 1.0);
}

@fragment
fn fs_bare() -> @location(0) vec4<f32> {
    return vec4<f32>(0.9, 0.9, 0.9, 1.0);
}
