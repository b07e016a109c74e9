//! `tiepoint analyze`: check points, the sensitivity study, zones, models, and the report.

use std::path::PathBuf;

use clap::Args;
use tiepoint_core::calibrate::CalibrateOptions;
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::read_pairs_csv_with_lines;
use tiepoint_core::report::sha256_hex;
use tiepoint_core::report::{Analysis, analyze_with_progress, to_html};

use super::{GENERATOR, write_output};

#[derive(Args, Debug)]
pub struct AnalyzeArgs {
    /// Reference pairs (the columns of `tiepoint fit`).
    #[arg(long)]
    pub pairs: PathBuf,
    #[arg(long, default_value = "rigid", value_parser = |s: &str| Model::parse(s).ok_or_else(|| format!("unknown model `{s}`; choose rigid, similarity, affine or horizontal")))]
    pub model: Model,
    /// Random subsets per pair count in the sensitivity study (the dissertation used 10).
    #[arg(long, default_value_t = 10)]
    pub draws: usize,
    /// Print the analysis as JSON.
    #[arg(long)]
    pub json: bool,
    /// Write the HTML report here.
    #[arg(short = 'o', long = "output", value_name = "report.html")]
    pub output: Option<PathBuf>,
}

pub fn run(args: &AnalyzeArgs) -> anyhow::Result<()> {
    if !(1..=1000).contains(&args.draws) {
        anyhow::bail!("--draws {} is out of range: give 1 to 1000", args.draws);
    }
    let (pairs, lines) = read_pairs_csv_with_lines(&args.pairs)?;
    let bytes = std::fs::read(&args.pairs)?;
    let inputs = vec![(args.pairs.display().to_string(), sha256_hex(&bytes))];
    let mut progress =
        super::progress::TerminalProgress::new(format!("analysing {}", args.pairs.display()));
    let a = analyze_with_progress(
        &pairs,
        &CalibrateOptions::new(args.model),
        args.draws,
        GENERATOR,
        inputs,
        &mut |stage, done, total| progress.step(&stage, done, total),
    )
    .map_err(|e| super::fit::calibrate_error(&args.pairs, &pairs, &lines, e))?;
    drop(progress);
    if let Some(out) = &args.output {
        write_output(out, &to_html(&a))?;
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&a)?);
    } else {
        print!("{}", summary(&a));
        if let Some(out) = &args.output {
            println!("report written to {}", out.display());
        }
    }
    Ok(())
}

fn summary(a: &Analysis) -> String {
    use std::fmt::Write as _;
    let mut o = String::new();
    let d = &a.calibration;
    let loo = d.loo_rmse_m.and_then(|r| r.total);
    let _ = writeln!(
        o,
        "{} model, {} pairs; leave-one-out RMSE {}",
        d.model,
        d.pairs.len(),
        loo.map_or("—".into(), |v| format!("{v:.3} m"))
    );
    for w in &d.warnings {
        let _ = writeln!(o, "warning: {w}");
    }
    if let Some(c) = &a.check {
        let _ = writeln!(
            o,
            "check points ({}): horizontal mean {:.3} m, median {:.3} m, 95 % {:.3} m, max {:.3} m; great circle (eq. 19) mean {:.3} m, geodesic mean {:.3} m",
            c.horizontal_m.count,
            c.horizontal_m.mean,
            c.horizontal_m.median,
            c.horizontal_m.p95,
            c.horizontal_m.max,
            c.great_circle_m.mean,
            c.geodesic_m.mean
        );
    }
    for s in &a.sensitivity {
        let curve: Vec<String> = s
            .curve
            .iter()
            .map(|c| format!("{}:{:.3}", c.fit_pairs, c.mean_offset_m.median))
            .collect();
        let _ = writeln!(
            o,
            "sensitivity {}: minimum {:.3} m at {} pairs; median offset by count [m]: {}",
            s.model,
            s.best_offset_m,
            s.best_count,
            curve.join(" ")
        );
    }
    for sc in &a.scenarios {
        let _ = writeln!(
            o,
            "scenario {:<32} {:>3} pairs → {}",
            sc.name,
            sc.fit_pairs,
            sc.mean_offset_m
                .map_or("too few pairs".into(), |v| format!("{v:.3} m"))
        );
    }
    for s in &a.models.scores {
        let _ = writeln!(
            o,
            "model {:<11} LOO RMSE {}  check RMSE {}{}",
            s.model.as_str(),
            s.loo_rmse_m.map_or("—".into(), |v| format!("{v:.3} m")),
            s.check_rmse_m.map_or("—".into(), |v| format!("{v:.3} m")),
            s.error
                .as_ref()
                .map_or(String::new(), |e| format!("  ({e})"))
        );
    }
    let _ = writeln!(
        o,
        "recommended: {} — {}",
        a.models.recommended, a.models.why
    );
    let _ = writeln!(o, "advice: {}", a.coverage.advice);
    o
}
