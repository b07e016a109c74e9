//! What every capture kind's index shares: the one pass over the capture's records
//! ([`RecordScan`]), its progress, and why indexing (or finding a frame) failed. Kept apart
//! from the kinds (`velodyne/`, `ouster/`, `hesai/`) and from the [`crate::Capture`] trait,
//! which all use it.

use std::io::{Read, Seek};
use std::ops::ControlFlow;

use serde::Serialize;

use crate::pcap::{PcapError, PcapReader, Record};
use crate::velodyne::TableMismatch;

/// How far indexing a capture has got.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Progress {
    /// Bytes of the capture read.
    pub bytes_done: u64,
    /// Size of the capture, bytes.
    pub bytes_total: u64,
    /// Frames found so far.
    pub frames: usize,
}

/// Why a capture could not be indexed (or a frame not found in it).
#[derive(Debug, thiserror::Error)]
pub enum IndexError {
    /// The capture file itself is unreadable (not pcap, damaged header).
    #[error(transparent)]
    Pcap(#[from] PcapError),
    /// Reading the capture failed.
    #[error("cannot read the capture: {0}")]
    Io(#[from] std::io::Error),
    /// No Velodyne data packet in the capture; the text says what was read instead.
    #[error("the capture holds no Velodyne data packets (1206-byte UDP payloads); {0}")]
    NoData(String),
    /// The model could not be detected; give it in [`crate::velodyne::IndexOptions::model`].
    #[error(
        "the sensor model cannot be told from product byte {product:#04x} and a packet period of {period} µs; give the model explicitly"
    )]
    UnknownModel {
        /// The packets' product byte (1205).
        product: u8,
        /// The median packet period, µs, or "unknown".
        period: String,
    },
    /// The packets' return-mode byte (1204) is none of 0x37, 0x38, 0x39.
    #[error("return mode byte {0:#04x} is unknown (expected 0x37 strongest, 0x38 last, 0x39 dual)")]
    UnknownReturnMode(u8),
    /// A frame number past the end of the index.
    #[error("frame {frame} does not exist: the capture has {frames} frames (0..{})", frames.saturating_sub(1))]
    NoSuchFrame {
        /// The frame asked for.
        frame: usize,
        /// Frames in the capture.
        frames: usize,
    },
    /// The laser table given does not fit the capture's sensor.
    #[error(transparent)]
    Table(#[from] TableMismatch),
    /// A capture its sensor's description does not fit (Ouster metadata, a Hesai angle
    /// table), or a description that cannot be used.
    #[error("{0}")]
    Sensor(String),
    /// The progress callback returned `Break`.
    #[error("indexing was cancelled")]
    Cancelled,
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
