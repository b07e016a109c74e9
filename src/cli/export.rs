//! `tiepoint export`: the calibration in the form another tool reads; several calibrations
//! (or a project's sensors) in one `map` frame at once.

use std::path::PathBuf;

use anyhow::bail;
use clap::Args;
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::export::{AutowareParent, ExportFormat, Sensor, export, export_sensors};
use tiepoint_core::geodesy::Geodetic;
use tiepoint_workflow::exports::{at_map_origin, fit_project, write_export};
use tiepoint_workflow::project::Project;

#[derive(Args, Debug)]
pub struct ExportArgs {
    /// The calibration document (`tiepoint fit -o`); several (`--calib NE.json SW.json`)
    /// export all of them in one map frame, each named after its file.
    #[arg(long, value_name = "CALIB.json", num_args = 1.., required_unless_present = "project", conflicts_with = "project")]
    pub calib: Vec<PathBuf>,
    /// A project: every sensor with enough pairs is fitted (its model) and exported, in the
    /// project's map origin unless --origin is given.
    #[arg(long, value_name = "PROJECT.json")]
    pub project: Option<PathBuf>,
    /// json, pdal, cloudcompare, cloudcompare-enu, ros2, urdf, autoware, geojson, kml, v2x, pairs-csv.
    #[arg(long, value_parser = parse_format)]
    pub format: ExportFormat,
    /// The map frame's origin as LAT,LON,H (degrees, degrees, ellipsoidal metres). Default:
    /// the project's, else the first calibration's origin.
    #[arg(long, value_name = "LAT,LON,H", value_parser = parse_origin_arg, allow_hyphen_values = true)]
    pub origin: Option<Geodetic>,
    /// autoware: the frame the LiDARs hang under — map, or sensor_kit_base_link (what a
    /// standard Autoware sensor kit loads; it sits at the map origin).
    #[arg(long, value_name = "map|sensor_kit_base_link", value_parser = parse_parent)]
    pub parent_frame: Option<AutowareParent>,
    /// Output file (autoware, and the one-file-per-sensor formats with several sensors: a
    /// folder); standard output if omitted.
    #[arg(short = 'o', long = "output")]
    pub output: Option<PathBuf>,
}

fn parse_format(s: &str) -> Result<ExportFormat, String> {
    ExportFormat::parse(s).ok_or_else(|| {
        let names: Vec<&str> = ExportFormat::ALL.iter().map(|f| f.name()).collect();
        format!("unknown format `{s}`; choose one of {}", names.join(", "))
    })
}

fn parse_origin_arg(s: &str) -> Result<Geodetic, String> {
    super::parse_origin(s).map_err(|e| format!("{e:#}"))
}

fn parse_parent(s: &str) -> Result<AutowareParent, String> {
    AutowareParent::parse(s)
        .ok_or_else(|| format!("unknown parent frame `{s}`; choose map or sensor_kit_base_link"))
}

/// Reads a calibration through the core's validating reader.
pub fn read_calibration(path: &std::path::Path) -> anyhow::Result<CalibrationDocument> {
    Ok(CalibrationDocument::load(path)?)
}

/// Calibrations with the names of their sensors.
type Named = Vec<(String, CalibrationDocument)>;

/// The sensors to export, named, with the project's origin when they come from one.
fn sensors(args: &ExportArgs) -> anyhow::Result<(Named, Option<Geodetic>)> {
    if let Some(path) = &args.project {
        let project = Project::open(path)?;
        let mut out = Vec::new();
        for (name, doc) in fit_project(&project) {
            match doc {
                Ok(d) => out.push((name, d)),
                Err(e) => eprintln!("{name}: left out, it has no calibration: {e}"),
            }
        }
        if out.is_empty() {
            bail!(
                "no sensor of {} has a calibration to export",
                path.display()
            );
        }
        return Ok((out, project.origin));
    }
    let docs = args
        .calib
        .iter()
        .map(|p| {
            let name = p
                .file_stem()
                .map_or("sensor".into(), |s| s.to_string_lossy().to_string());
            read_calibration(p).map(|d| (name, d))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    Ok((docs, None))
}

pub fn run(args: &ExportArgs) -> anyhow::Result<()> {
    if args.parent_frame.is_some() && args.format != ExportFormat::Autoware {
        bail!("--parent-frame is for the autoware format");
    }
    let (docs, project_origin) = sensors(args)?;
    // Heights that rest on nothing go into every export that carries one: said loudly.
    for (name, doc) in &docs {
        if !doc.heights_known() && args.format != ExportFormat::Kml {
            let who = if name.is_empty() {
                "the calibration".to_string()
            } else {
                format!("sensor {name}")
            };
            eprintln!(
                "tiepoint: warning: {who} has no height information (fitted without any height, ground or origin): every height this export gives is relative to 0 m and off by the site's height; fit again with the ground's height (--ground-orthometric H or --elevation TILES)"
            );
        }
    }
    let files = match docs.as_slice() {
        // One calibration in its own frame: exactly what it always wrote.
        [(_, doc)]
            if args.origin.is_none() && args.project.is_none() && args.parent_frame.is_none() =>
        {
            export(doc, args.format)
        }
        _ => {
            let docs = at_map_origin(&docs, args.origin.or(project_origin))
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            // One calibration at another origin is still one calibration: the same file
            // (and stdout) as without --origin, for every format.
            if let ([(_, doc)], None, None) = (docs.as_slice(), &args.project, args.parent_frame) {
                export(doc, args.format)
            } else {
                // One calibration file keeps the single-sensor frame names (`velodyne`); a
                // project's sensors are named after them (`velodyne_ne`).
                let named = docs.len() > 1 || args.project.is_some();
                let sensors: Vec<Sensor<'_>> = docs
                    .iter()
                    .map(|(name, doc)| Sensor {
                        name: if named { name } else { "" },
                        doc,
                    })
                    .collect();
                let parent = args.parent_frame.unwrap_or(AutowareParent::Map);
                export_sensors(&sensors, args.format, parent)?
            }
        }
    };
    match (&args.output, files.as_slice()) {
        (None, [one]) if one.name.is_empty() => print!("{}", one.text),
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
