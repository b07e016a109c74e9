//! The Hesai decoder against nebula (tier4's Hesai driver): five real sensors recorded as
//! ROS 2 bags (`PandarScan`, SQLite) with nebula's decoded reference scan of each
//! (`tests/fixtures/hesai`, trimmed by its `make_fixtures.py`).

mod common;

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use common::{nn_distances, stats};
use tiepoint_cloud::formats::pcd::read_pcd;
use tiepoint_cloud::hesai::HesaiModel;
use tiepoint_cloud::pcap::{PcapReader, PcapWriter};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{CloudSource, Format, OpenOptions, PointCloud, open_path};

fn fixture(model: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/hesai")
        .join(model)
}

fn open(path: &Path, options: &OpenOptions) -> Result<CloudSource, tiepoint_cloud::OpenError> {
    open_path(path, options, &mut |_| ControlFlow::Continue(()))
}

fn reference(model: &str) -> PointCloud {
    let dir = fixture(model);
    let pcd = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| p.extension().is_some_and(|e| e == "pcd"))
        .unwrap();
    read_pcd(&std::fs::read(pcd).unwrap()).unwrap()
}

/// The frame of `source` closest to the reference (lowest median nearest-neighbour
/// distance): nebula stamps its scans with sensor time, so the stamp alone does not say
/// which of ours it is.
fn best_frame(source: &mut CloudSource, reference: &PointCloud) -> (usize, PointCloud, Vec<f64>) {
    (0..source.frame_count())
        .map(|k| {
            let c = source.frame(k, &DecodeOptions::default()).unwrap();
            let d = nn_distances(reference, &c);
            (k, c, d)
        })
        .min_by(|a, b| stats(a.2.clone()).0.total_cmp(&stats(b.2.clone()).0))
        .unwrap()
}

#[test]
fn every_model_matches_nebulas_reference_scan() {
    let cases = [
        ("xt32", HesaiModel::PandarXT32),
        ("xt16", HesaiModel::PandarXT16),
        ("qt64", HesaiModel::PandarQT64),
        ("qt128", HesaiModel::PandarQT128),
        ("40p", HesaiModel::Pandar40P),
    ];
    for (dir, model) in cases {
        let mut source = open(&fixture(dir), &OpenOptions::default()).unwrap();
        assert_eq!(source.format(), Format::Ros2Bag);
        let CloudSource::Hesai { capture, .. } = &source else {
            panic!("{dir}: not opened as a Hesai capture");
        };
        assert_eq!(capture.index.model, model);
        let reference = reference(dir);
        let (k, ours, d) = best_frame(&mut source, &reference);
        let (median, p99, max) = stats(d);
        let ratio = ours.len() as f64 / reference.len() as f64;
        eprintln!(
            "{}: frame {k}: {} points, nebula {} ({:+.2} %); NN median {:.3} mm, 99 % {:.1} mm, max {:.0} mm",
            model.name(),
            ours.len(),
            reference.len(),
            (ratio - 1.0) * 100.0,
            median * 1e3,
            p99 * 1e3,
            max * 1e3
        );
        assert!(
            (ratio - 1.0).abs() < 0.01,
            "{dir}: {} points, nebula {}",
            ours.len(),
            reference.len()
        );
        assert!(median < 0.005, "{dir}: median {median} m");
        let t = ours.time_offset_us.as_ref().unwrap();
        let span =
            t.iter().copied().fold(f32::MIN, f32::max) - t.iter().copied().fold(f32::MAX, f32::min);
        assert!(
            (50_000.0..150_000.0).contains(&span),
            "{dir}: frame spans {span} µs"
        );
    }
}

#[test]
fn a_pcap_of_the_same_packets_gives_the_same_frames() {
    // The bag's packets written as UDP datagrams to a pcap, as a recorder on the sensor's
    // network would: the pcap path and the bag path meet in the same decoder.
    let mut bag = open(&fixture("xt32"), &OpenOptions::default()).unwrap();
    let CloudSource::Hesai { capture, .. } = &mut bag else {
        panic!()
    };
    let reader = &mut capture.reader;
    reader.seek_to(24).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let pcap = dir.path().join("xt32.pcap");
    let mut w = PcapWriter::new(std::fs::File::create(&pcap).unwrap(), true).unwrap();
    while let Ok(Some(r)) = reader.next_record() {
        w.write_frame(r.timestamp_ns, r.data).unwrap();
    }
    drop(w);
    let mut from_pcap = open(&pcap, &OpenOptions::default()).unwrap();
    assert_eq!(from_pcap.format(), Format::Pcap);
    assert_eq!(from_pcap.frame_count(), bag.frame_count());
    for k in 0..bag.frame_count() {
        let a = bag.frame(k, &DecodeOptions::default()).unwrap();
        let b = from_pcap.frame(k, &DecodeOptions::default()).unwrap();
        assert_eq!(a.positions, b.positions, "frame {k}");
        assert_eq!(a.time_offset_us, b.time_offset_us, "frame {k}");
    }
    let _ = PcapReader::new(std::fs::File::open(&pcap).unwrap()).unwrap();
}

#[test]
fn a_wrong_angle_table_is_a_sentence() {
    let dir = tempfile::tempdir().unwrap();
    let table = dir.path().join("xt16.csv");
    std::fs::write(&table, "Laser id,Elevation,Azimuth\n1,15,0\n2,13,0\n").unwrap();
    let options = OpenOptions {
        hesai_calibration: Some(table.clone()),
        ..Default::default()
    };
    let e = open(&fixture("xt32"), &options).err().unwrap().to_string();
    assert!(
        e.contains("2 channels") && e.contains("PandarXT32, which has 32"),
        "{e}"
    );
    std::fs::write(&table, "nothing").unwrap();
    let e = open(&fixture("xt32"), &options).err().unwrap().to_string();
    assert!(e.contains("xt16.csv has no rows"), "{e}");
}

#[test]
fn an_angle_table_for_another_sensor_is_said_to_be_unused() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .arg("info")
        .arg(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("tests/fixtures/velodyne/vlp16_dual_4scans.pcap"),
        )
        .arg("--calibration")
        .arg(
            Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("crates/tiepoint-cloud/src/hesai/calibration/PandarXT32.csv"),
        )
        .output()
        .unwrap();
    assert!(out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("it is a Velodyne capture")
            && err.contains("a Hesai angle table) was not used"),
        "{err}"
    );
}
