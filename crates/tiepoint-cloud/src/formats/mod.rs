//! Point-cloud files other than captures: PCD, LAS/LAZ, PLY, CSV/XYZ; readers build a
//! [`PointCloud`], writers take one.
//!
//! Every reader bounds what it allocates by the file's real size, so a header that lies
//! about its point count gives an error, not an out-of-memory abort. Every reader streams
//! (`read_chunk(max_points)`), so memory is bounded by a chunk, not by the file, and none
//! returns a non-finite coordinate: such points are left out and counted in a warning.

pub mod chunk;
pub mod csv;
pub mod las;
pub mod las_writer;
mod lzf;
pub mod pcd;
pub mod ply;
pub mod writer;

use std::fmt;

pub use chunk::{Attributes, CloudHeader, MAX_ABS_COORD};

use crate::cloud::PointCloud;

/// Gathers every chunk of a reader into one cloud.
pub(crate) fn read_all_chunks(
    mut next: impl FnMut(usize) -> Result<Option<PointCloud>, FormatError>,
) -> Result<PointCloud, FormatError> {
    let mut all = PointCloud::default();
    while let Some(c) = next(usize::MAX)? {
        chunk::append(&mut all, c);
    }
    Ok(all)
}

/// An error in a point-cloud file, with where it happened.
#[derive(Debug, thiserror::Error)]
pub struct FormatError {
    /// The format's name, e.g. "PCD".
    pub format: &'static str,
    /// Where in the file.
    pub location: Location,
    /// What is wrong, as a sentence.
    pub message: String,
}

/// Where in a file an error is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Location {
    /// Not a place (the header as a whole, or the file's size).
    None,
    /// A line, 1-based (text formats and headers).
    Line(usize),
    /// A byte offset from the start of the file.
    Byte(u64),
}

impl fmt::Display for FormatError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.location {
            Location::None => write!(f, "{}: {}", self.format, self.message),
            Location::Line(l) => write!(f, "{}, line {l}: {}", self.format, self.message),
            Location::Byte(b) => write!(f, "{}, byte {b}: {}", self.format, self.message),
        }
    }
}

impl FormatError {
    pub(crate) fn new(
        format: &'static str,
        location: Location,
        message: impl Into<String>,
    ) -> Self {
        Self {
            format,
            location,
            message: message.into(),
        }
    }
}

/// Field names readers map onto the cloud's attributes.
pub(crate) fn is_intensity(name: &str) -> bool {
    matches!(
        name,
        "intensity" | "reflectivity" | "scalar_intensity" | "i"
    )
}
pub(crate) fn is_ring(name: &str) -> bool {
    matches!(name, "ring" | "laser_id" | "channel")
}

/// Appends `v` with exactly `decimals` digits after the point, by integer arithmetic: many
/// times faster than `format!("{v:.9}")` on millions of numbers. Values too large for that
/// (or not finite) fall back to the formatter.
pub fn push_fixed(out: &mut String, v: f64, decimals: u32) {
    use std::fmt::Write as _;
    let scale = 10f64.powi(decimals as i32);
    let scaled = (v * scale).round();
    if !scaled.is_finite() || scaled.abs() >= 9.0e15 {
        let _ = write!(out, "{v:.*}", decimals as usize);
        return;
    }
    let mut i = scaled as i64;
    if i < 0 {
        out.push('-');
        i = -i;
    }
    let unit = 10i64.pow(decimals);
    let (whole, frac) = (i / unit, i % unit);
    let mut digits = itoa_u64(whole as u64);
    out.push_str(&digits);
    if decimals > 0 {
        out.push('.');
        digits = itoa_u64(frac as u64);
        for _ in digits.len()..decimals as usize {
            out.push('0');
        }
        out.push_str(&digits);
    }
}

fn itoa_u64(mut v: u64) -> String {
    let mut buf = [0u8; 20];
    let mut at = buf.len();
    loop {
        at -= 1;
        buf[at] = b'0' + (v % 10) as u8;
        v /= 10;
        if v == 0 {
            break;
        }
    }
    String::from_utf8_lossy(&buf[at..]).into_owned()
}

#[cfg(test)]
mod fixed_tests {
    #[test]
    fn fixed_matches_the_formatter() {
        let mut s = String::new();
        super::push_fixed(&mut s, -119.8088401234, 9);
        assert_eq!(s, "-119.808840123");
        for v in [
            0.0,
            -0.0001,
            1.5,
            -119.808_840_123_456_7,
            39.544_670_000_000_1,
            1_370.123_45,
            -2.0e-10,
            123_456.000_5,
        ] {
            for d in [0u32, 3, 4, 9] {
                let mut s = String::new();
                super::push_fixed(&mut s, v, d);
                let want = format!("{:.*}", d as usize, v);
                let want = if want.starts_with("-")
                    && want.trim_start_matches(['-', '0', '.']).is_empty()
                {
                    want[1..].to_string()
                } else {
                    want
                };
                // Ties may round the other way: at most one unit in the last digit.
                let diff = (s.parse::<f64>().unwrap() - want.parse::<f64>().unwrap()).abs();
                assert!(
                    diff <= 1.000001 * 10f64.powi(-(d as i32)),
                    "{v} {d}: {s} vs {want}"
                );
            }
        }
    }
}
