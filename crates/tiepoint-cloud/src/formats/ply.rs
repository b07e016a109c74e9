//! PLY (Stanford): `ascii`, `binary_little_endian`, `binary_big_endian`. Reads the `vertex`
//! element's x, y, z, intensity-like and red/green/blue properties; other elements and list
//! properties are skipped correctly.

use std::io::Write;

use super::{FormatError, Location, is_intensity};
use crate::cloud::PointCloud;

const F: &str = "PLY";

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

pub fn read_ply(bytes: &[u8]) -> Result<PointCloud, FormatError> {
    if !bytes.starts_with(b"ply") {
        return Err(err(Location::Byte(0), "the file does not start with `ply`"));
    }
    let mut pos = 0;
    let mut line_no = 0;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let nl = bytes[pos..]
            .iter()
            .position(|&b| b == b'\n')
            .ok_or_else(|| err(Location::Line(line_no + 1), "the header has no end_header"))?;
        line_no += 1;
        let line = String::from_utf8_lossy(&bytes[pos..pos + nl])
            .trim()
            .to_string();
        pos += nl + 1;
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
                let e = elements
                    .last_mut()
                    .ok_or_else(|| err(Location::Line(line_no), "property before any element"))?;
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
    let data = &bytes[pos..];
    let mut xyz = Vec::new();
    let (mut intensity, mut rgb) = (Vec::new(), Vec::new());
    let mut cursor = 0usize;
    let mut tokens = if ascii {
        Some(
            std::str::from_utf8(data)
                .map_err(|_| err(Location::Byte(pos as u64), "ascii data is not text"))?
                .split_ascii_whitespace(),
        )
    } else {
        None
    };
    for e in &elements {
        let is_vertex = e.name == "vertex";
        let find = |n: &[&str]| e.props.iter().position(|p| n.contains(&p.name.as_str()));
        let (ix, iy, iz) = (find(&["x"]), find(&["y"]), find(&["z"]));
        let ii = e.props.iter().position(|p| is_intensity(&p.name));
        let (ir, ig, ib) = (
            find(&["red", "r"]),
            find(&["green", "g"]),
            find(&["blue", "b"]),
        );
        if is_vertex && (ix.is_none() || iy.is_none() || iz.is_none()) {
            return Err(err(Location::None, "the vertex element has no x, y, z"));
        }
        // A binary element of fixed-size scalars cannot have more items than bytes left.
        let fixed: Option<usize> = e
            .props
            .iter()
            .map(|p| p.list.is_none().then_some(p.kind.size()))
            .sum();
        if let (false, Some(sz)) = (ascii, fixed)
            && e.count.saturating_mul(sz) > data.len() - cursor.min(data.len())
        {
            return Err(err(
                Location::Byte((pos + data.len()) as u64),
                format!(
                    "the file ends before the {} {} items the header announces",
                    e.count, e.name
                ),
            ));
        }
        let mut vals = vec![0.0f64; e.props.len()];
        for item in 0..e.count {
            for (k, p) in e.props.iter().enumerate() {
                if let Some(toks) = tokens.as_mut() {
                    let mut next = || -> Result<f64, FormatError> {
                        let tok = toks.next().ok_or_else(|| {
                            err(
                                Location::None,
                                format!("the data ends in {} item {item}", e.name),
                            )
                        })?;
                        tok.parse().map_err(|_| {
                            err(
                                Location::None,
                                format!("`{tok}` in {} item {item} is not a number", e.name),
                            )
                        })
                    };
                    if p.list.is_some() {
                        let n = next()? as usize;
                        for _ in 0..n {
                            next()?;
                        }
                    } else {
                        vals[k] = next()?;
                    }
                } else {
                    let at = (pos + cursor) as u64;
                    let short = || {
                        err(
                            Location::Byte(at),
                            format!("the file ends in {} item {item}", e.name),
                        )
                    };
                    if let Some(ct) = p.list {
                        let c = data.get(cursor..cursor + ct.size()).ok_or_else(short)?;
                        let n = ct.read(c, be).max(0.0) as usize;
                        cursor += ct.size();
                        let skip = n.checked_mul(p.kind.size()).ok_or_else(short)?;
                        if cursor + skip > data.len() {
                            return Err(short());
                        }
                        cursor += skip;
                    } else {
                        let b = data.get(cursor..cursor + p.kind.size()).ok_or_else(short)?;
                        vals[k] = p.kind.read(b, be);
                        cursor += p.kind.size();
                    }
                }
            }
            if is_vertex {
                let (x, y, z) = (
                    vals[ix.unwrap_or(0)],
                    vals[iy.unwrap_or(0)],
                    vals[iz.unwrap_or(0)],
                );
                if x.is_finite() && y.is_finite() && z.is_finite() {
                    xyz.push([x, y, z]);
                    if let Some(i) = ii {
                        intensity.push(vals[i] as f32);
                    }
                    if let (Some(r), Some(g), Some(b)) = (ir, ig, ib) {
                        let scale = if e.props[r].kind.size() > 1 {
                            1.0 / 257.0
                        } else {
                            1.0
                        };
                        rgb.push([r, g, b].map(|k| (vals[k] * scale).clamp(0.0, 255.0) as u8));
                    }
                }
            }
        }
    }
    let mut cloud = PointCloud::from_f64_positions(&xyz);
    cloud.intensity = (!intensity.is_empty()).then_some(intensity);
    cloud.rgb = (!rgb.is_empty()).then_some(rgb);
    Ok(cloud)
}

/// Writes binary little-endian PLY: double x y z, float intensity, uchar red green blue.
pub fn write_ply(out: &mut impl Write, cloud: &PointCloud) -> std::io::Result<()> {
    writeln!(
        out,
        "ply\nformat binary_little_endian 1.0\ncomment written by tiepoint"
    )?;
    writeln!(out, "element vertex {}", cloud.len())?;
    writeln!(
        out,
        "property double x\nproperty double y\nproperty double z\nproperty float intensity"
    )?;
    writeln!(
        out,
        "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header"
    )?;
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
