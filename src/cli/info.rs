//! `tiepoint info`: what a file holds.

use std::fmt::Write as _;

use clap::Args;
use serde_json::json;
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::velodyne::NmeaSentence;
use tiepoint_cloud::{CloudSource, CloudStats};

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
    let (mut source, options) = args.input.open()?;
    let stats = cloud_stats(&mut source, &options.decode)?;
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&info_json(&source, stats.as_ref()))?
        );
    } else {
        print!("{}", info_text(&source, stats.as_ref()));
    }
    for w in source.read_warnings() {
        eprintln!("warning: {}: {w}", source.path().display());
    }
    Ok(())
}

/// A cloud's figures: the header's where it states them (LAS/LAZ: count and bounds, no
/// point read), else one streamed pass (memory bounded by a chunk). `None` for captures.
pub fn cloud_stats(
    source: &mut CloudSource,
    decode: &DecodeOptions,
) -> anyhow::Result<Option<CloudStats>> {
    Ok(match source {
        CloudSource::Cloud { .. } => Some(source.stats(0, decode)?),
        _ => None,
    })
}

fn utc(us: i64) -> String {
    tiepoint_cloud::time::format_utc_us(us)
}

fn cloud_summary(c: &CloudStats) -> serde_json::Value {
    let bounds = c.bounds.map(|(lo, hi)| json!({"min": lo, "max": hi}));
    json!({
        "points": c.points,
        "bounds_m": bounds,
        "from_header": c.from_header,
        "attributes": c.attributes,
    })
}

pub fn info_json(source: &CloudSource, stats: Option<&CloudStats>) -> serde_json::Value {
    match source {
        CloudSource::Velodyne {
            format, capture, ..
        } => {
            let i = &capture.index;
            let frames: Vec<_> = i
                .frames
                .iter()
                .enumerate()
                .map(|(k, f)| json!({"index": k, "points": f.points, "packets": f.packets, "start_time_us": f.start_time_us, "end_time_us": f.end_time_us}))
                .collect();
            let bag = capture.bag.as_ref();
            json!({
                "format": format.name(),
                "bag_topic": bag.map(|b| &b.topic.name),
                "bag_message_type": bag.map(|b| &b.topic.type_name),
                "bag_packets": bag.map(|b| b.packets),
                "sensor_vendor": "Velodyne",
                "sensor_model": i.model.name(),
                "firmware": null,
                "profile": null,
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
        CloudSource::Ouster {
            format, capture, ..
        } => {
            let i = &capture.index;
            let m = &i.metadata;
            let frames: Vec<_> = i
                .frames
                .iter()
                .enumerate()
                .map(|(k, f)| json!({"index": k, "frame_id": f.frame_id, "points": f.points, "packets": f.packets, "columns": f.columns, "start_time_us": f.start_time_us, "end_time_us": f.end_time_us}))
                .collect();
            let bag = capture.bag.as_ref();
            json!({
                "format": format.name(),
                "bag_topic": bag.map(|b| &b.topic.name),
                "bag_message_type": bag.map(|b| &b.topic.type_name),
                "bag_packets": bag.map(|b| b.packets),
                "sensor_vendor": "Ouster",
                "sensor_model": m.model_name(),
                "serial_number": m.prod_sn,
                "firmware": m.firmware,
                "profile": m.profile.name(),
                "lidar_mode": m.lidar_mode,
                "beams": m.pixels_per_column,
                "columns_per_frame": m.columns_per_frame,
                "return_mode": if m.profile.returns() == 2 { "dual" } else { "single" },
                "metadata": capture.metadata_path.display().to_string(),
                "time_reference": i.clock.reference,
                "lidar_packets": i.lidar_packets,
                "imu_packets": i.imu_packets,
                "other_packets": i.other_packets,
                "missing_columns": i.missing_columns,
                "frame_count": i.frames.len(),
                "frames": frames,
                "warnings": i.warnings,
            })
        }
        CloudSource::Hesai {
            format, capture, ..
        } => {
            let i = &capture.index;
            let bag = capture.bag.as_ref();
            let frames: Vec<_> = i
                .frames
                .iter()
                .enumerate()
                .map(|(k, f)| json!({"index": k, "points": f.points, "packets": f.packets, "start_time_us": f.start_time_us, "end_time_us": f.end_time_us}))
                .collect();
            json!({
                "format": format.name(),
                "bag_topic": bag.map(|b| &b.topic.name),
                "bag_message_type": bag.map(|b| &b.topic.type_name),
                "bag_packets": bag.map(|b| b.packets),
                "sensor_vendor": "Hesai",
                "sensor_model": i.model.name(),
                "firmware": null,
                "profile": null,
                "return_mode": i.return_mode_name(),
                "return_mode_byte": i.return_mode,
                "angle_table": capture.table,
                "time_reference": i.time_reference,
                "data_packets": i.data_packets,
                "other_packets": i.other_packets,
                "frame_count": i.frames.len(),
                "frames": frames,
                "warnings": i.warnings,
            })
        }
        CloudSource::BagClouds { clouds, .. } => {
            let frames: Vec<_> = clouds
                .frames
                .iter()
                .enumerate()
                .map(|(k, f)| json!({"index": k, "points": f.points, "start_time_us": f.stamp_ns.div_euclid(1000), "end_time_us": f.stamp_ns.div_euclid(1000)}))
                .collect();
            json!({
                "format": "ros2-bag",
                "bag_topic": clouds.bag.topic.name,
                "bag_message_type": clouds.bag.topic.type_name,
                "fields": clouds.fields,
                "sensor_vendor": null,
                "sensor_model": null,
                "firmware": null,
                "profile": null,
                "return_mode": null,
                "frame_count": clouds.frames.len(),
                "frames": frames,
                "warnings": clouds.bag.notes,
            })
        }
        CloudSource::Cloud {
            format, warnings, ..
        } => {
            let empty = CloudStats {
                points: 0,
                bounds: None,
                attributes: Default::default(),
                start_time_us: None,
                end_time_us: None,
                from_header: false,
            };
            let c = stats.unwrap_or(&empty);
            let mut v = cloud_summary(c);
            v["format"] = json!(format.name());
            v["sensor_vendor"] = json!(null);
            v["sensor_model"] = json!(null);
            v["firmware"] = json!(null);
            v["profile"] = json!(null);
            v["return_mode"] = json!(null);
            v["frame_count"] = json!(1);
            v["frames"] = json!([{"index": 0, "points": c.points, "start_time_us": c.start_time_us, "end_time_us": c.end_time_us}]);
            v["warnings"] = json!(warnings);
            v
        }
    }
}

/// "frames: N (points per frame: min, median, max; total)" for a capture.
fn frames_line(o: &mut String, source: &CloudSource) {
    let mut pts = source.frame_points().unwrap_or_default();
    if pts.is_empty() {
        return;
    }
    pts.sort_unstable();
    let _ = writeln!(
        o,
        "frames:   {} (points per frame: min {}, median {}, max {}; {} in all)",
        pts.len(),
        pts[0],
        pts[pts.len() / 2],
        pts[pts.len() - 1],
        pts.iter().map(|&p| u64::from(p)).sum::<u64>()
    );
}

pub fn info_text(source: &CloudSource, stats: Option<&CloudStats>) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "{} ({})",
        source.path().display(),
        source.format().name()
    );
    match source {
        CloudSource::Velodyne { capture, .. } => {
            let i = &capture.index;
            if let Some(b) = &capture.bag {
                let _ = writeln!(
                    o,
                    "topic:    {} ({}, {} packets)",
                    b.topic.name, b.topic.type_name, b.packets
                );
            }
            let _ = writeln!(
                o,
                "sensor:   {} (product byte {:#04x}), {} return, {:.1} µs between packets",
                i.model.name(),
                i.product_byte,
                i.return_mode.name(),
                i.packet_period_us
            );
            frames_line(&mut o, source);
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
        CloudSource::Ouster { capture, .. } => {
            let i = &capture.index;
            let m = &i.metadata;
            let _ = writeln!(
                o,
                "sensor:   Ouster {} (serial {}, firmware {}), {}, {} beams × {} columns ({})",
                m.model_name(),
                if m.prod_sn.is_empty() {
                    "unknown"
                } else {
                    &m.prod_sn
                },
                if m.firmware.is_empty() {
                    "unknown"
                } else {
                    &m.firmware
                },
                m.profile.name(),
                m.pixels_per_column,
                m.columns_per_frame,
                m.lidar_mode
            );
            let _ = writeln!(o, "metadata: {}", capture.metadata_path.display());
            frames_line(&mut o, source);
            if let (Some(first), Some(last)) = (i.frames.first(), i.frames.last()) {
                let _ = writeln!(
                    o,
                    "time:     {} → {} ({:.3} s; {})",
                    utc(first.start_time_us),
                    utc(last.end_time_us),
                    (last.end_time_us - first.start_time_us) as f64 / 1e6,
                    if i.clock.reference == "sensor" {
                        "the sensor's synchronised clock"
                    } else {
                        "the sensor counts from power-up: the date is the capture's host clock"
                    }
                );
            }
            let _ = writeln!(
                o,
                "packets:  {} lidar, {} IMU, {} other; {} columns missing",
                i.lidar_packets, i.imu_packets, i.other_packets, i.missing_columns
            );
            for w in &i.warnings {
                let _ = writeln!(o, "warning:  {w}");
            }
        }
        CloudSource::Hesai { capture, .. } => {
            let i = &capture.index;
            if let Some(b) = &capture.bag {
                let _ = writeln!(
                    o,
                    "topic:    {} ({}, {} packets)",
                    b.topic.name, b.topic.type_name, b.packets
                );
            }
            let _ = writeln!(
                o,
                "sensor:   Hesai {}, {} return (byte {:#04x}); angle table {}",
                i.model.name(),
                i.return_mode_name(),
                i.return_mode,
                capture.table
            );
            frames_line(&mut o, source);
            if let (Some(first), Some(last)) = (i.frames.first(), i.frames.last()) {
                let _ = writeln!(
                    o,
                    "time:     {} → {} ({:.3} s; from the {})",
                    utc(first.start_time_us),
                    utc(last.end_time_us),
                    (last.end_time_us - first.start_time_us) as f64 / 1e6,
                    if i.time_reference == "sensor" {
                        "packets' UTC date"
                    } else {
                        "capture's clock"
                    }
                );
            }
            let _ = writeln!(
                o,
                "packets:  {} data, {} other",
                i.data_packets, i.other_packets
            );
            for w in &i.warnings {
                let _ = writeln!(o, "warning:  {w}");
            }
        }
        CloudSource::BagClouds { clouds, .. } => {
            let _ = writeln!(
                o,
                "topic:    {} ({}; fields {})",
                clouds.bag.topic.name,
                clouds.bag.topic.type_name,
                clouds.fields.join(", ")
            );
            let pts: Vec<u64> = clouds.frames.iter().map(|f| f.points).collect();
            let _ = writeln!(
                o,
                "frames:   {} ({} points in all)",
                pts.len(),
                pts.iter().sum::<u64>()
            );
            if let (Some(first), Some(last)) = (clouds.frames.first(), clouds.frames.last()) {
                let _ = writeln!(
                    o,
                    "time:     {} → {} (message stamps)",
                    utc(first.stamp_ns.div_euclid(1000)),
                    utc(last.stamp_ns.div_euclid(1000))
                );
            }
            for w in &clouds.bag.notes {
                let _ = writeln!(o, "note:     {w}");
            }
        }
        CloudSource::Cloud { .. } => {
            let Some(c) = stats else { return o };
            let said = if c.from_header {
                " (from the header)"
            } else {
                ""
            };
            let _ = writeln!(o, "points:   {}{said}", c.points);
            if let Some((lo, hi)) = c.bounds {
                let _ = writeln!(
                    o,
                    "bounds:   x {:.3}..{:.3}, y {:.3}..{:.3}, z {:.3}..{:.3}{said}",
                    lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]
                );
            }
            let a = c.attributes;
            let attrs: Vec<&str> = [
                ("intensity", a.intensity),
                ("ring", a.ring),
                ("azimuth", a.azimuth),
                ("time", a.time),
                ("return", a.return_type),
                ("rgb", a.rgb),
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
