//! Ouster lidar packets: the legacy layout and the configurable profiles of firmware 2.2+.
//!
//! Facts used (Ouster's sensor documentation, "Lidar data format", checked byte for byte
//! against ouster-sdk 1.0.1's digests of the real captures in `tests/fixtures/ouster`):
//! - Legacy: no packet header; each column is a 16-byte header (timestamp u64 ns,
//!   measurement id u16, frame id u16, encoder count u32), one 12-byte channel block per
//!   pixel (range: low 20 bits of a u32, mm; reflectivity u8 at 4; signal u16 at 6; near-IR
//!   u16 at 8), and a u32 status (0xFFFFFFFF: valid).
//! - Profiles: a 32-byte packet header (packet type u16, frame id u16 at 2, initialisation id
//!   u24 at 4, serial u40 at 7), columns of a 12-byte header (timestamp u64, measurement id
//!   u16, status u16 whose bit 0 says valid) and channel blocks, then a 32-byte footer.
//!   `RNG19_RFL8_SIG16_NIR16`: 12 bytes (range low 19 bits, mm; reflectivity u8 at 4; signal
//!   u16 at 6; near-IR u16 at 8). `RNG19_RFL8_SIG16_NIR16_DUAL`: 16 bytes (range at 0,
//!   reflectivity at 3, second range at 4, its reflectivity at 7, signals at 8 and 10, near-IR
//!   at 12). `RNG15_RFL8_NIR8`: 4 bytes (range low 15 bits in 8 mm units, reflectivity u8 at
//!   2, near-IR u8 at 3 in units of 16).

use serde::Serialize;

/// The layout of an Ouster sensor's lidar packets.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum Profile {
    /// Firmware before 2.2, or `LEGACY` configured.
    #[serde(rename = "LEGACY")]
    Legacy,
    /// `RNG19_RFL8_SIG16_NIR16`: single return.
    #[serde(rename = "RNG19_RFL8_SIG16_NIR16")]
    SingleReturn,
    /// `RNG19_RFL8_SIG16_NIR16_DUAL`: the strongest and the second strongest return.
    #[serde(rename = "RNG19_RFL8_SIG16_NIR16_DUAL")]
    DualReturn,
    /// `RNG15_RFL8_NIR8`: the low-bandwidth single return.
    #[serde(rename = "RNG15_RFL8_NIR8")]
    LowDataRate,
}

impl Profile {
    /// The profile of a metadata name (`udp_profile_lidar`).
    pub fn parse(name: &str) -> Option<Self> {
        match name.trim() {
            "LEGACY" => Some(Self::Legacy),
            "RNG19_RFL8_SIG16_NIR16" => Some(Self::SingleReturn),
            "RNG19_RFL8_SIG16_NIR16_DUAL" => Some(Self::DualReturn),
            "RNG15_RFL8_NIR8" => Some(Self::LowDataRate),
            _ => None,
        }
    }

    /// The name the sensor and its metadata use.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Legacy => "LEGACY",
            Self::SingleReturn => "RNG19_RFL8_SIG16_NIR16",
            Self::DualReturn => "RNG19_RFL8_SIG16_NIR16_DUAL",
            Self::LowDataRate => "RNG15_RFL8_NIR8",
        }
    }

    /// Returns per pixel: 2 for the dual profile.
    pub fn returns(&self) -> usize {
        if *self == Self::DualReturn { 2 } else { 1 }
    }

    fn packet_header(&self) -> usize {
        if *self == Self::Legacy { 0 } else { 32 }
    }

    fn packet_footer(&self) -> usize {
        self.packet_header()
    }

    fn column_header(&self) -> usize {
        if *self == Self::Legacy { 16 } else { 12 }
    }

    fn column_footer(&self) -> usize {
        if *self == Self::Legacy { 4 } else { 0 }
    }

    fn channel_bytes(&self) -> usize {
        match self {
            Self::Legacy | Self::SingleReturn => 12,
            Self::DualReturn => 16,
            Self::LowDataRate => 4,
        }
    }

    fn column_bytes(&self, pixels: usize) -> usize {
        self.column_header() + pixels * self.channel_bytes() + self.column_footer()
    }

    /// Bytes of a lidar packet with `pixels` per column and `columns` per packet.
    pub fn packet_bytes(&self, pixels: usize, columns: usize) -> usize {
        self.packet_header() + columns * self.column_bytes(pixels) + self.packet_footer()
    }
}

/// Where return `r`'s range and reflectivity lie in a channel block: the decoder's inner
/// loop reads them with these constants instead of matching the profile per pixel.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReturnLayout {
    /// Bytes of a channel block.
    pub stride: usize,
    /// Offset of the u32 that holds the range.
    pub range_at: usize,
    /// Bits of that u32 that are the range.
    pub range_mask: u32,
    /// Left shift to mm (3 for the low-rate profile's 8 mm units).
    pub range_shift: u32,
    /// Offset of the reflectivity byte.
    pub reflectivity_at: usize,
}

impl Profile {
    /// The layout of return `r` (0, or 1 in the dual profile).
    pub fn return_layout(&self, r: usize) -> ReturnLayout {
        let stride = self.channel_bytes();
        match (self, r) {
            (Profile::Legacy, _) => ReturnLayout {
                stride,
                range_at: 0,
                range_mask: 0x000f_ffff,
                range_shift: 0,
                reflectivity_at: 4,
            },
            (Profile::SingleReturn, _) => ReturnLayout {
                stride,
                range_at: 0,
                range_mask: 0x0007_ffff,
                range_shift: 0,
                reflectivity_at: 4,
            },
            (Profile::DualReturn, 0) => ReturnLayout {
                stride,
                range_at: 0,
                range_mask: 0x0007_ffff,
                range_shift: 0,
                reflectivity_at: 3,
            },
            (Profile::DualReturn, _) => ReturnLayout {
                stride,
                range_at: 4,
                range_mask: 0x0007_ffff,
                range_shift: 0,
                reflectivity_at: 7,
            },
            (Profile::LowDataRate, _) => ReturnLayout {
                stride,
                range_at: 0,
                range_mask: 0x7fff,
                range_shift: 3,
                reflectivity_at: 2,
            },
        }
    }
}

/// One return of a pixel, as the packet gives it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Return {
    /// Range, mm (0: no return).
    pub range_mm: u32,
    /// Calibrated reflectivity, 0–255.
    pub reflectivity: u8,
    /// Signal photons (0 where the profile has none).
    pub signal: u16,
}

/// A lidar packet of a known layout, borrowed from the capture.
#[derive(Clone, Copy, Debug)]
pub struct LidarPacket<'a> {
    data: &'a [u8],
    profile: Profile,
    pixels: usize,
    columns: usize,
}

fn u16_at(d: &[u8], o: usize) -> u16 {
    u16::from_le_bytes([d[o], d[o + 1]])
}

fn u32_at(d: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([d[o], d[o + 1], d[o + 2], d[o + 3]])
}

fn u64_at(d: &[u8], o: usize) -> u64 {
    u64::from_le_bytes(std::array::from_fn(|i| d[o + i]))
}

impl<'a> LidarPacket<'a> {
    /// A view of `data` when its length is this layout's; `None` otherwise.
    pub fn parse(data: &'a [u8], profile: Profile, pixels: usize, columns: usize) -> Option<Self> {
        (data.len() == profile.packet_bytes(pixels, columns)).then_some(Self {
            data,
            profile,
            pixels,
            columns,
        })
    }

    /// Columns in the packet.
    pub fn columns(&self) -> usize {
        self.columns
    }

    /// Pixels (beams) per column.
    pub fn pixels(&self) -> usize {
        self.pixels
    }

    /// The frame the packet belongs to (the first column's, in the legacy layout).
    pub fn frame_id(&self) -> u16 {
        match self.profile {
            Profile::Legacy => u16_at(self.data, 10),
            _ => u16_at(self.data, 2),
        }
    }

    /// The sensor's initialisation id (non-legacy profiles).
    pub fn initialization_id(&self) -> Option<u32> {
        (self.profile != Profile::Legacy).then(|| u32_at(self.data, 4) & 0x00ff_ffff)
    }

    /// The packet type field (non-legacy: 1 for lidar data).
    pub fn packet_type(&self) -> Option<u16> {
        (self.profile != Profile::Legacy).then(|| u16_at(self.data, 0))
    }

    fn column_start(&self, c: usize) -> usize {
        self.profile.packet_header() + c * self.profile.column_bytes(self.pixels)
    }

    /// Column `c`'s timestamp, ns on the sensor's clock.
    pub fn timestamp_ns(&self, c: usize) -> u64 {
        u64_at(self.data, self.column_start(c))
    }

    /// Column `c`'s measurement id: its column within the frame.
    pub fn measurement_id(&self, c: usize) -> u16 {
        u16_at(self.data, self.column_start(c) + 8)
    }

    /// Column `c`'s status as the sensor sends it (legacy u32 block status, else u16).
    pub fn status(&self, c: usize) -> u32 {
        let s = self.column_start(c);
        match self.profile {
            Profile::Legacy => u32_at(self.data, s + self.profile.column_bytes(self.pixels) - 4),
            _ => u32::from(u16_at(self.data, s + 10)),
        }
    }

    /// Whether column `c` holds measurements.
    pub fn column_valid(&self, c: usize) -> bool {
        match self.profile {
            Profile::Legacy => self.status(c) == 0xffff_ffff,
            _ => self.status(c) & 1 == 1,
        }
    }

    /// Return `r` (0, or 1 in the dual profile) of pixel `p` in column `c`.
    #[inline]
    pub fn pixel(&self, c: usize, p: usize, r: usize) -> Return {
        let o =
            self.column_start(c) + self.profile.column_header() + p * self.profile.channel_bytes();
        let d = self.data;
        match (self.profile, r) {
            (Profile::Legacy, _) => Return {
                range_mm: u32_at(d, o) & 0x000f_ffff,
                reflectivity: d[o + 4],
                signal: u16_at(d, o + 6),
            },
            (Profile::SingleReturn, _) => Return {
                range_mm: u32_at(d, o) & 0x0007_ffff,
                reflectivity: d[o + 4],
                signal: u16_at(d, o + 6),
            },
            (Profile::DualReturn, 0) => Return {
                range_mm: u32_at(d, o) & 0x0007_ffff,
                reflectivity: d[o + 3],
                signal: u16_at(d, o + 8),
            },
            (Profile::DualReturn, _) => Return {
                range_mm: u32_at(d, o + 4) & 0x0007_ffff,
                reflectivity: d[o + 7],
                signal: u16_at(d, o + 10),
            },
            (Profile::LowDataRate, _) => Return {
                range_mm: u32::from(u16_at(d, o) & 0x7fff) << 3,
                reflectivity: d[o + 2],
                signal: 0,
            },
        }
    }

    /// Column `c`'s channel blocks, one per pixel.
    pub fn channels(&self, c: usize) -> &'a [u8] {
        let o = self.column_start(c) + self.profile.column_header();
        &self.data[o..o + self.pixels * self.profile.channel_bytes()]
    }

    /// Pixel `p`'s near-infrared (ambient) level in column `c`.
    pub fn near_ir(&self, c: usize, p: usize) -> u16 {
        let o =
            self.column_start(c) + self.profile.column_header() + p * self.profile.channel_bytes();
        match self.profile {
            Profile::Legacy | Profile::SingleReturn => u16_at(self.data, o + 8),
            Profile::DualReturn => u16_at(self.data, o + 12),
            Profile::LowDataRate => u16::from(self.data[o + 3]) << 4,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packet_sizes_are_the_documented_ones() {
        // OS-1-32 legacy: 6464 bytes; OS-2-128 single: 24832; dual 32 beams and low-rate
        // 128 beams both 8448 (so the size alone cannot tell them apart: the metadata does).
        assert_eq!(Profile::Legacy.packet_bytes(32, 16), 6464);
        assert_eq!(Profile::SingleReturn.packet_bytes(128, 16), 24832);
        assert_eq!(Profile::DualReturn.packet_bytes(32, 16), 8448);
        assert_eq!(Profile::LowDataRate.packet_bytes(128, 16), 8448);
    }

    #[test]
    fn a_low_rate_pixel_is_scaled_to_mm() {
        let mut d = vec![0u8; Profile::LowDataRate.packet_bytes(2, 1)];
        d[2] = 7; // frame id
        d[32 + 10] = 1; // status: valid
        let o = 32 + 12 + 4; // second pixel
        d[o..o + 2].copy_from_slice(&(0x8000u16 | 1234).to_le_bytes());
        d[o + 2] = 99;
        d[o + 3] = 3;
        let p = LidarPacket::parse(&d, Profile::LowDataRate, 2, 1).unwrap();
        assert_eq!(p.frame_id(), 7);
        assert!(p.column_valid(0));
        assert_eq!(p.pixel(0, 1, 0).range_mm, 1234 * 8);
        assert_eq!(p.pixel(0, 1, 0).reflectivity, 99);
        assert_eq!(p.near_ir(0, 1), 48);
        assert!(LidarPacket::parse(&d[1..], Profile::LowDataRate, 2, 1).is_none());
    }
}
