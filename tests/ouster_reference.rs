//! The Ouster decoder against Ouster's own SDK: five real captures (legacy, single, dual and
//! low-data-rate profiles; 32 and 128 beams) decoded by ouster-sdk 1.0.1
//! (`tests/fixtures/ouster/make_ouster_sdk_reference.py`), and ouster-sdk's MD5 digests of
//! the decoded fields shipped with the captures.

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::Command;

use md5::{Digest, Md5};
use tiepoint_cloud::ouster::{Profile, raw_ouster_frame};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{CloudSource, OpenOptions, ReturnType, open_path};

const CAPTURES: [&str; 5] = [
    "OS-0-128-U1_v2.3.0_1024x10",
    "OS-0-32-U1_v2.2.0_1024x10",
    "OS-1-32-G_v2.1.1_1024x10",
    "OS-2-128-U1_v2.3.0_1024x10",
    "OS-2-32-U0_v2.0.0_1024x10",
];

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/ouster")
        .join(name)
}

fn open(name: &str, options: &OpenOptions) -> Result<CloudSource, tiepoint_cloud::OpenError> {
    open_path(&fixture(&format!("{name}.pcap")), options, &mut |_| {
        ControlFlow::Continue(())
    })
}

/// The reference PCD: per non-zero return, (row, column, return) → xyz.
fn reference(name: &str) -> HashMap<(u16, u16, u8), [f32; 3]> {
    let bytes = std::fs::read(fixture(&format!("{name}_ouster_sdk_scan.pcd"))).unwrap();
    let marker = b"DATA binary\n";
    let at = bytes
        .windows(marker.len())
        .position(|w| w == marker)
        .unwrap()
        + marker.len();
    bytes[at..]
        .chunks_exact(17)
        .map(|r| {
            let f = |o: usize| f32::from_le_bytes(r[o..o + 4].try_into().unwrap());
            let u = |o: usize| u16::from_le_bytes(r[o..o + 2].try_into().unwrap());
            ((u(12), u(14), r[16]), [f(0), f(4), f(8)])
        })
        .collect()
}

fn md5_of<T: Copy>(v: &[T], to_bytes: impl Fn(T) -> Vec<u8>) -> String {
    let mut h = Md5::new();
    for x in v {
        h.update(to_bytes(*x));
    }
    h.finalize().iter().map(|b| format!("{b:02x}")).collect()
}

#[test]
fn every_capture_decodes_as_ouster_sdk_decodes_it() {
    for name in CAPTURES {
        let mut source = open(name, &OpenOptions::default()).unwrap();
        let CloudSource::Ouster { capture, .. } = &source else {
            panic!("{name}: not opened as an Ouster capture");
        };
        assert_eq!(capture.index.frames.len(), 1, "{name}");
        let (w, h) = (
            capture.index.metadata.columns_per_frame,
            capture.index.metadata.pixels_per_column,
        );
        let dual = capture.index.metadata.profile == Profile::DualReturn;
        let cloud = source.frame(0, &DecodeOptions::default()).unwrap();
        let refs = reference(name);
        assert_eq!(cloud.len(), refs.len(), "{name}: valid returns");
        let ring = cloud.ring.as_ref().unwrap();
        let az = cloud.azimuth_deg.as_ref().unwrap();
        let kind = cloud.return_type.as_ref().unwrap();
        let mut d: Vec<f64> = (0..cloud.len())
            .map(|i| {
                let row = (h - 1) as u16 - ring[i];
                let col = ((1.0 - f64::from(az[i]) / 360.0) * w as f64).round() as usize % w;
                let ret = u8::from(kind[i] == ReturnType::SecondStrongest);
                assert!(!dual || kind[i] != ReturnType::Single, "{name}");
                let r = refs.get(&(row, col as u16, ret)).unwrap_or_else(|| {
                    panic!("{name}: pixel {row},{col} return {ret} not in the reference")
                });
                let p = cloud.position_f64(i);
                ((p[0] - f64::from(r[0])).powi(2)
                    + (p[1] - f64::from(r[1])).powi(2)
                    + (p[2] - f64::from(r[2])).powi(2))
                .sqrt()
            })
            .collect();
        d.sort_by(f64::total_cmp);
        let (median, max) = (d[d.len() / 2], d[d.len() - 1]);
        eprintln!(
            "{name}: {} points, median {:.4} mm, max {:.4} mm",
            d.len(),
            median * 1e3,
            max * 1e3
        );
        // The issue asks for < 1 mm and < 1 cm; f32 positions give a few µm.
        assert!(
            median < 1e-5 && max < 1e-4,
            "{name}: median {median} m, max {max} m"
        );
        // Times within the frame: one rotation, from 0 at its first column.
        let t = cloud.time_offset_us.as_ref().unwrap();
        let t_max = t.iter().copied().fold(0.0f32, f32::max);
        assert!(t.iter().all(|&x| x >= 0.0), "{name}");
        assert!((40_000.0..110_000.0).contains(&t_max), "{name}: {t_max} µs");
    }
}

#[test]
fn the_raw_fields_match_ouster_sdks_digests() {
    for name in CAPTURES {
        let source = open(name, &OpenOptions::default()).unwrap();
        let CloudSource::Ouster { mut capture, .. } = source else {
            panic!("{name}");
        };
        let c = capture.as_mut();
        let raw = raw_ouster_frame(&mut c.reader, &c.index, 0).unwrap();
        let text = std::fs::read_to_string(fixture(&format!("{name}_digest.json"))).unwrap();
        let digest: serde_json::Value = serde_json::from_str(&text).unwrap();
        let scan = &digest["scans"][0];
        assert_eq!(
            scan["FRAME_ID"].as_str().unwrap(),
            c.index.frames[0].frame_id.to_string(),
            "{name}"
        );
        let ours: Vec<(&str, String)> = vec![
            ("RANGE", md5_of(&raw.range, |x| x.to_le_bytes().to_vec())),
            ("RANGE2", md5_of(&raw.range2, |x| x.to_le_bytes().to_vec())),
            ("REFLECTIVITY", md5_of(&raw.reflectivity, |x| vec![x])),
            ("REFLECTIVITY2", md5_of(&raw.reflectivity2, |x| vec![x])),
            ("SIGNAL", md5_of(&raw.signal, |x| x.to_le_bytes().to_vec())),
            (
                "SIGNAL2",
                md5_of(&raw.signal2, |x| x.to_le_bytes().to_vec()),
            ),
            (
                "NEAR_IR",
                md5_of(&raw.near_ir, |x| x.to_le_bytes().to_vec()),
            ),
            (
                "TIMESTAMP",
                md5_of(&raw.timestamp, |x| x.to_le_bytes().to_vec()),
            ),
            (
                "STATUS",
                md5_of(&raw.status, |x| u64::from(x).to_le_bytes().to_vec()),
            ),
            (
                "MEASUREMENT_ID",
                md5_of(&raw.measurement_id, |x| x.to_le_bytes().to_vec()),
            ),
        ];
        let mut checked = 0;
        for (field, hash) in ours {
            if let Some(want) = scan.get(field).and_then(|v| v.as_str()) {
                assert_eq!(hash, want, "{name}: {field}");
                checked += 1;
            }
        }
        assert!(checked >= 6, "{name}: only {checked} fields checked");
    }
}

#[test]
fn info_reports_the_vendor_model_firmware_and_profile() {
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(["info", "--json"])
        .arg(fixture("OS-0-32-U1_v2.2.0_1024x10.pcap"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["sensor_vendor"], "Ouster");
    assert_eq!(v["sensor_model"], "OS-0-32-U1");
    assert_eq!(v["firmware"], "v2.2.0-rc.2-17-gbc0879e");
    assert_eq!(v["profile"], "RNG19_RFL8_SIG16_NIR16_DUAL");
    assert_eq!(v["frame_count"], 1);
    assert_eq!(v["frames"][0]["points"], 21803);
    assert!(
        v["metadata"]
            .as_str()
            .unwrap()
            .ends_with("OS-0-32-U1_v2.2.0_1024x10.json")
    );
}

#[test]
fn metadata_that_does_not_fit_the_packets_is_a_sentence() {
    // 128 beams of 12 bytes: packets of 24832 bytes, where this capture's are 6464.
    let options = OpenOptions {
        ouster_metadata: Some(fixture("OS-2-128-U1_v2.3.0_1024x10.json")),
        ..Default::default()
    };
    let e = open("OS-1-32-G_v2.1.1_1024x10", &options)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("24832 bytes") && e.contains("6464 bytes"), "{e}");
    assert!(e.contains("is the metadata this sensor's"), "{e}");
    // The same packet size, another sensor: the initialisation ids differ, and it says so.
    let options = OpenOptions {
        ouster_metadata: Some(fixture("OS-0-128-U1_v2.3.0_1024x10.json")),
        ..Default::default()
    };
    let source = open("OS-0-32-U1_v2.2.0_1024x10", &options).unwrap();
    let CloudSource::Ouster { capture, .. } = &source else {
        panic!()
    };
    assert!(
        capture
            .index
            .warnings
            .iter()
            .any(|w| w.contains("initialisation id")),
        "{:?}",
        capture.index.warnings
    );
    // No metadata at all: the Velodyne reading finds nothing and says what to give.
    let dir = tempfile::tempdir().unwrap();
    let lone = dir.path().join("lone.pcap");
    std::fs::copy(fixture("OS-1-32-G_v2.1.1_1024x10.pcap"), &lone).unwrap();
    let e = open_path(&lone, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("--metadata") && e.contains("lone.json"), "{e}");
    // Broken metadata beside it: which file, what is wrong.
    std::fs::write(
        dir.path().join("lone.json"),
        "{\"beam_altitude_angles\": [1], \"beam_azimuth_angles\": []}",
    )
    .unwrap();
    let e = open_path(&lone, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .err()
    .unwrap()
    .to_string();
    assert!(e.contains("lone.json") && e.contains("not usable"), "{e}");
}

#[test]
fn a_cut_or_damaged_ouster_capture_reads_what_is_there() {
    let bytes = std::fs::read(fixture("OS-2-128-U1_v2.3.0_1024x10.pcap")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        fixture("OS-2-128-U1_v2.3.0_1024x10.json"),
        dir.path().join("cut.json"),
    )
    .unwrap();
    let cut = dir.path().join("cut.pcap");
    for len in [bytes.len() / 2 + 7, bytes.len() / 3, 30_000] {
        std::fs::write(&cut, &bytes[..len]).unwrap();
        let mut source = open_path(&cut, &OpenOptions::default(), &mut |_| {
            ControlFlow::Continue(())
        })
        .unwrap();
        let CloudSource::Ouster { capture, .. } = &source else {
            panic!()
        };
        assert!(
            capture
                .index
                .warnings
                .iter()
                .any(|w| w.contains("mid-record")),
            "{len}"
        );
        assert!(capture.index.missing_columns > 0, "{len}");
        let cloud = source.frame(0, &DecodeOptions::default()).unwrap();
        assert!(
            !cloud.is_empty() && cloud.len() < 119_682,
            "{len}: {}",
            cloud.len()
        );
    }
    // Noise over the packets: no panic, whatever is read.
    let mut noisy = bytes.clone();
    let mut x = 12345u32;
    for b in noisy.iter_mut().skip(200) {
        x = x.wrapping_mul(1_103_515_245).wrapping_add(12345);
        if x.is_multiple_of(7) {
            *b = (x >> 16) as u8;
        }
    }
    std::fs::write(&cut, &noisy).unwrap();
    if let Ok(mut source) = open_path(&cut, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    }) {
        for k in 0..source.frame_count() {
            let _ = source.frame(k, &DecodeOptions::default());
        }
    }
}
