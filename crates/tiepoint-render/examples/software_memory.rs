//! The process's memory while one view is drawn again and again offscreen, on a CPU adapter
//! (issue 24, item 10: the app's RSS grows while a capture plays on lavapipe).
//!
//! ```text
//! cargo run --release -p tiepoint-render --example software_memory
//! POINTS=50000 DRAWS=1500 ONLY_POINTS=1 cargo run --release -p tiepoint-render --example software_memory
//! ```
//!
//! `POINTS` (100 000), `DRAWS` (400), `SIZE` (point size, px), `EDL` (strength, 0.6 as in
//! the app), `NO_EDL=1`; `ONLY_POINTS=1`
//! draws the view (point pass and finish) without copying it out; `ONLY_COPIES=1` draws it
//! once and then only copies it, as a repaint of an unchanged view does.
//!
//! What it showed on Debian 12's Mesa 22.3 (llvmpipe through lavapipe, 2 cores, 900 × 700 px),
//! before and after the shaders were reshaped (issue 24, item 10):
//!
//! | draws | points | what | before | after |
//! |---|---|---|---|---|
//! | 300 | 100 000 | point pass, splats and EDL on every draw | 89 → 537 MB | 89 → 121 MB |
//! | 300 | 100 000 | point pass alone | 89 → 261 MB | flat |
//! | 300 | 1 000 000 | point pass, splats and EDL | — | 116 → 268 MB by draw 100, then flat |
//! | 3000 | 100 000 | drawn once, then copied (a repaint) | 89 → 123 MB | (unchanged) |
//!
//! What grew: the driver leaks a few hundred bytes per shader invocation (heaptrack: one
//! allocation site in code it generates at run time, ~3,500 calls a draw) when a shader holds
//! much code under a branch — a colour ramp called from one `switch` case or after an early
//! return, an n × n splat search inside a loop. Small branches (a `return` of a constant)
//! are fine. So `points.wgsl` computes its colourings branch-free and picks one with
//! `select`, and the finish is two passes (`composite.wgsl` grows splats once per pixel,
//! `edl.wgsl` shades from the grown depth) instead of one shader that searched five times.
//! Bisected with this example: swap a shader, `DRAWS=200`, watch the RSS.

use tiepoint_pick::PackedPoints;
use tiepoint_pick::points::pack_attributes;
use tiepoint_render::offscreen::{AdapterChoice, Offscreen};
use tiepoint_render::{Camera, GpuLines, PointStyle};

fn rss_mb() -> u64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmRSS"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<u64>().ok())
        })
        .unwrap_or(0)
        / 1024
}

fn env<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let gpu = match Offscreen::new(AdapterChoice::Cpu) {
        Ok(gpu) => gpu,
        Err(e) => {
            eprintln!("software_memory: {e}");
            std::process::exit(1);
        }
    };
    let count: u32 = env("POINTS", 100_000);
    let draws: usize = env("DRAWS", 400);
    // A ring of walls around the sensor, as a roadside frame looks from above.
    let points = (0..count)
        .map(|i| {
            let a = i as f32 * 0.001;
            let r = 5.0 + (i % 97) as f32 * 0.3;
            let attributes = pack_attributes(50.0, Some((i % 32) as u16), 0, 0, false);
            [
                r * a.cos(),
                r * a.sin(),
                (i % 13) as f32 * 0.2,
                f32::from_bits(attributes),
            ]
        })
        .collect();
    let mut packed = PackedPoints::from_points(points);
    packed.sensors = vec![[0.0; 3]; 4];
    let uploaded = gpu.renderer.upload_points(&gpu.device, &packed);
    let size = [900, 700];
    let targets = gpu.renderer.targets(&gpu.device, size);
    let image = gpu.image_target(size);
    // The app's look: eye-dome lighting on (0.6).
    let mut style = PointStyle {
        size: env("SIZE", PointStyle::default().size),
        edl_strength: env("EDL", 0.6),
        ..PointStyle::default()
    };
    if std::env::var_os("NO_EDL").is_some() {
        style.edl_strength = 0.0;
    }
    let only_points = std::env::var_os("ONLY_POINTS").is_some();
    let only_copies = std::env::var_os("ONLY_COPIES").is_some();
    let camera = Camera::default();
    let lines = GpuLines::default();
    println!(
        "{} · {count} points · {}×{} px · {}",
        gpu.adapter.name,
        size[0],
        size[1],
        if only_points {
            "point pass and finish"
        } else if only_copies {
            "drawn once, then copied"
        } else {
            "point pass, finish and copy"
        }
    );
    let start = std::time::Instant::now();
    for i in 0..=draws {
        if i % 100 == 0 {
            println!(
                "draw {i:>5}  rss {:>5} MB  {:>6.1} s",
                rss_mb(),
                start.elapsed().as_secs_f64()
            );
        }
        if only_copies && i > 0 {
            gpu.copy(&targets, &image);
        } else if only_points {
            let mut encoder = gpu.device.create_command_encoder(&Default::default());
            gpu.renderer.render(
                &gpu.queue,
                &mut encoder,
                &targets,
                Some(&uploaded),
                &lines,
                &camera,
                &style,
                1.0,
                [0.0, 0.0],
            );
            gpu.queue.submit([encoder.finish()]);
            gpu.wait();
        } else {
            gpu.draw(&targets, &image, Some(&uploaded), &lines, &camera, &style);
        }
    }
}
