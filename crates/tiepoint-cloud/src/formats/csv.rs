//! CSV and XYZ text clouds: VeloView's export (`Points:0,Points:1,Points:2,intensity,
//! laser_id,azimuth,…` or `Points_m_XYZ:0…`), tiepoint's own extract
//! (`x,y,z,intensity,ring,azimuth_deg,time_us,return`), plain `x,y,z[,intensity]`, and
//! header-less XYZ (`x y z [intensity]` per line, separated by spaces, tabs, commas or `;`).

use std::io::{BufRead, Write};

use super::chunk::{
    Attributes, ChunkBuilder, CloudHeader, dropped_warning, io_err, read_line_limited,
};
use super::{FormatError, Location, is_intensity, is_ring};
use crate::cloud::{PointCloud, ReturnType};

const F: &str = "CSV";

fn err(line: usize, m: impl Into<String>) -> FormatError {
    FormatError::new(F, Location::Line(line), m)
}

fn split(line: &str, sep: Option<char>) -> Vec<&str> {
    match sep {
        Some(c) => line.split(c).map(|t| t.trim().trim_matches('"')).collect(),
        None => line.split_whitespace().collect(),
    }
}

/// Parses a whole CSV/XYZ text.
pub fn read_csv(text: &str) -> Result<PointCloud, FormatError> {
    let mut r = CsvReader::new(text.as_bytes())?;
    super::read_all_chunks(|max| r.read_chunk(max))
}

/// A CSV/XYZ file read chunk by chunk (line by line).
pub struct CsvReader<R> {
    src: R,
    sep: Option<char>,
    names: Vec<String>,
    xyz: [usize; 3],
    ii: Option<usize>,
    ir: Option<usize>,
    /// The azimuth column, and whether it is VeloView's raw one (maybe hundredths).
    ia: Option<(usize, bool)>,
    it: Option<usize>,
    iret: Option<usize>,
    /// VeloView's raw azimuth in hundredths of a degree: decided on the first chunk.
    azimuth_scale: Option<f32>,
    /// A header-less file's first line, which is data.
    pending: Option<(usize, String)>,
    line_no: usize,
    rows: u64,
    dropped: u64,
    warnings: Vec<String>,
    finished: bool,
    header: CloudHeader,
    raw: Vec<u8>,
}

const MAX_LINE: usize = 1 << 20;

impl<R: BufRead> CsvReader<R> {
    /// Reads up to the header line (or the first data line of a header-less file).
    pub fn new(mut src: R) -> Result<Self, FormatError> {
        let mut raw = Vec::new();
        let mut line_no = 0;
        let first = loop {
            let Some(l) = next_line(&mut src, &mut raw, &mut line_no)? else {
                return Err(FormatError::new(
                    F,
                    Location::None,
                    "the file holds no points",
                ));
            };
            let l = if line_no == 1 {
                l.strip_prefix('\u{feff}').unwrap_or(&l).to_string()
            } else {
                l
            };
            if is_data(&l) {
                break l;
            }
        };
        let first_no = line_no;
        let sep = [',', ';', '\t'].into_iter().find(|c| first.contains(*c));
        let head = split(&first, sep);
        let has_header = head.iter().any(|t| t.parse::<f64>().is_err());
        let names: Vec<String> = if has_header {
            head.iter().map(|h| h.to_ascii_lowercase()).collect()
        } else {
            let mut n = vec!["x".to_string(), "y".to_string(), "z".to_string()];
            if head.len() >= 4 {
                n.push("intensity".into());
            }
            n
        };
        let col = |cands: &[&str]| names.iter().position(|n| cands.contains(&n.as_str()));
        let ix = col(&["x", "points:0", "points_m_xyz:0", "x_m"]);
        let iy = col(&["y", "points:1", "points_m_xyz:1", "y_m"]);
        let iz = col(&["z", "points:2", "points_m_xyz:2", "z_m"]);
        let (Some(ix), Some(iy), Some(iz)) = (ix, iy, iz) else {
            return Err(err(
                first_no,
                format!(
                    "no x, y, z columns in the header `{first}` (expected x,y,z or VeloView's Points:0,Points:1,Points:2)"
                ),
            ));
        };
        let ii = names.iter().position(|n| is_intensity(n));
        let ir = names.iter().position(|n| is_ring(n));
        let ia = col(&["azimuth_deg"])
            .map(|k| (k, false))
            .or_else(|| col(&["azimuth"]).map(|k| (k, true)));
        let it = col(&["time_us", "adjustedtime"]);
        let iret = col(&["return"]);
        let header = CloudHeader {
            points: None,
            bounds: None,
            attributes: Attributes {
                intensity: ii.is_some(),
                ring: ir.is_some(),
                azimuth: ia.is_some(),
                time: it.is_some(),
                return_type: iret.is_some(),
                rgb: false,
            },
        };
        Ok(Self {
            src,
            sep,
            names,
            xyz: [ix, iy, iz],
            ii,
            ir,
            ia,
            it,
            iret,
            azimuth_scale: None,
            pending: (!has_header).then_some((first_no, first)),
            line_no,
            rows: 0,
            dropped: 0,
            warnings: Vec::new(),
            finished: false,
            header,
            raw,
        })
    }

    /// What the file's header line says.
    pub fn header(&self) -> &CloudHeader {
        &self.header
    }

    /// Rows left out; complete once [`Self::read_chunk`] has returned `None`.
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }

    /// The points of the next at most `max_points` rows, `None` at the end.
    pub fn read_chunk(&mut self, max_points: usize) -> Result<Option<PointCloud>, FormatError> {
        if self.finished {
            return Ok(None);
        }
        let max = max_points.max(1);
        let mut b = ChunkBuilder::new(self.header.attributes, max.min(1 << 16));
        let mut rows = 0;
        while rows < max {
            let (no, line) = match self.pending.take() {
                Some(p) => p,
                None => match next_line(&mut self.src, &mut self.raw, &mut self.line_no)? {
                    Some(l) => (self.line_no, l),
                    None => {
                        self.finished = true;
                        break;
                    }
                },
            };
            if !is_data(&line) {
                continue;
            }
            rows += 1;
            let t = split(&line, self.sep);
            let names = &self.names;
            let num = |k: usize| -> Result<f64, FormatError> {
                let s = t.get(k).copied().unwrap_or("");
                s.parse().map_err(|_| {
                    err(
                        no,
                        format!(
                            "column {} (`{}`) must be a number, found `{s}`",
                            k + 1,
                            names.get(k).map_or("", |n| n)
                        ),
                    )
                })
            };
            let [ix, iy, iz] = self.xyz;
            if !b.accept([num(ix)?, num(iy)?, num(iz)?]) {
                continue;
            }
            if let (Some(k), Some(v)) = (self.ii, b.intensity.as_mut()) {
                v.push(num(k)? as f32);
            }
            if let (Some(k), Some(v)) = (self.ir, b.ring.as_mut()) {
                let r = num(k)?;
                v.push(if r.is_finite() {
                    r.clamp(0.0, 65535.0) as u16
                } else {
                    0
                });
            }
            if let (Some((k, _)), Some(v)) = (self.ia, b.azimuth.as_mut()) {
                v.push(num(k)? as f32);
            }
            if let (Some(k), Some(v)) = (self.it, b.time.as_mut()) {
                v.push(num(k)?);
            }
            if let (Some(k), Some(v)) = (self.iret, b.ret.as_mut()) {
                let r = num(k)?;
                v.push(ReturnType::from_code(if r.is_finite() {
                    r.clamp(0.0, 255.0) as u8
                } else {
                    0
                }));
            }
        }
        self.rows += rows as u64;
        self.dropped += b.dropped;
        if let (Some((_, true)), Some(az)) = (self.ia, b.azimuth.as_mut()) {
            // VeloView writes azimuth in hundredths of a degree.
            let s = *self.azimuth_scale.get_or_insert_with(|| {
                if az.iter().any(|&a| a > 360.0) {
                    0.01
                } else {
                    1.0
                }
            });
            az.iter_mut().for_each(|a| *a *= s);
        }
        if self.finished
            && let Some(w) = dropped_warning(self.dropped, self.rows, false)
        {
            self.warnings.push(w);
        }
        if rows == 0 && self.finished {
            return Ok(None);
        }
        Ok(Some(b.finish()))
    }
}

fn is_data(l: &str) -> bool {
    let t = l.trim();
    !t.is_empty() && !t.starts_with('#') && !t.starts_with("//")
}

/// The next line as text, counting lines; `None` at the end.
fn next_line(
    src: &mut impl BufRead,
    raw: &mut Vec<u8>,
    line_no: &mut usize,
) -> Result<Option<String>, FormatError> {
    let at = *line_no + 1;
    let got = read_line_limited(src, raw, MAX_LINE)
        .map_err(|e| io_err(F, Location::Line(at), e))?
        .map_err(|()| err(at, "the line is longer than 1 MiB: is this a text cloud?"))?;
    if got == 0 {
        return Ok(None);
    }
    *line_no = at;
    let text = std::str::from_utf8(raw).map_err(|_| err(at, "the line is not text"))?;
    Ok(Some(text.trim_end_matches(['\n', '\r']).to_string()))
}

/// Writes `x,y,z,intensity,ring,azimuth_deg,time_us,return` (time absolute, µs; return as
/// tiepoint's code: 0 single, 1 strongest, 2 last, 3 strongest = last, 4 second strongest).
pub fn write_csv(out: &mut impl Write, cloud: &PointCloud) -> std::io::Result<()> {
    write_csv_header(out)?;
    write_csv_rows(out, cloud)
}

/// The header line of [`write_csv`].
pub fn write_csv_header(out: &mut impl Write) -> std::io::Result<()> {
    writeln!(out, "x,y,z,intensity,ring,azimuth_deg,time_us,return")
}

/// The rows of [`write_csv`] for `cloud`'s points.
pub fn write_csv_rows(out: &mut impl Write, cloud: &PointCloud) -> std::io::Result<()> {
    let start = cloud.meta.start_time_us.unwrap_or(0);
    let mut line = String::with_capacity(96);
    let mut w = std::io::BufWriter::new(out);
    for i in 0..cloud.len() {
        use std::fmt::Write as _;
        line.clear();
        let p = cloud.position_f64(i);
        let _ = write!(line, "{:.4},{:.4},{:.4},", p[0], p[1], p[2]);
        if let Some(v) = &cloud.intensity {
            let _ = write!(line, "{}", v[i]);
        }
        line.push(',');
        if let Some(r) = &cloud.ring {
            let _ = write!(line, "{}", r[i]);
        }
        line.push(',');
        if let Some(a) = &cloud.azimuth_deg {
            let _ = write!(line, "{:.3}", a[i]);
        }
        line.push(',');
        if let Some(t) = &cloud.time_offset_us {
            let _ = write!(line, "{:.3}", start as f64 + f64::from(t[i]));
        }
        line.push(',');
        if let Some(r) = &cloud.return_type {
            let _ = write!(line, "{}", r[i].code());
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn veloview_plain_and_headerless() {
        let v = "\"Points:0\",\"Points:1\",\"Points:2\",\"intensity\",\"laser_id\",\"azimuth\",\"distance_m\",\"adjustedtime\"\n1.5,2.5,-0.5,12,3,35990,3.0,1000\n";
        let c = read_csv(v).unwrap();
        assert_eq!(c.position_f64(0), [1.5, 2.5, -0.5]);
        assert_eq!(c.ring.as_ref().unwrap()[0], 3);
        assert!((c.azimuth_deg.as_ref().unwrap()[0] - 359.9).abs() < 1e-3);
        let p = read_csv("x,y,z\n1,2,3\n4,5,6\n").unwrap();
        assert_eq!(p.len(), 2);
        let x = read_csv("1 2 3 9\n4 5 6 8\n").unwrap();
        assert_eq!(x.intensity.unwrap(), vec![9.0, 8.0]);
        let e = read_csv("x,y,z\n1,2,3\n4,oops,6\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3") && e.contains("oops"), "{e}");
    }
}
