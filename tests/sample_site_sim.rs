//! The simulated sample site: it decodes like any capture, its surveyed features are where
//! the truth says, fitting survey points picked from the cloud recovers the true pose, and
//! the bundled copy is exactly what the simulator writes.

use std::ops::ControlFlow;
use std::path::Path;

use nalgebra::{Matrix4, Vector2, Vector3};
use tiepoint_cloud::velodyne::{DecodeOptions, SensorModel};
use tiepoint_cloud::{CloudSource, OpenOptions, PointCloud, open_path};
use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::Geodetic;
use tiepoint_core::pairs::{Pair, read_pairs_csv};
use tiepoint_sim::{SimulateOptions, simulate};

fn open(p: &Path) -> CloudSource {
    open_path(p, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap()
}

fn matrix(v: &serde_json::Value) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| v[r][c].as_f64().unwrap())
}

/// A pole's axis from the cloud, in the LiDAR frame, starting near `guess` (where an operator
/// would click): the ground height from the returns around it, the axis from a known-radius
/// circle fit to the returns 0.25–2 m above that ground. Returns the axis point at the mean
/// height of those returns, its height above the ground, and the number of returns used.
fn find_pole(
    cloud: &PointCloud,
    guess: &Vector3<f64>,
    radius: f64,
) -> Option<(Vector3<f64>, f64, usize)> {
    let near: Vec<Vector3<f64>> = (0..cloud.len())
        .map(|i| Vector3::from(cloud.position_f64(i)))
        .filter(|p| (p.xy() - guess.xy()).norm() < 2.0 && (p.z - guess.z).abs() < 2.5)
        .collect();
    let mut ground: Vec<f64> = near
        .iter()
        .filter(|p| (p.xy() - guess.xy()).norm() > radius + 0.15 && (p.z - guess.z).abs() < 0.3)
        .map(|p| p.z)
        .collect();
    if ground.len() < 3 {
        return None;
    }
    ground.sort_by(f64::total_cmp);
    let gz = ground[ground.len() / 2];
    let on_pole: Vec<&Vector3<f64>> = near
        .iter()
        .filter(|p| {
            p.z > gz + 0.25 && p.z < gz + 2.0 && (p.xy() - guess.xy()).norm() < radius + 0.2
        })
        .collect();
    if on_pole.len() < 4 {
        return None;
    }
    let mean_z = on_pole.iter().map(|p| p.z).sum::<f64>() / on_pole.len() as f64;
    let slice: Vec<Vector2<f64>> = on_pole.iter().map(|p| p.xy()).collect();
    let mean = slice.iter().sum::<Vector2<f64>>() / slice.len() as f64;
    // Start behind the visible arc (away from the sensor), then Gauss-Newton on |p − c| = r.
    let mut c = mean + mean.normalize() * radius * 0.5;
    for _ in 0..20 {
        let (mut jtj, mut jtr) = (nalgebra::Matrix2::zeros(), Vector2::zeros());
        for p in &slice {
            let d = c - p;
            let n = d.norm().max(1e-9);
            let j = d / n;
            jtj += j * j.transpose();
            jtr += j * (n - radius);
        }
        let step = jtj.try_inverse()? * jtr;
        c -= step;
        if step.norm() < 1e-7 {
            break;
        }
    }
    Some((Vector3::new(c.x, c.y, mean_z), mean_z - gz, slice.len()))
}

#[test]
fn a_small_site_decodes_where_the_truth_says_and_its_survey_recovers_the_pose() {
    let dir = tempfile::tempdir().unwrap();
    let options = SimulateOptions {
        out: dir.path().to_path_buf(),
        seed: 7,
        frames: 3,
        small: true,
    };
    let summary = simulate(&options, &mut |_| {}).unwrap();
    assert!(summary.features >= 40);
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("truth.json")).unwrap())
            .unwrap();
    let survey = read_pairs_csv(&dir.path().join("survey.csv")).unwrap();
    assert!(survey.iter().all(|p| p.point_in_lidar.is_none()));

    for (k, sensor) in truth["sensors"].as_array().unwrap().iter().enumerate() {
        let name = sensor["name"].as_str().unwrap();
        let mut source = open(&dir.path().join(sensor["capture"].as_str().unwrap()));
        let CloudSource::Velodyne { capture, .. } = &source else {
            panic!()
        };
        assert_eq!(capture.index.model, SensorModel::Vlp32c);
        assert_eq!(
            capture.index.frames.len(),
            5,
            "{name}: 3 full rotations between two partial ones"
        );
        assert_eq!(capture.index.time_reference, "gprmc");
        // The device clock: NE is GPS-locked, SW runs 37.25 ms ahead.
        let offset_us = sensor["clock_offset_us"].as_i64().unwrap();
        let start = truth["start_utc_us"].as_i64().unwrap();
        assert!(
            (capture.index.frames[0].start_time_us - (start + offset_us)).abs() < 700,
            "{name}"
        );

        let cloud = source.frame(1, &DecodeOptions::default()).unwrap();
        assert!(
            (30_000..45_000).contains(&cloud.len()),
            "{name}: {} points",
            cloud.len()
        );
        let enu_from_lidar = matrix(&sensor["enu_from_lidar"]);
        let lidar_from_enu = enu_from_lidar.try_inverse().unwrap();

        // Every visible pole, found in the cloud near where the truth puts it.
        let mut errors = Vec::new();
        let mut vertical = Vec::new();
        let mut pairs = Vec::new();
        for f in truth["features"].as_array().unwrap() {
            let Some(radius) = f["radius_m"].as_f64() else {
                continue;
            };
            let base = Vector3::new(
                f["enu_m"][0].as_f64().unwrap(),
                f["enu_m"][1].as_f64().unwrap(),
                f["enu_m"][2].as_f64().unwrap(),
            );
            let guess = lidar_from_enu.transform_point(&base.into()).coords;
            if guess.xy().norm() > 40.0 {
                continue;
            }
            let Some((axis, up, hits)) = find_pole(&cloud, &guess, radius) else {
                continue;
            };
            if hits < 4 {
                continue;
            }
            let truth_axis = lidar_from_enu
                .transform_point(&(base + Vector3::new(0.0, 0.0, up)).into())
                .coords;
            errors.push((axis - truth_axis).xy().norm());
            vertical.push((axis.z - truth_axis.z).abs());
            // Thin posts (5 cm radius) take 2 cm range noise badly: fit with the sturdy poles.
            if radius < 0.1 || hits < 8 {
                continue;
            }
            // The pair: the axis point found, and the surveyed base raised by the same height.
            let s = survey
                .iter()
                .find(|p| p.id == f["id"].as_str().unwrap())
                .unwrap();
            pairs.push(Pair {
                point_in_lidar: Some(axis.into()),
                h_m: s.h_m.map(|h| h + up),
                ..s.clone()
            });
        }
        errors.sort_by(f64::total_cmp);
        vertical.sort_by(f64::total_cmp);
        let median = errors[errors.len() / 2];
        let max = errors[errors.len() - 1];
        println!(
            "{name}: {} poles found in frame 1; axis vs truth horizontally: median {:.1} mm, max {:.1} mm (5 cm sign posts worst); ground height: median {:.1} mm",
            errors.len(),
            median * 1e3,
            max * 1e3,
            vertical[vertical.len() / 2] * 1e3
        );
        assert!(errors.len() >= 10, "{name}: only {} poles", errors.len());
        assert!(
            median < 0.01 && max < 0.1,
            "{name}: median {median} m, max {max} m"
        );

        // Fit: the picked poles against their survey → the true pose.
        let cal = calibrate(&pairs, &CalibrateOptions::new(Model::Rigid)).unwrap();
        let s = &cal.sensor;
        let want = Geodetic::lat_lon_h(
            sensor["lat_deg"].as_f64().unwrap(),
            sensor["lon_deg"].as_f64().unwrap(),
            sensor["h_m"].as_f64().unwrap(),
        );
        let pos_err =
            (Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, s.h_m).to_ecef() - want.to_ecef()).norm();
        let d = |a: f64, b: f64| ((a - b + 540.0).rem_euclid(360.0) - 180.0).abs();
        let yaw_err = d(s.yaw_deg, sensor["yaw_deg"].as_f64().unwrap());
        let tilt_err = d(s.roll_deg, sensor["roll_deg"].as_f64().unwrap())
            .max(d(s.pitch_deg, sensor["pitch_deg"].as_f64().unwrap()));
        println!(
            "{name}: {} pairs → sensor position off by {:.1} mm, yaw {:.3}°, roll/pitch {:.3}°; LOO RMSE {:.3} m",
            pairs.len(),
            pos_err * 1e3,
            yaw_err,
            tilt_err,
            cal.loo_rmse.and_then(|r| r.total).unwrap_or(f64::NAN)
        );
        assert!(pos_err < 0.04, "{name}: {pos_err} m");
        assert!(
            yaw_err < 0.1 && tilt_err < 0.2,
            "{name}: yaw {yaw_err}°, tilt {tilt_err}°"
        );
        if k == 0 {
            // The starter pairs fit too.
            let starter = read_pairs_csv(&dir.path().join("ne_starter_pairs.csv")).unwrap();
            assert_eq!(starter.len(), 5);
            let c = calibrate(&starter, &CalibrateOptions::new(Model::Rigid)).unwrap();
            assert!(c.rmse.total.unwrap() < 0.06);
        }
    }
}

#[test]
fn moving_traffic_makes_frames_differ() {
    let dir = tempfile::tempdir().unwrap();
    simulate(
        &SimulateOptions {
            out: dir.path().to_path_buf(),
            seed: 3,
            frames: 2,
            small: true,
        },
        &mut |_| {},
    )
    .unwrap();
    let mut source = open(&dir.path().join("ne.pcap"));
    let a = source.frame(1, &DecodeOptions::default()).unwrap();
    let b = source.frame(2, &DecodeOptions::default()).unwrap();
    // Points above the road surface inside the junction's approaches: vehicles move.
    let above_road = |c: &PointCloud| {
        (0..c.len())
            .filter(|&i| {
                let p = c.position_f64(i);
                p[2] > -2.0 && p[0].hypot(p[1]) < 30.0
            })
            .count()
    };
    assert_ne!(above_road(&a), above_road(&b));
}

/// The bundled site is what `tiepoint simulate --out sample_data/site` writes (seed 2021,
/// 20 frames): regenerated here and compared byte for byte.
#[test]
fn bundled_site_is_byte_identical_to_a_regeneration() {
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site");
    let dir = tempfile::tempdir().unwrap();
    let summary = simulate(
        &SimulateOptions::sample_site(dir.path().to_path_buf()),
        &mut |_| {},
    )
    .unwrap();
    assert!(summary.files.len() > 100);
    let mut total = 0u64;
    for name in &summary.files {
        let fresh = std::fs::read(dir.path().join(name)).unwrap();
        let kept = std::fs::read(bundled.join(name)).unwrap_or_else(|e| panic!("sample_data/site/{name}: {e}; regenerate with `tiepoint simulate --out sample_data/site`"));
        assert!(
            fresh == kept,
            "sample_data/site/{name} differs from a regeneration; run `tiepoint simulate --out sample_data/site`"
        );
        total += fresh.len() as u64;
    }
    assert!(total < 25 << 20, "the bundled site is {total} bytes");
}

/// The bundled captures start at 18:59:58.9 UTC and cross the top of the hour, where the
/// sensors' "µs past the hour" wrap to 0: frames must carry on regardless.
#[test]
fn bundled_captures_cross_the_top_of_the_hour_seamlessly() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site");
    for name in ["ne.pcap", "sw.pcap"] {
        let source = open(&dir.join(name));
        let CloudSource::Velodyne { capture, .. } = &source else {
            panic!()
        };
        let f = &capture.index.frames;
        assert_eq!(
            f.len(),
            22,
            "{name}: 20 full rotations between two partial ones"
        );
        assert!(
            f.windows(2).all(
                |w| (w[1].start_time_us - w[0].start_time_us - 100_000).abs() < 1_000
                    || w[0].points < 30_000
            ),
            "{name}"
        );
        let top_of_hour = 1_623_783_600_000_000;
        assert!(
            f[0].start_time_us < top_of_hour && f[f.len() - 1].end_time_us > top_of_hour,
            "{name}"
        );
        assert_eq!(capture.index.lost_packets, 0, "{name}");
    }
}
