//! PLY (Stanford): `ascii`, `binary_little_endian`, `binary_big_endian`. Reads the `vertex`
//! element's x, y, z, intensity-like and red/green/blue properties; other elements and list
//! properties are skipped correctly.
//!
//! [`PlyReader`] streams the vertices chunk by chunk. Vertices with a non-finite coordinate
//! are left out and counted; data the header does not account for (bytes or values after
//! the last element) is reported.

use std::io::{BufRead, Read, Write};

use super::chunk::{
    Attributes, ChunkBuilder, CloudHeader, dropped_warning, io_err, read_line_limited,
};
use super::{FormatError, Location, is_intensity};
use crate::cloud::PointCloud;

const F: &str = "PLY";
const MAX_LINE: usize = 1 << 20;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "char" | "int8" => Self::I8,
            "uchar" | "uint8" => Self::U8,
            "short" | "int16" => Self::I16,
            "ushort" | "uint16" => Self::U16,
            "int" | "int32" => Self::I32,
            "uint" | "uint32" => Self::U32,
            "float" | "float32" => Self::F32,
            "double" | "float64" => Self::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Self::I8 | Self::U8 => 1,
            Self::I16 | Self::U16 => 2,
            Self::I32 | Self::U32 | Self::F32 => 4,
            Self::F64 => 8,
        }
    }

    fn read(self, b: &[u8], be: bool) -> f64 {
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().unwrap_or_default();
                (if be {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Self::I8 => f64::from(b[0] as i8),
            Self::U8 => f64::from(b[0]),
            Self::I16 => num!(i16, 2),
            Self::U16 => num!(u16, 2),
            Self::I32 => num!(i32, 4),
            Self::U32 => num!(u32, 4),
            Self::F32 => num!(f32, 4),
            Self::F64 => num!(f64, 8),
        }
    }
}

#[derive(Clone, Debug)]
struct Property {
    name: String,
    kind: Scalar,
    /// List properties: the count's type.
    list: Option<Scalar>,
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

fn err(loc: Location, m: impl Into<String>) -> FormatError {
    FormatError::new(F, loc, m)
}

/// Parses a PLY file's bytes, whole.
pub fn read_ply(bytes: &[u8]) -> Result<PointCloud, FormatError> {
    let mut r = PlyReader::new(bytes, bytes.len() as u64)?;
    super::read_all_chunks(|max| r.read_chunk(max))
}

/// A PLY file read chunk by chunk.
pub struct PlyReader<R> {
    src: R,
    ascii: bool,
    be: bool,
    elements: Vec<Element>,
    vertex: Option<usize>,
    xyz: [usize; 3],
    ii: Option<usize>,
    rgb: Option<[usize; 3]>,
    rgb_scale: f64,
    /// The element read next (all before it are done).
    next_element: usize,
    done: usize,
    byte_pos: u64,
    total_len: u64,
    /// Ascii: the current line and how far into it the values are taken.
    line: String,
    cursor: usize,
    line_no: usize,
    raw: Vec<u8>,
    vals: Vec<f64>,
    dropped: u64,
    warnings: Vec<String>,
    finished: bool,
    header: CloudHeader,
}

impl<R: BufRead> PlyReader<R> {
    /// Reads the header; `total_len` is the whole file's size.
    pub fn new(mut src: R, total_len: u64) -> Result<Self, FormatError> {
        let mut pos = 0u64;
        let mut line_no = 0;
        let mut format = None;
        let mut elements: Vec<Element> = Vec::new();
        let mut raw = Vec::new();
        loop {
            let got = read_line_limited(&mut src, &mut raw, MAX_LINE)
                .map_err(|e| io_err(F, Location::Line(line_no + 1), e))?
                .map_err(|()| {
                    err(
                        Location::Line(line_no + 1),
                        "a header line is longer than 1 MiB",
                    )
                })?;
            if line_no == 0 && !raw.starts_with(b"ply") {
                return Err(err(Location::Byte(0), "the file does not start with `ply`"));
            }
            if got == 0 || raw.last() != Some(&b'\n') {
                return Err(err(
                    Location::Line(line_no + 1),
                    "the header has no end_header",
                ));
            }
            line_no += 1;
            pos += got as u64;
            let line = String::from_utf8_lossy(&raw).trim().to_string();
            let t: Vec<&str> = line.split_whitespace().collect();
            match t.first().copied() {
                Some("end_header") => break,
                Some("format") => format = t.get(1).map(|s| s.to_string()),
                Some("element") => {
                    let count = t
                        .get(2)
                        .and_then(|c| c.parse().ok())
                        .ok_or_else(|| err(Location::Line(line_no), "element without a count"))?;
                    elements.push(Element {
                        name: t.get(1).unwrap_or(&"").to_string(),
                        count,
                        props: Vec::new(),
                    });
                }
                Some("property") => {
                    let e = elements.last_mut().ok_or_else(|| {
                        err(Location::Line(line_no), "property before any element")
                    })?;
                    let bad = || {
                        err(
                            Location::Line(line_no),
                            format!("unknown property type in `{line}`"),
                        )
                    };
                    if t.get(1) == Some(&"list") {
                        let count = Scalar::parse(t.get(2).unwrap_or(&"")).ok_or_else(bad)?;
                        let item = Scalar::parse(t.get(3).unwrap_or(&"")).ok_or_else(bad)?;
                        e.props.push(Property {
                            name: t.get(4).unwrap_or(&"").to_string(),
                            kind: item,
                            list: Some(count),
                        });
                    } else {
                        let kind = Scalar::parse(t.get(1).unwrap_or(&"")).ok_or_else(bad)?;
                        e.props.push(Property {
                            name: t.get(2).unwrap_or(&"").to_ascii_lowercase(),
                            kind,
                            list: None,
                        });
                    }
                }
                _ => {} // ply, comment, obj_info
            }
        }
        let (ascii, be) = match format.as_deref() {
            Some("ascii") => (true, false),
            Some("binary_little_endian") => (false, false),
            Some("binary_big_endian") => (false, true),
            other => return Err(err(Location::None, format!("unsupported format {other:?}"))),
        };
        let vertex = elements.iter().position(|e| e.name == "vertex");
        let (mut xyz, mut ii, mut rgb, mut rgb_scale) = ([0; 3], None, None, 1.0);
        if let Some(v) = vertex {
            let e = &elements[v];
            let find = |n: &[&str]| {
                e.props
                    .iter()
                    .position(|p| p.list.is_none() && n.contains(&p.name.as_str()))
            };
            xyz = match (find(&["x"]), find(&["y"]), find(&["z"])) {
                (Some(x), Some(y), Some(z)) => [x, y, z],
                _ => return Err(err(Location::None, "the vertex element has no x, y, z")),
            };
            ii = e
                .props
                .iter()
                .position(|p| p.list.is_none() && is_intensity(&p.name));
            if let (Some(r), Some(g), Some(b)) = (
                find(&["red", "r"]),
                find(&["green", "g"]),
                find(&["blue", "b"]),
            ) {
                rgb = Some([r, g, b]);
                if e.props[r].kind.size() > 1 {
                    rgb_scale = 1.0 / 257.0;
                }
            }
        }
        // Binary elements of fixed-size scalars cannot have more items than bytes left.
        if !ascii {
            let data_len = total_len.saturating_sub(pos);
            let mut need = 0u64;
            for e in &elements {
                let Some(sz) = e.fixed_size() else { break };
                need = need.saturating_add((e.count as u64).saturating_mul(sz as u64));
                if need > data_len {
                    return Err(err(
                        Location::Byte(total_len),
                        format!(
                            "the file ends before the {} {} items the header announces",
                            e.count, e.name
                        ),
                    ));
                }
            }
        }
        let max_props = elements.iter().map(|e| e.props.len()).max().unwrap_or(0);
        let header = CloudHeader {
            points: Some(vertex.map_or(0, |v| elements[v].count as u64)),
            bounds: None,
            attributes: Attributes {
                intensity: ii.is_some(),
                rgb: rgb.is_some(),
                ..Default::default()
            },
        };
        Ok(Self {
            src,
            ascii,
            be,
            elements,
            vertex,
            xyz,
            ii,
            rgb,
            rgb_scale,
            next_element: 0,
            done: 0,
            byte_pos: pos,
            total_len,
            line: String::new(),
            cursor: 0,
            line_no,
            raw,
            vals: vec![0.0; max_props],
            dropped: 0,
            warnings: Vec::new(),
            finished: false,
            header,
        })
    }

    /// What the PLY header says (vertex count, attributes).
    pub fn header(&self) -> &CloudHeader {
        &self.header
    }

    /// What reading noticed; complete once [`Self::read_chunk`] has returned `None`.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The next at most `max_points` vertices (fewer when some are dropped), `None` at the end.
    pub fn read_chunk(&mut self, max_points: usize) -> Result<Option<PointCloud>, FormatError> {
        if self.finished {
            return Ok(None);
        }
        let Some(v) = self.vertex else {
            self.skip_elements(self.elements.len())?;
            self.finish()?;
            return Ok(None);
        };
        self.skip_elements(v)?;
        let count = self.elements[v].count;
        let take = max_points.max(1).min(count - self.done);
        let mut b = ChunkBuilder::new(self.header.attributes, take.min(1 << 20));
        for _ in 0..take {
            self.read_item(v, self.done)?;
            let vals = &self.vals;
            if b.accept(self.xyz.map(|k| vals[k])) {
                if let (Some(i), Some(out)) = (self.ii, b.intensity.as_mut()) {
                    out.push(vals[i] as f32);
                }
                if let (Some(c), Some(out)) = (self.rgb, b.rgb.as_mut()) {
                    let s = self.rgb_scale;
                    out.push(c.map(|k| {
                        let x = vals[k] * s;
                        if x.is_finite() {
                            x.clamp(0.0, 255.0) as u8
                        } else {
                            0
                        }
                    }));
                }
            }
            self.done += 1;
        }
        self.dropped += b.dropped;
        if self.done == count {
            self.next_element = v + 1;
            self.skip_elements(self.elements.len())?;
            self.finish()?;
        }
        Ok(Some(b.finish()))
    }

    /// Reads and discards the elements from `next_element` up to `until`.
    fn skip_elements(&mut self, until: usize) -> Result<(), FormatError> {
        while self.next_element < until {
            let e = self.next_element;
            for item in 0..self.elements[e].count {
                self.read_item(e, item)?;
            }
            self.next_element += 1;
        }
        Ok(())
    }

    /// Reads item `item` of element `e` into `vals` (list properties are skipped).
    fn read_item(&mut self, e: usize, item: usize) -> Result<(), FormatError> {
        for k in 0..self.elements[e].props.len() {
            let (kind, list) = {
                let p = &self.elements[e].props[k];
                (p.kind, p.list)
            };
            if let Some(ct) = list {
                let n = self.scalar(ct, e, item)?;
                if !(0.0..=f64::from(u32::MAX)).contains(&n) {
                    return Err(self.here(format!(
                        "list `{}` of {} item {item} has {n} entries",
                        self.elements[e].props[k].name, self.elements[e].name
                    )));
                }
                let n = n as u64;
                if self.ascii {
                    for _ in 0..n {
                        self.scalar(kind, e, item)?;
                    }
                } else {
                    let skip = n * kind.size() as u64;
                    if self.byte_pos + skip > self.total_len {
                        return Err(self.short(e, item));
                    }
                    let skipped =
                        std::io::copy(&mut (&mut self.src).take(skip), &mut std::io::sink())
                            .map_err(|x| io_err(F, Location::Byte(self.byte_pos), x))?;
                    if skipped < skip {
                        return Err(self.short(e, item));
                    }
                    self.byte_pos += skip;
                }
            } else {
                self.vals[k] = self.scalar(kind, e, item)?;
            }
        }
        Ok(())
    }

    fn short(&self, e: usize, item: usize) -> FormatError {
        err(
            Location::Byte(self.byte_pos),
            format!(
                "the file ends in {} item {item} of the {} the header announces",
                self.elements[e].name, self.elements[e].count
            ),
        )
    }

    fn here(&self, m: String) -> FormatError {
        if self.ascii {
            err(Location::Line(self.line_no), m)
        } else {
            err(Location::Byte(self.byte_pos), m)
        }
    }

    fn scalar(&mut self, kind: Scalar, e: usize, item: usize) -> Result<f64, FormatError> {
        if !self.ascii {
            let n = kind.size();
            let mut b = [0u8; 8];
            self.src.read_exact(&mut b[..n]).map_err(|x| {
                if x.kind() == std::io::ErrorKind::UnexpectedEof {
                    self.short(e, item)
                } else {
                    io_err(F, Location::Byte(self.byte_pos), x)
                }
            })?;
            self.byte_pos += n as u64;
            return Ok(kind.read(&b, self.be));
        }
        loop {
            let rest = &self.line[self.cursor..];
            let start = rest.len() - rest.trim_start().len();
            let rest = &rest[start..];
            if !rest.is_empty() {
                let len = rest
                    .find(|c: char| c.is_ascii_whitespace())
                    .unwrap_or(rest.len());
                let tok = &rest[..len];
                self.cursor += start + len;
                return tok.parse().map_err(|_| {
                    err(
                        Location::Line(self.line_no),
                        format!(
                            "`{tok}` in {} item {item} is not a number",
                            self.elements[e].name
                        ),
                    )
                });
            }
            if !self.next_line()? {
                return Err(err(
                    Location::Line(self.line_no),
                    format!(
                        "the data ends in {} item {item} of the {} the header announces",
                        self.elements[e].name, self.elements[e].count
                    ),
                ));
            }
        }
    }

    /// Ascii: the next line into `line`; false at the end of the file.
    fn next_line(&mut self) -> Result<bool, FormatError> {
        let got = read_line_limited(&mut self.src, &mut self.raw, MAX_LINE)
            .map_err(|x| io_err(F, Location::Line(self.line_no + 1), x))?
            .map_err(|()| {
                err(
                    Location::Line(self.line_no + 1),
                    "a data line is longer than 1 MiB",
                )
            })?;
        if got == 0 {
            return Ok(false);
        }
        self.line_no += 1;
        self.line = String::from_utf8(std::mem::take(&mut self.raw))
            .map_err(|_| err(Location::Line(self.line_no), "ascii data is not text"))?;
        self.cursor = 0;
        Ok(true)
    }

    /// After the last element: data the header does not account for, and the drop count.
    fn finish(&mut self) -> Result<(), FormatError> {
        self.finished = true;
        if self.ascii {
            let mut extra = self.line[self.cursor..].split_whitespace().count() as u64;
            let from = self.line_no;
            while self.next_line()? {
                extra += self.line.split_whitespace().count() as u64;
            }
            if extra > 0 {
                self.warnings.push(format!(
                    "{extra} values from line {from} on follow the elements the header announces and were ignored: are the element counts right?"
                ));
            }
        } else {
            let extra = self.total_len.saturating_sub(self.byte_pos);
            if extra > 0 {
                self.warnings.push(format!(
                    "{extra} bytes from byte {} on follow the elements the header announces and were ignored: are the element counts right?",
                    self.byte_pos
                ));
            }
        }
        let total = self.vertex.map_or(0, |v| self.elements[v].count as u64);
        if let Some(w) = dropped_warning(self.dropped, total, false) {
            self.warnings.push(w);
        }
        Ok(())
    }
}

impl Element {
    /// The size of one item when every property is a fixed-size scalar.
    fn fixed_size(&self) -> Option<usize> {
        self.props
            .iter()
            .map(|p| p.list.is_none().then_some(p.kind.size()))
            .sum()
    }
}

/// Writes binary little-endian PLY: double x y z, float intensity, uchar red green blue.
pub fn write_ply(out: &mut impl Write, cloud: &PointCloud) -> std::io::Result<()> {
    write_ply_header(out, &cloud.len().to_string())?;
    write_ply_points(out, cloud)
}

/// The header of [`write_ply`] with `count` (digits) vertices.
pub fn write_ply_header(out: &mut impl Write, count: &str) -> std::io::Result<()> {
    writeln!(
        out,
        "ply\nformat binary_little_endian 1.0\ncomment written by tiepoint"
    )?;
    writeln!(out, "element vertex {count}")?;
    writeln!(
        out,
        "property double x\nproperty double y\nproperty double z\nproperty float intensity"
    )?;
    writeln!(
        out,
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header"
    )
}

/// The vertex records of [`write_ply`] for `cloud`'s points.
pub fn write_ply_points(out: &mut impl Write, cloud: &PointCloud) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(cloud.len() * 31);
    for i in 0..cloud.len() {
        for v in cloud.position_f64(i) {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        buf.extend_from_slice(&cloud.intensity.as_ref().map_or(0.0, |v| v[i]).to_le_bytes());
        buf.extend_from_slice(&cloud.rgb.as_ref().map_or([0; 3], |v| v[i]));
    }
    out.write_all(&buf)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ascii_and_binary_with_faces() {
        let a = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nproperty uchar green\nproperty uchar blue\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n1 2 3 255 0 0\n4 5 6 0 255 0\n3 0 1 1\n";
        let c = read_ply(a).unwrap();
        assert_eq!(c.len(), 2);
        assert_eq!(c.rgb.as_ref().unwrap()[1], [0, 255, 0]);
        let mut out = Vec::new();
        write_ply(&mut out, &c).unwrap();
        let b = read_ply(&out).unwrap();
        assert_eq!(b.positions, c.positions);
        assert_eq!(b.rgb, c.rgb);
        let mut be = b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty double x\nproperty double y\nproperty double z\nend_header\n".to_vec();
        for v in [1.5f64, -2.0, 3.25] {
            be.extend_from_slice(&v.to_be_bytes());
        }
        assert_eq!(read_ply(&be).unwrap().position_f64(0), [1.5, -2.0, 3.25]);
        assert!(read_ply(&be[..be.len() - 1]).is_err());
    }
}
