//! Any bytes as PCD, PLY and CSV.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tiepoint_cloud::formats::{csv, pcd, ply};

fuzz_target!(|data: &[u8]| {
    let _ = pcd::read_pcd(data);
    let _ = ply::read_ply(data);
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = csv::read_csv(text);
    }
});
