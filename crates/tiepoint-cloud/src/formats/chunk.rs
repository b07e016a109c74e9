//! What the format readers share: the attributes a file carries, the header facts known
//! before the points are read, and a builder that turns decoded values into a chunk of a
//! [`PointCloud`], dropping points whose coordinates are not finite (or absurd) and
//! counting them, so that no reader ever returns a non-finite coordinate.

use std::io::BufRead;

use serde::Serialize;

use super::{FormatError, Location};
use crate::cloud::{PointCloud, ReturnType};

/// Coordinates beyond this (metres, or degrees) are nonsense for any Earth frame (ECEF is
/// 6.4e6 m, projected eastings below 1e8 m); such a point is dropped like a NaN one. It also
/// keeps every f32 offset in a chunk finite.
pub const MAX_ABS_COORD: f64 = 1e10;

/// The per-point attributes a file carries (the same for every chunk of it).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Attributes {
    /// Per-point intensity (or reflectivity).
    pub intensity: bool,
    /// Laser ring.
    pub ring: bool,
    /// Firing azimuth.
    pub azimuth: bool,
    /// Per-point time.
    pub time: bool,
    /// Return type (strongest, last, …).
    #[serde(rename = "return")]
    pub return_type: bool,
    /// Colour.
    pub rgb: bool,
}

impl Attributes {
    /// The attributes `cloud` carries.
    pub fn of(cloud: &PointCloud) -> Self {
        Self {
            intensity: cloud.intensity.is_some(),
            ring: cloud.ring.is_some(),
            azimuth: cloud.azimuth_deg.is_some(),
            time: cloud.time_offset_us.is_some(),
            return_type: cloud.return_type.is_some(),
            rgb: cloud.rgb.is_some(),
        }
    }
}

/// What a cloud file's header says before any point is read.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CloudHeader {
    /// The point count the header announces (LAS, PCD, PLY); `None` for CSV. Points with a
    /// non-finite coordinate are dropped on reading, so a cloud may hold fewer.
    pub points: Option<u64>,
    /// Bounds the header states (LAS), checked to be finite and ordered.
    pub bounds: Option<([f64; 3], [f64; 3])>,
    /// The per-point attributes the file carries.
    pub attributes: Attributes,
}

/// Collects one chunk's points.
pub(crate) struct ChunkBuilder {
    pub xyz: Vec<[f64; 3]>,
    pub intensity: Option<Vec<f32>>,
    pub ring: Option<Vec<u16>>,
    pub azimuth: Option<Vec<f32>>,
    /// Absolute µs when `time_is_offset` is false (the chunk's start becomes its earliest
    /// time), else offsets in µs kept as they are.
    pub time: Option<Vec<f64>>,
    pub time_is_offset: bool,
    pub ret: Option<Vec<ReturnType>>,
    pub rgb: Option<Vec<[u8; 3]>>,
    /// Points dropped for a non-finite or absurd coordinate.
    pub dropped: u64,
}

impl ChunkBuilder {
    pub fn new(a: Attributes, capacity: usize) -> Self {
        fn v<T>(on: bool, capacity: usize) -> Option<Vec<T>> {
            on.then(|| Vec::with_capacity(capacity))
        }
        Self {
            xyz: Vec::with_capacity(capacity),
            intensity: v(a.intensity, capacity),
            ring: v(a.ring, capacity),
            azimuth: v(a.azimuth, capacity),
            time: v(a.time, capacity),
            time_is_offset: false,
            ret: v(a.return_type, capacity),
            rgb: v(a.rgb, capacity),
            dropped: 0,
        }
    }

    /// Takes a point's coordinates; false (and counted) when they are not usable, and the
    /// caller then skips its attributes.
    pub fn accept(&mut self, p: [f64; 3]) -> bool {
        if p.iter().all(|v| v.is_finite() && v.abs() <= MAX_ABS_COORD) {
            self.xyz.push(p);
            true
        } else {
            self.dropped += 1;
            false
        }
    }

    pub fn finish(self) -> PointCloud {
        let mut cloud = PointCloud::from_f64_positions(&self.xyz);
        cloud.intensity = self.intensity;
        cloud.ring = self.ring;
        cloud.azimuth_deg = self.azimuth;
        cloud.return_type = self.ret;
        cloud.rgb = self.rgb;
        if let Some(time) = self.time {
            if self.time_is_offset {
                cloud.time_offset_us = Some(time.iter().map(|&t| t as f32).collect());
            } else {
                let finite = || time.iter().copied().filter(|t| t.is_finite());
                let t0 = finite().fold(f64::INFINITY, f64::min);
                let t1 = finite().fold(f64::NEG_INFINITY, f64::max);
                if t0.is_finite() {
                    let base = t0.round();
                    cloud.meta.start_time_us = Some(base as i64);
                    cloud.meta.end_time_us = Some(t1.round() as i64);
                    cloud.time_offset_us = Some(time.iter().map(|&t| (t - base) as f32).collect());
                } else {
                    cloud.time_offset_us = Some(vec![0.0; time.len()]);
                }
            }
        }
        cloud
    }
}

/// The sentence for points dropped while reading.
pub(crate) fn dropped_warning(dropped: u64, total: u64, organised: bool) -> Option<String> {
    (dropped > 0).then(|| {
        if organised {
            format!(
                "{dropped} of {total} points have no return (NaN coordinates, as an organised cloud marks them) and were left out"
            )
        } else {
            format!(
                "{dropped} of {total} points have a coordinate that is not a finite number within ±{MAX_ABS_COORD:e} and were left out"
            )
        }
    })
}

/// Reads one line (through `\n`) of at most `max` bytes into `buf` (cleared first); the
/// number of bytes read, 0 at the end. A longer line is an error, not an allocation.
pub(crate) fn read_line_limited(
    r: &mut impl BufRead,
    buf: &mut Vec<u8>,
    max: usize,
) -> std::io::Result<Result<usize, ()>> {
    buf.clear();
    loop {
        let avail = r.fill_buf()?;
        if avail.is_empty() {
            return Ok(Ok(buf.len()));
        }
        let (take, done) = match avail.iter().position(|&b| b == b'\n') {
            Some(i) => (i + 1, true),
            None => (avail.len(), false),
        };
        if buf.len() + take > max {
            return Ok(Err(()));
        }
        buf.extend_from_slice(&avail[..take]);
        r.consume(take);
        if done {
            return Ok(Ok(buf.len()));
        }
    }
}

/// An I/O error while reading a cloud, as a format error at `at`.
pub(crate) fn io_err(format: &'static str, at: Location, e: std::io::Error) -> FormatError {
    FormatError::new(format, at, format!("cannot read the file: {e}"))
}

/// Appends `other` to `into` (same attributes), re-basing positions on `into`'s origin and
/// times on its start. Used to gather the chunks of a whole-file read.
pub(crate) fn append(into: &mut PointCloud, other: PointCloud) {
    if into.is_empty() {
        *into = other;
        return;
    }
    let d: [f64; 3] = std::array::from_fn(|k| other.origin[k] - into.origin[k]);
    into.positions.extend(other.positions.iter().map(|p| {
        [
            (f64::from(p[0]) + d[0]) as f32,
            (f64::from(p[1]) + d[1]) as f32,
            (f64::from(p[2]) + d[2]) as f32,
        ]
    }));
    fn ext<T: Clone>(a: &mut Option<Vec<T>>, b: Option<Vec<T>>) {
        if let (Some(a), Some(b)) = (a.as_mut(), b) {
            a.extend(b);
        }
    }
    ext(&mut into.intensity, other.intensity);
    ext(&mut into.ring, other.ring);
    ext(&mut into.azimuth_deg, other.azimuth_deg);
    ext(&mut into.return_type, other.return_type);
    ext(&mut into.rgb, other.rgb);
    let shift = match (into.meta.start_time_us, other.meta.start_time_us) {
        (Some(a), Some(b)) => (b - a) as f64,
        (None, Some(b)) => {
            into.meta.start_time_us = Some(b);
            0.0
        }
        _ => 0.0,
    };
    if let (Some(a), Some(b)) = (into.time_offset_us.as_mut(), other.time_offset_us) {
        a.extend(b.iter().map(|&t| (f64::from(t) + shift) as f32));
    }
    into.meta.end_time_us = match (into.meta.end_time_us, other.meta.end_time_us) {
        (Some(a), Some(b)) => Some(a.max(b)),
        (a, b) => a.or(b),
    };
}
