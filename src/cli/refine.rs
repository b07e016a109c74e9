//! `tiepoint refine`: one sensor's calibration refined against another's by ICP.

use std::path::PathBuf;

use clap::Args;

use super::export::read_calibration;
use super::write_output;
use tiepoint_workflow::refine::{read_key_points, refine, refine_key_points};

#[derive(Args, Debug)]
pub struct RefineArgs {
    /// The reference calibration (kept as it is).
    #[arg(long)]
    pub target: PathBuf,
    /// ICP: the target's capture.
    #[arg(long, required_unless_present = "target_keypoints")]
    pub target_capture: Option<PathBuf>,
    /// The calibration to refine.
    #[arg(long)]
    pub source: PathBuf,
    #[arg(long, required_unless_present = "source_keypoints")]
    pub source_capture: Option<PathBuf>,
    /// Key points instead (the dissertation's simplified ICP): x,y,z CSV in the target's frame…
    #[arg(long, requires = "source_keypoints")]
    pub target_keypoints: Option<PathBuf>,
    /// …and in the source's frame.
    #[arg(long, requires = "target_keypoints")]
    pub source_keypoints: Option<PathBuf>,
    /// Full rotations accumulated from each capture.
    #[arg(long, default_value_t = 10)]
    pub frames: usize,
    /// The refined calibration (the source's is left untouched).
    #[arg(short = 'o', long = "output")]
    pub output: PathBuf,
}

pub fn run(args: &RefineArgs) -> anyhow::Result<()> {
    if args.output == args.source {
        anyhow::bail!("-o would overwrite the source calibration; write the refined one beside it");
    }
    let target = read_calibration(&args.target)?;
    let source = read_calibration(&args.source)?;
    if let (Some(tk), Some(sk)) = (&args.target_keypoints, &args.source_keypoints) {
        let (doc, matched, before, after) = refine_key_points(
            &target,
            &read_key_points(tk)?,
            &source,
            &read_key_points(sk)?,
        )?;
        write_output(&args.output, &doc.to_json())?;
        println!("{matched} key points matched: RMS {before:.3} m → {after:.3} m");
        println!("refined calibration written to {}", args.output.display());
        return Ok(());
    }
    let (Some(tc), Some(sc)) = (&args.target_capture, &args.source_capture) else {
        anyhow::bail!("ICP needs --target-capture and --source-capture (or give key points)");
    };
    let r = refine(&target, tc, &source, sc, args.frames.clamp(1, 200))?;
    write_output(&args.output, &r.document.to_json())?;
    let t = r.report.translation_m;
    println!(
        "static points: {} target, {} source; ICP {} in {} iterations: RMS {:.3} m → {:.3} m, {:.0} % inliers",
        r.target_points,
        r.source_points,
        if r.report.converged {
            "converged"
        } else {
            "stopped"
        },
        r.report.iterations,
        r.report.rms_before_m,
        r.report.rms_after_m,
        100.0 * r.report.inlier_fraction
    );
    println!(
        "correction: {:.3} m E, {:.3} m N, {:.3} m U, {:.3}° rotation",
        t[0], t[1], t[2], r.report.rotation_deg
    );
    println!("refined calibration written to {}", args.output.display());
    Ok(())
}
