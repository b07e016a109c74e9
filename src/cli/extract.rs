//! `tiepoint extract`: one frame to CSV, PCD, PLY or LAS.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;
use tiepoint_cloud::DEFAULT_CHUNK;
use tiepoint_cloud::formats::writer::CloudWriter;

use super::cloud_args::InputArgs;
use tiepoint_workflow::map_files::via_partial;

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
    for w in source.index_warnings() {
        eprintln!("warning: {}: {w}", args.input.file.display());
    }
    // Chunk by chunk from the reader to the writer: memory is bounded by a chunk, not by
    // the cloud.
    let is_capture = source.is_capture();
    let input = args.input.file.display().to_string();
    let mut chunks = source.chunks(args.frame, &options.decode, DEFAULT_CHUNK)?;
    let count = via_partial(&args.output, |tmp| {
        let mut w = CloudWriter::create(tmp, &ext)?;
        while let Some(chunk) = chunks.next_chunk()? {
            w.write(chunk)?;
        }
        let count = w.finish()?;
        // A cloud file of a header and nothing else is no cloud (a capture's frame may be
        // empty: the sensor saw nothing).
        if count == 0 && !is_capture {
            bail!("{input} holds no points (a header and nothing else): nothing was written");
        }
        Ok(count)
    })?;
    drop(chunks);
    for w in source.read_warnings() {
        eprintln!("warning: {}: {w}", source.path().display());
    }
    eprintln!(
        "frame {} ({count} points) written to {}",
        args.frame,
        args.output.display()
    );
    Ok(())
}
