//! `tiepoint autopair`: the survey's features found in a capture from a few pairs, written
//! as a pairs CSV (source `auto`, a `confidence` column) with a table of what was found.

use std::fmt::Write as _;
use std::path::PathBuf;

use clap::Args;
use tiepoint_core::calibrate::CalibrateOptions;
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::{read_pairs_csv, write_pairs_csv};
use tiepoint_pick::autopair::{
    DEFAULT_MIN_CONFIDENCE, MAX_ROUNDS, Outcome, SEARCH_FRAMES, autopair, search_points,
};

use super::cloud_args::InputArgs;

#[derive(Args, Debug)]
pub struct AutopairArgs {
    /// The pairs so far (at least three): PAIRS.csv.
    #[arg(long)]
    pub pairs: PathBuf,
    /// The survey: a pairs CSV whose points have no LiDAR half yet (x, y, z empty) or are
    /// not among --pairs.
    #[arg(long)]
    pub survey: PathBuf,
    /// The capture or cloud to search, and how to read it.
    #[command(flatten)]
    pub input: InputArgs,
    /// Frames of a capture to search, e.g. 10..20 (end excluded); default the first 10.
    #[arg(long, value_name = "A..B")]
    pub frames: Option<String>,
    /// Accept found pairs at or above this confidence (0–1).
    #[arg(long, default_value_t = DEFAULT_MIN_CONFIDENCE, value_name = "C")]
    pub min_confidence: f64,
    /// The transform model fitted between rounds (rigid, similarity, affine, horizontal);
    /// --model is the capture's sensor model.
    #[arg(long, default_value = "rigid", value_parser = super::fit::parse_model, value_name = "MODEL")]
    pub fit_model: Model,
    /// Write the pairs given plus those found here (PAIRS_OUT.csv).
    #[arg(short = 'o', long = "output", value_name = "PAIRS_OUT.csv")]
    pub output: PathBuf,
    /// Print what was found as JSON instead of the table.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: &AutopairArgs) -> anyhow::Result<()> {
    if !(0.0..=1.0).contains(&args.min_confidence) {
        anyhow::bail!(
            "--min-confidence {} is not between 0 and 1",
            args.min_confidence
        );
    }
    let pairs = read_pairs_csv(&args.pairs)?;
    let survey = read_pairs_csv(&args.survey)?;
    let (mut source, options) = args.input.open()?;
    let count = source.frame_count();
    let range = match &args.frames {
        Some(r) => super::apply::parse_range("--frames", r, count)?,
        None => 0..count.min(SEARCH_FRAMES),
    };
    let points = search_points(&mut source, range, &options.decode)
        .map_err(|e| anyhow::anyhow!("{}, {e}", args.input.file.display()))?;
    let fit = CalibrateOptions::new(args.fit_model);
    let out = autopair(
        &points,
        &pairs,
        &survey,
        &fit,
        args.min_confidence,
        MAX_ROUNDS,
    )
    .map_err(|e| {
        anyhow::anyhow!(
            "{}: the pairs cannot be fitted to search from: {e}",
            args.pairs.display()
        )
    })?;
    write_pairs_csv(&args.output, &out.pairs)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&json(&out))?);
    } else {
        print!("{}", table(&out, args));
        println!(
            "{} pairs ({} found) written to {}",
            out.pairs.len(),
            out.accepted.len(),
            args.output.display()
        );
    }
    Ok(())
}

fn json(out: &Outcome) -> serde_json::Value {
    let proposal = |p: &tiepoint_pick::autopair::Proposal| {
        serde_json::json!({
            "id": p.pair.id,
            "label": p.pair.label,
            "lidar_m": p.pair.point_in_lidar,
            "confidence": p.confidence,
            "offset_m": p.offset_m,
            "predicted_sigma_m": p.predicted_sigma_m,
            "search_radius_m": p.search_radius_m,
            "rival_offset_m": p.rival_offset_m,
            "loo_gain_m": p.loo_gain_m,
            "snap": p.mode.name(),
            "how": p.how,
        })
    };
    serde_json::json!({
        "rounds": out.rounds,
        "accepted": out.accepted.iter().map(proposal).collect::<Vec<_>>(),
        "below_confidence": out.below.iter().map(proposal).collect::<Vec<_>>(),
        "not_found": out.misses.iter().map(|m| serde_json::json!({"id": m.id, "why": m.why})).collect::<Vec<_>>(),
    })
}

fn table(out: &Outcome, args: &AutopairArgs) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "{} + {} in {}: {} found in {} rounds (confidence ≥ {:.2})\n",
        args.pairs.display(),
        args.survey.display(),
        args.input.file.display(),
        out.accepted.len(),
        out.rounds,
        args.min_confidence
    );
    let _ = writeln!(
        s,
        "{:<6} {:<28} {:>5} {:>10} {:>8}  snapped by",
        "id", "label", "conf", "offset [m]", "σ [m]"
    );
    let row = |s: &mut String, p: &tiepoint_pick::autopair::Proposal, mark: &str| {
        let label: String = p.pair.label.chars().take(28).collect();
        let _ = writeln!(
            s,
            "{:<6} {:<28} {:>5.2} {:>10.3} {:>8.3}  {}{mark}",
            p.pair.id, label, p.confidence, p.offset_m, p.predicted_sigma_m, p.how
        );
    };
    for p in &out.accepted {
        row(&mut s, p, "");
    }
    if !out.below.is_empty() {
        let _ = writeln!(s, "\nbelow the confidence asked for (not written):");
        for p in &out.below {
            row(&mut s, p, "");
        }
    }
    if !out.misses.is_empty() {
        let _ = writeln!(s, "\nnot found:");
        for m in &out.misses {
            let _ = writeln!(s, "{:<6} {}", m.id, m.why);
        }
    }
    s.push('\n');
    s
}
