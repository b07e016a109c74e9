//! Fit + leave-one-out at 13 and 100 pairs, for every model.
//!
//! `cargo bench --bench fit` prints median wall times per call and, as the baseline measured
//! in the same run, the ratio against one plain solve on the same pairs (so the LOO cost
//! reads as "n refits"). Timings are reported, never asserted.

use std::hint::black_box;
use std::time::{Duration, Instant};

use nalgebra::Vector3;
use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::fit::{self, Model, Observation, SolveOptions};
use tiepoint_core::geodesy::{Geodetic, LocalFrame};
use tiepoint_core::pairs::{Pair, Role, Source};
use tiepoint_core::pose::rotation_from_roll_pitch_yaw;

fn pairs(n: usize) -> Vec<Pair> {
    let frame = LocalFrame::new(Geodetic::lat_lon_h(39.544_56, -119.809, 1370.0));
    let r = rotation_from_roll_pitch_yaw(0.015, -0.028, 3.72);
    let t = Vector3::new(11.6, 11.9, 2.74);
    (0..n)
        .map(|i| {
            let a = i as f64 * 2.399_963; // golden angle: scattered in all directions
            let d = 6.0 + 60.0 * ((i as f64 + 0.5) / n as f64).sqrt();
            let lidar = Vector3::new(d * a.cos(), d * a.sin(), -2.7 + 0.4 * ((i % 5) as f64));
            // ±1 cm deterministic scatter so the fits are not exact.
            let wobble = Vector3::new((a * 7.0).sin(), (a * 11.0).cos(), (a * 13.0).sin()) * 0.01;
            let g = frame.reverse(&(r * lidar + t + wobble));
            Pair {
                id: format!("P{i}"),
                label: String::new(),
                point_in_lidar: Some(lidar.into()),
                lat_deg: g.lat_deg,
                lon_deg: g.lon_deg,
                h_m: Some(g.h_m),
                source: Source::Gnss,
                sigma_h_m: None,
                sigma_v_m: None,
                enabled: true,
                role: Role::Fit,
            }
        })
        .collect()
}

fn median_time(mut f: impl FnMut()) -> Duration {
    // Warm up, then take the median of batches of at least ~20 ms.
    let start = Instant::now();
    let mut per_batch = 0u32;
    while start.elapsed() < Duration::from_millis(20) {
        f();
        per_batch += 1;
    }
    let mut samples: Vec<Duration> = (0..15)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..per_batch {
                f();
            }
            t.elapsed() / per_batch
        })
        .collect();
    samples.sort();
    samples[samples.len() / 2]
}

fn main() {
    println!(
        "{:<11} {:>5}  {:>14}  {:>14}  {:>8}",
        "model", "pairs", "solve", "fit + LOO", "ratio"
    );
    for n in [13, 100] {
        let ps = pairs(n);
        for model in Model::ALL {
            let options = CalibrateOptions::new(model);
            let cal = calibrate(&ps, &options).expect("bench pairs fit");
            let obs: Vec<Observation> = ps
                .iter()
                .map(|p| Observation {
                    point_in_lidar: p.lidar().expect("bench pairs are picked"),
                    point_in_enu: cal.frame.forward(&Geodetic::lat_lon_h(
                        p.lat_deg,
                        p.lon_deg,
                        p.h_m.unwrap_or(0.0),
                    )),
                    has_height: true,
                    weight_h: 1.0,
                    weight_v: 1.0,
                })
                .collect();
            let solve = median_time(|| {
                black_box(fit::solve(model, black_box(&obs), &SolveOptions::default()).ok());
            });
            let full = median_time(|| {
                black_box(calibrate(black_box(&ps), &options).ok());
            });
            println!(
                "{:<11} {:>5}  {:>11.1} µs  {:>11.1} µs  {:>7.1}×",
                model.as_str(),
                n,
                solve.as_secs_f64() * 1e6,
                full.as_secs_f64() * 1e6,
                full.as_secs_f64() / solve.as_secs_f64()
            );
        }
    }
}
