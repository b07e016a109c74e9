//! An opened Velodyne capture: its frames, decoded on demand ([`crate::Capture`]).

use std::fs::File;
use std::io::BufReader;

use super::{DecodeOptions, FrameIndex, decode_frame};
use crate::bag::BagOrigin;
use crate::capture::{Capture, CaptureError};
use crate::cloud::PointCloud;
use crate::pcap::PcapReader;

/// An open Velodyne capture: the reader and its frame index.
pub struct VelodyneCapture {
    /// The capture, seekable to any frame.
    pub reader: PcapReader<BufReader<File>>,
    /// Where every frame lies in it.
    pub index: FrameIndex,
    /// The bag topic the packets came from, when they came from a ROS 2 bag.
    pub bag: Option<BagOrigin>,
}

impl Capture for VelodyneCapture {
    fn kind(&self) -> &'static str {
        "Velodyne"
    }

    crate::capture::answered_by_the_index!();

    fn decode(&mut self, k: usize, options: &DecodeOptions) -> Result<PointCloud, CaptureError> {
        Ok(decode_frame(&mut self.reader, &self.index, k, options)?)
    }
}
