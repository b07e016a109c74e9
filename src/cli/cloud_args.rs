//! Options shared by the commands that read point clouds.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use tiepoint_cloud::velodyne::{Convention, DecodeOptions, IndexOptions, LaserTable, SensorModel};
use tiepoint_cloud::{CloudSource, OpenOptions, open_path};

#[derive(Args, Debug, Clone)]
pub struct InputArgs {
    /// A capture (pcap, pcapng) or a cloud (PCD, LAS, LAZ, PLY, CSV, XYZ).
    pub file: PathBuf,
    /// Sensor model, when the capture cannot tell (VLP-16, VLP-32C, HDL-32E).
    #[arg(long, value_parser = parse_model)]
    pub model: Option<SensorModel>,
    /// Laser table in the ros-drivers YAML format, instead of the built-in one.
    #[arg(long, value_name = "YAML")]
    pub calibration: Option<PathBuf>,
    /// Only packets sent to this UDP port (default: the first sensor seen).
    #[arg(long)]
    pub port: Option<u16>,
    /// Write points in the ROS frame (+x forward) instead of the Velodyne manual's (+y forward).
    #[arg(long)]
    pub ros: bool,
}

fn parse_model(s: &str) -> Result<SensorModel, String> {
    SensorModel::parse(s)
        .ok_or_else(|| format!("unknown sensor model `{s}`; choose VLP-16, VLP-32C or HDL-32E"))
}

impl InputArgs {
    pub fn open_options(&self) -> anyhow::Result<OpenOptions> {
        let table = match &self.calibration {
            Some(p) => {
                let text = std::fs::read_to_string(p)
                    .with_context(|| format!("cannot read {}", p.display()))?;
                Some(LaserTable::from_ros_yaml(&text, &p.display().to_string())?)
            }
            None => None,
        };
        Ok(OpenOptions {
            index: IndexOptions {
                model: self.model,
                source: tiepoint_cloud::velodyne::DataSource {
                    src_ip: None,
                    port: self.port,
                },
            },
            decode: DecodeOptions {
                convention: if self.ros {
                    Convention::Ros
                } else {
                    Convention::Velodyne
                },
                table,
                min_range_m: 0.0,
            },
        })
    }

    /// Opens the file, showing indexing progress on stderr for big captures.
    pub fn open(&self) -> anyhow::Result<(CloudSource, OpenOptions)> {
        let options = self.open_options()?;
        let source = open_with_progress(&self.file, &options)?;
        Ok((source, options))
    }
}

pub fn open_with_progress(path: &Path, options: &OpenOptions) -> anyhow::Result<CloudSource> {
    let big = std::fs::metadata(path)
        .map(|m| m.len() > 256 << 20)
        .unwrap_or(false);
    let started = std::time::Instant::now();
    let mut report = |p: tiepoint_cloud::velodyne::Progress| {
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
