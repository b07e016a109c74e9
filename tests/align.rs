//! `tiepoint align` on real data and the sample site (issue 36): the sensor placed on the
//! imagery with no pair, within the figures the issue asks; a place the imagery does not show
//! refused with a sentence, never answered.

#[path = "../benches/common/align_cases.rs"]
mod align_cases;

use std::ops::ControlFlow;
use std::process::Command;

use tiepoint_core::calibrate::GroundHeight;
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_workflow::align::{AlignJob, Imagery, align_clouds};

fn job(case: &align_cases::Case) -> AlignJob {
    AlignJob {
        near: case.near,
        radius_m: 50.0,
        pairs: Vec::new(),
        sensor_height_m: Some(case.sensor_height_m),
        ground: Some(GroundHeight::Ellipsoidal(case.ground_ellipsoidal_m)),
        level: true,
        name: case.name.clone(),
    }
}

#[test]
fn autzen_clouds_at_three_places_land_within_a_metre_with_no_pair() {
    let cases = align_cases::autzen_cases();
    let mut placed = 0;
    for case in &cases {
        let imagery = Imagery::open(&case.basemap, case.near).unwrap();
        match align_clouds(&case.clouds, &imagery, &job(case), &|_, _| {
            ControlFlow::Continue(())
        }) {
            Ok(r) => {
                let s = case.score(&r.fitted.document);
                eprintln!(
                    "{}: horizontal median {:.3} m, p95 {:.3} m, vertical median {:.3} m, yaw {:.3}°, tilt {:.3}°",
                    case.name,
                    s.horizontal_median_m,
                    s.horizontal_p95_m,
                    s.vertical_median_m,
                    s.yaw_err_deg,
                    s.tilt_err_deg
                );
                assert!(s.horizontal_median_m <= 1.0, "{}", case.name);
                assert!(s.horizontal_p95_m <= 2.0, "{}", case.name);
                // Heights hold, or the levelling says it cannot level this ground (a bank)
                // and its σ covers the tilt's error.
                let level = r.level.as_ref().unwrap();
                let uncertain = r
                    .warnings
                    .iter()
                    .any(|w| w.contains("levelling is uncertain"));
                assert_eq!(
                    uncertain,
                    level.sigma_deg > tiepoint_core::calibrate::LEVEL_UNCERTAIN_DEG,
                    "{}",
                    case.name
                );
                if uncertain {
                    assert!(s.tilt_err_deg <= 2.0 * level.sigma_deg, "{}", case.name);
                } else {
                    assert!(s.vertical_median_m <= 0.5, "{}", case.name);
                    assert!(s.tilt_err_deg <= 0.3, "{}", case.name);
                }
                placed += 1;
            }
            // A refusal is allowed (never a confident wrong answer), but only in words.
            Err(e) => {
                let said = format!("{e:#}");
                eprintln!("{}: refused: {said}", case.name);
                assert!(said.contains("give two map pairs"), "{said}");
            }
        }
    }
    // The thin cloud at its three places and poses, and the trim's colours (taken from other
    // imagery: matched at the coarse scale) in the car park and on the bank, must be placed.
    assert!(placed >= 5, "only {placed} of {} placed", cases.len());
}

fn tiepoint(args: &[&str]) -> (Option<i32>, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn the_sample_sites_ne_capture_lands_on_its_imagery_within_ten_centimetres() {
    let case = align_cases::sample_case("NE");
    let site = align_cases::root().join("sample_data/site");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("ne.json");
    let pairs_out = dir.path().join("ne_image_pairs.csv");
    let near = format!("{},{}", case.near.0, case.near.1);
    let ground = case.ground_ellipsoidal_m.to_string();
    let (code, stdout, stderr) = tiepoint(&[
        "align",
        &site.join("ne.pcap").display().to_string(),
        "--basemap",
        &site.join("tiles").display().to_string(),
        "--near",
        &near,
        "--level",
        "--ground-ellipsoidal",
        &ground,
        "-o",
        &out.display().to_string(),
        "--pairs-out",
        &pairs_out.display().to_string(),
    ]);
    assert_eq!(code, Some(0), "{stdout}{stderr}");
    let doc = CalibrationDocument::load(&out).unwrap();
    let s = case.score(&doc);
    eprintln!(
        "NE: check points {:.3} m median, {:.3} m p95, yaw {:.3}°",
        s.horizontal_median_m, s.horizontal_p95_m, s.yaw_err_deg
    );
    assert!(s.horizontal_p95_m <= 0.10, "{:.3} m", s.horizontal_p95_m);
    assert!(s.yaw_err_deg <= 0.2, "{:.3}°", s.yaw_err_deg);
    // The image pairs: source image, a σ each, no height; fitted as the document says.
    let pairs = tiepoint_core::pairs::read_pairs_csv(&pairs_out).unwrap();
    assert_eq!(pairs.len(), 12);
    assert!(
        pairs
            .iter()
            .all(|p| p.source == tiepoint_core::pairs::Source::Image
                && p.h_m.is_none()
                && p.sigma_h_m.is_some_and(|s| s > 0.0 && s < 0.5))
    );
    assert!(doc.levelling.is_some());
}

#[test]
fn a_place_the_imagery_does_not_show_is_refused_in_words() {
    let site = align_cases::root().join("sample_data/site");
    let autzen = align_cases::root().join("tests/fixtures/autzen/autzen_ortho_z14-18.mbtiles");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("x.json");
    let ne = site.join("ne.pcap").display().to_string();
    let tiles = site.join("tiles").display().to_string();
    let o = out.display().to_string();
    // --near 2 km north of the site.
    let (code, _, stderr) = tiepoint(&[
        "align",
        &ne,
        "--basemap",
        &tiles,
        "--near",
        "39.5626,-119.809",
        "-o",
        &o,
    ]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("outside the basemap's area"), "{stderr}");
    // The site's cloud on the imagery of another place (Autzen, Oregon).
    let (code, _, stderr) = tiepoint(&[
        "align",
        &ne,
        "--basemap",
        &autzen.display().to_string(),
        "--near",
        "44.0567,-123.0688",
        "--level",
        "-o",
        &o,
    ]);
    assert_eq!(code, Some(1), "{stderr}");
    assert!(stderr.contains("give two map pairs"), "{stderr}");
    assert!(!out.exists(), "a refused alignment wrote a calibration");
}

/// Issue 36, item 2: the levelling on the sample site and on real terrain at every place and
/// pose made from the Autzen data — within 0.3° of the truth where the ground around the
/// sensor is level (a road, a car park, even with terrain falling away beyond), and with a σ
/// that covers its error where it is not (a creek bank).
#[test]
fn levelling_holds_at_every_place_and_pose_or_its_sigma_says_it_cannot() {
    let mut cases = vec![
        align_cases::sample_case("NE"),
        align_cases::sample_case("SW"),
    ];
    cases.extend(align_cases::autzen_cases());
    for case in &cases {
        let points = tiepoint_workflow::levelling::static_points(&case.clouds);
        let level = tiepoint_core::level::level_from_ground(&points).unwrap();
        let err = level
            .normal()
            .normalize()
            .dot(&case.lidar_up())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        eprintln!(
            "{}: tilt {err:.3}° off (σ {:.3}°), {:.2} m above the ground (mounted {:.2} m)",
            case.name, level.sigma_deg, level.above_ground_m, case.sensor_height_m
        );
        if case.name.ends_with("-bank") {
            assert!(err > 1.0, "{}: the bank is not level ground", case.name);
            assert!(
                err <= 2.0 * level.sigma_deg,
                "{}: σ {:.3}°",
                case.name,
                level.sigma_deg
            );
        } else {
            assert!(err <= 0.3, "{}: {err:.3}°", case.name);
        }
    }
}

/// A typed mounting height the levelling's ground contradicts by more than 0.3 m is said.
#[test]
fn a_typed_height_the_ground_contradicts_is_said() {
    // The car park, 1.96 m up, said to be 4 m up; three map pairs fitted with its level.
    let case = align_cases::autzen_cases().remove(3);
    let points = tiepoint_workflow::levelling::static_points(&case.clouds);
    let level = tiepoint_core::level::level_from_ground(&points).unwrap();
    let mut options =
        tiepoint_core::calibrate::CalibrateOptions::new(tiepoint_core::fit::Model::Horizontal);
    options.sensor_height_m = Some(4.0);
    options.level = Some(level);
    let pairs: Vec<tiepoint_core::pairs::Pair> =
        [[10.0, 0.0, -2.0], [0.0, 12.0, -2.0], [-9.0, -8.0, -2.0]]
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let mut q = tiepoint_core::pairs::Pair::surveyed(
                    format!("M{i}"),
                    *p,
                    tiepoint_core::geodesy::Geodetic::lat_lon_h(
                        44.05 + 1e-4 * i as f64,
                        -123.07 + 1e-4 * (i % 2) as f64,
                        0.0,
                    ),
                );
                q.h_m = None;
                q.source = tiepoint_core::pairs::Source::Map;
                q
            })
            .collect();
    let cal = tiepoint_core::calibrate::calibrate(&pairs, &options).unwrap();
    let said: Vec<String> = cal.warnings.iter().map(ToString::to_string).collect();
    assert!(
        said.iter()
            .any(|w| w.contains("given as 4.00 m") && w.contains("levelling finds")),
        "{said:?}"
    );
}

/// Aligning again with the last alignment's image pairs among the pairs replaces them: they
/// are not counted twice, nor searched around (a wrong answer could never be left).
#[test]
fn aligning_again_replaces_the_last_alignments_image_pairs() {
    let case = align_cases::sample_case("SW");
    let imagery = Imagery::open(&case.basemap, case.near).unwrap();
    let first = align_clouds(&case.clouds, &imagery, &job(&case), &|_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();
    let mut again = job(&case);
    again.pairs = first.pairs.clone();
    let second = align_clouds(&case.clouds, &imagery, &again, &|_, _| {
        ControlFlow::Continue(())
    })
    .unwrap();
    assert_eq!(
        second.pairs.len(),
        12,
        "{:?}",
        second.pairs.iter().map(|p| &p.id).collect::<Vec<_>>()
    );
    let ids: std::collections::HashSet<&str> = second.pairs.iter().map(|p| p.id.as_str()).collect();
    assert_eq!(ids.len(), 12, "duplicate ids");
    let s = case.score(&second.fitted.document);
    assert!(s.horizontal_p95_m <= 0.10, "{:.3} m", s.horizontal_p95_m);
}
