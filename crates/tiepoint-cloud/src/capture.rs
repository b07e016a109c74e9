//! What every capture kind gives, whatever its maker: frames, their metadata, times and
//! point counts, what indexing noticed, and each frame decoded on demand. Velodyne, Ouster
//! and Hesai captures (pcap, pcapng or a bag's packet topic) and a bag's point-cloud topic
//! implement it; [`crate::CloudSource`] hands out any of them as a `dyn Capture`, so code
//! that reads frames never matches on the maker.
//!
//! A new capture kind implements this trait in its own folder (as `velodyne/`, `ouster/`,
//! `hesai/`) and gets its arm in `open.rs`' `CloudSource` and its sniffing in `open_path`.

use std::io::{Read, Seek};
use std::ops::ControlFlow;

use crate::bag::BagError;
use crate::cloud::{FrameMeta, PointCloud};
use crate::pcap::{PcapError, PcapReader, Record};
use crate::sync::FrameClock;
use crate::velodyne::{DecodeOptions, IndexError, Progress};

/// Why a frame of a capture could not be decoded.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The packets could not be read or decoded.
    #[error("{0}")]
    Packets(#[from] IndexError),
    /// The bag holding them could not be read.
    #[error("{0}")]
    Bag(#[from] BagError),
}

/// An indexed capture: its frames, decoded on demand.
pub trait Capture {
    /// The maker, or what the frames are ("Velodyne", "Ouster", "Hesai", "ROS 2 PointCloud2").
    fn kind(&self) -> &'static str;
    /// Frames in capture order.
    fn frame_count(&self) -> usize;
    /// Frame `k`'s metadata (`k` < [`Capture::frame_count`]).
    fn frame_meta(&self, k: usize) -> FrameMeta;
    /// Points per frame, as the index counted them.
    fn frame_points(&self) -> Vec<u32>;
    /// Every frame's times, for synchronising two sensors.
    fn frame_clocks(&self) -> Vec<FrameClock>;
    /// What indexing read past (damage, a cut end, a second sensor).
    fn warnings(&self) -> &[String];
    /// Frame `k` decoded (`k` < [`Capture::frame_count`]).
    fn decode(&mut self, k: usize, options: &DecodeOptions) -> Result<PointCloud, CaptureError>;
}

/// The one pass over a capture's records that every kind's index makes: each record in
/// turn, progress every 4 MiB (and cancel), and the end — the file's, or damage that
/// nothing readable follows — said once in the warnings by [`RecordScan::finish`].
pub struct RecordScan<'r, R> {
    reader: &'r mut PcapReader<R>,
    total: u64,
    last_report: u64,
    ended: Option<String>,
}

/// Progress is reported each time this many more bytes were read.
const REPORT_EVERY_BYTES: u64 = 4 << 20;

impl<'r, R: Read + Seek> RecordScan<'r, R> {
    /// A scan from the reader's position.
    pub fn new(reader: &'r mut PcapReader<R>) -> Self {
        let total = reader.file_len();
        Self {
            reader,
            total,
            last_report: 0,
            ended: None,
        }
    }

    /// The next record; `None` at the end. `frames`: the frames indexed so far, for the
    /// progress report.
    pub fn next(
        &mut self,
        frames: usize,
        progress: &mut dyn FnMut(Progress) -> ControlFlow<()>,
    ) -> Result<Option<Record<'_>>, IndexError> {
        match self.reader.next_record() {
            Ok(Some(rec)) => {
                if rec.offset - self.last_report >= REPORT_EVERY_BYTES {
                    self.last_report = rec.offset;
                    let report = Progress {
                        bytes_done: rec.offset,
                        bytes_total: self.total,
                        frames,
                    };
                    if progress(report).is_break() {
                        return Err(IndexError::Cancelled);
                    }
                }
                Ok(Some(rec))
            }
            Ok(None) => Ok(None),
            Err(PcapError::Truncated { offset }) => {
                self.ended = Some(format!(
                    "the capture ends mid-record at byte {offset} (cut off while recording?); the partial packet is ignored"
                ));
                Ok(None)
            }
            Err(PcapError::Unreadable {
                offset,
                bytes,
                reason,
            }) => {
                self.ended = Some(format!(
                    "byte {offset}: {reason}, and nothing readable follows: the last {bytes} bytes of the capture are ignored"
                ));
                Ok(None)
            }
            Err(e) => Err(e.into()),
        }
    }

    /// What the scan read past: the reader's damage notes, then how the capture ended when
    /// it did not end cleanly.
    pub fn finish(self, warnings: &mut Vec<String>) {
        warnings.extend(self.reader.take_warnings());
        warnings.extend(self.ended);
    }
}
