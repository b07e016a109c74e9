//! Opens any supported file, choosing the format by its content (the extension only breaks
//! ties), and gives frames on demand: a capture is indexed once and each frame decoded when
//! asked for; other files are one frame.

use std::fs::File;
use std::io::{BufReader, Read};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::bag::{BagClouds, BagError, BagOrigin, PacketMessage, Ros2Bag, TopicKind};
use crate::capture::Capture;
use crate::cloud::{FrameMeta, PointCloud};
use crate::formats::chunk::append;
use crate::formats::{Attributes, CloudHeader, FormatError, csv, las, pcd, ply};
use crate::hesai::{
    HesaiAngles, HesaiCalibration, HesaiCapture, HesaiModel, build_hesai_index, sniff_hesai,
};
use crate::indexing::{IndexError, Progress};
use crate::ouster::{OusterCapture, OusterMetadata, XyzLut, build_ouster_index};
use crate::pcap::{CaptureFormat, PcapReader};
use crate::velodyne::{DecodeOptions, IndexOptions, VelodyneCapture, build_index};

/// A file format [`open_path`] recognises by content.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Classic libpcap capture.
    Pcap,
    /// pcapng capture.
    Pcapng,
    /// Point Cloud Library PCD.
    Pcd,
    /// ASPRS LAS.
    Las,
    /// LAZ (compressed LAS).
    Laz,
    /// Stanford PLY.
    Ply,
    /// CSV or XYZ text.
    Csv,
    /// A ROS 2 bag (rosbag2's SQLite storage: a `.db3` file, its folder or `metadata.yaml`).
    #[serde(rename = "ros2-bag")]
    Ros2Bag,
}

impl Format {
    /// Lower-case name, e.g. "pcapng".
    pub fn name(&self) -> &'static str {
        match self {
            Format::Pcap => "pcap",
            Format::Pcapng => "pcapng",
            Format::Pcd => "pcd",
            Format::Las => "las",
            Format::Laz => "laz",
            Format::Ply => "ply",
            Format::Csv => "csv",
            Format::Ros2Bag => "ros2-bag",
        }
    }
}

/// Why a file could not be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum OpenErrorKind {
    /// Reading the file failed.
    #[error("cannot read it: {0}")]
    Io(#[from] std::io::Error),
    /// The capture could not be indexed.
    #[error("{0}")]
    Capture(#[from] IndexError),
    /// The cloud file is malformed.
    #[error("{0}")]
    Format(#[from] FormatError),
    /// Nothing recognisable at the start of the file.
    #[error(
        "the format is not recognised: expected a pcap/pcapng capture, PCD, LAS/LAZ, PLY, CSV or XYZ file"
    )]
    Unknown,
    /// The file has no bytes.
    #[error("the file is empty")]
    Empty,
    /// A ROS 2 bag could not be read.
    #[error("{0}")]
    Bag(#[from] BagError),
    /// A folder that is not one ROS 2 bag (none, or several in it).
    #[error("{0}")]
    NotOneBag(String),
}

impl From<crate::capture::CaptureError> for OpenErrorKind {
    fn from(e: crate::capture::CaptureError) -> Self {
        match e {
            crate::capture::CaptureError::Packets(e) => OpenErrorKind::Capture(e),
            crate::capture::CaptureError::Bag(e) => OpenErrorKind::Bag(e),
        }
    }
}

/// An error opening or reading a file, naming it.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", path.display())]
pub struct OpenError {
    /// The file.
    pub path: PathBuf,
    /// What went wrong.
    pub kind: OpenErrorKind,
}

/// How to open captures (cloud files need no options).
#[derive(Clone, Debug, Default)]
pub struct OpenOptions {
    /// How to index a capture: sensor model, data source.
    pub index: IndexOptions,
    /// How to decode frames: convention, laser table, minimum range.
    pub decode: DecodeOptions,
    /// An Ouster capture's sensor metadata JSON; `None`: the `.json` beside the capture
    /// with the same stem, when there is one and it is Ouster metadata.
    pub ouster_metadata: Option<PathBuf>,
    /// The topic to read from a ROS 2 bag; `None`: the only one tiepoint can read.
    pub topic: Option<String>,
    /// A Hesai sensor's own angle-correction CSV; `None`: the table built in for its model.
    pub hesai_calibration: Option<PathBuf>,
}

/// An opened file, ready to give clouds.
pub enum CloudSource {
    /// A Velodyne capture of many frames.
    Velodyne {
        /// The file.
        path: PathBuf,
        /// Pcap or pcapng.
        format: Format,
        /// The reader and its index.
        capture: Box<VelodyneCapture>,
    },
    /// An Ouster capture of many frames.
    Ouster {
        /// The file.
        path: PathBuf,
        /// Pcap or pcapng.
        format: Format,
        /// The reader, its index and the sensor's metadata.
        capture: Box<OusterCapture>,
    },
    /// A Hesai capture (pcap, or a bag's `PandarScan` topic).
    Hesai {
        /// The file.
        path: PathBuf,
        /// Pcap, pcapng or a ROS 2 bag.
        format: Format,
        /// The reader, its index and the angle table.
        capture: Box<HesaiCapture>,
    },
    /// A ROS 2 bag's `PointCloud2` topic: one frame per message.
    BagClouds {
        /// The bag as given (file, folder or metadata.yaml).
        path: PathBuf,
        /// The bag, its topic and its messages.
        clouds: Box<BagClouds>,
    },
    /// A cloud file: only its header is read on opening; the points are streamed from the
    /// file each time they are asked for.
    Cloud {
        /// The file.
        path: PathBuf,
        /// The cloud format.
        format: Format,
        /// What the file's header says.
        header: CloudHeader,
        /// What the last read noticed (points left out, data the header does not count).
        warnings: Vec<String>,
    },
}

/// A view of a cloud thinned to a budget: every `every`-th of `total` points.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decimation {
    /// Every this-many-th point is kept.
    pub every: u64,
    /// Points in the full cloud.
    pub total: u64,
}

/// Points, count, bounds and attributes of a cloud, from its header where it states them
/// (LAS/LAZ) or from one streamed pass.
#[derive(Clone, Debug, PartialEq)]
pub struct CloudStats {
    /// Points in the cloud.
    pub points: u64,
    /// (min, max) of the positions, m; `None` for an empty cloud.
    pub bounds: Option<([f64; 3], [f64; 3])>,
    /// The per-point attributes.
    pub attributes: Attributes,
    /// Time of the first point, µs (UTC or past the hour, as [`FrameMeta`]).
    pub start_time_us: Option<i64>,
    /// Time of the last point, µs.
    pub end_time_us: Option<i64>,
    /// True when the figures are the header's (not counted from the points).
    pub from_header: bool,
}

/// Points read per chunk when a caller does not choose: about 60 MB of peak memory for a
/// LAS file (the `las` crate's points are large), whatever the file's size.
pub const DEFAULT_CHUNK: usize = 1 << 18;

impl CloudSource {
    /// The file's format.
    pub fn format(&self) -> Format {
        match self {
            CloudSource::Velodyne { format, .. }
            | CloudSource::Ouster { format, .. }
            | CloudSource::Hesai { format, .. }
            | CloudSource::Cloud { format, .. } => *format,
            CloudSource::BagClouds { .. } => Format::Ros2Bag,
        }
    }

    /// The file opened.
    pub fn path(&self) -> &Path {
        match self {
            CloudSource::Velodyne { path, .. }
            | CloudSource::Ouster { path, .. }
            | CloudSource::Hesai { path, .. }
            | CloudSource::BagClouds { path, .. }
            | CloudSource::Cloud { path, .. } => path,
        }
    }

    /// Frames: a capture's count, 1 for a cloud file.
    pub fn frame_count(&self) -> usize {
        self.capture().map_or(1, |c| c.frame_count())
    }

    /// What the last read of a cloud noticed: points left out (non-finite coordinates),
    /// data the header does not account for. Empty for captures (their index has its own).
    pub fn read_warnings(&self) -> &[String] {
        match self {
            CloudSource::Cloud { warnings, .. } => warnings,
            _ => &[],
        }
    }

    /// Whether this is a sensor capture (many frames with times), not a cloud file.
    pub fn is_capture(&self) -> bool {
        !matches!(self, CloudSource::Cloud { .. })
    }

    /// What indexing a capture read past (damage, a cut end, a second sensor); empty for a
    /// cloud file.
    pub fn index_warnings(&self) -> &[String] {
        self.capture().map_or(&[], |c| c.warnings())
    }

    /// A capture's frame times (for synchronising two sensors); `None` for a cloud file.
    pub fn frame_clocks(&self) -> Option<Vec<crate::sync::FrameClock>> {
        self.capture().map(|c| c.frame_clocks())
    }

    /// The capture behind a source, whatever its kind; `None` for a cloud file.
    pub fn capture(&self) -> Option<&dyn Capture> {
        match self {
            CloudSource::Velodyne { capture, .. } => Some(capture.as_ref()),
            CloudSource::Ouster { capture, .. } => Some(capture.as_ref()),
            CloudSource::Hesai { capture, .. } => Some(capture.as_ref()),
            CloudSource::BagClouds { clouds, .. } => Some(clouds.as_ref()),
            CloudSource::Cloud { .. } => None,
        }
    }

    /// As [`Self::capture`], to decode with.
    pub fn capture_mut(&mut self) -> Option<&mut dyn Capture> {
        match self {
            CloudSource::Velodyne { capture, .. } => Some(capture.as_mut()),
            CloudSource::Ouster { capture, .. } => Some(capture.as_mut()),
            CloudSource::Hesai { capture, .. } => Some(capture.as_mut()),
            CloudSource::BagClouds { clouds, .. } => Some(clouds.as_mut()),
            CloudSource::Cloud { .. } => None,
        }
    }

    /// A capture's points per frame, as its index counted them; `None` for a cloud file.
    pub fn frame_points(&self) -> Option<Vec<u32>> {
        self.capture().map(|c| c.frame_points())
    }

    fn no_such_frame(&self, k: usize) -> OpenError {
        OpenError {
            path: self.path().to_path_buf(),
            kind: IndexError::NoSuchFrame {
                frame: k,
                frames: self.frame_count(),
            }
            .into(),
        }
    }

    /// Frame `k` (0-based), whole. For big cloud files prefer [`Self::chunks`] or
    /// [`Self::frame_view`]: this holds every point.
    pub fn frame(&mut self, k: usize, options: &DecodeOptions) -> Result<PointCloud, OpenError> {
        let mut chunks = self.chunks(k, options, usize::MAX)?;
        let mut all = PointCloud::default();
        while let Some(c) = chunks.next_chunk()? {
            append(&mut all, c);
        }
        Ok(all)
    }

    /// Frame `k` in chunks of at most `max_points` points (a capture's frame is one chunk:
    /// frames are small). Memory is bounded by a chunk, except for a PCD
    /// `binary_compressed` file, whose data is one compressed block by the format.
    pub fn chunks(
        &mut self,
        k: usize,
        options: &DecodeOptions,
        max_points: usize,
    ) -> Result<FrameChunks<'_>, OpenError> {
        if k >= self.frame_count() {
            return Err(self.no_such_frame(k));
        }
        let path = self.path().to_path_buf();
        if let Some(capture) = self.capture_mut() {
            let frame = capture.decode(k, options).map_err(|e| OpenError {
                path,
                kind: e.into(),
            })?;
            return Ok(FrameChunks {
                inner: Chunks::One(Some(Box::new(frame))),
                max_points,
            });
        }
        let CloudSource::Cloud {
            path,
            format,
            warnings,
            ..
        } = self
        else {
            // Every other kind is a capture, read above.
            return Err(self.no_such_frame(k));
        };
        let reader = Box::new(ChunkReader::open(path, *format)?);
        warnings.clear();
        Ok(FrameChunks {
            inner: Chunks::Reader { reader, warnings },
            max_points,
        })
    }

    /// Frame `k`, thinned to at most `budget` points for display: every k-th point of a
    /// cloud above the budget (k a power of two, from the header's count where it has one),
    /// read chunk by chunk so that memory stays near the budget. `None` when nothing was
    /// left out.
    pub fn frame_view(
        &mut self,
        k: usize,
        options: &DecodeOptions,
        budget: usize,
    ) -> Result<(PointCloud, Option<Decimation>), OpenError> {
        let budget = budget.max(1);
        let declared = match self {
            CloudSource::Cloud { header, .. } => header.points,
            _ => None,
        };
        let mut every = 1u64;
        while declared.is_some_and(|n| n.div_ceil(every) > budget as u64) {
            every *= 2;
        }
        let mut chunks = self.chunks(k, options, DEFAULT_CHUNK)?;
        let mut out = PointCloud::default();
        let mut seen = 0u64;
        while let Some(c) = chunks.next_chunk()? {
            let n = c.len() as u64;
            if every == 1 {
                append(&mut out, c);
            } else {
                let first = (every - seen % every) % every;
                let keep: Vec<usize> = (first..n)
                    .step_by(every as usize)
                    .map(|i| i as usize)
                    .collect();
                append(&mut out, c.subset(&keep));
            }
            seen += n;
            while out.len() > budget {
                every *= 2;
                let keep: Vec<usize> = (0..out.len()).step_by(2).collect();
                out = out.subset(&keep);
            }
        }
        Ok((
            out,
            (every > 1).then_some(Decimation { every, total: seen }),
        ))
    }

    /// Count, bounds and attributes: a capture's from its index; a LAS/LAZ header's when it
    /// states valid bounds; else from one streamed pass over the points.
    pub fn stats(&mut self, k: usize, options: &DecodeOptions) -> Result<CloudStats, OpenError> {
        if let CloudSource::Cloud { header, .. } = self
            && let (Some(points), Some(bounds)) = (header.points, header.bounds)
        {
            return Ok(CloudStats {
                points,
                bounds: Some(bounds),
                attributes: header.attributes,
                start_time_us: None,
                end_time_us: None,
                from_header: true,
            });
        }
        let mut chunks = self.chunks(k, options, DEFAULT_CHUNK)?;
        let mut s = CloudStats {
            points: 0,
            bounds: None,
            attributes: Attributes::default(),
            start_time_us: None,
            end_time_us: None,
            from_header: false,
        };
        let mut first = true;
        while let Some(c) = chunks.next_chunk()? {
            if first {
                s.attributes = Attributes::of(&c);
                first = false;
            }
            s.points += c.len() as u64;
            if let Some((lo, hi)) = c.bounds() {
                s.bounds = Some(match s.bounds {
                    None => (lo, hi),
                    Some((a, b)) => (
                        std::array::from_fn(|i| a[i].min(lo[i])),
                        std::array::from_fn(|i| b[i].max(hi[i])),
                    ),
                });
            }
            s.start_time_us = match (s.start_time_us, c.meta.start_time_us) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            };
            s.end_time_us = match (s.end_time_us, c.meta.end_time_us) {
                (Some(a), Some(b)) => Some(a.max(b)),
                (a, b) => a.or(b),
            };
        }
        Ok(s)
    }

    /// Frame `k`'s metadata; `None` past the last frame.
    pub fn frame_meta(&self, k: usize) -> Option<FrameMeta> {
        match self.capture() {
            Some(c) => (k < c.frame_count()).then(|| c.frame_meta(k)),
            None => (k == 0).then(FrameMeta::default),
        }
    }
}

/// The chunks of one frame (see [`CloudSource::chunks`]).
pub struct FrameChunks<'a> {
    inner: Chunks<'a>,
    max_points: usize,
}

enum Chunks<'a> {
    One(Option<Box<PointCloud>>),
    Reader {
        reader: Box<ChunkReader>,
        warnings: &'a mut Vec<String>,
    },
}

impl FrameChunks<'_> {
    /// The next chunk, `None` at the end (after which the source's
    /// [`CloudSource::read_warnings`] are complete).
    pub fn next_chunk(&mut self) -> Result<Option<PointCloud>, OpenError> {
        match &mut self.inner {
            Chunks::One(c) => Ok(c.take().map(|c| *c)),
            Chunks::Reader { reader, warnings } => {
                let c = reader.read_chunk(self.max_points)?;
                if c.is_none() {
                    warnings.clear();
                    warnings.extend_from_slice(reader.warnings());
                }
                Ok(c)
            }
        }
    }
}

/// A cloud file read chunk by chunk, whatever its format; errors name the file.
pub struct ChunkReader {
    path: PathBuf,
    inner: Reader,
}

enum Reader {
    Pcd(pcd::PcdReader<BufReader<File>>),
    Ply(ply::PlyReader<BufReader<File>>),
    Csv(csv::CsvReader<BufReader<File>>),
    Las(Box<las::LasReader>),
}

impl ChunkReader {
    /// Opens a cloud file of `format` (not a capture) and reads its header.
    pub fn open(path: &Path, format: Format) -> Result<Self, OpenError> {
        let fail = |kind: OpenErrorKind| OpenError {
            path: path.to_path_buf(),
            kind,
        };
        let buffered = || -> Result<(BufReader<File>, u64), OpenError> {
            let f = File::open(path).map_err(|e| fail(e.into()))?;
            let len = f.metadata().map_err(|e| fail(e.into()))?.len();
            Ok((BufReader::with_capacity(1 << 16, f), len))
        };
        let inner = match format {
            Format::Las | Format::Laz => Reader::Las(Box::new(
                las::LasReader::open(path).map_err(|e| fail(e.into()))?,
            )),
            Format::Pcd => {
                let (r, len) = buffered()?;
                Reader::Pcd(pcd::PcdReader::new(r, len).map_err(|e| fail(e.into()))?)
            }
            Format::Ply => {
                let (r, len) = buffered()?;
                Reader::Ply(ply::PlyReader::new(r, len).map_err(|e| fail(e.into()))?)
            }
            Format::Csv => {
                let (r, _) = buffered()?;
                Reader::Csv(csv::CsvReader::new(r).map_err(|e| fail(e.into()))?)
            }
            Format::Pcap | Format::Pcapng | Format::Ros2Bag => {
                return Err(fail(OpenErrorKind::Unknown));
            }
        };
        Ok(Self {
            path: path.to_path_buf(),
            inner,
        })
    }

    /// What the file's header says (point count, bounds, attributes).
    pub fn header(&self) -> &CloudHeader {
        match &self.inner {
            Reader::Pcd(r) => r.header(),
            Reader::Ply(r) => r.header(),
            Reader::Csv(r) => r.header(),
            Reader::Las(r) => r.header(),
        }
    }

    /// What reading noticed; complete once [`Self::read_chunk`] has returned `None`.
    pub fn warnings(&self) -> &[String] {
        match &self.inner {
            Reader::Pcd(r) => r.warnings(),
            Reader::Ply(r) => r.warnings(),
            Reader::Csv(r) => r.warnings(),
            Reader::Las(r) => r.warnings(),
        }
    }

    /// The next at most `max_points` points, `None` at the end.
    pub fn read_chunk(&mut self, max_points: usize) -> Result<Option<PointCloud>, OpenError> {
        match &mut self.inner {
            Reader::Pcd(r) => r.read_chunk(max_points),
            Reader::Ply(r) => r.read_chunk(max_points),
            Reader::Csv(r) => r.read_chunk(max_points),
            Reader::Las(r) => r.read_chunk(max_points),
        }
        .map_err(|e| OpenError {
            path: self.path.clone(),
            kind: e.into(),
        })
    }
}

/// Detects the format from the first bytes (and the extension for LAZ vs LAS and text).
pub fn detect(head: &[u8], path: &Path) -> Option<Format> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if head.starts_with(b"SQLite format 3\0")
        || head.starts_with(crate::bag::MCAP_MAGIC)
        || head.starts_with(b"rosbag2_bagfile_information")
    {
        return Some(Format::Ros2Bag);
    }
    let magic = head.get(..4)?;
    match magic {
        [0xd4, 0xc3, 0xb2, 0xa1]
        | [0xa1, 0xb2, 0xc3, 0xd4]
        | [0x4d, 0x3c, 0xb2, 0xa1]
        | [0xa1, 0xb2, 0x3c, 0x4d] => return Some(Format::Pcap),
        [0x0a, 0x0d, 0x0d, 0x0a] => return Some(Format::Pcapng),
        b"LASF" => {
            return Some(if ext == "laz" {
                Format::Laz
            } else {
                Format::Las
            });
        }
        _ => {}
    }
    if head.starts_with(b"ply") {
        return Some(Format::Ply);
    }
    // The text part of the head (a binary PCD has binary data right after its header).
    let text = match std::str::from_utf8(head) {
        Ok(t) => t,
        Err(e) => std::str::from_utf8(&head[..e.valid_up_to()]).unwrap_or_default(),
    };
    let is_text = text.len() + 3 >= head.len();
    let first = text
        .lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("")
        .trim_start();
    let upper = first.to_ascii_uppercase();
    if (first.starts_with('#') && upper.contains("PCD"))
        || upper.starts_with("VERSION")
        || upper.starts_with("FIELDS")
    {
        return Some(Format::Pcd);
    }
    if is_text
        && !text.is_empty()
        && text
            .chars()
            .all(|c| !c.is_control() || c.is_ascii_whitespace())
    {
        return Some(Format::Csv);
    }
    None
}

/// Opens a file. Captures are indexed here (one pass; `progress` can cancel).
pub fn open_path(
    path: &Path,
    options: &OpenOptions,
    progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<CloudSource, OpenError> {
    let fail = |kind: OpenErrorKind| OpenError {
        path: path.to_path_buf(),
        kind,
    };
    if path.is_dir() {
        return open_bag(&bag_folder(path)?, options, progress);
    }
    let mut file = File::open(path).map_err(|e| fail(e.into()))?;
    let mut head = vec![0u8; 512];
    let n = read_up_to(&mut file, &mut head).map_err(|e| fail(e.into()))?;
    head.truncate(n);
    if n == 0 {
        return Err(fail(OpenErrorKind::Empty));
    }
    let format = detect(&head, path).ok_or_else(|| fail(OpenErrorKind::Unknown))?;
    let path_buf = path.to_path_buf();
    match format {
        Format::Pcap | Format::Pcapng => {
            let file = File::open(path).map_err(|e| fail(e.into()))?;
            let mut reader = PcapReader::new(BufReader::with_capacity(1 << 16, file))
                .map_err(|e| fail(IndexError::from(e).into()))?;
            let format = match reader.format() {
                CaptureFormat::Pcap { .. } => Format::Pcap,
                CaptureFormat::Pcapng { .. } => Format::Pcapng,
            };
            if let Some((metadata_path, metadata)) = ouster_metadata(path, options)? {
                let index =
                    build_ouster_index(&mut reader, metadata, options.index.source, progress)
                        .map_err(|e| fail(e.into()))?;
                let lut = XyzLut::new(&index.metadata);
                return Ok(CloudSource::Ouster {
                    path: path_buf,
                    format,
                    capture: Box::new(OusterCapture {
                        reader,
                        index,
                        metadata_path,
                        lut,
                        bag: None,
                    }),
                });
            }
            if let Some(model) = sniff_hesai(&mut reader).map_err(|e| fail(e.into()))? {
                return open_hesai(path, format, reader, model, options, None, progress);
            }
            let index = build_index(&mut reader, &options.index, progress).map_err(|e| {
                fail(match e {
                    // An Ouster capture without its metadata reads as no Velodyne data.
                    IndexError::NoData(what) => IndexError::NoData(format!(
                        "{what}. If it is an Ouster capture, give its sensor metadata with --metadata or put it beside the capture as {}",
                        sibling_json(path).display()
                    ))
                    .into(),
                    e => e.into(),
                })
            })?;
            Ok(CloudSource::Velodyne {
                path: path_buf,
                format,
                capture: Box::new(VelodyneCapture {
                    reader,
                    index,
                    bag: None,
                }),
            })
        }
        Format::Ros2Bag => open_bag(path, options, progress),
        Format::Las | Format::Laz | Format::Pcd | Format::Ply | Format::Csv => {
            let reader = ChunkReader::open(path, format)?;
            Ok(CloudSource::Cloud {
                path: path_buf,
                format,
                header: reader.header().clone(),
                warnings: reader.warnings().to_vec(),
            })
        }
    }
}

/// Opens a ROS 2 bag: a packet topic as a capture (its packets spooled to a pcap and
/// indexed as one), a point-cloud topic as frames.
/// The bag a folder names: itself when it has a `metadata.yaml`, else its one subfolder
/// that has (a bag kept in a folder of its own with, say, a reference scan beside it).
fn bag_folder(path: &Path) -> Result<PathBuf, OpenError> {
    if path.join("metadata.yaml").exists() {
        return Ok(path.to_path_buf());
    }
    let mut bags: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| OpenError {
            path: path.to_path_buf(),
            kind: e.into(),
        })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("metadata.yaml").is_file())
        .collect();
    bags.sort();
    let names: Vec<String> = bags
        .iter()
        .filter_map(|b| b.file_name().map(|n| n.to_string_lossy().into_owned()))
        .collect();
    let why = match bags.len() {
        1 => return Ok(bags.remove(0)),
        0 => "a folder opens as a ROS 2 bag, and this one has no metadata.yaml, nor a bag \
              folder in it"
            .to_string(),
        n => format!(
            "the folder holds {n} ROS 2 bags ({}): open one of them",
            names.join(", ")
        ),
    };
    Err(OpenError {
        path: path.to_path_buf(),
        kind: OpenErrorKind::NotOneBag(why),
    })
}

fn open_bag(
    path: &Path,
    options: &OpenOptions,
    progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<CloudSource, OpenError> {
    let fail = |kind: OpenErrorKind| OpenError {
        path: path.to_path_buf(),
        kind,
    };
    let bag = Ros2Bag::open(path, options.topic.as_deref()).map_err(|e| fail(e.into()))?;
    match bag.kind {
        TopicKind::PointCloud2 => {
            let clouds = BagClouds::index(bag, progress).map_err(|e| fail(e.into()))?;
            Ok(CloudSource::BagClouds {
                path: path.to_path_buf(),
                clouds: Box::new(clouds),
            })
        }
        TopicKind::Packets(kind) => {
            let (file, spool, packets) = bag.spool_packets(progress).map_err(|e| fail(e.into()))?;
            let mut reader = PcapReader::new(BufReader::with_capacity(1 << 16, file))
                .map_err(|e| fail(IndexError::from(e).into()))?;
            let origin = BagOrigin {
                topic: bag.topic.clone(),
                packets,
                notes: bag.notes.clone(),
                _spool: spool,
            };
            match kind {
                PacketMessage::Velodyne => {
                    let mut index = build_index(&mut reader, &options.index, progress)
                        .map_err(|e| fail(e.into()))?;
                    index.warnings.splice(0..0, origin.notes.iter().cloned());
                    Ok(CloudSource::Velodyne {
                        path: path.to_path_buf(),
                        format: Format::Ros2Bag,
                        capture: Box::new(VelodyneCapture {
                            reader,
                            index,
                            bag: Some(origin),
                        }),
                    })
                }
                PacketMessage::Ouster => {
                    let (metadata_path, metadata) = match &options.ouster_metadata {
                        Some(given) => (
                            given.clone(),
                            OusterMetadata::load(given)
                                .map_err(|e| fail(IndexError::Sensor(e.to_string()).into()))?,
                        ),
                        None => {
                            let Some((text, topic)) =
                                bag.ouster_metadata_text().map_err(|e| fail(e.into()))?
                            else {
                                return Err(fail(
                                    IndexError::Sensor(format!(
                                        "topic {} holds Ouster packets, and the bag has no metadata topic: give the sensor's metadata JSON with --metadata",
                                        origin.topic.name
                                    ))
                                    .into(),
                                ));
                            };
                            let name = format!("{} (topic {topic})", path.display());
                            (
                                PathBuf::from(&name),
                                OusterMetadata::parse(&text, &name)
                                    .map_err(|e| fail(IndexError::Sensor(e.to_string()).into()))?,
                            )
                        }
                    };
                    // The spool sends every packet to Ouster's default port, whatever the
                    // sensor was set to.
                    let spooled = crate::velodyne::DataSource {
                        src_ip: None,
                        port: Some(7502),
                    };
                    let mut index = build_ouster_index(&mut reader, metadata, spooled, progress)
                        .map_err(|e| fail(e.into()))?;
                    index.warnings.splice(0..0, origin.notes.iter().cloned());
                    let lut = XyzLut::new(&index.metadata);
                    Ok(CloudSource::Ouster {
                        path: path.to_path_buf(),
                        format: Format::Ros2Bag,
                        capture: Box::new(OusterCapture {
                            reader,
                            index,
                            metadata_path,
                            lut,
                            bag: Some(origin),
                        }),
                    })
                }
                PacketMessage::Pandar => {
                    let Some(model) = sniff_hesai(&mut reader).map_err(|e| fail(e.into()))? else {
                        return Err(fail(
                            IndexError::NoData(format!(
                                "topic {} holds no packets of a Hesai model tiepoint decodes (Pandar40P, Pandar64, PandarXT32, PandarXT16, PandarQT64, PandarQT128)",
                                origin.topic.name
                            ))
                            .into(),
                        ));
                    };
                    open_hesai(
                        path,
                        Format::Ros2Bag,
                        reader,
                        model,
                        options,
                        Some(origin),
                        progress,
                    )
                }
            }
        }
    }
}

/// Indexes a Hesai capture and loads its angle table (the one given, else the model's).
fn open_hesai(
    path: &Path,
    format: Format,
    mut reader: PcapReader<BufReader<File>>,
    model: HesaiModel,
    options: &OpenOptions,
    bag: Option<BagOrigin>,
    progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
) -> Result<CloudSource, OpenError> {
    let fail = |kind: OpenErrorKind| OpenError {
        path: path.to_path_buf(),
        kind,
    };
    let (table, name) = match &options.hesai_calibration {
        Some(p) => {
            let text = std::fs::read_to_string(p).map_err(|e| {
                fail(
                    IndexError::Sensor(format!(
                        "cannot read the Hesai angle table {}: {e}",
                        p.display()
                    ))
                    .into(),
                )
            })?;
            let t = HesaiCalibration::parse(&text, &p.display().to_string())
                .map_err(|e| fail(IndexError::Sensor(e.to_string()).into()))?;
            (t, p.display().to_string())
        }
        None => (
            HesaiCalibration::builtin(model),
            format!("built in (nebula's {}.csv)", model.name()),
        ),
    };
    let angles = HesaiAngles::new(model, &table).map_err(|e| fail(e.into()))?;
    let mut index = build_hesai_index(
        &mut reader,
        model,
        options.index.source,
        options.decode.min_range_m,
        progress,
    )
    .map_err(|e| fail(e.into()))?;
    if let Some(b) = &bag {
        index.warnings.splice(0..0, b.notes.iter().cloned());
    }
    Ok(CloudSource::Hesai {
        path: path.to_path_buf(),
        format,
        capture: Box::new(HesaiCapture {
            reader,
            index,
            table: name,
            angles,
            bag,
        }),
    })
}

/// The `.json` beside a capture with the capture's stem (how ouster-sdk saves a recording).
pub fn sibling_json(capture: &Path) -> PathBuf {
    capture.with_extension("json")
}

/// The Ouster metadata to read a capture with: the one given (errors are errors), else the
/// sibling `.json` if it is Ouster metadata; `None` for a capture of another sensor.
fn ouster_metadata(
    capture: &Path,
    options: &OpenOptions,
) -> Result<Option<(PathBuf, OusterMetadata)>, OpenError> {
    let fail = |e: String| OpenError {
        path: capture.to_path_buf(),
        kind: IndexError::Sensor(e).into(),
    };
    if let Some(given) = &options.ouster_metadata {
        let m = OusterMetadata::load(given).map_err(|e| fail(e.to_string()))?;
        return Ok(Some((given.clone(), m)));
    }
    let sibling = sibling_json(capture);
    let Ok(text) = std::fs::read_to_string(&sibling) else {
        return Ok(None);
    };
    if !OusterMetadata::looks_like(&text) {
        return Ok(None);
    }
    let m = OusterMetadata::parse(&text, &sibling.display().to_string())
        .map_err(|e| fail(e.to_string()))?;
    Ok(Some((sibling, m)))
}

fn read_up_to(r: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut n = 0;
    while n < buf.len() {
        match r.read(&mut buf[n..])? {
            0 => break,
            k => n += k,
        }
    }
    Ok(n)
}
