//! Data packets → points, with per-point azimuth interpolation and firing times.

use std::io::{Read, Seek};

use super::index::FrameIndex;
use super::packet::{BLOCKS, DataPacket, SLOTS};
use super::{LaserTable, ReturnMode, SensorModel, TableMismatch};
use crate::cloud::{FrameMeta, PointCloud, ReturnType};
use crate::indexing::IndexError;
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

/// What a data slot's returns share: its laser's calibration and its firing time.
#[derive(Clone, Copy, Debug, Default)]
struct Slot {
    cos_vert: f64,
    sin_vert: f64,
    vertical_offset_m: f64,
    horizontal_offset_m: f64,
    distance_offset_m: f64,
    azimuth_offset_deg: f64,
    /// Firing time after the block's, µs, and as a fraction of the block period.
    offset_us: f64,
    offset_fraction: f64,
    ring: u16,
}

/// Per slot, the turn from the firing's azimuth to the point's: the rotation over the
/// slot's delay less the laser's azimuth offset (degrees, and its sine and cosine). The
/// rotation per firing (`delta`, whole hundredths of a degree) takes few values, so a few
/// of these are kept, keyed by it.
#[derive(Clone, Debug)]
struct SlotTurns {
    delta_cdeg: f64,
    deg: [f64; SLOTS],
    sin: [f64; SLOTS],
    cos: [f64; SLOTS],
}

/// A slot's (sin, cos) of its azimuth, the azimuth in degrees and its time in µs.
type Angles = (f64, f64, f32, f32);

/// Direct-mapped by `delta % TURN_CACHE`: neighbouring deltas (a motor's jitter) coexist.
const TURN_CACHE: usize = 8;

/// The frame's columns, written without a branch per return: every slot is written at the
/// end and counted only if it is a point. Sized ahead, truncated when the frame ends.
#[derive(Default)]
struct Columns {
    n: usize,
    positions: Vec<[f32; 3]>,
    intensity: Vec<f32>,
    azimuth_deg: Vec<f32>,
    time_offset_us: Vec<f32>,
    ring: Vec<u16>,
    return_type: Vec<ReturnType>,
}

impl Columns {
    /// Room for `more` points past the ones kept.
    fn room(&mut self, more: usize) {
        let need = self.n + more;
        if self.positions.len() >= need {
            return;
        }
        let len = need.max(self.positions.len() * 2);
        self.positions.resize(len, [0.0; 3]);
        self.intensity.resize(len, 0.0);
        self.azimuth_deg.resize(len, 0.0);
        self.time_offset_us.resize(len, 0.0);
        self.ring.resize(len, 0);
        self.return_type.resize(len, ReturnType::Single);
    }

    /// Writes a return at the end; it stays only if `keep`. Needs room for one.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn put(
        &mut self,
        keep: bool,
        xyz: [f32; 3],
        intensity: f32,
        azimuth_deg: f32,
        time_us: f32,
        ring: u16,
        kind: ReturnType,
    ) {
        let n = self.n;
        self.positions[n] = xyz;
        self.intensity[n] = intensity;
        self.azimuth_deg[n] = azimuth_deg;
        self.time_offset_us[n] = time_us;
        self.ring[n] = ring;
        self.return_type[n] = kind;
        self.n += usize::from(keep);
    }

    fn into_cloud(mut self) -> PointCloud {
        let n = self.n;
        self.positions.truncate(n);
        self.intensity.truncate(n);
        self.azimuth_deg.truncate(n);
        self.time_offset_us.truncate(n);
        self.ring.truncate(n);
        self.return_type.truncate(n);
        PointCloud {
            positions: self.positions,
            intensity: Some(self.intensity),
            ring: Some(self.ring),
            azimuth_deg: Some(self.azimuth_deg),
            time_offset_us: Some(self.time_offset_us),
            return_type: Some(self.return_type),
            ..Default::default()
        }
    }
}

/// Decodes blocks of data packets into a cloud; one per frame being built.
pub struct FrameDecoder {
    model: SensorModel,
    mode: ReturnMode,
    slots: [Slot; SLOTS],
    distance_resolution_m: f64,
    convention: Convention,
    min_range_m: f64,
    /// Device time (µs past the hour) of the frame's first firing.
    frame_start_us: Option<f64>,
    columns: Columns,
    turns: [Option<Box<SlotTurns>>; TURN_CACHE],
    last_delta_cdeg: f64,
}

impl FrameDecoder {
    /// A decoder for `model`'s packets in return mode `mode`; an error if the options'
    /// laser table is not one for this model.
    pub fn new(
        model: SensorModel,
        mode: ReturnMode,
        options: &DecodeOptions,
    ) -> Result<Self, TableMismatch> {
        let built_in;
        let table = match &options.table {
            Some(t) => t,
            None => {
                built_in = LaserTable::built_in(model);
                &built_in
            }
        };
        if table.lasers.len() != model.lasers() || table.rings.len() != model.lasers() {
            return Err(TableMismatch {
                table_lasers: table.lasers.len(),
                model,
            });
        }
        let period = model.block_period_us();
        let slots = std::array::from_fn(|j| {
            let laser = model.laser_of_slot(j);
            let l = &table.lasers[laser];
            let offset_us = model.slot_offset_us(j);
            Slot {
                cos_vert: l.cos_vert,
                sin_vert: l.sin_vert,
                vertical_offset_m: l.vertical_offset_m,
                horizontal_offset_m: l.horizontal_offset_m,
                distance_offset_m: l.distance_offset_m,
                azimuth_offset_deg: l.azimuth_offset_deg,
                offset_us,
                offset_fraction: offset_us / period,
                ring: table.rings[laser],
            }
        });
        Ok(Self {
            model,
            mode,
            slots,
            distance_resolution_m: table.distance_resolution_m,
            convention: options.convention,
            min_range_m: options.min_range_m,
            frame_start_us: None,
            columns: Columns::default(),
            turns: Default::default(),
            last_delta_cdeg: 0.0,
        })
    }

    /// Firings per packet: 12 blocks, or 6 block pairs in dual mode.
    pub fn firings(&self) -> usize {
        if self.mode == ReturnMode::Dual {
            BLOCKS / 2
        } else {
            BLOCKS
        }
    }

    /// Which cache entry holds the slots' turns for a firing that rotates by `delta_cdeg`
    /// (a whole number of hundredths within 0..=500); computed on first use.
    fn turns_for(&mut self, delta_cdeg: f64) -> usize {
        let key = (delta_cdeg as usize) % TURN_CACHE;
        let slots = &self.slots;
        let entry = &mut self.turns[key];
        if entry.as_ref().is_none_or(|t| t.delta_cdeg != delta_cdeg) {
            let deg: [f64; SLOTS] = std::array::from_fn(|j| {
                delta_cdeg * 0.01 * slots[j].offset_fraction - slots[j].azimuth_offset_deg
            });
            let sin_cos = deg.map(|d| d.to_radians().sin_cos());
            *entry = Some(Box::new(SlotTurns {
                delta_cdeg,
                deg,
                sin: sin_cos.map(|v| v.0),
                cos: sin_cos.map(|v| v.1),
            }));
        }
        key
    }

    /// Decodes firings `from..to` of a packet (firing = block, or block pair in dual mode).
    pub fn push(&mut self, p: &DataPacket<'_>, from: usize, to: usize) {
        let dual = self.mode == ReturnMode::Dual;
        let step = if dual { 2 } else { 1 };
        let period = self.model.block_period_us();
        let ts = f64::from(p.timestamp_us());
        let single_kind = match self.mode {
            ReturnMode::Last => ReturnType::Last,
            _ => ReturnType::Strongest,
        };
        for f in from..to.min(self.firings()) {
            let i = f * step;
            if !p.block_valid(i) || (dual && !p.block_valid(i + 1)) {
                continue;
            }
            let az_cdeg = p.azimuth_cdeg(i);
            if az_cdeg >= 36000 {
                continue;
            }
            let az = f64::from(az_cdeg);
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
            // Each slot's azimuth: the firing's (exact from the table), turned by the slot's.
            let (s0, c0) = hundredths()[usize::from(az_cdeg)];
            let az_deg = az * 0.01;
            let key = self.turns_for(delta);
            let turns = self.turns[key].as_deref().expect("filled by turns_for");
            let mut sin_a = [0.0; SLOTS];
            let mut cos_a = [0.0; SLOTS];
            let mut azimuth = [0.0f32; SLOTS];
            let mut time = [0.0f32; SLOTS];
            for j in 0..SLOTS {
                let (st, ct) = (turns.sin[j], turns.cos[j]);
                sin_a[j] = s0 * ct + c0 * st;
                cos_a[j] = c0 * ct - s0 * st;
                azimuth[j] = wrap_degrees(az_deg + turns.deg[j]) as f32;
                time[j] = (rel_start + self.slots[j].offset_us) as f32;
            }
            self.columns.room(if dual { 2 * SLOTS } else { SLOTS });
            let first = p.channels(i);
            if !dual {
                for j in 0..SLOTS {
                    let (d, r) = channel(first, j);
                    let a = (sin_a[j], cos_a[j], azimuth[j], time[j]);
                    self.point(j, d, r, a, single_kind);
                }
                continue;
            }
            let second = p.channels(i + 1);
            for j in 0..SLOTS {
                let a = (sin_a[j], cos_a[j], azimuth[j], time[j]);
                let (d, r) = channel(first, j);
                let (d_other, r_other) = channel(second, j);
                if d == d_other && r == r_other {
                    self.point(j, d, r, a, ReturnType::StrongestAndLast);
                } else {
                    self.point(j, d, r, a, ReturnType::Last);
                    let kind = if r > r_other {
                        ReturnType::SecondStrongest
                    } else {
                        ReturnType::Strongest
                    };
                    self.point(j, d_other, r_other, a, kind);
                }
            }
        }
    }

    /// One return of slot `j` at the point's azimuth (its sine and cosine); a zero distance
    /// (no return) or one closer than the minimum range is written but not kept.
    /// `at` is the slot's (sin, cos) of the azimuth, the azimuth in degrees and the time.
    #[inline(always)]
    fn point(&mut self, j: usize, raw: u16, reflectivity: u8, at: Angles, kind: ReturnType) {
        let (sin_a, cos_a, azimuth_deg, time_us) = at;
        let l = &self.slots[j];
        let d = f64::from(raw) * self.distance_resolution_m + l.distance_offset_m;
        let keep = (raw != 0) & (d >= self.min_range_m);
        let xy = d * l.cos_vert - l.vertical_offset_m * l.sin_vert;
        let xv = xy * sin_a - l.horizontal_offset_m * cos_a;
        let yv = xy * cos_a + l.horizontal_offset_m * sin_a;
        let z = d * l.sin_vert + l.vertical_offset_m * l.cos_vert;
        let (x, y) = match self.convention {
            Convention::Velodyne => (xv, yv),
            Convention::Ros => (yv, -xv),
        };
        let ring = l.ring;
        self.columns.put(
            keep,
            [x as f32, y as f32, z as f32],
            f32::from(reflectivity),
            azimuth_deg,
            time_us,
            ring,
            kind,
        );
    }

    /// Room for `points` more points in the frame being built (and a firing's worth more:
    /// each firing asks for room for all its slots, kept or not).
    pub fn reserve(&mut self, points: usize) {
        self.columns.room(points + 2 * SLOTS);
    }

    /// Device time of the first firing, µs past the hour.
    pub fn frame_start_us(&self) -> Option<f64> {
        self.frame_start_us
    }

    /// The cloud so far; the decoder starts a new frame as a new decoder would (nothing of
    /// this frame carries over).
    pub fn finish(&mut self, meta: FrameMeta) -> PointCloud {
        let mut cloud = std::mem::take(&mut self.columns).into_cloud();
        self.frame_start_us = None;
        self.last_delta_cdeg = 0.0;
        cloud.meta = meta;
        cloud
    }
}

/// Distance and reflectivity of slot `j` among a block's channels.
#[inline(always)]
fn channel(channels: &[u8; 3 * SLOTS], j: usize) -> (u16, u8) {
    let b = 3 * j;
    (
        u16::from_le_bytes([channels[b], channels[b + 1]]),
        channels[b + 2],
    )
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
    let mut decoder = FrameDecoder::new(index.model, index.return_mode, options)?;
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
mod tests {
    use super::*;

    /// A data packet whose block `i` has azimuth `az(i)` and whose slot `j` of block `i`
    /// has distance `dist(i, j)` and reflectivity `refl(i, j)`.
    fn packet(
        az: impl Fn(usize) -> u16,
        dist: impl Fn(usize, usize) -> u16,
        refl: impl Fn(usize, usize) -> u8,
        mode_byte: u8,
        product: u8,
    ) -> Vec<u8> {
        let mut b = vec![0u8; 1206];
        for i in 0..BLOCKS {
            let o = i * 100;
            b[o] = 0xff;
            b[o + 1] = 0xee;
            b[o + 2..o + 4].copy_from_slice(&az(i).to_le_bytes());
            for j in 0..SLOTS {
                let c = o + 4 + 3 * j;
                b[c..c + 2].copy_from_slice(&dist(i, j).to_le_bytes());
                b[c + 2] = refl(i, j);
            }
        }
        b[1200..1204].copy_from_slice(&1_000_000u32.to_le_bytes());
        b[1204] = mode_byte;
        b[1205] = product;
        b
    }

    /// The manual's formulas, term by term, with the library's trigonometry.
    fn by_the_book(
        model: SensorModel,
        az_cdeg: f64,
        delta_cdeg: f64,
        j: usize,
        raw: u16,
    ) -> ([f64; 3], f64) {
        let table = LaserTable::built_in(model);
        let l = &table.lasers[model.laser_of_slot(j)];
        let az = az_cdeg + delta_cdeg * model.slot_offset_us(j) / model.block_period_us();
        let alpha = (az * 0.01 - l.azimuth_offset_deg).to_radians();
        let d = f64::from(raw) * table.distance_resolution_m + l.distance_offset_m;
        let w = l.vertical_deg.to_radians();
        let xy = d * w.cos() - l.vertical_offset_m * w.sin();
        let x = xy * alpha.sin() - l.horizontal_offset_m * alpha.cos();
        let y = xy * alpha.cos() + l.horizontal_offset_m * alpha.sin();
        let z = d * w.sin() + l.vertical_offset_m * w.cos();
        ([x, y, z], (alpha.to_degrees()).rem_euclid(360.0))
    }

    #[test]
    fn points_follow_the_manual_s_formulas_across_the_azimuth_wrap() {
        for (model, product) in [
            (SensorModel::Vlp32c, 0x28),
            (SensorModel::Hdl32e, 0x21),
            (SensorModel::Vlp16, 0x22),
        ] {
            // Azimuths step 20 cdeg (an odd 21 once) and wrap past 36000 inside the packet.
            let az = |i: usize| ((35_900 + 20 * i + usize::from(i > 6)) % 36_000) as u16;
            // Every fifth slot has no return; the rest 0.5–130 m.
            let dist = |i: usize, j: usize| {
                if (i + j).is_multiple_of(5) {
                    0
                } else {
                    (250 + 997 * (i * SLOTS + j) % 64_000) as u16
                }
            };
            let bytes = packet(az, dist, |i, j| (i + j) as u8, 0x37, product);
            let p = DataPacket::parse(&bytes).expect("a data packet");
            let mut decoder =
                FrameDecoder::new(model, ReturnMode::Strongest, &DecodeOptions::default())
                    .expect("built-in table");
            decoder.push(&p, 0, BLOCKS);
            let cloud = decoder.finish(FrameMeta::default());
            let mut k = 0;
            let mut last_delta = 0.0;
            for i in 0..BLOCKS {
                let a = f64::from(az(i));
                let delta = if i + 1 < BLOCKS {
                    (f64::from(az(i + 1)) - a).rem_euclid(36_000.0)
                } else {
                    last_delta
                };
                last_delta = delta;
                for j in 0..SLOTS {
                    let raw = dist(i, j);
                    if raw == 0 {
                        continue;
                    }
                    let (xyz, azimuth) = by_the_book(model, a, delta, j, raw);
                    let got = cloud.positions[k];
                    for c in 0..3 {
                        let tol = 1e-7 * xyz[c].abs() + 1e-6;
                        assert!(
                            (f64::from(got[c]) - xyz[c]).abs() < tol,
                            "{} block {i} slot {j}: {got:?} vs {xyz:?}",
                            model.name()
                        );
                    }
                    let got_az = f64::from(cloud.azimuth_deg.as_ref().unwrap()[k]);
                    let gap = (got_az - azimuth).abs();
                    assert!(gap.min(360.0 - gap) < 1e-4, "{got_az} vs {azimuth}");
                    assert!((0.0..360.0).contains(&got_az));
                    let t = i as f64 * model.block_period_us() + model.slot_offset_us(j);
                    let got_t = f64::from(cloud.time_offset_us.as_ref().unwrap()[k]);
                    assert!((got_t - t).abs() < 1e-3, "{got_t} vs {t}");
                    assert_eq!(cloud.intensity.as_ref().unwrap()[k], ((i + j) as u8) as f32);
                    k += 1;
                }
            }
            assert_eq!(
                k,
                cloud.len(),
                "{}: zero distances are no points",
                model.name()
            );
            assert_eq!(cloud.ring.as_ref().unwrap().len(), k);
            assert_eq!(cloud.return_type.as_ref().unwrap().len(), k);
        }
    }

    #[test]
    fn dual_returns_are_told_apart_and_near_ones_dropped() {
        // Block pairs: the last return, then the strongest (or second strongest).
        let az = |i: usize| (1000 + 20 * (i / 2)) as u16;
        let dist = |i: usize, j: usize| match j % 3 {
            0 => 400,                        // both returns the same: one point
            1 => 400 + 100 * (i % 2) as u16, // two points
            _ => 100,                        // 0.2 m: below the minimum range
        };
        let bytes = packet(az, dist, |_, j| j as u8, 0x39, 0x28);
        let p = DataPacket::parse(&bytes).unwrap();
        let options = DecodeOptions {
            min_range_m: 0.5,
            ..Default::default()
        };
        let mut decoder = FrameDecoder::new(SensorModel::Vlp32c, ReturnMode::Dual, &options)
            .expect("built-in table");
        decoder.push(&p, 0, decoder.firings());
        let cloud = decoder.finish(FrameMeta::default());
        let kinds = cloud.return_type.unwrap();
        let same = kinds
            .iter()
            .filter(|k| **k == ReturnType::StrongestAndLast)
            .count();
        let last = kinds.iter().filter(|k| **k == ReturnType::Last).count();
        // Per firing: 11 slots with j % 3 == 0 and 11 with j % 3 == 1 of 32; 6 firings.
        assert_eq!(same, 6 * 11);
        assert_eq!(last, 6 * 11);
        assert_eq!(cloud.positions.len(), 6 * 33);
    }

    #[test]
    fn a_table_for_another_sensor_is_refused_with_a_sentence() {
        let options = DecodeOptions {
            table: Some(LaserTable::built_in(SensorModel::Vlp16)),
            ..Default::default()
        };
        let err = FrameDecoder::new(SensorModel::Vlp32c, ReturnMode::Strongest, &options)
            .err()
            .expect("a 16-laser table for a 32-laser sensor");
        assert_eq!(
            err.to_string(),
            "the laser table has 16 lasers, but the capture is from a VLP-32C, which has 32: \
             give this sensor's own table (or none, for the built-in one)"
        );
    }

    #[test]
    fn azimuths_wrap_into_a_turn() {
        for deg in [-359.99, -0.001, 0.0, 12.5, 359.999, 360.0, 719.9, 1e6, -1e6] {
            let w = wrap_degrees(deg);
            assert!((w - f64::rem_euclid(deg, 360.0)).abs() < 1e-9, "{deg}: {w}");
        }
    }
}
