//! Any bytes as a Hesai capture (each model's layout), and as CDR messages of the types read
//! from ROS 2 bags: errors, never a panic or an unbounded allocation.
#![no_main]

use std::io::Cursor;
use std::ops::ControlFlow;

use libfuzzer_sys::fuzz_target;
use tiepoint_cloud::bag::cdr::{PacketMessage, point_cloud2, scan_packets};
use tiepoint_cloud::hesai::{
    HesaiAngles, HesaiCalibration, HesaiModel, HesaiSplitter, build_hesai_index, decode_hesai_frame,
};
use tiepoint_cloud::pcap::PcapReader;
use tiepoint_cloud::velodyne::{DataSource, DecodeOptions};

fuzz_target!(|data: &[u8]| {
    let _ = scan_packets(PacketMessage::Pandar, data);
    let _ = scan_packets(PacketMessage::Velodyne, data);
    let _ = point_cloud2(data);
    let Some((&pick, rest)) = data.split_first() else { return };
    let model = HesaiModel::ALL[usize::from(pick) % HesaiModel::ALL.len()];
    // The bytes as one live packet, then as a capture.
    if let Ok(mut s) = HesaiSplitter::new(model, None, DecodeOptions::default()) {
        let _ = s.push(rest, 0);
    }
    let Ok(angles) = HesaiAngles::new(model, &HesaiCalibration::builtin(model)) else { return };
    let Ok(mut reader) = PcapReader::new(Cursor::new(rest.to_vec())) else { return };
    let Ok(index) = build_hesai_index(&mut reader, model, DataSource::default(), 0.0, &mut |_| {
        ControlFlow::Continue(())
    }) else {
        return;
    };
    for k in 0..index.frames.len().min(16) {
        let _ = decode_hesai_frame(&mut reader, &index, &angles, k, &DecodeOptions::default());
    }
});
