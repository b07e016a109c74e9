//! The decoder against independent references: nebula's decoded scans of the same packets
//! (tier4/nebula decoder ground truth), and the GPRMC fixes of a real HDL-32E capture.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use tiepoint_cloud::velodyne::{Convention, DecodeOptions, NmeaSentence, ReturnMode, SensorModel};
mod common;

use common::{nn_distances, stats};
use tiepoint_cloud::{CloudSource, OpenOptions, PointCloud, formats::pcd::read_pcd, open_path};

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/velodyne")
        .join(name)
}

fn open(name: &str) -> CloudSource {
    open_path(&fixture(name), &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .unwrap()
}

/// The decoded frame that matches the reference scan best (lowest median nearest-neighbour
/// distance). nebula stamps a scan with a host-clock time that is neither its first nor its
/// last packet, and this capture's host clock runs ~51 s ahead of the sensor's, so the stamp
/// only says which part of the capture to look at.
fn best_frame(source: &mut CloudSource, reference: &PointCloud) -> (usize, PointCloud, Vec<f64>) {
    let options = DecodeOptions {
        convention: Convention::Ros,
        ..Default::default()
    };
    (0..source.frame_count())
        .map(|k| {
            let cloud = source.frame(k, &options).unwrap();
            let d = nn_distances(reference, &cloud);
            (k, cloud, d)
        })
        .min_by(|a, b| stats(a.2.clone()).0.total_cmp(&stats(b.2.clone()).0))
        .unwrap()
}

#[test]
fn vlp32c_matches_nebula_reference_scan() {
    let mut source = open("vlp32c_5_half_scans.pcap");
    let CloudSource::Velodyne { capture, .. } = &source else {
        panic!("not a capture")
    };
    assert_eq!(capture.index.model, SensorModel::Vlp32c);
    assert_eq!(capture.index.return_mode, ReturnMode::Strongest);
    let n_frames = capture.index.frames.len();
    let reference =
        read_pcd(&std::fs::read(fixture("vlp32c_reference_scan_1713492677464078412.pcd")).unwrap())
            .unwrap();
    let (k, ours, d) = best_frame(&mut source, &reference);
    let (median, p99, max) = stats(d);
    println!(
        "VLP-32C: {n_frames} frames; frame {k} at {} µs: {} points, nebula {}; NN distance median {:.2} mm, 99 % {:.2} mm, max {:.2} mm",
        ours.meta.start_time_us.unwrap(),
        ours.len(),
        reference.len(),
        median * 1e3,
        p99 * 1e3,
        max * 1e3
    );
    // The VLP-32C fires its lasers in pairs, 2.304 µs apart (manual; velodyne_decoder). nebula
    // times the 32 slots 2.304 µs apart one by one, which turns the in-block azimuth by up to
    // 0.13°: that is the 4 mm median here (with nebula's timing the median is 0.16 mm). The
    // largest distances are ~200 points at the capture's first block, which nebula assigns to
    // a neighbouring scan.
    assert!(median < 0.005, "median {median} m");
    assert!(p99 < 0.03, "99th percentile {p99} m");
}

#[test]
fn vlp16_dual_matches_nebula_reference_scan() {
    let mut source = open("vlp16_dual_4scans.pcap");
    let CloudSource::Velodyne { capture, .. } = &source else {
        panic!("not a capture")
    };
    assert_eq!(capture.index.model, SensorModel::Vlp16);
    assert_eq!(capture.index.return_mode, ReturnMode::Dual);
    let reference = read_pcd(
        &std::fs::read(fixture("vlp16_dual_reference_scan_1673400472138016708.pcd")).unwrap(),
    )
    .unwrap();
    let (k, ours, d) = best_frame(&mut source, &reference);
    let (median, p99, max) = stats(d);
    println!(
        "VLP-16 dual: frame {k}: {} points, nebula {}; NN distance median {:.2} mm, 99 % {:.2} mm, max {:.2} mm",
        ours.len(),
        reference.len(),
        median * 1e3,
        p99 * 1e3,
        max * 1e3
    );
    assert!(median < 0.001, "median {median} m");
    assert!(p99 < 0.025, "99th percentile {p99} m");
    assert!(max < 0.05, "max {max} m");
}

#[test]
fn hdl32e_capture_gives_its_gprmc_fixes_and_utc_frames() {
    let source = open("hdl32e_moving_gprmc.pcap");
    let CloudSource::Velodyne { capture, .. } = &source else {
        panic!("not a capture")
    };
    let index = &capture.index;
    assert_eq!(index.model, SensorModel::Hdl32e);
    assert_eq!(index.position_packets, 9);
    let rmc: Vec<_> = index
        .gps
        .iter()
        .filter_map(|g| match &g.sentence {
            NmeaSentence::Rmc(r) => Some(r),
            _ => None,
        })
        .collect();
    assert_eq!(rmc.len(), 9);
    let first = rmc[0];
    assert!(first.valid);
    assert!(
        (first.lat_deg.unwrap() - 37.13).abs() < 0.01,
        "{:?}",
        first.lat_deg
    );
    assert!(
        (first.lon_deg.unwrap() + 121.65).abs() < 0.01,
        "{:?}",
        first.lon_deg
    );
    // `$GPRMC,214616,A,…,111212`: 2012-12-11 21:46:16 UTC; the device clock reads 46:17.07
    // past the hour, so the first frame starts at 21:46:17.07.
    assert_eq!(first.time_utc_us, Some(1_355_262_376_000_000));
    assert_eq!(index.time_reference, "gprmc");
    let t = index.frames[0].start_time_us;
    assert!(
        (1_355_262_377_000_000..1_355_262_377_200_000).contains(&t),
        "{t}"
    );
    println!(
        "HDL-32E: {} frames, first RMC {:?}",
        index.frames.len(),
        first
    );
}

#[test]
fn old_vlp16_firmware_is_told_apart_by_its_packet_period() {
    let source = open("vlp16_600rpm.pcap");
    let CloudSource::Velodyne { capture, .. } = &source else {
        panic!("not a capture")
    };
    assert_eq!(capture.index.product_byte, 0x21);
    assert_eq!(capture.index.model, SensorModel::Vlp16);
    assert!(
        (capture.index.packet_period_us - 1327.0).abs() < 5.0,
        "{}",
        capture.index.packet_period_us
    );
}

/// velodyne-decoder (C++ core; tests/fixtures/velodyne/make_velodyne_decoder_reference.py)
/// times the VLP-32C's lasers in pairs, as we do, and decodes the HDL-32E, for which nebula
/// has no reference: both agree with us to a fraction of a millimetre (median).
#[test]
fn vlp32c_and_hdl32e_match_velodyne_decoder() {
    for (capture, reference) in [
        (
            "vlp32c_5_half_scans.pcap",
            "vlp32c_5_half_scans_velodyne_decoder_scan.pcd",
        ),
        (
            "hdl32e_moving_gprmc.pcap",
            "hdl32e_moving_gprmc_velodyne_decoder_scan.pcd",
        ),
    ] {
        let mut source = open(capture);
        let reference = read_pcd(&std::fs::read(fixture(reference)).unwrap()).unwrap();
        let (k, ours, d) = best_frame(&mut source, &reference);
        let (median, p99, max) = stats(d);
        println!(
            "{capture}: frame {k}: {} points, velodyne-decoder {}; NN distance median {:.3} mm, 99 % {:.3} mm, max {:.2} mm",
            ours.len(),
            reference.len(),
            median * 1e3,
            p99 * 1e3,
            max * 1e3
        );
        assert!(median < 0.0005, "{capture}: median {median} m");
        // The 1 % tail is the scan boundary: velodyne-decoder cuts its scans elsewhere.
        assert!(p99 < 0.02, "{capture}: 99th percentile {p99} m");
    }
}
