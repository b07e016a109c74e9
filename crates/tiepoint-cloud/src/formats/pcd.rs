//! PCD (Point Cloud Library) v0.7 (and v0.6 headers): `ascii`, `binary` and
//! `binary_compressed` data, any fields. x, y, z are required; `intensity`/`reflectivity`,
//! `ring`/`channel`/`laser_id`, `rgb`/`rgba` (packed) or `r`,`g`,`b` become attributes;
//! other fields are skipped. Points with a non-finite coordinate (organised clouds) are
//! dropped.

use std::io::Write;

use super::{FormatError, Location, is_intensity, is_ring, lzf};
use crate::cloud::{PointCloud, ReturnType};

const F: &str = "PCD";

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

/// Parses a PCD file's bytes.
pub fn read_pcd(bytes: &[u8]) -> Result<PointCloud, FormatError> {
    let mut fields: Vec<Field> = Vec::new();
    let (mut sizes, mut types, mut counts) = (Vec::new(), Vec::new(), Vec::new());
    let mut points: Option<usize> = None;
    let (mut width, mut height) = (None, 1usize);
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let data_kind;
    loop {
        let Some(nl) = bytes[pos..].iter().position(|&b| b == b'\n') else {
            return Err(err(
                Location::Line(line_no + 1),
                "the header ends before its DATA line",
            ));
        };
        line_no += 1;
        let line = String::from_utf8_lossy(&bytes[pos..pos + nl])
            .trim()
            .to_string();
        pos += nl + 1;
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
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
                fields = rest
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
                sizes = rest
                    .iter()
                    .map(|v| parse_usize(v))
                    .collect::<Result<_, _>>()?
            }
            "TYPE" => {
                types = rest
                    .iter()
                    .map(|v| v.bytes().next().unwrap_or(b'?').to_ascii_uppercase())
                    .collect()
            }
            "COUNT" => {
                counts = rest
                    .iter()
                    .map(|v| parse_usize(v))
                    .collect::<Result<_, _>>()?
            }
            "WIDTH" => width = Some(parse_usize(rest.first().unwrap_or(&""))?),
            "HEIGHT" => height = parse_usize(rest.first().unwrap_or(&""))?,
            "POINTS" => points = Some(parse_usize(rest.first().unwrap_or(&""))?),
            "DATA" => {
                data_kind = rest
                    .first()
                    .map(|s| s.to_ascii_lowercase())
                    .unwrap_or_default();
                break;
            }
            other => {
                return Err(err(
                    Location::Line(line_no),
                    format!("unknown header entry `{other}`: is this a PCD file?"),
                ));
            }
        }
    }
    if fields.is_empty() {
        return Err(err(Location::None, "the header names no FIELDS"));
    }
    let n_fields = fields.len();
    for (what, len) in [("SIZE", sizes.len()), ("TYPE", types.len())] {
        if len != n_fields
            && !(what == "SIZE" && len == 0 && data_kind == "ascii")
            && !(what == "TYPE" && len == 0 && data_kind == "ascii")
        {
            return Err(err(
                Location::None,
                format!("{what} lists {len} entries for {n_fields} fields"),
            ));
        }
    }
    let mut offset = 0;
    for (k, f) in fields.iter_mut().enumerate() {
        f.size = sizes.get(k).copied().unwrap_or(4);
        f.kind = types.get(k).copied().unwrap_or(b'F');
        f.count = counts.get(k).copied().unwrap_or(1);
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
    let record = offset;
    let n = points
        .or(width.map(|w| w * height))
        .ok_or_else(|| err(Location::None, "the header gives neither POINTS nor WIDTH"))?;
    let find = |names: &[&str]| fields.iter().position(|f| names.contains(&f.name.as_str()));
    let (ix, iy, iz) = match (find(&["x"]), find(&["y"]), find(&["z"])) {
        (Some(x), Some(y), Some(z)) => (x, y, z),
        _ => return Err(err(Location::None, "the cloud has no x, y, z fields")),
    };
    let i_int = fields.iter().position(|f| is_intensity(&f.name));
    let i_ring = fields.iter().position(|f| is_ring(&f.name));
    let i_rgb = find(&["rgb", "rgba"]);
    let i_rgb3 = match (
        find(&["r", "red"]),
        find(&["g", "green"]),
        find(&["b", "blue"]),
    ) {
        (Some(r), Some(g), Some(b)) => Some((r, g, b)),
        _ => None,
    };

    // Only the fields we keep are decoded, column by column (one allocation per field).
    let mut wanted: Vec<usize> = vec![ix, iy, iz];
    wanted.extend(i_int);
    wanted.extend(i_ring);
    if let Some((r, g, b)) = i_rgb3 {
        wanted.extend([r, g, b]);
    }
    let slot = |k: usize| wanted.iter().position(|&w| w == k);
    let mut cols: Vec<Vec<f64>> = wanted.iter().map(|_| Vec::new()).collect();
    // Binary float32 x, y, z (the common case) go from the bytes to the f32 positions without
    // an f64 copy of the cloud.
    let fast_xyz = data_kind == "binary"
        && [ix, iy, iz]
            .iter()
            .all(|&k| fields[k].kind == b'F' && fields[k].size == 4 && fields[k].count == 1);
    let mut rgb_packed: Vec<u32> = Vec::new();
    let data = &bytes[pos..];
    match data_kind.as_str() {
        "ascii" => {
            let text = String::from_utf8_lossy(data);
            let values_per_point: usize = fields.iter().map(|f| f.count).sum();
            let starts: Vec<usize> = fields
                .iter()
                .scan(0, |acc, f| {
                    let s = *acc;
                    *acc += f.count;
                    Some(s)
                })
                .collect();
            let mut count = 0;
            for (k, line) in text.lines().enumerate() {
                let line = line.trim();
                if line.is_empty() {
                    continue;
                }
                if count == n {
                    break;
                }
                let toks: Vec<&str> = line.split_whitespace().collect();
                if toks.len() < values_per_point {
                    return Err(err(
                        Location::Line(line_no + k + 1),
                        format!("{} values, the fields need {values_per_point}", toks.len()),
                    ));
                }
                let parse = |t: &str| -> Result<f64, FormatError> {
                    t.parse().map_err(|_| {
                        err(
                            Location::Line(line_no + k + 1),
                            format!("`{t}` is not a number"),
                        )
                    })
                };
                for (c, &fi) in wanted.iter().enumerate() {
                    cols[c].push(parse(toks[starts[fi]])?);
                }
                if let Some(fi) = i_rgb {
                    let v = parse(toks[starts[fi]])?;
                    rgb_packed.push(if fields[fi].kind == b'F' {
                        (v as f32).to_bits()
                    } else {
                        v as u32
                    });
                }
                count += 1;
            }
            if count < n {
                return Err(err(
                    Location::None,
                    format!("the header says {n} points, the data holds {count}"),
                ));
            }
        }
        "binary" => {
            let need = n
                .checked_mul(record)
                .ok_or_else(|| err(Location::None, "point count overflows"))?;
            if data.len() < need {
                return Err(err(
                    Location::Byte((pos + data.len()) as u64),
                    format!(
                        "the file ends after {} of {n} points ({need} data bytes expected)",
                        data.len() / record.max(1)
                    ),
                ));
            }
            for (c, &fi) in wanted.iter().enumerate() {
                if fast_xyz && c < 3 {
                    continue; // read straight from the bytes below
                }
                let f = &fields[fi];
                cols[c] = (0..n)
                    .map(|p| f.read(&data[p * record + f.offset..]))
                    .collect();
            }
            if let Some(k) = i_rgb {
                let o = fields[k].offset;
                rgb_packed = (0..n)
                    .map(|p| {
                        u32::from_le_bytes(
                            data[p * record + o..p * record + o + 4]
                                .try_into()
                                .unwrap_or_default(),
                        )
                    })
                    .collect();
            }
        }
        "binary_compressed" => {
            if data.len() < 8 {
                return Err(err(
                    Location::Byte(pos as u64),
                    "binary_compressed data has no size header",
                ));
            }
            let csize = u32::from_le_bytes(data[0..4].try_into().unwrap_or_default()) as usize;
            let usize_ = u32::from_le_bytes(data[4..8].try_into().unwrap_or_default()) as usize;
            if usize_ != n * record {
                return Err(err(
                    Location::Byte(pos as u64 + 4),
                    format!(
                        "uncompressed size {usize_} does not match {n} points of {record} bytes"
                    ),
                ));
            }
            if usize_ / 140 > csize + 1 {
                return Err(err(
                    Location::Byte(pos as u64),
                    format!("{csize} compressed bytes cannot hold {usize_} bytes of points"),
                ));
            }
            let comp = data.get(8..8 + csize).ok_or_else(|| {
                err(
                    Location::Byte(pos as u64),
                    format!(
                        "compressed data claims {csize} bytes, the file holds {}",
                        data.len() - 8
                    ),
                )
            })?;
            // Field-major after decompression: all x, then all y, …
            let raw = lzf::decompress(comp, usize_)
                .map_err(|m| err(Location::Byte(pos as u64 + 8), m))?;
            let mut starts = Vec::with_capacity(n_fields);
            let mut s = 0;
            for f in &fields {
                starts.push(s);
                s += n * f.size * f.count;
            }
            for (c, &fi) in wanted.iter().enumerate() {
                let f = &fields[fi];
                cols[c] = (0..n)
                    .map(|p| f.read(&raw[starts[fi] + p * f.size * f.count..]))
                    .collect();
            }
            if let Some(k) = i_rgb {
                let step = fields[k].size * fields[k].count;
                rgb_packed = (0..n)
                    .map(|p| {
                        u32::from_le_bytes(
                            raw[starts[k] + p * step..starts[k] + p * step + 4]
                                .try_into()
                                .unwrap_or_default(),
                        )
                    })
                    .collect();
            }
        }
        other => {
            return Err(err(
                Location::Line(line_no),
                format!("DATA `{other}` is not ascii, binary or binary_compressed"),
            ));
        }
    }

    let raw_xyz = |p: usize| -> [f64; 3] {
        [ix, iy, iz].map(|k| {
            let at = p * record + fields[k].offset;
            f64::from(f32::from_le_bytes([
                data[at],
                data[at + 1],
                data[at + 2],
                data[at + 3],
            ]))
        })
    };
    let xyz = |p: usize| -> [f64; 3] {
        if fast_xyz {
            raw_xyz(p)
        } else {
            [cols[0][p], cols[1][p], cols[2][p]]
        }
    };
    let total = if fast_xyz { n } else { cols[0].len() };
    let finite = |p: usize| xyz(p).iter().all(|v| v.is_finite());
    let all_finite = (0..total).all(finite);
    let keep: Vec<usize> = if all_finite {
        Vec::new() // every point: indices are the identity
    } else {
        (0..total).filter(|&p| finite(p)).collect()
    };
    let kept = if all_finite { total } else { keep.len() };
    let src = |i: usize| if all_finite { i } else { keep[i] };
    let mut cloud = PointCloud::from_position_fn(kept, |i| xyz(src(i)));
    let col = |k: Option<usize>| k.and_then(slot).map(|c| &cols[c]);
    cloud.intensity = col(i_int).map(|c| (0..kept).map(|i| c[src(i)] as f32).collect());
    cloud.ring = col(i_ring).map(|c| {
        (0..kept)
            .map(|i| c[src(i)].clamp(0.0, 65535.0) as u16)
            .collect()
    });
    if i_rgb.is_some() {
        cloud.rgb = Some(
            (0..kept)
                .map(|i| {
                    let v = rgb_packed[src(i)];
                    [(v >> 16) as u8, (v >> 8) as u8, v as u8]
                })
                .collect(),
        );
    } else if let Some((r, g, b)) = i_rgb3 {
        let (cr, cg, cb) = (col(Some(r)), col(Some(g)), col(Some(b)));
        if let (Some(cr), Some(cg), Some(cb)) = (cr, cg, cb) {
            let scale = if (0..kept).any(|i| {
                let p = src(i);
                cr[p] > 255.0 || cg[p] > 255.0 || cb[p] > 255.0
            }) {
                1.0 / 257.0
            } else {
                1.0
            };
            cloud.rgb = Some(
                (0..kept)
                    .map(|i| {
                        let p = src(i);
                        [cr[p], cg[p], cb[p]].map(|v| (v * scale).clamp(0.0, 255.0) as u8)
                    })
                    .collect(),
            );
        }
    }
    Ok(cloud)
}

/// Writes a binary PCD with x y z (relative to nothing: absolute f32 unless the cloud's
/// origin is large, then F8 doubles), intensity, ring, azimuth_deg, time_us (absolute, F8),
/// return.
pub fn write_pcd(out: &mut impl Write, cloud: &PointCloud) -> std::io::Result<()> {
    let big = cloud.origin.iter().any(|v| v.abs() >= 1e4);
    let xyz_size = if big { 8 } else { 4 };
    let n = cloud.len();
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
        "WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary"
    )?;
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
    }

    #[test]
    fn lying_header_is_an_error_not_an_allocation() {
        let bad = b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 4000000000\nHEIGHT 1\nPOINTS 4000000000\nDATA binary\n\0\0\0\0";
        let e = read_pcd(bad).unwrap_err().to_string();
        assert!(e.contains("ends after 0 of 4000000000 points"), "{e}");
    }
}
