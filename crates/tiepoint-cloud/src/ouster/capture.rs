//! An Ouster capture: one pass records where every frame (one `frame_id`) starts, its
//! times and point count; any frame then decodes on its own through the sensor's XYZ
//! look-up table.

use std::collections::BTreeMap;
use std::io::{Read, Seek};
use std::ops::ControlFlow;

use serde::Serialize;

use super::metadata::OusterMetadata;
use super::packet::{LidarPacket, Profile};
use crate::cloud::{FrameMeta, PointCloud, ReturnType};
use crate::indexing::{IndexError, Progress, RecordScan};
use crate::pcap::{PcapError, PcapReader, udp_datagram};
use crate::velodyne::{DataSource, DecodeOptions};

/// Packets after which a frame is cut even if its frame id stays (a stuck id, a damaged
/// capture): four rotations' worth, so that memory stays bounded by a frame.
fn max_frame_packets(m: &OusterMetadata) -> u32 {
    (4 * m.columns_per_frame.div_ceil(m.columns_per_packet)).max(64) as u32
}

/// Sensor timestamps later than this (2001-09-09 in ns since the Unix epoch) are a
/// synchronised clock (PTP or GPS); earlier ones count from the sensor's power-up.
const EPOCH_CLOCK_NS: u64 = 1_000_000_000_000_000_000;
/// IMU packets of every firmware are 48 bytes.
const IMU_PACKET_BYTES: usize = 48;

/// Where one frame lies in the capture.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct OusterFrameEntry {
    /// The sensor's frame id (wraps at 65536).
    pub frame_id: u16,
    /// Byte offset of the record holding the frame's first packet.
    pub start_offset: u64,
    /// Lidar packets of the frame.
    pub packets: u32,
    /// Valid columns received.
    pub columns: u32,
    /// Returns with a non-zero range: the decoded point count (before a minimum range).
    pub points: u32,
    /// Sensor timestamp of the first and last valid column, ns.
    pub start_sensor_ns: u64,
    /// Sensor timestamp of the last valid column, ns.
    pub end_sensor_ns: u64,
    /// Absolute time of the first valid column, µs since the Unix epoch.
    pub start_time_us: i64,
    /// Absolute time of the last valid column, µs since the Unix epoch.
    pub end_time_us: i64,
    /// The recording host's time of the packet holding the first valid column, µs since
    /// the Unix epoch.
    pub start_host_us: i64,
}

/// How sensor timestamps become absolute times.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct Clock {
    /// "sensor": the timestamps are Unix time already (PTP or GPS-synchronised sensor);
    /// "pcap": they count from power-up, and the capture's host clock gives the epoch.
    pub reference: &'static str,
    /// The first lidar packet's host time, µs since the Unix epoch.
    pub host_us: i64,
    /// The first lidar packet's first column's timestamp, ns.
    pub sensor_ns: u64,
}

impl Clock {
    /// µs since the Unix epoch of a sensor timestamp.
    pub fn absolute_us(&self, ns: u64) -> i64 {
        if self.reference == "sensor" {
            (ns / 1000) as i64
        } else {
            self.host_us + ((ns as i128 - self.sensor_ns as i128) / 1000) as i64
        }
    }
}

/// Everything one pass over an Ouster capture learns.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OusterIndex {
    /// The sensor's metadata the packets were read with.
    pub metadata: OusterMetadata,
    /// Whose packets were indexed.
    pub source: DataSource,
    /// The frames in capture order.
    pub frames: Vec<OusterFrameEntry>,
    /// How timestamps become absolute times.
    pub clock: Clock,
    /// Lidar packets indexed.
    pub lidar_packets: u64,
    /// IMU packets (skipped).
    pub imu_packets: u64,
    /// Packets of other sizes or sources, or not UDP.
    pub other_packets: u64,
    /// Columns missing inside the frames (lost packets or a column window).
    pub missing_columns: u64,
    /// What was read past.
    pub warnings: Vec<String>,
}

impl OusterIndex {
    /// Every frame's times, for synchronisation.
    pub fn frame_clocks(&self) -> Vec<crate::sync::FrameClock> {
        self.frames
            .iter()
            .map(|f| {
                crate::sync::FrameClock::stamped(f.start_time_us, f.end_time_us, f.start_host_us)
            })
            .collect()
    }

    /// Frame `k`'s metadata for its decoded cloud (panics if `k` is out of range).
    pub fn frame_meta(&self, k: usize) -> FrameMeta {
        let e = &self.frames[k];
        FrameMeta {
            index: k,
            sensor_model: None,
            sensor_name: Some(self.metadata.model_name().to_string()),
            return_mode: None,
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

fn parse<'a>(m: &OusterMetadata, payload: &'a [u8]) -> Option<LidarPacket<'a>> {
    LidarPacket::parse(
        payload,
        m.profile,
        m.pixels_per_column,
        m.columns_per_packet,
    )
}

/// Indexes an Ouster capture whose sensor `metadata` describes. `source` picks the
/// sensor's packets (default: the metadata's lidar port, else any port with packets of
/// the right size). `progress` is called every few MB; `Break` cancels.
pub fn build_ouster_index<R: Read + Seek>(
    reader: &mut PcapReader<R>,
    metadata: OusterMetadata,
    source: DataSource,
    progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<OusterIndex, IndexError> {
    let expected = metadata.lidar_packet_bytes();
    let wanted = DataSource {
        src_ip: source.src_ip,
        port: source.port.or(metadata.udp_port_lidar),
    };
    let width = metadata.columns_per_frame;
    let max_packets = max_frame_packets(&metadata);
    let layouts = [
        metadata.profile.return_layout(0),
        metadata.profile.return_layout(1),
    ];
    let mut frames: Vec<OusterFrameEntry> = Vec::new();
    let mut current: Option<(OusterFrameEntry, Vec<bool>)> = None;
    let mut clock: Option<Clock> = None;
    let (mut lidar, mut imu, mut other, mut missing) = (0u64, 0u64, 0u64, 0u64);
    let mut warnings = Vec::new();
    // Payload sizes that were not lidar packets, for the error when none are.
    let mut sizes: BTreeMap<(usize, u16), u64> = BTreeMap::new();
    let mut bad_columns = 0u64;
    let mut init_ids: Option<u32> = None;
    let mut used_source: Option<DataSource> = None;
    let mut other_sources = false;
    let finish = |frames: &mut Vec<OusterFrameEntry>,
                  missing: &mut u64,
                  done: Option<(OusterFrameEntry, Vec<bool>)>| {
        if let Some((e, seen)) = done
            && e.columns > 0
        {
            *missing += seen.iter().filter(|s| !**s).count() as u64;
            frames.push(e);
        }
    };
    let mut scan = RecordScan::new(reader);
    while let Some(rec) = scan.next(frames.len(), progress)? {
        let offset = rec.offset;
        let host_us = rec.timestamp_ns.div_euclid(1000);
        let Some(udp) = udp_datagram(rec.link, rec.data) else {
            other += 1;
            continue;
        };
        if udp.payload.len() == IMU_PACKET_BYTES {
            imu += 1;
            continue;
        }
        let packet = parse(&metadata, udp.payload).filter(|_| wanted.matches(&udp));
        let Some(p) = packet else {
            other += 1;
            if sizes.len() < 64 || sizes.contains_key(&(udp.payload.len(), udp.dst_port)) {
                *sizes.entry((udp.payload.len(), udp.dst_port)).or_default() += 1;
            }
            continue;
        };
        let this = DataSource {
            src_ip: Some(udp.src_ip),
            port: Some(udp.dst_port),
        };
        match used_source {
            None => used_source = Some(this),
            Some(s) if s != this => {
                other_sources = true;
                other += 1;
                continue;
            }
            _ => {}
        }
        lidar += 1;
        if let (Some(id), None) = (p.initialization_id(), init_ids) {
            init_ids = Some(id);
        }
        let fid = p.frame_id();
        if current
            .as_ref()
            .is_some_and(|(e, _)| e.frame_id != fid || e.packets >= max_packets)
        {
            finish(&mut frames, &mut missing, current.take());
        }
        let (entry, seen) = current.get_or_insert_with(|| {
            (
                OusterFrameEntry {
                    frame_id: fid,
                    start_offset: offset,
                    packets: 0,
                    columns: 0,
                    points: 0,
                    start_sensor_ns: u64::MAX,
                    end_sensor_ns: 0,
                    start_time_us: 0,
                    end_time_us: 0,
                    start_host_us: host_us,
                },
                vec![false; width],
            )
        });
        entry.packets += 1;
        for c in 0..p.columns() {
            if !p.column_valid(c) {
                continue;
            }
            let mid = usize::from(p.measurement_id(c));
            if mid >= width {
                bad_columns += 1;
                continue;
            }
            let ts = p.timestamp_ns(c);
            let clock = clock.get_or_insert(Clock {
                reference: if ts >= EPOCH_CLOCK_NS {
                    "sensor"
                } else {
                    "pcap"
                },
                host_us,
                sensor_ns: ts,
            });
            if !seen[mid] {
                seen[mid] = true;
                entry.columns += 1;
            }
            if ts < entry.start_sensor_ns {
                entry.start_sensor_ns = ts;
                entry.start_host_us = host_us;
            }
            entry.end_sensor_ns = entry.end_sensor_ns.max(ts);
            entry.start_time_us = clock.absolute_us(entry.start_sensor_ns);
            entry.end_time_us = clock.absolute_us(entry.end_sensor_ns);
            let data = p.channels(c);
            for lay in &layouts[..metadata.profile.returns()] {
                let at = lay.range_at;
                entry.points += data
                    .chunks_exact(lay.stride)
                    .map(|b| {
                        let word = u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
                        u32::from(word & lay.range_mask != 0)
                    })
                    .sum::<u32>();
            }
        }
    }
    scan.finish(&mut warnings);
    finish(&mut frames, &mut missing, current.take());
    if frames.is_empty() {
        let seen: Vec<String> = sizes
            .iter()
            .rev()
            .take(6)
            .map(|((len, port), n)| format!("{n} of {len} bytes to port {port}"))
            .collect();
        let port = wanted
            .port
            .map_or(String::new(), |p| format!(" on port {p}"));
        return Err(IndexError::Sensor(format!(
            "the capture holds no lidar packets that fit its Ouster metadata ({} {} packets of {expected} bytes for {} beams × {} columns{port}); it holds {}: is the metadata this sensor's, from the time of the capture?",
            metadata.model_name(),
            metadata.profile.name(),
            metadata.pixels_per_column,
            metadata.columns_per_packet,
            if seen.is_empty() {
                "no other UDP packets".to_string()
            } else {
                seen.join(", ")
            }
        )));
    }
    if bad_columns > 0 {
        warnings.push(format!("{bad_columns} columns had a measurement id past the {width} columns per frame the metadata gives; they were left out (is the metadata's lidar mode the capture's?)"));
    }
    if let (Some(found), Some(meta)) = (init_ids, metadata.initialization_id)
        && found != meta
    {
        warnings.push(format!("the packets' initialisation id {found} is not the metadata's {meta}: the metadata was saved at another start of the sensor; if its beam angles were changed since, the points are off"));
    }
    if other_sources {
        warnings.push("lidar packets from more than one sensor: only the first one's were indexed (give --port or --sensor-ip for another)".into());
    }
    Ok(OusterIndex {
        metadata,
        source: used_source.unwrap_or(wanted),
        frames,
        clock: clock.unwrap_or(Clock {
            reference: "pcap",
            host_us: 0,
            sensor_ns: 0,
        }),
        lidar_packets: lidar,
        imu_packets: imu,
        other_packets: other,
        missing_columns: missing,
        warnings,
    })
}

/// Per pixel, the direction (m per mm of range) and the offset (m) of its return: the
/// sensor-frame XYZ of a range `r` is `direction · r + offset`, as ouster-sdk's `XYZLut`
/// with its default of no extrinsics (the lidar-to-sensor transform applied).
#[derive(Clone, Debug)]
pub struct XyzLut {
    pixels: usize,
    /// `[column * pixels + pixel]`.
    direction: Vec<[f32; 3]>,
    offset: Vec<[f32; 3]>,
}

impl XyzLut {
    /// The table of a sensor.
    pub fn new(m: &OusterMetadata) -> Self {
        let (w, h) = (m.columns_per_frame, m.pixels_per_column);
        let n = m.beam_to_lidar[3];
        let beam_z = m.beam_to_lidar[11];
        let t = &m.lidar_to_sensor;
        let mut direction = Vec::with_capacity(w * h);
        let mut offset = Vec::with_capacity(w * h);
        for v in 0..w {
            let encoder = 2.0 * std::f64::consts::PI * (1.0 - v as f64 / w as f64);
            for u in 0..h {
                let azimuth = -m.beam_azimuth_deg[u].to_radians();
                let altitude = m.beam_altitude_deg[u].to_radians();
                let d = [
                    (encoder + azimuth).cos() * altitude.cos(),
                    (encoder + azimuth).sin() * altitude.cos(),
                    altitude.sin(),
                ];
                let o = [
                    encoder.cos() * n - d[0] * n,
                    encoder.sin() * n - d[1] * n,
                    -d[2] * n + beam_z,
                ];
                let rot = |a: [f64; 3]| -> [f64; 3] {
                    std::array::from_fn(|i| {
                        t[4 * i] * a[0] + t[4 * i + 1] * a[1] + t[4 * i + 2] * a[2]
                    })
                };
                let dr = rot(d);
                let or = rot(o);
                direction.push(std::array::from_fn(|i| (dr[i] * 1e-3) as f32));
                offset.push(std::array::from_fn(|i| {
                    ((or[i] + t[4 * i + 3]) * 1e-3) as f32
                }));
            }
        }
        Self {
            pixels: h,
            direction,
            offset,
        }
    }

    /// Column `v`'s directions and offsets, pixel by pixel.
    #[inline]
    pub fn column(&self, v: usize) -> (&[[f32; 3]], &[[f32; 3]]) {
        let r = v * self.pixels..(v + 1) * self.pixels;
        (&self.direction[r.clone()], &self.offset[r])
    }

    /// The sensor-frame position (m) of a return of `range_mm` at a pixel.
    #[inline]
    pub fn point(&self, column: usize, pixel: usize, range_mm: u32) -> [f32; 3] {
        let i = column * self.pixels + pixel;
        let (d, o) = (self.direction[i], self.offset[i]);
        let r = range_mm as f32;
        [d[0] * r + o[0], d[1] * r + o[1], d[2] * r + o[2]]
    }
}

/// The raw fields of one frame as ouster-sdk's `LidarScan` holds them: row-major
/// (pixel rows × columns, not destaggered), for comparing with its digests.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RawFrame {
    /// Columns per frame.
    pub width: usize,
    /// Pixels per column.
    pub height: usize,
    /// Per column: timestamp, ns.
    pub timestamp: Vec<u64>,
    /// Per column: status.
    pub status: Vec<u32>,
    /// Per column: measurement id.
    pub measurement_id: Vec<u16>,
    /// Range, mm, of the first (or only) return.
    pub range: Vec<u32>,
    /// Range of the second return (dual profile).
    pub range2: Vec<u32>,
    /// Reflectivity of the first return.
    pub reflectivity: Vec<u8>,
    /// Reflectivity of the second return.
    pub reflectivity2: Vec<u8>,
    /// Signal photons of the first return.
    pub signal: Vec<u16>,
    /// Signal of the second return.
    pub signal2: Vec<u16>,
    /// Near-infrared.
    pub near_ir: Vec<u16>,
}

/// Calls `visit` for every packet of frame `k` (those with its frame id, from its first
/// record to the next frame's).
fn frame_packets<R: Read + Seek>(
    reader: &mut PcapReader<R>,
    index: &OusterIndex,
    k: usize,
    visit: &mut dyn FnMut(&LidarPacket<'_>),
) -> Result<(), IndexError> {
    let entry = index.frames.get(k).ok_or(IndexError::NoSuchFrame {
        frame: k,
        frames: index.frames.len(),
    })?;
    let end = index.frames.get(k + 1).map(|n| n.start_offset);
    reader.seek_to(entry.start_offset)?;
    let mut left = entry.packets;
    while left > 0 {
        let rec = match reader.next_record() {
            Ok(Some(rec)) => rec,
            Ok(None) | Err(PcapError::Truncated { .. } | PcapError::Unreadable { .. }) => break,
            Err(e) => return Err(e.into()),
        };
        if end.is_some_and(|o| rec.offset >= o) {
            break;
        }
        let Some(udp) = udp_datagram(rec.link, rec.data) else {
            continue;
        };
        if !index.source.matches(&udp) {
            continue;
        }
        let Some(p) = parse(&index.metadata, udp.payload) else {
            continue;
        };
        if p.frame_id() != entry.frame_id {
            continue;
        }
        left -= 1;
        visit(&p);
    }
    Ok(())
}

/// Returns of lidar packets, as they are pushed, into one frame's cloud.
struct FrameBuilder {
    min_mm: u32,
    dual: bool,
    profile: Profile,
    /// Point times are after this sensor time, ns.
    start_ns: Option<u64>,
    cloud: PointCloud,
}

impl FrameBuilder {
    fn new(m: &OusterMetadata, options: &DecodeOptions, capacity: usize) -> Self {
        Self {
            min_mm: (options.min_range_m.max(0.0) * 1000.0).ceil() as u32,
            dual: m.profile == Profile::DualReturn,
            profile: m.profile,
            start_ns: None,
            cloud: PointCloud::with_sensor_attributes(capacity),
        }
    }

    /// The valid columns of a packet.
    fn push(&mut self, p: &LidarPacket<'_>, lut: &XyzLut, w: usize) {
        let h = p.pixels();
        let returns = if self.dual { 2 } else { 1 };
        let layouts = [self.profile.return_layout(0), self.profile.return_layout(1)];
        let c = &mut self.cloud;
        let (Some(intensity), Some(ring), Some(azimuth), Some(time), Some(kind)) = (
            c.intensity.as_mut(),
            c.ring.as_mut(),
            c.azimuth_deg.as_mut(),
            c.time_offset_us.as_mut(),
            c.return_type.as_mut(),
        ) else {
            return;
        };
        for col in 0..p.columns() {
            if !p.column_valid(col) {
                continue;
            }
            let v = usize::from(p.measurement_id(col));
            if v >= w {
                continue;
            }
            let ts = p.timestamp_ns(col);
            let start = *self.start_ns.get_or_insert(ts);
            let t_us = ts.saturating_sub(start) as f32 / 1000.0;
            let az = (360.0 * (1.0 - v as f64 / w as f64)).rem_euclid(360.0) as f32;
            let data = p.channels(col);
            let (dir, off) = lut.column(v);
            for (r, lay) in layouts.iter().enumerate().take(returns) {
                let kind_r = match (self.dual, r) {
                    (false, _) => ReturnType::Single,
                    (true, 0) => ReturnType::Strongest,
                    (true, _) => ReturnType::SecondStrongest,
                };
                for (u, ((block, d), o)) in
                    data.chunks_exact(lay.stride).zip(dir).zip(off).enumerate()
                {
                    let at = lay.range_at;
                    let word = u32::from_le_bytes([
                        block[at],
                        block[at + 1],
                        block[at + 2],
                        block[at + 3],
                    ]);
                    let range = (word & lay.range_mask) << lay.range_shift;
                    if range == 0 || range < self.min_mm {
                        continue;
                    }
                    let rf = range as f32;
                    c.positions
                        .push([d[0] * rf + o[0], d[1] * rf + o[1], d[2] * rf + o[2]]);
                    intensity.push(f32::from(block[lay.reflectivity_at]));
                    ring.push((h - 1 - u) as u16);
                    azimuth.push(az);
                    time.push(t_us);
                    kind.push(kind_r);
                }
            }
        }
    }

    fn finish(&mut self, meta: FrameMeta) -> PointCloud {
        let mut cloud = std::mem::take(&mut self.cloud);
        cloud.meta = meta;
        self.start_ns = None;
        self.cloud = PointCloud::with_sensor_attributes(0);
        cloud
    }
}

/// Decodes frame `k`: every non-zero return (closer than `options.min_range_m` left out)
/// as a point in the sensor frame, with reflectivity as intensity, the ring (0 = the
/// lowest beam, so row `h − 1`), the column's encoder azimuth, its time and, in the dual
/// profile, which return it is.
pub fn decode_ouster_frame<R: Read + Seek>(
    reader: &mut PcapReader<R>,
    index: &OusterIndex,
    lut: &XyzLut,
    k: usize,
    options: &DecodeOptions,
) -> Result<PointCloud, IndexError> {
    let m = &index.metadata;
    let entry = *index.frames.get(k).ok_or(IndexError::NoSuchFrame {
        frame: k,
        frames: index.frames.len(),
    })?;
    let mut frame = FrameBuilder::new(m, options, entry.points as usize);
    frame.start_ns = Some(entry.start_sensor_ns);
    let w = m.columns_per_frame;
    frame_packets(reader, index, k, &mut |p| frame.push(p, lut, w))?;
    Ok(frame.finish(index.frame_meta(k)))
}

/// Ouster lidar packets in, whole frames (one `frame_id` each) out: a frame received live
/// equals the frame decoded from a recording of the same packets.
pub struct OusterSplitter {
    metadata: OusterMetadata,
    lut: XyzLut,
    frame: FrameBuilder,
    frame_id: Option<u16>,
    /// Packets of the frame being built.
    frame_packets: u32,
    clock: Option<Clock>,
    frames: usize,
}

impl OusterSplitter {
    /// A splitter for the sensor that `metadata` describes.
    pub fn new(metadata: OusterMetadata, options: DecodeOptions) -> Self {
        Self {
            lut: XyzLut::new(&metadata),
            frame: FrameBuilder::new(&metadata, &options, 0),
            metadata,
            frame_id: None,
            frame_packets: 0,
            clock: None,
            frames: 0,
        }
    }

    /// The sensor's model name.
    pub fn model_name(&self) -> &str {
        self.metadata.model_name()
    }

    /// Whether a payload is one of this sensor's lidar packets.
    pub fn accepts(&self, payload: &[u8]) -> bool {
        parse(&self.metadata, payload).is_some()
    }

    fn meta(&self) -> FrameMeta {
        let start = self.frame.start_ns.unwrap_or(0);
        let end = self
            .frame
            .cloud
            .time_offset_us
            .as_ref()
            .and_then(|t| t.iter().copied().reduce(f32::max))
            .unwrap_or(0.0);
        let clock = self.clock.unwrap_or(Clock {
            reference: "pcap",
            host_us: 0,
            sensor_ns: 0,
        });
        FrameMeta {
            index: self.frames,
            sensor_name: Some(self.metadata.model_name().to_string()),
            start_time_us: Some(clock.absolute_us(start)),
            end_time_us: Some(clock.absolute_us(start) + end as i64),
            time_is_utc: true,
            ..Default::default()
        }
    }

    /// Decodes one packet (`host_ns`: its arrival); returns the frame it completed, if
    /// any. Packets that are not this sensor's lidar packets are `None`.
    pub fn push(&mut self, payload: &[u8], host_ns: i64) -> Option<Vec<PointCloud>> {
        let p = parse(&self.metadata, payload)?;
        let fid = p.frame_id();
        let mut done = Vec::new();
        if self
            .frame_id
            .is_some_and(|f| f != fid || self.frame_packets >= max_frame_packets(&self.metadata))
        {
            if self.frame.start_ns.is_some() {
                let meta = self.meta();
                self.frames += 1;
                done.push(self.frame.finish(meta));
            }
            self.frame_packets = 0;
        }
        self.frame_packets += 1;
        self.frame_id = Some(fid);
        if self.clock.is_none() && p.column_valid(0) {
            let ts = p.timestamp_ns(0);
            self.clock = Some(Clock {
                reference: if ts >= EPOCH_CLOCK_NS {
                    "sensor"
                } else {
                    "pcap"
                },
                host_us: host_ns.div_euclid(1000),
                sensor_ns: ts,
            });
        }
        self.frame
            .push(&p, &self.lut, self.metadata.columns_per_frame);
        Some(done)
    }
}

/// Frame `k`'s raw fields, as ouster-sdk's `LidarScan` of the same packets holds them.
pub fn raw_ouster_frame<R: Read + Seek>(
    reader: &mut PcapReader<R>,
    index: &OusterIndex,
    k: usize,
) -> Result<RawFrame, IndexError> {
    let m = &index.metadata;
    let (w, h) = (m.columns_per_frame, m.pixels_per_column);
    let mut f = RawFrame {
        width: w,
        height: h,
        timestamp: vec![0; w],
        status: vec![0; w],
        measurement_id: vec![0; w],
        range: vec![0; w * h],
        range2: vec![0; w * h],
        reflectivity: vec![0; w * h],
        reflectivity2: vec![0; w * h],
        signal: vec![0; w * h],
        signal2: vec![0; w * h],
        near_ir: vec![0; w * h],
    };
    let dual = m.profile == Profile::DualReturn;
    frame_packets(reader, index, k, &mut |p| {
        for c in 0..p.columns() {
            let v = usize::from(p.measurement_id(c));
            if v >= w {
                continue;
            }
            f.timestamp[v] = p.timestamp_ns(c);
            f.status[v] = p.status(c);
            f.measurement_id[v] = v as u16;
            if !p.column_valid(c) {
                continue;
            }
            for u in 0..h {
                let i = u * w + v;
                let a = p.pixel(c, u, 0);
                f.range[i] = a.range_mm;
                f.reflectivity[i] = a.reflectivity;
                f.signal[i] = a.signal;
                f.near_ir[i] = p.near_ir(c, u);
                if dual {
                    let b = p.pixel(c, u, 1);
                    f.range2[i] = b.range_mm;
                    f.reflectivity2[i] = b.reflectivity;
                    f.signal2[i] = b.signal;
                }
            }
        }
    })?;
    Ok(f)
}
