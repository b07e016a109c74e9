//! A Hesai capture: one pass records where every frame (one rotation, cut where the block
//! azimuth passes 0°, as nebula's default `cut_angle`) starts, its times and point count;
//! any frame then decodes on its own.

use std::io::{Read, Seek};
use std::ops::ControlFlow;

use serde::Serialize;

use super::calibration::HesaiCalibration;
use super::model::{HesaiModel, HesaiPacket};
use crate::cloud::{FrameMeta, PointCloud, ReturnType};
use crate::indexing::{IndexError, Progress, RecordScan};
use crate::pcap::{PcapError, PcapReader, udp_datagram};
use crate::velodyne::{Convention, DataSource, DecodeOptions};

/// A frame ends where the azimuth falls back by more than this (0.01°).
const WRAP_SLACK_CDEG: i32 = 1000;
/// A frame is cut after this many packets even without an azimuth wrap (a stalled motor,
/// a damaged capture): four times the longest rotation of any model, so that memory stays
/// bounded by a frame.
const MAX_FRAME_PACKETS: u32 = 8000;
/// A pause this long between packets starts a new frame, ns.
const MAX_GAP_NS: u64 = 500_000_000;

/// Whether a packet at `t_ns` after one at `prev` (ns) starts a new frame by time.
fn time_gap(prev: Option<i64>, t_ns: i64) -> bool {
    prev.is_some_and(|p| t_ns.saturating_sub(p).unsigned_abs() > MAX_GAP_NS)
}

/// Dual returns closer than this to the group's other return are one point (nebula's
/// `dual_return_distance_threshold`), m.
const DUAL_THRESHOLD_M: f64 = 0.1;

/// Where one frame lies in the capture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct HesaiFrameEntry {
    /// Byte offset of the record holding the frame's first block group.
    pub start_offset: u64,
    /// First block group within that packet.
    pub start_group: u16,
    /// Packets the frame spans.
    pub packets: u32,
    /// Points decoded (before a minimum range).
    pub points: u32,
    /// Time of the first block, µs since the Unix epoch.
    pub start_time_us: i64,
    /// Time of the last block, µs since the Unix epoch.
    pub end_time_us: i64,
    /// The recording host's time of the packet holding the first block, µs since the Unix
    /// epoch (pcap record, or the bag message's log time).
    pub start_host_us: i64,
}

/// Everything one pass over a Hesai capture learns.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct HesaiIndex {
    /// The sensor model (from the packets' layout).
    pub model: HesaiModel,
    /// The return-mode byte of the first packet.
    pub return_mode: u8,
    /// Returns per firing (1 or 2).
    pub returns: usize,
    /// Whose packets were indexed.
    pub source: DataSource,
    /// The frames in capture order.
    pub frames: Vec<HesaiFrameEntry>,
    /// "sensor": packet times from the sensor's UTC date and µs counter; "pcap": from the
    /// capture's clock where the packets carry no date.
    pub time_reference: &'static str,
    /// Data packets indexed.
    pub data_packets: u64,
    /// Packets of other sizes or sources, or not UDP.
    pub other_packets: u64,
    /// What was read past.
    pub warnings: Vec<String>,
}

impl HesaiIndex {
    /// Every frame's times, for synchronisation.
    pub fn frame_clocks(&self) -> Vec<crate::sync::FrameClock> {
        self.frames
            .iter()
            .map(|f| {
                crate::sync::FrameClock::stamped(f.start_time_us, f.end_time_us, f.start_host_us)
            })
            .collect()
    }

    /// Frame `k`'s metadata (panics if `k` is out of range).
    pub fn frame_meta(&self, k: usize) -> FrameMeta {
        let e = &self.frames[k];
        FrameMeta {
            index: k,
            sensor_name: Some(self.model.name().to_string()),
            start_time_us: Some(e.start_time_us),
            end_time_us: Some(e.end_time_us),
            time_is_utc: true,
            ..Default::default()
        }
    }

    /// Points in all frames.
    pub fn total_points(&self) -> u64 {
        self.frames.iter().map(|f| u64::from(f.points)).sum()
    }

    /// "single (0x37 strongest)" and the like.
    pub fn return_mode_name(&self) -> &'static str {
        match self.return_mode {
            0x33 => "first",
            0x34 => "second",
            0x37 => "strongest",
            0x38 => "last",
            0x39 => "dual (last, strongest)",
            0x3a => "dual (first, second)",
            0x3b => "dual (first, last)",
            0x3c => "dual (first, strongest)",
            0x3e => "dual (strongest, second strongest)",
            _ => "unknown",
        }
    }
}

/// Which returns of channel `ch` in block group `g` are points: a non-zero distance within
/// `range_m`; of returns equal to another of the group (same distance and reflectivity),
/// or within 0.1 m of it, only the group's last one (as nebula keeps them).
#[inline]
fn kept(
    p: &HesaiPacket<'_>,
    g: usize,
    n: usize,
    ch: usize,
    unit_m: f64,
    range_m: (f64, f64),
) -> [bool; 2] {
    let mut keep = [false; 2];
    let units: [(u16, u8); 2] =
        std::array::from_fn(|r| if r < n { p.unit(g * n + r, ch) } else { (0, 0) });
    for r in 0..n {
        let (dist, refl) = units[r];
        let d = f64::from(dist) * unit_m;
        if dist == 0 || d < range_m.0 || d > range_m.1 {
            continue;
        }
        let last = r + 1 == n;
        if !last {
            let clash = (0..n).filter(|&o| o != r).any(|o| {
                let (od, orf) = units[o];
                (od == dist && orf == refl) || (f64::from(od) * unit_m - d).abs() < DUAL_THRESHOLD_M
            });
            if clash {
                continue;
            }
        }
        keep[r] = true;
    }
    keep
}

fn parse<'a>(index: &HesaiIndex, payload: &'a [u8]) -> Option<HesaiPacket<'a>> {
    HesaiPacket::parse(payload, index.model).filter(|p| p.returns() == Some(index.returns))
}

/// Whether a capture's first packets are Hesai data packets: the model, if so.
pub fn sniff_hesai<R: Read + Seek>(
    reader: &mut PcapReader<R>,
) -> Result<Option<HesaiModel>, IndexError> {
    let start = reader.position();
    let mut found = None;
    for _ in 0..400 {
        let rec = match reader.next_record() {
            Ok(Some(r)) => r,
            _ => break,
        };
        let Some(udp) = udp_datagram(rec.link, rec.data) else {
            continue;
        };
        if udp.payload.len() == crate::velodyne::DATA_PACKET_BYTES {
            break;
        }
        if let Some(m) = HesaiModel::detect(udp.payload) {
            found = Some(m);
            break;
        }
    }
    reader.seek_to(start)?;
    drop(reader.take_warnings());
    Ok(found)
}

/// Indexes a Hesai capture of `model` in one pass (the first data source's packets unless
/// `source` says). `progress` is called every few MB; `Break` cancels.
pub fn build_hesai_index<R: Read + Seek>(
    reader: &mut PcapReader<R>,
    model: HesaiModel,
    source: DataSource,
    min_range_m: f64,
    progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<HesaiIndex, IndexError> {
    let layout = model.layout();
    let range_m = (layout.range_m.0.max(min_range_m), layout.range_m.1);
    let mut index = HesaiIndex {
        model,
        return_mode: 0,
        returns: 0,
        source,
        frames: Vec::new(),
        time_reference: "sensor",
        data_packets: 0,
        other_packets: 0,
        warnings: Vec::new(),
    };
    let mut used: Option<DataSource> = None;
    let (mut other_sources, mut other_modes, mut undated, mut bad_azimuth) =
        (false, 0u64, 0u64, 0u64);
    let mut current: Option<HesaiFrameEntry> = None;
    let mut prev_rel: Option<i32> = None;
    let mut prev_t_ns: Option<i64> = None;
    let mut scan = RecordScan::new(reader);
    while let Some(rec) = scan.next(index.frames.len(), progress)? {
        let offset = rec.offset;
        let host_ns = rec.timestamp_ns;
        let Some(udp) = udp_datagram(rec.link, rec.data) else {
            index.other_packets += 1;
            continue;
        };
        let Some(p) = HesaiPacket::parse(udp.payload, model).filter(|_| source.matches(&udp))
        else {
            index.other_packets += 1;
            continue;
        };
        let this = DataSource {
            src_ip: Some(udp.src_ip),
            port: Some(udp.dst_port),
        };
        match used {
            None => used = Some(this),
            Some(s) if s != this => {
                other_sources = true;
                index.other_packets += 1;
                continue;
            }
            _ => {}
        }
        let Some(n) = p.returns() else {
            other_modes += 1;
            continue;
        };
        if index.returns == 0 {
            index.returns = n;
            index.return_mode = p.return_mode();
        } else if n != index.returns {
            other_modes += 1;
            continue;
        }
        index.data_packets += 1;
        let t_ns = p.time_ns().unwrap_or_else(|| {
            undated += 1;
            host_ns
        });
        let gap = time_gap(prev_t_ns, t_ns);
        prev_t_ns = Some(t_ns);
        if gap
            || current
                .as_ref()
                .is_some_and(|e| e.packets >= MAX_FRAME_PACKETS)
        {
            if let Some(done) = current.take() {
                index.frames.push(done);
            }
            prev_rel = None;
        }
        let unit_m = p.distance_unit_m();
        let mode_flag = p.mode_flag();
        let mut counted_in: Option<(u64, u16)> = None;
        for g in 0..layout.blocks / n {
            let az = p.azimuth_cdeg(g * n);
            if az >= 36000 {
                bad_azimuth += 1;
                continue;
            }
            let rel = i32::from(az);
            let wrapped = prev_rel.is_some_and(|prev| rel + WRAP_SLACK_CDEG < prev);
            prev_rel = Some(rel);
            let block_us = t_ns
                .saturating_add(model.firing_offset_ns(g * n, 0, n, mode_flag))
                .div_euclid(1000);
            if wrapped && let Some(done) = current.take() {
                index.frames.push(done);
            }
            let e = current.get_or_insert(HesaiFrameEntry {
                start_offset: offset,
                start_group: g as u16,
                packets: 0,
                points: 0,
                start_time_us: block_us,
                end_time_us: block_us,
                start_host_us: host_ns.div_euclid(1000),
            });
            let key = (e.start_offset, e.start_group);
            if counted_in != Some(key) {
                e.packets += 1;
                counted_in = Some(key);
            }
            e.end_time_us = e.end_time_us.max(block_us);
            for ch in 0..layout.channels {
                let k = kept(&p, g, n, ch, unit_m, range_m);
                e.points += u32::from(k[0]) + u32::from(k[1]);
            }
        }
    }
    scan.finish(&mut index.warnings);
    if let Some(done) = current.take() {
        index.frames.push(done);
    }
    index.source = used.unwrap_or(source);
    if index.frames.is_empty() {
        return Err(IndexError::NoData(format!(
            "no {} data packets with a known return mode were found",
            model.name()
        )));
    }
    if undated == index.data_packets {
        index.time_reference = "pcap";
    } else if undated > 0 {
        index.warnings.push(format!(
            "{undated} packets carry no valid date; their times are the capture's clock"
        ));
    }
    if other_modes > 0 {
        index.warnings.push(format!(
            "{other_modes} packets have another or an unknown return mode and were left out"
        ));
    }
    if bad_azimuth > 0 {
        index.warnings.push(format!(
            "{bad_azimuth} blocks had an azimuth past 360° (damage) and were left out"
        ));
    }
    if other_sources {
        index.warnings.push("packets from more than one sensor: only the first one's were indexed (give --port for another)".into());
    }
    Ok(index)
}

/// Per channel: cos and sin of the elevation, the azimuth offset (0.01°), and the ring
/// (0 = lowest beam).
#[derive(Clone, Debug)]
pub struct HesaiAngles {
    cos_e: Vec<f64>,
    sin_e: Vec<f64>,
    offset_cdeg: Vec<f64>,
    ring: Vec<u16>,
}

impl HesaiAngles {
    /// The angles of a table, checked against the model's channel count.
    pub fn new(model: HesaiModel, table: &HesaiCalibration) -> Result<Self, IndexError> {
        let channels = model.layout().channels;
        if table.channels() != channels {
            return Err(IndexError::Sensor(format!(
                "the Hesai angle table has {} channels, but the capture is from a {}, which has {channels}: give this sensor's own table (or none, for the built-in one)",
                table.channels(),
                model.name()
            )));
        }
        let mut order: Vec<usize> = (0..channels).collect();
        order.sort_by(|&a, &b| table.elevation_deg[a].total_cmp(&table.elevation_deg[b]));
        let mut ring = vec![0u16; channels];
        for (r, &ch) in order.iter().enumerate() {
            ring[ch] = r as u16;
        }
        Ok(Self {
            cos_e: table
                .elevation_deg
                .iter()
                .map(|e| e.to_radians().cos())
                .collect(),
            sin_e: table
                .elevation_deg
                .iter()
                .map(|e| e.to_radians().sin())
                .collect(),
            offset_cdeg: table.azimuth_deg.iter().map(|a| a * 100.0).collect(),
            ring,
        })
    }
}

/// Points of block groups, as they are pushed, into one frame's cloud.
pub(crate) struct FrameBuilder {
    model: HesaiModel,
    returns: usize,
    mode_byte: u8,
    range_m: (f64, f64),
    ros: bool,
    /// Point times are µs after this.
    start_us: Option<i64>,
    cloud: PointCloud,
}

impl FrameBuilder {
    pub(crate) fn new(
        model: HesaiModel,
        returns: usize,
        mode_byte: u8,
        options: &DecodeOptions,
        capacity: usize,
    ) -> Self {
        let layout = model.layout();
        Self {
            model,
            returns,
            mode_byte,
            range_m: (layout.range_m.0.max(options.min_range_m), layout.range_m.1),
            ros: options.convention == Convention::Ros,
            start_us: None,
            cloud: PointCloud::with_sensor_attributes(capacity),
        }
    }

    /// Starts point times at `us` (else at the first group pushed).
    pub(crate) fn start_at(&mut self, us: i64) {
        self.start_us = Some(us);
    }

    /// Whether no group was pushed since the last frame.
    pub(crate) fn is_fresh(&self) -> bool {
        self.start_us.is_none()
    }

    /// The kept returns of block group `g` of a packet stamped `t_ns`.
    pub(crate) fn push_group(
        &mut self,
        p: &HesaiPacket<'_>,
        g: usize,
        t_ns: i64,
        angles: &HesaiAngles,
    ) {
        let (model, n) = (self.model, self.returns);
        let layout = model.layout();
        let az = p.azimuth_cdeg(g * n);
        if az >= 36000 {
            return;
        }
        let unit_m = p.distance_unit_m();
        let mode_flag = p.mode_flag();
        let start_us = *self.start_us.get_or_insert(
            t_ns.saturating_add(model.firing_offset_ns(g * n, 0, n, mode_flag))
                .div_euclid(1000),
        );
        let cloud = &mut self.cloud;
        for ch in 0..layout.channels {
            let keep = kept(p, g, n, ch, unit_m, self.range_m);
            for (r, _) in keep.iter().enumerate().take(n).filter(|(_, k)| **k) {
                let b = g * n + r;
                let (dist, refl) = p.unit(b, ch);
                let d = f64::from(dist) * unit_m;
                let a = (f64::from(az) + angles.offset_cdeg[ch]).rem_euclid(36000.0);
                let (s, c) = (a * (std::f64::consts::PI / 18000.0)).sin_cos();
                let xy = d * angles.cos_e[ch];
                let (x, y) = if self.ros {
                    (xy * c, -xy * s)
                } else {
                    (xy * s, xy * c)
                };
                cloud
                    .positions
                    .push([x as f32, y as f32, (d * angles.sin_e[ch]) as f32]);
                let t_us = t_ns.saturating_add(model.firing_offset_ns(b, ch, n, mode_flag)) as f64
                    / 1000.0;
                push(&mut cloud.intensity, f32::from(refl));
                push(&mut cloud.ring, angles.ring[ch]);
                push(&mut cloud.azimuth_deg, (a / 100.0) as f32);
                push(&mut cloud.time_offset_us, (t_us - start_us as f64) as f32);
                push(
                    &mut cloud.return_type,
                    return_type(self.mode_byte, model, r, n, p, g, ch),
                );
            }
        }
    }

    /// The frame so far, with `meta`; the builder starts the next one.
    pub(crate) fn finish(&mut self, mut meta: FrameMeta) -> PointCloud {
        let mut cloud = std::mem::take(&mut self.cloud);
        if let (None, Some(s)) = (meta.start_time_us, self.start_us) {
            meta.start_time_us = Some(s);
            let last = cloud
                .time_offset_us
                .as_ref()
                .and_then(|t| t.iter().copied().reduce(f32::max))
                .unwrap_or(0.0);
            meta.end_time_us = Some(s + last as i64);
        }
        cloud.meta = meta;
        self.start_us = None;
        self.cloud = PointCloud::with_sensor_attributes(0);
        cloud
    }
}

/// Decodes frame `k`: each kept return as a point (Hesai's own frame, +y at azimuth 0 and x
/// to its right, as the Velodyne manual's; `Convention::Ros` turns it to +x forward), with
/// reflectivity, ring, azimuth, time and, in dual modes, which return it is.
pub fn decode_hesai_frame<R: Read + Seek>(
    reader: &mut PcapReader<R>,
    index: &HesaiIndex,
    angles: &HesaiAngles,
    k: usize,
    options: &DecodeOptions,
) -> Result<PointCloud, IndexError> {
    let entry = *index.frames.get(k).ok_or(IndexError::NoSuchFrame {
        frame: k,
        frames: index.frames.len(),
    })?;
    let end = index
        .frames
        .get(k + 1)
        .map(|e| (e.start_offset, e.start_group));
    let model = index.model;
    let n = index.returns;
    let mut frame = FrameBuilder::new(model, n, index.return_mode, options, entry.points as usize);
    frame.start_at(entry.start_time_us);
    reader.seek_to(entry.start_offset)?;
    let mut first = true;
    'records: loop {
        let rec = match reader.next_record() {
            Ok(Some(r)) => r,
            Ok(None) | Err(PcapError::Truncated { .. } | PcapError::Unreadable { .. }) => break,
            Err(e) => return Err(e.into()),
        };
        let offset = rec.offset;
        if end.is_some_and(|(o, _)| offset > o) {
            break;
        }
        let host_ns = rec.timestamp_ns;
        let Some(udp) = udp_datagram(rec.link, rec.data) else {
            continue;
        };
        if !index.source.matches(&udp) {
            continue;
        }
        let Some(p) = parse(index, udp.payload) else {
            continue;
        };
        let t_ns = p.time_ns().unwrap_or(host_ns);
        let from = if first {
            usize::from(entry.start_group)
        } else {
            0
        };
        first = false;
        for g in from..model.layout().blocks / n {
            if end == Some((offset, g as u16)) {
                break 'records;
            }
            frame.push_group(&p, g, t_ns, angles);
        }
        if end.is_some_and(|(o, _)| o == offset) {
            break;
        }
    }
    Ok(frame.finish(index.frame_meta(k)))
}

/// Hesai packets in, whole frames out, cut as the file index cuts them: a frame received
/// live equals the frame decoded from a recording of the same packets.
pub struct HesaiSplitter {
    model: HesaiModel,
    angles: HesaiAngles,
    options: DecodeOptions,
    frame: Option<FrameBuilder>,
    prev_rel: Option<i32>,
    prev_t_ns: Option<i64>,
    /// Return count and mode byte of the first packet.
    mode: Option<(usize, u8)>,
    /// Packets in the frame being built.
    frame_packets: u32,
    frames: usize,
}

impl HesaiSplitter {
    /// A splitter for `model`'s packets with an angle table (the built-in one if `None`).
    pub fn new(
        model: HesaiModel,
        table: Option<&HesaiCalibration>,
        options: DecodeOptions,
    ) -> Result<Self, IndexError> {
        let builtin;
        let table = match table {
            Some(t) => t,
            None => {
                builtin = HesaiCalibration::builtin(model);
                &builtin
            }
        };
        Ok(Self {
            model,
            angles: HesaiAngles::new(model, table)?,
            options,
            frame: None,
            prev_rel: None,
            prev_t_ns: None,
            mode: None,
            frame_packets: 0,
            frames: 0,
        })
    }

    /// The model decoded.
    pub fn model(&self) -> HesaiModel {
        self.model
    }

    /// Decodes one packet (`host_ns`: its arrival, for packets without a date); returns the
    /// frames it completed. Packets of another model or return mode are `None`.
    pub fn push(&mut self, payload: &[u8], host_ns: i64) -> Option<Vec<PointCloud>> {
        let p = HesaiPacket::parse(payload, self.model)?;
        let n = p.returns()?;
        // As the file index: the first packet's return mode holds; packets of another (the
        // sensor switched modes) are left out.
        let (returns, mode) = *self.mode.get_or_insert((n, p.return_mode()));
        if n != returns {
            return Some(Vec::new());
        }
        let t_ns = p.time_ns().unwrap_or(host_ns);
        let mut done = Vec::new();
        let gap = time_gap(self.prev_t_ns, t_ns);
        self.prev_t_ns = Some(t_ns);
        if gap || self.frame_packets >= MAX_FRAME_PACKETS {
            if let Some(f) = self.frame.as_mut().filter(|f| !f.is_fresh()) {
                let meta = FrameMeta {
                    index: self.frames,
                    sensor_name: Some(self.model.name().to_string()),
                    time_is_utc: true,
                    ..Default::default()
                };
                self.frames += 1;
                done.push(f.finish(meta));
            }
            self.frame_packets = 0;
            self.prev_rel = None;
        }
        let mut counted = false;
        for g in 0..self.model.layout().blocks / n {
            let az = p.azimuth_cdeg(g * n);
            if az >= 36000 {
                continue;
            }
            let rel = i32::from(az);
            let wrapped = self
                .prev_rel
                .is_some_and(|prev| rel + WRAP_SLACK_CDEG < prev);
            self.prev_rel = Some(rel);
            let frame = self
                .frame
                .get_or_insert_with(|| FrameBuilder::new(self.model, n, mode, &self.options, 0));
            if wrapped && !frame.is_fresh() {
                let meta = FrameMeta {
                    index: self.frames,
                    sensor_name: Some(self.model.name().to_string()),
                    time_is_utc: true,
                    ..Default::default()
                };
                self.frames += 1;
                done.push(frame.finish(meta));
                self.frame_packets = 0;
                counted = false;
            }
            if !counted {
                self.frame_packets += 1;
                counted = true;
            }
            frame.push_group(&p, g, t_ns, &self.angles);
        }
        Some(done)
    }
}

fn push<T>(v: &mut Option<Vec<T>>, x: T) {
    if let Some(v) = v {
        v.push(x);
    }
}

/// What return `r` of a group is, in tiepoint's terms (first returns, which it has no
/// name for, are `Single`).
fn return_type(
    mode: u8,
    model: HesaiModel,
    r: usize,
    n: usize,
    p: &HesaiPacket<'_>,
    g: usize,
    ch: usize,
) -> ReturnType {
    if n == 1 {
        return match mode {
            0x37 => ReturnType::Strongest,
            0x38 => ReturnType::Last,
            _ => ReturnType::Single,
        };
    }
    let xt = matches!(model, HesaiModel::PandarXT32 | HesaiModel::PandarXT16);
    let other = p.unit(g * n + (1 - r), ch);
    let this = p.unit(g * n + r, ch);
    let strongest = this.1 >= other.1;
    match (mode, r) {
        (0x39, _) if this == other => ReturnType::StrongestAndLast,
        (0x39, 0) if strongest => ReturnType::StrongestAndLast,
        (0x39, 0) => ReturnType::Last,
        (0x39, _) if strongest => ReturnType::Strongest,
        (0x39, _) => ReturnType::SecondStrongest,
        (0x3b, 0) if xt => ReturnType::Last,
        (0x3b, 1) if !xt => ReturnType::Last,
        (0x3c, 1) if strongest => ReturnType::Strongest,
        (0x3c, 1) => ReturnType::SecondStrongest,
        (0x3e, 0) => ReturnType::Strongest,
        (0x3e, 1) => ReturnType::SecondStrongest,
        _ => ReturnType::Single,
    }
}
