//! The two packet kinds, parsed without copying.

use super::ReturnMode;

/// UDP payload size of a data packet, bytes.
pub const DATA_PACKET_BYTES: usize = 1206;
/// UDP payload size of a position (GPS) packet, bytes.
pub const POSITION_PACKET_BYTES: usize = 512;
pub const BLOCKS: usize = 12;
pub const SLOTS: usize = 32;
const BLOCK_BYTES: usize = 100;

/// A 1206-byte data packet.
#[derive(Clone, Copy, Debug)]
pub struct DataPacket<'a> {
    bytes: &'a [u8],
}

impl<'a> DataPacket<'a> {
    /// `None` unless the payload is 1206 bytes and block 0 has the 0xFFEE flag.
    pub fn parse(payload: &'a [u8]) -> Option<Self> {
        (payload.len() == DATA_PACKET_BYTES && payload[0] == 0xff && payload[1] == 0xee)
            .then_some(Self { bytes: payload })
    }

    /// Whether this is a data packet as a sensor sends it: a known return mode and its
    /// blocks flagged 0xFFEE (all but a damaged one or two, which the decoder skips). Random
    /// bytes of the right size practically never are.
    pub fn is_well_formed(&self) -> bool {
        (0..BLOCKS).filter(|&i| self.block_valid(i)).count() >= BLOCKS - 2
            && self.return_mode().is_some()
    }

    /// Whether block `i` carries the 0xFFEE upper-block flag (a corrupt block does not).
    pub fn block_valid(&self, i: usize) -> bool {
        let b = i * BLOCK_BYTES;
        self.bytes[b] == 0xff && self.bytes[b + 1] == 0xee
    }

    /// Block azimuth in hundredths of a degree (0..35999 when valid).
    pub fn azimuth_cdeg(&self, i: usize) -> u16 {
        let b = i * BLOCK_BYTES + 2;
        u16::from_le_bytes([self.bytes[b], self.bytes[b + 1]])
    }

    /// Raw distance (units of the model's resolution) and reflectivity of slot `j` in block `i`.
    pub fn channel(&self, i: usize, j: usize) -> (u16, u8) {
        let b = i * BLOCK_BYTES + 4 + j * 3;
        (
            u16::from_le_bytes([self.bytes[b], self.bytes[b + 1]]),
            self.bytes[b + 2],
        )
    }

    /// The 32 channels of block `i` (3 bytes each: distance, little-endian, and
    /// reflectivity), for reads without a bounds check per slot.
    pub fn channels(&self, i: usize) -> &'a [u8; 3 * SLOTS] {
        let b = i * BLOCK_BYTES + 4;
        self.bytes[b..b + 3 * SLOTS]
            .try_into()
            .expect("a block holds 32 channels")
    }

    /// µs past the top of the hour of the first firing.
    pub fn timestamp_us(&self) -> u32 {
        u32::from_le_bytes([
            self.bytes[1200],
            self.bytes[1201],
            self.bytes[1202],
            self.bytes[1203],
        ])
    }

    /// The raw return-mode byte (1204).
    pub fn return_mode_byte(&self) -> u8 {
        self.bytes[1204]
    }

    /// The return mode; `None` for an unknown byte.
    pub fn return_mode(&self) -> Option<ReturnMode> {
        ReturnMode::from_byte(self.bytes[1204])
    }

    /// The product (model) byte (1205): 0x21 HDL-32E, 0x22 VLP-16, 0x28 VLP-32C, ….
    pub fn product_byte(&self) -> u8 {
        self.bytes[1205]
    }

    /// Non-zero distances in the packet (one count per return).
    pub fn returns(&self) -> u32 {
        let mut n = 0;
        for i in 0..BLOCKS {
            if !self.block_valid(i) {
                continue;
            }
            for j in 0..SLOTS {
                n += u32::from(self.channel(i, j).0 != 0);
            }
        }
        n
    }
}

/// The PPS (pulse per second) lock of a sensor's clock to its GPS.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum PpsStatus {
    /// No PPS signal.
    Absent,
    /// PPS seen, not yet locked.
    Synchronizing,
    /// Locked: the device clock is GPS time.
    Locked,
    /// A status byte the manual calls an error (or unknown).
    Error,
}

/// A 512-byte position (GPS) packet.
#[derive(Clone, Copy, Debug)]
pub struct PositionPacket<'a> {
    bytes: &'a [u8],
}

impl<'a> PositionPacket<'a> {
    /// `None` unless the payload is 512 bytes.
    pub fn parse(payload: &'a [u8]) -> Option<Self> {
        (payload.len() == POSITION_PACKET_BYTES).then_some(Self { bytes: payload })
    }

    /// µs past the top of the hour when the packet was sent (device clock).
    pub fn timestamp_us(&self) -> u32 {
        u32::from_le_bytes([
            self.bytes[198],
            self.bytes[199],
            self.bytes[200],
            self.bytes[201],
        ])
    }

    /// The PPS status byte (202).
    pub fn pps(&self) -> PpsStatus {
        match self.bytes[202] {
            0 => PpsStatus::Absent,
            1 => PpsStatus::Synchronizing,
            2 => PpsStatus::Locked,
            _ => PpsStatus::Error,
        }
    }

    /// The NMEA sentence (ASCII at byte 206, NUL-terminated, at most 128 bytes), if any.
    pub fn nmea(&self) -> Option<&'a str> {
        let raw = &self.bytes[206..(206 + 128).min(self.bytes.len())];
        let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
        let s = std::str::from_utf8(&raw[..end]).ok()?.trim();
        (!s.is_empty()).then_some(s)
    }
}
