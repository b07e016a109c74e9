//! Fit + leave-one-out at 13 and 100 pairs, for every model.
//!
//! `cargo bench --bench fit` prints median wall times per call and, as the baseline measured
//! in the same run, the ratio against one plain solve on the same pairs (so the LOO cost
//! reads as "n refits"). Timings are reported, never asserted.

use std::hint::black_box;
use std::time::{Duration, Instant};

use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::fit::{self, Model, Observation, SolveOptions};
use tiepoint_core::geodesy::Geodetic;

#[path = "common/synthetic.rs"]
mod synthetic;
use synthetic::pairs;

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
