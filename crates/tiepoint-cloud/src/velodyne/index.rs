//! One pass over a capture records where every frame starts (record byte offset and firing
//! within the packet), its times and point count, so that any frame decodes on its own.
//! Memory grows with the number of frames, not with the file.

use std::io::{Read, Seek};
use std::ops::ControlFlow;

use serde::Serialize;

use super::nmea::{NmeaSentence, parse_nmea};
use super::packet::{BLOCKS, DataPacket, PositionPacket, PpsStatus, SLOTS};
use super::{ReturnMode, SensorModel};
use crate::cloud::FrameMeta;
use crate::indexing::{IndexError, Progress, RecordScan};
use crate::pcap::{PcapError, PcapReader, UdpDatagram, udp_datagram};

const HOUR_US: i64 = 3_600_000_000;
/// Data packets inspected before the pass to learn model, return mode and the cut azimuth.
const PRESCAN_PACKETS: usize = 3000;
/// A capture paused this long starts a new frame even without an azimuth wrap.
const MAX_GAP_US: f64 = 500_000.0;
/// At most this many GPS sentences are kept (one per second is ~3 days).
const MAX_FIXES: usize = 250_000;

/// Which sensor's packets to use: the first data source seen unless given.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct DataSource {
    /// The sensor's IPv4 address; `None`: any.
    pub src_ip: Option<[u8; 4]>,
    /// The UDP destination port; `None`: any.
    pub port: Option<u16>,
}

impl DataSource {
    /// Whether a datagram comes from this source.
    pub fn matches(&self, udp: &UdpDatagram<'_>) -> bool {
        self.src_ip.is_none_or(|ip| ip == udp.src_ip) && self.port.is_none_or(|p| p == udp.dst_port)
    }
}

/// How to index a capture.
#[derive(Clone, Debug, Default)]
pub struct IndexOptions {
    /// Force the model (else: product byte and packet period).
    pub model: Option<SensorModel>,
    /// Whose packets to index.
    pub source: DataSource,
}

/// Where one frame (one rotation, cut at [`FrameIndex::cut_azimuth_cdeg`]) lies in the capture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct FrameEntry {
    /// Byte offset of the record holding the frame's first firing.
    pub start_offset: u64,
    /// Firing (block, or block pair in dual mode) within that packet.
    pub start_firing: u8,
    /// Data packets the frame spans.
    pub packets: u32,
    /// Returns with non-zero distance (identical dual returns once): the decoded point count.
    pub points: u32,
    /// Device clock, µs past the hour, of the first and last firing.
    pub start_device_us: u32,
    /// Device clock, µs past the hour, of the last firing's last laser.
    pub end_device_us: u32,
    /// Host clock (pcap) of the first packet, µs since the Unix epoch.
    pub start_host_us: i64,
    /// Absolute times of the first and last firing, µs since the Unix epoch.
    pub start_time_us: i64,
    /// Absolute time of the last firing's last laser, µs since the Unix epoch.
    pub end_time_us: i64,
}

/// A GPS sentence from a position packet.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GpsFix {
    /// Device clock of the position packet, µs past the hour.
    pub device_us: u32,
    /// Host clock (pcap) of the packet, µs since the Unix epoch.
    pub host_us: i64,
    /// The sensor's PPS lock at the time.
    pub pps: PpsStatus,
    /// The NMEA sentence the packet carries.
    pub sentence: NmeaSentence,
}

/// Everything one pass over a capture learns: frames, GPS fixes, packet counts.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FrameIndex {
    /// The sensor model (given or detected).
    pub model: SensorModel,
    /// The return mode of the data packets.
    pub return_mode: ReturnMode,
    /// The data packets' product byte (1205).
    pub product_byte: u8,
    /// Median device-clock time between data packets, µs.
    pub packet_period_us: f64,
    /// Frames are cut where the azimuth passes this angle (0.01°): 0 for full rotations,
    /// the middle of the unseen sector for captures cropped to a sector.
    pub cut_azimuth_cdeg: u16,
    /// Whose packets were indexed.
    pub source: DataSource,
    /// The frames in capture order.
    pub frames: Vec<FrameEntry>,
    /// GPS sentences from position packets, at most 250 000.
    pub gps: Vec<GpsFix>,
    /// Where the hour of the device clock came from: "gprmc" or "pcap".
    pub time_reference: &'static str,
    /// Data packets of the indexed source.
    pub data_packets: u64,
    /// Position (GPS) packets.
    pub position_packets: u64,
    /// Packets from other sources, of other sizes, or not UDP.
    pub other_packets: u64,
    /// Estimated from the azimuth the sensor turned between packets.
    pub lost_packets: u64,
    /// What was read past: damage, truncation, other sensors, odd firmware.
    pub warnings: Vec<String>,
}

impl FrameIndex {
    /// Every frame's times, for synchronisation. The lag is the sensor time of the frame's
    /// first packet (its first firing less that firing's place in the packet) against the
    /// host's time of that packet.
    pub fn frame_clocks(&self) -> Vec<crate::sync::FrameClock> {
        let period = self.model.block_period_us();
        self.frames
            .iter()
            .map(|f| crate::sync::FrameClock {
                start_time_us: f.start_time_us,
                end_time_us: f.end_time_us,
                host_lag_us: f.start_time_us as f64
                    - f64::from(f.start_firing) * period
                    - f.start_host_us as f64,
            })
            .collect()
    }

    /// Frame `k`'s metadata for its decoded cloud (panics if `k` is out of range).
    pub fn frame_meta(&self, k: usize) -> FrameMeta {
        let e = &self.frames[k];
        FrameMeta {
            index: k,
            sensor_model: Some(self.model),
            sensor_name: None,
            return_mode: Some(self.return_mode),
            start_time_us: Some(e.start_time_us),
            end_time_us: Some(e.end_time_us),
            time_is_utc: true,
        }
    }

    /// Points in all frames.
    pub fn total_points(&self) -> u64 {
        self.frames.iter().map(|f| u64::from(f.points)).sum()
    }
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[v.len() / 2])
}

/// Points in firing `f` of a packet, counted as the decoder emits them.
fn firing_points(p: &DataPacket<'_>, f: usize, dual: bool) -> u32 {
    let mut n = 0;
    if dual {
        let i = 2 * f;
        if !(p.block_valid(i) && p.block_valid(i + 1)) {
            return 0;
        }
        for j in 0..SLOTS {
            let a = p.channel(i, j);
            let b = p.channel(i + 1, j);
            n += u32::from(a.0 != 0) + u32::from(b.0 != 0 && a != b);
        }
    } else {
        if !p.block_valid(f) {
            return 0;
        }
        for j in 0..SLOTS {
            n += u32::from(p.channel(f, j).0 != 0);
        }
    }
    n
}

struct Prescan {
    source: DataSource,
    product: u8,
    mode_byte: u8,
    period_us: Option<f64>,
    /// Median azimuth advance between consecutive packets, 0.01°.
    packet_azimuth_cdeg: Option<f64>,
    cut_cdeg: u16,
    other_sources: bool,
}

fn prescan<R: Read + Seek>(
    reader: &mut PcapReader<R>,
    wanted: DataSource,
) -> Result<Prescan, IndexError> {
    let mut source: Option<DataSource> = None;
    let mut other_sources = false;
    let mut product = 0u8;
    let mut mode_byte = 0u8;
    let mut deltas = Vec::new();
    let mut last_ts: Option<u32> = None;
    let mut az_steps = Vec::new();
    let mut last_az: Option<f64> = None;
    let mut seen = [false; 360];
    let mut n = 0;
    let mut records = 0u64;
    // The first packet that is not well formed (garbage that starts like one, or a sensor
    // this does not know), for the error when no well-formed one comes.
    let mut odd: Option<(DataSource, u8, u8)> = None;
    while let Some(rec) = match reader.next_record() {
        Ok(r) => r,
        Err(PcapError::Truncated { .. } | PcapError::Unreadable { .. }) => None,
        Err(e) => return Err(e.into()),
    } {
        records += 1;
        let Some(udp) = udp_datagram(rec.link, rec.data) else {
            continue;
        };
        let Some(p) = DataPacket::parse(udp.payload) else {
            continue;
        };
        if !wanted.matches(&udp) {
            continue;
        }
        let this = DataSource {
            src_ip: Some(udp.src_ip),
            port: Some(udp.dst_port),
        };
        if !p.is_well_formed() {
            odd.get_or_insert((this, p.product_byte(), p.return_mode_byte()));
            continue;
        }
        match source {
            None => source = Some(this),
            Some(s) if s != this => {
                other_sources = true;
                continue;
            }
            _ => {}
        }
        product = p.product_byte();
        mode_byte = p.return_mode_byte();
        let ts = p.timestamp_us();
        if let Some(prev) = last_ts {
            let d = hour_delta_us(prev, ts);
            if d > 0.0 && d < 10_000.0 {
                deltas.push(d);
            }
        }
        last_ts = Some(ts);
        if p.block_valid(0) && p.azimuth_cdeg(0) < 36000 {
            let az = f64::from(p.azimuth_cdeg(0));
            if let Some(prev) = last_az {
                let d = (az - prev).rem_euclid(36000.0);
                if d > 0.0 && d < 2000.0 {
                    az_steps.push(d);
                }
            }
            last_az = Some(az);
        }
        for i in 0..BLOCKS {
            if p.block_valid(i) {
                let a = usize::from(p.azimuth_cdeg(i) / 100);
                if a < 360 {
                    seen[a] = true;
                }
            }
        }
        n += 1;
        if n >= PRESCAN_PACKETS {
            break;
        }
    }
    if source.is_none()
        && let Some((this, p, m)) = odd
    {
        (source, product, mode_byte) = (Some(this), p, m);
    }
    let Some(source) = source else {
        return Err(IndexError::NoData(format!("{records} records were read")));
    };
    let cut_cdeg = cut_azimuth_cdeg(&seen);
    Ok(Prescan {
        source: DataSource {
            src_ip: wanted.src_ip.or(source.src_ip),
            port: wanted.port.or(source.port),
        },
        product,
        mode_byte,
        period_us: median(&mut deltas),
        packet_azimuth_cdeg: median(&mut az_steps),
        cut_cdeg,
        other_sources,
    })
}

/// Where to cut frames, 0.01°: the middle of the largest run of azimuth degrees never seen
/// (circularly) when it is a cropped sector (20°–359°), else 0.
fn cut_azimuth_cdeg(seen: &[bool; 360]) -> u16 {
    let (mut best_len, mut best_start, mut run, mut run_start) = (0usize, 0usize, 0usize, 0usize);
    for k in 0..720 {
        if !seen[k % 360] {
            if run == 0 {
                run_start = k;
            }
            run += 1;
            if run > best_len && run <= 360 {
                best_len = run;
                best_start = run_start;
            }
        } else {
            run = 0;
        }
    }
    if (20..360).contains(&best_len) {
        (((best_start + best_len / 2) % 360) * 100) as u16
    } else {
        0
    }
}

/// Time from device clock reading `a` to `b` (µs past the hour), across the top of the hour.
fn hour_delta_us(a: u32, b: u32) -> f64 {
    (i64::from(b) - i64::from(a)).rem_euclid(HOUR_US) as f64
}

/// Absolute µs of a device time `device_us` (µs past some hour), taking the hour from a
/// reference clock `reference_us` near it; handles the wrap at the top of the hour.
pub fn absolute_time_us(device_us: f64, reference_us: i64) -> i64 {
    let hour_start = reference_us.div_euclid(HOUR_US) * HOUR_US;
    let mut t = hour_start + device_us.round() as i64;
    if t - reference_us > HOUR_US / 2 {
        t -= HOUR_US;
    } else if reference_us - t > HOUR_US / 2 {
        t += HOUR_US;
    }
    t
}

/// A frame ends where the azimuth, counted from the cut, falls back by more than this
/// (0.01°): a wrap, not jitter between blocks.
pub(crate) const WRAP_SLACK_CDEG: f64 = 1000.0;

/// Block `i`'s azimuth counted from the cut, 0.01°; None for an invalid block.
pub(crate) fn relative_azimuth_cdeg(p: &DataPacket<'_>, i: usize, cut_cdeg: f64) -> Option<f64> {
    (p.block_valid(i) && p.azimuth_cdeg(i) < 36000)
        .then(|| (f64::from(p.azimuth_cdeg(i)) - cut_cdeg).rem_euclid(36000.0))
}

/// Indexes a Velodyne capture in one pass. `progress` is called every few MB; returning
/// `ControlFlow::Break` cancels.
pub fn build_index<R: Read + Seek>(
    reader: &mut PcapReader<R>,
    options: &IndexOptions,
    progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<FrameIndex, IndexError> {
    let start = reader.position();
    let pre = prescan(reader, options.source)?;
    reader.seek_to(start)?;
    // The pass below reads the same damage again and says it once.
    drop(reader.take_warnings());
    let (mode, model) = identify(&pre, options)?;
    let mut warnings = prescan_warnings(&pre, model);
    let total = reader.file_len();
    let mut pass = Pass::new(&pre, model, mode);
    pass.run(reader, &mut warnings, progress)?;
    let Pass {
        mut frames,
        gps,
        data_packets,
        position_packets,
        other_packets,
        lost,
        ..
    } = pass;
    if frames.is_empty() {
        return Err(IndexError::NoData(format!(
            "{other_packets} other packets were read"
        )));
    }
    let time_reference = stamp_times(&mut frames, &gps);
    let _ = progress(Progress {
        bytes_done: total,
        bytes_total: total,
        frames: frames.len(),
    });

    Ok(FrameIndex {
        model,
        return_mode: mode,
        product_byte: pre.product,
        packet_period_us: pre.period_us.unwrap_or(model.packet_period_us(mode)),
        cut_azimuth_cdeg: pre.cut_cdeg,
        source: pre.source,
        frames,
        gps,
        time_reference,
        data_packets,
        position_packets,
        other_packets,
        lost_packets: lost,
        warnings,
    })
}

/// The return mode from the packets, and the model: given, or told from the product byte
/// and the packet period.
fn identify(
    pre: &Prescan,
    options: &IndexOptions,
) -> Result<(ReturnMode, SensorModel), IndexError> {
    let mode =
        ReturnMode::from_byte(pre.mode_byte).ok_or(IndexError::UnknownReturnMode(pre.mode_byte))?;
    let model = match options.model {
        Some(m) => m,
        None => SensorModel::detect(pre.product, pre.period_us, mode).ok_or_else(|| {
            IndexError::UnknownModel {
                product: pre.product,
                period: pre
                    .period_us
                    .map_or("unknown".into(), |p| format!("{p:.0}")),
            }
        })?,
    };
    Ok((mode, model))
}

/// What the prescan noticed that the user should know: other sensors, odd firmware.
fn prescan_warnings(pre: &Prescan, model: SensorModel) -> Vec<String> {
    let mut warnings = Vec::new();
    if pre.other_sources {
        warnings.push(format!(
            "the capture holds data from more than one sensor; using {} port {}",
            pre.source.src_ip.map_or("any".into(), |ip| format!(
                "{}.{}.{}.{}",
                ip[0], ip[1], ip[2], ip[3]
            )),
            pre.source.port.unwrap_or(0)
        ));
    }
    if pre.product == 0x21 && model == SensorModel::Vlp16 {
        warnings.push("product byte 0x21 (HDL-32E) but a VLP-16's packet period: decoded as VLP-16 (old firmware)".into());
    }
    warnings
}

/// The pass over the capture: what it has found so far, and what it remembers of the
/// previous packet to tell wraps, gaps and losses.
struct Pass {
    model: SensorModel,
    dual: bool,
    /// Firings per packet: blocks, or block pairs in dual mode.
    firings: usize,
    /// Time between firings, µs.
    period: f64,
    /// The cut azimuth, 0.01°.
    cut: f64,
    cut_cdeg: u16,
    packet_azimuth_cdeg: Option<f64>,
    source: DataSource,

    frames: Vec<FrameEntry>,
    gps: Vec<GpsFix>,
    data_packets: u64,
    position_packets: u64,
    other_packets: u64,
    lost: u64,
    prev_rel: Option<f64>,
    prev_ts: Option<u32>,
    prev_az: Option<f64>,
    current: Option<FrameEntry>,
}

impl Pass {
    fn new(pre: &Prescan, model: SensorModel, mode: ReturnMode) -> Self {
        let dual = mode == ReturnMode::Dual;
        Self {
            model,
            dual,
            firings: if dual { BLOCKS / 2 } else { BLOCKS },
            period: model.block_period_us(),
            cut: f64::from(pre.cut_cdeg),
            cut_cdeg: pre.cut_cdeg,
            packet_azimuth_cdeg: pre.packet_azimuth_cdeg,
            source: pre.source,
            frames: Vec::new(),
            gps: Vec::new(),
            data_packets: 0,
            position_packets: 0,
            other_packets: 0,
            lost: 0,
            prev_rel: None,
            prev_ts: None,
            prev_az: None,
            current: None,
        }
    }

    /// Reads every record to the end (or to damage nothing readable follows), reporting
    /// progress; what it read past goes into `warnings`.
    fn run<R: Read + Seek>(
        &mut self,
        reader: &mut PcapReader<R>,
        warnings: &mut Vec<String>,
        progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
    ) -> Result<(), IndexError> {
        let mut scan = RecordScan::new(reader);
        while let Some(rec) = scan.next(self.frames.len(), progress)? {
            let offset = rec.offset;
            let host_us = rec.timestamp_ns.div_euclid(1000);
            let Some(udp) = udp_datagram(rec.link, rec.data) else {
                self.other_packets += 1;
                continue;
            };
            if let Some(pos) = PositionPacket::parse(udp.payload) {
                self.position_packet(&pos, host_us);
                continue;
            }
            let Some(p) = DataPacket::parse(udp.payload)
                .filter(|p| p.is_well_formed() && self.source.matches(&udp))
            else {
                self.other_packets += 1;
                continue;
            };
            self.data_packet(&p, offset, host_us);
        }
        scan.finish(warnings);
        if let Some(done) = self.current.take() {
            self.frames.push(done);
        }
        Ok(())
    }

    /// Keeps the packet's GPS sentence (up to [`MAX_FIXES`]).
    fn position_packet(&mut self, pos: &PositionPacket<'_>, host_us: i64) {
        self.position_packets += 1;
        if let Some(sentence) = pos.nmea().and_then(|s| parse_nmea(s).ok())
            && self.gps.len() < MAX_FIXES
        {
            self.gps.push(GpsFix {
                device_us: pos.timestamp_us(),
                host_us,
                pps: pos.pps(),
                sentence,
            });
        }
    }

    /// A data packet at record byte `offset`: its firings into frames, its losses counted.
    fn data_packet(&mut self, p: &DataPacket<'_>, offset: u64, host_us: i64) {
        self.data_packets += 1;
        let ts = p.timestamp_us();
        let mut gap = false;
        if let Some(prev) = self.prev_ts {
            let d = hour_delta_us(prev, ts);
            gap = d > MAX_GAP_US && d < 3.6e9 - MAX_GAP_US;
        }
        self.prev_ts = Some(ts);
        let missing = self.missing_before(p);
        let mut wrapped_here = false;
        for f in 0..self.firings {
            wrapped_here |= self.firing(p, f, gap, offset, host_us);
        }
        // In a capture cropped to a sector the unseen sector is a time gap at every frame
        // boundary, not a loss.
        if !(self.cut_cdeg != 0 && wrapped_here) {
            self.lost += missing;
        }
    }

    /// Lost packets from the azimuth the sensor turned between the previous packet's last
    /// firing and this packet's first (one firing's step when nothing is lost).
    fn missing_before(&mut self, p: &DataPacket<'_>) -> u64 {
        let mut missing = 0;
        if p.block_valid(0) && p.azimuth_cdeg(0) < 36000 {
            let az = f64::from(p.azimuth_cdeg(0));
            if let (Some(prev), Some(step)) = (self.prev_az, self.packet_azimuth_cdeg) {
                let firing_step = step / self.firings as f64;
                let d = (az - prev).rem_euclid(36000.0);
                missing = ((d / firing_step - 1.0) / self.firings as f64)
                    .round()
                    .max(0.0) as u64;
            }
        }
        if let Some(last) = (0..BLOCKS)
            .rev()
            .find(|&i| p.block_valid(i) && p.azimuth_cdeg(i) < 36000)
        {
            self.prev_az = Some(f64::from(p.azimuth_cdeg(last)));
        }
        missing
    }

    /// Firing `f` of a packet: starts a new frame at a wrap, a gap or the first firing, and
    /// counts into the current one. Whether the azimuth wrapped here.
    fn firing(
        &mut self,
        p: &DataPacket<'_>,
        f: usize,
        gap: bool,
        offset: u64,
        host_us: i64,
    ) -> bool {
        let i = if self.dual { 2 * f } else { f };
        let Some(rel) = relative_azimuth_cdeg(p, i, self.cut) else {
            return false;
        };
        let wrapped = self.prev_rel.is_some_and(|pr| rel + WRAP_SLACK_CDEG < pr);
        self.prev_rel = Some(rel);
        let firing_us = f64::from(p.timestamp_us()) + f as f64 * self.period;
        if self.current.is_none() || wrapped || (gap && f == 0) {
            if let Some(done) = self.current.take() {
                self.frames.push(done);
            }
            self.current = Some(FrameEntry {
                start_offset: offset,
                start_firing: f as u8,
                packets: 0,
                points: 0,
                start_device_us: firing_us.round() as u32 % 3_600_000_000,
                end_device_us: 0,
                start_host_us: host_us,
                start_time_us: 0,
                end_time_us: 0,
            });
        }
        if let Some(c) = self.current.as_mut() {
            if f == 0 || c.packets == 0 {
                c.packets += 1;
            }
            c.points += firing_points(p, f, self.dual);
            let last_slot = self.model.slot_offset_us(SLOTS - 1);
            c.end_device_us = (firing_us + last_slot).round() as u32 % 3_600_000_000;
        }
        wrapped
    }
}

/// Absolute start and end times of each frame. The hour: from a valid GPRMC if there is one
/// (the host clock may be off), else from the host clock of each frame's first packet.
/// Returns which it was, "gprmc" or "pcap".
fn stamp_times(frames: &mut [FrameEntry], gps: &[GpsFix]) -> &'static str {
    let correction_us = gps.iter().find_map(|g| match &g.sentence {
        NmeaSentence::Rmc(r) if r.valid => r
            .time_utc_us
            .map(|t| absolute_time_us(f64::from(g.device_us), t) - g.host_us),
        _ => None,
    });
    for f in frames.iter_mut() {
        let reference = f.start_host_us + correction_us.unwrap_or(0);
        f.start_time_us = absolute_time_us(f64::from(f.start_device_us), reference);
        let mut span = i64::from(f.end_device_us) - i64::from(f.start_device_us);
        if span < 0 {
            span += HOUR_US;
        }
        f.end_time_us = f.start_time_us + span;
    }
    if correction_us.is_some() {
        "gprmc"
    } else {
        "pcap"
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hour_wrap_is_handled() {
        let hour = 1_700_000_000_000_000 / HOUR_US * HOUR_US;
        // Device says 59:59.9, host already 00:00.1 of the next hour.
        assert_eq!(
            absolute_time_us(3_599_900_000.0, hour + HOUR_US + 100_000),
            hour + 3_599_900_000
        );
        // Device says 00:00.1, host still at 59:59.9.
        assert_eq!(
            absolute_time_us(100_000.0, hour + 3_599_900_000),
            hour + HOUR_US + 100_000
        );
    }
}
