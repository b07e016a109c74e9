//! Point-cloud input for tiepoint, free of GUI types.
//!
//! Cloud reads and writes points: files, captures and live sensors, decoded into one
//! [`PointCloud`] type in the sensor's LiDAR frame (m). It must not import:
//! - a GUI or GPU toolkit (egui, wgpu): `tiepoint-render` and the app draw clouds,
//! - fitting or georeferencing (`tiepoint-core`): clouds stay in the LiDAR frame here; pairs,
//!   fits and calibrations belong to core.
//!
//! - [`cloud`]: the one point-cloud type the rest of the program uses.
//! - [`pcap`]: classic pcap and pcapng captures, Ethernet/VLAN/IPv4/UDP, and a pcap writer.
//! - [`velodyne`]: VLP-16, VLP-32C and HDL-32E packets, laser tables, NMEA, a frame index
//!   for captures of many gigabytes, and frame decoding.
//! - [`ouster`]: Ouster lidar packets (legacy and profiles), metadata JSON, frame index and
//!   decoding.
//! - [`hesai`]: Hesai Pandar packets, angle tables, frame index and decoding.
//! - [`formats`]: PCD, LAS/LAZ, PLY, CSV/XYZ readers and writers, and format detection.
//! - [`bag`]: ROS 2 bags (SQLite or MCAP storage): topics, CDR packet scans and point clouds.
//! - [`open`]: one entry point that opens any supported file by content.
//! - [`live`]: a sensor's packets received live, a capture replayed, a GNSS rover's NMEA.
//! - [`background`]: static background against moving objects over several frames.
//! - [`time`]: calendar arithmetic for capture times (UTC).

#![warn(missing_docs)]

pub mod background;
pub mod bag;
pub mod capture;
pub mod choices;
pub mod cloud;
pub mod formats;
pub mod hesai;
pub mod indexing;
pub mod live;
pub mod open;
pub mod ouster;
pub mod pcap;
pub mod sync;
pub mod time;
pub mod velodyne;

pub use capture::{Capture, CaptureError};
pub use choices::{ChoiceError, OpenChoices};
pub use cloud::{FrameMeta, PointCloud, ReturnType};
pub use hesai::HesaiCapture;
pub use indexing::{IndexError, Progress, RecordScan};
pub use open::{
    ChunkReader, CloudSource, CloudStats, DEFAULT_CHUNK, Decimation, Format, FrameChunks,
    OpenError, OpenOptions, open_path,
};
pub use ouster::OusterCapture;
pub use velodyne::VelodyneCapture;
