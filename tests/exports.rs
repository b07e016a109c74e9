//! Exports read by their consumers: CloudCompare's command line applies the matrix, PROJ
//! (pyproj) checks the PDAL pipeline, UTM and the mapping, laspy reads the LAS/LAZ CRS, the
//! ROS 2 / URDF / Autoware angles rebuild the fitted rotation, GeoJSON and KML are checked.
//! Consumers that are missing fail on CI (`CI` set) and are skipped with a message elsewhere.

use std::path::{Path, PathBuf};
use std::process::Command;

use nalgebra::{Matrix3, Matrix4, Vector3};
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::export::{ExportFormat, export, ros_child_from_lidar};
use tiepoint_core::pairs::read_pairs_csv_str;
use tiepoint_core::pose::{
    nearest_rotation, rotation_from_quaternion, rotation_from_roll_pitch_yaw,
};

fn tiepoint(args: &[&str]) -> std::process::Output {
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(args)
        .output()
        .expect("run tiepoint");
    assert!(
        out.status.success(),
        "tiepoint {args:?}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn site(name: &str) -> String {
    format!("{}/sample_data/site/{name}", env!("CARGO_MANIFEST_DIR"))
}

/// A calibration of the sample site's NE sensor from its starter pairs, and a frame's LiDAR
/// points (every 10th) as `lidar.csv` and `lidar.asc`.
fn setup() -> (tempfile::TempDir, PathBuf, CalibrationDocument) {
    let dir = tempfile::tempdir().unwrap();
    let calib = dir.path().join("calib.json");
    tiepoint(&[
        "fit",
        "--pairs",
        &site("ne_starter_pairs.csv"),
        "-o",
        calib.to_str().unwrap(),
    ]);
    let doc =
        CalibrationDocument::from_json(&std::fs::read_to_string(&calib).unwrap(), "calib.json")
            .unwrap();
    let frame = dir.path().join("frame.csv");
    tiepoint(&[
        "extract",
        &site("ne.pcap"),
        "--frame",
        "3",
        "-o",
        frame.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&frame).unwrap();
    let mut csv = String::from("x,y,z\n");
    let mut asc = String::new();
    for (i, line) in text.lines().skip(1).enumerate() {
        if i % 10 == 0 {
            let xyz: Vec<&str> = line.split(',').take(3).collect();
            csv.push_str(&format!("{}\n", xyz.join(",")));
            asc.push_str(&format!("{}\n", xyz.join(" ")));
        }
    }
    std::fs::write(dir.path().join("lidar.csv"), csv).unwrap();
    std::fs::write(dir.path().join("lidar.asc"), asc).unwrap();
    (dir, calib, doc)
}

fn have(cmd: &str) -> bool {
    let ok = Command::new("sh")
        .args(["-c", &format!("command -v {cmd}")])
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        assert!(
            std::env::var("CI").is_err(),
            "{cmd} is missing on CI: .ci/run must install it"
        );
        eprintln!("skipping: {cmd} is not installed");
    }
    ok
}

fn read_xyz(path: &Path, columns: [usize; 3], skip_header: bool) -> Vec<[f64; 3]> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .skip(usize::from(skip_header))
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<f64> = l
                .split([',', ' '])
                .filter(|t| !t.is_empty())
                .map(|t| t.parse().unwrap())
                .collect();
            [f[columns[0]], f[columns[1]], f[columns[2]]]
        })
        .collect()
}

#[test]
fn cloudcompare_applies_the_exported_matrix_like_tiepoint_apply() {
    let (dir, calib, _) = setup();
    let d = dir.path();
    let c = calib.to_str().unwrap();
    tiepoint(&[
        "apply",
        "--calib",
        c,
        d.join("lidar.asc").to_str().unwrap(),
        "--crs",
        "enu",
        "-o",
        d.join("enu.csv").to_str().unwrap(),
    ]);
    let ours = read_xyz(&d.join("enu.csv"), [0, 1, 2], true);
    if !have("CloudCompare") {
        return;
    }
    for (format, tolerance) in [("cloudcompare-enu", 0.001), ("cloudcompare", 2.0)] {
        let m = d.join(format!("{format}.txt"));
        tiepoint(&[
            "export",
            "--calib",
            c,
            "--format",
            format,
            "-o",
            m.to_str().unwrap(),
        ]);
        let out = Command::new("CloudCompare")
            .current_dir(d)
            .env("QT_QPA_PLATFORM", "offscreen")
            .args([
                "-SILENT",
                "-NO_TIMESTAMP",
                "-AUTO_SAVE",
                "OFF",
                "-O",
                "-GLOBAL_SHIFT",
                "0",
                "0",
                "0",
                "lidar.asc",
                "-APPLY_TRANS",
            ])
            .arg(&m)
            .args([
                "-C_EXPORT_FMT",
                "ASC",
                "-PREC",
                "12",
                "-SEP",
                "SPACE",
                "-SAVE_CLOUDS",
                "FILE",
                "cc.asc",
            ])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "CloudCompare: {}",
            String::from_utf8_lossy(&out.stdout)
        );
        let cc = read_xyz(&d.join("cc.asc"), [0, 1, 2], false);
        assert_eq!(cc.len(), ours.len());
        let reference: Vec<[f64; 3]> = if format == "cloudcompare-enu" {
            ours.clone()
        } else {
            // The ECEF export: compare with our own ECEF mapping of the same points.
            let doc =
                CalibrationDocument::from_json(&std::fs::read_to_string(&calib).unwrap(), "c")
                    .unwrap();
            let m = doc.ecef_from_lidar_matrix();
            read_xyz(&d.join("lidar.csv"), [0, 1, 2], true)
                .iter()
                .map(|p| m.transform_point(&Vector3::from(*p).into()).coords.into())
                .collect()
        };
        let worst = cc
            .iter()
            .zip(&reference)
            .map(|(a, b)| (Vector3::from(*a) - Vector3::from(*b)).norm())
            .fold(0.0, f64::max);
        println!(
            "CloudCompare {format}: {} points, worst {:.3} mm from tiepoint",
            cc.len(),
            worst * 1e3
        );
        assert!(worst < tolerance, "{format}: {worst} m");
    }
}

#[test]
fn pdal_pipeline_utm_las_and_kml_check_out_with_proj_and_laspy() {
    let (dir, calib, doc) = setup();
    let d = dir.path();
    let c = calib.to_str().unwrap();
    let input = d.join("lidar.asc");
    let i = input.to_str().unwrap();
    tiepoint(&[
        "export",
        "--calib",
        c,
        "--format",
        "pdal",
        "-o",
        d.join("pdal.json").to_str().unwrap(),
    ]);
    tiepoint(&[
        "export",
        "--calib",
        c,
        "--format",
        "kml",
        "-o",
        d.join("calib.kml").to_str().unwrap(),
    ]);
    for (crs, name) in [
        ("wgs84", "mapped_wgs84.csv"),
        ("utm", "mapped_utm.csv"),
        ("wgs84", "mapped.las"),
        ("wgs84", "mapped.laz"),
    ] {
        tiepoint(&[
            "apply",
            "--calib",
            c,
            i,
            "--crs",
            crs,
            "-o",
            d.join(name).to_str().unwrap(),
        ]);
    }
    let zone = tiepoint_core::geodesy::UtmZone::of(doc.origin.lat_deg, doc.origin.lon_deg);
    std::fs::write(d.join("utm_epsg.txt"), zone.epsg().to_string()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/consumers/check_exports.py");
    let python_ok = Command::new("python3")
        .args(["-c", "import pyproj, laspy, lazrs"])
        .output()
        .is_ok_and(|o| o.status.success());
    if !python_ok {
        assert!(
            std::env::var("CI").is_err(),
            "pyproj, laspy and lazrs are missing on CI: .ci/run must pip install them"
        );
        eprintln!("skipping: pip install pyproj==3.7.2 laspy==2.7.0 lazrs");
        return;
    }
    let out = Command::new("python3")
        .arg(&script)
        .arg(d)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    println!("{text}{}", String::from_utf8_lossy(&out.stderr));
    assert!(
        out.status.success() && text.trim_end().ends_with("OK"),
        "{text}"
    );
}

fn numbers_after(text: &str, key: &str) -> Vec<f64> {
    text.split(key)
        .skip(1)
        .filter_map(|rest| {
            rest.trim_start_matches(['\'', '"', ':', ' ', ','])
                .split(['\'', '"', ',', '\n', ' '])
                .next()?
                .parse()
                .ok()
        })
        .collect()
}

#[test]
fn ros2_urdf_and_autoware_angles_rebuild_the_fitted_rotation() {
    let (_dir, _calib, doc) = setup();
    let fitted: Matrix3<f64> =
        nearest_rotation(&doc.enu_from_lidar_matrix().fixed_view::<3, 3>(0, 0).into())
            * ros_child_from_lidar(doc.lidar_frame).transpose();
    let t_fitted: Vector3<f64> = doc.enu_from_lidar_matrix().fixed_view::<3, 1>(0, 3).into();

    let ros = &export(&doc, ExportFormat::Ros2)[0].text;
    let launch = ros.split("def generate_launch_description").nth(1).unwrap();
    let get = |k: &str| numbers_after(launch, &format!("'--{k}', "));
    let q = [get("qx")[1], get("qy")[1], get("qz")[1], get("qw")[1]];
    let r = rotation_from_quaternion(q);
    assert!((r - fitted).abs().max() < 1e-9, "ROS 2 quaternion");
    assert!((Vector3::new(get("x")[1], get("y")[1], get("z")[1]) - t_fitted).norm() < 1e-9);
    // earth → map → velodyne = ecef_from_lidar (with the ROS child axes).
    let q_em = [get("qx")[0], get("qy")[0], get("qz")[0], get("qw")[0]];
    let mut earth_map = Matrix4::identity();
    earth_map
        .fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&rotation_from_quaternion(q_em));
    earth_map
        .fixed_view_mut::<3, 1>(0, 3)
        .copy_from(&Vector3::new(get("x")[0], get("y")[0], get("z")[0]));
    let chain = earth_map * doc.enu_from_lidar_matrix();
    assert!(
        (chain - doc.ecef_from_lidar_matrix()).abs().max() < 1e-6,
        "earth→map→velodyne"
    );

    let urdf = &export(&doc, ExportFormat::Urdf)[0].text;
    let origin = urdf.split("<origin ").nth(1).unwrap();
    let rpy: Vec<f64> = origin
        .split("rpy=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    let xyz: Vec<f64> = origin
        .split("xyz=\"")
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    assert!(
        (rotation_from_roll_pitch_yaw(rpy[0], rpy[1], rpy[2]) - fitted)
            .abs()
            .max()
            < 1e-9,
        "URDF rpy"
    );
    assert!((Vector3::new(xyz[0], xyz[1], xyz[2]) - t_fitted).norm() < 1e-9);

    let aw = export(&doc, ExportFormat::Autoware);
    let kit = &aw
        .iter()
        .find(|f| f.name == "sensor_kit_calibration.yaml")
        .unwrap()
        .text;
    let v = |k: &str| numbers_after(kit, &format!("{k}:"))[0];
    assert!(
        (rotation_from_roll_pitch_yaw(v("roll"), v("pitch"), v("yaw")) - fitted)
            .abs()
            .max()
            < 1e-9,
        "Autoware rpy"
    );
    assert!((Vector3::new(v("x"), v("y"), v("z")) - t_fitted).norm() < 1e-9);
    let proj = &aw
        .iter()
        .find(|f| f.name == "map_projector_info.yaml")
        .unwrap()
        .text;
    assert!(proj.contains("projector_type: LocalCartesian"));
    assert_eq!(numbers_after(proj, "latitude:")[0], doc.origin.lat_deg);
}

#[test]
fn geojson_pairs_csv_and_v2x_are_what_they_claim() {
    let (_dir, _calib, doc) = setup();
    let gj: serde_json::Value =
        serde_json::from_str(&export(&doc, ExportFormat::GeoJson)[0].text).unwrap();
    assert_eq!(gj["type"], "FeatureCollection");
    let features = gj["features"].as_array().unwrap();
    let sensor = &features[0];
    assert_eq!(sensor["properties"]["kind"], "sensor");
    let c = &sensor["geometry"]["coordinates"];
    // RFC 7946: longitude first.
    assert!(
        (c[0].as_f64().unwrap() - doc.sensor.lon_deg).abs() < 1e-8
            && (c[1].as_f64().unwrap() - doc.sensor.lat_deg).abs() < 1e-8
    );
    assert!((c[2].as_f64().unwrap() - doc.sensor.h_m).abs() < 1e-3);
    let residuals = features
        .iter()
        .filter(|f| f["properties"]["kind"] == "residual")
        .count();
    assert_eq!(residuals, doc.pairs.len());

    let csv = &export(&doc, ExportFormat::PairsCsv)[0].text;
    let back = read_pairs_csv_str(csv, "pairs.csv").unwrap();
    assert_eq!(back.len(), doc.pairs.len());
    for (a, b) in back.iter().zip(&doc.pairs) {
        assert_eq!(
            (a.id.as_str(), a.point_in_lidar, a.lat_deg, a.lon_deg, a.h_m),
            (b.id.as_str(), b.lidar_m, b.lat_deg, b.lon_deg, b.h_m)
        );
    }
    let refit = tiepoint_core::calibrate::calibrate(
        &back,
        &tiepoint_core::calibrate::CalibrateOptions::new(doc.model),
    )
    .unwrap();
    assert!(
        (refit.ecef_from_lidar - doc.ecef_from_lidar_matrix())
            .abs()
            .max()
            < 1e-6
    );

    let v2x: serde_json::Value =
        serde_json::from_str(&export(&doc, ExportFormat::V2x)[0].text).unwrap();
    let s = &v2x["sensors"][0];
    assert_eq!(
        s["location"]["latitude_deg"].as_f64().unwrap(),
        doc.sensor.lat_deg
    );
    assert_eq!(
        s["orientation"]["heading_deg"].as_f64().unwrap(),
        doc.sensor.heading_deg
    );
}

#[test]
fn apply_maps_track_tables_keeping_their_columns_and_refuses_bad_input() {
    let (dir, calib, doc) = setup();
    let d = dir.path();
    let tracks = d.join("tracks.csv");
    std::fs::write(&tracks, "track_id,timestamp,x,y,z,speed_mps\n7,1623783599.1,10.5,-3.25,-2.1,12.5\n7,1623783599.2,11.6,-3.3,-2.1,12.4\n").unwrap();
    let out = d.join("tracks_wgs84.csv");
    tiepoint(&[
        "apply",
        "--calib",
        calib.to_str().unwrap(),
        tracks.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
    ]);
    let text = std::fs::read_to_string(&out).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some("track_id,timestamp,x,y,z,speed_mps,lon_deg,lat_deg,h_m")
    );
    let first: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(
        &first[..6],
        &["7", "1623783599.1", "10.5", "-3.25", "-2.1", "12.5"]
    );
    let g = tiepoint_core::geodesy::Geodetic::from_ecef(
        &doc.ecef_from_lidar_matrix()
            .transform_point(&nalgebra::Point3::new(10.5, -3.25, -2.1))
            .coords,
    );
    assert!(
        (first[6].parse::<f64>().unwrap() - g.lon_deg).abs() < 1e-9
            && (first[7].parse::<f64>().unwrap() - g.lat_deg).abs() < 1e-9
    );

    let bad = d.join("bad.csv");
    std::fs::write(&bad, "id,x,y,z\n1,1,2,oops\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args([
            "apply",
            "--calib",
            calib.to_str().unwrap(),
            bad.to_str().unwrap(),
            "-o",
            d.join("x.csv").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && err.contains("line 2") && err.contains("oops"),
        "{err}"
    );
    assert!(!d.join("x.csv").exists(), "no half-written output");
    let o = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args([
            "apply",
            "--calib",
            calib.to_str().unwrap(),
            &site("ne.pcap"),
            "--frames",
            "5..99",
            "-o",
            d.join("y.csv").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("frames 0..22"));
    // A frame range of a capture: all points, frame numbers in the last column.
    let range = d.join("range.csv");
    tiepoint(&[
        "apply",
        "--calib",
        calib.to_str().unwrap(),
        &site("ne.pcap"),
        "--frames",
        "4..6",
        "-o",
        range.to_str().unwrap(),
    ]);
    let body = std::fs::read_to_string(&range).unwrap();
    let frames: std::collections::BTreeSet<&str> = body
        .lines()
        .skip(1)
        .map(|l| l.rsplit(',').next().unwrap())
        .collect();
    assert_eq!(frames.into_iter().collect::<Vec<_>>(), vec!["4", "5"]);
}
