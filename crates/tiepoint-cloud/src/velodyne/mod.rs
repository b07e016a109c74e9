//! Velodyne VLP-16, VLP-32C and HDL-32E: packets, laser tables, NMEA from position packets,
//! a frame index over a capture, and frame decoding.
//!
//! Facts used (checked against real captures): data packets are 1206 bytes, 12 blocks of
//! (0xFFEE, azimuth in 0.01°, 32 × (distance, reflectivity)), then a µs-past-the-hour
//! timestamp, the return-mode byte and the product byte. Distances are 4 mm units on the
//! VLP-32C and 2 mm on the others. Position packets are 512 bytes with NMEA at byte 206.
//!
//! Coordinates: by default the Velodyne manual's frame, as VeloView and the dissertation use
//! it: +y away from the cable (azimuth 0°), +x to its right seen from above, +z up:
//! x = R·cosω·sin α, y = R·cosω·cos α, z = R·sinω. [`Convention::Ros`] gives the ROS frame
//! (+x forward, REP 103): x = R·cosω·cos α, y = −R·cosω·sin α — the Velodyne frame turned by
//! −90° about z.

mod decode;
mod frames;
pub(crate) mod index;
mod nmea;
pub(crate) mod packet;
mod tables;

pub use decode::{Convention, DecodeOptions, FrameDecoder, decode_frame};
pub use frames::VelodyneCapture;
pub use index::{
    DataSource, FrameEntry, FrameIndex, GpsFix, IndexOptions, absolute_time_us, build_index,
};
pub use nmea::{GgaFix, GstFix, NmeaError, NmeaSentence, RmcFix, parse_nmea};
pub use packet::{DATA_PACKET_BYTES, DataPacket, POSITION_PACKET_BYTES, PositionPacket, PpsStatus};
pub use tables::{LaserTable, TableError, TableMismatch};

use serde::Serialize;

/// The Velodyne sensors whose packets tiepoint decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum SensorModel {
    /// VLP-16 (Puck): 16 lasers, ±15°.
    #[serde(rename = "VLP-16")]
    Vlp16,
    /// VLP-32C (Ultra Puck): 32 lasers, −25° to +15°.
    #[serde(rename = "VLP-32C")]
    Vlp32c,
    /// HDL-32E: 32 lasers, −30.67° to +10.67°.
    #[serde(rename = "HDL-32E")]
    Hdl32e,
}

impl SensorModel {
    /// Every supported model.
    pub const ALL: [SensorModel; 3] =
        [SensorModel::Vlp16, SensorModel::Vlp32c, SensorModel::Hdl32e];

    /// The model's name as Velodyne writes it, e.g. "VLP-32C".
    pub fn name(&self) -> &'static str {
        match self {
            SensorModel::Vlp16 => "VLP-16",
            SensorModel::Vlp32c => "VLP-32C",
            SensorModel::Hdl32e => "HDL-32E",
        }
    }

    /// A model from a name, ignoring case and punctuation ("vlp-16", "puck", "hdl32").
    pub fn parse(s: &str) -> Option<Self> {
        let k: String = s
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect::<String>()
            .to_ascii_lowercase();
        match k.as_str() {
            "vlp16" | "puck" => Some(Self::Vlp16),
            "vlp32c" | "vlp32" => Some(Self::Vlp32c),
            "hdl32e" | "hdl32" => Some(Self::Hdl32e),
            _ => None,
        }
    }

    /// Distance unit of the data packets, metres.
    pub fn distance_unit_m(&self) -> f64 {
        match self {
            SensorModel::Vlp32c => 0.004,
            _ => 0.002,
        }
    }

    /// Time between two firing sequences a block covers, µs (VLP-16: a block holds two).
    pub fn block_period_us(&self) -> f64 {
        match self {
            SensorModel::Vlp16 => 110.592,
            SensorModel::Vlp32c => 55.296,
            SensorModel::Hdl32e => 46.08,
        }
    }

    /// Firing time of data slot `j` after the start of its block, µs.
    pub fn slot_offset_us(&self, j: usize) -> f64 {
        match self {
            SensorModel::Vlp16 => 55.296 * (j / 16) as f64 + 2.304 * (j % 16) as f64,
            SensorModel::Vlp32c => 2.304 * (j / 2) as f64,
            SensorModel::Hdl32e => 1.152 * j as f64,
        }
    }

    /// The laser a data slot belongs to.
    pub fn laser_of_slot(&self, j: usize) -> usize {
        match self {
            SensorModel::Vlp16 => j % 16,
            _ => j,
        }
    }

    /// Lasers of the sensor: 16 or 32.
    pub fn lasers(&self) -> usize {
        match self {
            SensorModel::Vlp16 => 16,
            _ => 32,
        }
    }

    /// Device-clock time between packets, µs (12 blocks, or 6 firings in dual mode).
    pub fn packet_period_us(&self, mode: ReturnMode) -> f64 {
        let firings = if mode == ReturnMode::Dual { 6.0 } else { 12.0 };
        firings * self.block_period_us()
    }

    /// Model from the product byte and the measured packet period. The byte alone is not
    /// enough: old VLP-16 firmware reports 0x21, the HDL-32E's.
    pub fn detect(product: u8, period_us: Option<f64>, mode: ReturnMode) -> Option<Self> {
        let by_period = period_us.and_then(|p| {
            Self::ALL
                .into_iter()
                .map(|m| {
                    (
                        m,
                        (m.packet_period_us(mode) - p).abs() / m.packet_period_us(mode),
                    )
                })
                .filter(|(_, rel)| *rel < 0.1)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map(|(m, _)| m)
        });
        match product {
            0x28 => Some(Self::Vlp32c),
            0x22 | 0x24 => Some(Self::Vlp16),
            // 0x21: HDL-32E, or a VLP-16 on old firmware: the period decides.
            0x21 => match by_period {
                Some(Self::Vlp16) => Some(Self::Vlp16),
                Some(Self::Hdl32e) | None => Some(Self::Hdl32e),
                Some(Self::Vlp32c) => Some(Self::Vlp16), // 663 µs with 0x21: a dual VLP-16
            },
            _ => by_period,
        }
    }
}

/// Which returns the sensor reports (data packet byte 1204).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ReturnMode {
    /// The strongest return of each firing (0x37).
    Strongest,
    /// The last return of each firing (0x38).
    Last,
    /// Strongest and last, in block pairs (0x39).
    Dual,
}

impl ReturnMode {
    /// The mode of a return-mode byte; `None` for an unknown one.
    pub fn from_byte(b: u8) -> Option<Self> {
        match b {
            0x37 => Some(Self::Strongest),
            0x38 => Some(Self::Last),
            0x39 => Some(Self::Dual),
            _ => None,
        }
    }

    /// "strongest", "last" or "dual".
    pub fn name(&self) -> &'static str {
        match self {
            ReturnMode::Strongest => "strongest",
            ReturnMode::Last => "last",
            ReturnMode::Dual => "dual",
        }
    }
}
