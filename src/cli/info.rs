//! `tiepoint info`: what a file holds.

use std::fmt::Write as _;

use clap::Args;
use serde_json::json;
use tiepoint_cloud::velodyne::NmeaSentence;
use tiepoint_cloud::{CloudSource, PointCloud};

use super::cloud_args::InputArgs;

#[derive(Args, Debug)]
pub struct InfoArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Print a JSON object instead of text.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &InfoArgs) -> anyhow::Result<()> {
    let (source, _) = args.input.open()?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&info_json(&source))?);
    } else {
        print!("{}", info_text(&source));
    }
    Ok(())
}

fn utc(us: i64) -> String {
    tiepoint_cloud::time::format_utc_us(us)
}

fn cloud_summary(c: &PointCloud) -> serde_json::Value {
    let bounds = c.bounds().map(|(lo, hi)| json!({"min": lo, "max": hi}));
    json!({
        "points": c.len(),
        "bounds_m": bounds,
        "attributes": {
            "intensity": c.intensity.is_some(),
            "ring": c.ring.is_some(),
            "azimuth": c.azimuth_deg.is_some(),
            "time": c.time_offset_us.is_some(),
            "return": c.return_type.is_some(),
            "rgb": c.rgb.is_some(),
        },
    })
}

pub fn info_json(source: &CloudSource) -> serde_json::Value {
    match source {
        CloudSource::Capture {
            format, capture, ..
        } => {
            let i = &capture.index;
            let frames: Vec<_> = i
                .frames
                .iter()
                .enumerate()
                .map(|(k, f)| json!({"index": k, "points": f.points, "packets": f.packets, "start_time_us": f.start_time_us, "end_time_us": f.end_time_us}))
                .collect();
            json!({
                "format": format.name(),
                "sensor_model": i.model.name(),
                "product_byte": i.product_byte,
                "return_mode": i.return_mode.name(),
                "packet_period_us": i.packet_period_us,
                "time_reference": i.time_reference,
                "cut_azimuth_deg": f64::from(i.cut_azimuth_cdeg) / 100.0,
                "data_packets": i.data_packets,
                "position_packets": i.position_packets,
                "other_packets": i.other_packets,
                "lost_packets": i.lost_packets,
                "frame_count": i.frames.len(),
                "frames": frames,
                "gps_fixes": i.gps,
                "warnings": i.warnings,
            })
        }
        CloudSource::Cloud { format, cloud, .. } => {
            let mut v = cloud_summary(cloud);
            v["format"] = json!(format.name());
            v["sensor_model"] = json!(null);
            v["return_mode"] = json!(null);
            v["frame_count"] = json!(1);
            v["frames"] = json!([{"index": 0, "points": cloud.len(), "start_time_us": cloud.meta.start_time_us, "end_time_us": cloud.meta.end_time_us}]);
            v
        }
    }
}

pub fn info_text(source: &CloudSource) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{} ({})",
        source.path().display(),
        source.format().name()
    );
    match source {
        CloudSource::Capture { capture, .. } => {
            let i = &capture.index;
            let _ = writeln!(
                o,
                "sensor:   {} (product byte {:#04x}), {} return, {:.1} µs between packets",
                i.model.name(),
                i.product_byte,
                i.return_mode.name(),
                i.packet_period_us
            );
            let mut pts: Vec<u32> = i.frames.iter().map(|f| f.points).collect();
            pts.sort_unstable();
            let _ = writeln!(
                o,
                "frames:   {} (points per frame: min {}, median {}, max {}; {} in all)",
                i.frames.len(),
                pts[0],
                pts[pts.len() / 2],
                pts[pts.len() - 1],
                i.total_points()
            );
            if let (Some(first), Some(last)) = (i.frames.first(), i.frames.last()) {
                let _ = writeln!(
                    o,
                    "time:     {} → {} ({:.3} s; hour from {})",
                    utc(first.start_time_us),
                    utc(last.end_time_us),
                    (last.end_time_us - first.start_time_us) as f64 / 1e6,
                    i.time_reference
                );
            }
            let _ = writeln!(
                o,
                "packets:  {} data, {} position, {} other, ~{} lost",
                i.data_packets, i.position_packets, i.other_packets, i.lost_packets
            );
            let rmc: Vec<_> = i
                .gps
                .iter()
                .filter_map(|g| match &g.sentence {
                    NmeaSentence::Rmc(r) => Some((g, r)),
                    _ => None,
                })
                .collect();
            if let Some((g, r)) = rmc.first() {
                let _ = writeln!(
                    o,
                    "GPS:      {} sentences; first RMC {} {}, lat {:.6}°, lon {:.6}°, {:.1} kn, PPS {:?}",
                    i.gps.len(),
                    r.time_utc_us.map_or("(no date)".into(), utc),
                    if r.valid { "valid" } else { "not valid" },
                    r.lat_deg.unwrap_or(f64::NAN),
                    r.lon_deg.unwrap_or(f64::NAN),
                    r.speed_knots.unwrap_or(0.0),
                    g.pps
                );
            } else {
                let _ = writeln!(o, "GPS:      no fixes in the position packets");
            }
            for w in &i.warnings {
                let _ = writeln!(o, "warning:  {w}");
            }
        }
        CloudSource::Cloud { cloud, .. } => {
            let _ = writeln!(o, "points:   {}", cloud.len());
            if let Some((lo, hi)) = cloud.bounds() {
                let _ = writeln!(
                    o,
                    "bounds:   x {:.3}..{:.3}, y {:.3}..{:.3}, z {:.3}..{:.3}",
                    lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
                );
            }
            let attrs: Vec<&str> = [
                ("intensity", cloud.intensity.is_some()),
                ("ring", cloud.ring.is_some()),
                ("azimuth", cloud.azimuth_deg.is_some()),
                ("time", cloud.time_offset_us.is_some()),
                ("return", cloud.return_type.is_some()),
                ("rgb", cloud.rgb.is_some()),
            ]
            .into_iter()
            .filter_map(|(n, b)| b.then_some(n))
            .collect();
            let _ = writeln!(
                o,
                "fields:   x, y, z{}",
                attrs.iter().map(|a| format!(", {a}")).collect::<String>()
            );
        }
    }
    o
}
