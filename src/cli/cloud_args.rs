//! Options shared by the commands that read point clouds.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use tiepoint_cloud::velodyne::{Convention, DecodeOptions, IndexOptions, LaserTable, SensorModel};
use tiepoint_cloud::{CloudSource, OpenOptions, open_path};

#[derive(Args, Debug, Clone)]
pub struct InputArgs {
    /// A capture (pcap, pcapng; a ROS 2 bag: its .db3, folder or metadata.yaml) or a cloud
    /// (PCD, LAS, LAZ, PLY, CSV, XYZ).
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
    pub fn open_options(&self) -> anyhow::Result<OpenOptions> {
        let hesai = self
            .calibration
            .as_ref()
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")));
        let table = match self.calibration.as_ref().filter(|_| hesai.is_none()) {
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
            ouster_metadata: self.metadata.clone(),
            topic: self.topic.clone(),
            hesai_calibration: hesai.cloned(),
        })
    }

    /// Opens the file, showing indexing progress on stderr for big captures.
    pub fn open(&self) -> anyhow::Result<(CloudSource, OpenOptions)> {
        let options = self.open_options()?;
        let source = open_with_progress(&self.file, &options)?;
        if let Some(w) = self.unused_options(&source) {
            eprintln!("warning: {}: {w}", self.file.display());
        }
        Ok((source, options))
    }

    /// A sentence when an option given is not for this file's sensor (a Hesai table for a
    /// Velodyne capture, Ouster metadata for a cloud file), so that it is not silently
    /// ignored.
    fn unused_options(&self, source: &CloudSource) -> Option<String> {
        let what = match source {
            CloudSource::Capture { .. } => "a Velodyne capture",
            CloudSource::Hesai { .. } => "a Hesai capture",
            CloudSource::Ouster { .. } => "an Ouster capture",
            _ => "not a sensor capture",
        };
        let is = |m: fn(&CloudSource) -> bool| m(source);
        let mut unused = Vec::new();
        if let Some(c) = &self.calibration {
            let csv = c.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv"));
            let fits = if csv {
                is(|s| matches!(s, CloudSource::Hesai { .. }))
            } else {
                is(|s| matches!(s, CloudSource::Capture { .. }))
            };
            if !fits {
                unused.push(format!(
                    "--calibration {} ({}) was not used",
                    c.display(),
                    if csv {
                        "a Hesai angle table"
                    } else {
                        "a Velodyne laser table"
                    }
                ));
            }
        }
        if let Some(m) = &self.metadata
            && !is(|s| matches!(s, CloudSource::Ouster { .. }))
        {
            unused.push(format!("--metadata {} was not used", m.display()));
        }
        if self.model.is_some() && !is(|s| matches!(s, CloudSource::Capture { .. })) {
            unused.push("--model (a Velodyne model) was not used".into());
        }
        (!unused.is_empty()).then(|| format!("it is {what}: {}", unused.join("; ")))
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
