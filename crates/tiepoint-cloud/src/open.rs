//! Opens any supported file, choosing the format by its content (the extension only breaks
//! ties), and gives frames on demand: a capture is indexed once and each frame decoded when
//! asked for; other files are one frame.

use std::fs::File;
use std::io::{BufReader, Read};
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::cloud::{FrameMeta, PointCloud};
use crate::formats::{FormatError, csv, las, pcd, ply};
use crate::pcap::{CaptureFormat, PcapReader};
use crate::velodyne::{
    DecodeOptions, FrameIndex, IndexError, IndexOptions, Progress, build_index, decode_frame,
};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    Pcap,
    Pcapng,
    Pcd,
    Las,
    Laz,
    Ply,
    Csv,
}

impl Format {
    pub fn name(&self) -> &'static str {
        match self {
            Format::Pcap => "pcap",
            Format::Pcapng => "pcapng",
            Format::Pcd => "pcd",
            Format::Las => "las",
            Format::Laz => "laz",
            Format::Ply => "ply",
            Format::Csv => "csv",
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum OpenErrorKind {
    #[error("cannot read it: {0}")]
    Io(#[from] std::io::Error),
    #[error("{0}")]
    Capture(#[from] IndexError),
    #[error("{0}")]
    Format(#[from] FormatError),
    #[error(
        "the format is not recognised: expected a pcap/pcapng capture, PCD, LAS/LAZ, PLY, CSV or XYZ file"
    )]
    Unknown,
    #[error("the file is empty")]
    Empty,
}

/// An error opening or reading a file, naming it.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", path.display())]
pub struct OpenError {
    pub path: PathBuf,
    pub kind: OpenErrorKind,
}

#[derive(Clone, Debug, Default)]
pub struct OpenOptions {
    pub index: IndexOptions,
    pub decode: DecodeOptions,
}

pub struct Capture {
    pub reader: PcapReader<BufReader<File>>,
    pub index: FrameIndex,
}

pub enum CloudSource {
    Capture {
        path: PathBuf,
        format: Format,
        capture: Box<Capture>,
    },
    Cloud {
        path: PathBuf,
        format: Format,
        cloud: Box<PointCloud>,
    },
}

impl CloudSource {
    pub fn format(&self) -> Format {
        match self {
            CloudSource::Capture { format, .. } | CloudSource::Cloud { format, .. } => *format,
        }
    }

    pub fn path(&self) -> &Path {
        match self {
            CloudSource::Capture { path, .. } | CloudSource::Cloud { path, .. } => path,
        }
    }

    pub fn frame_count(&self) -> usize {
        match self {
            CloudSource::Capture { capture, .. } => capture.index.frames.len(),
            CloudSource::Cloud { .. } => 1,
        }
    }

    /// Frame `k` (0-based).
    pub fn frame(&mut self, k: usize, options: &DecodeOptions) -> Result<PointCloud, OpenError> {
        match self {
            CloudSource::Capture { path, capture, .. } => {
                let Capture { reader, index } = capture.as_mut();
                decode_frame(reader, index, k, options).map_err(|e| OpenError {
                    path: path.clone(),
                    kind: e.into(),
                })
            }
            CloudSource::Cloud { path, cloud, .. } => {
                if k == 0 {
                    Ok(PointCloud::clone(cloud))
                } else {
                    Err(OpenError {
                        path: path.clone(),
                        kind: IndexError::NoSuchFrame {
                            frame: k,
                            frames: 1,
                        }
                        .into(),
                    })
                }
            }
        }
    }

    pub fn frame_meta(&self, k: usize) -> Option<FrameMeta> {
        match self {
            CloudSource::Capture { capture, .. } => {
                (k < capture.index.frames.len()).then(|| capture.index.frame_meta(k))
            }
            CloudSource::Cloud { cloud, .. } => (k == 0).then(|| cloud.meta.clone()),
        }
    }
}

/// Detects the format from the first bytes (and the extension for LAZ vs LAS and text).
pub fn detect(head: &[u8], path: &Path) -> Option<Format> {
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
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
            let index =
                build_index(&mut reader, &options.index, progress).map_err(|e| fail(e.into()))?;
            Ok(CloudSource::Capture {
                path: path_buf,
                format,
                capture: Box::new(Capture { reader, index }),
            })
        }
        Format::Las | Format::Laz => {
            let cloud = las::read_las(path).map_err(|e| fail(e.into()))?;
            Ok(CloudSource::Cloud {
                path: path_buf,
                format,
                cloud: Box::new(cloud),
            })
        }
        Format::Pcd | Format::Ply | Format::Csv => {
            let bytes = std::fs::read(path).map_err(|e| fail(e.into()))?;
            let cloud = match format {
                Format::Pcd => pcd::read_pcd(&bytes),
                Format::Ply => ply::read_ply(&bytes),
                _ => match std::str::from_utf8(&bytes) {
                    Ok(t) => csv::read_csv(t),
                    Err(e) => Err(FormatError::new(
                        "CSV",
                        crate::formats::Location::Byte(e.valid_up_to() as u64),
                        "the file is not text",
                    )),
                },
            }
            .map_err(|e| fail(e.into()))?;
            Ok(CloudSource::Cloud {
                path: path_buf,
                format,
                cloud: Box::new(cloud),
            })
        }
    }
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
