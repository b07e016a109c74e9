//! Any bytes as an Ouster capture (with each of the real sensors' metadata) and any bytes as
//! Ouster metadata JSON: errors, never a panic or an unbounded allocation.
#![no_main]

use std::io::Cursor;
use std::ops::ControlFlow;

use libfuzzer_sys::fuzz_target;
use tiepoint_cloud::ouster::{OusterMetadata, XyzLut, build_ouster_index, decode_ouster_frame};
use tiepoint_cloud::pcap::PcapReader;
use tiepoint_cloud::velodyne::{DataSource, DecodeOptions};

const METADATA: [&str; 3] = [
    include_str!("../../tests/fixtures/ouster/OS-1-32-G_v2.1.1_1024x10.json"),
    include_str!("../../tests/fixtures/ouster/OS-0-32-U1_v2.2.0_1024x10.json"),
    include_str!("../../tests/fixtures/ouster/OS-0-128-U1_v2.3.0_1024x10.json"),
];

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = OusterMetadata::parse(text, "fuzz.json");
    }
    let Some((&pick, capture)) = data.split_first() else { return };
    let Ok(meta) = OusterMetadata::parse(METADATA[usize::from(pick) % 3], "m.json") else { return };
    let lut = XyzLut::new(&meta);
    let Ok(mut reader) = PcapReader::new(Cursor::new(capture.to_vec())) else { return };
    let Ok(index) = build_ouster_index(&mut reader, meta, DataSource::default(), &mut |_| {
        ControlFlow::Continue(())
    }) else {
        return;
    };
    for k in 0..index.frames.len().min(16) {
        let _ = decode_ouster_frame(&mut reader, &index, &lut, k, &DecodeOptions::default());
    }
});
