//! `tiepoint apply`: data mapping, every LiDAR point (or track point) to WGS 84 longitude,
//! latitude and ellipsoidal height — or to the local ENU frame or UTM.

use std::io::{Write, stderr};
use std::path::PathBuf;

use anyhow::bail;
use clap::{Args, ValueEnum};
use tiepoint_cloud::live::interrupt;
use tiepoint_core::mapping::{Mapper, OutputCrs};

use super::cloud_args::InputArgs;
use super::export::read_calibration;
use tiepoint_workflow::map_files::{map_frames_to_file, map_table, output_extension};

/// The output coordinates (see `tiepoint_core::mapping::OutputCrs`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum CrsArg {
    /// Longitude, latitude (degrees) and ellipsoidal height (m): EPSG:4979.
    Wgs84,
    /// East, North, Up metres in the calibration's local frame (its origin).
    Enu,
    /// UTM easting/northing (zone of the calibration origin) and ellipsoidal height.
    Utm,
}

impl From<CrsArg> for OutputCrs {
    fn from(c: CrsArg) -> Self {
        match c {
            CrsArg::Wgs84 => OutputCrs::Wgs84,
            CrsArg::Enu => OutputCrs::Enu,
            CrsArg::Utm => OutputCrs::Utm,
        }
    }
}

#[derive(Args, Debug)]
pub struct ApplyArgs {
    /// The calibration document (`tiepoint fit -o`).
    #[arg(long)]
    pub calib: PathBuf,
    /// A capture, a cloud, or a CSV table with x, y, z columns (object tracks), and how to
    /// read a capture.
    #[command(flatten)]
    pub input: InputArgs,
    /// Frames of a capture, e.g. 10..20 (end excluded), 5.. or ..3; default all.
    #[arg(long)]
    pub frames: Option<String>,
    /// Output: .csv, .las, .laz or .parquet (GeoParquet 1.1, a row group per frame).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
    #[arg(long, value_enum, default_value = "wgs84")]
    pub crs: CrsArg,
}

/// A frame range typed as `A..B` (B excluded), `A..` or `..B` for the option `flag`.
pub(super) fn parse_range(
    flag: &str,
    s: &str,
    frames: usize,
) -> anyhow::Result<std::ops::Range<usize>> {
    let bad = || anyhow::anyhow!("{flag} `{s}`: write A..B (B excluded), A.. or ..B");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let a: usize = if a.is_empty() {
        0
    } else {
        a.trim().parse().map_err(|_| bad())?
    };
    let b: usize = if b.is_empty() {
        frames
    } else {
        b.trim().parse().map_err(|_| bad())?
    };
    if a >= b || b > frames {
        bail!("{flag} {a}..{b}: the input has frames 0..{frames}");
    }
    Ok(a..b)
}

pub fn run(args: &ApplyArgs) -> anyhow::Result<()> {
    let doc = read_calibration(&args.calib)?;
    let mapper = Mapper::new(&doc, args.crs.into());
    let ext = output_extension(&args.output)?;
    let input = &args.input.file;
    let in_ext = input
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if in_ext == "csv" || in_ext == "txt" {
        if ext != "csv" {
            bail!("a CSV table maps to a CSV table: give -o OUT.csv");
        }
        if args.input.choices().any() {
            let _ = writeln!(
                stderr(),
                "warning: {}: it is a table, not a capture: the capture options were not used",
                input.display()
            );
        }
        // A signal or a closed pipe stops the mapping, which removes its partial file.
        interrupt::stop_on_interrupt_or_closed_pipe();
        let t = map_table(input, &args.output, &mapper)?;
        if let Some(w) = t.skipped_sentence(input) {
            let _ = writeln!(stderr(), "warning: {w}");
        }
        let _ = writeln!(
            stderr(),
            "{} rows mapped to {}",
            t.rows,
            args.output.display()
        );
        return Ok(());
    }
    let (mut source, options) = args.input.open()?;
    let range = match &args.frames {
        Some(r) => parse_range("--frames", r, source.frame_count())?,
        None => 0..source.frame_count(),
    };
    let many = range.len() > 1;
    let started = std::time::Instant::now();
    let (first, last) = (range.start, range.end);
    // From here on a signal or a closed pipe stops the mapping, which removes its partial
    // file; stderr is written without panicking when it is gone.
    interrupt::stop_on_interrupt_or_closed_pipe();
    let total = map_frames_to_file(
        &mut source,
        range.clone(),
        &options.decode,
        &mapper,
        &doc,
        &args.output,
        &mut |k, total| {
            if many {
                let _ = write!(
                    stderr(),
                    "\rmapping frame {k} of {first}..{last}: {total} points, {:.1} s",
                    started.elapsed().as_secs_f64()
                );
            }
            std::ops::ControlFlow::Continue(())
        },
    );
    if many {
        // Ends the progress line, before the summary or the error.
        let _ = writeln!(stderr());
    }
    let total = total?;
    for w in source.read_warnings() {
        let _ = writeln!(stderr(), "warning: {}: {w}", source.path().display());
    }
    let what = if source.is_capture() {
        format!("{} frames, ", range.len())
    } else {
        String::new()
    };
    let _ = writeln!(
        stderr(),
        "{what}{total} points mapped to {}",
        args.output.display()
    );
    Ok(())
}
