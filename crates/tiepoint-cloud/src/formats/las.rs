//! LAS 1.2–1.4 and LAZ through the `las` crate (LAZ via `laz`).

use std::path::Path;

use super::{FormatError, Location};
use crate::cloud::{PointCloud, ReturnType};

pub fn read_las(path: &Path) -> Result<PointCloud, FormatError> {
    let fmt = if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("laz"))
    {
        "LAZ"
    } else {
        "LAS"
    };
    let mut reader = las::Reader::from_path(path)
        .map_err(|e| FormatError::new(fmt, Location::None, e.to_string()))?;
    let header = reader.header().clone();
    let n = header.number_of_points();
    // The header's count must fit in the file (a point record is ≥ 20 bytes, LAZ compresses
    // roughly 10×): a lying header must not make us reserve gigabytes.
    let file_len = std::fs::metadata(path).map(|m| m.len()).unwrap_or(0);
    if n > file_len.saturating_mul(if fmt == "LAZ" { 40 } else { 1 }) / 20 + 1 {
        return Err(FormatError::new(
            fmt,
            Location::None,
            format!("the header claims {n} points, more than a {file_len}-byte file can hold"),
        ));
    }
    let mut xyz = Vec::with_capacity(n as usize);
    let (mut inten, mut rgb, mut gps, mut ret) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut any_rgb = false;
    for (k, point) in reader.points().enumerate() {
        let p =
            point.map_err(|e| FormatError::new(fmt, Location::None, format!("point {k}: {e}")))?;
        xyz.push([p.x, p.y, p.z]);
        inten.push(f32::from(p.intensity));
        if let Some(c) = p.color {
            any_rgb = true;
            rgb.push(
                [c.red, c.green, c.blue].map(|v| if v > 255 { (v >> 8) as u8 } else { v as u8 }),
            );
        } else {
            rgb.push([0; 3]);
        }
        gps.push(p.gps_time);
        ret.push(match (p.return_number, p.number_of_returns) {
            (_, 0 | 1) => ReturnType::Single,
            (r, n) if r == n => ReturnType::Last,
            _ => ReturnType::Strongest,
        });
    }
    let mut cloud = PointCloud::from_f64_positions(&xyz);
    cloud.intensity = Some(inten);
    cloud.rgb = any_rgb.then_some(rgb);
    cloud.return_type = Some(ret);
    if gps.iter().all(Option::is_some) && !gps.is_empty() {
        // GPS time (seconds): kept as offsets from the first point, µs.
        let t0 = gps[0].unwrap_or(0.0);
        cloud.time_offset_us = Some(
            gps.iter()
                .map(|t| ((t.unwrap_or(t0) - t0) * 1e6) as f32)
                .collect(),
        );
    }
    Ok(cloud)
}

/// Writes LAS 1.2, point format 1 (with GPS time holding the point's absolute time in
/// seconds when known), 0.1 mm scale, offset at the cloud's origin.
pub fn write_las(path: &Path, cloud: &PointCloud) -> Result<(), FormatError> {
    let e = |m: String| FormatError::new("LAS", Location::None, m);
    let mut builder = las::Builder::from((1, 2));
    builder.point_format = las::point::Format::new(1).map_err(|x| e(x.to_string()))?;
    builder.transforms = las::Vector {
        x: las::Transform {
            scale: 1e-4,
            offset: cloud.origin[0],
        },
        y: las::Transform {
            scale: 1e-4,
            offset: cloud.origin[1],
        },
        z: las::Transform {
            scale: 1e-4,
            offset: cloud.origin[2],
        },
    };
    builder.generating_software = "tiepoint".into();
    let header = builder.into_header().map_err(|x| e(x.to_string()))?;
    let mut w = las::Writer::from_path(path, header).map_err(|x| e(x.to_string()))?;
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
            gps_time: cloud
                .time_offset_us
                .as_ref()
                .map(|t| (start + f64::from(t[i])) * 1e-6),
            user_data: cloud.ring.as_ref().map_or(0, |r| r[i].min(255) as u8),
            ..Default::default()
        };
        w.write_point(point).map_err(|x| e(x.to_string()))?;
    }
    w.close().map_err(|x| e(x.to_string()))
}
