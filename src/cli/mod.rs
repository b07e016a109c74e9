//! The headless commands: argument parsing and terminal output over the libraries
//! (`tiepoint_core`, `tiepoint_cloud`, `tiepoint_workflow`), where the work itself lives, shared
//! with the app.

mod align;
mod analyze;
mod apply;
mod autopair;
mod cloud_args;
mod export;
mod extract;
mod fit;
mod height;
mod info;
mod progress;
mod record;
mod refine;
mod replay;
mod simulate;
mod sync;

use std::path::Path;

use anyhow::{Context, bail};
use clap::{Parser, Subcommand};
use tiepoint_core::geodesy::Geodetic;

pub use tiepoint_workflow::GENERATOR;

#[derive(Parser, Debug)]
#[command(name = "tiepoint", version, about = "Georeference roadside LiDAR sensors: pairs in, LiDAR → WGS 84 calibration out.", long_about = None)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    pub command: Option<Command>,
    /// With no subcommand: a project (.json) or a capture / point cloud to open in the app
    /// (default: the bundled sample site).
    pub open: Option<std::path::PathBuf>,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Fit the LiDAR → Earth transform to reference pairs and report residuals and pose.
    Fit(fit::FitArgs),
    /// Place a cloud or capture on aerial imagery without pairs: east, north and yaw from the photo, a calibration and image pairs out.
    Align(align::AlignArgs),
    /// Find the survey's features in a capture from a few pairs, with a confidence for each.
    Autopair(autopair::AutopairArgs),
    /// Describe a capture or point cloud: format, sensor, return mode, frames, times, GPS.
    Info(info::InfoArgs),
    /// Write one frame of a capture (or a cloud) as CSV, PCD, PLY or LAS.
    Extract(extract::ExtractArgs),
    /// Judge a calibration: check points, offset against pair count, zones, models; HTML report.
    Analyze(analyze::AnalyzeArgs),
    /// Write the calibration for another tool: PDAL, CloudCompare, ROS 2, URDF, Autoware, GeoJSON, KML, V2X, CSV.
    Export(export::ExportArgs),
    /// Map points (a capture, a cloud, or a table of tracks) to WGS 84 longitude, latitude, height.
    Apply(apply::ApplyArgs),
    /// Match the frames of two captures in time and estimate their clock offset.
    Sync(sync::SyncArgs),
    /// Refine one sensor's calibration against another's by ICP on their static background.
    Refine(refine::RefineArgs),
    /// Send a capture's packets over UDP at their recorded timing, as the sensor would.
    Replay(replay::ReplayArgs),
    /// Record a sensor's packets from the network to a pcap, without the window.
    Record(record::RecordArgs),
    /// Convert a height above sea level (orthometric, EGM96) to WGS 84 ellipsoidal, or back.
    Height(height::HeightArgs),
    /// Write the simulated sample site: two VLP-32C captures, orthophoto tiles, a GNSS survey, the truth.
    Simulate(simulate::SimulateArgs),
    /// Print the folder of the sample site the app opens (its captures, survey and pairs), or where it was looked for.
    SampleSite,
}

pub fn run(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Fit(args) => fit::run(&args),
        Command::Align(args) => align::run(&args),
        Command::Info(args) => info::run(&args),
        Command::Autopair(args) => autopair::run(&args),
        Command::Extract(args) => extract::run(&args),
        Command::Simulate(args) => simulate::run(&args),
        Command::Sync(args) => sync::run(&args),
        Command::Refine(args) => refine::run(&args),
        Command::Replay(args) => replay::run(&args),
        Command::Record(args) => record::run(&args),
        Command::Export(args) => export::run(&args),
        Command::Analyze(args) => analyze::run(&args),
        Command::Apply(args) => apply::run(&args),
        Command::Height(args) => height::run(&args),
        Command::SampleSite => match crate::sample_site::find() {
            Some(dir) => {
                println!("{}", dir.display());
                Ok(())
            }
            None => bail!("{}", crate::sample_site::missing()),
        },
    }
}

/// Parses `LAT,LON,H` (degrees, degrees, metres ellipsoidal).
pub fn parse_origin(s: &str) -> anyhow::Result<Geodetic> {
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    if parts.len() != 3 {
        bail!("--origin wants LAT,LON,H (degrees, degrees, ellipsoidal metres), got `{s}`");
    }
    let num = |i: usize, what: &str| -> anyhow::Result<f64> {
        let v: f64 = parts[i]
            .parse()
            .with_context(|| format!("--origin: {what} `{}` is not a number", parts[i]))?;
        if !v.is_finite() {
            bail!("--origin: {what} `{}` is not finite", parts[i]);
        }
        Ok(v)
    };
    let (lat, lon, h) = (num(0, "latitude")?, num(1, "longitude")?, num(2, "height")?);
    if let Err(message) = tiepoint_core::geodesy::check_lat_lon_h(lat, lon, Some(h)) {
        bail!("--origin: {message} (the order is LAT,LON,H)");
    }
    Ok(Geodetic::lat_lon_h(lat, lon, h))
}

/// The elevation layer named on the command line (`--elevation TILES`), opened; the error
/// names it.
pub fn open_elevation(
    text: &str,
    encoding: tiepoint_tiles::ElevationEncoding,
) -> anyhow::Result<tiepoint_tiles::ElevationSampler> {
    let layer = tiepoint_tiles::ElevationSource {
        source: tiepoint_tiles::TileSource::from_text(text, "an elevation layer")
            .map_err(anyhow::Error::msg)?,
        encoding,
    };
    tiepoint_tiles::ElevationSampler::open(&layer).map_err(|e| anyhow::anyhow!("{text}: {e}"))
}

/// Writes a file atomically, naming it in any error.
pub fn write_output(path: &Path, text: &str) -> anyhow::Result<()> {
    write_output_bytes(path, text.as_bytes())
}

pub fn write_output_bytes(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    tiepoint_core::io::write_atomically(path, bytes)
        .with_context(|| format!("cannot write {}", path.display()))
}
