//! Fit + leave-one-out at 13 to 3,000 pairs, for every model, and the quality analysis.
//!
//! `cargo bench --bench fit` prints median wall times per call and, as the baseline measured
//! in the same run, the ratio against one plain solve on the same pairs (so the LOO cost
//! reads as "n refits"). Last lines: `TIME fit-loo-1000 <s>` (rigid, the default model, on
//! surveyed pairs with sigmas) and `TIME analyze-300 <s>` (`tiepoint analyze` on 300 such
//! pairs, 10 draws: the fit, the
//! sensitivity study, the zone scenarios and the model comparison; median of 3). Timings
//! are reported, never asserted.

use std::hint::black_box;
use std::time::{Duration, Instant};

use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::fit::{self, Model, Observation, SolveOptions};
use tiepoint_core::geodesy::Geodetic;
use tiepoint_core::report::analyze_with_progress;

#[path = "common/synthetic.rs"]
mod synthetic;
use synthetic::{pairs, surveyed_pairs};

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
        "{:<11} {:>5} {:>7}  {:>14}  {:>14}  {:>8}",
        "model", "pairs", "sigmas", "solve", "fit + LOO", "ratio"
    );
    let mut loo_1000 = None;
    for n in [13, 100, 1000, 3000] {
        for surveyed in [false, true] {
            // A GNSS survey's pairs carry sigmas, and then the rigid fit weighs the axes apart.
            let ps = if surveyed {
                surveyed_pairs(n)
            } else {
                pairs(n)
            };
            for model in Model::ALL {
                if n == 3000 && model != Model::Rigid {
                    continue;
                }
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
                        weight_h: if surveyed { 0.0085f64.powi(-2) } else { 1.0 },
                        weight_v: if surveyed { 0.012f64.powi(-2) } else { 1.0 },
                    })
                    .collect();
                let solve = median_time(|| {
                    black_box(fit::solve(model, black_box(&obs), &SolveOptions::default()).ok());
                });
                let full = median_time(|| {
                    black_box(calibrate(black_box(&ps), &options).ok());
                });
                if n == 1000 && surveyed && model == Model::Rigid {
                    loo_1000 = Some(full);
                }
                println!(
                    "{:<11} {:>5} {:>7}  {:>11.1} µs  {:>11.1} µs  {:>7.1}×",
                    model.as_str(),
                    n,
                    if surveyed { "yes" } else { "no" },
                    solve.as_secs_f64() * 1e6,
                    full.as_secs_f64() * 1e6,
                    full.as_secs_f64() / solve.as_secs_f64()
                );
            }
        }
    }
    let ps = surveyed_pairs(300);
    let mut runs: Vec<f64> = (0..3)
        .map(|_| {
            let t = Instant::now();
            black_box(
                analyze_with_progress(
                    &ps,
                    &CalibrateOptions::new(Model::Rigid),
                    10,
                    "bench",
                    Vec::new(),
                    &mut |_, _, _| std::ops::ControlFlow::Continue(()),
                )
                .expect("analysis"),
            );
            t.elapsed().as_secs_f64()
        })
        .collect();
    runs.sort_by(f64::total_cmp);
    if let Some(t) = loo_1000 {
        println!("TIME fit-loo-1000 {:.4}", t.as_secs_f64());
    }
    println!("TIME analyze-300 {:.3}", runs[1]);
}
