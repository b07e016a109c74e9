//! An opened Hesai capture: its frames, decoded on demand ([`crate::Capture`]).

use std::fs::File;
use std::io::BufReader;

use super::{HesaiAngles, HesaiIndex, decode_hesai_frame};
use crate::bag::BagOrigin;
use crate::capture::{Capture, CaptureError};
use crate::cloud::PointCloud;
use crate::pcap::PcapReader;
use crate::velodyne::DecodeOptions;

/// An open Hesai capture: the reader, its frame index and the angle table.
pub struct HesaiCapture {
    /// The capture (or a bag's packets spooled to one), seekable to any frame.
    pub reader: PcapReader<BufReader<File>>,
    /// Where every frame lies in it.
    pub index: HesaiIndex,
    /// The angle table's source: a file, or "built in (nebula's PandarXT32.csv)".
    pub table: String,
    /// The table's angles.
    pub angles: HesaiAngles,
    /// The bag topic the packets came from, when they came from a ROS 2 bag.
    pub bag: Option<BagOrigin>,
}

impl Capture for HesaiCapture {
    fn kind(&self) -> &'static str {
        "Hesai"
    }

    crate::capture::answered_by_the_index!();

    fn decode(&mut self, k: usize, options: &DecodeOptions) -> Result<PointCloud, CaptureError> {
        Ok(decode_hesai_frame(
            &mut self.reader,
            &self.index,
            &self.angles,
            k,
            options,
        )?)
    }
}
