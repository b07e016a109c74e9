//! Refinement of the second sample-site sensor against the first: the pose error against the
//! truth before and after, and a parked vehicle's length and width from each sensor alone and
//! from the merged cloud (the dissertation's Tables 7–8 comparison).

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Matrix4, Rotation3, Vector3};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{OpenOptions, open_path};
use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::{Geodetic, LocalFrame};
use tiepoint_core::pairs::{Pair, read_pairs_csv};
use tiepoint_sim::scene::{Material, Scene, Shape};

fn site(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("sample_data/site")
        .join(name)
}

fn truth() -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(site("truth.json")).unwrap()).unwrap()
}

fn matrix(v: &serde_json::Value) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| v[r][c].as_f64().unwrap())
}

/// SW's calibration from its own survey points (picked exactly), then spoiled as a basemap
/// calibration would be: 0.25 m E, −0.15 m N, +0.05 m U and 0.4° of yaw.
fn sw_calibration(truth: &serde_json::Value) -> CalibrationDocument {
    let sensor = &truth["sensors"][1];
    let lidar_from_enu = matrix(&sensor["enu_from_lidar"]).try_inverse().unwrap();
    let survey = read_pairs_csv(&site("survey.csv")).unwrap();
    let pairs: Vec<Pair> = truth["features"]
        .as_array()
        .unwrap()
        .iter()
        .filter_map(|f| {
            let enu = Vector3::new(
                f["enu_m"][0].as_f64()?,
                f["enu_m"][1].as_f64()?,
                f["enu_m"][2].as_f64()?,
            );
            let l = lidar_from_enu.transform_point(&enu.into()).coords;
            (l.xy().norm() < 45.0).then(|| Pair {
                point_in_lidar: Some(l.into()),
                ..survey
                    .iter()
                    .find(|p| p.id == f["id"].as_str().unwrap())
                    .unwrap()
                    .clone()
            })
        })
        .collect();
    let cal = calibrate(&pairs, &CalibrateOptions::new(Model::Rigid)).unwrap();
    let doc = CalibrationDocument::new(&cal, &pairs, "test");
    let frame = LocalFrame::new(doc.origin);
    let mut spoil = Matrix4::identity();
    spoil
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(Rotation3::from_axis_angle(&Vector3::z_axis(), 0.4f64.to_radians()).matrix());
    spoil
        .fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&Vector3::new(0.25, -0.15, 0.05));
    let ecef = frame.ecef_from_enu_matrix()
        * spoil
        * frame.ecef_from_enu_matrix().try_inverse().unwrap()
        * doc.ecef_from_lidar_matrix();
    doc.with_ecef_from_lidar(&ecef)
}

fn pose_error(doc: &CalibrationDocument, sensor: &serde_json::Value) -> (f64, f64) {
    let s = &doc.sensor;
    let want = Geodetic::lat_lon_h(
        sensor["lat_deg"].as_f64().unwrap(),
        sensor["lon_deg"].as_f64().unwrap(),
        sensor["h_m"].as_f64().unwrap(),
    );
    let pos = (Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, s.h_m).to_ecef() - want.to_ecef()).norm();
    let yaw =
        ((s.yaw_deg - sensor["yaw_deg"].as_f64().unwrap() + 540.0).rem_euclid(360.0) - 180.0).abs();
    (pos, yaw)
}

/// Points of `frames` frames of a capture in the site's ENU frame.
fn site_points(
    capture: &str,
    doc: &CalibrationDocument,
    frames: std::ops::Range<usize>,
) -> Vec<Vector3<f64>> {
    let site_frame = tiepoint_sim::site_frame();
    let m = site_frame.ecef_from_enu_matrix().try_inverse().unwrap() * doc.ecef_from_lidar_matrix();
    let mut s = open_path(&site(capture), &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap();
    let mut out = Vec::new();
    for k in frames {
        let c = s.frame(k, &DecodeOptions::default()).unwrap();
        out.extend((0..c.len()).map(|i| {
            m.transform_point(&Vector3::from(c.position_f64(i)).into())
                .coords
        }));
    }
    out
}

#[test]
fn refinement_corrects_the_second_sensor_and_merging_measures_vehicles_better() {
    let truth = truth();
    // Through the library the CLI and the app share; `tiepoint refine` itself is checked by
    // the tests below (key points; no overlap refused).
    let pairs = read_pairs_csv(&site("ne_survey_pairs.csv")).unwrap();
    let ne_fit = calibrate(&pairs, &CalibrateOptions::new(Model::Rigid)).unwrap();
    let ne = CalibrationDocument::new(&ne_fit, &pairs, tiepoint_workflow::GENERATOR);
    let sw = sw_calibration(&truth);
    let (pos0, yaw0) = pose_error(&sw, &truth["sensors"][1]);

    let r = tiepoint_workflow::refine::refine(&ne, &site("ne.pcap"), &sw, &site("sw.pcap"), 10)
        .unwrap();
    println!(
        "ICP: RMS {:.3} → {:.3} m, {} iterations",
        r.report.rms_before_m, r.report.rms_after_m, r.report.iterations
    );
    let refined = r.document;
    assert!(refined.refinement.is_some(), "provenance recorded");
    assert_eq!(
        refined
            .refinement
            .as_ref()
            .unwrap()
            .original_ecef_from_lidar,
        sw.ecef_from_lidar
    );
    let (pos1, yaw1) = pose_error(&refined, &truth["sensors"][1]);
    println!(
        "SW pose error: before {:.3} m / {:.3}°, after ICP against NE {:.3} m / {:.3}°",
        pos0, yaw0, pos1, yaw1
    );
    assert!(pos0 > 0.25 && yaw0 > 0.3);
    assert!(pos1 < 0.06 && yaw1 < 0.08, "after: {pos1} m, {yaw1}°");

    // Parked vehicles (4.5 m × 1.8 m boxes in the scene) measured from each sensor's frames
    // alone and from both merged, points 0.4–1.9 m up inside the footprint + 0.3 m.
    let scene = Scene::build(2021);
    let cars: Vec<(Vector3<f64>, Vector3<f64>)> = scene
        .statics
        .iter()
        .filter(|p| p.material == Material::CarBody)
        .filter_map(|p| match p.shape {
            Shape::Box { min, max } => Some((min, max)),
            _ => None,
        })
        .collect();
    let a = site_points("ne.pcap", &ne, 2..4);
    let b = site_points("sw.pcap", &refined, 2..4);
    let measure =
        |pts: &[&Vector3<f64>], lo: &Vector3<f64>, hi: &Vector3<f64>| -> Option<(f64, f64)> {
            let inside: Vec<&&Vector3<f64>> = pts
                .iter()
                .filter(|p| {
                    p.x > lo.x - 0.3
                        && p.x < hi.x + 0.3
                        && p.y > lo.y - 0.3
                        && p.y < hi.y + 0.3
                        && p.z > 0.4
                        && p.z < 1.9
                })
                .collect();
            if inside.len() < 30 {
                return None;
            }
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            for p in inside {
                x0 = x0.min(p.x);
                x1 = x1.max(p.x);
                y0 = y0.min(p.y);
                y1 = y1.max(p.y);
            }
            Some((y1 - y0, x1 - x0)) // cars are parked with their length north-south
        };
    let (mut errs_a, mut errs_b, mut errs_m) = (Vec::new(), Vec::new(), Vec::new());
    for (lo, hi) in &cars {
        let (len, wid) = (hi.y - lo.y, hi.x - lo.x);
        let pa: Vec<&Vector3<f64>> = a.iter().collect();
        let pb: Vec<&Vector3<f64>> = b.iter().collect();
        let pm: Vec<&Vector3<f64>> = a.iter().chain(&b).collect();
        if let (Some(ma), Some(mb), Some(mm)) = (
            measure(&pa, lo, hi),
            measure(&pb, lo, hi),
            measure(&pm, lo, hi),
        ) {
            let rel = |m: (f64, f64)| ((m.0 - len).abs() / len, (m.1 - wid).abs() / wid);
            errs_a.push(rel(ma));
            errs_b.push(rel(mb));
            errs_m.push(rel(mm));
        }
    }
    assert!(!errs_m.is_empty(), "no vehicle seen by both sensors");
    let mean = |v: &[(f64, f64)]| {
        (
            100.0 * v.iter().map(|x| x.0).sum::<f64>() / v.len() as f64,
            100.0 * v.iter().map(|x| x.1).sum::<f64>() / v.len() as f64,
        )
    };
    let (la, wa) = mean(&errs_a);
    let (lb, wb) = mean(&errs_b);
    let (lm, wm) = mean(&errs_m);
    println!(
        "{} parked vehicles seen by both: length/width error NE alone {la:.1} % / {wa:.1} %, SW alone {lb:.1} % / {wb:.1} %, merged {lm:.1} % / {wm:.1} %",
        errs_m.len()
    );
    assert!(
        lm <= la.min(lb) + 1.0 && wm <= wa.min(wb) + 1.0,
        "merging should not measure worse than the better single sensor"
    );
}

#[test]
fn refinement_without_overlap_keeps_the_calibration_and_says_why() {
    let truth = truth();
    let dir = tempfile::tempdir().unwrap();
    let ne_path = dir.path().join("ne.json");
    assert!(
        Command::new(env!("CARGO_BIN_EXE_tiepoint"))
            .args(["fit", "--pairs"])
            .arg(site("ne_survey_pairs.csv"))
            .arg("-o")
            .arg(&ne_path)
            .output()
            .unwrap()
            .status
            .success()
    );
    // A source calibration 40 m off: nothing overlaps within the gate.
    let sw = sw_calibration(&truth);
    let frame = LocalFrame::new(sw.origin);
    let mut shift = Matrix4::identity();
    shift[(0, 3)] = 40.0;
    let far = sw.with_ecef_from_lidar(
        &(frame.ecef_from_enu_matrix()
            * shift
            * frame.ecef_from_enu_matrix().try_inverse().unwrap()
            * sw.ecef_from_lidar_matrix()),
    );
    let sw_path = dir.path().join("far.json");
    std::fs::write(&sw_path, far.to_json()).unwrap();
    let out_path = dir.path().join("out.json");
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(["refine", "--target"])
        .arg(&ne_path)
        .arg("--target-capture")
        .arg(site("ne.pcap"))
        .arg("--source")
        .arg(&sw_path)
        .arg("--source-capture")
        .arg(site("sw.pcap"))
        .args(["--frames", "3", "-o"])
        .arg(&out_path)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("do not overlap") || err.contains("diverged"),
        "{err}"
    );
    assert!(!out_path.exists(), "nothing written");
}

/// The dissertation's simplified ICP: pole bases both sensors see, picked in each sensor's
/// frame (2 cm error), matched by nearest neighbour, one rigid fit.
#[test]
fn key_point_refinement_corrects_the_second_sensor() {
    let truth = truth();
    let dir = tempfile::tempdir().unwrap();
    let ne_path = dir.path().join("ne.json");
    assert!(
        Command::new(env!("CARGO_BIN_EXE_tiepoint"))
            .args(["fit", "--pairs"])
            .arg(site("ne_survey_pairs.csv"))
            .arg("-o")
            .arg(&ne_path)
            .output()
            .unwrap()
            .status
            .success()
    );
    let sw = sw_calibration(&truth);
    let sw_path = dir.path().join("sw.json");
    std::fs::write(&sw_path, sw.to_json()).unwrap();
    let mut state = 17u64;
    let mut noise = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.04
    };
    let mut csv = [String::from("x,y,z\n"), String::from("x,y,z\n")];
    let lidar_from_enu: Vec<Matrix4<f64>> = (0..2)
        .map(|k| {
            matrix(&truth["sensors"][k]["enu_from_lidar"])
                .try_inverse()
                .unwrap()
        })
        .collect();
    for f in truth["features"].as_array().unwrap() {
        if f["kind"] != "pole" {
            continue;
        }
        let enu = Vector3::new(
            f["enu_m"][0].as_f64().unwrap(),
            f["enu_m"][1].as_f64().unwrap(),
            f["enu_m"][2].as_f64().unwrap(),
        );
        let l: Vec<Vector3<f64>> = lidar_from_enu
            .iter()
            .map(|m| m.transform_point(&enu.into()).coords)
            .collect();
        if l.iter().all(|p| p.xy().norm() < 35.0) {
            for k in 0..2 {
                csv[k].push_str(&format!(
                    "{},{},{}\n",
                    l[k].x + noise(),
                    l[k].y + noise(),
                    l[k].z + noise()
                ));
            }
        }
    }
    let (tk, sk) = (
        dir.path().join("ne_keys.csv"),
        dir.path().join("sw_keys.csv"),
    );
    std::fs::write(&tk, &csv[0]).unwrap();
    std::fs::write(&sk, &csv[1]).unwrap();
    let out_path = dir.path().join("sw_keys_refined.json");
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(["refine", "--target"])
        .arg(&ne_path)
        .arg("--source")
        .arg(&sw_path)
        .arg("--target-keypoints")
        .arg(&tk)
        .arg("--source-keypoints")
        .arg(&sk)
        .arg("-o")
        .arg(&out_path)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    println!("{}", String::from_utf8_lossy(&out.stdout));
    let refined =
        CalibrationDocument::from_json(&std::fs::read_to_string(&out_path).unwrap(), "r").unwrap();
    let (pos0, yaw0) = pose_error(&sw, &truth["sensors"][1]);
    let (pos1, yaw1) = pose_error(&refined, &truth["sensors"][1]);
    println!(
        "SW pose error: before {pos0:.3} m / {yaw0:.3}°, after key points {pos1:.3} m / {yaw1:.3}°"
    );
    assert!(pos1 < 0.05 && yaw1 < 0.08, "{pos1} m, {yaw1}°");
}
