//! Options shared by the commands that read point clouds.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use clap::Args;
use tiepoint_cloud::velodyne::SensorModel;
use tiepoint_cloud::{CloudSource, OpenChoices, OpenOptions, open_path};

#[derive(Args, Debug, Clone)]
pub struct InputArgs {
    /// A capture (pcap, pcapng; a ROS 2 bag: its .db3, folder or metadata.yaml) or a cloud
    /// (PCD, LAS, LAZ, PLY, CSV, XYZ); for `apply`, also a CSV table with x, y, z columns
    /// (object tracks).
    pub file: PathBuf,
    /// Sensor model, when the capture cannot tell (VLP-16, VLP-32C, HDL-32E).
    #[arg(long, value_parser = parse_model)]
    pub model: Option<SensorModel>,
    /// Laser table instead of the built-in one: a Velodyne ros-drivers YAML, or a Hesai
    /// angle-correction CSV (`Laser id,Elevation,Azimuth`).
    #[arg(long, value_name = "YAML|CSV")]
    pub calibration: Option<PathBuf>,
    /// Only packets sent to this UDP port (default: the first sensor seen).
    #[arg(long)]
    pub port: Option<u16>,
    /// Write points in the ROS frame (+x forward) instead of the Velodyne manual's (+y forward).
    /// Ouster points are always in Ouster's sensor frame (+x forward).
    #[arg(long)]
    pub ros: bool,
    /// An Ouster capture's sensor metadata JSON (default: the capture's name with `.json`).
    #[arg(long, value_name = "JSON")]
    pub metadata: Option<PathBuf>,
    /// The topic to read from a ROS 2 bag (default: its only packet or point-cloud topic).
    #[arg(long)]
    pub topic: Option<String>,
}

fn parse_model(s: &str) -> Result<SensorModel, String> {
    SensorModel::parse(s)
        .ok_or_else(|| format!("unknown sensor model `{s}`; choose VLP-16, VLP-32C or HDL-32E"))
}

impl InputArgs {
    /// The flags as the choices every front end shares.
    pub fn choices(&self) -> OpenChoices {
        OpenChoices {
            model: self.model,
            calibration: self.calibration.clone(),
            port: self.port,
            ros: self.ros,
            metadata: self.metadata.clone(),
            topic: self.topic.clone(),
        }
    }

    pub fn open_options(&self) -> anyhow::Result<OpenOptions> {
        Ok(self.choices().to_options()?)
    }

    /// Opens the file, showing indexing progress on stderr for big captures.
    pub fn open(&self) -> anyhow::Result<(CloudSource, OpenOptions)> {
        let options = self.open_options()?;
        let source = open_with_progress(&self.file, &options)?;
        if let Some(w) = self.choices().unused(&source, |k| format!("--{k}")) {
            eprintln!("warning: {}: {w}", self.file.display());
        }
        Ok((source, options))
    }
}

pub fn open_with_progress(path: &Path, options: &OpenOptions) -> anyhow::Result<CloudSource> {
    let big = std::fs::metadata(path)
        .map(|m| m.len() > 256 << 20)
        .unwrap_or(false);
    let started = std::time::Instant::now();
    let mut report = |p: tiepoint_cloud::Progress| {
        if big && p.bytes_total > 0 {
            eprint!(
                "\rindexing {}: {:5.1} % ({} frames, {:.0} s)",
                path.display(),
                100.0 * p.bytes_done as f64 / p.bytes_total as f64,
                p.frames,
                started.elapsed().as_secs_f64()
            );
        }
        ControlFlow::Continue(())
    };
    let source = open_path(path, options, &mut report);
    if big {
        eprintln!();
    }
    Ok(source?)
}
