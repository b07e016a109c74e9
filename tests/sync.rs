//! Time synchronisation on the sample site: the two sensors' clocks differ by a known 37.25 ms.

use std::ops::ControlFlow;
use std::path::Path;
use std::process::Command;

use tiepoint_cloud::velodyne::{FrameIndex, synchronise};
use tiepoint_cloud::{CloudSource, OpenOptions, open_path};

fn index(name: &str) -> FrameIndex {
    let p = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("sample_data/site")
        .join(name);
    match open_path(&p, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap()
    {
        CloudSource::Capture { capture, .. } => capture.index,
        _ => panic!("not a capture"),
    }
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
    assert_eq!(r.matches.len(), ne.frames.len());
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
        !out.status.success()
            && String::from_utf8_lossy(&out.stderr).contains("needs packet timestamps")
    );
}
