//! ROS 2 bags: rosbag2's SQLite and MCAP storages (a `.db3` or `.mcap` file, the bag
//! folder, or its `metadata.yaml`), the topics tiepoint reads, and CDR for just their
//! message types.
//!
//! Packet topics (`velodyne_msgs/msg/VelodyneScan`, `pandar_msgs/msg/PandarScan`) are
//! spooled as UDP datagrams into a pcap in the temporary folder (deleted as soon as it is
//! open, so nothing is left behind) and read by the same capture code as a recorded pcap:
//! the same frames, times and checks. `sensor_msgs/msg/PointCloud2` topics are frames as
//! they are, one per message, read on demand.

pub mod cdr;
mod frames;
pub mod mcap_storage;
pub mod sqlite;

use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::cloud::{FrameMeta, PointCloud};
use crate::indexing::Progress;
use crate::pcap::PcapWriter;
use crate::pcap::ethernet_udp_frame;
pub use cdr::{CdrError, PacketMessage, PointCloud2, PointField, ScanPacket};
pub use mcap_storage::McapBag;
pub use sqlite::{BagError, BagMessage, BagTopic, SqliteBag};

/// A bag's storage.
pub enum Storage {
    /// rosbag2's SQLite 3 files.
    Sqlite(SqliteBag),
    /// MCAP files.
    Mcap(McapBag),
}

impl Storage {
    /// Opens the files of a bag, by their content.
    pub fn open(files: &[PathBuf]) -> Result<Self, BagError> {
        let mcap = files.first().is_some_and(|f| {
            let mut head = [0u8; 8];
            File::open(f)
                .and_then(|mut h| std::io::Read::read_exact(&mut h, &mut head))
                .is_ok()
                && head == *MCAP_MAGIC
        });
        Ok(if mcap {
            Storage::Mcap(McapBag::open(files)?)
        } else {
            Storage::Sqlite(SqliteBag::open(files)?)
        })
    }

    /// The topics and their message counts.
    pub fn topics(&self) -> &[BagTopic] {
        match self {
            Storage::Sqlite(b) => &b.topics,
            Storage::Mcap(b) => &b.topics,
        }
    }

    /// Every message of `topic` in order (see [`SqliteBag::for_each`]).
    pub fn for_each(
        &self,
        topic: &str,
        visit: &mut dyn FnMut(BagMessage<'_>) -> Result<bool, BagError>,
    ) -> Result<(), BagError> {
        match self {
            Storage::Sqlite(b) => b.for_each(topic, visit),
            Storage::Mcap(b) => b.for_each(topic, visit),
        }
    }
}

/// The first bytes of an MCAP file.
pub const MCAP_MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// The message types tiepoint reads from a bag.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub enum TopicKind {
    /// Sensor packets, decoded like a capture.
    Packets(PacketMessage),
    /// `sensor_msgs/msg/PointCloud2`: each message a frame.
    PointCloud2,
}

impl TopicKind {
    /// The kind of a ROS 2 type name (`pkg/msg/Type`, or the ROS 1 style `pkg/Type`).
    pub fn of(type_name: &str) -> Option<Self> {
        match type_name.replace("/msg/", "/").as_str() {
            "pandar_msgs/PandarScan" => Some(Self::Packets(PacketMessage::Pandar)),
            "velodyne_msgs/VelodyneScan" => Some(Self::Packets(PacketMessage::Velodyne)),
            "ouster_sensor_msgs/PacketMsg" | "ouster_ros/PacketMsg" | "ouster_msgs/PacketMsg" => {
                Some(Self::Packets(PacketMessage::Ouster))
            }
            "sensor_msgs/PointCloud2" => Some(Self::PointCloud2),
            _ => None,
        }
    }
}

/// The `.db3` files of a bag given as a file, its folder or its `metadata.yaml`.
pub fn bag_files(path: &Path) -> Result<Vec<PathBuf>, BagError> {
    let metadata = if path.is_dir() {
        path.join("metadata.yaml")
    } else if path
        .file_name()
        .is_some_and(|n| n.eq_ignore_ascii_case("metadata.yaml"))
    {
        path.to_path_buf()
    } else {
        return Ok(vec![path.to_path_buf()]);
    };
    let folder = metadata.parent().unwrap_or(Path::new(".")).to_path_buf();
    let bad = |reason: String| BagError::Metadata {
        path: metadata.display().to_string(),
        reason,
    };
    let text = std::fs::read_to_string(&metadata).map_err(|e| {
        if path.is_dir() {
            bad(format!(
                "the folder has no readable metadata.yaml ({e}): is it a ROS 2 bag?"
            ))
        } else {
            bad(format!("cannot read it: {e}"))
        }
    })?;
    let v: serde_yaml::Value =
        serde_yaml::from_str(&text).map_err(|e| bad(format!("not YAML: {e}")))?;
    let info = &v["rosbag2_bagfile_information"];
    // Older rosbag2 writers leave the identifier empty for their SQLite files.
    // Older rosbag2 writers leave the identifier empty for their SQLite files.
    let storage = info["storage_identifier"].as_str().unwrap_or("");
    if !matches!(storage, "" | "sqlite3" | "mcap") {
        return Err(bad(format!(
            "the bag's storage is `{storage}`; tiepoint reads the sqlite3 and mcap storages (convert with `ros2 bag convert`)"
        )));
    }
    if info["compression_mode"]
        .as_str()
        .is_some_and(|m| !m.is_empty())
    {
        return Err(bad(format!(
            "the bag's files are compressed as a whole ({}, {}); decompress them first (`ros2 bag decompress`)",
            info["compression_mode"].as_str().unwrap_or(""),
            info["compression_format"].as_str().unwrap_or("")
        )));
    }
    let files: Vec<PathBuf> = info["relative_file_paths"]
        .as_sequence()
        .map(|s| {
            s.iter()
                .filter_map(|f| f.as_str())
                .map(|f| folder.join(f))
                .collect()
        })
        .unwrap_or_default();
    if files.is_empty() {
        return Err(bad(
            "it lists no database files (relative_file_paths)".into()
        ));
    }
    for f in &files {
        if !f.is_file() {
            return Err(bad(format!("it lists {}, which is not there", f.display())));
        }
    }
    Ok(files)
}

/// An open bag and the topic chosen.
pub struct Ros2Bag {
    /// The storage.
    pub storage: Storage,
    /// The topic read.
    pub topic: BagTopic,
    /// What its messages are.
    pub kind: TopicKind,
    /// What choosing it noticed (other topics left aside).
    pub notes: Vec<String>,
}

impl Ros2Bag {
    /// Opens a bag and chooses its topic: `topic` if given, else the only packet topic,
    /// else the only point-cloud topic.
    pub fn open(path: &Path, topic: Option<&str>) -> Result<Self, BagError> {
        let files = bag_files(path)?;
        let storage = Storage::open(&files)?;
        let readable: Vec<(BagTopic, TopicKind)> = storage
            .topics()
            .iter()
            .filter_map(|t| TopicKind::of(&t.type_name).map(|k| (t.clone(), k)))
            .collect();
        let list = |ts: &[&BagTopic]| -> String {
            ts.iter()
                .map(|t| format!("{} ({}, {} messages)", t.name, t.type_name, t.messages))
                .collect::<Vec<_>>()
                .join(", ")
        };
        let all: Vec<&BagTopic> = storage.topics().iter().collect();
        let mut notes = Vec::new();
        let (chosen, kind) = if let Some(want) = topic {
            let Some(t) = storage.topics().iter().find(|t| t.name == want) else {
                return Err(BagError::Topic(format!(
                    "the bag has no topic {want}; it has {}",
                    if all.is_empty() {
                        "none".to_string()
                    } else {
                        list(&all)
                    }
                )));
            };
            let kind = TopicKind::of(&t.type_name).ok_or_else(|| {
                BagError::Topic(format!(
                    "topic {want} is {}, which tiepoint does not read (it reads velodyne_msgs/msg/VelodyneScan, pandar_msgs/msg/PandarScan and sensor_msgs/msg/PointCloud2)",
                    t.type_name
                ))
            })?;
            (t.clone(), kind)
        } else {
            let packets: Vec<&(BagTopic, TopicKind)> = readable
                .iter()
                .filter(|(t, k)| {
                    matches!(k, TopicKind::Packets(_))
                        && t.messages > 0
                        // ouster-ros records IMU packets with the same type.
                        && !(*k == TopicKind::Packets(PacketMessage::Ouster)
                            && t.name.to_ascii_lowercase().contains("imu"))
                })
                .collect();
            let clouds: Vec<&(BagTopic, TopicKind)> = readable
                .iter()
                .filter(|(t, k)| *k == TopicKind::PointCloud2 && t.messages > 0)
                .collect();
            let pick = match (packets.as_slice(), clouds.as_slice()) {
                ([one], _) => *one,
                ([], [one]) => *one,
                ([], []) => {
                    return Err(BagError::Topic(format!(
                        "the bag has no topic tiepoint reads (velodyne_msgs/msg/VelodyneScan, pandar_msgs/msg/PandarScan, sensor_msgs/msg/PointCloud2 with messages); it has {}",
                        if all.is_empty() {
                            "none".to_string()
                        } else {
                            list(&all)
                        }
                    )));
                }
                (many, _) if many.len() > 1 => {
                    let ts: Vec<&BagTopic> = many.iter().map(|(t, _)| t).collect();
                    return Err(BagError::Topic(format!(
                        "the bag has several packet topics: {}; choose one with --topic",
                        list(&ts)
                    )));
                }
                (_, many) => {
                    let ts: Vec<&BagTopic> = many.iter().map(|(t, _)| t).collect();
                    return Err(BagError::Topic(format!(
                        "the bag has several point-cloud topics: {}; choose one with --topic",
                        list(&ts)
                    )));
                }
            };
            let others: Vec<&BagTopic> = readable
                .iter()
                .filter(|(t, _)| t.name != pick.0.name && t.messages > 0)
                .map(|(t, _)| t)
                .collect();
            if !others.is_empty() {
                notes.push(format!(
                    "read topic {}; the bag also has {} (choose with --topic)",
                    pick.0.name,
                    list(&others)
                ));
            }
            pick.clone()
        };
        if chosen.serialization != "cdr" {
            return Err(BagError::Topic(format!(
                "topic {} is serialised as `{}`; tiepoint reads CDR",
                chosen.name, chosen.serialization
            )));
        }
        Ok(Self {
            storage,
            topic: chosen,
            kind,
            notes,
        })
    }

    /// The sensor metadata JSON an ouster-ros bag carries on a `std_msgs/msg/String` topic
    /// named `…/metadata`, with the topic's name.
    pub fn ouster_metadata_text(&self) -> Result<Option<(String, String)>, BagError> {
        let Some(t) = self.storage.topics().iter().find(|t| {
            t.name.ends_with("metadata") && t.type_name.replace("/msg/", "/") == "std_msgs/String"
        }) else {
            return Ok(None);
        };
        let mut text = None;
        let name = t.name.clone();
        self.storage.for_each(&name, &mut |m| {
            text = Some(
                cdr::string_message(m.data).map_err(|source| BagError::Message {
                    topic: name.clone(),
                    id: m.id,
                    source,
                })?,
            );
            Ok(false)
        })?;
        Ok(text.map(|x| (x, name)))
    }

    /// Writes the packets of a packet topic as UDP datagrams (to port 2368, stamped with
    /// each packet's stamp) into a pcap in the temporary folder, and returns it open for
    /// reading, already unlinked where the system allows it. `progress` counts messages.
    pub fn spool_packets(
        &self,
        progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
    ) -> Result<(File, Spool, u64), BagError> {
        let TopicKind::Packets(kind) = self.kind else {
            return Err(BagError::Topic(format!(
                "topic {} holds point clouds, not packets",
                self.topic.name
            )));
        };
        let (file, spool) = temp_file()?;
        let path = spool.0.clone();
        let io = |e: std::io::Error| BagError::Io {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let mut w = PcapWriter::with_snaplen(
            BufWriter::with_capacity(1 << 20, file.try_clone().map_err(io)?),
            true,
            65_535,
        )
        .map_err(io)?;
        let mut packets = 0u64;
        let mut done = 0usize;
        let name = self.topic.name.clone();
        self.storage.for_each(&self.topic.name, &mut |m| {
            let list = cdr::scan_packets(kind, m.data).map_err(|source| BagError::Message {
                topic: name.clone(),
                id: m.id,
                source,
            })?;
            // Ouster lidar packets go to Ouster's port, the others to Velodyne's and Hesai's.
            let port = if kind == PacketMessage::Ouster {
                7502
            } else {
                2368
            };
            for p in list {
                let frame = ethernet_udp_frame(
                    [192, 168, 1, 201],
                    [255, 255, 255, 255],
                    port,
                    port,
                    p.data,
                );
                let stamp = if p.stamp_ns == 0 {
                    m.timestamp_ns
                } else {
                    p.stamp_ns
                };
                w.write_frame(stamp, &frame).map_err(io)?;
                packets += 1;
            }
            done += 1;
            if done.is_multiple_of(64)
                && progress(Progress {
                    bytes_done: done as u64,
                    bytes_total: self.topic.messages.max(1),
                    frames: 0,
                })
                .is_break()
            {
                return Err(BagError::Cancelled);
            }
            Ok(true)
        })?;
        let mut out = w
            .into_inner()
            .into_inner()
            .map_err(|e| io(e.into_error()))?;
        out.flush().map_err(io)?;
        let mut file = file;
        file.rewind().map_err(io)?;
        Ok((file, spool, packets))
    }
}

/// A spooled packet file: already unlinked on Unix (it lives as long as its handle);
/// elsewhere removed when this is dropped, after the reader that holds it.
#[derive(Debug)]
pub struct Spool(PathBuf);

impl Drop for Spool {
    fn drop(&mut self) {
        #[cfg(not(unix))]
        let _ = std::fs::remove_file(&self.0);
    }
}

/// A new file in the temporary folder, open for reading and writing.
fn temp_file() -> Result<(File, Spool), BagError> {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    let dir = std::env::temp_dir();
    for _ in 0..100 {
        let path = dir.join(format!(
            "tiepoint-bag-{}-{}.pcap",
            std::process::id(),
            N.fetch_add(1, Ordering::Relaxed)
        ));
        match std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create_new(true)
            .open(&path)
        {
            Ok(f) => {
                #[cfg(unix)]
                let _ = std::fs::remove_file(&path);
                return Ok((f, Spool(path)));
            }
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => continue,
            Err(e) => {
                return Err(BagError::Io {
                    path: path.display().to_string(),
                    reason: e.to_string(),
                });
            }
        }
    }
    Err(BagError::Io {
        path: dir.display().to_string(),
        reason: "no free name for a temporary file".into(),
    })
}

/// Where a capture's packets came from when it is a ROS 2 bag's packet topic.
pub struct BagOrigin {
    /// The topic.
    pub topic: BagTopic,
    /// Packets spooled from it.
    pub packets: u64,
    /// What choosing the topic noticed.
    pub notes: Vec<String>,
    /// The spooled pcap (dropped after the reader).
    pub(crate) _spool: Spool,
}

/// Where one point-cloud message lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
pub struct CloudMessage {
    /// File of the bag.
    pub file: usize,
    /// Row id.
    pub id: i64,
    /// Receive time, ns.
    pub timestamp_ns: i64,
    /// Header stamp, ns.
    pub stamp_ns: i64,
    /// Points (height × width).
    pub points: u64,
}

/// A `PointCloud2` topic: each message a frame.
pub struct BagClouds {
    /// The bag and topic.
    pub bag: Ros2Bag,
    /// The messages, in order.
    pub frames: Vec<CloudMessage>,
    /// The first message's field names, e.g. "x y z intensity ring time".
    pub fields: Vec<String>,
    /// MCAP has no random access by message: its messages are copied here once, each
    /// frame's `id` then its place in the list of (offset, length); SQLite reads by row id.
    spool: Option<MessageSpool>,
}

/// Messages copied to a temporary file: the file, its guard, and each one's (offset, length).
type MessageSpool = (std::sync::Mutex<File>, Spool, Vec<(u64, usize)>);

impl BagClouds {
    /// Lists the messages of a point-cloud topic (each is parsed once, to count it).
    pub fn index(
        bag: Ros2Bag,
        progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
    ) -> Result<Self, BagError> {
        let mut frames = Vec::new();
        let mut fields = Vec::new();
        let name = bag.topic.name.clone();
        let total = bag.topic.messages.max(1);
        let mut spool = match bag.storage {
            Storage::Mcap(_) => {
                let (f, s) = temp_file()?;
                Some((BufWriter::with_capacity(1 << 20, f), s, Vec::new(), 0u64))
            }
            Storage::Sqlite(_) => None,
        };
        bag.storage.for_each(&bag.topic.name, &mut |m| {
            let mut id = m.id;
            if let Some((w, s, at, len)) = spool.as_mut() {
                w.write_all(m.data).map_err(|e| BagError::Io {
                    path: s.0.display().to_string(),
                    reason: e.to_string(),
                })?;
                id = at.len() as i64;
                at.push((*len, m.data.len()));
                *len += m.data.len() as u64;
            }
            let c = cdr::point_cloud2(m.data).map_err(|source| BagError::Message {
                topic: name.clone(),
                id: m.id,
                source,
            })?;
            if fields.is_empty() {
                fields = c.fields.iter().map(|f| f.name.clone()).collect();
            }
            frames.push(CloudMessage {
                file: m.file,
                id,
                timestamp_ns: m.timestamp_ns,
                stamp_ns: c.stamp_ns,
                points: u64::from(c.height) * u64::from(c.width),
            });
            if frames.len().is_multiple_of(16)
                && progress(Progress {
                    bytes_done: frames.len() as u64,
                    bytes_total: total,
                    frames: frames.len(),
                })
                .is_break()
            {
                return Err(BagError::Cancelled);
            }
            Ok(true)
        })?;
        if frames.is_empty() {
            return Err(BagError::Topic(format!("topic {name} has no messages")));
        }
        let spool = match spool {
            Some((w, s, at, _)) => {
                let f = w.into_inner().map_err(|e| BagError::Io {
                    path: s.0.display().to_string(),
                    reason: e.error().to_string(),
                })?;
                Some((std::sync::Mutex::new(f), s, at))
            }
            None => None,
        };
        Ok(Self {
            bag,
            frames,
            fields,
            spool,
        })
    }

    /// Every frame's times, for synchronisation: the message's header stamp against the
    /// recorder's log time.
    pub fn frame_clocks(&self) -> Vec<crate::sync::FrameClock> {
        self.frames
            .iter()
            .map(|f| crate::sync::FrameClock {
                start_time_us: f.stamp_ns.div_euclid(1000),
                end_time_us: f.stamp_ns.div_euclid(1000),
                host_lag_us: (f.stamp_ns - f.timestamp_ns) as f64 / 1e3,
            })
            .collect()
    }

    /// Frame `k`'s metadata.
    pub fn frame_meta(&self, k: usize) -> FrameMeta {
        let f = &self.frames[k];
        FrameMeta {
            index: k,
            start_time_us: Some(f.stamp_ns.div_euclid(1000)),
            end_time_us: Some(f.stamp_ns.div_euclid(1000)),
            time_is_utc: true,
            ..Default::default()
        }
    }

    /// Frame `k` as a cloud: x, y, z (points with a non-finite coordinate left out) and
    /// the intensity, ring and per-point time fields where the message has them.
    pub fn frame(&self, k: usize) -> Result<PointCloud, BagError> {
        let f = self.frames[k];
        let data = match (&self.bag.storage, &self.spool) {
            (_, Some((file, s, at))) => {
                let (offset, len) = at[f.id as usize];
                let mut buf = vec![0u8; len];
                let mut file = file.lock().unwrap_or_else(|p| p.into_inner());
                file.seek(std::io::SeekFrom::Start(offset))
                    .and_then(|_| std::io::Read::read_exact(&mut *file, &mut buf))
                    .map_err(|e| BagError::Io {
                        path: s.0.display().to_string(),
                        reason: e.to_string(),
                    })?;
                buf
            }
            (Storage::Sqlite(b), None) => b.message(f.file, f.id)?,
            (Storage::Mcap(_), None) => {
                return Err(BagError::Topic(
                    "an MCAP point-cloud topic lost its copy".into(),
                ));
            }
        };
        let c = cdr::point_cloud2(&data).map_err(|source| BagError::Message {
            topic: self.bag.topic.name.clone(),
            id: f.id,
            source,
        })?;
        let mut cloud = cloud_of(&c).map_err(|what| {
            BagError::Topic(format!(
                "message {} of {}: {what}",
                f.id, self.bag.topic.name
            ))
        })?;
        // Per-point times are offsets from the frame's start: the header stamp, or the first
        // point's time when the points carry absolute times (cloud_of set it then).
        let absolute_start = cloud.meta.start_time_us;
        cloud.meta = self.frame_meta(k);
        if let Some(s) = absolute_start {
            cloud.meta.start_time_us = Some(s);
        }
        let last = cloud
            .time_offset_us
            .as_ref()
            .and_then(|t| t.iter().copied().reduce(f32::max))
            .unwrap_or(0.0);
        cloud.meta.end_time_us = cloud.meta.start_time_us.map(|s| s + last.max(0.0) as i64);
        Ok(cloud)
    }
}

/// Reads field `f` of the point at `at` as f64.
fn read_field(c: &PointCloud2<'_>, f: &PointField, at: usize) -> f64 {
    let o = at + f.offset as usize;
    let d = c.data;
    let n = cdr::field_size(f.datatype).unwrap_or(1) as usize;
    let mut b = [0u8; 8];
    b[..n].copy_from_slice(&d[o..o + n]);
    if c.is_bigendian {
        b[..n].reverse();
    }
    match f.datatype {
        1 => f64::from(b[0] as i8),
        2 => f64::from(b[0]),
        3 => f64::from(i16::from_le_bytes([b[0], b[1]])),
        4 => f64::from(u16::from_le_bytes([b[0], b[1]])),
        5 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        6 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        7 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
        _ => f64::from_le_bytes(b),
    }
}

/// The points of a `PointCloud2`.
fn cloud_of(c: &PointCloud2<'_>) -> Result<PointCloud, String> {
    let field = |names: &[&str]| c.fields.iter().find(|f| names.contains(&f.name.as_str()));
    let (Some(fx), Some(fy), Some(fz)) = (field(&["x"]), field(&["y"]), field(&["z"])) else {
        return Err(format!(
            "the point cloud has no x, y, z fields (it has {})",
            c.fields
                .iter()
                .map(|f| f.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        ));
    };
    let fi = field(&["intensity", "reflectivity", "i"]);
    let fr = field(&["ring", "channel", "laser_id"]);
    // Per-point time: seconds after the stamp (velodyne driver `time`), ns after it (Ouster
    // driver `t`), or absolute seconds (nebula `timestamp`, `time_stamp`).
    let ft = field(&["time", "t", "timestamp", "time_stamp"]);
    let n = (c.height as usize) * (c.width as usize);
    let mut cloud = PointCloud::default();
    let mut intensity = Vec::new();
    let mut ring = Vec::new();
    let mut time = Vec::new();
    cloud.positions.reserve(n);
    let rows = if c.width == 0 { 0 } else { c.height as usize };
    for row in 0..rows {
        for col in 0..c.width as usize {
            let at = row * c.row_step as usize + col * c.point_step as usize;
            let p = [
                read_field(c, fx, at),
                read_field(c, fy, at),
                read_field(c, fz, at),
            ];
            if !p.iter().all(|v| v.is_finite()) {
                continue;
            }
            cloud
                .positions
                .push([p[0] as f32, p[1] as f32, p[2] as f32]);
            if let Some(f) = fi {
                intensity.push(read_field(c, f, at) as f32);
            }
            if let Some(f) = fr {
                ring.push(read_field(c, f, at).clamp(0.0, 65535.0) as u16);
            }
            if let Some(f) = ft {
                time.push(read_field(c, f, at));
            }
        }
    }
    if fi.is_some() {
        cloud.intensity = Some(intensity);
    }
    if fr.is_some() {
        cloud.ring = Some(ring);
    }
    if let Some(f) = ft {
        // Integers are ns (Ouster's `t`, nebula's `time_stamp`), floats seconds (velodyne's
        // `time`, an absolute `timestamp`).
        let scale_us = if f.datatype == 7 || f.datatype == 8 {
            1e6
        } else {
            1e-3
        };
        let first = time.iter().copied().fold(f64::INFINITY, f64::min);
        // Seconds since 1973 or later: absolute times, whose first point starts the frame.
        let absolute = scale_us == 1e6 && first > 1e8;
        let base = if absolute { first } else { 0.0 };
        if absolute {
            cloud.meta.start_time_us = Some((first * 1e6).round() as i64);
        }
        cloud.time_offset_us = Some(
            time.iter()
                .map(|t| ((t - base) * scale_us) as f32)
                .collect(),
        );
    }
    Ok(cloud)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A little-endian CDR `sensor_msgs/msg/PointCloud2`: x, y, z f32 and a time field.
    fn cloud2(
        points: &[([f32; 3], u32)],
        time: (&str, u8),
        point_step: u32,
        width: u32,
    ) -> Vec<u8> {
        let mut m = vec![0u8, 1, 0, 0];
        let align = |m: &mut Vec<u8>, n: usize| {
            while !(m.len() - 4).is_multiple_of(n) {
                m.push(0);
            }
        };
        let u32le = |m: &mut Vec<u8>, v: u32| {
            while !(m.len() - 4).is_multiple_of(4) {
                m.push(0);
            }
            m.extend_from_slice(&v.to_le_bytes());
        };
        let string = |m: &mut Vec<u8>, s: &str| {
            u32le(m, s.len() as u32 + 1);
            m.extend_from_slice(s.as_bytes());
            m.push(0);
        };
        u32le(&mut m, 1_700_000_000); // stamp s
        u32le(&mut m, 0); // ns
        string(&mut m, "lidar");
        u32le(&mut m, 1); // height
        u32le(&mut m, width);
        let fields = [
            ("x", 0u32, 7u8),
            ("y", 4, 7),
            ("z", 8, 7),
            (time.0, 12, time.1),
        ];
        u32le(&mut m, fields.len() as u32);
        for (name, offset, ty) in fields {
            string(&mut m, name);
            u32le(&mut m, offset);
            m.push(ty);
            u32le(&mut m, 1);
        }
        m.push(0); // is_bigendian
        u32le(&mut m, point_step);
        u32le(&mut m, point_step * width);
        let mut data = Vec::new();
        for (p, t) in points {
            for v in p {
                data.extend_from_slice(&v.to_le_bytes());
            }
            data.extend_from_slice(&t.to_le_bytes());
        }
        u32le(&mut m, data.len() as u32);
        m.extend_from_slice(&data);
        align(&mut m, 1);
        m.push(1); // is_dense
        m
    }

    #[test]
    fn integer_point_times_are_ns_and_float_ones_seconds() {
        // nebula's `time_stamp`: u32 ns after the stamp.
        let m = cloud2(
            &[([1.0, 2.0, 3.0], 0), ([4.0, 5.0, 6.0], 50_000_000)],
            ("time_stamp", 6),
            16,
            2,
        );
        let c = cloud_of(&cdr::point_cloud2(&m).unwrap()).unwrap();
        assert_eq!(c.time_offset_us, Some(vec![0.0, 50_000.0]));
        // velodyne's `time`: f32 s after the stamp.
        let m = cloud2(
            &[
                ([1.0, 2.0, 3.0], 0.0f32.to_bits()),
                ([4.0, 5.0, 6.0], 0.05f32.to_bits()),
            ],
            ("time", 7),
            16,
            2,
        );
        let c = cloud_of(&cdr::point_cloud2(&m).unwrap()).unwrap();
        let t = c.time_offset_us.unwrap();
        assert!((t[1] - 50_000.0).abs() < 1.0, "{t:?}");
    }

    #[test]
    fn a_cloud_that_claims_points_it_does_not_hold_is_refused() {
        // A zero point step with points: every point would be the same bytes, and as many
        // as the width says.
        let m = cloud2(&[], ("t", 6), 0, u32::MAX);
        let e = cdr::point_cloud2(&m).unwrap_err().to_string();
        assert!(e.contains("need more than"), "{e}");
        let m = cloud2(&[([1.0, 2.0, 3.0], 0)], ("t", 6), 16, 1000);
        assert!(cdr::point_cloud2(&m).is_err());
    }
}
