//! `tiepoint extract`: one frame to CSV, PCD, PLY or LAS.

use std::path::{Path, PathBuf};

use anyhow::{Context, bail};
use clap::Args;
use tiepoint_cloud::PointCloud;
use tiepoint_cloud::formats::{csv, las, pcd, ply};
use tiepoint_core::io::PendingFile;

use super::cloud_args::InputArgs;
use super::write_output_bytes;

#[derive(Args, Debug)]
pub struct ExtractArgs {
    #[command(flatten)]
    pub input: InputArgs,
    /// Frame number, from 0 (see `tiepoint info`).
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Output file; the extension chooses the format: .csv, .pcd, .ply or .las.
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
}

pub fn run(args: &ExtractArgs) -> anyhow::Result<()> {
    let ext = args
        .output
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if !matches!(ext.as_str(), "csv" | "pcd" | "ply" | "las") {
        bail!(
            "{}: the output extension must be .csv, .pcd, .ply or .las",
            args.output.display()
        );
    }
    let (mut source, options) = args.input.open()?;
    // What indexing found (damage skipped, a cut end, a second sensor) is said here too.
    if let tiepoint_cloud::CloudSource::Capture { capture, .. } = &source {
        for w in &capture.index.warnings {
            eprintln!("warning: {}: {w}", args.input.file.display());
        }
    }
    let cloud = source.frame(args.frame, &options.decode)?;
    write_cloud(&args.output, &ext, &cloud)?;
    eprintln!(
        "frame {} ({} points) written to {}",
        args.frame,
        cloud.len(),
        args.output.display()
    );
    Ok(())
}

pub fn write_cloud(path: &Path, ext: &str, cloud: &PointCloud) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    match ext {
        "csv" => csv::write_csv(&mut bytes, cloud)?,
        "pcd" => pcd::write_pcd(&mut bytes, cloud)?,
        "ply" => ply::write_ply(&mut bytes, cloud)?,
        "las" => {
            // The las crate writes to a path: a temporary file of this call beside the
            // target (removed on error), then renamed.
            let fail = || format!("cannot write {}", path.display());
            let (pending, _) = PendingFile::beside(path, "tmp").with_context(fail)?;
            las::write_las(pending.temp_path(), cloud).with_context(fail)?;
            return pending.replace().with_context(fail);
        }
        _ => bail!("unsupported output format .{ext}"),
    }
    write_output_bytes(path, &bytes)
}
