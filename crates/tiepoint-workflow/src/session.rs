//! The session: the open project with its undo history, where it is saved, what is
//! selected, the pairing in progress and the fits, kept up to date off the caller's thread.
//! The app's panels read a `Session` and change it only through its methods; nothing here
//! blocks on work that grows with the data (fits run on the [`FitRunner`], autosaves on
//! their own worker).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, TryRecvError, channel};
use std::time::{Duration, Instant};

use tiepoint_core::calibrate::Calibration;
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::{Pair, Role, Source};
use tiepoint_core::report::Analysis;

use crate::fitting::{FitFn, FitReply, FitRunner, SensorInput, default_fit};
use crate::jobs::Waker;
use crate::pairing::{AfterPick, Pairing};
use crate::project::{self, History, Project, ViewState};

/// Undo steps kept.
pub const HISTORY_LIMIT: usize = 200;

/// The message a fit shows until its first result arrives.
pub const FITTING: &str = "fitting…";

/// What [`Session::poll`] found.
#[derive(Debug, Default, PartialEq)]
pub struct Polled {
    /// A new fit (or its failure) arrived: views redo what depends on it.
    pub fit_changed: bool,
    /// The analysis arrived.
    pub analysis_changed: bool,
    /// The autosave failed, as a sentence.
    pub autosave_error: Option<String>,
}

/// The open project and everything the window shows about it.
pub struct Session {
    project: Project,
    path: Option<PathBuf>,
    /// Until it is saved, a template's autosave is kept as if the project lived here (its own
    /// file in the user's data folder, not the one every unsaved capture shares).
    autosave_as: Option<PathBuf>,
    history: History<Project>,
    dirty: bool,
    active: usize,
    selected: Option<usize>,
    /// The half-made pair.
    pub pairing: Pairing,
    /// An autosave newer than the project, offered back.
    pub recovery: Option<(PathBuf, Project)>,
    fits: Fits,
    /// Bumped by every change of the project.
    revision: u64,
    runner: FitRunner,
    autosaver: Autosaver,
}

/// The latest results, per sensor, and which edit they answer.
struct Fits {
    /// Bumped by every edit; the fits answer `answered`.
    requested: u64,
    answered: u64,
    /// Bumped when a result arrives (views cache what depends on the fit by it).
    shown: u64,
    per_sensor: Vec<Result<Calibration, String>>,
    /// The request each sensor's entry in `per_sensor` answers (another sensor's fit comes
    /// after the active one's).
    per_sensor_answered: Vec<u64>,
    /// Where each pair's result is in the active sensor's fit, by pair id (`pair_result`):
    /// by id, not index, so a deletion before the new fit arrives shifts nothing.
    by_id: HashMap<String, usize>,
    analysis: Option<Arc<Analysis>>,
    analysis_answered: u64,
    /// The active sensor's calibration document, made once per arriving fit (the export
    /// and mapping dialogs read it every frame).
    document: Option<Arc<CalibrationDocument>>,
    /// When the current request was made (for the bench and the "fitting…" state).
    since: Instant,
}

impl Session {
    /// A session on `project` (saved at `path`, if it is), fitting with the real solver.
    pub fn new(project: Project, path: Option<PathBuf>, waker: Waker) -> Self {
        Self::with_fit(project, path, default_fit(), waker)
    }

    /// A session whose fits use `fit` (tests force a solver that fails or never ends).
    pub fn with_fit(project: Project, path: Option<PathBuf>, fit: FitFn, waker: Waker) -> Self {
        let mut s = Self {
            project,
            path,
            autosave_as: None,
            history: History::new(HISTORY_LIMIT),
            dirty: false,
            active: 0,
            selected: None,
            pairing: Pairing::Idle,
            recovery: None,
            fits: Fits {
                requested: 0,
                answered: 0,
                per_sensor_answered: Vec::new(),
                shown: 0,
                per_sensor: Vec::new(),
                by_id: HashMap::new(),
                analysis: None,
                analysis_answered: 0,
                document: None,
                since: Instant::now(),
            },
            revision: 0,
            runner: FitRunner::start(fit, Arc::clone(&waker)),
            autosaver: Autosaver::start(waker),
        };
        s.refit();
        s
    }

    /// Opens the project at `path`, with the autosave a crash left offered back. The
    /// warnings of opening it (pairs turned off) are in `project().load_warnings`.
    pub fn open(path: &Path, fit: FitFn, waker: Waker) -> anyhow::Result<Self> {
        let project = Project::open(path)?;
        let mut s = Self::with_fit(project, Some(path.to_path_buf()), fit, waker);
        s.recovery = project::recoverable(Some(path));
        Ok(s)
    }

    /// The project at `path` as the start of a new one, the file left as it is (the sample
    /// site, installed read-only): saving asks where, the autosave goes to `NAME.autosave.json`
    /// in the user's data folder, and one a crash left there is offered back.
    pub fn open_template(
        path: &Path,
        name: &str,
        fit: FitFn,
        waker: Waker,
    ) -> anyhow::Result<Self> {
        let project = Project::open(path)?;
        let mut s = Self::with_fit(project, None, fit, waker);
        s.autosave_as = Some(project::template_slot(name));
        s.recovery = project::recoverable(s.autosave_key());
        Ok(s)
    }

    /// Where the autosave is kept as if the project lived there: its file, a template's own
    /// slot, or `None` for the file unsaved captures share.
    fn autosave_key(&self) -> Option<&Path> {
        self.path.as_deref().or(self.autosave_as.as_deref())
    }

    /// A new, unsaved project around a capture or cloud; an autosave left by a crash while
    /// working on the same capture is offered back.
    pub fn for_capture(path: &Path, fit: FitFn, waker: Waker) -> Self {
        let mut s = Self::with_fit(Project::for_capture(path), None, fit, waker);
        let same = |p: &Project| {
            let c = p.sensors.first().and_then(|s| s.capture.as_ref());
            c.and_then(|c| c.canonicalize().ok()) == path.canonicalize().ok()
        };
        s.recovery = project::recoverable(None).filter(|(_, p)| same(p));
        s
    }

    /// (steps to undo, steps to redo) kept.
    pub fn history_depth(&self) -> (usize, usize) {
        self.history.depth()
    }

    /// The project as edited.
    pub fn project(&self) -> &Project {
        &self.project
    }

    /// Where the project is saved; `None` until it is.
    pub fn path(&self) -> Option<&Path> {
        self.path.as_deref()
    }

    /// Forgets where the project is saved: the next save asks where (and the autosave goes
    /// to the user's data folder meanwhile).
    pub fn detach_path(&mut self) {
        self.path = None;
    }

    /// The project's folder (exports and reports go below it).
    pub fn folder(&self) -> Option<PathBuf> {
        self.path
            .as_ref()
            .and_then(|p| p.parent().map(Path::to_path_buf))
    }

    /// Changed since the last save.
    pub fn is_dirty(&self) -> bool {
        self.dirty
    }

    /// The sensor being calibrated.
    pub fn active(&self) -> usize {
        self.active
    }

    /// Makes sensor `i` the one calibrated (its fit is there already; its analysis follows).
    pub fn set_active(&mut self, i: usize) {
        if i < self.project.sensors.len() && i != self.active {
            self.active = i;
            self.selected = None;
            self.pairing.clear();
            // Its fit is there already; its analysis is not: nothing of the other sensor's
            // stays on show.
            self.index_pair_results();
            self.fits.analysis = None;
            self.refit();
        }
    }

    /// The selected pair (index into the active sensor's pairs).
    pub fn selected(&self) -> Option<usize> {
        self.selected
    }

    /// Selects pair `i` of the active sensor (or nothing).
    pub fn select(&mut self, i: Option<usize>) {
        self.selected = i.filter(|&i| i < self.pairs().len());
    }

    /// The active sensor's pairs.
    pub fn pairs(&self) -> &[Pair] {
        self.project
            .sensors
            .get(self.active)
            .map_or(&[], |s| s.pairs.as_slice())
    }

    /// The active sensor's model.
    pub fn model(&self) -> Model {
        self.project
            .sensors
            .get(self.active)
            .map_or(Model::Rigid, |s| s.model)
    }

    // ---- editing ----

    /// One undoable change named `what`; the fit and the autosave follow. Returns whether
    /// anything changed.
    pub fn edit(&mut self, what: &str, f: impl FnOnce(&mut Project)) -> bool {
        let changed = self.history.edit(&mut self.project, what, f);
        if changed {
            self.changed();
        }
        changed
    }

    /// Like [`edit`](Self::edit), but a change right after another of the same name joins
    /// it: typing a label or dragging a marker is one step to undo.
    pub fn edit_merging(&mut self, what: &str, f: impl FnOnce(&mut Project)) -> bool {
        if self.history.can_undo() == Some(what) {
            let before = self.project.clone();
            self.history.amend(&mut self.project, f);
            let changed = self.project != before;
            if changed {
                self.changed();
            }
            changed
        } else {
            self.edit(what, f)
        }
    }

    /// Undoes the last step; returns its name.
    pub fn undo(&mut self) -> Option<String> {
        let what = self.history.undo(&mut self.project)?;
        self.changed();
        Some(what)
    }

    /// Redoes the last undone step; returns its name.
    pub fn redo(&mut self) -> Option<String> {
        let what = self.history.redo(&mut self.project)?;
        self.changed();
        Some(what)
    }

    /// The name of the step Undo would undo.
    pub fn can_undo(&self) -> Option<&str> {
        self.history.can_undo()
    }

    /// The name of the step Redo would redo.
    pub fn can_redo(&self) -> Option<&str> {
        self.history.can_redo()
    }

    /// Bumped by every change of the project (an edit, undo, redo): what the window derives
    /// from the project is redone when it moves.
    pub fn revision(&self) -> u64 {
        self.revision
    }

    fn changed(&mut self) {
        self.dirty = true;
        self.revision += 1;
        self.active = self
            .active
            .min(self.project.sensors.len().saturating_sub(1));
        if self.selected.is_some_and(|i| i >= self.pairs().len()) {
            self.selected = None;
        }
        self.refit();
        self.autosaver.save(&self.project, self.autosave_key());
    }

    /// Turns pair `i` of the active sensor off or on.
    pub fn toggle_pair(&mut self, i: usize) {
        let active = self.active;
        self.edit("toggle pair", |p| {
            if let Some(q) = p.sensors.get_mut(active).and_then(|s| s.pairs.get_mut(i)) {
                q.enabled = !q.enabled;
            }
        });
    }

    /// Deletes pair `i` of the active sensor; returns its id.
    pub fn delete_pair(&mut self, i: usize) -> Option<String> {
        let active = self.active;
        let id = self.pairs().get(i)?.id.clone();
        self.edit(&format!("delete {id}"), |p| {
            if let Some(s) = p.sensors.get_mut(active)
                && i < s.pairs.len()
            {
                s.pairs.remove(i);
            }
        });
        self.selected = None;
        Some(id)
    }

    /// Adds `pair` to the active sensor as one step.
    fn add_pair(&mut self, what: &str, pair: Pair) {
        let active = self.active;
        self.edit(what, |p| {
            if let Some(sensor) = p.sensors.get_mut(active) {
                sensor.pairs.push(pair);
            }
        });
    }

    /// Adds surveyed points (a PAIRS.csv's); a point with an id already there replaces it.
    pub fn import_survey(&mut self, points: Vec<Pair>) {
        self.edit("import survey", |p| {
            for s in points {
                p.survey.retain(|q| q.id != s.id);
                p.survey.push(s);
            }
        });
    }

    // ---- pairing ----

    /// A point was picked in the 3-D view: the pending half, or the pair of the surveyed
    /// point that waited for it. Returns the message for the status line when it made a pair.
    pub fn picked(&mut self, at: [f64; 3]) -> Option<String> {
        match self.pairing.picked(at) {
            AfterPick::CompletesSurvey(id) => {
                self.pairing = Pairing::Cloud(at);
                self.pair_with_survey(&id)
            }
            AfterPick::Pending { .. } => None,
        }
    }

    /// The *pair* button beside surveyed point `id`: pairs it with the pending pick, or
    /// waits for the next one (pressed again: stops waiting). Returns the status message.
    pub fn pair_survey_point(&mut self, id: &str) -> String {
        if self.pairing.cloud().is_none() && self.pairing.awaiting() == Some(id) {
            self.pairing.clear();
            return format!("Stopped waiting for a pick of {id}.");
        }
        self.await_pick(id)
    }

    /// Surveyed point `id` waits for the next pick in the 3-D view (the rover's new point),
    /// or pairs with the pick already made. Returns the status message.
    pub fn await_pick(&mut self, id: &str) -> String {
        if self.pairing.cloud().is_some() {
            return self
                .pair_with_survey(id)
                .unwrap_or_else(|| format!("{id} is not in the survey."));
        }
        self.pairing = Pairing::AwaitingPick(id.to_string());
        format!("Now click {id} in the 3-D view.")
    }

    /// Pairs surveyed point `id` with the pending cloud pick.
    fn pair_with_survey(&mut self, id: &str) -> Option<String> {
        let mut pair = self.project.survey.iter().find(|s| s.id == id).cloned()?;
        pair.point_in_lidar = Some(self.pairing.take_cloud()?);
        pair.enabled = true;
        self.add_pair(&format!("pair {id}"), pair);
        Some(format!(
            "Paired {id} with the picked point; {} now.",
            pairs_count(self.pairs().len())
        ))
    }

    /// A pair from the cloud pick and the map click. A map click has no height: a model
    /// that needs heights takes it as a check pair. Returns the status message.
    pub fn pair_from_clicks(&mut self) -> Option<String> {
        let Pairing::Both {
            at,
            lat_deg,
            lon_deg,
        } = self.pairing
        else {
            return None;
        };
        let id = (1..)
            .map(|k| format!("M{k}"))
            .find(|id| !self.pairs().iter().any(|p| &p.id == id))?;
        let needs_heights = self.model().needs_heights();
        // Numbered as the id is, so that the labels tell the pairs apart in the table.
        let label = format!("map click {}", &id[1..]);
        let pair = Pair {
            id: id.clone(),
            label,
            point_in_lidar: Some(at),
            lat_deg,
            lon_deg,
            h_m: None,
            held_h_m: None,
            source: Source::Map,
            sigma_h_m: None,
            sigma_v_m: None,
            enabled: true,
            role: if needs_heights {
                Role::Check
            } else {
                Role::Fit
            },
            confidence: None,
        };
        self.add_pair(&format!("add {id}"), pair);
        self.pairing.clear();
        Some(if needs_heights {
            format!(
                "Added {id} as a check pair: a map click has no height and the {} model needs one; the horizontal model fits with it.",
                self.model().as_str()
            )
        } else {
            format!("Added {id}; {} now.", pairs_count(self.pairs().len()))
        })
    }

    /// Gives the selected pair the pending pick as its LiDAR point. Returns the message.
    pub fn repick_selected(&mut self) -> Option<String> {
        let i = self.selected?;
        let at = self.pairing.cloud()?;
        let id = self.pairs().get(i)?.id.clone();
        let active = self.active;
        self.edit(&format!("re-pick {id}"), |p| {
            // A found pair picked by hand is a clicked one: the survey's source again.
            let surveyed = p.survey.iter().find(|s| s.id == id).map(|s| s.source);
            if let Some(q) = p.sensors.get_mut(active).and_then(|s| s.pairs.get_mut(i)) {
                q.point_in_lidar = Some(at);
                if q.confidence.take().is_some() && q.source == Source::Auto {
                    q.source = surveyed.unwrap_or(Source::Gnss);
                }
            }
        });
        self.pairing.take_cloud();
        Some(format!("{id} has the new pick."))
    }

    // ---- fits ----

    /// Asks the worker for the current pairs' fits.
    fn refit(&mut self) {
        self.fits.requested += 1;
        self.fits.since = Instant::now();
        let sensors = self.project.sensors.iter().map(SensorInput::of).collect();
        self.fits
            .per_sensor
            .resize_with(self.project.sensors.len(), || Err(FITTING.into()));
        self.fits
            .per_sensor_answered
            .resize(self.project.sensors.len(), 0);
        if !self
            .runner
            .request(self.fits.requested, sensors, self.active)
        {
            let gone = crate::fitting::worker_gone(self.fits.requested);
            self.take(gone, &mut Polled::default());
        }
    }

    /// Takes what the workers sent; call once per frame.
    pub fn poll(&mut self) -> Polled {
        let mut out = Polled::default();
        for reply in self.runner.poll() {
            self.take(reply, &mut out);
        }
        out.autosave_error = self.autosaver.poll();
        out
    }

    fn take(&mut self, reply: FitReply, out: &mut Polled) {
        match reply {
            FitReply::Fit {
                generation,
                sensor,
                result,
            } if generation == self.fits.requested => {
                if sensor == usize::MAX {
                    // The worker is gone: every fit says so, and nothing stays pending.
                    let result = result.map(|c| *c);
                    for f in &mut self.fits.per_sensor {
                        *f = result.clone();
                    }
                    for a in &mut self.fits.per_sensor_answered {
                        *a = generation;
                    }
                    self.fits.answered = generation;
                    self.fits.analysis_answered = generation;
                    self.fits.analysis = None;
                    self.index_pair_results();
                } else if let Some(slot) = self.fits.per_sensor.get_mut(sensor) {
                    *slot = result.map(|c| *c);
                    if let Some(a) = self.fits.per_sensor_answered.get_mut(sensor) {
                        *a = generation;
                    }
                    if sensor == self.active {
                        self.fits.answered = generation;
                        // The pairs are the fitted ones: no edit came after this request.
                        self.index_pair_results();
                    }
                }
                self.fits.shown += 1;
                out.fit_changed = true;
            }
            FitReply::Analysis {
                generation,
                analysis,
            } if generation == self.fits.requested => {
                self.fits.analysis = analysis;
                self.fits.analysis_answered = generation;
                out.analysis_changed = true;
            }
            // Everything for this edit was sent (a project without sensors gets only this).
            FitReply::Done { generation } if generation == self.fits.requested => {
                self.fits.answered = generation;
                self.fits.analysis_answered = generation;
                for a in &mut self.fits.per_sensor_answered {
                    *a = generation;
                }
            }
            // Stale: a newer edit is being fitted.
            _ => {}
        }
    }

    /// After the active sensor's fit arrived or the active sensor changed: the results by
    /// pair id, and the calibration document (both from the pairs the fit was made of).
    fn index_pair_results(&mut self) {
        let mut by_id = HashMap::new();
        let fit = self
            .fits
            .per_sensor
            .get(self.active)
            .and_then(|r| r.as_ref().ok());
        if let Some(c) = fit {
            for (k, r) in c.pairs.iter().enumerate() {
                if let Some(p) = self.pairs().get(r.index) {
                    by_id.entry(p.id.clone()).or_insert(k);
                }
            }
        }
        let sensor = self.project.sensors.get(self.active);
        let frame = sensor.map_or_else(Default::default, project::Sensor::lidar_frame);
        let name = sensor.map_or("", |s| s.name.as_str());
        self.fits.document = fit.map(|c| {
            Arc::new(
                CalibrationDocument::with_frame(c, self.pairs(), crate::GENERATOR, frame)
                    .named(name),
            )
        });
        self.fits.by_id = by_id;
    }

    /// The active sensor's fit (the last one that arrived), or why there is none.
    pub fn fit(&self) -> &Result<Calibration, String> {
        static NONE: std::sync::OnceLock<Result<Calibration, String>> = std::sync::OnceLock::new();
        self.fits
            .per_sensor
            .get(self.active)
            .unwrap_or_else(|| NONE.get_or_init(|| Err("no sensor in the project".into())))
    }

    /// Sensor `i`'s fit of its own pairs, when it has one.
    pub fn sensor_fit(&self, i: usize) -> Option<&Calibration> {
        self.fits.per_sensor.get(i).and_then(|r| r.as_ref().ok())
    }

    /// The fit's result for pair `i` of the active sensor (in O(1)).
    pub fn pair_result(&self, i: usize) -> Option<&tiepoint_core::calibrate::PairResult> {
        let k = *self.fits.by_id.get(&self.pairs().get(i)?.id)?;
        self.fit().as_ref().ok()?.pairs.get(k)
    }

    /// The active sensor's calibration document (of the fit shown), when it has a fit;
    /// shared, so holding it while the session changes costs nothing.
    pub fn document(&self) -> Option<Arc<CalibrationDocument>> {
        self.fits.document.clone()
    }

    /// The active sensor's quality analysis, when its pairs allow one.
    pub fn analysis(&self) -> Option<&Analysis> {
        self.fits.analysis.as_deref()
    }

    /// The fit shown is older than the last edit (the new one is on its way).
    pub fn fit_pending(&self) -> bool {
        self.fits.answered != self.fits.requested
    }

    /// Some sensor's fit is older than the last edit (the active one's, or another's still
    /// on its way): what pairs each sensor's fit with its pairs waits for this.
    pub fn any_fit_pending(&self) -> bool {
        self.fit_pending()
            || self
                .fits
                .per_sensor_answered
                .iter()
                .any(|&g| g != self.fits.requested)
    }

    /// The analysis shown is older than the last edit.
    pub fn analysis_pending(&self) -> bool {
        self.fits.analysis_answered != self.fits.requested
    }

    /// Seconds since the fit now pending was asked for.
    pub fn pending_for(&self) -> Duration {
        self.fits.since.elapsed()
    }

    /// Bumped whenever a fit result arrives: views cache what depends on it by this.
    pub fn fit_generation(&self) -> u64 {
        self.fits.shown
    }

    /// Blocks until every sensor's fit (and, with `analysis`, the analysis) of the last edit arrived,
    /// or `timeout` passed; returns whether it did. For tests, benches and headless use.
    pub fn wait_for_fit(&mut self, analysis: bool, timeout: Duration) -> bool {
        let deadline = Instant::now() + timeout;
        let mut out = Polled::default();
        while self.any_fit_pending() || (analysis && self.analysis_pending()) {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            if let Some(r) = self.runner.wait(left) {
                self.take(r, &mut out);
            }
        }
        true
    }

    // ---- saving ----

    /// Saves to `path` (or where the project lives) with the views' state; the old autosave
    /// goes. Returns where it saved, or a sentence saying why not (nothing is lost: the
    /// autosave holds the work).
    pub fn save(&mut self, path: Option<PathBuf>, view: ViewState) -> Result<PathBuf, String> {
        let Some(path) = path.or_else(|| self.path.clone()) else {
            return Err("The project has no file yet: use File, Save as….".into());
        };
        self.project.view = view;
        let old_autosave = project::autosave_path(self.autosave_key());
        // A pending autosave of the old path must not land after the save removed it.
        self.autosaver.flush();
        match self.project.save(&path) {
            Ok(()) => {
                let _ = std::fs::remove_file(old_autosave);
                self.path = Some(path.clone());
                self.dirty = false;
                Ok(path)
            }
            Err(e) => Err(format!(
                "{e:#}. Nothing was lost: the autosave holds your work."
            )),
        }
    }

    /// Replaces the project with the recovered autosave (one undoable step).
    pub fn recover(&mut self) -> bool {
        match self.recovery.take() {
            Some((_, recovered)) => self.edit("recover autosave", |p| *p = recovered),
            None => false,
        }
    }

    /// Deletes the autosave that was offered back.
    pub fn discard_recovery(&mut self) {
        if let Some((path, _)) = self.recovery.take() {
            let _ = std::fs::remove_file(path);
        }
    }

    /// The user closes without saving: the autosave goes too, else the next start would
    /// offer the discarded work back as if the app had crashed. (A real crash keeps it.)
    pub fn discard_autosave(&mut self) {
        // An autosave in flight must not land after the removal.
        self.autosaver.flush();
        let _ = std::fs::remove_file(project::autosave_path(self.autosave_key()));
        let _ = self.autosaver.poll();
    }

    /// Waits for the autosave in flight (before the process ends, and in tests).
    pub fn flush_autosave(&mut self) -> Option<String> {
        self.autosaver.flush();
        self.autosaver.poll()
    }
}

/// Autosaves on a worker: the newest snapshot wins, the UI thread never waits for a disk.
struct Autosaver {
    to_worker: Option<Sender<AutosaveMessage>>,
    errors: Receiver<String>,
    /// A worker that could not start is said once.
    said_not_started: bool,
}

enum AutosaveMessage {
    Save(Box<Project>, Option<PathBuf>),
    Flush(Sender<()>),
}

impl Autosaver {
    fn start(waker: Waker) -> Self {
        let (tx, rx) = channel::<AutosaveMessage>();
        let (err_tx, errors) = channel();
        let spawned = std::thread::Builder::new()
            .name("tiepoint-autosave".into())
            .spawn(move || {
                while let Ok(first) = rx.recv() {
                    // Only the newest snapshot of a burst is written; flushes are answered
                    // after it.
                    let mut latest = None;
                    let mut flushes = Vec::new();
                    for message in std::iter::once(first).chain(rx.try_iter()) {
                        match message {
                            AutosaveMessage::Save(project, path) => latest = Some((project, path)),
                            AutosaveMessage::Flush(done) => flushes.push(done),
                        }
                    }
                    if let Some((project, path)) = latest
                        && let Err(e) = project::autosave(&project, path.as_deref())
                    {
                        let _ = err_tx.send(format!(
                            "Cannot autosave ({e:#}); save the project to keep your changes."
                        ));
                        waker();
                    }
                    for done in flushes {
                        let _ = done.send(());
                    }
                }
            });
        Self {
            to_worker: spawned.ok().map(|_| tx),
            errors,
            said_not_started: false,
        }
    }

    fn save(&self, project: &Project, path: Option<&Path>) {
        if let Some(tx) = &self.to_worker {
            let _ = tx.send(AutosaveMessage::Save(
                Box::new(project.clone()),
                path.map(Path::to_path_buf),
            ));
        }
    }

    /// Waits until everything sent before is written.
    fn flush(&self) {
        if let Some(tx) = &self.to_worker {
            let (done, wait) = channel();
            if tx.send(AutosaveMessage::Flush(done)).is_ok() {
                let _ = wait.recv_timeout(Duration::from_secs(10));
            }
        }
    }

    fn poll(&mut self) -> Option<String> {
        match self.errors.try_recv() {
            Ok(e) => Some(e),
            Err(TryRecvError::Empty) => None,
            Err(TryRecvError::Disconnected) if !self.said_not_started => {
                self.said_not_started = true;
                Some("Cannot autosave: its worker did not start; save the project to keep your changes.".into())
            }
            Err(TryRecvError::Disconnected) => None,
        }
    }
}

/// "1 pair", "3 pairs".
fn pairs_count(n: usize) -> String {
    if n == 1 {
        "1 pair".into()
    } else {
        format!("{n} pairs")
    }
}
