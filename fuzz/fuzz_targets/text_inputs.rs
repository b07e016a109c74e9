//! Any text as NMEA, a laser-table YAML, a pairs CSV and a calibration document.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tiepoint_cloud::velodyne::{LaserTable, parse_nmea};
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::pairs::read_pairs_csv_str;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let _ = parse_nmea(text);
    let _ = LaserTable::from_ros_yaml(text, "fuzz.yaml");
    let _ = read_pairs_csv_str(text, "fuzz.csv");
    let _ = CalibrationDocument::from_json(text, "fuzz.json");
});
