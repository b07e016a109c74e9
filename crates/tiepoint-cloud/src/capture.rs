//! What every capture kind gives, whatever its maker: frames, their metadata, times and
//! point counts, what indexing noticed, and each frame decoded on demand. Velodyne, Ouster
//! and Hesai captures (pcap, pcapng or a bag's packet topic) and a bag's point-cloud topic
//! implement it; [`crate::CloudSource`] hands out any of them as a `dyn Capture`, so code
//! that reads frames never matches on the maker.
//!
//! A new capture kind implements this trait in its own folder (as `velodyne/`, `ouster/`,
//! `hesai/`) and gets its arm in `open.rs`' `CloudSource` and its sniffing in `open_path`.

use crate::bag::BagError;
use crate::cloud::{FrameMeta, PointCloud};
use crate::indexing::IndexError;
use crate::sync::FrameClock;
use crate::velodyne::DecodeOptions;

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

/// The [`Capture`] methods a packet capture answers from its index (`self.index`: `frames`
/// with their `points`, `frame_meta`, `frame_clocks`, `warnings`) — the same for every
/// maker, so written once; `kind` and `decode` are each kind's own.
macro_rules! answered_by_the_index {
    () => {
        fn frame_count(&self) -> usize {
            self.index.frames.len()
        }

        fn frame_meta(&self, k: usize) -> $crate::cloud::FrameMeta {
            self.index.frame_meta(k)
        }

        fn frame_points(&self) -> Vec<u32> {
            self.index.frames.iter().map(|f| f.points).collect()
        }

        fn frame_clocks(&self) -> Vec<$crate::sync::FrameClock> {
            self.index.frame_clocks()
        }

        fn warnings(&self) -> &[String] {
            &self.index.warnings
        }
    };
}
pub(crate) use answered_by_the_index;
