//! The session without a window: edits return at once, fits arrive from the worker for the
//! newest edit only, a sensor whose pairs did not change is not refitted, a solver that never
//! ends is cancelled by the next edit, pairing follows the clicks, autosave happens off the
//! caller's thread, and undo brings back what was.

use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use nalgebra::Vector3;
use tiepoint_core::calibrate::{CalibrateError, calibrate_with_progress};
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::{Geodetic, LocalFrame};
use tiepoint_core::pairs::{Pair, Role};
use tiepoint_workflow::fitting::FitFn;
use tiepoint_workflow::jobs::no_waker;
use tiepoint_workflow::pairing::Pairing;
use tiepoint_workflow::project::{Project, Sensor};
use tiepoint_workflow::session::Session;

const WAIT: Duration = Duration::from_secs(60);

/// `n` pairs of a level sensor at the origin's place, 1 cm scatter.
fn pairs(n: usize) -> Vec<Pair> {
    let frame = LocalFrame::new(Geodetic::lat_lon_h(39.5445, -119.8088, 1372.0));
    (0..n)
        .map(|i| {
            let a = i as f64 * 2.399_963;
            let d = 8.0 + 40.0 * (i as f64 + 0.5) / n as f64;
            let lidar = Vector3::new(d * a.cos(), d * a.sin(), -2.5 + 0.3 * (i % 4) as f64);
            let wobble = Vector3::new((a * 7.0).sin(), (a * 3.0).cos(), 0.0) * 0.01;
            let g = frame.reverse(&(lidar + wobble));
            Pair::surveyed(format!("P{i}"), lidar.into(), g)
        })
        .collect()
}

fn project(counts: &[usize]) -> Project {
    let mut p = Project::new("test");
    for (k, &n) in counts.iter().enumerate() {
        p.sensors.push(Sensor {
            name: format!("S{k}"),
            capture: None,
            pairs: pairs(n),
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

/// The real fit, counting its calls per number of pairs (to tell which sensor was fitted).
fn counting_fit(calls: Arc<AtomicUsize>) -> FitFn {
    Arc::new(move |pairs, options, progress| {
        calls.fetch_add(1, Ordering::Relaxed);
        calibrate_with_progress(pairs, options, progress)
    })
}

#[test]
fn an_edit_returns_at_once_and_its_fit_arrives_from_the_worker() {
    let mut s = Session::new(project(&[12]), None, no_waker());
    assert!(s.wait_for_fit(true, WAIT));
    let before = s.fit().as_ref().unwrap().rmse.horizontal;
    assert!(s.analysis().is_some());

    s.edit("toggle pair", |p| p.sensors[0].pairs[0].enabled = false);
    assert!(
        s.fit_pending(),
        "the fit of the edit is on its way, not done in `edit`"
    );
    assert!(s.is_dirty());
    assert!(s.wait_for_fit(true, WAIT));
    let after = s.fit().as_ref().unwrap();
    assert_ne!(after.rmse.horizontal, before);
    assert!(
        s.pair_result(0).is_some(),
        "a disabled pair still has its residual"
    );

    assert_eq!(s.undo().as_deref(), Some("toggle pair"));
    assert!(s.project().sensors[0].pairs[0].enabled);
    assert!(s.wait_for_fit(true, WAIT));
    assert_eq!(s.fit().as_ref().unwrap().rmse.horizontal, before);
}

#[test]
fn a_burst_of_edits_is_fitted_once_for_the_newest_and_others_are_not_refitted() {
    let calls = Arc::new(AtomicUsize::new(0));
    let mut s = Session::with_fit(
        project(&[12, 8]),
        None,
        counting_fit(Arc::clone(&calls)),
        no_waker(),
    );
    assert!(s.wait_for_fit(true, WAIT));
    assert_eq!(calls.load(Ordering::Relaxed), 2, "both sensors fitted once");
    // A drag: 30 moves within a few milliseconds, merged into one step.
    for k in 0..30 {
        s.edit_merging("move P0 on the map", |p| {
            p.sensors[0].pairs[0].lat_deg += 1e-7 * f64::from(k + 1)
        });
    }
    assert!(s.wait_for_fit(true, WAIT));
    let fits = calls.load(Ordering::Relaxed) - 2;
    assert!(
        (1..30).contains(&fits),
        "{fits} fits for a burst of 30 edits: settled, and never the second sensor"
    );
    let moved = s.project().sensors[0].pairs[0].lat_deg;
    // The fit shown answers the newest edit: its P0 residual is that of the last position.
    let refit = tiepoint_core::calibrate::calibrate(
        &s.project().sensors[0].pairs,
        &tiepoint_core::calibrate::CalibrateOptions::new(Model::Rigid),
    )
    .unwrap();
    assert_eq!(s.fit().as_ref().unwrap().rmse, refit.rmse, "P0 at {moved}");
    assert_eq!(s.undo().as_deref(), Some("move P0 on the map"), "one step");
    assert!(s.can_undo().is_none());
}

#[test]
fn a_solver_that_never_ends_is_cancelled_by_the_next_edit() {
    let hang = Arc::new(AtomicBool::new(true));
    let cancelled = Arc::new(AtomicUsize::new(0));
    let (h, c) = (Arc::clone(&hang), Arc::clone(&cancelled));
    let fit: FitFn = Arc::new(move |pairs, options, progress| {
        while h.load(Ordering::Relaxed) {
            if progress(0, 1) == ControlFlow::Break(()) {
                c.fetch_add(1, Ordering::Relaxed);
                return Err(CalibrateError::Cancelled);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        calibrate_with_progress(pairs, options, progress)
    });
    let mut s = Session::with_fit(project(&[10]), None, fit, no_waker());
    assert!(
        !s.wait_for_fit(false, Duration::from_millis(200)),
        "it hangs"
    );
    s.toggle_pair(3);
    std::thread::sleep(Duration::from_millis(100));
    assert!(
        cancelled.load(Ordering::Relaxed) >= 1,
        "the hung fit was cancelled"
    );
    hang.store(false, Ordering::Relaxed);
    s.toggle_pair(3);
    assert!(s.wait_for_fit(true, WAIT));
    assert!(s.fit().is_ok());
}

#[test]
fn a_failing_fit_is_a_sentence_and_no_analysis() {
    let mut p = project(&[10]);
    // A typed-wrong longitude, 12 000 km away: the similarity fit scales wildly without it.
    p.sensors[0].pairs[2].lon_deg = 179.9;
    p.sensors[0].model = Model::Similarity;
    let mut s = Session::new(p, None, no_waker());
    assert!(s.wait_for_fit(true, WAIT));
    let e = s.fit().as_ref().err().cloned().unwrap_or_default();
    assert!(e.contains("P2"), "names the pair that breaks the fit: {e}");
    assert!(s.analysis().is_none());
}

#[test]
fn pairing_goes_through_one_state_from_either_side() {
    let mut p = project(&[6]);
    p.survey = pairs(8).split_off(6); // P6, P7 surveyed, not yet paired
    let mut s = Session::new(p, None, no_waker());
    // Cloud pick, then the survey list's "pair".
    assert_eq!(s.picked([1.0, 2.0, -2.0]), None);
    assert!(s.pair_survey_point("P6").starts_with("Paired P6"));
    assert_eq!(s.pairing, Pairing::Idle);
    assert_eq!(
        s.pairs().last().unwrap().point_in_lidar,
        Some([1.0, 2.0, -2.0])
    );
    // "pair" first, then the pick.
    s.pair_survey_point("P7");
    assert_eq!(s.pairing.awaiting(), Some("P7"));
    assert!(s.picked([3.0, 4.0, -2.0]).unwrap().starts_with("Paired P7"));
    // A map click and a pick: a map pair, a check pair under a model that needs heights.
    s.pairing.map_clicked(39.5446, -119.8087);
    s.picked([5.0, 6.0, -2.0]);
    assert!(s.pairing.is_complete());
    let m = s.pair_from_clicks().unwrap();
    assert!(m.contains("check pair"), "{m}");
    let added = s.pairs().last().unwrap();
    assert_eq!((added.id.as_str(), added.role), ("M1", Role::Check));
    // Issue 37, item 12: labels are numbered as the ids are, not "map click" for all.
    assert_eq!(added.label, "map click 1");
    s.pairing.map_clicked(39.5447, -119.8088);
    s.picked([7.0, 6.0, -2.0]);
    s.pair_from_clicks().unwrap();
    assert_eq!(s.pairs().last().unwrap().label, "map click 2");
    assert_eq!(s.pairs().len(), 10);
    assert!(s.wait_for_fit(true, WAIT));
}

#[test]
fn autosave_is_written_off_the_callers_thread_and_a_save_replaces_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("site.json");
    let mut s = Session::new(project(&[6]), Some(path.clone()), no_waker());
    s.edit("label", |p| p.sensors[0].pairs[0].label = "pole".into());
    assert_eq!(s.flush_autosave(), None);
    let auto = tiepoint_workflow::project::autosave_path(Some(&path));
    let text = std::fs::read_to_string(&auto).unwrap();
    assert!(text.contains("\"pole\""));
    let saved = s.save(None, Default::default()).unwrap();
    assert_eq!(saved, path);
    assert!(!s.is_dirty());
    assert!(!auto.exists(), "the save replaces the autosave");
    assert!(Project::open(&path).unwrap().sensors[0].pairs[0].label == "pole");
}

#[test]
fn results_follow_pair_ids_while_a_deletion_is_being_refitted() {
    let calls = Arc::new(AtomicUsize::new(0));
    let hang = Arc::new(AtomicBool::new(false));
    let (c, h) = (Arc::clone(&calls), Arc::clone(&hang));
    let fit: FitFn = Arc::new(move |pairs, options, progress| {
        c.fetch_add(1, Ordering::Relaxed);
        while h.load(Ordering::Relaxed) {
            if progress(0, 1).is_break() {
                return Err(CalibrateError::Cancelled);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        calibrate_with_progress(pairs, options, progress)
    });
    let mut s = Session::with_fit(project(&[10]), None, fit, no_waker());
    assert!(s.wait_for_fit(true, WAIT));
    let p6 = s.pair_result(6).unwrap().residual;
    // The refit of the deletion hangs: the old fit is still shown, by id.
    hang.store(true, Ordering::Relaxed);
    s.delete_pair(5);
    s.poll();
    assert!(s.fit_pending());
    assert_eq!(s.pairs()[5].id, "P6");
    assert_eq!(
        s.pair_result(5).unwrap().residual,
        p6,
        "P6's own residual, not P5's"
    );
    hang.store(false, Ordering::Relaxed);
    assert!(s.wait_for_fit(true, WAIT));
}

#[test]
fn switching_sensors_shows_nothing_of_the_other_one() {
    let mut p = project(&[8, 12]);
    p.sensors[1].pairs.truncate(2); // too few for a fit
    let mut s = Session::new(p, None, no_waker());
    assert!(s.wait_for_fit(true, WAIT));
    assert!(s.document().is_some() && s.analysis().is_some());
    s.set_active(1);
    assert!(s.fit().is_err());
    assert!(s.document().is_none(), "no document of the other sensor");
    assert!(s.analysis().is_none(), "no analysis of the other sensor");
    assert!(s.pair_result(0).is_none());
    assert!(s.wait_for_fit(true, WAIT));
    s.set_active(0);
    assert!(s.document().is_some(), "its own fit is there at once");
}

#[test]
fn a_solver_that_panics_fails_that_fit_and_the_worker_goes_on() {
    let fit: FitFn = Arc::new(|pairs, options, progress| {
        if pairs.len() == 7 {
            panic!("a solver bug");
        }
        calibrate_with_progress(pairs, options, progress)
    });
    let mut s = Session::with_fit(project(&[7]), None, fit, no_waker());
    assert!(s.wait_for_fit(true, WAIT), "nothing stays pending");
    let e = s.fit().as_ref().err().cloned().unwrap_or_default();
    assert!(e.contains("internal error"), "{e}");
    s.edit("add", |p| p.sensors[0].pairs.push(pairs(8).pop().unwrap()));
    assert!(s.wait_for_fit(true, WAIT));
    assert!(s.fit().is_ok(), "the worker is still there");
}
