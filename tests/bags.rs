//! ROS 2 bags written by rosbags (PyPI, pure Python; `tests/fixtures/bags/make_rosbags.py`):
//! a VelodyneScan topic reads back to the same frames as the pcap its packets came from, and
//! a PointCloud2 topic to the cloud it was written with. Damaged and wrong bags are
//! sentences.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::Command;

use tiepoint_cloud::formats::pcd::read_pcd;
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{CloudSource, Format, OpenOptions, open_path};

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn open(path: &Path, options: &OpenOptions) -> Result<CloudSource, tiepoint_cloud::OpenError> {
    open_path(path, options, &mut |_| ControlFlow::Continue(()))
}

fn topic(t: &str) -> OpenOptions {
    OpenOptions {
        topic: Some(t.into()),
        ..Default::default()
    }
}

#[test]
fn velodyne_packets_in_a_bag_give_the_pcaps_frames() {
    for (storage, file) in [
        ("sqlite", "vlp32c_sqlite.db3"),
        ("mcap", "vlp32c_mcap.mcap"),
    ] {
        velodyne_packets_in(storage, file);
    }
}

fn velodyne_packets_in(storage: &str, file: &str) {
    let bag_dir = fixtures().join(format!("bags/vlp32c_{storage}"));
    let mut pcap = open(
        &fixtures().join("velodyne/vlp32c_5_half_scans.pcap"),
        &OpenOptions::default(),
    )
    .unwrap();
    // The folder, its metadata.yaml and its .db3 all open the same bag.
    for path in [
        bag_dir.clone(),
        bag_dir.join("metadata.yaml"),
        bag_dir.join(file),
    ] {
        let mut bag = open(&path, &OpenOptions::default()).unwrap();
        assert_eq!(bag.format(), Format::Ros2Bag);
        let CloudSource::Velodyne { capture, .. } = &bag else {
            panic!("{}: not a capture", path.display())
        };
        let origin = capture.bag.as_ref().unwrap();
        assert_eq!(origin.topic.name, "/velodyne_packets");
        assert_eq!(origin.packets, 379);
        // The other readable topic is named, with how to choose it.
        assert!(
            capture
                .index
                .warnings
                .iter()
                .any(|w| w.contains("/velodyne_points") && w.contains("--topic")),
            "{:?}",
            capture.index.warnings
        );
        assert_eq!(bag.frame_count(), pcap.frame_count());
        for k in 0..bag.frame_count() {
            let a = bag.frame(k, &DecodeOptions::default()).unwrap();
            let b = pcap.frame(k, &DecodeOptions::default()).unwrap();
            assert_eq!(a.positions, b.positions, "frame {k}");
            assert_eq!(a.meta.start_time_us, b.meta.start_time_us, "frame {k}");
            assert_eq!(a.time_offset_us, b.time_offset_us, "frame {k}");
        }
    }
}

#[test]
fn a_point_cloud_topic_reads_back_as_written() {
    for storage in ["sqlite", "mcap"] {
        point_clouds_in(storage);
    }
}

fn point_clouds_in(storage: &str) {
    let mut bag = open(
        &fixtures().join(format!("bags/vlp32c_{storage}")),
        &topic("/velodyne_points"),
    )
    .unwrap();
    assert!(matches!(bag, CloudSource::BagClouds { .. }));
    assert_eq!(bag.frame_count(), 2);
    let reference = read_pcd(
        &std::fs::read(fixtures().join("velodyne/vlp32c_5_half_scans_velodyne_decoder_scan.pcd"))
            .unwrap(),
    )
    .unwrap();
    for k in 0..2 {
        let c = bag.frame(k, &DecodeOptions::default()).unwrap();
        assert_eq!(c.len(), reference.len());
        for i in 0..c.len() {
            assert_eq!(c.position_f64(i), reference.position_f64(i), "point {i}");
        }
        assert_eq!(c.intensity, reference.intensity);
        assert_eq!(c.ring, reference.ring);
        // `time`: seconds after the stamp, 0 to 0.1 s.
        let t = c.time_offset_us.as_ref().unwrap();
        assert_eq!(t[0], 0.0);
        assert!(
            (t[t.len() - 1] - 100_000.0).abs() < 1.0,
            "{}",
            t[t.len() - 1]
        );
        assert_eq!(
            c.meta.start_time_us.unwrap() - bag.frame_meta(0).unwrap().start_time_us.unwrap(),
            k as i64 * 100_000
        );
    }
}

#[test]
fn a_wrong_topic_or_a_damaged_bag_is_a_sentence() {
    let bag = fixtures().join("bags/vlp32c_sqlite");
    let e = open(&bag, &topic("/chatter")).err().unwrap().to_string();
    assert!(
        e.contains("std_msgs/msg/String") && e.contains("does not read"),
        "{e}"
    );
    let e = open(&bag, &topic("/nope")).err().unwrap().to_string();
    assert!(
        e.contains("no topic /nope")
            && e.contains("/velodyne_packets (velodyne_msgs/msg/VelodyneScan, 13 messages)"),
        "{e}"
    );
    // A cut database: SQLite says where; no panic.
    let dir = tempfile::tempdir().unwrap();
    let bytes = std::fs::read(bag.join("vlp32c_sqlite.db3")).unwrap();
    for len in [100, 4096, bytes.len() / 2] {
        let cut = dir.path().join(format!("cut{len}.db3"));
        std::fs::write(&cut, &bytes[..len]).unwrap();
        match open(&cut, &OpenOptions::default()) {
            Err(e) => assert!(e.to_string().contains(&format!("cut{len}.db3")), "{e}"),
            Ok(mut s) => {
                for k in 0..s.frame_count() {
                    let _ = s.frame(k, &DecodeOptions::default());
                }
            }
        }
    }
    // A cut MCAP file: where, and no panic.
    let mcap = std::fs::read(fixtures().join("bags/vlp32c_mcap/vlp32c_mcap.mcap")).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &mcap[..mcap.len() / 2]).unwrap();
    let e = open(&cut, &OpenOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("cut.mcap") && e.contains("damaged or cut"),
        "{e}"
    );
    // A folder that is not a bag, and metadata that lists a missing file.
    let e = open(dir.path(), &OpenOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no metadata.yaml, nor a bag folder"), "{e}");
    let meta = std::fs::read_to_string(bag.join("metadata.yaml")).unwrap();
    std::fs::write(dir.path().join("metadata.yaml"), meta).unwrap();
    let e = open(dir.path(), &OpenOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("vlp32c_sqlite.db3, which is not there"), "{e}");
}

#[test]
fn info_names_the_bag_topic() {
    let out = Command::new(env!("CARGO_BIN_EXE_tiepoint"))
        .args(["info", "--json"])
        .arg(fixtures().join("bags/vlp32c_sqlite"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["format"], "ros2-bag");
    assert_eq!(v["bag_topic"], "/velodyne_packets");
    assert_eq!(v["sensor_vendor"], "Velodyne");
    assert_eq!(v["sensor_model"], "VLP-32C");
}

#[test]
fn an_ouster_ros_bag_gives_the_pcaps_frame_with_the_metadata_it_carries() {
    let mut bag = open(
        &fixtures().join("bags/os0_32_sqlite"),
        &OpenOptions::default(),
    )
    .unwrap();
    let CloudSource::Ouster { capture, .. } = &bag else {
        panic!("not an Ouster capture")
    };
    // The IMU topic has the same type: the lidar one is chosen, the other named.
    assert_eq!(
        capture.bag.as_ref().unwrap().topic.name,
        "/ouster/lidar_packets"
    );
    assert!(
        capture
            .metadata_path
            .display()
            .to_string()
            .contains("/ouster/metadata")
    );
    let mut pcap = open(
        &fixtures().join("ouster/OS-0-32-U1_v2.2.0_1024x10.pcap"),
        &OpenOptions::default(),
    )
    .unwrap();
    assert_eq!(bag.frame_count(), pcap.frame_count());
    let a = bag.frame(0, &DecodeOptions::default()).unwrap();
    let b = pcap.frame(0, &DecodeOptions::default()).unwrap();
    assert_eq!(a.positions, b.positions);
    assert_eq!(a.time_offset_us, b.time_offset_us);
    assert_eq!(a.meta.start_time_us, b.meta.start_time_us);
    // The IMU topic holds no lidar packets: a sentence.
    let e = open(
        &fixtures().join("bags/os0_32_sqlite"),
        &topic("/ouster/imu_packets"),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("no lidar packets that fit its Ouster metadata"),
        "{e}"
    );
}

/// The layout bags are shared in (`../shared/data/hesai/xt32/<bag>/` beside a reference
/// scan): the folder above a bag opens its one bag; a folder of several, or of none, is a
/// sentence that says so.
#[test]
fn a_folder_holding_one_bag_opens_it_and_one_of_several_says_which() {
    let dir = tempfile::tempdir().unwrap();
    let outer = dir.path().join("xt32");
    let bag = outer.join("1673400677802009732");
    std::fs::create_dir_all(&bag).unwrap();
    let fixture = fixtures().join("hesai/xt32");
    for entry in std::fs::read_dir(&fixture).unwrap() {
        let p = entry.unwrap().path();
        let name = p.file_name().unwrap();
        if p.extension().is_some_and(|e| e == "pcd") {
            std::fs::copy(&p, outer.join(name)).unwrap();
        } else {
            std::fs::copy(&p, bag.join(name)).unwrap();
        }
    }
    let direct = open(&fixture, &OpenOptions::default()).unwrap();
    let source = open(&outer, &OpenOptions::default()).unwrap();
    assert_eq!(source.frame_count(), direct.frame_count());
    assert_eq!(source.path(), bag.as_path());
    let several = open(&fixtures().join("hesai"), &OpenOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        several.contains("ROS 2 bags (")
            && several.contains("xt32")
            && several.contains("open one"),
        "{several}"
    );
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let none = open(&empty, &OpenOptions::default())
        .err()
        .unwrap()
        .to_string();
    assert!(
        none.contains("no metadata.yaml, nor a bag folder"),
        "{none}"
    );
    assert_eq!(none.matches("empty").count(), 1, "{none}");
}
