//! Capture and cloud input: every container variant, damaged and hostile files, format
//! round trips, real LAS/LAZ files.

use std::io::Cursor;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use tiepoint_cloud::pcap::{PcapReader, PcapWriter, ethernet_udp_frame, udp_datagram};
use tiepoint_cloud::velodyne::{
    DecodeOptions, IndexOptions, LaserTable, SensorModel, build_index, decode_frame,
};
use tiepoint_cloud::{CloudSource, Format, OpenOptions, PointCloud, open_path};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures")
        .join(rel)
}

fn go(_: tiepoint_cloud::Progress) -> ControlFlow<()> {
    ControlFlow::Continue(())
}

/// (host ns, link-layer frame) of every record of a capture.
fn records(bytes: &[u8]) -> Vec<(i64, Vec<u8>)> {
    let mut r = PcapReader::new(Cursor::new(bytes.to_vec())).unwrap();
    let mut out = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        out.push((rec.timestamp_ns, rec.data.to_vec()));
    }
    out
}

fn classic(recs: &[(i64, Vec<u8>)], nanos: bool, big_endian: bool) -> Vec<u8> {
    if !big_endian {
        let mut w = PcapWriter::new(Vec::new(), nanos).unwrap();
        for (t, f) in recs {
            w.write_frame(*t, f).unwrap();
        }
        return w.into_inner();
    }
    let mut o = Vec::new();
    let magic: u32 = if nanos { 0xa1b2_3c4d } else { 0xa1b2_c3d4 };
    o.extend_from_slice(&magic.to_be_bytes());
    o.extend_from_slice(&2u16.to_be_bytes());
    o.extend_from_slice(&4u16.to_be_bytes());
    o.extend_from_slice(&[0; 8]);
    o.extend_from_slice(&65535u32.to_be_bytes());
    o.extend_from_slice(&1u32.to_be_bytes());
    for (t, f) in recs {
        let frac = if nanos {
            t % 1_000_000_000
        } else {
            t % 1_000_000_000 / 1000
        };
        o.extend_from_slice(&((t / 1_000_000_000) as u32).to_be_bytes());
        o.extend_from_slice(&(frac as u32).to_be_bytes());
        o.extend_from_slice(&(f.len() as u32).to_be_bytes());
        o.extend_from_slice(&(f.len() as u32).to_be_bytes());
        o.extend_from_slice(f);
    }
    o
}

fn pcapng(recs: &[(i64, Vec<u8>)], big_endian: bool) -> Vec<u8> {
    let u32b = |v: u32| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let u16b = |v: u16| {
        if big_endian {
            v.to_be_bytes()
        } else {
            v.to_le_bytes()
        }
    };
    let mut o = Vec::new();
    let block = |o: &mut Vec<u8>, kind: u32, body: &[u8]| {
        let pad = (4 - body.len() % 4) % 4;
        let total = (12 + body.len() + pad) as u32;
        o.extend_from_slice(&u32b(kind));
        o.extend_from_slice(&u32b(total));
        o.extend_from_slice(body);
        o.extend_from_slice(&vec![0; pad]);
        o.extend_from_slice(&u32b(total));
    };
    let mut shb = Vec::new();
    shb.extend_from_slice(&u32b(0x1a2b_3c4d));
    shb.extend_from_slice(&u16b(1));
    shb.extend_from_slice(&u16b(0));
    shb.extend_from_slice(&[0xff; 8]);
    block(&mut o, 0x0a0d_0d0a, &shb);
    // Interface with nanosecond timestamps (if_tsresol = 9).
    let mut idb = Vec::new();
    idb.extend_from_slice(&u16b(1));
    idb.extend_from_slice(&u16b(0));
    idb.extend_from_slice(&u32b(65535));
    idb.extend_from_slice(&u16b(9));
    idb.extend_from_slice(&u16b(1));
    idb.extend_from_slice(&[9, 0, 0, 0]);
    idb.extend_from_slice(&[0; 4]);
    block(&mut o, 1, &idb);
    // A name-resolution block in the middle, which readers must skip.
    block(&mut o, 4, &[0; 4]);
    for (t, f) in recs {
        let mut epb = Vec::new();
        epb.extend_from_slice(&u32b(0));
        epb.extend_from_slice(&u32b((*t as u64 >> 32) as u32));
        epb.extend_from_slice(&u32b(*t as u32));
        epb.extend_from_slice(&u32b(f.len() as u32));
        epb.extend_from_slice(&u32b(f.len() as u32));
        epb.extend_from_slice(f);
        let pad = (4 - f.len() % 4) % 4;
        epb.extend_from_slice(&vec![0; pad]);
        block(&mut o, 6, &epb);
    }
    o
}

fn vlan(recs: &[(i64, Vec<u8>)]) -> Vec<(i64, Vec<u8>)> {
    recs.iter()
        .map(|(t, f)| {
            let mut g = f[..12].to_vec();
            g.extend_from_slice(&[0x81, 0x00, 0x00, 0x2a]);
            g.extend_from_slice(&f[12..]);
            (*t, g)
        })
        .collect()
}

fn index_and_frames(bytes: Vec<u8>) -> (Vec<u32>, Vec<PointCloud>) {
    let mut r = PcapReader::new(Cursor::new(bytes)).unwrap();
    let index = build_index(&mut r, &IndexOptions::default(), &mut go).unwrap();
    let frames = (0..index.frames.len())
        .map(|k| decode_frame(&mut r, &index, k, &DecodeOptions::default()).unwrap())
        .collect();
    (index.frames.iter().map(|f| f.points).collect(), frames)
}

#[test]
fn every_container_variant_decodes_to_the_same_points() {
    let original = std::fs::read(fixture("velodyne/vlp16_dual_4scans.pcap")).unwrap();
    let recs = records(&original);
    let (points, frames) = index_and_frames(original.clone());
    assert_eq!(points.len(), 5);
    for (k, f) in frames.iter().enumerate() {
        assert_eq!(
            f.len() as u32,
            points[k],
            "the index counts what the decoder emits"
        );
    }
    let variants: Vec<(&str, Vec<u8>)> = vec![
        ("pcap ns", classic(&recs, true, false)),
        ("pcap big-endian", classic(&recs, false, true)),
        ("pcap big-endian ns", classic(&recs, true, true)),
        ("pcapng", pcapng(&recs, false)),
        ("pcapng big-endian", pcapng(&recs, true)),
        ("VLAN", classic(&vlan(&recs), false, false)),
    ];
    for (name, bytes) in variants {
        let (p, f) = index_and_frames(bytes);
        assert_eq!(p, points, "{name}");
        for (a, b) in f.iter().zip(&frames) {
            assert_eq!(a.positions, b.positions, "{name}");
            assert_eq!(a.meta.start_time_us, b.meta.start_time_us, "{name}");
        }
    }
}

#[test]
fn packet_loss_is_survived_and_counted() {
    let recs = records(&std::fs::read(fixture("velodyne/vlp32c_5_half_scans.pcap")).unwrap());
    let kept: Vec<_> = recs
        .iter()
        .enumerate()
        .filter(|(i, _)| i % 10 != 5)
        .map(|(_, r)| r.clone())
        .collect();
    let dropped = recs.len() - kept.len();
    let mut r = PcapReader::new(Cursor::new(classic(&kept, false, false))).unwrap();
    let index = build_index(&mut r, &IndexOptions::default(), &mut go).unwrap();
    assert_eq!(index.frames.len(), 6);
    assert!(
        (index.lost_packets as i64 - dropped as i64).abs() <= 2,
        "lost {} of {dropped}",
        index.lost_packets
    );
    for k in 0..index.frames.len() {
        let f = decode_frame(&mut r, &index, k, &DecodeOptions::default()).unwrap();
        assert_eq!(f.len() as u32, index.frames[k].points);
    }
}

#[test]
fn two_sensors_in_one_capture_are_told_apart_by_port() {
    let a = records(&std::fs::read(fixture("velodyne/vlp32c_5_half_scans.pcap")).unwrap());
    let b = records(&std::fs::read(fixture("velodyne/vlp16_dual_4scans.pcap")).unwrap());
    let mut both: Vec<(i64, Vec<u8>)> = a.clone();
    for (t, f) in &b {
        let udp = udp_datagram(tiepoint_cloud::pcap::LinkType::ETHERNET, f).unwrap();
        both.push((
            *t,
            ethernet_udp_frame([192, 168, 1, 201], [255; 4], 2369, 2369, udp.payload),
        ));
    }
    let bytes = classic(&both, false, false);
    let mut r = PcapReader::new(Cursor::new(bytes.clone())).unwrap();
    let first = build_index(&mut r, &IndexOptions::default(), &mut go).unwrap();
    assert_eq!(first.model, SensorModel::Vlp32c);
    assert!(
        first
            .warnings
            .iter()
            .any(|w| w.contains("more than one sensor")),
        "{:?}",
        first.warnings
    );
    let mut r = PcapReader::new(Cursor::new(bytes)).unwrap();
    let options = IndexOptions {
        source: tiepoint_cloud::velodyne::DataSource {
            src_ip: None,
            port: Some(2369),
        },
        ..Default::default()
    };
    let second = build_index(&mut r, &options, &mut go).unwrap();
    assert_eq!(second.model, SensorModel::Vlp16);
    assert_eq!(second.frames.len(), 5);
}

/// A small deterministic generator for the damage tests.
struct Lcg(u64);
impl Lcg {
    fn next(&mut self) -> u64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        self.0 >> 33
    }
}

fn try_everything(path: &Path) {
    // Whatever happens must be a Result, never a panic; frames that index must decode.
    if let Ok(mut s) = open_path(path, &OpenOptions::default(), &mut go) {
        for k in 0..s.frame_count().min(8) {
            let _ = s.frame(k, &DecodeOptions::default());
        }
    }
}

#[test]
fn truncated_and_mutated_files_give_errors_not_panics() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Lcg(7);
    for name in [
        "velodyne/hdl32e_moving_gprmc.pcap",
        "velodyne/vlp16_dual_4scans.pcap",
        "velodyne/vlp32c_reference_scan_1713492677464078412.pcd",
        "pointclouds/epsg_4326.las",
    ] {
        let bytes = std::fs::read(fixture(name)).unwrap();
        let ext = Path::new(name)
            .extension()
            .unwrap()
            .to_string_lossy()
            .to_string();
        for round in 0..24 {
            let mut b = bytes.clone();
            if round % 3 == 0 {
                b.truncate((rng.next() as usize) % b.len());
            } else {
                for _ in 0..(1 + rng.next() % 64) {
                    let i = (rng.next() as usize) % b.len();
                    b[i] = rng.next() as u8;
                }
            }
            let p = dir.path().join(format!("damaged_{round}.{ext}"));
            std::fs::write(&p, &b).unwrap();
            try_everything(&p);
        }
    }
    // Random bytes under every extension.
    for ext in ["pcap", "pcd", "ply", "csv", "las", "laz", "xyz"] {
        for round in 0..8 {
            let b: Vec<u8> = (0..(rng.next() % 4096)).map(|_| rng.next() as u8).collect();
            let p = dir.path().join(format!("random_{round}.{ext}"));
            std::fs::write(&p, &b).unwrap();
            try_everything(&p);
        }
    }
}

#[test]
fn truncated_capture_keeps_its_complete_frames_and_says_so() {
    let bytes = std::fs::read(fixture("velodyne/vlp16_dual_4scans.pcap")).unwrap();
    let cut = bytes[..bytes.len() - 700].to_vec();
    let mut r = PcapReader::new(Cursor::new(cut)).unwrap();
    let index = build_index(&mut r, &IndexOptions::default(), &mut go).unwrap();
    assert!(
        index
            .warnings
            .iter()
            .any(|w| w.contains("ends mid-record at byte")),
        "{:?}",
        index.warnings
    );
    // The cut packet was the whole of the last, one-packet frame; the four full ones stay.
    assert_eq!(index.frames.len(), 4);
    assert!(index.frames.iter().all(|f| f.points > 14_000));
}

#[test]
fn hostile_lengths_are_refused_with_the_byte_offset() {
    let mut bytes = std::fs::read(fixture("velodyne/vlp16_600rpm.pcap")).unwrap();
    // Second record's captured length → 4 GB: that record is skipped, the rest is read, and
    // the warning names the byte and the length.
    let second = 24 + 16 + u32::from_le_bytes(bytes[32..36].try_into().unwrap()) as usize;
    bytes[second + 8..second + 12].copy_from_slice(&u32::MAX.to_le_bytes());
    let mut r = PcapReader::new(Cursor::new(bytes)).unwrap();
    let index = build_index(&mut r, &IndexOptions::default(), &mut go).unwrap();
    assert!(
        index
            .warnings
            .iter()
            .any(|w| w.contains(&format!("byte {second}:"))
                && w.contains("4294967295")
                && w.contains("skipped")),
        "{:?}",
        index.warnings
    );

    let recs = records(&std::fs::read(fixture("velodyne/vlp16_600rpm.pcap")).unwrap());
    let mut ng = pcapng(&recs[..3], false);
    let at = ng.len() - 40;
    // Find the last EPB's length field and make it absurd.
    let last_epb = (0..at)
        .rev()
        .find(|&i| ng[i..i + 4] == 6u32.to_le_bytes())
        .unwrap();
    ng[last_epb + 4..last_epb + 8].copy_from_slice(&0x7fff_fff0u32.to_le_bytes());
    let mut r = PcapReader::new(Cursor::new(ng)).unwrap();
    let mut err = None;
    loop {
        match r.next_record() {
            Ok(Some(_)) => continue,
            Ok(None) => break,
            Err(e) => {
                err = Some(e.to_string());
                break;
            }
        }
    }
    let e = err.expect("an error");
    assert!(e.contains(&format!("byte {last_epb}")), "{e}");
}

#[test]
fn not_a_capture_and_empty_files_are_named() {
    let dir = tempfile::tempdir().unwrap();
    let empty = dir.path().join("empty.pcap");
    std::fs::write(&empty, b"").unwrap();
    let e = open_path(&empty, &OpenOptions::default(), &mut go)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("empty.pcap") && e.contains("empty"), "{e}");
    let junk = dir.path().join("junk.bin");
    std::fs::write(&junk, [0u8, 1, 2, 3, 200, 201, 0, 0, 7]).unwrap();
    let e = open_path(&junk, &OpenOptions::default(), &mut go)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("junk.bin") && e.contains("not recognised"),
        "{e}"
    );
    // A capture with no Velodyne packets.
    let mut w = PcapWriter::new(Vec::new(), false).unwrap();
    w.write_udp(1_000_000_000, [10, 0, 0, 1], 53, b"not lidar")
        .unwrap();
    let p = dir.path().join("dns.pcap");
    std::fs::write(&p, w.into_inner()).unwrap();
    let e = open_path(&p, &OpenOptions::default(), &mut go)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("no Velodyne data packets"), "{e}");
}

#[test]
fn frames_round_trip_through_every_output_format() {
    let mut s = open_path(
        &fixture("velodyne/vlp32c_5_half_scans.pcap"),
        &OpenOptions::default(),
        &mut go,
    )
    .unwrap();
    let frame = s.frame(1, &DecodeOptions::default()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    for (ext, tol) in [("csv", 1e-4), ("pcd", 1e-6), ("ply", 1e-6), ("las", 1e-4)] {
        let path = dir.path().join(format!("frame.{ext}"));
        let mut bytes = Vec::new();
        match ext {
            "csv" => tiepoint_cloud::formats::csv::write_csv(&mut bytes, &frame).unwrap(),
            "pcd" => tiepoint_cloud::formats::pcd::write_pcd(&mut bytes, &frame).unwrap(),
            "ply" => tiepoint_cloud::formats::ply::write_ply(&mut bytes, &frame).unwrap(),
            _ => tiepoint_cloud::formats::las::write_las(&path, &frame).unwrap(),
        }
        if ext != "las" {
            std::fs::write(&path, &bytes).unwrap();
        }
        let mut back = open_path(&path, &OpenOptions::default(), &mut go).unwrap();
        assert!(
            matches!(back, CloudSource::Cloud { .. }),
            "{ext}: not a cloud"
        );
        let format = back.format();
        let cloud = back.frame(0, &DecodeOptions::default()).unwrap();
        assert_eq!(format.name(), ext);
        assert_eq!(cloud.len(), frame.len(), "{ext}");
        for i in (0..frame.len()).step_by(97) {
            let (a, b) = (frame.position_f64(i), cloud.position_f64(i));
            for k in 0..3 {
                assert!(
                    (a[k] - b[k]).abs() <= tol,
                    "{ext} point {i}: {a:?} vs {b:?}"
                );
            }
        }
        if ext == "csv" {
            assert!(
                String::from_utf8_lossy(&bytes)
                    .starts_with("x,y,z,intensity,ring,azimuth_deg,time_us,return\n")
            );
            assert_eq!(cloud.ring, frame.ring);
        }
    }
}

#[test]
fn real_las_and_laz_files() {
    let s = open_path(
        &fixture("pointclouds/autzen_trim.laz"),
        &OpenOptions::default(),
        &mut go,
    )
    .unwrap();
    assert_eq!(s.format(), Format::Laz);
    let mut s = s;
    let cloud = s.frame(0, &DecodeOptions::default()).unwrap();
    assert_eq!(cloud.len(), 110_000);
    assert!(cloud.rgb.is_some() && cloud.time_offset_us.is_some());
    let (lo, hi) = cloud.bounds().unwrap();
    assert!(lo[0] > 636_000.0 && hi[0] < 637_200.0, "{lo:?} {hi:?}");
    // Projected feet near 6e5: the f32 positions keep millimetres thanks to the origin.
    assert!(cloud.origin[0] > 636_000.0);

    let s = open_path(
        &fixture("pointclouds/epsg_4326.las"),
        &OpenOptions::default(),
        &mut go,
    )
    .unwrap();
    let mut s = s;
    let cloud = s.frame(0, &DecodeOptions::default()).unwrap();
    assert_eq!(cloud.len(), 5380);
    let (lo, _) = cloud.bounds().unwrap();
    assert!((-94.7..-94.6).contains(&lo[0]));
    // Degrees keep ~1e-7° (1 cm) through the origin, not f32's 8e-6° at 94°.
    let p = cloud.position_f64(0);
    assert!(((p[0] * 1e7).round() - p[0] * 1e7).abs() < 2.0);
}

#[test]
fn ros_drivers_yaml_tables_match_the_built_in_ones() {
    for (file, model) in [
        (
            "calibration/ros-drivers_VeloView-VLP-32C.yaml",
            SensorModel::Vlp32c,
        ),
        ("calibration/ros-drivers_VLP16db.yaml", SensorModel::Vlp16),
        ("calibration/ros-drivers_32db.yaml", SensorModel::Hdl32e),
    ] {
        let text = std::fs::read_to_string(fixture(file)).unwrap();
        let t = LaserTable::from_ros_yaml(&text, file).unwrap();
        let b = LaserTable::built_in(model);
        assert_eq!(t.lasers.len(), b.lasers.len(), "{file}");
        assert_eq!(t.distance_resolution_m, b.distance_resolution_m, "{file}");
        for (x, y) in t.lasers.iter().zip(&b.lasers) {
            assert!((x.vertical_deg - y.vertical_deg).abs() < 0.01, "{file}");
            assert!(
                (x.azimuth_offset_deg - y.azimuth_offset_deg).abs() < 0.01,
                "{file}"
            );
        }
        assert_eq!(t.rings, b.rings, "{file}");
    }
    let e = LaserTable::from_ros_yaml("lasers: [{laser_id: 0}]", "bad.yaml")
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.yaml") && e.contains("16 or 32"), "{e}");
}

#[test]
fn indexing_reports_progress_and_can_be_cancelled() {
    // A 20 MB capture: the pass reports progress every 4 MB; breaking stops it.
    let recs = records(&std::fs::read(fixture("velodyne/vlp16_dual_4scans.pcap")).unwrap());
    let mut many = Vec::new();
    for round in 0..30i64 {
        for (t, f) in &recs {
            many.push((t + round * 1_000_000_000, f.clone()));
        }
    }
    let bytes = classic(&many, false, false);
    let mut calls = Vec::new();
    let mut r = PcapReader::new(Cursor::new(bytes.clone())).unwrap();
    build_index(&mut r, &IndexOptions::default(), &mut |p| {
        calls.push(p.bytes_done);
        ControlFlow::Continue(())
    })
    .unwrap();
    assert!(
        calls.len() >= 4 && calls.windows(2).all(|w| w[0] <= w[1]),
        "{calls:?}"
    );
    assert_eq!(*calls.last().unwrap(), bytes.len() as u64);
    let mut r = PcapReader::new(Cursor::new(bytes)).unwrap();
    let e = build_index(&mut r, &IndexOptions::default(), &mut |_| {
        ControlFlow::Break(())
    })
    .unwrap_err();
    assert!(e.to_string().contains("cancelled"), "{e}");
}
