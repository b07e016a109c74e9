//! An opened Ouster capture: its frames, decoded on demand ([`crate::Capture`]).

use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;

use super::{OusterIndex, XyzLut, decode_ouster_frame};
use crate::bag::BagOrigin;
use crate::capture::{Capture, CaptureError};
use crate::cloud::PointCloud;
use crate::pcap::PcapReader;
use crate::velodyne::DecodeOptions;

/// An open Ouster capture: the reader, its frame index and the sensor's XYZ table.
pub struct OusterCapture {
    /// The capture, seekable to any frame.
    pub reader: PcapReader<BufReader<File>>,
    /// Where every frame lies in it, and the metadata it was read with.
    pub index: OusterIndex,
    /// The metadata used: its file, or the bag and topic it came from.
    pub metadata_path: PathBuf,
    /// Direction and offset of every pixel.
    pub lut: XyzLut,
    /// The bag topic the packets came from, when they came from a ROS 2 bag.
    pub bag: Option<BagOrigin>,
}

impl Capture for OusterCapture {
    fn kind(&self) -> &'static str {
        "Ouster"
    }

    crate::capture::answered_by_the_index!();

    fn decode(&mut self, k: usize, options: &DecodeOptions) -> Result<PointCloud, CaptureError> {
        Ok(decode_ouster_frame(
            &mut self.reader,
            &self.index,
            &self.lut,
            k,
            options,
        )?)
    }
}
