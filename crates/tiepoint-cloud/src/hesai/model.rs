//! Hesai Pandar packet layouts (Pandar40P, Pandar64, XT32, XT16, QT64, QT128), as Hesai's
//! user manuals give them and tier4/nebula decodes them. All fields are little-endian;
//! offsets count from the start of the UDP payload.
//!
//! | model | header | blocks × (azimuth + channels × unit) | tail: return mode, UTC, µs | size |
//! |---|---|---|---|---|
//! | 40P | none | 10 × (0xFFEE, az, 40 × 3 B) | 1254, 1256 (year − 2000), 1250 | 1262 (+4) |
//! | 64 | 8 B | 6 × (az, 64 × 3 B) | 1186, 1188 (− 2000), 1182 | 1194 (+4) |
//! | XT32 | 12 B | 8 × (az, 32 × 4 B) | 1062, 1065 (− 1900), 1071 | 1080 |
//! | XT16 | 12 B | 8 × (az, 16 × 4 B) | 550, 553, 559 | 568 |
//! | QT64 | 12 B | 4 × (az, 64 × 4 B) | 1060, 1062, 1056 | 1072 |
//! | QT128 | 12 B | 2 × (az, 128 × 4 B), CRC, 17 B safety | 1073, 1076, 1082 | 1095–1127 |
//!
//! A unit is distance (u16, in the header's distance unit: byte 9 of a 12-byte header,
//! byte 5 of the 8-byte one, 4 mm on the 40P) and reflectivity (u8).

use serde::Serialize;

/// The Hesai sensors whose packets tiepoint decodes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize)]
pub enum HesaiModel {
    /// Pandar40P: 40 lasers.
    #[serde(rename = "Pandar40P")]
    Pandar40P,
    /// Pandar64: 64 lasers.
    #[serde(rename = "Pandar64")]
    Pandar64,
    /// PandarXT32 (XT32M): 32 lasers.
    #[serde(rename = "PandarXT32")]
    PandarXT32,
    /// PandarXT16: 16 lasers.
    #[serde(rename = "PandarXT16")]
    PandarXT16,
    /// PandarQT64: 64 lasers, short range, wide field.
    #[serde(rename = "PandarQT64")]
    PandarQT64,
    /// PandarQT128 (C2X): 128 lasers.
    #[serde(rename = "PandarQT128")]
    PandarQT128,
}

/// Where a model's fields are.
#[derive(Clone, Copy, Debug)]
pub struct Layout {
    /// Bytes before the first block.
    pub header: usize,
    /// Blocks per packet.
    pub blocks: usize,
    /// Channels (lasers) per block.
    pub channels: usize,
    /// Bytes of a channel's unit (3 or 4).
    pub unit: usize,
    /// Bytes before a block's azimuth (2 where the block starts with a 0xFFEE flag).
    pub block_flag: usize,
    /// Return-mode byte offset.
    pub return_mode: usize,
    /// UTC date-time (6 bytes: year, month, day, hour, minute, second) offset.
    pub date: usize,
    /// Year base of the date (2000 or 1900).
    pub year_base: i64,
    /// µs timestamp (u32) offset.
    pub micros: usize,
    /// Shortest packet of the model.
    pub min_bytes: usize,
    /// Longest packet of the model (optional trailing fields).
    pub max_bytes: usize,
    /// Returns outside this range are left out, m (the sensor's range; the QT128's from
    /// 0.3 m, as nebula's configuration of it).
    pub range_m: (f64, f64),
}

impl HesaiModel {
    /// Every supported model.
    pub const ALL: [HesaiModel; 6] = [
        HesaiModel::Pandar40P,
        HesaiModel::Pandar64,
        HesaiModel::PandarXT32,
        HesaiModel::PandarXT16,
        HesaiModel::PandarQT64,
        HesaiModel::PandarQT128,
    ];

    /// The name Hesai gives it, e.g. "PandarXT32".
    pub fn name(&self) -> &'static str {
        match self {
            Self::Pandar40P => "Pandar40P",
            Self::Pandar64 => "Pandar64",
            Self::PandarXT32 => "PandarXT32",
            Self::PandarXT16 => "PandarXT16",
            Self::PandarQT64 => "PandarQT64",
            Self::PandarQT128 => "PandarQT128",
        }
    }

    /// A model from a name, ignoring case and punctuation ("xt32", "Pandar-QT128", "40p").
    pub fn parse(s: &str) -> Option<Self> {
        let k: String = s
            .chars()
            .filter(|c| c.is_ascii_alphanumeric())
            .collect::<String>()
            .to_ascii_lowercase();
        let k = k.strip_prefix("pandar").unwrap_or(&k);
        match k {
            "40p" | "40" | "40m" => Some(Self::Pandar40P),
            "64" => Some(Self::Pandar64),
            "xt32" | "xt32m" | "xt" => Some(Self::PandarXT32),
            "xt16" => Some(Self::PandarXT16),
            "qt64" | "qt" => Some(Self::PandarQT64),
            "qt128" | "qt128c2x" => Some(Self::PandarQT128),
            _ => None,
        }
    }

    /// The model's packet layout.
    pub fn layout(&self) -> Layout {
        match self {
            Self::Pandar40P => Layout {
                header: 0,
                blocks: 10,
                channels: 40,
                unit: 3,
                block_flag: 2,
                return_mode: 1254,
                date: 1256,
                year_base: 2000,
                micros: 1250,
                min_bytes: 1262,
                max_bytes: 1266,
                range_m: (0.3, 200.0),
            },
            Self::Pandar64 => Layout {
                header: 8,
                blocks: 6,
                channels: 64,
                unit: 3,
                block_flag: 0,
                return_mode: 1186,
                date: 1188,
                year_base: 2000,
                micros: 1182,
                min_bytes: 1194,
                max_bytes: 1198,
                range_m: (0.3, 200.0),
            },
            Self::PandarXT32 => Layout {
                header: 12,
                blocks: 8,
                channels: 32,
                unit: 4,
                block_flag: 0,
                return_mode: 1062,
                date: 1065,
                year_base: 1900,
                micros: 1071,
                min_bytes: 1080,
                max_bytes: 1080,
                range_m: (0.05, 120.0),
            },
            Self::PandarXT16 => Layout {
                header: 12,
                blocks: 8,
                channels: 16,
                unit: 4,
                block_flag: 0,
                return_mode: 550,
                date: 553,
                year_base: 1900,
                micros: 559,
                min_bytes: 568,
                max_bytes: 568,
                range_m: (0.05, 120.0),
            },
            Self::PandarQT64 => Layout {
                header: 12,
                blocks: 4,
                channels: 64,
                unit: 4,
                block_flag: 0,
                return_mode: 1060,
                date: 1062,
                year_base: 1900,
                micros: 1056,
                min_bytes: 1072,
                max_bytes: 1072,
                range_m: (0.1, 60.0),
            },
            Self::PandarQT128 => Layout {
                header: 12,
                blocks: 2,
                channels: 128,
                unit: 4,
                block_flag: 0,
                return_mode: 1073,
                date: 1076,
                year_base: 1900,
                micros: 1082,
                min_bytes: 1095,
                max_bytes: 1127,
                // The QT128 sees its own housing below 0.3 m; nebula's QT128 set-up starts
                // there (its decoded reference has no return closer).
                range_m: (0.3, 50.0),
            },
        }
    }

    /// The model whose packets these bytes are: by size, and by the header's 0xEE 0xFF,
    /// laser and block counts where the model has a header (the 40P's blocks start 0xFF 0xEE).
    pub fn detect(payload: &[u8]) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.accepts(payload))
    }

    /// Whether a payload is a data packet of this model.
    pub fn accepts(&self, p: &[u8]) -> bool {
        let l = self.layout();
        if p.len() < l.min_bytes || p.len() > l.max_bytes {
            return false;
        }
        match self {
            Self::Pandar40P => p[0] == 0xff && p[1] == 0xee,
            Self::Pandar64 => {
                p[0] == 0xee
                    && p[1] == 0xff
                    && usize::from(p[2]) == l.channels
                    && usize::from(p[3]) == l.blocks
            }
            _ => {
                p[0] == 0xee
                    && p[1] == 0xff
                    && usize::from(p[6]) == l.channels
                    && usize::from(p[7]) == l.blocks
            }
        }
    }

    /// Time of block `block`'s channel `ch` firing relative to the packet's timestamp, ns
    /// (nebula's tables; QT64's channel 55 as its older decoder has it, 129.6 µs).
    pub fn firing_offset_ns(&self, block: usize, ch: usize, returns: usize, mode_flag: u8) -> i64 {
        let n = returns.max(1) as i64;
        let b = block as i64;
        match self {
            Self::Pandar40P => -28_580 - 55_560 * ((10 - b - 1) / n) + i64::from(P40_FIRING[ch]),
            Self::Pandar64 => -42_580 - 55_560 * ((6 - b - 1) / n) + i64::from(P64_FIRING[ch]),
            Self::PandarXT32 => 5_632 - 50_000 * ((8 - b - 1) / n) + 368 + 1_512 * ch as i64,
            Self::PandarXT16 => 5_632 - 50_000 * ((8 - b - 1) / n) + 368 + 3_024 * ch as i64,
            Self::PandarQT64 => 25_710 + (500_000 * (b / n)) / 3 + i64::from(QT64_FIRING[ch]),
            Self::PandarQT128 => {
                let loop1 = if n == 1 {
                    b % 2 == 0
                } else {
                    mode_flag & 1 == 1
                };
                let table = if loop1 { &QT128_LOOP1 } else { &QT128_LOOP2 };
                9_000 + 111_110 * ((2 - b - 1) / n) + i64::from(table[ch])
            }
        }
    }
}

/// A data packet of a known model, borrowed.
#[derive(Clone, Copy, Debug)]
pub struct HesaiPacket<'a> {
    data: &'a [u8],
    model: HesaiModel,
    layout: Layout,
}

impl<'a> HesaiPacket<'a> {
    /// A view when `data` is a packet of `model`.
    pub fn parse(data: &'a [u8], model: HesaiModel) -> Option<Self> {
        model.accepts(data).then(|| Self {
            data,
            model,
            layout: model.layout(),
        })
    }

    /// The layout.
    pub fn layout(&self) -> &Layout {
        &self.layout
    }

    /// The model.
    pub fn model(&self) -> HesaiModel {
        self.model
    }

    fn block_start(&self, b: usize) -> usize {
        self.layout.header
            + b * (self.layout.block_flag + 2 + self.layout.channels * self.layout.unit)
    }

    /// Block `b`'s azimuth, 0.01° (values ≥ 36000 are damage).
    pub fn azimuth_cdeg(&self, b: usize) -> u16 {
        let o = self.block_start(b) + self.layout.block_flag;
        u16::from_le_bytes([self.data[o], self.data[o + 1]])
    }

    /// Distance (raw units) and reflectivity of channel `ch` in block `b`.
    #[inline]
    pub fn unit(&self, b: usize, ch: usize) -> (u16, u8) {
        let o = self.block_start(b) + self.layout.block_flag + 2 + ch * self.layout.unit;
        (
            u16::from_le_bytes([self.data[o], self.data[o + 1]]),
            self.data[o + 2],
        )
    }

    /// Metres per distance unit.
    pub fn distance_unit_m(&self) -> f64 {
        let mm = match self.model {
            HesaiModel::Pandar40P => 4,
            HesaiModel::Pandar64 => self.data[5],
            _ => self.data[9],
        };
        f64::from(if mm == 0 { 4 } else { mm }) / 1000.0
    }

    /// The return-mode byte (0x33…0x3e).
    pub fn return_mode(&self) -> u8 {
        self.data[self.layout.return_mode]
    }

    /// Returns per firing: 2 for dual modes, 1 for single ones, `None` for an unknown byte.
    pub fn returns(&self) -> Option<usize> {
        match self.return_mode() {
            0x33 | 0x34 | 0x37 | 0x38 => Some(1),
            0x39 | 0x3a | 0x3b | 0x3c | 0x3e => Some(2),
            _ => None,
        }
    }

    /// QT128's mode flag (which firing table a dual-return packet uses).
    pub fn mode_flag(&self) -> u8 {
        if self.model == HesaiModel::PandarQT128 {
            self.data[1066]
        } else {
            0
        }
    }

    /// The packet's time, ns since the Unix epoch: the UTC date-time plus the µs counter;
    /// `None` when the date is not a date.
    pub fn time_ns(&self) -> Option<i64> {
        let d = &self.data[self.layout.date..self.layout.date + 6];
        // Either year base occurs in the field: a year byte of 100 or more counts from 1900.
        let mut year = i64::from(d[0]) + self.layout.year_base;
        if self.layout.year_base == 1900 && d[0] < 70 {
            year += 100;
        } else if self.layout.year_base == 2000 && d[0] >= 100 {
            year -= 100;
        }
        let (mo, day, h, mi, s) = (d[1], d[2], d[3], d[4], d[5]);
        if !(1..=12).contains(&mo) || !(1..=31).contains(&day) || h > 23 || mi > 59 || s > 60 {
            return None;
        }
        let days = crate::time::days_from_civil(year, i64::from(mo), i64::from(day));
        let secs = days * 86_400 + i64::from(h) * 3600 + i64::from(mi) * 60 + i64::from(s);
        let o = self.layout.micros;
        let us = u32::from_le_bytes([
            self.data[o],
            self.data[o + 1],
            self.data[o + 2],
            self.data[o + 3],
        ]);
        Some(secs * 1_000_000_000 + i64::from(us % 1_000_000) * 1000)
    }
}

/// Pandar40P channel firing offsets, ns (nebula `pandar_40.hpp`).
const P40_FIRING: [i32; 40] = [
    -42220, -28470, -16040, -3620, -45490, -31740, -47460, -54670, -20620, -33710, -40910, -8190,
    -20620, -27160, -50730, -8190, -14740, -36980, -45490, -52700, -23890, -31740, -38950, -11470,
    -18650, -25190, -48760, -6230, -12770, -35010, -21920, -9500, -43520, -29770, -17350, -4920,
    -42220, -28470, -16040, -3620,
];

/// Pandar64 channel firing offsets, ns.
const P64_FIRING: [i32; 64] = [
    -23180, -21876, -20572, -19268, -17964, -16660, -11444, -46796, -7532, -36956, -50732, -54668,
    -40892, -44828, -31052, -34988, -48764, -52700, -38924, -42860, -29084, -33020, -46796, -25148,
    -36956, -50732, -27116, -40892, -44828, -31052, -34988, -48764, -25148, -38924, -42860, -29084,
    -33020, -52700, -6228, -54668, -15356, -27116, -10140, -23180, -4924, -21876, -14052, -17964,
    -8836, -19268, -3620, -20572, -12748, -16660, -7532, -11444, -6228, -15356, -10140, -4924,
    -3620, -14052, -8836, -12748,
];

/// PandarQT64 channel firing offsets, ns (channel 55: 129 600, where nebula's table has
/// 12 960, a digit lost against its older decoder's 129.6 µs).
const QT64_FIRING: [i32; 64] = [
    12310, 14370, 16430, 18490, 20540, 22600, 24660, 26710, 29160, 31220, 33280, 35340, 37390,
    39450, 41500, 43560, 46610, 48670, 50730, 52780, 54840, 56900, 58950, 61010, 63450, 65520,
    67580, 69630, 71690, 73740, 75800, 77860, 80900, 82970, 85020, 87080, 89140, 91190, 93250,
    95300, 97750, 99820, 101870, 103930, 105980, 108040, 110100, 112150, 115200, 117260, 119320,
    121380, 123430, 125490, 127540, 129600, 132050, 134110, 136170, 138220, 140280, 142340, 144390,
    146450,
];

/// PandarQT128 firing table 1, ns (channels 0–31 do not fire in it).
const QT128_LOOP1: [i32; 128] = [
    0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    27656, 53000, 2312, 78344, 81512, 5480, 56168, 30824, 33992, 59336, 8648, 84680, 87848, 11816,
    62504, 37160, 40328, 65672, 14984, 91016, 94184, 18152, 68840, 43496, 46664, 72008, 21320,
    97352, 100520, 24488, 75176, 49832, 1456, 77488, 26800, 52144, 55312, 29968, 80656, 4624, 7792,
    83824, 33136, 58480, 61648, 36304, 86992, 10960, 14128, 90160, 39472, 64816, 67984, 42640,
    93328, 17296, 20464, 96496, 45808, 71152, 74320, 48976, 99664, 23632, 25944, 51288, 600, 76632,
    79800, 3768, 54456, 29112, 32280, 57624, 6936, 82968, 86136, 10104, 60792, 35448, 38616, 63960,
    13272, 89304, 92472, 16440, 67128, 41784, 44952, 70296, 19608, 95640, 98808, 22776, 73464,
    48120,
];

/// PandarQT128 firing table 2, ns (channels 32–63 do not fire in it).
const QT128_LOOP2: [i32; 128] = [
    2312, 78344, 27656, 53000, 56168, 30824, 81512, 5480, 8648, 84680, 33992, 59336, 62504, 37160,
    87848, 11816, 14984, 91016, 40328, 65672, 68840, 43496, 94184, 18152, 21320, 97352, 46664,
    72008, 75176, 49832, 100520, 24488, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
    0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 600, 76632, 25944, 51288, 54456, 29112, 79800, 3768, 6936,
    82968, 32280, 57624, 60792, 35448, 86136, 10104, 13272, 89304, 38616, 63960, 67128, 41784,
    92472, 16440, 19608, 95640, 44952, 70296, 73464, 48120, 98808, 22776, 26800, 52144, 1456,
    77488, 80656, 4624, 55312, 29968, 33136, 58480, 7792, 83824, 86992, 10960, 61648, 36304, 39472,
    64816, 14128, 90160, 93328, 17296, 67984, 42640, 45808, 71152, 20464, 96496, 99664, 23632,
    74320, 48976,
];
