//! Drawing the same view again and again must not grow the process (issue 24, item 10).
//! Mesa 22.3's llvmpipe leaked about 1 MB a draw with the shaders as they were; the example
//! `software_memory` tells the story. A file of its own, so it runs in its own process and no
//! other test's memory counts.

mod common;

use tiepoint_pick::PackedPoints;
use tiepoint_pick::points::pack_attributes;
use tiepoint_render::{Camera, GpuLines, PointStyle};

fn rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .unwrap_or(0.0)
        / 1024.0
}

#[test]
fn redrawing_a_view_does_not_grow_memory() {
    if !std::path::Path::new("/proc/self/status").exists() {
        eprintln!("skipped: no /proc/self/status to read the memory from");
        return;
    }
    let Some(gpu) = common::cpu() else { return };
    // A ring of walls around the sensor, every colouring's inputs present.
    let points = (0..60_000u32)
        .map(|i| {
            let a = i as f32 * 0.001;
            let r = 5.0 + (i % 97) as f32 * 0.3;
            let attributes = pack_attributes(i as f32 % 100.0, Some((i % 32) as u16), 0, 0, false);
            [
                r * a.cos(),
                r * a.sin(),
                (i % 13) as f32 * 0.2,
                f32::from_bits(attributes),
            ]
        })
        .collect();
    let mut packed = PackedPoints::from_points(points);
    packed.sensors = vec![[0.0; 3]; 1];
    let uploaded = gpu.renderer.upload_points(&gpu.device, &packed);
    let size = [800, 600];
    let targets = gpu.renderer.targets(&gpu.device, size);
    let image = gpu.image_target(size);
    // The app's look: splats, eye-dome lighting.
    let style = PointStyle {
        edl_strength: 0.6,
        ..PointStyle::default()
    };
    let (camera, lines) = (Camera::default(), GpuLines::default());
    let draw = |n: usize| {
        for _ in 0..n {
            gpu.draw(&targets, &image, Some(&uploaded), &lines, &camera, &style);
        }
    };
    // Warm up: the driver's own buffers and the allocator settle in the first draws.
    draw(40);
    let before = rss_mb();
    draw(120);
    let after = rss_mb();
    println!("driver memory: {before:.0} → {after:.0} MB over 120 draws");
    // The leak was ~1 MB a draw (120 MB here); allow for allocator noise.
    assert!(
        after - before < 25.0,
        "120 redraws grew the process from {before:.0} to {after:.0} MB"
    );
}
