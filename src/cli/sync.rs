//! `tiepoint sync`: match the frames of two captures in time.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;
use tiepoint_cloud::CloudSource;
use tiepoint_cloud::velodyne::synchronise;

use super::cloud_args::open_with_progress;

#[derive(Args, Debug)]
pub struct SyncArgs {
    /// The reference capture (sensor A).
    pub a: PathBuf,
    /// The capture to match to it (sensor B).
    pub b: PathBuf,
    /// B's clock minus A's, µs, when known (else estimated from the recording host's clock).
    #[arg(long)]
    pub offset_us: Option<f64>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &SyncArgs) -> anyhow::Result<()> {
    let options = tiepoint_cloud::OpenOptions::default();
    let open = |p: &PathBuf| -> anyhow::Result<_> {
        match open_with_progress(p, &options)? {
            CloudSource::Capture { capture, .. } => Ok(capture.index),
            _ => bail!(
                "{}: not a capture; time synchronisation needs packet timestamps",
                p.display()
            ),
        }
    };
    let (a, b) = (open(&args.a)?, open(&args.b)?);
    let r = synchronise(&a, &b, args.offset_us)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    println!(
        "clock offset B − A: {:.1} µs ({}{})",
        r.offset_us,
        r.offset_source,
        r.offset_spread_us
            .map_or(String::new(), |s| format!(", spread {s:.1} µs"))
    );
    println!(
        "{:>7} {:>7} {:>14} {:>14}",
        "A frame", "B frame", "start Δt [ms]", "end Δt [ms]"
    );
    for m in &r.matches {
        println!(
            "{:>7} {:>7} {:>14.3} {:>14.3}",
            m.a,
            m.b,
            m.start_dt_us as f64 / 1e3,
            m.end_dt_us as f64 / 1e3
        );
    }
    Ok(())
}
