//! What an edit costs the UI thread, through the code path the window uses.
//!
//! `cargo bench --bench ui_edits` builds a session with 13, 100 and 300 pairs (and a second
//! sensor with 13), then makes 200 edits each — drag a marker (one merged step per frame),
//! toggle a pair, type a label character — each as the window does: `Session::edit` /
//! `edit_merging`, then `Session::poll` in the same frame. It prints, per size:
//! - the time the UI thread spends per edit (median and worst): the edit and its frame's
//!   poll, and every later frame's poll until the analysis arrived (taking a fit in — its
//!   results by pair and its calibration document — is UI-thread work too), and
//! - the time until the refreshed fit (fit + leave-one-out of the active sensor) arrives,
//!   and until the quality analysis arrives (median and worst), edits spaced a frame apart;
//! - as the baseline in the same run, the synchronous path the window took before the
//!   session (history edit, the fits of every sensor, the analysis and the autosave, all on
//!   the UI thread): the same edits, its median and worst per edit.
//!
//! The last lines are `UI_EDIT_WORST_MS <pairs> <ms>` for each size (the worst UI-thread
//! frame of an edit: its own or the one taking its fit in). Timings are reported,
//! never asserted.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::fit::Model;
use tiepoint_workflow::project::{self, History, Project, Sensor};
use tiepoint_workflow::session::Session;

#[path = "common/synthetic.rs"]
mod synthetic;

const EDITS: usize = 200;
/// One frame at 60 Hz: edits come no faster from a person.
const FRAME: Duration = Duration::from_micros(16_667);

fn project(n: usize) -> Project {
    let mut p = Project::new("bench");
    for (name, count) in [("NE", n), ("SW", 13)] {
        p.sensors.push(Sensor {
            name: name.into(),
            capture: None,
            pairs: synthetic::pairs(count),
            model: Model::Rigid,
            clock_offset_us: 0.0,
            refined: None,
            sensor_height_m: None,
            ground_orthometric_m: None,
            horizontal_scale: false,
            level: None,
        });
    }
    p
}

/// A change of the project, as the window's edits make them.
type Change = Box<dyn FnOnce(&mut Project)>;

/// The `k`-th edit of the cycle drag, drag, drag, toggle, type: (step name, merging, change).
fn edit_of(k: usize, n: usize) -> (&'static str, bool, Change) {
    let i = (k * 7) % n;
    match k % 5 {
        0..=2 => (
            "move P0 on the map",
            true,
            Box::new(move |p: &mut Project| {
                p.sensors[0].pairs[0].lat_deg += 1e-7 * (k as f64 + 1.0);
            }),
        ),
        3 => (
            "toggle pair",
            false,
            Box::new(move |p: &mut Project| {
                let q = &mut p.sensors[0].pairs[i];
                q.enabled = !q.enabled;
            }),
        ),
        _ => (
            "edit label",
            true,
            Box::new(move |p: &mut Project| p.sensors[0].pairs[i].label.push('x')),
        ),
    }
}

struct Stats {
    median_ms: f64,
    worst_ms: f64,
}

fn stats(mut v: Vec<Duration>) -> Stats {
    v.sort();
    let ms = |d: Duration| d.as_secs_f64() * 1e3;
    Stats {
        median_ms: v.get(v.len() / 2).map_or(f64::NAN, |d| ms(*d)),
        worst_ms: v.last().map_or(f64::NAN, |d| ms(*d)),
    }
}

/// The session path, per edit: the UI thread's time in the edit's frame, its longest later
/// frame (taking the fit in), and when the fit and the analysis arrived.
fn session_run(n: usize, autosave_dir: &std::path::Path) -> [Stats; 4] {
    let path = autosave_dir.join(format!("bench-{n}.json"));
    let mut s = Session::new(project(n), Some(path), Arc::new(|| {}));
    s.wait_for_fit(true, Duration::from_secs(600));
    let (mut ui, mut taking, mut fit, mut analysis) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for k in 0..EDITS {
        let (what, merging, f) = edit_of(k, n);
        let t0 = Instant::now();
        if merging {
            s.edit_merging(what, f);
        } else {
            s.edit(what, f);
        }
        s.poll();
        ui.push(t0.elapsed());
        // The frames that follow: the fit arrives, then the analysis.
        let mut fit_at = None;
        let mut longest = Duration::ZERO;
        loop {
            let frame = Instant::now();
            s.poll();
            longest = longest.max(frame.elapsed());
            if fit_at.is_none() && !s.fit_pending() {
                fit_at = Some(t0.elapsed());
            }
            if !s.analysis_pending() {
                break;
            }
            std::thread::sleep(
                FRAME
                    .saturating_sub(frame.elapsed())
                    .min(Duration::from_millis(2)),
            );
        }
        fit.push(fit_at.unwrap_or_else(|| t0.elapsed()));
        analysis.push(t0.elapsed());
        taking.push(longest);
    }
    [stats(ui), stats(taking), stats(fit), stats(analysis)]
}

/// The path before the session: everything on the UI thread, per edit.
fn synchronous_run(n: usize, autosave_dir: &std::path::Path) -> Stats {
    let path = autosave_dir.join(format!("before-{n}.json"));
    let mut p = project(n);
    let mut history: History<Project> = History::new(200);
    let mut times = Vec::new();
    for k in 0..EDITS {
        let (what, merging, f) = edit_of(k, n);
        let t0 = Instant::now();
        if merging && history.can_undo() == Some(what) {
            history.amend(&mut p, f);
        } else {
            history.edit(&mut p, what, f);
        }
        let options = CalibrateOptions::new(p.sensors[0].model);
        let _active = calibrate(&p.sensors[0].pairs, &options);
        let _all: Vec<_> = p
            .sensors
            .iter()
            .map(|s| calibrate(&s.pairs, &CalibrateOptions::new(s.model)).ok())
            .collect();
        let _quality = tiepoint_core::report::analyze(
            &p.sensors[0].pairs,
            &options,
            tiepoint_workflow::fitting::WINDOW_DRAWS,
            tiepoint_workflow::GENERATOR,
            Vec::new(),
        );
        let _ = project::autosave(&p, Some(&path));
        times.push(t0.elapsed());
    }
    stats(times)
}

fn main() {
    let dir = std::env::temp_dir().join(format!("tiepoint-bench-ui-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let sizes: Vec<usize> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let sizes = if sizes.is_empty() {
        vec![13, 100, 300]
    } else {
        sizes
    };
    let mut worst = Vec::new();
    for &n in &sizes {
        let [ui, taking, fit, analysis] = session_run(n, &dir);
        let before = synchronous_run(n, &dir);
        println!(
            "{n:>4} pairs, {EDITS} edits: UI thread per edit median {:.3} ms, worst {:.3} ms \
             | taking the fit in median {:.3} ms, worst {:.3} ms \
             | fit + leave-one-out arrives median {:.1} ms, worst {:.1} ms \
             | analysis arrives median {:.1} ms, worst {:.1} ms \
             | before (all on the UI thread) median {:.1} ms, worst {:.1} ms",
            ui.median_ms,
            ui.worst_ms,
            taking.median_ms,
            taking.worst_ms,
            fit.median_ms,
            fit.worst_ms,
            analysis.median_ms,
            analysis.worst_ms,
            before.median_ms,
            before.worst_ms,
        );
        worst.push((n, ui.worst_ms.max(taking.worst_ms)));
    }
    let _ = std::fs::remove_dir_all(PathBuf::from(&dir));
    for (n, ms) in worst {
        println!("UI_EDIT_WORST_MS {n} {ms:.3}");
    }
}
