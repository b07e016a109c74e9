//! PCD (Point Cloud Library) v0.7 (and v0.6 headers): `ascii`, `binary` and
//! `binary_compressed` data, any fields. x, y, z are required; `intensity`/`reflectivity`,
//! `ring`/`channel`/`laser_id`, `rgb`/`rgba` (packed) or `r`,`g`,`b` become attributes;
//! other fields are skipped. Points with a non-finite coordinate (organised clouds mark
//! pixels without a return so) are dropped and counted in a warning.
//!
//! [`PcdReader`] streams: `ascii` and `binary` data are read chunk by chunk, so memory is
//! bounded by the chunk. `binary_compressed` data is one LZF block by the format's design
//! (all x, then all y, …), so it is decompressed whole: bounded by the file (its header's
//! sizes are checked against the file first), not by the chunk.

use std::io::{BufRead, Write};
use std::ops::ControlFlow;

use super::chunk::{
    Attributes, ChunkBuilder, CloudHeader, dropped_warning, io_err, read_line_limited,
};
use super::{FormatError, Location, is_intensity, is_ring, lzf};
use crate::cloud::{PointCloud, ReturnType};

const F: &str = "PCD";
/// The longest header or ascii data line accepted.
const MAX_LINE: usize = 1 << 20;

#[derive(Clone, Debug)]
struct Field {
    name: String,
    size: usize,
    kind: u8, // b'F', b'I', b'U'
    count: usize,
    offset: usize,
}

impl Field {
    fn read(&self, b: &[u8]) -> f64 {
        match (self.kind, self.size) {
            (b'F', 4) => f64::from(f32::from_le_bytes(b[..4].try_into().unwrap_or_default())),
            (b'F', 8) => f64::from_le_bytes(b[..8].try_into().unwrap_or_default()),
            (b'U', 1) => f64::from(b[0]),
            (b'I', 1) => f64::from(b[0] as i8),
            (b'U', 2) => f64::from(u16::from_le_bytes([b[0], b[1]])),
            (b'I', 2) => f64::from(i16::from_le_bytes([b[0], b[1]])),
            (b'U', 4) => f64::from(u32::from_le_bytes(b[..4].try_into().unwrap_or_default())),
            (b'I', 4) => f64::from(i32::from_le_bytes(b[..4].try_into().unwrap_or_default())),
            (b'U', 8) => u64::from_le_bytes(b[..8].try_into().unwrap_or_default()) as f64,
            (b'I', 8) => i64::from_le_bytes(b[..8].try_into().unwrap_or_default()) as f64,
            _ => f64::NAN,
        }
    }
}

fn err(loc: Location, m: impl Into<String>) -> FormatError {
    FormatError::new(F, loc, m)
}

enum Data {
    Ascii,
    Binary,
    /// The decompressed block and where each field's column starts in it.
    Compressed {
        raw: Vec<u8>,
        starts: Vec<usize>,
    },
}

/// A PCD file read chunk by chunk.
pub struct PcdReader<R> {
    src: R,
    fields: Vec<Field>,
    record: usize,
    n: usize,
    data: Data,
    xyz: [usize; 3],
    i_int: Option<usize>,
    i_ring: Option<usize>,
    i_rgb: Option<usize>,
    i_rgb3: Option<[usize; 3]>,
    rgb_scale: Option<f64>,
    /// Ascii: the first value of each field on a line.
    value_starts: Vec<usize>,
    values_per_point: usize,
    /// The fields decoded.
    wanted: Vec<usize>,
    done: usize,
    line_no: usize,
    byte_pos: u64,
    organised: bool,
    dropped: u64,
    warnings: Vec<String>,
    finished: bool,
    header: CloudHeader,
    line: Vec<u8>,
    buf: Vec<u8>,
}

/// Parses a PCD file's bytes, whole.
pub fn read_pcd(bytes: &[u8]) -> Result<PointCloud, FormatError> {
    let mut r = PcdReader::new(bytes, bytes.len() as u64)?;
    super::read_all_chunks(|max| r.read_chunk(max))
}

/// The header's entries as written, before they are checked against each other.
#[derive(Default)]
struct RawHeader {
    /// From FIELDS, with the defaults (F4, count 1) until [`RawHeader::layout`].
    fields: Vec<Field>,
    sizes: Vec<usize>,
    types: Vec<u8>,
    counts: Vec<usize>,
    points: Option<usize>,
    width: Option<usize>,
    height: Option<usize>,
    /// The DATA entry, lower case.
    data_kind: String,
    /// Bytes of header read: where the data starts.
    pos: u64,
    /// Lines of header read, the DATA line included.
    line_no: usize,
}

/// Reads header lines up to and including DATA.
fn read_header(src: &mut impl BufRead) -> Result<RawHeader, FormatError> {
    let mut h = RawHeader::default();
    let mut raw_line = Vec::new();
    loop {
        let got = read_line_limited(src, &mut raw_line, MAX_LINE)
            .map_err(|e| io_err(F, Location::Line(h.line_no + 1), e))?
            .map_err(|()| {
                err(
                    Location::Line(h.line_no + 1),
                    "a header line is longer than 1 MiB: is this a PCD file?",
                )
            })?;
        if got == 0 || raw_line.last() != Some(&b'\n') {
            return Err(err(
                Location::Line(h.line_no + 1),
                "the header ends before its DATA line",
            ));
        }
        h.line_no += 1;
        h.pos += got as u64;
        let line = String::from_utf8_lossy(&raw_line).trim().to_string();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        if h.entry(&line)?.is_break() {
            return Ok(h);
        }
    }
}

impl RawHeader {
    /// One header line (not empty, not a comment); `Break` after DATA.
    fn entry(&mut self, line: &str) -> Result<ControlFlow<()>, FormatError> {
        let line_no = self.line_no;
        let mut it = line.split_whitespace();
        let key = it.next().unwrap_or("").to_ascii_uppercase();
        let rest: Vec<&str> = it.collect();
        let parse_usize = |v: &str| {
            v.parse::<usize>().map_err(|_| {
                err(
                    Location::Line(line_no),
                    format!("`{v}` is not a count in `{key}`"),
                )
            })
        };
        match key.as_str() {
            "VERSION" | "VIEWPOINT" => {}
            "FIELDS" | "COLUMNS" => {
                self.fields = rest
                    .iter()
                    .map(|n| Field {
                        name: n.to_ascii_lowercase(),
                        size: 4,
                        kind: b'F',
                        count: 1,
                        offset: 0,
                    })
                    .collect()
            }
            "SIZE" => {
                self.sizes = rest
                    .iter()
                    .map(|v| parse_usize(v))
                    .collect::<Result<_, _>>()?
            }
            "TYPE" => {
                self.types = rest
                    .iter()
                    .map(|v| v.bytes().next().unwrap_or(b'?').to_ascii_uppercase())
                    .collect()
            }
            "COUNT" => {
                self.counts = rest
                    .iter()
                    .map(|v| parse_usize(v))
                    .collect::<Result<_, _>>()?
            }
            "WIDTH" => self.width = Some(parse_usize(rest.first().unwrap_or(&""))?),
            "HEIGHT" => self.height = Some(parse_usize(rest.first().unwrap_or(&""))?),
            "POINTS" => self.points = Some(parse_usize(rest.first().unwrap_or(&""))?),
            "DATA" => {
                self.data_kind = rest
                    .first()
                    .map(|s| s.to_ascii_lowercase())
                    .unwrap_or_default();
                return Ok(ControlFlow::Break(()));
            }
            other => {
                return Err(err(
                    Location::Line(line_no),
                    format!("unknown header entry `{other}`: is this a PCD file?"),
                ));
            }
        }
        Ok(ControlFlow::Continue(()))
    }

    /// Gives each field its SIZE, TYPE, COUNT and offset in a record, checking that the
    /// lists match FIELDS; the record's length in bytes.
    fn layout(&mut self) -> Result<usize, FormatError> {
        if self.fields.is_empty() {
            return Err(err(Location::None, "the header names no FIELDS"));
        }
        let n_fields = self.fields.len();
        for (what, len) in [("SIZE", self.sizes.len()), ("TYPE", self.types.len())] {
            if len != n_fields && !(len == 0 && self.data_kind == "ascii") {
                return Err(err(
                    Location::None,
                    format!("{what} lists {len} entries for {n_fields} fields"),
                ));
            }
        }
        if !self.counts.is_empty() && self.counts.len() != n_fields {
            return Err(err(
                Location::None,
                format!(
                    "COUNT lists {} entries for {n_fields} fields",
                    self.counts.len()
                ),
            ));
        }
        let mut offset = 0;
        for (k, f) in self.fields.iter_mut().enumerate() {
            f.size = self.sizes.get(k).copied().unwrap_or(4);
            f.kind = self.types.get(k).copied().unwrap_or(b'F');
            f.count = self.counts.get(k).copied().unwrap_or(1);
            if !matches!(
                (f.kind, f.size),
                (b'F', 4 | 8) | (b'U' | b'I', 1 | 2 | 4 | 8)
            ) {
                return Err(err(
                    Location::None,
                    format!(
                        "field `{}` has unsupported TYPE {} SIZE {}",
                        f.name, f.kind as char, f.size
                    ),
                ));
            }
            if f.count == 0 || f.count > 4096 {
                return Err(err(
                    Location::None,
                    format!("field `{}` has COUNT {}", f.name, f.count),
                ));
            }
            f.offset = offset;
            offset += f.size * f.count;
        }
        Ok(offset)
    }

    /// The number of points: POINTS, or WIDTH × HEIGHT, which must agree when both are given.
    fn point_count(&self) -> Result<usize, FormatError> {
        let height_v = self.height.unwrap_or(1);
        let wh = self.width.map(|w| w.checked_mul(height_v));
        match (self.points, wh) {
            (_, Some(None)) => Err(err(
                Location::None,
                "WIDTH × HEIGHT overflows: the header is damaged",
            )),
            (Some(p), Some(Some(wh))) if p != wh => Err(err(
                Location::None,
                format!(
                    "WIDTH {} × HEIGHT {height_v} = {wh} points, but POINTS says {p}: the header contradicts itself; correct WIDTH, HEIGHT or POINTS",
                    self.width.unwrap_or(0)
                ),
            )),
            (Some(p), _) => Ok(p),
            (None, Some(Some(wh))) => Ok(wh),
            (None, None) => Err(err(
                Location::None,
                "the header gives neither POINTS nor WIDTH",
            )),
        }
    }
}

/// Which fields become coordinates and attributes.
struct Columns {
    xyz: [usize; 3],
    i_int: Option<usize>,
    i_ring: Option<usize>,
    /// Packed `rgb`/`rgba` (4 bytes).
    i_rgb: Option<usize>,
    /// Separate `r`, `g`, `b` channels (only without a packed one).
    i_rgb3: Option<[usize; 3]>,
    /// 1 for 8-bit channels; otherwise decided on the first chunk.
    rgb_scale: Option<f64>,
}

impl Columns {
    fn find(fields: &[Field]) -> Result<Self, FormatError> {
        let find = |names: &[&str]| fields.iter().position(|f| names.contains(&f.name.as_str()));
        let xyz = match (find(&["x"]), find(&["y"]), find(&["z"])) {
            (Some(x), Some(y), Some(z)) => [x, y, z],
            _ => return Err(err(Location::None, "the cloud has no x, y, z fields")),
        };
        let i_rgb = find(&["rgb", "rgba"]).filter(|&k| fields[k].size == 4);
        let i_rgb3 = match (
            find(&["r", "red"]),
            find(&["g", "green"]),
            find(&["b", "blue"]),
        ) {
            (Some(r), Some(g), Some(b)) if i_rgb.is_none() => Some([r, g, b]),
            _ => None,
        };
        Ok(Self {
            xyz,
            i_int: fields.iter().position(|f| is_intensity(&f.name)),
            i_ring: fields.iter().position(|f| is_ring(&f.name)),
            i_rgb,
            i_rgb3,
            rgb_scale: i_rgb3.and_then(|c| c.iter().all(|&k| fields[k].size == 1).then_some(1.0)),
        })
    }

    /// The fields decoded, in the order ascii values are checked.
    fn wanted(&self) -> Vec<usize> {
        let mut wanted = self.xyz.to_vec();
        wanted.extend(self.i_int);
        wanted.extend(self.i_ring);
        wanted.extend(self.i_rgb);
        wanted.extend(self.i_rgb3.iter().flatten());
        wanted
    }
}

/// Checks that binary data holds the `n` records of `record` bytes the header announces
/// (`data_len` bytes follow the header); more is a warning.
fn check_binary(
    n: usize,
    record: usize,
    data_len: u64,
    total_len: u64,
    warnings: &mut Vec<String>,
) -> Result<(), FormatError> {
    let need = (n as u64)
        .checked_mul(record as u64)
        .ok_or_else(|| err(Location::None, "point count overflows"))?;
    if data_len < need {
        return Err(err(
            Location::Byte(total_len),
            format!(
                "the file ends after {} of {n} points ({need} data bytes expected)",
                data_len / record.max(1) as u64
            ),
        ));
    }
    if data_len > need {
        let extra = data_len - need;
        warnings.push(format!(
            "{extra} bytes follow the {n} points the header announces (room for {} more of {record} bytes) and were ignored: is POINTS right?",
            extra / record.max(1) as u64
        ));
    }
    Ok(())
}

/// Reads and decompresses `binary_compressed` data at byte `pos` (`data_len` bytes follow
/// the header), checking its sizes against the header and the file before allocating.
fn read_compressed(
    src: &mut impl BufRead,
    fields: &[Field],
    n: usize,
    record: usize,
    pos: u64,
    data_len: u64,
    warnings: &mut Vec<String>,
) -> Result<Data, FormatError> {
    let mut sizes = [0u8; 8];
    src.read_exact(&mut sizes).map_err(|_| {
        err(
            Location::Byte(pos),
            "binary_compressed data has no size header",
        )
    })?;
    let csize = u32::from_le_bytes(sizes[0..4].try_into().unwrap_or_default()) as u64;
    let usize_ = u32::from_le_bytes(sizes[4..8].try_into().unwrap_or_default()) as u64;
    if Some(usize_) != (n as u64).checked_mul(record as u64) {
        return Err(err(
            Location::Byte(pos + 4),
            format!("uncompressed size {usize_} does not match {n} points of {record} bytes"),
        ));
    }
    if usize_ / 140 > csize + 1 {
        return Err(err(
            Location::Byte(pos),
            format!("{csize} compressed bytes cannot hold {usize_} bytes of points"),
        ));
    }
    let held = data_len.saturating_sub(8);
    if csize > held {
        return Err(err(
            Location::Byte(pos),
            format!("compressed data claims {csize} bytes, the file holds {held}"),
        ));
    }
    if held > csize {
        warnings.push(format!(
            "{} bytes follow the compressed block of {csize} bytes and were ignored",
            held - csize
        ));
    }
    let mut comp = vec![0u8; csize as usize];
    src.read_exact(&mut comp)
        .map_err(|e| io_err(F, Location::Byte(pos + 8), e))?;
    let raw =
        lzf::decompress(&comp, usize_ as usize).map_err(|m| err(Location::Byte(pos + 8), m))?;
    // Field-major after decompression: all x, then all y, …
    let mut starts = Vec::with_capacity(fields.len());
    let mut s = 0;
    for f in fields {
        starts.push(s);
        s += n * f.size * f.count;
    }
    Ok(Data::Compressed { raw, starts })
}

impl<R: BufRead> PcdReader<R> {
    /// Reads the header; `total_len` is the size of the whole file, against which the
    /// header's counts are checked before anything is allocated.
    pub fn new(mut src: R, total_len: u64) -> Result<Self, FormatError> {
        let mut h = read_header(&mut src)?;
        let record = h.layout()?;
        let n = h.point_count()?;
        let cols = Columns::find(&h.fields)?;
        let fields = std::mem::take(&mut h.fields);
        let data_len = total_len.saturating_sub(h.pos);
        let mut warnings = Vec::new();
        let data = match h.data_kind.as_str() {
            "ascii" => Data::Ascii,
            "binary" => {
                check_binary(n, record, data_len, total_len, &mut warnings)?;
                Data::Binary
            }
            "binary_compressed" => {
                read_compressed(&mut src, &fields, n, record, h.pos, data_len, &mut warnings)?
            }
            other => {
                return Err(err(
                    Location::Line(h.line_no),
                    format!("DATA `{other}` is not ascii, binary or binary_compressed"),
                ));
            }
        };
        let value_starts: Vec<usize> = fields
            .iter()
            .scan(0, |acc, f| {
                let s = *acc;
                *acc += f.count;
                Some(s)
            })
            .collect();
        let values_per_point = fields.iter().map(|f| f.count).sum();
        let header = CloudHeader {
            points: Some(n as u64),
            bounds: None,
            attributes: Attributes {
                intensity: cols.i_int.is_some(),
                ring: cols.i_ring.is_some(),
                rgb: cols.i_rgb.is_some() || cols.i_rgb3.is_some(),
                ..Default::default()
            },
        };
        Ok(Self {
            src,
            fields,
            record,
            n,
            data,
            wanted: cols.wanted(),
            xyz: cols.xyz,
            i_int: cols.i_int,
            i_ring: cols.i_ring,
            i_rgb: cols.i_rgb,
            i_rgb3: cols.i_rgb3,
            rgb_scale: cols.rgb_scale,
            value_starts,
            values_per_point,
            done: 0,
            line_no: h.line_no,
            byte_pos: h.pos,
            organised: h.height.unwrap_or(1) > 1,
            dropped: 0,
            warnings,
            finished: false,
            header,
            line: Vec::new(),
            buf: Vec::new(),
        })
    }

    /// What the PCD header says (point count, attributes).
    pub fn header(&self) -> &CloudHeader {
        &self.header
    }

    /// What reading noticed (points left out, bytes ignored); complete once
    /// [`Self::read_chunk`] has returned `None`.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The next at most `max_points` points (fewer when some are dropped), `None` at the end.
    pub fn read_chunk(&mut self, max_points: usize) -> Result<Option<PointCloud>, FormatError> {
        if self.finished {
            return Ok(None);
        }
        let take = max_points.max(1).min(self.n - self.done);
        let mut b = ChunkBuilder::new(self.header.attributes, take.min(1 << 20));
        let mut rgb3: Vec<[f64; 3]> = Vec::new();
        match self.data {
            Data::Binary => self.read_binary(take, &mut b, &mut rgb3)?,
            Data::Compressed { .. } => self.read_compressed(take, &mut b, &mut rgb3),
            Data::Ascii => self.read_ascii(take, &mut b, &mut rgb3)?,
        }
        self.done += take;
        self.dropped += b.dropped;
        self.push_rgb3(&mut b, &rgb3);
        if self.done == self.n {
            self.finish()?;
        }
        Ok(Some(b.finish()))
    }

    /// `take` records of binary data.
    fn read_binary(
        &mut self,
        take: usize,
        b: &mut ChunkBuilder,
        rgb3: &mut Vec<[f64; 3]>,
    ) -> Result<(), FormatError> {
        let bytes = take * self.record;
        self.buf.resize(bytes, 0);
        self.src
            .read_exact(&mut self.buf)
            .map_err(|e| io_err(F, Location::Byte(self.byte_pos), e))?;
        self.byte_pos += bytes as u64;
        let (buf, fields, rec) = (&self.buf, &self.fields, self.record);
        let xyz_f32 = self
            .xyz
            .iter()
            .all(|&k| fields[k].kind == b'F' && fields[k].size == 4);
        let attributes = self.i_int.is_some()
            || self.i_ring.is_some()
            || self.i_rgb.is_some()
            || self.i_rgb3.is_some();
        if xyz_f32 && !attributes {
            // The common x y z float32 cloud: no per-field dispatch.
            let at = self.xyz.map(|k| fields[k].offset);
            let f = |r: &[u8], o: usize| {
                f64::from(f32::from_le_bytes(
                    r[o..o + 4].try_into().unwrap_or_default(),
                ))
            };
            for r in buf.chunks_exact(rec) {
                b.accept([f(r, at[0]), f(r, at[1]), f(r, at[2])]);
            }
            return Ok(());
        }
        for p in 0..take {
            let at = |k: usize| &buf[p * rec + fields[k].offset..];
            let v = |k: usize| fields[k].read(at(k));
            let bits = |k: usize| u32::from_le_bytes(at(k)[..4].try_into().unwrap_or_default());
            self.push_point(b, rgb3, v, bits);
        }
        Ok(())
    }

    /// The next `take` points of the decompressed (field-major) block.
    fn read_compressed(&self, take: usize, b: &mut ChunkBuilder, rgb3: &mut Vec<[f64; 3]>) {
        let Data::Compressed { raw, starts } = &self.data else {
            return;
        };
        let fields = &self.fields;
        for p in self.done..self.done + take {
            let at = |k: usize| &raw[starts[k] + p * fields[k].size * fields[k].count..];
            let v = |k: usize| fields[k].read(at(k));
            let bits = |k: usize| u32::from_le_bytes(at(k)[..4].try_into().unwrap_or_default());
            self.push_point(b, rgb3, v, bits);
        }
    }

    /// `take` points from ascii lines (blank lines skipped).
    fn read_ascii(
        &mut self,
        take: usize,
        b: &mut ChunkBuilder,
        rgb3: &mut Vec<[f64; 3]>,
    ) -> Result<(), FormatError> {
        let mut got = 0;
        while got < take {
            let line_no = self.line_no + 1;
            let len = read_line_limited(&mut self.src, &mut self.line, MAX_LINE)
                .map_err(|e| io_err(F, Location::Line(line_no), e))?
                .map_err(|()| err(Location::Line(line_no), "a data line is longer than 1 MiB"))?;
            if len == 0 {
                return Err(err(
                    Location::Line(line_no),
                    format!(
                        "the header says {} points, the data holds {}",
                        self.n,
                        self.done + got
                    ),
                ));
            }
            self.line_no = line_no;
            let text = String::from_utf8_lossy(&self.line);
            let toks: Vec<&str> = text.split_whitespace().collect();
            if toks.is_empty() {
                continue;
            }
            if toks.len() < self.values_per_point {
                return Err(err(
                    Location::Line(line_no),
                    format!(
                        "{} values, the fields need {}",
                        toks.len(),
                        self.values_per_point
                    ),
                ));
            }
            let mut bad = None;
            let starts = &self.value_starts;
            let v = |k: usize| -> f64 {
                let t = toks[starts[k]];
                t.parse().unwrap_or(f64::NAN)
            };
            for &k in &self.wanted {
                let t = toks[starts[k]];
                if t.parse::<f64>().is_err() {
                    bad = Some(t.to_string());
                }
            }
            if let Some(t) = bad {
                return Err(err(
                    Location::Line(line_no),
                    format!("`{t}` is not a number"),
                ));
            }
            let fields = &self.fields;
            let bits = |k: usize| {
                let x = v(k);
                if fields[k].kind == b'F' {
                    (x as f32).to_bits()
                } else {
                    x as u32
                }
            };
            self.push_point(b, rgb3, v, bits);
            got += 1;
        }
        Ok(())
    }

    /// Separate r, g, b channels of the chunk's kept points into its colours, as 8 bits.
    fn push_rgb3(&mut self, b: &mut ChunkBuilder, rgb3: &[[f64; 3]]) {
        if let Some(rgb) = b.rgb.as_mut().filter(|_| self.i_rgb3.is_some()) {
            // 8-bit or 16-bit channels: decided on the first chunk, kept for the file.
            let scale = *self.rgb_scale.get_or_insert_with(|| {
                if rgb3.iter().flatten().any(|&v| v > 255.0) {
                    1.0 / 257.0
                } else {
                    1.0
                }
            });
            rgb.extend(
                rgb3.iter()
                    .map(|c| c.map(|v| (v * scale).clamp(0.0, 255.0) as u8)),
            );
        }
    }

    /// One point into the chunk (dropped there when its coordinates are not usable).
    fn push_point(
        &self,
        b: &mut ChunkBuilder,
        rgb3: &mut Vec<[f64; 3]>,
        v: impl Fn(usize) -> f64,
        bits: impl Fn(usize) -> u32,
    ) {
        if !b.accept(self.xyz.map(&v)) {
            return;
        }
        if let (Some(k), Some(out)) = (self.i_int, b.intensity.as_mut()) {
            out.push(v(k) as f32);
        }
        if let (Some(k), Some(out)) = (self.i_ring, b.ring.as_mut()) {
            let r = v(k);
            out.push(if r.is_finite() {
                r.clamp(0.0, 65535.0) as u16
            } else {
                0
            });
        }
        if let (Some(k), Some(out)) = (self.i_rgb, b.rgb.as_mut()) {
            let c = bits(k);
            out.push([(c >> 16) as u8, (c >> 8) as u8, c as u8]);
        }
        if let Some(c) = self.i_rgb3 {
            rgb3.push(c.map(&v));
        }
    }

    /// After the last point: ascii lines the header does not count, and the drop count.
    fn finish(&mut self) -> Result<(), FormatError> {
        self.finished = true;
        if matches!(self.data, Data::Ascii) {
            let mut extra = 0u64;
            let first_extra = self.line_no + 1;
            loop {
                match read_line_limited(&mut self.src, &mut self.line, MAX_LINE) {
                    Ok(Ok(0)) => break,
                    Ok(Ok(_)) => {
                        if !self.line.iter().all(u8::is_ascii_whitespace) {
                            extra += 1;
                        }
                    }
                    // A line too long to be a point: counted, and the rest not read.
                    Ok(Err(())) => {
                        extra += 1;
                        break;
                    }
                    Err(e) => return Err(io_err(F, Location::Line(first_extra), e)),
                }
            }
            if extra > 0 {
                self.warnings.push(format!(
                    "{extra} data lines from line {first_extra} on follow the {} points the header announces and were ignored: is POINTS right?",
                    self.n
                ));
            }
        }
        if let Some(w) = dropped_warning(self.dropped, self.n as u64, self.organised) {
            self.warnings.push(w);
        }
        Ok(())
    }
}

/// Writes a binary PCD with x y z (relative to nothing: absolute f32 unless the cloud's
/// origin is large, then F8 doubles), intensity, ring, azimuth_deg, time_us (absolute, F8),
/// return.
pub fn write_pcd(out: &mut impl Write, cloud: &PointCloud) -> std::io::Result<()> {
    let big = needs_f8(cloud);
    write_pcd_header(out, &cloud.len().to_string(), big)?;
    write_pcd_points(out, cloud, big)
}

/// Whether a cloud's x, y, z need doubles in a PCD.
pub fn needs_f8(cloud: &PointCloud) -> bool {
    cloud.origin.iter().any(|v| v.abs() >= 1e4)
}

/// The header of [`write_pcd`] with `count` (digits) as WIDTH and POINTS.
pub fn write_pcd_header(out: &mut impl Write, count: &str, big: bool) -> std::io::Result<()> {
    let xyz_size = if big { 8 } else { 4 };
    writeln!(
        out,
        "# .PCD v0.7 - Point Cloud Data file format (written by tiepoint)"
    )?;
    writeln!(out, "VERSION 0.7")?;
    writeln!(
        out,
        "FIELDS x y z intensity ring azimuth_deg time_us return"
    )?;
    writeln!(out, "SIZE {xyz_size} {xyz_size} {xyz_size} 4 2 4 8 1")?;
    writeln!(out, "TYPE F F F F U F F U")?;
    writeln!(out, "COUNT 1 1 1 1 1 1 1 1")?;
    writeln!(
        out,
        "WIDTH {count}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {count}\nDATA binary"
    )
}

/// The records of [`write_pcd`] for `cloud`'s points.
pub fn write_pcd_points(
    out: &mut impl Write,
    cloud: &PointCloud,
    big: bool,
) -> std::io::Result<()> {
    let xyz_size = if big { 8 } else { 4 };
    let n = cloud.len();
    let start = cloud.meta.start_time_us.unwrap_or(0) as f64;
    let mut buf = Vec::with_capacity(n * (3 * xyz_size + 19));
    for i in 0..n {
        let p = cloud.position_f64(i);
        for v in p {
            if big {
                buf.extend_from_slice(&v.to_le_bytes());
            } else {
                buf.extend_from_slice(&(v as f32).to_le_bytes());
            }
        }
        let get = |v: &Option<Vec<f32>>| v.as_ref().map_or(0.0, |v| v[i]);
        buf.extend_from_slice(&get(&cloud.intensity).to_le_bytes());
        buf.extend_from_slice(&cloud.ring.as_ref().map_or(0, |r| r[i]).to_le_bytes());
        buf.extend_from_slice(&get(&cloud.azimuth_deg).to_le_bytes());
        let t = cloud
            .time_offset_us
            .as_ref()
            .map_or(f64::NAN, |t| start + f64::from(t[i]));
        buf.extend_from_slice(&t.to_le_bytes());
        buf.push(
            cloud
                .return_type
                .as_ref()
                .map_or(ReturnType::Single, |r| r[i])
                .code(),
        );
    }
    out.write_all(&buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_coordinate_of_a_type_pcd_does_not_have_is_refused_naming_it() {
        let half = b"VERSION .7\nFIELDS x y z\nSIZE 2 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
        let e = read_pcd(half).unwrap_err().to_string();
        assert!(e.contains("field `x` has unsupported TYPE F SIZE 2"), "{e}");
    }

    #[test]
    fn ascii_binary_and_compressed_agree() {
        let ascii = b"VERSION .7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA ascii\n1 2 3 10\n4 5 6 20\nnan nan nan 0\n";
        let a = read_pcd(ascii).unwrap();
        assert_eq!(a.len(), 2);
        assert_eq!(a.intensity.as_ref().unwrap()[1], 20.0);

        let mut header = b"VERSION .7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\nPOINTS 2\n".to_vec();
        let pts = [[1f32, 2., 3., 10.], [4., 5., 6., 20.]];
        let mut bin = header.clone();
        bin.extend_from_slice(b"DATA binary\n");
        for p in pts {
            for v in p {
                bin.extend_from_slice(&v.to_le_bytes());
            }
        }
        let b = read_pcd(&bin).unwrap();
        assert_eq!(b.positions, a.positions);

        let mut field_major = Vec::new();
        for k in 0..4 {
            for p in pts {
                field_major.extend_from_slice(&p[k].to_le_bytes());
            }
        }
        let comp = lzf::compress(&field_major);
        header.extend_from_slice(b"DATA binary_compressed\n");
        header.extend_from_slice(&(comp.len() as u32).to_le_bytes());
        header.extend_from_slice(&(field_major.len() as u32).to_le_bytes());
        header.extend_from_slice(&comp);
        let c = read_pcd(&header).unwrap();
        assert_eq!(c.positions, a.positions);
        assert_eq!(c.intensity, a.intensity);

        // Bytes after the compressed block are reported with their number.
        header.extend_from_slice(&[0; 7]);
        let mut r = PcdReader::new(&header[..], header.len() as u64).unwrap();
        while r.read_chunk(1).unwrap().is_some() {}
        assert!(
            r.warnings()
                .iter()
                .any(|w| w.contains("7 bytes follow the compressed block of")),
            "{:?}",
            r.warnings()
        );
    }

    #[test]
    fn lying_header_is_an_error_not_an_allocation() {
        let bad = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 4000000000\nHEIGHT 1\nPOINTS 4000000000\nDATA binary\n\0\0\0\0";
        let e = read_pcd(bad).unwrap_err().to_string();
        assert!(e.contains("ends after 0 of 4000000000 points"), "{e}");
    }
}
