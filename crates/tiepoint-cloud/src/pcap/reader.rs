use std::io::{self, Read, Seek, SeekFrom};

use super::MAX_RECORD_BYTES;
use super::net::LinkType;

#[derive(Debug, thiserror::Error)]
pub enum PcapError {
    #[error("cannot read the capture: {0}")]
    Io(#[from] io::Error),
    #[error("not a pcap or pcapng capture (the file starts with bytes {0:02x?})")]
    NotPcap([u8; 4]),
    #[error("byte {offset}: {message}")]
    Corrupt { offset: u64, message: String },
    #[error(
        "the capture ends in the middle of a record at byte {offset} (it was probably cut off while recording)"
    )]
    Truncated { offset: u64 },
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaptureFormat {
    Pcap { nanosecond: bool, big_endian: bool },
    Pcapng { big_endian: bool },
}

/// One captured packet: where its record starts in the file, when it was captured (host
/// clock, ns since the Unix epoch), its link type, and the captured link-layer bytes.
#[derive(Debug)]
pub struct Record<'a> {
    pub offset: u64,
    pub timestamp_ns: i64,
    pub link: LinkType,
    pub data: &'a [u8],
}

#[derive(Clone, Copy, Debug)]
struct Interface {
    link: LinkType,
    /// Timestamp unit in ns (pcapng if_tsresol), as a rational: ticks · num / den.
    num: u64,
    den: u64,
}

/// Reads records one at a time; keeps one record's bytes in a reused buffer.
pub struct PcapReader<R> {
    inner: R,
    format: CaptureFormat,
    position: u64,
    /// Classic pcap: the single link type.
    link: LinkType,
    /// pcapng: interfaces of the current section.
    interfaces: Vec<Interface>,
    buf: Vec<u8>,
    len: u64,
}

fn u16_at(b: &[u8], be: bool) -> u16 {
    let a = [b[0], b[1]];
    if be {
        u16::from_be_bytes(a)
    } else {
        u16::from_le_bytes(a)
    }
}

fn u32_at(b: &[u8], be: bool) -> u32 {
    let a = [b[0], b[1], b[2], b[3]];
    if be {
        u32::from_be_bytes(a)
    } else {
        u32::from_le_bytes(a)
    }
}

const PCAPNG_SHB: u32 = 0x0A0D_0D0A;
const PCAPNG_MAX_BLOCK: u32 = 16 * 1024 * 1024;

impl<R: Read + Seek> PcapReader<R> {
    /// Opens a capture and reads its file header (and, for pcapng, the first section's
    /// header block).
    pub fn new(mut inner: R) -> Result<Self, PcapError> {
        let len = inner.seek(SeekFrom::End(0))?;
        inner.seek(SeekFrom::Start(0))?;
        let mut magic = [0u8; 4];
        read_exact_or(&mut inner, &mut magic, 0, len)?;
        let mut reader = Self {
            inner,
            format: CaptureFormat::Pcap {
                nanosecond: false,
                big_endian: false,
            },
            position: 0,
            link: LinkType(1),
            interfaces: Vec::new(),
            buf: Vec::with_capacity(2048),
            len,
        };
        match magic {
            [0xd4, 0xc3, 0xb2, 0xa1]
            | [0xa1, 0xb2, 0xc3, 0xd4]
            | [0x4d, 0x3c, 0xb2, 0xa1]
            | [0xa1, 0xb2, 0x3c, 0x4d] => {
                let big_endian = magic[0] == 0xa1;
                let nanosecond =
                    magic == [0x4d, 0x3c, 0xb2, 0xa1] || magic == [0xa1, 0xb2, 0x3c, 0x4d];
                let mut rest = [0u8; 20];
                read_exact_or(&mut reader.inner, &mut rest, 4, len)?;
                let link = u32_at(&rest[16..20], big_endian) & 0x0FFF_FFFF;
                reader.link = LinkType(link as u16);
                reader.format = CaptureFormat::Pcap {
                    nanosecond,
                    big_endian,
                };
                reader.position = 24;
            }
            m if u32::from_le_bytes(m) == PCAPNG_SHB => {
                // The section header's byte-order magic says how to read everything else.
                let mut head = [0u8; 8];
                read_exact_or(&mut reader.inner, &mut head, 4, len)?;
                let big_endian = match head[4..8] {
                    [0x1a, 0x2b, 0x3c, 0x4d] => true,
                    [0x4d, 0x3c, 0x2b, 0x1a] => false,
                    _ => {
                        return Err(PcapError::Corrupt {
                            offset: 8,
                            message: "pcapng section header has no valid byte-order magic".into(),
                        });
                    }
                };
                reader.format = CaptureFormat::Pcapng { big_endian };
                reader.position = 0;
                reader.inner.seek(SeekFrom::Start(0))?;
            }
            m => return Err(PcapError::NotPcap(m)),
        }
        Ok(reader)
    }

    pub fn format(&self) -> CaptureFormat {
        self.format
    }

    /// Byte length of the file.
    pub fn file_len(&self) -> u64 {
        self.len
    }

    /// Byte offset of the next record.
    pub fn position(&self) -> u64 {
        self.position
    }

    /// Continues reading at a record offset returned earlier by this reader (pcapng: within
    /// the same section, whose interfaces are already known).
    pub fn seek_to(&mut self, offset: u64) -> Result<(), PcapError> {
        self.inner.seek(SeekFrom::Start(offset))?;
        self.position = offset;
        Ok(())
    }

    /// The next packet record, or `None` at the end of the file.
    pub fn next_record(&mut self) -> Result<Option<Record<'_>>, PcapError> {
        match self.format {
            CaptureFormat::Pcap {
                nanosecond,
                big_endian,
            } => self.next_classic(nanosecond, big_endian),
            CaptureFormat::Pcapng { big_endian } => self.next_pcapng(big_endian),
        }
    }

    fn next_classic(
        &mut self,
        nanosecond: bool,
        be: bool,
    ) -> Result<Option<Record<'_>>, PcapError> {
        let offset = self.position;
        if offset == self.len {
            return Ok(None);
        }
        if offset + 16 > self.len {
            return Err(PcapError::Truncated { offset });
        }
        let mut head = [0u8; 16];
        self.inner.read_exact(&mut head)?;
        let secs = u32_at(&head[0..4], be);
        let frac = u32_at(&head[4..8], be);
        let incl = u32_at(&head[8..12], be) as usize;
        if incl > MAX_RECORD_BYTES {
            return Err(PcapError::Corrupt {
                offset,
                message: format!(
                    "record claims {incl} captured bytes (at most {MAX_RECORD_BYTES} are plausible)"
                ),
            });
        }
        if offset + 16 + incl as u64 > self.len {
            return Err(PcapError::Truncated { offset });
        }
        self.buf.resize(incl, 0);
        self.inner.read_exact(&mut self.buf)?;
        self.position = offset + 16 + incl as u64;
        let frac_ns = if nanosecond {
            i64::from(frac)
        } else {
            i64::from(frac) * 1000
        };
        Ok(Some(Record {
            offset,
            timestamp_ns: i64::from(secs) * 1_000_000_000 + frac_ns,
            link: self.link,
            data: &self.buf,
        }))
    }

    fn next_pcapng(&mut self, mut be: bool) -> Result<Option<Record<'_>>, PcapError> {
        loop {
            let offset = self.position;
            if offset == self.len {
                return Ok(None);
            }
            if offset + 12 > self.len {
                return Err(PcapError::Truncated { offset });
            }
            let mut head = [0u8; 12];
            self.inner.read_exact(&mut head)?;
            let raw_type = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
            if raw_type == PCAPNG_SHB {
                be = match head[8..12] {
                    [0x1a, 0x2b, 0x3c, 0x4d] => true,
                    [0x4d, 0x3c, 0x2b, 0x1a] => false,
                    _ => {
                        return Err(PcapError::Corrupt {
                            offset,
                            message: "pcapng section header has no valid byte-order magic".into(),
                        });
                    }
                };
                self.format = CaptureFormat::Pcapng { big_endian: be };
                self.interfaces.clear();
            }
            let block_type = u32_at(&head[0..4], be);
            let total = u32_at(&head[4..8], be);
            if total < 12 || !total.is_multiple_of(4) || total > PCAPNG_MAX_BLOCK {
                return Err(PcapError::Corrupt {
                    offset,
                    message: format!(
                        "pcapng block of type {block_type:#x} has an impossible length {total}"
                    ),
                });
            }
            if offset + u64::from(total) > self.len {
                return Err(PcapError::Truncated { offset });
            }
            // Body: everything after type and length, before the trailing length.
            let body_len = total as usize - 12;
            self.buf.resize(body_len + 4, 0);
            self.buf[..4].copy_from_slice(&head[8..12]);
            self.inner.read_exact(&mut self.buf[4..])?;
            self.position = offset + u64::from(total);
            let trailer = u32_at(&self.buf[body_len..body_len + 4], be);
            if trailer != total {
                return Err(PcapError::Corrupt {
                    offset,
                    message: format!(
                        "pcapng block length {total} does not match its trailer {trailer}"
                    ),
                });
            }
            let body = &self.buf[..body_len];
            let corrupt = |message: &str| PcapError::Corrupt {
                offset,
                message: message.to_string(),
            };
            match block_type {
                1 => {
                    // Interface description: link type, snaplen, options (if_tsresol = 9).
                    if body.len() < 8 {
                        return Err(corrupt("pcapng interface block is too short"));
                    }
                    let link = LinkType(u16_at(&body[0..2], be));
                    let (mut num, mut den) = (1000u64, 1u64); // default: µs
                    let mut opts = &body[8..];
                    while opts.len() >= 4 {
                        let code = u16_at(&opts[0..2], be);
                        let olen = u16_at(&opts[2..4], be) as usize;
                        let padded = olen.div_ceil(4) * 4;
                        if opts.len() < 4 + padded {
                            break;
                        }
                        if code == 0 {
                            break;
                        }
                        if code == 9 && olen >= 1 {
                            let v = opts[4];
                            if v & 0x80 == 0 {
                                let exp = u32::from(v).min(18);
                                let ticks_per_s = 10u64.pow(exp);
                                (num, den) = (1_000_000_000, ticks_per_s);
                            } else {
                                let exp = u32::from(v & 0x7f).min(62);
                                (num, den) = (1_000_000_000, 1u64 << exp);
                            }
                        }
                        opts = &opts[4 + padded..];
                    }
                    self.interfaces.push(Interface { link, num, den });
                }
                6 | 2 => {
                    // Enhanced packet block (6), obsolete packet block (2).
                    if body.len() < 20 {
                        return Err(corrupt("pcapng packet block is too short"));
                    }
                    let iface = if block_type == 6 {
                        u32_at(&body[0..4], be) as usize
                    } else {
                        usize::from(u16_at(&body[0..2], be))
                    };
                    let ts = (u64::from(u32_at(&body[4..8], be)) << 32)
                        | u64::from(u32_at(&body[8..12], be));
                    let captured = u32_at(&body[12..16], be) as usize;
                    if captured > body.len() - 20 {
                        return Err(corrupt(
                            "pcapng packet claims more bytes than its block holds",
                        ));
                    }
                    let Some(i) = self.interfaces.get(iface).copied() else {
                        return Err(corrupt(&format!(
                            "pcapng packet refers to interface {iface}, which was not described"
                        )));
                    };
                    let ns = (u128::from(ts) * u128::from(i.num) / u128::from(i.den))
                        .min(i64::MAX as u128) as i64;
                    return Ok(Some(Record {
                        offset,
                        timestamp_ns: ns,
                        link: i.link,
                        data: &self.buf[20..20 + captured],
                    }));
                }
                3 => {
                    // Simple packet block: no timestamp, interface 0.
                    if body.len() < 4 {
                        return Err(corrupt("pcapng simple packet block is too short"));
                    }
                    let Some(i) = self.interfaces.first().copied() else {
                        return Err(corrupt("pcapng simple packet before any interface"));
                    };
                    let orig = u32_at(&body[0..4], be) as usize;
                    let captured = orig.min(body.len() - 4);
                    return Ok(Some(Record {
                        offset,
                        timestamp_ns: 0,
                        link: i.link,
                        data: &self.buf[4..4 + captured],
                    }));
                }
                _ => {} // section header, statistics, name resolution, custom: skip
            }
        }
    }
}

fn read_exact_or<R: Read>(
    r: &mut R,
    buf: &mut [u8],
    offset: u64,
    len: u64,
) -> Result<(), PcapError> {
    if offset + buf.len() as u64 > len {
        if len == 0 {
            return Err(PcapError::NotPcap([0; 4]));
        }
        return Err(PcapError::Truncated { offset });
    }
    r.read_exact(buf)?;
    Ok(())
}
