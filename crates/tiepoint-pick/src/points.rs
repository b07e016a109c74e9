//! Points as the GPU reads them: 16 bytes each — x, y, z as f32 about the render origin and
//! one u32 of attributes — plus optional RGBA8. Switching colour modes re-uploads nothing.
//!
//! Attribute word: bits 0–15 intensity (IEEE half float), 16–23 ring (255 = none), 24–26
//! return type, 27–30 sensor (0–15), 31 "moving" (suppressed on request).

use tiepoint_cloud::PointCloud;

/// The ring field's value for a point without a ring.
pub const NO_RING: u32 = 255;
/// Sensors the attribute word can tell apart.
pub const MAX_SENSORS: usize = 16;

/// f32 → IEEE 754 half, round to nearest even (decoded by `half_to_f32` in the shader).
pub fn f16_bits(v: f32) -> u16 {
    let b = v.to_bits();
    let sign = ((b >> 16) & 0x8000) as u16;
    let exp = ((b >> 23) & 0xff) as i32;
    let man = b & 0x7f_ffff;
    if exp == 0xff {
        return sign | 0x7c00 | if man != 0 { 0x200 } else { 0 };
    }
    let e = exp - 127 + 15;
    if e >= 0x1f {
        return sign | 0x7c00;
    }
    if e <= 0 {
        if e < -10 {
            return sign;
        }
        let m = man | 0x80_0000;
        let shift = (14 - e) as u32;
        let half = 1u32 << (shift - 1);
        let rem = m & ((1 << shift) - 1);
        let mut r = m >> shift;
        if rem > half || (rem == half && r & 1 == 1) {
            r += 1;
        }
        return sign | r as u16;
    }
    let mut r = ((e as u32) << 10) | (man >> 13);
    let rem = man & 0x1fff;
    if rem > 0x1000 || (rem == 0x1000 && r & 1 == 1) {
        r += 1; // may carry into the exponent, which is the right rounding
    }
    sign | r as u16
}

/// The attribute word of a point (layout in the module docs); ring is capped at 254 and
/// sensor at 15.
pub fn pack_attributes(
    intensity: f32,
    ring: Option<u16>,
    return_code: u8,
    sensor: usize,
    moving: bool,
) -> u32 {
    let ring = ring.map_or(NO_RING, |r| u32::from(r).min(254));
    u32::from(f16_bits(intensity))
        | ring << 16
        | (u32::from(return_code) & 7) << 24
        | ((sensor.min(MAX_SENSORS - 1) as u32) << 27)
        | u32::from(moving) << 31
}

/// The sensor number of an attribute word.
pub fn sensor_of(attributes: u32) -> usize {
    ((attributes >> 27) & 15) as usize
}

/// Whether an attribute word marks the point as moving.
pub fn is_moving(attributes: u32) -> bool {
    attributes >> 31 == 1
}

/// The intensity stored in the attribute word (half float → f32, as the shader reads it).
pub fn intensity_of(attributes: u32) -> f32 {
    let h = attributes & 0xffff;
    let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = ((h >> 10) & 0x1f) as i32;
    let man = (h & 0x3ff) as f32;
    sign * match exp {
        0 => man * 2f32.powi(-24),
        0x1f => {
            if man == 0.0 {
                f32::INFINITY
            } else {
                f32::NAN
            }
        }
        _ => (1.0 + man / 1024.0) * 2f32.powi(exp - 15),
    }
}

/// Range of values, for the legend's default limits.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Range {
    /// Smallest finite value.
    pub min: f32,
    /// Largest finite value.
    pub max: f32,
}

impl Range {
    fn empty() -> Self {
        Self {
            min: f32::INFINITY,
            max: f32::NEG_INFINITY,
        }
    }

    fn add(&mut self, v: f32) {
        if v.is_finite() {
            self.min = self.min.min(v);
            self.max = self.max.max(v);
        }
    }

    fn or_unit(self) -> Self {
        if self.min <= self.max {
            self
        } else {
            Self { min: 0.0, max: 1.0 }
        }
    }
}

/// One or several clouds (frames, sensors) on one render origin, ready to upload.
#[derive(Clone, Debug, Default)]
pub struct PackedPoints {
    /// The f64 position that (0, 0, 0) of `points` stands for.
    pub origin: [f64; 3],
    /// x, y, z about `origin`, and the attribute word's bits in w.
    pub points: Vec<[f32; 4]>,
    /// RGBA8 per point when any cloud had colours (others white).
    pub rgb: Option<Vec<u32>>,
    /// Range of the intensities.
    pub intensity: Range,
    /// Range of the heights (z about `origin`), m.
    pub height: Range,
    /// Per sensor, the sensor origin about `origin` (distance colouring, rings, axes).
    pub sensors: Vec<[f32; 3]>,
    /// Highest ring number seen + 1.
    pub rings: u32,
    /// The spatial index of `points`, built on first use (picking, snapping); `points` must
    /// not change afterwards.
    pub(crate) grid: std::sync::OnceLock<crate::spatial::Grid>,
}

/// One cloud to add, with what it is.
pub struct Layer<'a> {
    /// The cloud.
    pub cloud: &'a PointCloud,
    /// Position of the sensor in the cloud's own frame (the LiDAR origin for captures).
    pub sensor_position: [f64; 3],
    /// Its sensor's number (0–15), for sensor colours and hiding.
    pub sensor: usize,
    /// Per point: part of something moving (from a static/dynamic split), if known.
    pub moving: Option<&'a [bool]>,
}

impl PackedPoints {
    /// Points packed.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// Whether there are no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Point `i`'s position about `origin`, m.
    pub fn position(&self, i: usize) -> [f32; 3] {
        let p = self.points[i];
        [p[0], p[1], p[2]]
    }

    /// Point `i`'s attribute word.
    pub fn attributes(&self, i: usize) -> u32 {
        self.points[i][3].to_bits()
    }

    /// The grid over the points, built the first time it is asked for (~0.1 s at 1.2 M).
    pub fn grid(&self) -> &crate::spatial::Grid {
        self.grid
            .get_or_init(|| crate::spatial::Grid::build(&self.points))
    }

    /// Points already packed (x, y, z about the origin 0, attribute word in w), with their
    /// intensity and height ranges.
    pub fn from_points(points: Vec<[f32; 4]>) -> Self {
        let mut out = Self::default();
        let (mut intensity, mut height) = (Range::empty(), Range::empty());
        for p in &points {
            intensity.add(intensity_of(p[3].to_bits()));
            height.add(p[2]);
        }
        out.intensity = intensity.or_unit();
        out.height = height.or_unit();
        out.points = points;
        out
    }

    /// Packs consecutive frames of one sensor (at its origin, sensor 0), what moved between
    /// them flagged ([`tiepoint_cloud::background::moving_mask`] at its usual voxel and
    /// share), the picking grid built; also returns the mask. What the 3-D view shows.
    pub fn from_frames(frames: &[PointCloud]) -> (Self, Vec<Vec<bool>>) {
        use tiepoint_cloud::background::{STATIC_SHARE, VOXEL_M, moving_mask};
        let refs: Vec<&PointCloud> = frames.iter().collect();
        let moving = moving_mask(&refs, VOXEL_M, STATIC_SHARE);
        let layers: Vec<Layer<'_>> = frames
            .iter()
            .zip(&moving)
            .map(|(cloud, m)| Layer {
                cloud,
                sensor_position: [0.0; 3],
                sensor: 0,
                moving: Some(m),
            })
            .collect();
        let points = Self::from_layers(&layers);
        // Built here (on the caller's worker) so the first click does not wait for it.
        points.grid();
        (points, moving)
    }

    /// Packs the layers onto the first layer's origin. Positions move to the new origin in
    /// f64 before rounding to f32.
    pub fn from_layers(layers: &[Layer<'_>]) -> Self {
        let origin = layers.first().map_or([0.0; 3], |l| l.cloud.origin);
        let total: usize = layers.iter().map(|l| l.cloud.len()).sum();
        let any_rgb = layers.iter().any(|l| l.cloud.rgb.is_some());
        let mut out = Self {
            origin,
            points: Vec::with_capacity(total),
            rgb: any_rgb.then(|| Vec::with_capacity(total)),
            intensity: Range::empty(),
            height: Range::empty(),
            sensors: Vec::new(),
            rings: 0,
            grid: Default::default(),
        };
        for layer in layers {
            let c = layer.cloud;
            let shift = [0, 1, 2].map(|k| c.origin[k] - origin[k]);
            let same = shift == [0.0; 3];
            while out.sensors.len() <= layer.sensor {
                out.sensors.push([0.0; 3]);
            }
            out.sensors[layer.sensor] =
                [0, 1, 2].map(|k| (layer.sensor_position[k] + shift[k]) as f32);
            for i in 0..c.len() {
                let p = c.positions[i];
                let xyz = if same {
                    p
                } else {
                    [0, 1, 2].map(|k| (f64::from(p[k]) + shift[k]) as f32)
                };
                let intensity = c.intensity.as_ref().map_or(0.0, |v| v[i]);
                let ring = c.ring.as_ref().map(|r| r[i]);
                if let Some(r) = ring {
                    out.rings = out.rings.max(u32::from(r) + 1);
                }
                let ret = c.return_type.as_ref().map_or(0, |r| r[i].code());
                let moving = layer
                    .moving
                    .is_some_and(|m| m.get(i).copied().unwrap_or(false));
                out.intensity.add(intensity);
                out.height.add(xyz[2]);
                let a = pack_attributes(intensity, ring, ret, layer.sensor, moving);
                out.points.push([xyz[0], xyz[1], xyz[2], f32::from_bits(a)]);
                if let Some(rgb) = &mut out.rgb {
                    let [r, g, b] = c.rgb.as_ref().map_or([255; 3], |v| v[i]);
                    rgb.push(u32::from_le_bytes([r, g, b, 255]));
                }
            }
        }
        out.intensity = out.intensity.or_unit();
        out.height = out.height.or_unit();
        out
    }

    /// Bounding box of the points about the origin (zeros when empty).
    pub fn bounds(&self) -> ([f32; 3], [f32; 3]) {
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in &self.points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        if self.points.is_empty() {
            ([0.0; 3], [0.0; 3])
        } else {
            (lo, hi)
        }
    }

    /// The raw bytes of the point buffer.
    pub fn bytes(&self) -> &[u8] {
        bytemuck::cast_slice(&self.points)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intensity_survives_the_attribute_word() {
        for v in [0.0f32, 1.0, 7.5, 100.0, 255.0, 1e-5] {
            let back = intensity_of(pack_attributes(v, Some(3), 1, 2, true));
            assert!((back - v).abs() <= v * 1e-3 + 1e-7, "{v} -> {back}");
        }
        assert!(is_moving(pack_attributes(1.0, None, 0, 0, true)));
    }

    /// Reference half conversion through f64 arithmetic (exact for these magnitudes).
    fn f16_value(h: u16) -> f32 {
        let sign = if h & 0x8000 != 0 { -1.0 } else { 1.0 };
        let e = ((h >> 10) & 0x1f) as i32;
        let m = (h & 0x3ff) as f64;
        let v = match e {
            0 => m * 2f64.powi(-24),
            0x1f => f64::INFINITY,
            _ => (1.0 + m / 1024.0) * 2f64.powi(e - 15),
        };
        (sign * v) as f32
    }

    #[test]
    fn half_floats_round_to_nearest() {
        for v in [0.0f32, 1.0, 0.5, 255.0, 65504.0, 1e-5, 3.25, 100.7, 0.1] {
            let h = f16_bits(v);
            let back = f16_value(h);
            let ulp = (back.abs() * 2f32.powi(-10)).max(2f32.powi(-24));
            assert!(
                (back - v).abs() <= ulp / 2.0 + f32::EPSILON,
                "{v} -> {back}"
            );
        }
        assert_eq!(f16_bits(1e6), 0x7c00);
        assert_eq!(f16_bits(-2.0), 0xc000);
        // Integer intensities 0..2048 are exact.
        for i in 0..=2048 {
            assert_eq!(f16_value(f16_bits(i as f32)), i as f32);
        }
    }

    #[test]
    fn attributes_pack_and_unpack() {
        let a = pack_attributes(200.0, Some(31), 3, 5, true);
        assert_eq!(a & 0xffff, u32::from(f16_bits(200.0)));
        assert_eq!((a >> 16) & 0xff, 31);
        assert_eq!((a >> 24) & 7, 3);
        assert_eq!(sensor_of(a), 5);
        assert_eq!(a >> 31, 1);
        assert_eq!(
            (pack_attributes(0.0, None, 0, 0, false) >> 16) & 0xff,
            NO_RING
        );
    }

    #[test]
    fn layers_share_the_first_origin_without_losing_precision() {
        let a = PointCloud::from_f64_positions(&[[500_000.25, 4_400_000.5, 10.0]]);
        let b = PointCloud::from_f64_positions(&[[500_010.125, 4_400_020.75, 12.0]]);
        let p = PackedPoints::from_layers(&[
            Layer {
                cloud: &a,
                sensor_position: a.origin,
                sensor: 0,
                moving: None,
            },
            Layer {
                cloud: &b,
                sensor_position: b.origin,
                sensor: 1,
                moving: None,
            },
        ]);
        assert_eq!(p.origin, a.origin);
        let d = [0, 1, 2].map(|k| f64::from(p.position(1)[k]) + p.origin[k]);
        let want = b.position_f64(0);
        for k in 0..3 {
            assert!((d[k] - want[k]).abs() < 1e-3, "{d:?} {want:?}");
        }
        assert_eq!(sensor_of(p.attributes(1)), 1);
        assert_eq!(p.sensors.len(), 2);
        assert!((p.height.min - 10.0 + a.origin[2] as f32).abs() < 1e-3);
    }
}
