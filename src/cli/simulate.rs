//! `tiepoint simulate`: writes the sample site.

use std::path::PathBuf;

use clap::Args;
use tiepoint_sim::{SimulateOptions, simulate};

#[derive(Args, Debug)]
pub struct SimulateArgs {
    /// Output folder (created if missing; files in it are overwritten).
    #[arg(long)]
    pub out: PathBuf,
    /// Seed for trees, parked and moving traffic, and all noise.
    #[arg(long, default_value_t = SimulateOptions::sample_site(PathBuf::new()).seed)]
    pub seed: u64,
    /// Complete rotations per capture, at 10 Hz.
    #[arg(long, default_value_t = SimulateOptions::sample_site(PathBuf::new()).frames)]
    pub frames: usize,
    /// Fewer tiles (zoom 17–19 instead of 17–21): for tests and quick looks.
    #[arg(long)]
    pub small: bool,
}

pub fn run(args: &SimulateArgs) -> anyhow::Result<()> {
    if args.frames == 0 || args.frames > 600 {
        anyhow::bail!(
            "--frames {} is out of range: give 1 to 600 rotations",
            args.frames
        );
    }
    let started = std::time::Instant::now();
    let options = SimulateOptions {
        out: args.out.clone(),
        seed: args.seed,
        frames: args.frames,
        small: args.small,
    };
    let summary = simulate(&options, &mut |step| {
        eprintln!("{:6.1} s  {step}", started.elapsed().as_secs_f64())
    })?;
    eprintln!(
        "{:6.1} s  done: {} files in {} ({} data packets, {} returns, {} tiles, {} surveyed features)",
        started.elapsed().as_secs_f64(),
        summary.files.len(),
        args.out.display(),
        summary.data_packets,
        summary.returns,
        summary.tiles,
        summary.features
    );
    Ok(())
}
