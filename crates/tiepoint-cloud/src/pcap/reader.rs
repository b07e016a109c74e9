use std::io::{self, Read, Seek, SeekFrom};

use super::MAX_RECORD_BYTES;
use super::net::LinkType;

/// Why a capture cannot be read (further).
#[derive(Debug, thiserror::Error)]
pub enum PcapError {
    /// Reading the file failed.
    #[error("cannot read the capture: {0}")]
    Io(#[from] io::Error),
    /// The file starts with neither pcap's nor pcapng's magic bytes (the first four given).
    #[error("not a pcap or pcapng capture (the file starts with bytes {0:02x?})")]
    NotPcap([u8; 4]),
    /// A header or record is malformed.
    #[error("byte {offset}: {message}")]
    Corrupt {
        /// Byte offset of the damage in the file.
        offset: u64,
        /// What is wrong.
        message: String,
    },
    /// The file ends inside a record.
    #[error(
        "the capture ends in the middle of a record at byte {offset} (it was probably cut off while recording)"
    )]
    Truncated {
        /// Byte offset of the incomplete record.
        offset: u64,
    },
    /// Damage with nothing readable after it: the rest of the file is not a record.
    #[error(
        "byte {offset}: {reason}, and no readable record follows in the last {bytes} bytes of the capture"
    )]
    Unreadable {
        /// Byte offset of the damage.
        offset: u64,
        /// Bytes from there to the end of the file.
        bytes: u64,
        /// What is wrong.
        reason: String,
    },
}

/// The container format of a capture, as its header says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CaptureFormat {
    /// Classic pcap.
    Pcap {
        /// Timestamps in ns (magic 0xa1b23c4d) rather than µs.
        nanosecond: bool,
        /// Written big-endian.
        big_endian: bool,
    },
    /// pcapng.
    Pcapng {
        /// The section is big-endian.
        big_endian: bool,
    },
}

/// One captured packet: where its record starts in the file, when it was captured (host
/// clock, ns since the Unix epoch), its link type, and the captured link-layer bytes.
#[derive(Debug)]
pub struct Record<'a> {
    /// Byte offset of the record's header in the file.
    pub offset: u64,
    /// Capture time (host clock), ns since the Unix epoch.
    pub timestamp_ns: i64,
    /// The interface's link type.
    pub link: LinkType,
    /// The captured bytes, from the link-layer header on.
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
///
/// A damaged record header in the middle of a capture (a length that cannot be right, a
/// block whose trailer disagrees) does not end the capture: the reader hunts forward for the
/// next header that is plausible (its time near the last good record's, its lengths within
/// the snapshot length and the packet's length, the header after it plausible too), goes on
/// from there and says so in [`PcapReader::take_warnings`] with the byte offset and the bytes
/// skipped. Only a record cut off by the end of the file is [`PcapError::Truncated`].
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
    /// Classic pcap: the snapshot length of the file header.
    snaplen: u32,
    /// The largest captured length of a record read so far.
    max_incl: u32,
    /// Host time of the last record read, ns (None at the start and after a seek).
    prev_ns: Option<i64>,
    /// Classic pcap: the next record's header, already read to check the one before it.
    peeked: Option<[u8; 16]>,
    damage: Damage,
}

/// What was skipped over damaged places.
#[derive(Debug, Default)]
struct Damage {
    notes: Vec<String>,
    /// Places and bytes past the ones described in `notes`.
    more_places: u64,
    more_bytes: u64,
    /// Bytes skipped since the reader was opened.
    total_bytes: u64,
    /// Records read as they are although their original length is below their captured
    /// length: how many, and the first's offset, captured and original lengths.
    short_orig: u64,
    first_short_orig: Option<(u64, u32, u32)>,
}

/// A record may be stamped at most this long before the last good record…
const BACKWARDS_NS: i64 = 10_000_000_000;
/// …and at most this long after it, to count as the next record when hunting past damage.
const FORWARDS_NS: i64 = 86_400_000_000_000;
/// The shortest record accepted when hunting past damage (an Ethernet header).
const MIN_HUNTED_RECORD: u32 = 14;
/// Damaged places described one by one; past these they are only counted.
const MAX_DAMAGE_NOTES: usize = 20;
const SCAN_CHUNK: usize = 1 << 16;

/// A classic pcap record header.
#[derive(Clone, Copy, Debug)]
struct RecordHeader {
    secs: u32,
    frac: u32,
    incl: u32,
    orig: u32,
}

impl RecordHeader {
    fn parse(h: &[u8], be: bool) -> Self {
        Self {
            secs: u32_at(&h[0..4], be),
            frac: u32_at(&h[4..8], be),
            incl: u32_at(&h[8..12], be),
            orig: u32_at(&h[12..16], be),
        }
    }

    fn time_ns(&self, nanosecond: bool) -> i64 {
        let frac_ns = if nanosecond {
            i64::from(self.frac)
        } else {
            i64::from(self.frac) * 1000
        };
        i64::from(self.secs) * 1_000_000_000 + frac_ns
    }
}

fn frac_limit(nanosecond: bool) -> u32 {
    if nanosecond { 1_000_000_000 } else { 1_000_000 }
}

/// Whether a record stamped `t` can follow one stamped `prev`.
fn near(prev: Option<i64>, t: i64) -> bool {
    prev.is_none_or(|p| t >= p.saturating_sub(BACKWARDS_NS) && t <= p.saturating_add(FORWARDS_NS))
}

fn byte_order_magic(b: &[u8]) -> Option<bool> {
    match b {
        [0x1a, 0x2b, 0x3c, 0x4d] => Some(true),
        [0x4d, 0x3c, 0x2b, 0x1a] => Some(false),
        _ => None,
    }
}

/// A pcapng interface description block's body (after type and length).
fn parse_interface(body: &[u8], be: bool) -> Option<Interface> {
    if body.len() < 8 {
        return None;
    }
    let link = LinkType(u16_at(&body[0..2], be));
    let (mut num, mut den) = (1000u64, 1u64); // default: µs
    let mut opts = &body[8..];
    while opts.len() >= 4 {
        let code = u16_at(&opts[0..2], be);
        let olen = u16_at(&opts[2..4], be) as usize;
        let padded = olen.div_ceil(4) * 4;
        if opts.len() < 4 + padded || code == 0 {
            break;
        }
        if code == 9 && olen >= 1 {
            // if_tsresol: a power of ten, or of two with the top bit set.
            let v = opts[4];
            if v & 0x80 == 0 {
                let exp = u32::from(v).min(18);
                (num, den) = (1_000_000_000, 10u64.pow(exp));
            } else {
                let exp = u32::from(v & 0x7f).min(62);
                (num, den) = (1_000_000_000, 1u64 << exp);
            }
        }
        opts = &opts[4 + padded..];
    }
    Some(Interface { link, num, den })
}

impl Interface {
    fn time_ns(&self, ticks: u64) -> i64 {
        (u128::from(ticks) * u128::from(self.num) / u128::from(self.den)).min(i64::MAX as u128)
            as i64
    }
}

/// The pcapng block types a hunt past damage may land on.
fn known_block_type(t: u32) -> bool {
    matches!(t, 1..=10 | PCAPNG_SHB | 0x0000_0BAD | 0x4000_0BAD)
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
            snaplen: 0,
            max_incl: 0,
            prev_ns: None,
            peeked: None,
            damage: Damage::default(),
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
                reader.snaplen = u32_at(&rest[12..16], big_endian);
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
                let Some(big_endian) = byte_order_magic(&head[4..8]) else {
                    return Err(PcapError::Corrupt {
                        offset: 8,
                        message: "pcapng section header has no valid byte-order magic".into(),
                    });
                };
                reader.format = CaptureFormat::Pcapng { big_endian };
                reader.position = 0;
                reader.inner.seek(SeekFrom::Start(0))?;
            }
            m => return Err(PcapError::NotPcap(m)),
        }
        Ok(reader)
    }

    /// The capture's container format.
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
        self.peeked = None;
        self.prev_ns = None;
        Ok(())
    }

    /// The damaged places read past since the last call, one sentence each (the first
    /// few; then how many more and how many bytes): the byte offset, what was wrong and how
    /// many bytes were skipped to the next readable record. Empty for a sound capture.
    pub fn take_warnings(&mut self) -> Vec<String> {
        let mut out = std::mem::take(&mut self.damage.notes);
        if self.damage.more_places > 0 {
            out.push(format!(
                "… and {} more damaged places ({} bytes skipped)",
                self.damage.more_places, self.damage.more_bytes
            ));
        }
        self.damage.more_places = 0;
        self.damage.more_bytes = 0;
        if let Some((offset, incl, orig)) = self.damage.first_short_orig.take() {
            let n = std::mem::take(&mut self.damage.short_orig);
            out.push(format!(
                "byte {offset}: {} claim{} more captured bytes than the packet's original length ({incl} captured of a {orig}-byte packet{}); read as captured, but the program that wrote the capture filled its record headers wrongly",
                if n == 1 { "a record".to_string() } else { format!("{n} records, the first here,") },
                if n == 1 { "s" } else { "" },
                if n == 1 { "" } else { " there" },
            ));
        }
        out
    }

    /// Bytes skipped over damaged places since the capture was opened.
    pub fn skipped_bytes(&self) -> u64 {
        self.damage.total_bytes
    }

    /// The next packet record, or `None` at the end of the file.
    pub fn next_record(&mut self) -> Result<Option<Record<'_>>, PcapError> {
        match self.format {
            CaptureFormat::Pcap {
                nanosecond,
                big_endian,
            } => self.next_classic(nanosecond, big_endian),
            CaptureFormat::Pcapng { .. } => self.next_pcapng(),
        }
    }

    fn note(&mut self, bytes: u64, text: String) {
        self.damage.total_bytes += bytes;
        if self.damage.notes.len() < MAX_DAMAGE_NOTES {
            self.damage.notes.push(text);
        } else {
            self.damage.more_places += 1;
            self.damage.more_bytes += bytes;
        }
    }

    /// Reads `buf.len()` bytes at `pos`; false when the file ends first.
    fn read_at(&mut self, pos: u64, buf: &mut [u8]) -> io::Result<bool> {
        if pos + buf.len() as u64 > self.len {
            return Ok(false);
        }
        self.inner.seek(SeekFrom::Start(pos))?;
        self.inner.read_exact(buf)?;
        Ok(true)
    }

    /// The largest captured length a classic record can plausibly claim: the snapshot length
    /// (or the most a record here has held, for writers that get the header wrong).
    fn snap_limit(&self) -> u32 {
        let snap = if self.snaplen == 0 || self.snaplen as usize > MAX_RECORD_BYTES {
            MAX_RECORD_BYTES as u32
        } else {
            self.snaplen
        };
        snap.max(self.max_incl)
    }

    /// Whether `h` looks like a real classic record header after one stamped `prev`.
    fn plausible_classic(&self, h: &RecordHeader, nanosecond: bool, prev: Option<i64>) -> bool {
        h.frac < frac_limit(nanosecond)
            && h.incl >= MIN_HUNTED_RECORD
            && h.incl <= self.snap_limit()
            && h.incl <= h.orig
            && h.orig as usize <= MAX_RECORD_BYTES
            && near(prev, h.time_ns(nanosecond))
    }

    /// Whether a classic record starts at `q` (whose header is `head`): a plausible header
    /// near the last good record's time, and the next one (two more when no good record
    /// vouches for the time) plausible after it, or the end of the file.
    fn classic_candidate(
        &mut self,
        q: u64,
        head: &[u8],
        nanosecond: bool,
        be: bool,
    ) -> io::Result<bool> {
        let mut h = RecordHeader::parse(head, be);
        if !self.plausible_classic(&h, nanosecond, self.prev_ns) {
            return Ok(false);
        }
        let mut at = q;
        for _ in 0..if self.prev_ns.is_some() { 1 } else { 2 } {
            let end = at + 16 + u64::from(h.incl);
            let mut next = [0u8; 16];
            if !self.read_at(end, &mut next)? {
                return Ok(true); // the file ends here (or in the middle of this record)
            }
            let n = RecordHeader::parse(&next, be);
            if !self.plausible_classic(&n, nanosecond, Some(h.time_ns(nanosecond))) {
                return Ok(false);
            }
            (h, at) = (n, end);
        }
        Ok(true)
    }

    /// Whether a pcapng block starts at `q` (whose first 8 bytes are `head`): a known type,
    /// a possible length, the trailer repeating it, and for a packet an interface that was
    /// described and a time near the last good packet's.
    fn block_candidate(&mut self, q: u64, head: &[u8], be: bool) -> io::Result<bool> {
        let raw_type = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
        let mut be = be;
        if raw_type == PCAPNG_SHB {
            let mut bom = [0u8; 4];
            match self.read_at(q + 8, &mut bom)? {
                true => match byte_order_magic(&bom) {
                    Some(b) => be = b,
                    None => return Ok(false),
                },
                false => return Ok(false),
            }
        }
        let block_type = u32_at(&head[0..4], be);
        let total = u32_at(&head[4..8], be);
        if !known_block_type(block_type)
            || total < 12
            || !total.is_multiple_of(4)
            || total > PCAPNG_MAX_BLOCK
            || q + u64::from(total) > self.len
        {
            return Ok(false);
        }
        let mut trailer = [0u8; 4];
        if !self.read_at(q + u64::from(total) - 4, &mut trailer)? || u32_at(&trailer, be) != total {
            return Ok(false);
        }
        if block_type == 6 {
            if total < 32 {
                return Ok(false);
            }
            let mut epb = [0u8; 12];
            if !self.read_at(q + 8, &mut epb)? {
                return Ok(false);
            }
            let Some(i) = self
                .interfaces
                .get(u32_at(&epb[0..4], be) as usize)
                .copied()
            else {
                return Ok(false);
            };
            let ticks =
                (u64::from(u32_at(&epb[4..8], be)) << 32) | u64::from(u32_at(&epb[8..12], be));
            return Ok(near(self.prev_ns, i.time_ns(ticks)));
        }
        Ok(true)
    }

    /// The first position from `from` where `candidate` holds (its first `head_len` bytes
    /// handed to it), or None when the file ends first.
    fn scan(
        &mut self,
        from: u64,
        head_len: usize,
        mut candidate: impl FnMut(&mut Self, u64, &[u8]) -> io::Result<bool>,
    ) -> io::Result<Option<u64>> {
        let mut chunk = vec![0u8; SCAN_CHUNK];
        let mut p = from;
        while p + head_len as u64 <= self.len {
            let n = ((self.len - p) as usize).min(SCAN_CHUNK);
            self.inner.seek(SeekFrom::Start(p))?;
            self.inner.read_exact(&mut chunk[..n])?;
            let mut i = 0;
            while i + head_len <= n {
                if candidate(self, p + i as u64, &chunk[i..i + head_len])? {
                    return Ok(Some(p + i as u64));
                }
                i += 1;
            }
            p += i as u64;
        }
        Ok(None)
    }

    /// After a record at `offset` that cannot be right (`reason`): moves to the next
    /// readable record and notes what was skipped. Without one, the capture ends here:
    /// [`PcapError::Truncated`] when the record was merely `cut` by the end of the file,
    /// else [`PcapError::Unreadable`].
    fn resync(&mut self, offset: u64, reason: String, cut: bool) -> Result<(), PcapError> {
        self.peeked = None;
        let found = match self.format {
            CaptureFormat::Pcap {
                nanosecond,
                big_endian,
            } => self.scan(offset + 1, 16, |r: &mut Self, q, h: &[u8]| {
                r.classic_candidate(q, h, nanosecond, big_endian)
            })?,
            CaptureFormat::Pcapng { big_endian } => {
                self.scan(offset + 1, 8, |r: &mut Self, q, h: &[u8]| {
                    r.block_candidate(q, h, big_endian)
                })?
            }
        };
        match found {
            Some(q) => {
                let skipped = q - offset;
                self.note(
                    skipped,
                    format!(
                        "byte {offset}: {reason}; skipped {skipped} bytes to the next readable record at byte {q}"
                    ),
                );
                self.inner.seek(SeekFrom::Start(q))?;
                self.position = q;
                Ok(())
            }
            None if cut => Err(PcapError::Truncated { offset }),
            None => Err(PcapError::Unreadable {
                offset,
                bytes: self.len - offset,
                reason,
            }),
        }
    }

    fn next_classic(
        &mut self,
        nanosecond: bool,
        be: bool,
    ) -> Result<Option<Record<'_>>, PcapError> {
        let (offset, timestamp_ns) = loop {
            let offset = self.position;
            if offset == self.len {
                return Ok(None);
            }
            if offset + 16 > self.len {
                return Err(PcapError::Truncated { offset });
            }
            let head = match self.peeked.take() {
                Some(h) => h,
                None => {
                    let mut h = [0u8; 16];
                    self.inner.read_exact(&mut h)?;
                    h
                }
            };
            let h = RecordHeader::parse(&head, be);
            let t = h.time_ns(nanosecond);
            if h.incl as usize > MAX_RECORD_BYTES {
                self.resync(
                    offset,
                    format!(
                        "record claims {} captured bytes (at most {MAX_RECORD_BYTES} are plausible)",
                        h.incl
                    ),
                    false,
                )?;
                continue;
            }
            let end = offset + 16 + u64::from(h.incl);
            if end > self.len {
                // The last record cut short, or a damaged length: the hunt tells them apart.
                self.resync(
                    offset,
                    format!(
                        "record claims {} captured bytes, past the end of the file",
                        h.incl
                    ),
                    true,
                )?;
                continue;
            }
            self.buf.resize(h.incl as usize, 0);
            self.inner.read_exact(&mut self.buf)?;
            let mut odd = Vec::new();
            if h.frac >= frac_limit(nanosecond) {
                odd.push(format!(
                    "its time has {} {} past the second",
                    h.frac,
                    if nanosecond { "ns" } else { "µs" }
                ));
            }
            if h.incl > h.orig {
                odd.push(format!(
                    "it claims {} captured bytes of a {}-byte packet",
                    h.incl, h.orig
                ));
            }
            if h.incl > self.snap_limit() {
                odd.push(format!(
                    "it claims {} captured bytes, more than the capture's snapshot length {}",
                    h.incl,
                    self.snap_limit()
                ));
            }
            if !near(self.prev_ns, t) {
                odd.push(format!(
                    "its time is {:.0} s from the previous record's",
                    (t - self.prev_ns.unwrap_or(t)) as f64 / 1e9
                ));
            }
            // An odd header (a clock step, a writer's wrong snapshot length) stands when the
            // next record follows on from it; else its length field is damaged.
            if !odd.is_empty() && end + 16 <= self.len {
                let mut next = [0u8; 16];
                self.inner.read_exact(&mut next)?;
                let n = RecordHeader::parse(&next, be);
                if !self.plausible_classic(&n, nanosecond, Some(t)) {
                    self.resync(
                        offset,
                        format!(
                            "the record header is damaged ({}, and no record follows it)",
                            odd.join(", ")
                        ),
                        false,
                    )?;
                    continue;
                }
                self.peeked = Some(next);
            }
            if h.incl > h.orig {
                self.damage.short_orig += 1;
                self.damage
                    .first_short_orig
                    .get_or_insert((offset, h.incl, h.orig));
            }
            self.position = end;
            self.prev_ns = Some(t);
            self.max_incl = self.max_incl.max(h.incl);
            break (offset, t);
        };
        Ok(Some(Record {
            offset,
            timestamp_ns,
            link: self.link,
            data: &self.buf,
        }))
    }

    fn next_pcapng(&mut self) -> Result<Option<Record<'_>>, PcapError> {
        let (offset, timestamp_ns, link, data) = loop {
            let be = match self.format {
                CaptureFormat::Pcapng { big_endian } => big_endian,
                CaptureFormat::Pcap { .. } => false,
            };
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
            let mut block_be = be;
            if raw_type == PCAPNG_SHB {
                match byte_order_magic(&head[8..12]) {
                    Some(b) => block_be = b,
                    None => {
                        self.resync(
                            offset,
                            "pcapng section header has no valid byte-order magic".into(),
                            false,
                        )?;
                        continue;
                    }
                }
            }
            let block_type = u32_at(&head[0..4], block_be);
            let total = u32_at(&head[4..8], block_be);
            if total < 12 || !total.is_multiple_of(4) || total > PCAPNG_MAX_BLOCK {
                self.resync(
                    offset,
                    format!(
                        "pcapng block of type {block_type:#x} has an impossible length {total}"
                    ),
                    false,
                )?;
                continue;
            }
            if offset + u64::from(total) > self.len {
                self.resync(
                    offset,
                    format!(
                        "pcapng block of type {block_type:#x} claims {total} bytes, past the end of the file"
                    ),
                    true,
                )?;
                continue;
            }
            // Body: everything after type and length, before the trailing length.
            let body_len = total as usize - 12;
            self.buf.resize(body_len + 4, 0);
            self.buf[..4].copy_from_slice(&head[8..12]);
            self.inner.read_exact(&mut self.buf[4..])?;
            let trailer = u32_at(&self.buf[body_len..body_len + 4], block_be);
            if trailer != total {
                self.resync(
                    offset,
                    format!("pcapng block length {total} does not match its trailer {trailer}"),
                    false,
                )?;
                continue;
            }
            self.position = offset + u64::from(total);
            if raw_type == PCAPNG_SHB {
                self.format = CaptureFormat::Pcapng {
                    big_endian: block_be,
                };
                self.interfaces.clear();
            }
            let be = block_be;
            let body = &self.buf[..body_len];
            // A block whose framing is sound but whose content is not: skipped, and said.
            let damaged = match block_type {
                1 => match parse_interface(body, be) {
                    Some(i) => {
                        self.interfaces.push(i);
                        continue;
                    }
                    None => "pcapng interface block is too short".to_string(),
                },
                6 | 2 => {
                    // Enhanced packet block (6), obsolete packet block (2).
                    if body.len() < 20 {
                        "pcapng packet block is too short".to_string()
                    } else {
                        let iface = if block_type == 6 {
                            u32_at(&body[0..4], be) as usize
                        } else {
                            usize::from(u16_at(&body[0..2], be))
                        };
                        let ticks = (u64::from(u32_at(&body[4..8], be)) << 32)
                            | u64::from(u32_at(&body[8..12], be));
                        let captured = u32_at(&body[12..16], be) as usize;
                        match self.interfaces.get(iface).copied() {
                            _ if captured > body.len() - 20 => format!(
                                "pcapng packet claims {captured} captured bytes, more than its block holds"
                            ),
                            None => format!(
                                "pcapng packet refers to interface {iface}, which was not described"
                            ),
                            Some(i) => {
                                let ns = i.time_ns(ticks);
                                self.prev_ns = Some(ns);
                                break (offset, ns, i.link, 20..20 + captured);
                            }
                        }
                    }
                }
                3 => {
                    // Simple packet block: no timestamp, interface 0.
                    match self.interfaces.first().copied() {
                        _ if body.len() < 4 => {
                            "pcapng simple packet block is too short".to_string()
                        }
                        None => "pcapng simple packet before any interface".to_string(),
                        Some(i) => {
                            let orig = u32_at(&body[0..4], be) as usize;
                            let captured = orig.min(body.len() - 4);
                            break (offset, 0, i.link, 4..4 + captured);
                        }
                    }
                }
                _ => continue, // section header, statistics, name resolution, custom: skip
            };
            self.note(
                u64::from(total),
                format!("byte {offset}: {damaged}; the block ({total} bytes) is skipped"),
            );
        };
        Ok(Some(Record {
            offset,
            timestamp_ns,
            link,
            data: &self.buf[data],
        }))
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
