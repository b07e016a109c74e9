//! `tiepoint export`: the calibration in the form another tool reads.

use std::path::PathBuf;

use clap::Args;
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::export::{ExportFormat, export};
use tiepoint_workflow::exports::write_export;

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The calibration document (`tiepoint fit -o`).
    #[arg(long)]
    pub calib: PathBuf,
    /// json, pdal, cloudcompare, cloudcompare-enu, ros2, urdf, autoware, geojson, kml, v2x, pairs-csv.
    #[arg(long, value_parser = parse_format)]
    pub format: ExportFormat,
    /// Output file (autoware: a folder for its two YAML files); standard output if omitted.
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
}

fn parse_format(s: &str) -> Result<ExportFormat, String> {
    ExportFormat::parse(s).ok_or_else(|| {
        let names: Vec<&str> = ExportFormat::ALL.iter().map(|f| f.name()).collect();
        format!("unknown format `{s}`; choose one of {}", names.join(", "))
    })
}

/// Reads a calibration through the core's validating reader.
pub fn read_calibration(path: &std::path::Path) -> anyhow::Result<CalibrationDocument> {
    Ok(CalibrationDocument::load(path)?)
}

pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    let doc = read_calibration(&args.calib)?;
    let files = export(&doc, args.format);
    match (&args.output, files.as_slice()) {
        (None, [one]) => print!("{}", one.text),
        (None, many) => {
            for f in many {
                println!("# ---- {} ----\n{}", f.name, f.text);
            }
        }
        // One file, or a folder of files: written as the app's export dialog writes them.
        (Some(out), files) => {
            write_export(args.format, files, out)?;
        }
    }
    if let Some(out) = &args.output {
        eprintln!("{} export written to {}", args.format.name(), out.display());
    }
    Ok(())
}
