//! Ouster OS0/OS1/OS2 captures: the sensor's metadata JSON, lidar packets of the legacy
//! layout and of the `RNG19_RFL8_SIG16_NIR16` (single and dual) and `RNG15_RFL8_NIR8`
//! profiles, a frame index over a pcap, and frame decoding.
//!
//! Points are in the sensor frame as ouster-sdk's `XYZLut(info)` gives them by default
//! (the lidar-to-sensor transform applied, no extrinsics): +x forward (away from the
//! connector), +y left, +z up, origin at the sensor's base plate centre. A frame is the
//! packets of one `frame_id`; per-point time comes from the column timestamps. IMU packets
//! are counted and skipped.

mod capture;
mod frames;
mod metadata;
mod packet;

pub use capture::{
    Clock, OusterFrameEntry, OusterIndex, OusterSplitter, RawFrame, XyzLut, build_ouster_index,
    decode_ouster_frame, raw_ouster_frame,
};
pub use frames::OusterCapture;
pub use metadata::{MetadataError, OusterMetadata};
pub use packet::{LidarPacket, Profile, Return};
