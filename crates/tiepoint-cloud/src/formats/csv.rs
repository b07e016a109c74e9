//! CSV and XYZ text clouds: VeloView's export (`Points:0,Points:1,Points:2,intensity,
//! laser_id,azimuth,…` or `Points_m_XYZ:0…`), tiepoint's own extract
//! (`x,y,z,intensity,ring,azimuth_deg,time_us,return`), plain `x,y,z[,intensity]`, and
//! header-less XYZ (x y z [intensity] per line, separated by spaces, tabs, commas or `;`).

use std::io::Write;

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

pub fn read_csv(text: &str) -> Result<PointCloud, FormatError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut lines = text.lines().enumerate().filter(|(_, l)| {
        let t = l.trim();
        !t.is_empty() && !t.starts_with('#') && !t.starts_with("//")
    });
    let Some((first_no, first)) = lines.next() else {
        return Err(FormatError::new(
            F,
            Location::None,
            "the file holds no points",
        ));
    };
    let sep = [',', ';', '\t'].into_iter().find(|c| first.contains(*c));
    let head = split(first, sep);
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
            first_no + 1,
            format!(
                "no x, y, z columns in the header `{first}` (expected x,y,z or VeloView's Points:0,Points:1,Points:2)"
            ),
        ));
    };
    let ii = names.iter().position(|n| is_intensity(n));
    let ir = names.iter().position(|n| is_ring(n));
    let ia_deg = col(&["azimuth_deg"]);
    let ia_raw = col(&["azimuth"]);
    let it = col(&["time_us", "adjustedtime"]);
    let iret = col(&["return"]);

    let mut xyz = Vec::new();
    let (mut inten, mut ring, mut az, mut time, mut ret) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let data_lines: Box<dyn Iterator<Item = (usize, &str)>> = if has_header {
        Box::new(lines)
    } else {
        Box::new(std::iter::once((first_no, first)).chain(lines))
    };
    for (no, line) in data_lines {
        let t = split(line, sep);
        let num = |k: usize| -> Result<f64, FormatError> {
            let s = t.get(k).copied().unwrap_or("");
            let v: f64 = s.parse().map_err(|_| {
                err(
                    no + 1,
                    format!(
                        "column {} (`{}`) must be a number, found `{s}`",
                        k + 1,
                        names.get(k).map_or("", |n| n)
                    ),
                )
            })?;
            Ok(v)
        };
        let (x, y, z) = (num(ix)?, num(iy)?, num(iz)?);
        if !(x.is_finite() && y.is_finite() && z.is_finite()) {
            continue;
        }
        xyz.push([x, y, z]);
        if let Some(k) = ii {
            inten.push(num(k)? as f32);
        }
        if let Some(k) = ir {
            ring.push(num(k)?.clamp(0.0, 65535.0) as u16);
        }
        if let Some(k) = ia_deg {
            az.push(num(k)? as f32);
        } else if let Some(k) = ia_raw {
            az.push(num(k)? as f32);
        }
        if let Some(k) = it {
            time.push(num(k)?);
        }
        if let Some(k) = iret {
            ret.push(ReturnType::from_code(num(k)? as u8));
        }
    }
    let mut cloud = PointCloud::from_f64_positions(&xyz);
    cloud.intensity = ii.map(|_| inten);
    cloud.ring = ir.map(|_| ring);
    if ia_deg.is_none() && ia_raw.is_some() && az.iter().any(|&a| a > 360.0) {
        // VeloView writes azimuth in hundredths of a degree.
        az.iter_mut().for_each(|a| *a /= 100.0);
    }
    cloud.azimuth_deg = (ia_deg.is_some() || ia_raw.is_some()).then_some(az);
    if !time.is_empty() {
        let t0 = time.iter().copied().fold(f64::INFINITY, f64::min);
        cloud.meta.start_time_us = Some(t0.round() as i64);
        cloud.meta.end_time_us = Some(
            time.iter()
                .copied()
                .fold(f64::NEG_INFINITY, f64::max)
                .round() as i64,
        );
        cloud.time_offset_us = Some(time.iter().map(|t| (t - t0.round()) as f32).collect());
    }
    cloud.return_type = iret.map(|_| ret);
    Ok(cloud)
}

/// Writes `x,y,z,intensity,ring,azimuth_deg,time_us,return` (time absolute, µs; return as
/// tiepoint's code: 0 single, 1 strongest, 2 last, 3 strongest = last, 4 second strongest).
pub fn write_csv(out: &mut impl Write, cloud: &PointCloud) -> std::io::Result<()> {
    writeln!(out, "x,y,z,intensity,ring,azimuth_deg,time_us,return")?;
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
