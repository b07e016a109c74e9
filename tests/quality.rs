//! Quality analysis: statistics against direct computations, the sensitivity study and model
//! comparison on the sample site's survey, the report and `tiepoint analyze`.

use std::process::Command;

use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::{Pair, Role, read_pairs_csv};
use tiepoint_core::quality::{OffsetStats, check_report, compare_models, sensitivity};
use tiepoint_core::report::{analyze, to_html};

fn survey() -> Vec<Pair> {
    read_pairs_csv(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sample_data/site/ne_survey_pairs.csv"
    )))
    .unwrap()
}

#[test]
fn check_point_statistics_match_a_direct_computation() {
    let mut pairs = survey();
    for (i, p) in pairs.iter_mut().enumerate() {
        if i % 3 == 0 {
            p.role = Role::Check;
        }
    }
    let cal = calibrate(&pairs, &CalibrateOptions::new(Model::Rigid)).unwrap();
    let report = check_report(&pairs, &cal).unwrap();
    // Directly: transformed LiDAR point minus reference, in the fit's ENU frame.
    let mut horizontal = Vec::new();
    for p in pairs.iter().filter(|p| p.role == Role::Check) {
        let enu = cal.transform.apply(&p.lidar().unwrap());
        let reference = cal
            .frame
            .forward(&tiepoint_core::geodesy::Geodetic::lat_lon_h(
                p.lat_deg,
                p.lon_deg,
                p.h_m.unwrap(),
            ));
        horizontal.push((enu - reference).xy().norm());
    }
    horizontal.sort_by(f64::total_cmp);
    let n = horizontal.len();
    assert_eq!(report.horizontal_m.count, n);
    let mean = horizontal.iter().sum::<f64>() / n as f64;
    assert!((report.horizontal_m.mean - mean).abs() < 1e-12);
    let median = if n % 2 == 1 {
        horizontal[n / 2]
    } else {
        (horizontal[n / 2 - 1] + horizontal[n / 2]) / 2.0
    };
    assert!((report.horizontal_m.median - median).abs() < 1e-12);
    assert_eq!(report.horizontal_m.max, horizontal[n - 1]);
    // The geodesic agrees with the ENU horizontal offsets; the dissertation's eq. 19 cannot
    // resolve centimetres: its arccosine of a number next to 1 gives 0 or ≥ R·√(2ε) ≈ 9.5 cm.
    assert!(
        (report.geodesic_m.mean - mean).abs() < 2e-3,
        "{:?}",
        report.geodesic_m
    );
    println!(
        "check offsets: ENU horizontal mean {:.4} m; geodesic {:.4} m; eq. 19 median {:.4} m, max {:.4} m",
        mean, report.geodesic_m.mean, report.great_circle_m.median, report.great_circle_m.max
    );
    assert!(report.great_circle_m.median == 0.0 || report.great_circle_m.median > 0.09);
    // Equal to rounding: the report takes hypot(dE, dN), the direct route the vector norm.
    let direct = OffsetStats::of(&horizontal).unwrap();
    let r = &report.horizontal_m;
    assert_eq!(direct.count, r.count);
    for (a, b) in [
        (direct.mean, r.mean),
        (direct.median, r.median),
        (direct.p05, r.p05),
        (direct.p95, r.p95),
        (direct.max, r.max),
        (direct.rms, r.rms),
    ] {
        assert!((a - b).abs() < 1e-12, "{direct:?} vs {r:?}");
    }
}

#[test]
fn sensitivity_and_model_comparison_on_the_sample_survey() {
    let pairs = survey();
    assert!(pairs.len() >= 30);
    let rigid = sensitivity(&pairs, Model::Rigid, 10, 2021).unwrap();
    let affine = sensitivity(&pairs, Model::Affine, 10, 2021).unwrap();
    assert_eq!(rigid.curve.first().unwrap().fit_pairs, 3);
    assert_eq!(affine.curve.first().unwrap().fit_pairs, 4);
    assert_eq!(rigid.curve.last().unwrap().fit_pairs, pairs.len() - 2);
    let at = |s: &tiepoint_core::quality::Sensitivity, k: usize| {
        s.curve
            .iter()
            .find(|c| c.fit_pairs == k)
            .unwrap()
            .mean_offset_m
            .median
    };
    // Few pairs: the rigid model's 6 parameters beat the affine model's 12.
    let few: f64 = (4..=7).map(|k| at(&affine, k) - at(&rigid, k)).sum();
    println!(
        "offset at 4/5/6/7 pairs: rigid {:.3}/{:.3}/{:.3}/{:.3} m, affine {:.3}/{:.3}/{:.3}/{:.3} m; minima rigid {:.3} m at {}, affine {:.3} m at {}",
        at(&rigid, 4),
        at(&rigid, 5),
        at(&rigid, 6),
        at(&rigid, 7),
        at(&affine, 4),
        at(&affine, 5),
        at(&affine, 6),
        at(&affine, 7),
        rigid.best_offset_m,
        rigid.best_count,
        affine.best_offset_m,
        affine.best_count
    );
    assert!(
        few > 0.0,
        "affine should be worse than rigid with few pairs"
    );
    // More pairs help: the curve falls from 3 pairs to its minimum.
    assert!(rigid.best_offset_m < at(&rigid, 3));
    let cmp = compare_models(&pairs, &CalibrateOptions::new(Model::Rigid));
    assert_eq!(cmp.recommended, Model::Rigid, "{}", cmp.why);
}

#[test]
fn report_holds_every_section_and_analyze_runs() {
    let a = analyze(
        &survey(),
        &CalibrateOptions::new(Model::Rigid),
        3,
        "tiepoint test",
        vec![("survey.csv".into(), "00".into())],
    )
    .unwrap();
    let html = to_html(&a);
    for section in [
        "<h2>Sensor</h2>",
        "<h2>Pairs and residuals</h2>",
        "<h2>Check points</h2>",
        "Sensitivity",
        "<h2>Zones</h2>",
        "<h2>Models on the same pairs</h2>",
        "<h2>Inputs</h2>",
        "Recommended",
    ] {
        assert!(html.contains(section), "missing {section}");
    }
    assert_eq!(html.matches("<svg").count(), 2);
    assert_eq!(html.matches("<svg").count(), html.matches("</svg>").count());
    assert!(!html.contains("<script"), "the report needs no scripts");

    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("report.html");
    let run = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args([
            "analyze",
            "--pairs",
            concat!(
                env!("CARGO_MANIFEST_DIR"),
                "/sample_data/site/ne_survey_pairs.csv"
            ),
            "--draws",
            "3",
            "--json",
            "-o",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&run.stdout).unwrap();
    assert_eq!(v["models"]["recommended"], "rigid");
    assert_eq!(
        v["inputs"][0][1].as_str().unwrap().len(),
        64,
        "a SHA-256 of the input"
    );
    assert!(
        std::fs::read_to_string(&out)
            .unwrap()
            .starts_with("<!DOCTYPE html>")
    );
}
