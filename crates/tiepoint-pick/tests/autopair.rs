//! Issue 22 on the sample site: from NE's five starter pairs alone, `autopair` pairs the
//! surveyed features its capture shows, and the rigid fit of them all puts the sensor where
//! the site's truth has it.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix4, Vector3};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{OpenOptions, open_path};
use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::{Geodetic, LocalFrame};
use tiepoint_core::pairs::{Source, read_pairs_csv};
use tiepoint_pick::PackedPoints;
use tiepoint_pick::autopair::{DEFAULT_MIN_CONFIDENCE, MAX_ROUNDS, autopair};

fn site() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/site")
}

/// Ten frames of NE, packed as the 3-D view packs them (what moved flagged).
fn ne_points() -> PackedPoints {
    let mut source = open_path(
        &site().join("ne.pcap"),
        &OpenOptions::default(),
        &mut |_| ControlFlow::Continue(()),
    )
    .unwrap();
    let frames: Vec<_> = (1..11)
        .map(|k| source.frame(k, &DecodeOptions::default()).unwrap())
        .collect();
    PackedPoints::from_frames(&frames).0
}

#[test]
fn five_starter_pairs_find_the_survey_and_the_sensor() {
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(site().join("truth.json")).unwrap()).unwrap();
    let ne = &truth["sensors"][0];
    let m: Vec<Vec<f64>> = serde_json::from_value(ne["enu_from_lidar"].clone()).unwrap();
    let lidar_from_enu = Matrix4::from_fn(|r, c| m[r][c]).try_inverse().unwrap();
    let truth_of = |id: &str| -> Vector3<f64> {
        let f = truth["features"]
            .as_array()
            .unwrap()
            .iter()
            .find(|f| f["id"] == id)
            .unwrap();
        let e: Vec<f64> = serde_json::from_value(f["enu_m"].clone()).unwrap();
        lidar_from_enu
            .transform_point(&nalgebra::Point3::new(e[0], e[1], e[2]))
            .coords
    };
    let starters = read_pairs_csv(&site().join("ne_starter_pairs.csv")).unwrap();
    let survey = read_pairs_csv(&site().join("survey.csv")).unwrap();
    let points = ne_points();
    let options = CalibrateOptions::new(Model::Rigid);
    let started = std::time::Instant::now();
    let out = autopair(
        &points,
        &starters,
        &survey,
        &options,
        DEFAULT_MIN_CONFIDENCE,
        MAX_ROUNDS,
    )
    .unwrap();
    let took = started.elapsed();
    let mut wrong = Vec::new();
    for p in &out.accepted {
        let got = Vector3::from(p.pair.point_in_lidar.unwrap());
        let off = (got - truth_of(&p.pair.id)).norm();
        println!(
            "{:4} {:28} conf {:.2} off-truth {:.3} m  offset {:.3} m  σ {:.3} m  r {:.2} m  gain {:?}  {}",
            p.pair.id,
            p.pair.label,
            p.confidence,
            off,
            p.offset_m,
            p.predicted_sigma_m,
            p.search_radius_m,
            p.loo_gain_m.map(|g| (g * 1e3).round() / 1e3),
            p.how
        );
        assert_eq!(p.pair.source, Source::Auto);
        if off > 0.2 {
            wrong.push(p.pair.id.clone());
        }
    }
    for p in &out.below {
        let got = Vector3::from(p.pair.point_in_lidar.unwrap());
        println!(
            "below {:4} {:28} conf {:.2} off-truth {:.3} m offset {:.3} m σ {:.3}",
            p.pair.id,
            p.pair.label,
            p.confidence,
            (got - truth_of(&p.pair.id)).norm(),
            p.offset_m,
            p.predicted_sigma_m
        );
    }
    for m in &out.misses {
        println!("miss {}: {}", m.id, m.why);
    }
    let cal = calibrate(&out.pairs, &options).unwrap();
    let frame = LocalFrame::new(Geodetic::lat_lon_h(
        ne["lat_deg"].as_f64().unwrap(),
        ne["lon_deg"].as_f64().unwrap(),
        ne["h_m"].as_f64().unwrap(),
    ));
    let sensor_off = frame.forward(&cal.sensor.position()).norm();
    println!(
        "autopair: {} found in {} rounds ({:.1} s), {} wrong; the rigid fit's sensor is {:.3} m from the truth",
        out.accepted.len(),
        out.rounds,
        took.as_secs_f64(),
        wrong.len(),
        sensor_off
    );
    assert!(
        out.accepted.len() >= 30,
        "found only {}",
        out.accepted.len()
    );
    assert!(wrong.len() <= 1, "wrong pairings: {wrong:?}");
    assert!(sensor_off < 0.02, "sensor {sensor_off} m off");
}
