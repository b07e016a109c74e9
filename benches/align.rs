//! `tiepoint align` on map-only cases made from real data (benches/common/align_cases.rs):
//! the sample site's two captures on their orthophoto, and the real Autzen aerial LiDAR seen
//! by made-up roadside sensors at three places and poses on the real Autzen orthophoto, each
//! with no pair, the place known to ~40 m and the ground's height known.
//!
//! Prints `ALIGN <case> horizontal_median_m X p95_m Y yaw_err_deg Z seconds S` per case (the
//! check points: the cloud's returns within 250 m; the sample site: a ring of ground points
//! out to 60 m, against the truth moved by the imagery's misregistration), then
//! `ALIGN <case> vertical_median_m V tilt_err_deg T`, and the same with two map pairs for the
//! sample site's NE.
//!
//! Run: `cargo bench --bench align`.

#[path = "common/align_cases.rs"]
mod align_cases;

use std::ops::ControlFlow;
use std::time::Instant;

use tiepoint_core::calibrate::GroundHeight;
use tiepoint_workflow::align::{AlignJob, Imagery, align_clouds};

fn run(case: &align_cases::Case, pairs: Vec<tiepoint_core::pairs::Pair>, label: &str) {
    // `ALIGN_CASES=autzen-trim` runs only the cases whose label holds it.
    if std::env::var("ALIGN_CASES").is_ok_and(|only| !label.contains(&only)) {
        return;
    }
    let started = Instant::now();
    let imagery = Imagery::open(&case.basemap, case.near).unwrap();
    let job = AlignJob {
        near: case.near,
        radius_m: 50.0,
        pairs,
        sensor_height_m: Some(case.sensor_height_m),
        ground: Some(GroundHeight::Ellipsoidal(case.ground_ellipsoidal_m)),
        level: true,
        name: case.name.clone(),
    };
    match align_clouds(&case.clouds, &imagery, &job, &|_, _| {
        ControlFlow::Continue(())
    }) {
        Ok(r) => {
            let seconds = started.elapsed().as_secs_f64();
            let s = case.score(&r.fitted.document);
            println!(
                "ALIGN {label} horizontal_median_m {:.3} p95_m {:.3} yaw_err_deg {:.3} seconds {seconds:.1}",
                s.horizontal_median_m, s.horizontal_p95_m, s.yaw_err_deg
            );
            println!(
                "ALIGN {label} vertical_median_m {:.3} tilt_err_deg {:.3} score {:.3} separation {:.1} sigma_m {:.3} {:.3} sigma_yaw_deg {:.4}",
                s.vertical_median_m,
                s.tilt_err_deg,
                r.alignment.score,
                r.alignment.separation,
                r.alignment.sigma_east_m,
                r.alignment.sigma_north_m,
                r.alignment.sigma_yaw_deg
            );
            for w in r.warnings {
                println!("  warning: {w}");
            }
        }
        Err(e) => println!(
            "ALIGN {label} refused seconds {:.1}: {e:#}",
            started.elapsed().as_secs_f64()
        ),
    }
}

/// Two of the sample site's survey points as map clicks would give them (no height, the
/// photo's misregistration in them).
fn two_map_pairs() -> Vec<tiepoint_core::pairs::Pair> {
    let site = align_cases::root().join("sample_data/site");
    let pairs = tiepoint_core::pairs::read_pairs_csv(&site.join("ne_survey_pairs.csv")).unwrap();
    pairs
        .into_iter()
        .filter(|p| p.point_in_lidar.is_some())
        .take(2)
        .map(|mut p| {
            p.h_m = None;
            p.sigma_h_m = Some(0.5);
            p.sigma_v_m = None;
            p.source = tiepoint_core::pairs::Source::Map;
            p
        })
        .collect()
}

/// The levelling alone on the case's frames: its tilt against the truth's, and the height
/// it finds against the mounting height.
fn level(case: &align_cases::Case) {
    let points = tiepoint_workflow::levelling::static_points(&case.clouds);
    match tiepoint_core::level::level_from_ground(&points) {
        Ok(l) => {
            let n_true = case.lidar_up();
            let tilt = l
                .normal()
                .normalize()
                .dot(&n_true)
                .clamp(-1.0, 1.0)
                .acos()
                .to_degrees();
            println!(
                "LEVEL {} tilt_err_deg {tilt:.3} sigma_deg {:.3} above_ground_m {:.2} mount_m {:.2} reach_m {:.0}",
                case.name, l.sigma_deg, l.above_ground_m, case.sensor_height_m, l.reach_m
            );
        }
        Err(e) => println!("LEVEL {} refused: {e}", case.name),
    }
}

fn main() {
    for name in ["NE", "SW"] {
        level(&align_cases::sample_case(name));
    }
    for case in align_cases::autzen_cases() {
        level(&case);
    }
    for name in ["NE", "SW"] {
        let case = align_cases::sample_case(name);
        run(&case, Vec::new(), &case.name);
    }
    let ne = align_cases::sample_case("NE");
    run(&ne, two_map_pairs(), "sample-ne-2pairs");
    for case in align_cases::autzen_cases() {
        run(&case, Vec::new(), &case.name);
    }
}
