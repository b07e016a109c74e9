//! Data packets → points, with per-point azimuth interpolation and firing times.

use std::io::{Read, Seek};

use super::index::{FrameIndex, IndexError};
use super::packet::{BLOCKS, DataPacket, SLOTS};
use super::{LaserTable, ReturnMode, SensorModel};
use crate::cloud::{FrameMeta, PointCloud, ReturnType};
use crate::pcap::{PcapError, PcapReader, udp_datagram};

/// The Cartesian frame points are written in (see the module documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Convention {
    /// Velodyne manual / VeloView / the dissertation: +y at azimuth 0 (away from the cable).
    #[default]
    Velodyne,
    /// ROS REP 103: +x forward (azimuth 0), +y left.
    Ros,
}

/// How [`FrameDecoder`] turns returns into points.
#[derive(Clone, Debug, Default)]
pub struct DecodeOptions {
    /// The axis convention of the decoded LiDAR frame.
    pub convention: Convention,
    /// Use this laser table instead of the built-in one for the detected model.
    pub table: Option<LaserTable>,
    /// Drop returns closer than this, metres (0 keeps every non-zero distance).
    pub min_range_m: f64,
}

/// Decodes blocks of data packets into a cloud; one per frame being built.
pub struct FrameDecoder {
    model: SensorModel,
    mode: ReturnMode,
    table: LaserTable,
    convention: Convention,
    min_range_m: f64,
    /// Device time (µs past the hour) of the frame's first firing.
    frame_start_us: Option<f64>,
    cloud: PointCloud,
    last_delta_cdeg: f64,
}

impl FrameDecoder {
    /// A decoder for `model`'s packets in return mode `mode`.
    pub fn new(model: SensorModel, mode: ReturnMode, options: &DecodeOptions) -> Self {
        let table = options
            .table
            .clone()
            .unwrap_or_else(|| LaserTable::built_in(model));
        let cloud = empty_cloud();
        Self {
            model,
            mode,
            table,
            convention: options.convention,
            min_range_m: options.min_range_m,
            frame_start_us: None,
            cloud,
            last_delta_cdeg: 0.0,
        }
    }

    /// Firings per packet: 12 blocks, or 6 block pairs in dual mode.
    pub fn firings(&self) -> usize {
        if self.mode == ReturnMode::Dual {
            BLOCKS / 2
        } else {
            BLOCKS
        }
    }

    /// Decodes firings `from..to` of a packet (firing = block, or block pair in dual mode).
    pub fn push(&mut self, p: &DataPacket<'_>, from: usize, to: usize) {
        let dual = self.mode == ReturnMode::Dual;
        let step = if dual { 2 } else { 1 };
        let period = self.model.block_period_us();
        let ts = f64::from(p.timestamp_us());
        for f in from..to.min(self.firings()) {
            let i = f * step;
            if !p.block_valid(i) || (dual && !p.block_valid(i + 1)) {
                continue;
            }
            let az = f64::from(p.azimuth_cdeg(i));
            if az >= 36000.0 {
                continue;
            }
            // Rotation over this firing: to the next firing's azimuth, else the last known.
            let next = i + step;
            let mut delta = if next < BLOCKS && p.block_valid(next) {
                (f64::from(p.azimuth_cdeg(next)) - az).rem_euclid(36000.0)
            } else {
                self.last_delta_cdeg
            };
            if delta > 500.0 {
                delta = self.last_delta_cdeg; // a gap or a corrupt azimuth: no extrapolation
            } else {
                self.last_delta_cdeg = delta;
            }
            let firing_us = ts + f as f64 * period;
            let start = *self.frame_start_us.get_or_insert(firing_us);
            let mut rel_start = firing_us - start;
            if rel_start < -1.8e9 {
                rel_start += 3.6e9; // the hour wrapped inside the frame
            }
            for j in 0..SLOTS {
                let offset = self.model.slot_offset_us(j);
                let azimuth_cdeg = az + delta * offset / period;
                let laser = self.model.laser_of_slot(j);
                let time = (rel_start + offset) as f32;
                if dual {
                    let (d_last, r_last) = p.channel(i, j);
                    let (d_other, r_other) = p.channel(i + 1, j);
                    if d_last == d_other && r_last == r_other {
                        self.point(
                            d_last,
                            r_last,
                            laser,
                            azimuth_cdeg,
                            time,
                            ReturnType::StrongestAndLast,
                        );
                    } else {
                        self.point(d_last, r_last, laser, azimuth_cdeg, time, ReturnType::Last);
                        let kind = if r_last > r_other {
                            ReturnType::SecondStrongest
                        } else {
                            ReturnType::Strongest
                        };
                        self.point(d_other, r_other, laser, azimuth_cdeg, time, kind);
                    }
                } else {
                    let (d, r) = p.channel(i, j);
                    let kind = match self.mode {
                        ReturnMode::Last => ReturnType::Last,
                        _ => ReturnType::Strongest,
                    };
                    self.point(d, r, laser, azimuth_cdeg, time, kind);
                }
            }
        }
    }

    #[inline]
    fn point(
        &mut self,
        raw: u16,
        reflectivity: u8,
        laser: usize,
        azimuth_cdeg: f64,
        time_us: f32,
        kind: ReturnType,
    ) {
        if raw == 0 {
            return;
        }
        let l = &self.table.lasers[laser];
        let d = f64::from(raw) * self.table.distance_resolution_m + l.distance_offset_m;
        if d < self.min_range_m {
            return;
        }
        let alpha_deg = azimuth_cdeg * 0.01 - l.azimuth_offset_deg;
        let (sin_a, cos_a) = sin_cos_deg(alpha_deg);
        let xy = d * l.cos_vert - l.vertical_offset_m * l.sin_vert;
        let xv = xy * sin_a - l.horizontal_offset_m * cos_a;
        let yv = xy * cos_a + l.horizontal_offset_m * sin_a;
        let z = d * l.sin_vert + l.vertical_offset_m * l.cos_vert;
        let (x, y) = match self.convention {
            Convention::Velodyne => (xv, yv),
            Convention::Ros => (yv, -xv),
        };
        let c = &mut self.cloud;
        c.positions.push([x as f32, y as f32, z as f32]);
        let push = |v: &mut Option<Vec<f32>>, x: f32| {
            if let Some(v) = v {
                v.push(x);
            }
        };
        push(&mut c.intensity, f32::from(reflectivity));
        push(&mut c.azimuth_deg, wrap_degrees(alpha_deg) as f32);
        push(&mut c.time_offset_us, time_us);
        if let Some(r) = &mut c.ring {
            r.push(self.table.rings[laser]);
        }
        if let Some(r) = &mut c.return_type {
            r.push(kind);
        }
    }

    /// Room for `points` more points in the frame being built.
    pub fn reserve(&mut self, points: usize) {
        let c = &mut self.cloud;
        c.positions.reserve(points);
        for v in [&mut c.intensity, &mut c.azimuth_deg, &mut c.time_offset_us]
            .into_iter()
            .flatten()
        {
            v.reserve(points);
        }
        if let Some(r) = &mut c.ring {
            r.reserve(points);
        }
        if let Some(r) = &mut c.return_type {
            r.reserve(points);
        }
    }

    /// Device time of the first firing, µs past the hour.
    pub fn frame_start_us(&self) -> Option<f64> {
        self.frame_start_us
    }

    /// The cloud so far; the decoder starts a new frame.
    pub fn finish(&mut self, meta: FrameMeta) -> PointCloud {
        let mut cloud = std::mem::replace(&mut self.cloud, empty_cloud());
        self.frame_start_us = None;
        cloud.meta = meta;
        cloud
    }
}

/// An azimuth in degrees within [0, 360): a firing's azimuth less a laser's offset lies
/// within a turn of that range, so a step or two does what `rem_euclid` (a library fmod)
/// does.
#[inline]
fn wrap_degrees(mut deg: f64) -> f64 {
    if deg.is_nan() || deg.abs() >= 3600.0 {
        return deg.rem_euclid(360.0);
    }
    while deg < 0.0 {
        deg += 360.0;
    }
    while deg >= 360.0 {
        deg -= 360.0;
    }
    deg
}

/// sin and cos of whole hundredths of a degree, the azimuth unit of the packets.
fn hundredths() -> &'static [(f64, f64)] {
    static TABLE: std::sync::OnceLock<Vec<(f64, f64)>> = std::sync::OnceLock::new();
    TABLE.get_or_init(|| {
        (0..36_000)
            .map(|k| (f64::from(k) * 0.01).to_radians().sin_cos())
            .collect()
    })
}

/// sin and cos of an angle in degrees: the table's hundredth below it, turned by the rest
/// (under 0.01°, 1.75e-4 rad) by the angle-addition formulas with the rest's Taylor series
/// to the fourth order (error under 1e-20): what `sin_cos` gives, several times faster.
#[inline]
fn sin_cos_deg(deg: f64) -> (f64, f64) {
    let cdeg = deg * 100.0;
    if cdeg.is_nan() || cdeg.abs() >= 1e15 {
        return deg.to_radians().sin_cos();
    }
    // floor by a truncating cast (one instruction; `floor` is a library call without SSE4.1).
    let mut whole = cdeg as i64;
    if whole as f64 > cdeg {
        whole -= 1;
    }
    let rest = (cdeg - whole as f64) * (0.01 * std::f64::consts::PI / 180.0);
    let (s0, c0) = hundredths()[whole.rem_euclid(36_000) as usize];
    let r2 = rest * rest;
    let (sr, cr) = (rest * (1.0 - r2 / 6.0), 1.0 - r2 / 2.0 * (1.0 - r2 / 12.0));
    (s0 * cr + c0 * sr, c0 * cr - s0 * sr)
}

fn empty_cloud() -> PointCloud {
    PointCloud {
        intensity: Some(Vec::new()),
        ring: Some(Vec::new()),
        azimuth_deg: Some(Vec::new()),
        time_offset_us: Some(Vec::new()),
        return_type: Some(Vec::new()),
        ..Default::default()
    }
}

/// Decodes frame `k` of an indexed capture, reading only that frame's packets.
pub fn decode_frame<R: Read + Seek>(
    reader: &mut PcapReader<R>,
    index: &FrameIndex,
    k: usize,
    options: &DecodeOptions,
) -> Result<PointCloud, IndexError> {
    let entry = index.frames.get(k).ok_or(IndexError::NoSuchFrame {
        frame: k,
        frames: index.frames.len(),
    })?;
    let end = index
        .frames
        .get(k + 1)
        .map(|n| (n.start_offset, n.start_firing));
    let mut decoder = FrameDecoder::new(index.model, index.return_mode, options);
    // The index counted the frame's returns: room for them at once, not grown by doubling.
    decoder.reserve(entry.points as usize);
    let firings = decoder.firings();
    reader.seek_to(entry.start_offset)?;
    let mut first = true;
    loop {
        let rec = match reader.next_record() {
            Ok(Some(rec)) => rec,
            // The end of a cut or damaged capture ends its last frame, as the index did.
            Ok(None) | Err(PcapError::Truncated { .. } | PcapError::Unreadable { .. }) => break,
            Err(e) => return Err(e.into()),
        };
        let offset = rec.offset;
        if end.is_some_and(|(o, _)| offset > o) {
            break;
        }
        let Some(udp) = udp_datagram(rec.link, rec.data) else {
            continue;
        };
        if !index.source.matches(&udp) {
            continue;
        }
        // The packets the index counted: garbage that starts like a data packet is not.
        let Some(p) = DataPacket::parse(udp.payload).filter(DataPacket::is_well_formed) else {
            continue;
        };
        let from = if first {
            usize::from(entry.start_firing)
        } else {
            0
        };
        first = false;
        let to = match end {
            Some((o, f)) if o == offset => usize::from(f),
            _ => firings,
        };
        decoder.push(&p, from, to);
        if end.is_some_and(|(o, _)| o == offset) {
            break;
        }
    }
    Ok(decoder.finish(index.frame_meta(k)))
}

#[cfg(test)]
mod trig_tests {
    use super::sin_cos_deg;

    #[test]
    fn the_table_sin_cos_matches_the_library_s() {
        let mut worst: f64 = 0.0;
        for k in -400_000..400_000 {
            let deg = f64::from(k) * 0.001_234_5 + 0.000_37;
            let (s, c) = sin_cos_deg(deg);
            let (rs, rc) = deg.to_radians().sin_cos();
            worst = worst.max((s - rs).abs()).max((c - rc).abs());
        }
        assert!(worst < 1e-14, "{worst:e}");
        for deg in [-359.99, -0.001, 0.0, 12.5, 359.999, 360.0, 719.9] {
            let w = super::wrap_degrees(deg);
            assert!(
                (w - f64::rem_euclid(deg, 360.0)).abs() < 1e-12,
                "{deg}: {w}"
            );
        }
    }
}
