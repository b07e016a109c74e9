//! `tiepoint align`: a cloud or capture placed on aerial imagery without clicked pairs — the
//! sensor's east, north and yaw from matching its ground to the photo, the roll and pitch from
//! levelling, the height from the ground's — written as a calibration and image pairs.

use std::ops::ControlFlow;
use std::path::PathBuf;

use clap::Args;
use tiepoint_core::calibrate::GroundHeight;
use tiepoint_core::geodesy::GeoidModel;
use tiepoint_core::pairs::{read_pairs_csv, write_pairs_csv};
use tiepoint_workflow::align::{AlignJob, Imagery, align_clouds};
use tiepoint_workflow::levelling::{LEVEL_FRAMES, spread_frames};

use super::cloud_args::InputArgs;
use super::write_output;

#[derive(Args, Debug)]
#[command(allow_negative_numbers = true)]
pub struct AlignArgs {
    /// The capture or cloud, and how to read it.
    #[command(flatten)]
    pub input: InputArgs,
    /// The imagery: an .mbtiles file, a folder of z/x/y tiles or a URL template.
    #[arg(long, value_name = "SOURCE")]
    pub basemap: String,
    /// Roughly where the sensor is: LAT,LON (degrees).
    #[arg(long, value_name = "LAT,LON")]
    pub near: String,
    /// How far from --near the sensor may be, m.
    #[arg(long, default_value_t = 50.0, value_name = "R")]
    pub radius_m: f64,
    /// Map pairs so far (a pairs CSV): the search goes around their fit instead of every
    /// heading, and they are fitted with the image pairs.
    #[arg(long, value_name = "PAIRS.csv")]
    pub pairs: Option<PathBuf>,
    /// The LiDAR origin's height above the ground, m (default: what the levelling finds).
    #[arg(long, value_name = "M")]
    pub sensor_height: Option<f64>,
    /// The ground's height above sea level (EGM96), m.
    #[arg(long, value_name = "H", conflicts_with_all = ["ground_ellipsoidal", "elevation"])]
    pub ground_orthometric: Option<f64>,
    /// The ground's height above the WGS 84 ellipsoid, m.
    #[arg(long, value_name = "H", conflicts_with = "elevation")]
    pub ground_ellipsoidal: Option<f64>,
    /// Read the ground's height under the sensor from an elevation layer (tiles).
    #[arg(long, value_name = "TILES")]
    pub elevation: Option<String>,
    /// How the elevation tiles hold heights: terrarium or terrain-rgb.
    #[arg(long, default_value = "terrarium", value_parser = tiepoint_tiles::ElevationEncoding::parse)]
    pub elevation_encoding: tiepoint_tiles::ElevationEncoding,
    /// Level the sensor from its ground (roll and pitch) instead of taking it as level.
    #[arg(long)]
    pub level: bool,
    /// Frames of a capture to use, e.g. 0..50 (ten are read, spread over them).
    #[arg(long, value_name = "A..B")]
    pub frames: Option<String>,
    /// Write the calibration document here.
    #[arg(short = 'o', long = "output", value_name = "CALIB.json")]
    pub output: PathBuf,
    /// Also write the image pairs (and the --pairs given) as a pairs CSV.
    #[arg(long, value_name = "PAIRS_OUT.csv")]
    pub pairs_out: Option<PathBuf>,
    /// Print the alignment and the calibration as JSON instead of the summary.
    #[arg(long)]
    pub json: bool,
}

fn parse_near(s: &str) -> anyhow::Result<(f64, f64)> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [lat, lon] = parts.as_slice() else {
        anyhow::bail!("--near wants LAT,LON (degrees), got `{s}`");
    };
    let num = |v: &str, what: &str| -> anyhow::Result<f64> {
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| anyhow::anyhow!("--near: the {what} `{v}` is not a number"))
    };
    let (lat, lon) = (num(lat, "latitude")?, num(lon, "longitude")?);
    tiepoint_core::geodesy::check_lat_lon_h(lat, lon, None)
        .map_err(|m| anyhow::anyhow!("--near: {m} (the order is LAT,LON)"))?;
    Ok((lat, lon))
}

pub fn run(args: &AlignArgs) -> anyhow::Result<()> {
    let started = std::time::Instant::now();
    let near = parse_near(&args.near)?;
    let name = args.input.file.display().to_string();
    let (mut source, options) = args.input.open()?;
    let count = source.frame_count();
    let range = match &args.frames {
        Some(r) => super::apply::parse_range("--frames", r, count)?,
        None => 0..count,
    };
    let frames = spread_frames(range, LEVEL_FRAMES);
    if frames.is_empty() {
        anyhow::bail!("{name} has no frames to align");
    }
    let mut clouds = Vec::with_capacity(frames.len());
    for &k in &frames {
        let (cloud, _) = source
            .frame_view(k, &options.decode, 4_000_000)
            .map_err(|e| anyhow::anyhow!("{name}, frame {k}: {e}"))?;
        clouds.push(cloud);
    }
    let ground = match (args.ground_orthometric, args.ground_ellipsoidal) {
        (Some(h_m), _) => Some(GroundHeight::Orthometric {
            h_m,
            geoid: GeoidModel::Egm96,
        }),
        (None, Some(h)) => Some(GroundHeight::Ellipsoidal(h)),
        (None, None) => None,
    };
    let ground = match &args.elevation {
        Some(text) => {
            let sampler = super::open_elevation(text, args.elevation_encoding)?;
            match sampler.height_at(near.0, near.1) {
                Ok(Some(h)) => Some(GroundHeight::Orthometric {
                    h_m: tiepoint_workflow::elevation::checked_ground(h, text)
                        .map_err(anyhow::Error::msg)?,
                    geoid: GeoidModel::Egm96,
                }),
                Ok(None) => anyhow::bail!("the elevation layer {text} has no height at --near"),
                Err(e) => anyhow::bail!("the elevation layer {text}: {e}"),
            }
        }
        None => ground,
    };
    let job = AlignJob {
        near,
        radius_m: args.radius_m,
        pairs: match &args.pairs {
            Some(p) => read_pairs_csv(p)?,
            None => Vec::new(),
        },
        sensor_height_m: args.sensor_height,
        ground,
        level: args.level,
        name: name.clone(),
    };
    let imagery = Imagery::open(&args.basemap, near)?;
    let progress = std::sync::Mutex::new(super::progress::TerminalProgress::new(format!(
        "aligning {name}"
    )));
    let result = align_clouds(&clouds, &imagery, &job, &|done, total| {
        let stop = progress.lock().map_or(ControlFlow::Continue(()), |mut p| {
            p.step(&"headings", done, total)
        });
        if stop.is_break() || tiepoint_cloud::live::interrupt::check().is_err() {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    })?;
    drop(progress);
    if let Some(l) = &result.level {
        eprintln!("tiepoint: levelled from {name}: {}", l.sentence());
    }
    for w in &result.warnings {
        eprintln!("tiepoint: warning: {w}");
    }
    write_output(&args.output, &result.fitted.document.to_json())?;
    if let Some(out) = &args.pairs_out {
        write_pairs_csv(out, &result.pairs)?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let a = &result.alignment;
    if args.json {
        let report = serde_json::json!({
            "alignment": a,
            "seconds": seconds,
            "warnings": result.warnings,
            "calibration": result.fitted.document,
        });
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "aligned {name} to {}: sensor at {:.7}°, {:.7}°, yaw {:.3}° (σ east {:.2} m, north {:.2} m, yaw {:.3}°)",
            args.basemap,
            a.lat_deg,
            a.lon_deg,
            a.yaw_deg,
            a.sigma_east_m,
            a.sigma_north_m,
            a.sigma_yaw_deg
        );
        println!(
            "score {:.3} (the best other pose {:.3}; the peak takes {:.2} of the correlation it leaves), {} ground {} on zoom {} ({:.2} m pixels), {:.1} s",
            a.score,
            a.runner_up,
            a.separation,
            a.samples,
            if a.coarse_only {
                format!("cells of {:.1} m", a.matched_cell_m)
            } else {
                "returns".to_string()
            },
            a.zoom,
            a.pixel_m,
            seconds
        );
        let cal = &result.fitted.calibration;
        println!(
            "sensor {:.2} m above the ellipsoid, heading {:.2}°, roll {:.2}°, pitch {:.2}°",
            cal.sensor.h_m, cal.sensor.heading_deg, cal.sensor.roll_deg, cal.sensor.pitch_deg
        );
        println!("calibration written to {}", args.output.display());
        if let Some(out) = &args.pairs_out {
            println!(
                "{} image pairs written to {} (source image)",
                result
                    .pairs
                    .iter()
                    .filter(|p| p.source == tiepoint_core::pairs::Source::Image)
                    .count(),
                out.display()
            );
        }
    }
    Ok(())
}
