//! `tiepoint fit`: pairs CSV in, calibration out, with a table a person can read.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use tiepoint_core::calibrate::CalibrateError;
use tiepoint_core::calibrate::{Calibration, GroundHeight, Residual, Rmse, VerticalSource};
use tiepoint_core::calibration::LidarFrame;
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::GeoidModel;
use tiepoint_core::pairs::{Pair, read_pairs_csv_with_lines};
use tiepoint_workflow::table_fit::{
    TableFit, TableFitError, TableFitted, calibrate_error_sentence, fit_table,
};

use super::{parse_origin, write_output};

#[derive(Args, Debug)]
#[command(allow_negative_numbers = true)]
pub struct FitArgs {
    /// Reference pairs: CSV with header id,label,x,y,z,lat,lon,h,source,enabled
    /// (plus sigma_h, sigma_v, role).
    #[arg(long)]
    pub pairs: PathBuf,
    /// Transform model.
    #[arg(long, default_value = "rigid", value_parser = parse_model)]
    pub model: Model,
    /// Origin of the local ENU frame as LAT,LON,H (default: the pairs' centroid).
    #[arg(long, value_parser = parse_origin_arg)]
    pub origin: Option<tiepoint_core::geodesy::Geodetic>,
    /// Horizontal model: the LiDAR origin's height above the ground (the origin's height), m,
    /// used when no fit pair has a height.
    #[arg(long, value_name = "M")]
    pub sensor_height: Option<f64>,
    /// The ground's height above sea level (the EGM96 geoid: a map, a benchmark, an
    /// elevation model), m, when no fit pair has a height (map clicks): the frame's height
    /// and, with --sensor-height, the sensor's. Pairs with heights take precedence.
    #[arg(long, value_name = "H", conflicts_with_all = ["origin", "ground_ellipsoidal"])]
    pub ground_orthometric: Option<f64>,
    /// The ground's height above the WGS 84 ellipsoid (a GNSS receiver's), m, when no fit
    /// pair has a height; as --ground-orthometric.
    #[arg(long, value_name = "H", conflicts_with = "origin")]
    pub ground_ellipsoidal: Option<f64>,
    /// Horizontal model: read the ground under the sensor from an elevation layer (a folder
    /// of z/x/y PNG tiles, an .mbtiles file or a URL template) instead of typing it: the
    /// pairs place the sensor in plan, the layer gives the ground there, --sensor-height the
    /// rest.
    #[arg(long, value_name = "TILES", conflicts_with_all = ["origin", "ground_orthometric", "ground_ellipsoidal"], requires = "sensor_height")]
    pub elevation: Option<String>,
    /// How the elevation tiles hold heights: terrarium or terrain-rgb.
    #[arg(long, default_value = "terrarium", value_parser = tiepoint_tiles::ElevationEncoding::parse)]
    pub elevation_encoding: tiepoint_tiles::ElevationEncoding,
    /// The geoid of --ground-orthometric: egm96 (bundled).
    #[arg(long, default_value = "egm96", value_parser = GeoidModel::parse)]
    pub geoid: GeoidModel,
    /// Horizontal model: also fit a scale.
    #[arg(long)]
    pub scale: bool,
    /// Horizontal model: level the sensor from the ground in this capture or cloud (roll
    /// and pitch from a robust ground plane; yaw and position still from the pairs) instead
    /// of taking it as level. The document records the level.
    #[arg(long, value_name = "CAPTURE_OR_CLOUD")]
    pub level_from: Option<PathBuf>,
    /// Frames of --level-from to take the ground from, e.g. 0..50 (ten are read, spread
    /// over them); default all.
    #[arg(long, value_name = "A..B", requires = "level_from")]
    pub level_frames: Option<String>,
    /// Write the calibration document (JSON) here.
    #[arg(short = 'o', long = "output", value_name = "CALIB.json")]
    pub output: Option<PathBuf>,
    /// Print the calibration document instead of the table.
    #[arg(long)]
    pub json: bool,
    /// The convention of the pairs' LiDAR coordinates: velodyne (+y forward, VeloView) or ros
    /// (+x forward); recorded in the document for the ROS and Autoware exports.
    #[arg(long, value_enum, default_value = "velodyne")]
    pub lidar_frame: LidarFrameArg,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum LidarFrameArg {
    Velodyne,
    Ros,
    /// A point-cloud file's own axes (ROS exports take them as REP 103).
    Cloud,
}

pub(super) fn parse_model(s: &str) -> Result<Model, String> {
    Model::parse(s).ok_or_else(|| {
        format!("unknown model `{s}`; choose rigid, similarity, affine or horizontal")
    })
}

fn parse_origin_arg(s: &str) -> Result<tiepoint_core::geodesy::Geodetic, String> {
    parse_origin(s).map_err(|e| format!("{e:#}"))
}

pub fn run(args: &FitArgs) -> anyhow::Result<()> {
    let (pairs, lines) = read_pairs_csv_with_lines(&args.pairs)?;
    let ground = match (args.ground_orthometric, args.ground_ellipsoidal) {
        (Some(h_m), _) => Some(GroundHeight::Orthometric {
            h_m,
            geoid: args.geoid,
        }),
        (None, Some(h)) => Some(GroundHeight::Ellipsoidal(h)),
        (None, None) => None,
    };
    let frame = match args.lidar_frame {
        LidarFrameArg::Velodyne => LidarFrame::Velodyne,
        LidarFrameArg::Ros => LidarFrame::Ros,
        LidarFrameArg::Cloud => LidarFrame::Cloud,
    };
    let table = TableFit {
        model: args.model,
        origin: args.origin,
        sensor_height_m: args.sensor_height,
        ground,
        horizontal_scale: args.scale,
        lidar_frame: frame,
        level: match &args.level_from {
            Some(path) => Some(level_from_file(path, args.level_frames.as_deref())?),
            None => None,
        },
    };
    let mut options = table.options(|name| format!("--{name}"))?;
    if args.model != Model::Horizontal && (args.sensor_height.is_some() || args.scale) {
        eprintln!(
            "tiepoint: note: --sensor-height and --scale apply to the horizontal model only; the {} model takes its vertical and scale from the pairs",
            args.model
        );
    }
    if let Some(text) = &args.elevation {
        let sampler = super::open_elevation(text, args.elevation_encoding)?;
        let found =
            tiepoint_workflow::elevation::ground_under_sensor(&pairs, &options, &sampler, text)
                .map_err(anyhow::Error::msg)?;
        eprintln!(
            "tiepoint: the ground under the sensor ({:.6}°, {:.6}°) is {:.2} m above sea level in {text} (zoom {})",
            found.lat_deg,
            found.lon_deg,
            found.orthometric_m,
            sampler.zoom()
        );
        options.ground = Some(found.ground());
    }
    let mut progress =
        super::progress::TerminalProgress::new(format!("fitting {}", args.pairs.display()));
    let fitted = fit_table(
        &args.pairs.display().to_string(),
        &pairs,
        &lines,
        &options,
        frame,
        &mut |done, total| progress.step(&"fits leaving one pair out", done, total),
    )
    .map_err(with_signal)?;
    drop(progress);
    let TableFitted {
        calibration,
        document,
    } = fitted;
    if options.ground.is_some() && calibration.vertical.source == VerticalSource::Pairs {
        eprintln!(
            "tiepoint: note: the fit pairs have heights, so the ground's height given is not used (it applies when no fit pair has one)"
        );
    }
    if let Some(path) = &args.output {
        write_output(path, &document.to_json())?;
    }
    if args.json {
        print!("{}", document.to_json());
        if let Some(level) = &calibration.level {
            eprintln!(
                "tiepoint: levelled from {}: {}",
                level.from,
                level.sentence()
            );
        }
        // The JSON carries the sentence in `warnings`; heights resting on nothing are also
        // said where a person running a pipeline sees them.
        if calibration.vertical.source == VerticalSource::Unknown {
            eprintln!("tiepoint: warning: {}", heights_from(&calibration));
        }
    } else {
        print!("{}", report(&calibration, &pairs, args));
        if let Some(path) = &args.output {
            println!("calibration written to {}", path.display());
        }
    }
    Ok(())
}

/// The sensor's level from the ground in `path` (a capture's frames `frames`, or a cloud),
/// said on stderr.
pub(super) fn level_from_file(
    path: &std::path::Path,
    frames: Option<&str>,
) -> anyhow::Result<tiepoint_core::level::Level> {
    let options = tiepoint_cloud::OpenOptions::default();
    let mut source = super::cloud_args::open_with_progress(path, &options)?;
    let range = match frames {
        Some(r) => super::apply::parse_range("--level-frames", r, source.frame_count())?,
        None => 0..source.frame_count(),
    };
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    let level = tiepoint_workflow::levelling::level_from_source(
        &mut source,
        range,
        &options.decode,
        &name,
    )?;
    Ok(level)
}

/// A calibration's failure as the command says it: a pair the fit singles out is named
/// first with its line in `file` ("pair `NE03` (line 8) looks wrong: …"), and a fit cancelled
/// by Ctrl+C (or SIGTERM, SIGHUP) carries the signal, so the command exits 128 + its number
/// as `apply` does.
pub(super) fn calibrate_error(
    file: &std::path::Path,
    pairs: &[Pair],
    lines: &[u64],
    e: CalibrateError,
) -> anyhow::Error {
    with_signal(TableFitError {
        sentence: calibrate_error_sentence(&file.display().to_string(), pairs, lines, &e),
        cancelled: matches!(e, CalibrateError::Cancelled),
    })
}

/// A failed fit as an error; one cancelled by a signal carries it (the exit status).
fn with_signal(e: TableFitError) -> anyhow::Error {
    if e.cancelled
        && let Err(signal) = tiepoint_cloud::live::interrupt::check()
    {
        return anyhow::Error::new(signal).context(e.sentence);
    }
    anyhow::Error::msg(e.sentence)
}

fn m(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{v:.3}"))
}

fn rmse_line(r: &Rmse) -> String {
    format!(
        "horizontal {} m, vertical {} m, total {} m",
        m(Some(r.horizontal)),
        m(r.vertical),
        m(r.total)
    )
}

/// The human-readable report: per-pair residuals, RMSE, leave-one-out, pose, warnings.
pub fn report(cal: &Calibration, pairs: &[Pair], args: &FitArgs) -> String {
    let mut out = String::new();
    let n_fit = pairs.iter().filter(|p| p.is_fit()).count();
    let n_check = pairs.iter().filter(|p| p.is_check()).count();
    let n_off = pairs.iter().filter(|p| !p.enabled).count();
    let o = cal.frame.origin();
    let _ = writeln!(
        out,
        "{} — {} model, {} fit / {} check / {} disabled pairs, {}",
        args.pairs.display(),
        cal.model,
        n_fit,
        n_check,
        n_off,
        if cal.weighted {
            "weighted by σ"
        } else {
            "unweighted"
        }
    );
    let _ = writeln!(
        out,
        "ENU frame origin: lat {:.8}°, lon {:.8}°, h {:.3} m",
        o.lat_deg, o.lon_deg, o.h_m
    );
    match &cal.level {
        Some(level) => {
            let _ = writeln!(out, "levelled from {}: {}", level.from, level.sentence());
        }
        None if cal.model == Model::Horizontal => {
            let _ = writeln!(
                out,
                "the sensor is taken as level (--level-from CAPTURE levels it from its ground)"
            );
        }
        None => {}
    }
    out.push('\n');

    let id_w = pairs
        .iter()
        .map(|p| p.id.chars().count())
        .max()
        .unwrap_or(2)
        .max(2);
    let label_w = pairs
        .iter()
        .map(|p| p.label.chars().count())
        .max()
        .unwrap_or(5)
        .clamp(5, 24);
    let _ = writeln!(
        out,
        "{:<id_w$}  {:<label_w$}  {:<5}  {:>8}  {:>8}  {:>8}  {:>8}  {:>8}  {:>9}",
        "id", "label", "role", "dE [m]", "dN [m]", "dU [m]", "horiz [m]", "3-D [m]", "LOO [m]"
    );
    for r in &cal.pairs {
        let p = &pairs[r.index];
        let role = if !p.enabled { "off" } else { p.role.as_str() };
        let label: String = p.label.chars().take(label_w).collect();
        let Residual { e, n, u } = r.residual;
        let loo = r.loo_residual.map(|l| l.offset_m());
        let _ = writeln!(
            out,
            "{:<id_w$}  {:<label_w$}  {:<5}  {:>8.3}  {:>8.3}  {:>8}  {:>9.3}  {:>8}  {:>9}{}",
            p.id,
            label,
            role,
            e,
            n,
            m(u),
            r.residual.horizontal_m(),
            m(r.residual.total_m()),
            m(loo),
            if r.outlier { "  ← outlier" } else { "" }
        );
    }
    let _ = writeln!(out, "\nRMSE (fit pairs):        {}", rmse_line(&cal.rmse));
    match &cal.loo_rmse {
        Some(l) => {
            let _ = writeln!(out, "leave-one-out RMSE:      {}", rmse_line(l));
        }
        None => {
            let _ = writeln!(out, "leave-one-out RMSE:      — (too few pairs)");
        }
    }
    if let Some(c) = &cal.check {
        let _ = writeln!(
            out,
            "check points ({}):       {}; mean {:.3} m, max {:.3} m",
            c.count,
            rmse_line(&c.rmse_m),
            c.mean_offset_m,
            c.max_offset_m
        );
    }
    let s = &cal.sensor;
    let _ = writeln!(
        out,
        "\nsensor (LiDAR origin):   lat {:.8}°, lon {:.8}°, h {:.3} m (ellipsoidal)",
        s.lat_deg, s.lon_deg, s.h_m
    );
    let _ = writeln!(out, "heights from:            {}", heights_from(cal));
    let _ = writeln!(
        out,
        "attitude (local ENU):    roll {:.3}°, pitch {:.3}°, yaw {:.3}°; heading {:.3}° (compass bearing of +y)",
        s.roll_deg, s.pitch_deg, s.yaw_deg, s.heading_deg
    );
    let _ = writeln!(
        out,
        "scale {:.6}, condition number {:.1}",
        cal.transform.scale, cal.transform.condition_number
    );
    let _ = writeln!(out, "\nenu_from_lidar (column vectors, metres):");
    for r in 0..4 {
        let row = cal.transform.enu_from_lidar.row(r);
        let _ = writeln!(
            out,
            "  [{:>13.6} {:>13.6} {:>13.6} {:>13.4}]",
            row[0], row[1], row[2], row[3]
        );
    }
    for w in &cal.warnings {
        // The core's sentence, and how to act on it with this command's flags.
        let hint = match w {
            tiepoint_core::calibrate::FitWarning::NoHeightsNoOrigin => {
                " (--ground-orthometric H, --ground-ellipsoidal H or --origin LAT,LON,H)"
            }
            _ => "",
        };
        let _ = writeln!(out, "warning: {w}{hint}");
    }
    out
}

/// Where the calibration's heights come from, with the flags that give them when nothing did.
fn heights_from(cal: &Calibration) -> String {
    let said = cal.heights_sentence();
    if cal.vertical.source == VerticalSource::Unknown {
        format!("{said} (--ground-orthometric H or --ground-ellipsoidal H)")
    } else {
        said
    }
}
