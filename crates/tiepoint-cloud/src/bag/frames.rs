//! A bag's point-cloud topic as a capture ([`crate::Capture`]): one frame per message.

use super::BagClouds;
use crate::capture::{Capture, CaptureError};
use crate::cloud::{FrameMeta, PointCloud};
use crate::sync::FrameClock;
use crate::velodyne::DecodeOptions;

impl Capture for BagClouds {
    fn kind(&self) -> &'static str {
        "ROS 2 PointCloud2"
    }

    fn frame_count(&self) -> usize {
        self.frames.len()
    }

    fn frame_meta(&self, k: usize) -> FrameMeta {
        BagClouds::frame_meta(self, k)
    }

    fn frame_points(&self) -> Vec<u32> {
        self.frames
            .iter()
            .map(|f| f.points.min(u64::from(u32::MAX)) as u32)
            .collect()
    }

    fn frame_clocks(&self) -> Vec<FrameClock> {
        BagClouds::frame_clocks(self)
    }

    fn warnings(&self) -> &[String] {
        &self.bag.notes
    }

    fn decode(&mut self, k: usize, _options: &DecodeOptions) -> Result<PointCloud, CaptureError> {
        Ok(self.frame(k)?)
    }
}
