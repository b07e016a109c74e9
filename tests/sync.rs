//! Time synchronisation on the sample site: the two sensors' clocks differ by a known 37.25 ms.

use std::ops::ControlFlow;
use std::path::Path;
use std::process::Command;

use tiepoint_cloud::sync::{FrameClock, synchronise};
use tiepoint_cloud::{OpenOptions, open_path};

/// A capture's frame times, the path relative to the repository.
fn clocks_of(relative: &str) -> Vec<FrameClock> {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join(relative);
    open_path(&p, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap()
    .frame_clocks()
    .expect("a capture")
}

fn index(name: &str) -> Vec<FrameClock> {
    clocks_of(&format!("sample_data/site/{name}"))
}

#[test]
fn recovers_the_clock_offset_and_matches_frames() {
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/sample_data/site/truth.json"
        ))
        .unwrap(),
    )
    .unwrap();
    let want = truth["sensors"][1]["clock_offset_us"].as_f64().unwrap()
        - truth["sensors"][0]["clock_offset_us"].as_f64().unwrap();
    let (ne, sw) = (index("ne.pcap"), index("sw.pcap"));
    let r = synchronise(&ne, &sw, None).unwrap();
    println!(
        "clock offset SW − NE: {:.1} µs (truth {want} µs), spread {:.1} µs",
        r.offset_us,
        r.offset_spread_us.unwrap()
    );
    assert!((r.offset_us - want).abs() < 50.0, "{} µs", r.offset_us);
    assert_eq!(r.matches.len(), ne.len());
    // Frames of the same rotation pair up: the sensors spin unsynchronised, so starts differ
    // by their phase (here 49.5 ms), never by more than half a rotation.
    for m in &r.matches {
        assert!(m.start_dt_us.abs() <= 50_000, "{m:?}");
    }
    let mut bs: Vec<usize> = r.matches.iter().map(|m| m.b).collect();
    bs.dedup();
    assert_eq!(bs.len(), r.matches.len(), "one B frame per A frame");
    // Without the offset the matches shift.
    let raw = synchronise(&ne, &sw, Some(0.0)).unwrap();
    assert!(
        raw.matches
            .iter()
            .zip(&r.matches)
            .any(|(a, b)| a.start_dt_us != b.start_dt_us)
    );
}

#[test]
fn sync_cli_prints_json_and_refuses_clouds() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/sample_data/site");
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args([
            "sync",
            &format!("{dir}/ne.pcap"),
            &format!("{dir}/sw.pcap"),
            "--json",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["offset_source"], "host clock");
    let pcd = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/velodyne/vlp32c_reference_scan_1713492677464078412.pcd"
    );
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(["sync", &format!("{dir}/ne.pcap"), pcd])
        .output()
        .unwrap();
    assert!(
        !out.status.success() && String::from_utf8_lossy(&out.stderr).contains("not a capture")
    );
}

/// Every capture kind synchronises, not only Velodyne's: a Hesai bag against itself matches
/// frame for frame at offset 0; Hesai against Ouster, and a Hesai bag against another, run
/// from the command line.
#[test]
fn hesai_and_ouster_captures_synchronise_too() {
    let xt32 = clocks_of("tests/fixtures/hesai/xt32");
    assert!(!xt32.is_empty());
    let r = synchronise(&xt32, &xt32, None).unwrap();
    assert_eq!(r.offset_us, 0.0);
    assert_eq!(r.matches.len(), xt32.len());
    for (k, m) in r.matches.iter().enumerate() {
        assert_eq!((m.a, m.b, m.start_dt_us, m.end_dt_us), (k, k, 0, 0));
    }
    // This sensor's clock says 2019 and the recorder's 2023: the lag is years, but one lag,
    // steady to within the recorder's jitter (≤ 0.1 s here), which is what the offset needs.
    let lags: Vec<f64> = xt32.iter().map(|c| c.host_lag_us).collect();
    let spread = lags.iter().cloned().fold(f64::MIN, f64::max)
        - lags.iter().cloned().fold(f64::MAX, f64::min);
    assert!(spread < 1e5, "{lags:?}");
    let ouster = clocks_of("tests/fixtures/ouster/OS-1-32-G_v2.1.1_1024x10.pcap");
    assert!(ouster.iter().all(|c| c.host_lag_us.is_finite()));

    let root = env!("CARGO_MANIFEST_DIR");
    for (a, b, extra) in [
        (
            "tests/fixtures/hesai/xt32",
            "tests/fixtures/hesai/40p",
            None,
        ),
        (
            "tests/fixtures/hesai/xt32",
            "tests/fixtures/ouster/OS-1-32-G_v2.1.1_1024x10.pcap",
            Some("--offset-us=1500"),
        ),
    ] {
        let mut args = vec![
            "sync".to_string(),
            format!("{root}/{a}"),
            format!("{root}/{b}"),
            "--json".into(),
        ];
        args.extend(extra.map(String::from));
        let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
            .args(&args)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{a} {b}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let frames_a = clocks_of(a).len();
        assert_eq!(v["matches"].as_array().unwrap().len(), frames_a, "{a} {b}");
        if extra.is_some() {
            assert_eq!(v["offset_source"], "given");
            assert_eq!(v["offset_us"], 1500.0);
        }
    }
}

/// Runs the binary; panics with its stderr when it fails.
fn tiepoint(args: &[&str]) -> Vec<u8> {
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(args)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out.stdout
}

#[test]
fn sync_cli_estimates_the_offset_from_the_traffic_given_both_calibrations() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/sample_data/site");
    let tmp = tempfile::tempdir().unwrap();
    // SW's pairs: its surveyed poles, placed in its frame by the truth (a perfect pairing).
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{dir}/truth.json")).unwrap())
            .unwrap();
    let m: Vec<Vec<f64>> =
        serde_json::from_value(truth["sensors"][1]["ecef_from_lidar"].clone()).unwrap();
    let lidar_from_ecef = nalgebra::Matrix4::from_fn(|r, c| m[r][c])
        .try_inverse()
        .unwrap();
    let survey =
        tiepoint_core::pairs::read_pairs_csv(Path::new(&format!("{dir}/survey.csv"))).unwrap();
    let mut csv = String::from("id,label,x,y,z,lat,lon,h,source,enabled\n");
    for s in survey.iter().filter(|s| s.label.contains("pole")) {
        let h = s.h_m.unwrap();
        let e = tiepoint_core::geodesy::Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, h).to_ecef();
        let p = lidar_from_ecef.transform_point(&e.into());
        csv += &format!(
            "{},{},{},{},{},{},{},{h},gnss,true\n",
            s.id, s.label, p.x, p.y, p.z, s.lat_deg, s.lon_deg
        );
    }
    let sw_pairs = tmp.path().join("sw_pairs.csv");
    std::fs::write(&sw_pairs, csv).unwrap();
    let (ne, sw) = (tmp.path().join("ne.json"), tmp.path().join("sw.json"));
    let s = |p: &Path| p.to_str().unwrap().to_string();
    tiepoint(&[
        "fit",
        "--pairs",
        &format!("{dir}/ne_starter_pairs.csv"),
        "-o",
        &s(&ne),
    ]);
    tiepoint(&["fit", "--pairs", &s(&sw_pairs), "-o", &s(&sw)]);
    let out = tiepoint(&[
        "sync",
        &format!("{dir}/ne.pcap"),
        &format!("{dir}/sw.pcap"),
        "--calibrations",
        &s(&ne),
        &s(&sw),
        "--json",
    ]);
    let v: serde_json::Value = serde_json::from_slice(&out).unwrap();
    assert_eq!(v["offset_source"], "moving objects");
    let offset = v["offset_us"].as_f64().unwrap();
    // 37.25 ms planted; within a few ms with NE's five starter pairs.
    assert!((offset - 37_250.0).abs() < 5_000.0, "{offset} µs");
}
