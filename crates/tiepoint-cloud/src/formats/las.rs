//! LAS 1.2–1.4 and LAZ through the `las` crate (LAZ via `laz`).

use std::path::Path;

use super::chunk::{Attributes, ChunkBuilder, CloudHeader, dropped_warning};
use super::{FormatError, Location};
use crate::cloud::{PointCloud, ReturnType};

/// Reads a whole LAS/LAZ file.
pub fn read_las(path: &Path) -> Result<PointCloud, FormatError> {
    let mut r = LasReader::open(path)?;
    super::read_all_chunks(|max| r.read_chunk(max))
}

/// A LAS/LAZ file read chunk by chunk through the `las` crate's streaming reader.
pub struct LasReader {
    reader: las::Reader,
    fmt: &'static str,
    n: u64,
    done: u64,
    /// GPS time of the file's first point: times are offsets from it.
    t0: Option<f64>,
    buf: Vec<las::Point>,
    dropped: u64,
    warnings: Vec<String>,
    finished: bool,
    header: CloudHeader,
}

/// The largest |coordinate| a LAS header may make reachable (i32 × scale + offset): beyond
/// it every coordinate is nonsense or overflows.
const MAX_REACH: f64 = 1e12;

/// A header number as a person reads it: 1e308, not 309 digits.
fn num(v: f64) -> String {
    if v != 0.0 && v.is_finite() && !(1e-6..1e9).contains(&v.abs()) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// A point record's extra bytes beyond its format's are at most this many (real files add
/// tens).
const MAX_EXTRA_BYTES: u32 = 1024;

/// The bytes of a LAS point format's record (LAS 1.4, table 7 ff.); `None` for no format.
fn point_record_bytes(format: u8) -> Option<u32> {
    Some(match format {
        0 => 20,
        1 => 28,
        2 => 26,
        3 => 34,
        4 => 57,
        5 => 63,
        6 => 30,
        7 => 36,
        8 => 38,
        9 => 59,
        10 => 67,
        _ => return None,
    })
}

/// The `las` and `laz` crates allocate by two sizes read from the file: the first EVLR's
/// length and a LAZ chunk table's entry count. Both are checked against the file here, so
/// a hostile file is refused instead of aborting the program for lack of memory.
fn check_sizes_the_las_crate_trusts(
    path: &Path,
    raw: &las::raw::Header,
    compressed: bool,
    file_len: u64,
) -> Result<(), (u64, String)> {
    use std::io::{Read, Seek, SeekFrom};
    let mut f = std::fs::File::open(path).map_err(|x| (0, format!("cannot read the file: {x}")))?;
    let mut at = |pos: u64, buf: &mut [u8]| -> bool {
        f.seek(SeekFrom::Start(pos)).is_ok() && f.read_exact(buf).is_ok()
    };
    if let Some(evlr) = &raw.evlr {
        let start = evlr.start_of_first_evlr;
        let mut len = [0u8; 8];
        if !at(start.saturating_add(20), &mut len)
            || start
                .saturating_add(60)
                .saturating_add(u64::from_le_bytes(len))
                > file_len
        {
            return Err((
                235,
                format!(
                    "the header puts an extended VLR at byte {start} that does not fit in the {file_len}-byte file"
                ),
            ));
        }
    }
    if compressed {
        let data = u64::from(raw.offset_to_point_data);
        let mut b = [0u8; 8];
        if !at(data, &mut b) {
            return Err((
                data,
                "the LAZ data ends before its chunk table offset".into(),
            ));
        }
        let mut table = i64::from_le_bytes(b);
        if table <= data as i64 {
            // Written at the end when the writer could not seek back.
            if file_len < 8 || !at(file_len - 8, &mut b) {
                return Err((data, "the LAZ chunk table offset cannot be read".into()));
            }
            table = i64::from_le_bytes(b);
        }
        if table > data as i64 {
            let mut n = [0u8; 4];
            if !at(table as u64 + 4, &mut n) {
                return Err((
                    data,
                    format!("the LAZ chunk table offset {table} is beyond the end of the file"),
                ));
            }
            let chunks = u64::from(u32::from_le_bytes(n));
            // Each chunk holds at least one point, stored whole (≥ 20 bytes).
            if chunks > file_len.saturating_sub(data) / 20 + 1 {
                return Err((
                    table as u64 + 4,
                    format!(
                        "the LAZ chunk table claims {chunks} chunks, more than the {file_len}-byte file can hold"
                    ),
                ));
            }
        }
    }
    Ok(())
}

impl LasReader {
    /// Reads and checks the header (scale, offset, point count against the file's size,
    /// bounds); no point is read yet.
    pub fn open(path: &Path) -> Result<Self, FormatError> {
        let fmt = if path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("laz"))
        {
            "LAZ"
        } else {
            "LAS"
        };
        let e = |at: Location, m: String| FormatError::new(fmt, at, m);
        let file = std::fs::File::open(path)
            .map_err(|x| e(Location::None, format!("cannot read the file: {x}")))?;
        let file_len = file.metadata().map(|m| m.len()).unwrap_or(0);
        let raw = las::raw::Header::read_from(std::io::BufReader::new(file))
            .map_err(|x| e(Location::None, format!("the header cannot be read: {x}")))?;
        // The header's own size (byte 94) and the point record's (byte 105), against what
        // the version and the point format need: a header of 0 bytes was taken, and a
        // record of 65,535 bytes had `extract` allocate 7 GB before it failed.
        let least = match (raw.version.major, raw.version.minor) {
            (1, 0..=2) => 227u16,
            (1, 3) => 235,
            _ => 375,
        };
        if raw.header_size < least || u32::from(raw.header_size) > raw.offset_to_point_data {
            return Err(e(
                Location::Byte(94),
                format!(
                    "the header says it is {} bytes long, but a LAS {}.{} header is at least {least} bytes and ends before the points (byte {}): the file is damaged",
                    raw.header_size, raw.version.major, raw.version.minor, raw.offset_to_point_data
                ),
            ));
        }
        let base = point_record_bytes(raw.point_data_record_format & 0x3f);
        let record = u32::from(raw.point_data_record_length);
        match base {
            None => {
                return Err(e(
                    Location::Byte(104),
                    format!(
                        "point format {} is not a LAS point format (0–10)",
                        raw.point_data_record_format & 0x3f
                    ),
                ));
            }
            Some(b) if record < b || record > b + MAX_EXTRA_BYTES => {
                return Err(e(
                    Location::Byte(105),
                    format!(
                        "the point records are {record} bytes, but point format {} takes {b} bytes and at most {MAX_EXTRA_BYTES} extra: the file is damaged",
                        raw.point_data_record_format & 0x3f
                    ),
                ));
            }
            Some(_) => {}
        }
        // Scale and offset: byte offsets of the fields in the public header block.
        let axes = [
            ("x", raw.x_scale_factor, raw.x_offset, 131, 155),
            ("y", raw.y_scale_factor, raw.y_offset, 139, 163),
            ("z", raw.z_scale_factor, raw.z_offset, 147, 171),
        ];
        for (axis, scale, offset, at_scale, at_offset) in axes {
            if !scale.is_finite() || scale == 0.0 || scale.abs() * 2f64.powi(31) > MAX_REACH {
                return Err(e(
                    Location::Byte(at_scale),
                    format!(
                        "the header's {axis} scale factor is {}: every coordinate would be nonsense (expected a small positive number such as 0.001); the file is damaged",
                        num(scale)
                    ),
                ));
            }
            if !offset.is_finite() || offset.abs() > MAX_REACH {
                return Err(e(
                    Location::Byte(at_offset),
                    format!(
                        "the header's {axis} offset is {}: every coordinate would be nonsense (beyond ±{MAX_REACH:e}); the file is damaged",
                        num(offset)
                    ),
                ));
            }
        }
        let n = raw
            .large_file
            .as_ref()
            .map(|l| l.number_of_point_records)
            .filter(|&c| c > 0)
            .unwrap_or(u64::from(raw.number_of_point_records));
        let compressed = raw.point_data_record_format & 0xc0 != 0;
        let record = u64::from(raw.point_data_record_length).max(1);
        let start = u64::from(raw.offset_to_point_data);
        if compressed {
            // LAZ compresses roughly 10×; a point record is ≥ 20 bytes.
            if n > file_len.saturating_mul(40) / 20 + 1 {
                return Err(e(
                    Location::Byte(107),
                    format!(
                        "the header claims {n} points, more than a {file_len}-byte file can hold"
                    ),
                ));
            }
        } else if start.saturating_add(n.saturating_mul(record)) > file_len {
            return Err(e(
                Location::Byte(107),
                format!(
                    "the header claims {n} points of {record} bytes from byte {start}, but the file ends at byte {file_len} (room for {}): the file is cut short or its header is wrong",
                    file_len.saturating_sub(start) / record
                ),
            ));
        }
        check_sizes_the_las_crate_trusts(path, &raw, compressed, file_len)
            .map_err(|(at, m)| e(Location::Byte(at), m))?;
        let reader = las::Reader::from_path(path).map_err(|x| e(Location::None, x.to_string()))?;
        let h = reader.header();
        let pf = h.point_format();
        let b = h.bounds();
        let (lo, hi) = ([b.min.x, b.min.y, b.min.z], [b.max.x, b.max.y, b.max.z]);
        let mut warnings = Vec::new();
        let bounds_ok = (0..3).all(|k| lo[k].is_finite() && hi[k].is_finite() && lo[k] <= hi[k]);
        if !bounds_ok && n > 0 {
            warnings.push(format!(
                "the header's bounds (min {lo:?}, max {hi:?}) are not finite or not ordered and were ignored"
            ));
        }
        let header = CloudHeader {
            points: Some(n),
            bounds: (bounds_ok && n > 0).then_some((lo, hi)),
            attributes: Attributes {
                intensity: true,
                time: pf.has_gps_time,
                return_type: true,
                rgb: pf.has_color,
                ..Default::default()
            },
        };
        Ok(Self {
            reader,
            fmt,
            n,
            done: 0,
            t0: None,
            buf: Vec::new(),
            dropped: 0,
            warnings,
            finished: false,
            header,
        })
    }

    /// What the LAS header says (point count, bounds, attributes).
    pub fn header(&self) -> &CloudHeader {
        &self.header
    }

    /// What reading noticed; complete once [`Self::read_chunk`] has returned `None`.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The next at most `max_points` points, `None` at the end.
    pub fn read_chunk(&mut self, max_points: usize) -> Result<Option<PointCloud>, FormatError> {
        if self.finished {
            return Ok(None);
        }
        let take = (max_points.max(1) as u64).min(self.n - self.done);
        self.buf.clear();
        let got = self
            .reader
            .read_points_into(take, &mut self.buf)
            .map_err(|x| {
                FormatError::new(
                    self.fmt,
                    Location::None,
                    format!("point {}: {x}", self.done),
                )
            })?;
        if got < take {
            return Err(FormatError::new(
                self.fmt,
                Location::None,
                format!(
                    "the points end after {} of the {} the header announces",
                    self.done + got,
                    self.n
                ),
            ));
        }
        let mut b = ChunkBuilder::new(self.header.attributes, self.buf.len());
        b.time_is_offset = true;
        for p in &self.buf {
            if !b.accept([p.x, p.y, p.z]) {
                continue;
            }
            if let Some(v) = b.intensity.as_mut() {
                v.push(f32::from(p.intensity));
            }
            if let Some(v) = b.rgb.as_mut() {
                let c = p.color.unwrap_or_default();
                v.push(
                    [c.red, c.green, c.blue]
                        .map(|v| if v > 255 { (v >> 8) as u8 } else { v as u8 }),
                );
            }
            if let Some(v) = b.time.as_mut() {
                let t = p.gps_time.unwrap_or(0.0);
                let t0 = *self.t0.get_or_insert(t);
                v.push((t - t0) * 1e6);
            }
            if let Some(v) = b.ret.as_mut() {
                v.push(match (p.return_number, p.number_of_returns) {
                    (_, 0 | 1) => ReturnType::Single,
                    (r, n) if r == n => ReturnType::Last,
                    _ => ReturnType::Strongest,
                });
            }
        }
        self.done += got;
        self.dropped += b.dropped;
        if self.done == self.n {
            self.finished = true;
            if let Some(w) = dropped_warning(self.dropped, self.n, false) {
                self.warnings.push(w);
            }
        }
        Ok(Some(b.finish()))
    }
}

/// The file a `las::Writer` writes into: it keeps the first I/O error and makes every later
/// operation a no-op. The `las` crate's writer closes itself when dropped and *panics* when
/// that fails (a full disk); through this file its close cannot fail, and
/// [`close_las_writer`] reports the kept error instead.
pub struct LasFile {
    file: std::io::BufWriter<std::fs::File>,
    error: Option<std::io::Error>,
}

impl LasFile {
    /// Creates (truncates) `path`.
    pub fn create(path: &Path) -> std::io::Result<Self> {
        Ok(Self {
            file: std::io::BufWriter::with_capacity(1 << 20, std::fs::File::create(path)?),
            error: None,
        })
    }

    fn keep<T>(&mut self, r: std::io::Result<T>, instead: T) -> std::io::Result<T> {
        match r {
            Ok(v) => Ok(v),
            Err(e) => {
                self.error.get_or_insert(e);
                Ok(instead)
            }
        }
    }

    /// The first error, or the file flushed to the system.
    fn finish(self) -> std::io::Result<std::fs::File> {
        if let Some(e) = self.error {
            return Err(e);
        }
        self.file
            .into_inner()
            .map_err(std::io::IntoInnerError::into_error)
    }
}

impl std::io::Write for LasFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        if self.error.is_some() {
            return Ok(buf.len());
        }
        let r = self.file.write(buf);
        self.keep(r, buf.len())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        if self.error.is_some() {
            return Ok(());
        }
        let r = self.file.flush();
        self.keep(r, ())
    }
}

impl std::io::Seek for LasFile {
    fn seek(&mut self, to: std::io::SeekFrom) -> std::io::Result<u64> {
        if self.error.is_some() {
            return Ok(0);
        }
        let r = self.file.seek(to);
        self.keep(r, 0)
    }
}

/// A `las::Writer` on [`LasFile`]: LAZ when `path` ends in `.laz` (as `from_path` chooses).
pub fn create_las_writer(
    path: &Path,
    mut builder: las::Builder,
) -> Result<las::Writer<LasFile>, FormatError> {
    let e = |m: String| FormatError::new("LAS", Location::None, m);
    builder.point_format.is_compressed = path
        .extension()
        .and_then(|x| x.to_str())
        .is_some_and(|x| x.eq_ignore_ascii_case("laz"));
    let header = builder.into_header().map_err(|x| e(x.to_string()))?;
    let file =
        LasFile::create(path).map_err(|x| e(format!("cannot write {}: {x}", path.display())))?;
    las::Writer::new(file, header).map_err(|x| e(format!("cannot write {}: {x}", path.display())))
}

/// Writes the header's counts and bounds, flushes and reports the first I/O error (with the
/// path: "No space left on device") — never through a drop.
pub fn close_las_writer(w: las::Writer<LasFile>, path: &Path) -> Result<(), FormatError> {
    let e = |m: String| FormatError::new("LAS", Location::None, m);
    let file = w
        .into_inner()
        .map_err(|x| e(format!("cannot write {}: {x}", path.display())))?;
    file.finish()
        .map(drop)
        .map_err(|x| e(format!("cannot write {}: {x}", path.display())))
}

/// Writes LAS 1.2, point format 1 (with GPS time holding the point's absolute time in
/// seconds when known), 0.1 mm scale, offset at the cloud's origin.
pub fn write_las(path: &Path, cloud: &PointCloud) -> Result<(), FormatError> {
    let mut w = las_writer(path, cloud.origin)?;
    write_las_points(&mut w, cloud)?;
    close_las_writer(w, path)
}

/// A writer for [`write_las`]'s format with its offset at `origin`; the `las` crate writes
/// the counts and bounds into the header on `close`.
pub fn las_writer(path: &Path, origin: [f64; 3]) -> Result<las::Writer<LasFile>, FormatError> {
    let e = |m: String| FormatError::new("LAS", Location::None, m);
    let mut builder = las::Builder::from((1, 2));
    builder.point_format = las::point::Format::new(1).map_err(|x| e(x.to_string()))?;
    let t = |k: usize| las::Transform {
        scale: 1e-4,
        offset: origin[k],
    };
    builder.transforms = las::Vector {
        x: t(0),
        y: t(1),
        z: t(2),
    };
    builder.generating_software = "tiepoint".into();
    create_las_writer(path, builder)
}

/// Writes `cloud`'s points to a [`las_writer`].
pub fn write_las_points(
    w: &mut las::Writer<LasFile>,
    cloud: &PointCloud,
) -> Result<(), FormatError> {
    let start = cloud.meta.start_time_us.unwrap_or(0) as f64;
    for i in 0..cloud.len() {
        let p = cloud.position_f64(i);
        let point = las::Point {
            x: p[0],
            y: p[1],
            z: p[2],
            intensity: cloud
                .intensity
                .as_ref()
                .map_or(0, |v| v[i].clamp(0.0, 65535.0) as u16),
            // Point format 1 has a GPS time: 0 for a cloud without times.
            gps_time: Some(
                cloud
                    .time_offset_us
                    .as_ref()
                    .map_or(0.0, |t| (start + f64::from(t[i])) * 1e-6),
            ),
            user_data: cloud.ring.as_ref().map_or(0, |r| r[i].min(255) as u8),
            ..Default::default()
        };
        w.write_point(point)
            .map_err(|x| FormatError::new("LAS", Location::None, x.to_string()))?;
    }
    Ok(())
}
