//! The point cloud type: positions in f32 relative to an f64 origin (so big projected or
//! ECEF coordinates keep their precision), with optional per-point attributes.

use serde::Serialize;

use crate::velodyne::{ReturnMode, SensorModel};

/// What a point is, among a laser's returns.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
#[repr(u8)]
pub enum ReturnType {
    /// Single-return mode or a file that does not say.
    Single = 0,
    /// Dual mode: the strongest return.
    Strongest = 1,
    /// Dual mode (or last-return mode): the last return.
    Last = 2,
    /// Dual mode, the strongest and the last return are the same: one point.
    StrongestAndLast = 3,
    /// Dual mode, the strongest was also the last: the block carries the second strongest.
    SecondStrongest = 4,
}

impl ReturnType {
    /// The code stored in files (0–4).
    pub fn code(self) -> u8 {
        self as u8
    }

    /// The type of a stored code; unknown codes are [`ReturnType::Single`].
    pub fn from_code(c: u8) -> Self {
        match c {
            1 => Self::Strongest,
            2 => Self::Last,
            3 => Self::StrongestAndLast,
            4 => Self::SecondStrongest,
            _ => Self::Single,
        }
    }
}

/// Metadata of one frame (one rotation of a spinning sensor, or a whole file).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FrameMeta {
    /// The frame's number in its capture (0 for a file).
    pub index: usize,
    /// The sensor model, when a capture tells it.
    pub sensor_model: Option<SensorModel>,
    /// The sensor of a capture from another maker, as its metadata names it ("OS-1-32-G").
    pub sensor_name: Option<String>,
    /// The return mode, when a capture tells it.
    pub return_mode: Option<ReturnMode>,
    /// Time of the first and last point, µs since the Unix epoch (UTC) when the capture
    /// tells the hour, else µs past the top of the hour.
    pub start_time_us: Option<i64>,
    /// Time of the last point (as `start_time_us`).
    pub end_time_us: Option<i64>,
    /// Whether the times are UTC (the capture told the hour) or µs past the hour.
    pub time_is_utc: bool,
}

impl PointCloud {
    /// An empty cloud with room for `capacity` points and the attributes a sensor's
    /// decoder fills: intensity, ring, azimuth, time and return type.
    pub fn with_sensor_attributes(capacity: usize) -> Self {
        Self {
            positions: Vec::with_capacity(capacity),
            intensity: Some(Vec::with_capacity(capacity)),
            ring: Some(Vec::with_capacity(capacity)),
            azimuth_deg: Some(Vec::with_capacity(capacity)),
            time_offset_us: Some(Vec::with_capacity(capacity)),
            return_type: Some(Vec::with_capacity(capacity)),
            ..Default::default()
        }
    }
}

impl FrameMeta {
    /// The sensor's name ("VLP-32C", "OS-1-32-G"), when a capture tells it.
    pub fn sensor(&self) -> Option<&str> {
        self.sensor_model
            .map(|m| m.name())
            .or(self.sensor_name.as_deref())
    }
}

/// A point cloud in the sensor's LiDAR frame (m): f32 positions relative to an f64 origin,
/// with optional per-point attributes, each as long as `positions` when present.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// Positions are `origin + positions[i]`, metres, in the file's frame.
    pub origin: [f64; 3],
    /// Point offsets from `origin`, m.
    pub positions: Vec<[f32; 3]>,
    /// Intensity or reflectivity, as the source gives it (Velodyne: 0–255).
    pub intensity: Option<Vec<f32>>,
    /// Laser ring, 0 = lowest beam.
    pub ring: Option<Vec<u16>>,
    /// Horizontal angle of the firing, degrees, in the sensor's own convention (0..360).
    pub azimuth_deg: Option<Vec<f32>>,
    /// Per-point time, µs after `meta.start_time_us`.
    pub time_offset_us: Option<Vec<f32>>,
    /// What each point is among its laser's returns.
    pub return_type: Option<Vec<ReturnType>>,
    /// Colour, 8 bits per channel.
    pub rgb: Option<Vec<[u8; 3]>>,
    /// The frame's metadata.
    pub meta: FrameMeta,
}

impl PointCloud {
    /// Number of points.
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// Whether the cloud has no points.
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// The absolute position of point `i` in f64.
    pub fn position_f64(&self, i: usize) -> [f64; 3] {
        let p = self.positions[i];
        [
            self.origin[0] + f64::from(p[0]),
            self.origin[1] + f64::from(p[1]),
            self.origin[2] + f64::from(p[2]),
        ]
    }

    /// Builds a cloud from f64 positions. The origin is 0 for sensor-centred clouds (whose
    /// bounds hold 0 and span less than 2 km), else the rounded centre of the bounds, so that
    /// projected, ECEF or even degree coordinates keep their precision in f32.
    pub fn from_f64_positions(points: &[[f64; 3]]) -> Self {
        Self::from_position_fn(points.len(), |i| points[i])
    }

    /// As [`Self::from_f64_positions`], reading point `i` from `at(i)` twice (bounds, then
    /// positions) instead of holding an f64 copy of the whole cloud.
    pub fn from_position_fn(n: usize, at: impl Fn(usize) -> [f64; 3]) -> Self {
        let mut lo = [f64::INFINITY; 3];
        let mut hi = [f64::NEG_INFINITY; 3];
        for i in 0..n {
            let p = at(i);
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let centred =
            n == 0 || (0..3).all(|k| lo[k] <= 0.0 && hi[k] >= 0.0 && hi[k] - lo[k] < 2000.0);
        let origin = if centred {
            [0.0; 3]
        } else {
            std::array::from_fn(|k| ((lo[k] + hi[k]) / 2.0).round())
        };
        let positions = (0..n)
            .map(|i| {
                let p = at(i);
                [
                    (p[0] - origin[0]) as f32,
                    (p[1] - origin[1]) as f32,
                    (p[2] - origin[2]) as f32,
                ]
            })
            .collect();
        Self {
            origin,
            positions,
            ..Default::default()
        }
    }

    /// The points at `keep` (indices in order), with their attributes and this cloud's
    /// origin and metadata.
    pub fn subset(&self, keep: &[usize]) -> Self {
        fn pick<T: Copy>(v: &Option<Vec<T>>, keep: &[usize]) -> Option<Vec<T>> {
            v.as_ref().map(|v| keep.iter().map(|&i| v[i]).collect())
        }
        Self {
            origin: self.origin,
            positions: keep.iter().map(|&i| self.positions[i]).collect(),
            intensity: pick(&self.intensity, keep),
            ring: pick(&self.ring, keep),
            azimuth_deg: pick(&self.azimuth_deg, keep),
            time_offset_us: pick(&self.time_offset_us, keep),
            return_type: pick(&self.return_type, keep),
            rgb: pick(&self.rgb, keep),
            meta: self.meta.clone(),
        }
    }

    /// Axis-aligned bounds (min, max) in absolute coordinates; `None` when empty.
    pub fn bounds(&self) -> Option<([f64; 3], [f64; 3])> {
        let mut it = self.positions.iter();
        let first = it.next()?;
        let (mut lo, mut hi) = (*first, *first);
        for p in it {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let abs = |v: [f32; 3]| std::array::from_fn(|k| self.origin[k] + f64::from(v[k]));
        Some((abs(lo), abs(hi)))
    }
}
