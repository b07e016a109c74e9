//! Any bytes as a capture: the reader, the frame index and every frame's decode must return
//! errors, never panic or allocate without bound.
#![no_main]

use std::io::Cursor;
use std::ops::ControlFlow;

use libfuzzer_sys::fuzz_target;
use tiepoint_cloud::pcap::PcapReader;
use tiepoint_cloud::velodyne::{DecodeOptions, IndexOptions, build_index, decode_frame};

fuzz_target!(|data: &[u8]| {
    let Ok(mut reader) = PcapReader::new(Cursor::new(data.to_vec())) else { return };
    let Ok(index) = build_index(&mut reader, &IndexOptions::default(), &mut |_| ControlFlow::Continue(())) else { return };
    for k in 0..index.frames.len().min(16) {
        let _ = decode_frame(&mut reader, &index, k, &DecodeOptions::default());
    }
});
