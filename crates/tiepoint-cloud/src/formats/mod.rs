//! Point-cloud files other than captures: PCD, LAS/LAZ, PLY, CSV/XYZ; readers build a
//! [`PointCloud`](crate::PointCloud), writers take one.
//!
//! Every reader bounds what it allocates by the file's real size, so a header that lies
//! about its point count gives an error, not an out-of-memory abort.

pub mod csv;
pub mod las;
mod lzf;
pub mod pcd;
pub mod ply;

use std::fmt;

/// An error in a point-cloud file, with where it happened.
#[derive(Debug, thiserror::Error)]
pub struct FormatError {
    pub format: &'static str,
    pub location: Location,
    pub message: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Location {
    None,
    Line(usize),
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
