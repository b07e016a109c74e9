//! `tiepoint sync`: match the frames of two captures in time.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;
use tiepoint_cloud::sync::synchronise;

use super::cloud_args::open_with_progress;

#[derive(Args, Debug)]
pub struct SyncArgs {
    /// The reference capture (sensor A).
    pub a: PathBuf,
    /// The capture to match to it (sensor B).
    pub b: PathBuf,
    /// B's clock minus A's, µs, when known (else estimated from the recording host's clock).
    #[arg(long, value_parser = parse_offset_us)]
    pub offset_us: Option<f64>,
    /// Calibrations of A and B: estimate the offset from the moving objects both sensors see
    /// (for captures recorded on different computers, where host clocks say nothing).
    #[arg(long, num_args = 2, value_names = ["A.json", "B.json"], conflicts_with = "offset_us")]
    pub calibrations: Option<Vec<PathBuf>>,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

/// A clock offset in µs: finite and within a day (sensor clocks that far apart are not one
/// site's, or the unit is wrong).
fn parse_offset_us(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number of microseconds"))?;
    if !v.is_finite() || v.abs() > 86_400e6 {
        return Err(format!(
            "{s} µs is not a clock offset: it must be a finite number within a day (±86400000000 µs)"
        ));
    }
    Ok(v)
}

/// B's clock minus A's from their traffic, both sensors put in A's ENU frame by their
/// calibration documents (read through the core's validating reader).
fn motion_offset(
    a: &std::path::Path,
    b: &std::path::Path,
    cal_a: &std::path::Path,
    cal_b: &std::path::Path,
) -> anyhow::Result<(f64, usize)> {
    use tiepoint_core::calibration::CalibrationDocument;
    let (da, db) = (
        CalibrationDocument::load(cal_a)?,
        CalibrationDocument::load(cal_b)?,
    );
    tiepoint_workflow::clock_offset::motion_offset_from_documents(a, b, &da, &db)
}

pub fn run(args: &SyncArgs) -> anyhow::Result<()> {
    let options = tiepoint_cloud::OpenOptions::default();
    let open = |p: &PathBuf| -> anyhow::Result<_> {
        match open_with_progress(p, &options)?.frame_clocks() {
            Some(clocks) => Ok(clocks),
            None => bail!(
                "{}: a point-cloud file, not a capture; time synchronisation needs a capture's frame times (a pcap or a ROS 2 bag)",
                p.display()
            ),
        }
    };
    let (a, b) = (open(&args.a)?, open(&args.b)?);
    let motion = match &args.calibrations {
        Some(c) => Some(motion_offset(&args.a, &args.b, &c[0], &c[1])?),
        None => None,
    };
    let mut r = synchronise(&a, &b, args.offset_us.or(motion.map(|m| m.0)))?;
    if let Some((_, objects)) = motion {
        r.offset_source = "moving objects";
        eprintln!("offset from {objects} moving objects both sensors saw");
    }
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
