//! The desktop app: one window where a capture and a map become a calibration. The 3-D view
//! and the basemap side by side, the pairs and the live fit beside them.
//!
//! The document, its history, the selection, the pairing and the fits live in
//! `tiepoint_workflow::session::Session`, which has no egui in it: every edit goes through
//! `Session::edit` (undo, redo, autosave), and the fits come back from its worker a few
//! milliseconds later (`poll_session` takes them once per frame; the UI shows the last fit
//! and "fitting…" meanwhile). This module holds the window's own state (layout, dialogs,
//! recent files) and the frame loop.
//!
//! `side_panel.rs` draws the fit, the pair table and the guidance; `views.rs` the 3-D view,
//! the map and pairing between them; `frames.rs` decodes frames on a worker.

mod commands;
mod export_dialog;
mod frames;
mod help;
mod live_panel;
mod map_dialog;
mod map_view;
mod merge;
mod panels;
mod point_view;
mod side_panel;
#[cfg(test)]
mod tests;
mod views;

use std::path::{Path, PathBuf};

use commands::Command;
use eframe::egui;
use export_dialog::ExportDialog;
use frames::{FrameLoader, FrameRequest};
use map_dialog::MapDialog;
use map_view::MapView;
use point_view::PointView;
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::{Pair, read_pairs_csv};
use tiepoint_workflow::fitting::{FitFn, default_fit};
use tiepoint_workflow::jobs::{Job, Waker};
use tiepoint_workflow::project::{self, Project};
use tiepoint_workflow::session::Session;

/// What the window opens on.
#[derive(Clone, Debug, PartialEq)]
pub enum Start {
    Project(PathBuf),
    Capture(PathBuf),
    Nothing,
}

impl Start {
    /// `tiepoint FILE`: a project (`.json`) or a capture / cloud; no file: the sample site.
    pub fn from_arg(arg: Option<PathBuf>) -> Self {
        match arg {
            Some(p)
                if p.extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("json")) =>
            {
                Self::Project(p)
            }
            Some(p) => Self::Capture(p),
            None => find_site().map_or(Self::Nothing, |s| Self::Project(s.join("project.json"))),
        }
    }
}

pub fn run(open: Option<PathBuf>) -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("tiepoint")
            .with_inner_size([1600.0, 960.0])
            .with_drag_and_drop(true),
        ..Default::default()
    };
    let start = Start::from_arg(open);
    eframe::run_native(
        "tiepoint",
        options,
        Box::new(move |cc| Ok(Box::new(App::new(&cc.egui_ctx, start, default_fit())))),
    )
    .map_err(|e| {
        anyhow::anyhow!(
            "cannot open the window: {e}. tiepoint draws with wgpu; without a graphics card it \
             needs Mesa's software Vulkan (Debian: mesa-vulkan-drivers) and a display (or Xvfb)"
        )
    })
}

/// A result line: green when done, red with the sentence when not.
fn status_ui(ui: &mut egui::Ui, status: &Option<Result<String, String>>) {
    match status {
        Some(Ok(m)) => {
            ui.colored_label(egui::Color32::LIGHT_GREEN, m);
        }
        Some(Err(m)) => {
            ui.colored_label(egui::Color32::LIGHT_RED, m);
        }
        None => {}
    }
}

/// Gives a widget without a visible label its name for screen readers (and the UI tests).
fn name_widget(r: &egui::Response, role: egui::Role, name: &str) {
    r.widget_info(|| egui::WidgetInfo::labeled(role, true, name));
}

/// The bundled site: beside the working directory (`cargo run`) or the source tree.
fn find_site() -> Option<PathBuf> {
    [
        PathBuf::from("sample_data/site"),
        Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site"),
    ]
    .into_iter()
    .find(|p| p.join("project.json").is_file())
}

/// Recently opened projects and captures, newest first (`~/.config/tiepoint/recent.json`).
fn recent_path() -> Option<PathBuf> {
    std::env::var_os("XDG_CONFIG_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))
        .map(|c| c.join("tiepoint").join("recent.json"))
}

fn load_recent() -> Vec<PathBuf> {
    recent_path()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default()
}

fn remember_recent(recent: &mut Vec<PathBuf>, path: &Path) {
    let path = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    recent.retain(|p| *p != path);
    recent.insert(0, path);
    recent.truncate(10);
    if let Some(file) = recent_path() {
        let _ = file.parent().map(std::fs::create_dir_all);
        let _ = tiepoint_core::io::write_atomically(
            &file,
            serde_json::to_string_pretty(&recent)
                .unwrap_or_default()
                .as_bytes(),
        );
    }
}

/// What a native file dialog was opened for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Ask {
    OpenProject,
    OpenCapture,
    SaveAs,
    ImportSurvey,
}

/// Which views share the window.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Layout {
    Both,
    Cloud,
    Map,
}

pub struct App {
    /// The project, its history, selection, pairing and fits (no egui in it).
    session: Session,
    /// The solver the session's fits use (tests put one there that fails or never ends).
    fit: FitFn,
    problems: Vec<String>,
    status: Option<Result<String, String>>,
    export: ExportDialog,
    map: MapDialog,
    view: PointView,
    loader: Option<FrameLoader>,
    /// Shown frame (0-based) and how many are accumulated from it.
    frame: usize,
    accumulate: usize,
    playing: bool,
    /// UI time of the last playback step, seconds.
    last_step: f64,
    map_view: MapView,
    layout: Layout,
    /// The map's share of the width beside the 3-D view (the divider between them drags it).
    map_share: f32,
    /// A native file dialog open on its own thread (it blocks the thread it runs on).
    asking: Option<(Ask, Job<Option<PathBuf>>)>,
    /// The close button was pressed with unsaved changes.
    closing: bool,
    allow_close: bool,
    recent: Vec<PathBuf>,
    /// For what follows an edit outside a frame's UI code (the basemap after an undo).
    ctx: egui::Context,
    live: live_panel::LivePanel,
    help: help::Help,
    merge: merge::Merge,
    /// The window title last set (set again only when it changes).
    shown_title: String,
    /// The session's revision the window last followed (`poll_session`).
    seen_revision: u64,
    /// What this frame's parts asked for, carried out at its end (`apply_commands`).
    commands: Vec<Command>,
    /// The quality report being written.
    report: Option<Job<String>>,
}

/// Wakes the window when a worker has something to show.
pub(super) fn waker(ctx: &egui::Context) -> Waker {
    let ctx = ctx.clone();
    std::sync::Arc::new(move || ctx.request_repaint())
}

impl App {
    pub fn new(ctx: &egui::Context, start: Start, fit: FitFn) -> Self {
        let mut app = Self {
            session: Session::with_fit(Project::new("untitled"), None, fit.clone(), waker(ctx)),
            fit,
            problems: Vec::new(),
            status: None,
            export: ExportDialog::default(),
            map: MapDialog::default(),
            view: PointView::new(0),
            loader: None,
            frame: 0,
            accumulate: 3,
            playing: false,
            last_step: 0.0,
            map_view: MapView::new(),
            layout: Layout::Both,
            map_share: 0.5,
            asking: None,
            closing: false,
            allow_close: false,
            recent: load_recent(),
            ctx: ctx.clone(),
            live: live_panel::LivePanel::default(),
            help: help::Help::default(),
            merge: merge::Merge::default(),
            shown_title: String::new(),
            seen_revision: 0,
            commands: Vec::new(),
            report: None,
        };
        match start {
            Start::Project(p) => app.open_project(&p, ctx),
            Start::Capture(p) => app.open_capture(&p, ctx),
            Start::Nothing => {
                app.problems.push("The sample site is missing: run `tiepoint simulate --out sample_data/site` in the source folder, or open a capture (File, Open).".into());
                app.show_project(ctx);
            }
        }
        app
    }

    fn pairs(&self) -> &[Pair] {
        self.session.pairs()
    }

    fn model(&self) -> Model {
        self.session.model()
    }

    fn project(&self) -> &Project {
        self.session.project()
    }

    fn title(&self) -> String {
        let file = self
            .session
            .path()
            .map_or("not saved".to_string(), |p| p.display().to_string());
        format!(
            "tiepoint — {}{} ({file})",
            self.project().name,
            if self.session.is_dirty() { " *" } else { "" }
        )
    }

    fn open_project(&mut self, path: &Path, ctx: &egui::Context) {
        match Session::open(path, self.fit.clone(), waker(ctx)) {
            Ok(session) => {
                let warnings = session.project().load_warnings.join("; ");
                self.session = session;
                remember_recent(&mut self.recent, path);
                self.status = Some(if warnings.is_empty() {
                    Ok(format!("Opened {}.", path.display()))
                } else {
                    Err(format!("Opened {}, but {warnings}.", path.display()))
                });
            }
            Err(e) => self.status = Some(Err(format!("{e:#}."))),
        }
        self.show_project(ctx);
    }

    fn open_capture(&mut self, path: &Path, ctx: &egui::Context) {
        self.session = Session::for_capture(path, self.fit.clone(), waker(ctx));
        remember_recent(&mut self.recent, path);
        self.show_project(ctx);
    }

    /// After the document was replaced: views, frames, basemap and fit follow it.
    fn show_project(&mut self, ctx: &egui::Context) {
        let v = self.project().view.clone();
        self.frame = v.frame;
        self.accumulate = v.accumulate.max(1);
        if let Some(share) = v.map_share.filter(|s| (0.15..=0.85).contains(s)) {
            self.map_share = share;
        }
        let source = self
            .project()
            .basemap
            .clone()
            .unwrap_or_else(tiepoint_tiles::TileSource::openstreetmap);
        self.map_view.set_source(source, ctx);
        if let (Some((lat, lon)), Some(z)) = (v.map_centre, v.map_zoom) {
            self.map_view.camera =
                tiepoint_tiles::MapCamera::looking_at(lat, lon, z, self.map_view.camera.size);
            self.map_view.centre_once(lat, lon);
        }
        self.view = PointView::new(0);
        self.load_sensor(ctx);
        self.fit_arrived();
    }

    /// Starts decoding the active sensor's capture.
    fn load_sensor(&mut self, ctx: &egui::Context) {
        self.merge = merge::Merge::default();
        self.loader = self
            .project()
            .sensors
            .get(self.session.active())
            .and_then(|s| s.capture.clone())
            .map(|path| {
                FrameLoader::open(
                    &path,
                    FrameRequest {
                        first: self.frame,
                        count: self.accumulate,
                    },
                    ctx,
                )
            });
        self.session.pairing.clear();
    }

    fn save(&mut self, path: Option<PathBuf>) {
        let (lat, lon) = self.map_view.camera.centre_lat_lon();
        let view = project::ViewState {
            map_centre: Some((lat, lon)),
            map_zoom: Some(self.map_view.camera.zoom),
            frame: self.frame,
            accumulate: self.accumulate,
            map_share: Some(self.map_share),
        };
        self.status = Some(match self.session.save(path, view) {
            Ok(path) => {
                remember_recent(&mut self.recent, &path);
                Ok(format!("Saved {}.", path.display()))
            }
            Err(e) => Err(e),
        });
    }

    /// One undoable change to the document; the fit and the autosave follow on workers.
    fn edit(&mut self, what: &str, f: impl FnOnce(&mut Project)) {
        self.session.edit(what, f);
    }

    /// Like `edit`, but a change right after another of the same name joins it: typing a
    /// label or dragging a marker is one step to undo.
    fn edit_merging(&mut self, what: &str, f: impl FnOnce(&mut Project)) {
        self.session.edit_merging(what, f);
    }

    fn undo(&mut self) {
        self.status = Some(Ok(match self.session.undo() {
            Some(what) => format!("Undid: {what}."),
            None => "Nothing to undo.".into(),
        }));
    }

    fn redo(&mut self) {
        self.status = Some(Ok(match self.session.redo() {
            Some(what) => format!("Redid: {what}."),
            None => "Nothing to redo.".into(),
        }));
    }

    /// Takes the session's news once per frame: new fits redo what depends on them.
    fn poll_session(&mut self, ctx: &egui::Context) {
        let polled = self.session.poll();
        if polled.fit_changed {
            self.fit_arrived();
        }
        if let Some(e) = polled.autosave_error {
            self.status = Some(Err(e));
        }
        // An undone or redone basemap choice takes the map with it.
        if self.session.revision() != self.seen_revision {
            self.seen_revision = self.session.revision();
            if let Some(b) = &self.project().basemap
                && self.map_view.source() != Some(b)
            {
                let b = b.clone();
                self.map_view.set_source(b, ctx);
            }
        }
    }

    /// What follows a new fit: north in the 3-D view, the merge, where the map looks.
    fn fit_arrived(&mut self) {
        self.view.north_deg = self.north_in_lidar_deg();
        // A merge made with the old fit is redone.
        self.merge.shown.clear();
        if let Ok(c) = self.session.fit() {
            let (lat, lon) = (c.sensor.lat_deg, c.sensor.lon_deg);
            self.map_view.centre_once(lat, lon);
        } else if !self.session.fit_pending()
            && let Some(p) = self.pairs().first().or(self.project().survey.first())
        {
            let (lat, lon) = (p.lat_deg, p.lon_deg);
            self.map_view.centre_once(lat, lon);
        }
    }

    fn import_survey(&mut self, path: &Path) {
        match read_pairs_csv(path) {
            Ok(points) => {
                let n = points.len();
                self.session.import_survey(points);
                self.status = Some(Ok(format!(
                    "Imported {n} surveyed points from {}.",
                    path.display()
                )));
            }
            Err(e) => self.status = Some(Err(format!("{e}."))),
        }
    }

    /// The menu bar: reads the app, asks for what was chosen.
    fn menu_ui(&self, ui: &mut egui::Ui, out: &mut Vec<Command>) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                if ui.button("Open project…").on_hover_text("Ctrl+O").clicked() {
                    out.push(Command::Ask(Ask::OpenProject));
                }
                if ui.button("Open capture or point cloud…").clicked() {
                    out.push(Command::Ask(Ask::OpenCapture));
                }
                ui.menu_button("Open recent", |ui| {
                    if self.recent.is_empty() {
                        ui.label("Nothing yet.");
                    }
                    for p in &self.recent {
                        if ui.button(p.display().to_string()).clicked() {
                            out.push(Command::Open(p.clone()));
                        }
                    }
                });
                ui.separator();
                if ui.button("Save").on_hover_text("Ctrl+S").clicked() {
                    out.push(Command::Save);
                }
                if ui.button("Save as…").clicked() {
                    out.push(Command::Ask(Ask::SaveAs));
                }
                ui.separator();
                if ui.button("Import GNSS survey (CSV)…").clicked() {
                    out.push(Command::Ask(Ask::ImportSurvey));
                }
                if ui
                    .button("Export calibration…")
                    .on_hover_text("Ctrl+E")
                    .clicked()
                {
                    out.push(Command::OpenExport);
                }
                if ui
                    .button("Map frames to the Earth…")
                    .on_hover_text("Ctrl+M")
                    .clicked()
                {
                    out.push(Command::OpenMapping);
                }
                if ui.button("Quality report").clicked() {
                    out.push(Command::WriteReport);
                }
            });
            ui.menu_button("Edit", |ui| {
                let undo = self.session.can_undo().map(|w| format!("Undo {w}"));
                if ui
                    .add_enabled(
                        undo.is_some(),
                        egui::Button::new(undo.unwrap_or("Undo".into())),
                    )
                    .on_hover_text("Ctrl+Z")
                    .clicked()
                {
                    out.push(Command::Undo);
                }
                let redo = self.session.can_redo().map(|w| format!("Redo {w}"));
                if ui
                    .add_enabled(
                        redo.is_some(),
                        egui::Button::new(redo.unwrap_or("Redo".into())),
                    )
                    .on_hover_text("Ctrl+Shift+Z")
                    .clicked()
                {
                    out.push(Command::Redo);
                }
            });
            ui.menu_button("On site", |ui| {
                if ui.button("Live sensors (UDP)…").clicked() {
                    out.push(Command::OpenLive);
                    ui.close();
                }
                if ui.button("GNSS rover…").clicked() {
                    out.push(Command::OpenRover);
                    ui.close();
                }
            });
            ui.menu_button("View", |ui| {
                for (name, key, layout) in [
                    ("Cloud and map", "Ctrl+1", Layout::Both),
                    ("3-D view only", "Ctrl+2", Layout::Cloud),
                    ("Map only", "Ctrl+3", Layout::Map),
                ] {
                    if ui
                        .selectable_label(self.layout == layout, name)
                        .on_hover_text(key)
                        .clicked()
                    {
                        out.push(Command::SetLayout(layout));
                        ui.close();
                    }
                }
            });
            ui.menu_button("Help", |ui| {
                if ui.button("Keyboard and mouse (F1)").clicked() {
                    out.push(Command::ShowShortcuts);
                    ui.close();
                }
                if ui.button("About tiepoint").clicked() {
                    out.push(Command::ShowAbout);
                    ui.close();
                }
            });
            ui.separator();
            ui.label(self.title());
        });
    }

    /// Opens a native file dialog on its own thread; `poll_dialog` acts on the answer.
    fn ask(&mut self, what: Ask, ctx: &egui::Context) {
        if self.asking.is_some() {
            return;
        }
        let job = Job::spawn("the file dialog", waker(ctx), move |_| {
            let d = rfd::FileDialog::new();
            Ok(match what {
                Ask::OpenProject => d.add_filter("tiepoint project", &["json"]).pick_file(),
                Ask::OpenCapture => d
                    .add_filter(
                        "captures and point clouds",
                        &[
                            "pcap", "pcapng", "pcd", "las", "laz", "ply", "csv", "xyz", "txt",
                        ],
                    )
                    .pick_file(),
                Ask::SaveAs => d
                    .add_filter("tiepoint project", &["json"])
                    .set_file_name("project.json")
                    .save_file(),
                Ask::ImportSurvey => d.add_filter("PAIRS.csv", &["csv"]).pick_file(),
            })
        });
        self.asking = Some((what, job));
    }

    fn poll_dialog(&mut self, ctx: &egui::Context) {
        let Some((what, job)) = &mut self.asking else {
            return;
        };
        let what = *what;
        let answer = match job.poll() {
            None => return,
            Some(Ok(a)) => a,
            Some(Err(e)) => {
                self.asking = None;
                self.status = Some(Err(e));
                return;
            }
        };
        self.asking = None;
        let Some(path) = answer else {
            self.status = Some(Ok("No file chosen (without a desktop portal or zenity there is no file dialog: open files by drag and drop, or as `tiepoint FILE`).".into()));
            return;
        };
        match what {
            Ask::OpenProject => self.open_project(&path, ctx),
            Ask::OpenCapture => self.open_capture(&path, ctx),
            Ask::SaveAs => self.save(Some(path)),
            Ask::ImportSurvey => self.import_survey(&path),
        }
    }

    /// Ctrl+S: saves where the project lives, or asks where when it never was saved. The
    /// bundled sample site stays as shipped: work on it is saved as a new project.
    fn save_or_ask(&mut self, ctx: &egui::Context) {
        let bundled = find_site().and_then(|d| d.join("project.json").canonicalize().ok());
        let here = self.session.path().and_then(|p| p.canonicalize().ok());
        if bundled.is_some() && bundled == here {
            self.status = Some(Ok(
                "The sample site stays as shipped: choose where to save your project.".into(),
            ));
            self.ask(Ask::SaveAs, ctx);
        } else if self.session.path().is_some() {
            self.save(None);
        } else {
            self.ask(Ask::SaveAs, ctx);
        }
    }

    /// The window's keys, as commands.
    fn shortcuts(&self, ctx: &egui::Context, out: &mut Vec<Command>) {
        use egui::Key;
        let typing = ctx.egui_wants_keyboard_input();
        let (cmd, shift) = ctx.input(|i| (i.modifiers.command, i.modifiers.shift));
        let pressed = |k: Key| ctx.input(|i| i.key_pressed(k));
        if cmd && pressed(Key::Z) && !typing {
            out.push(if shift { Command::Redo } else { Command::Undo });
        }
        if cmd && pressed(Key::Y) && !typing {
            out.push(Command::Redo);
        }
        for (key, command) in [
            (Key::S, Command::Save),
            (Key::O, Command::Ask(Ask::OpenProject)),
            (Key::E, Command::OpenExport),
            (Key::M, Command::OpenMapping),
            (Key::Num1, Command::SetLayout(Layout::Both)),
            (Key::Num2, Command::SetLayout(Layout::Cloud)),
            (Key::Num3, Command::SetLayout(Layout::Map)),
        ] {
            if cmd && pressed(key) {
                out.push(command);
            }
        }
        if pressed(Key::Escape) {
            out.push(Command::Cancel);
        }
        if !typing
            && !cmd
            && let Some(i) = self.session.selected()
        {
            if pressed(Key::Space) {
                out.push(Command::TogglePair(i));
            }
            if pressed(Key::Delete) {
                out.push(Command::DeletePair(i));
            }
        }
    }

    /// Cursor positions in both views and the state of the fit.
    fn status_bar_ui(&self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| {
            match self.view.hover_lidar() {
                Some(p) => ui.label(format!(
                    "3-D: x {:.3}  y {:.3}  z {:.3} m",
                    p[0], p[1], p[2]
                )),
                None => ui.label("3-D: —"),
            };
            ui.separator();
            match self.map_view.cursor() {
                Some((lat, lon)) => ui.label(format!("map: {lat:.7}°, {lon:.7}°")),
                None => ui.label("map: —"),
            };
            ui.separator();
            let n = self.pairs().iter().filter(|p| p.is_fit()).count();
            if self.session.fit_pending() {
                ui.spinner();
                ui.label(tiepoint_workflow::session::FITTING);
            }
            match self.session.fit() {
                Ok(c) => ui.label(format!(
                    "fit: {} from {n} pairs · RMSE {:.3} m horizontal{}",
                    self.model().as_str(),
                    c.rmse.horizontal,
                    c.rmse
                        .vertical
                        .map_or(String::new(), |v| format!(", {v:.3} m vertical"))
                )),
                Err(e) => ui.colored_label(egui::Color32::LIGHT_RED, format!("no fit: {e}")),
            };
            if let Some(s) = self.live.status() {
                ui.separator();
                ui.label(s);
            }
            if let Some(id) = self.session.pairing.awaiting() {
                ui.separator();
                ui.colored_label(egui::Color32::YELLOW, format!("waiting for a pick of {id}"));
            }
        });
    }

    /// The prompt before closing with unsaved changes, and the recovery offer.
    fn dialogs_ui(&mut self, ctx: &egui::Context) {
        if ctx.input(|i| i.viewport().close_requested())
            && self.session.is_dirty()
            && !self.allow_close
        {
            ctx.send_viewport_cmd(egui::ViewportCommand::CancelClose);
            self.closing = true;
        }
        if self.closing {
            egui::Window::new("Unsaved changes")
                .collapsible(false)
                .resizable(false)
                .anchor(egui::Align2::CENTER_CENTER, [0.0, 0.0])
                .show(ctx, |ui| {
                    ui.label(format!(
                        "Save the changes to {} before closing?",
                        self.project().name
                    ));
                    ui.horizontal(|ui| {
                        if ui.button("Save").clicked() {
                            self.save(None);
                            if !self.session.is_dirty() {
                                self.allow_close = true;
                                ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                            }
                        }
                        if ui.button("Close without saving").clicked() {
                            self.allow_close = true;
                            ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                        }
                        if ui.button("Cancel").clicked() {
                            self.closing = false;
                        }
                    });
                });
        }
        let mut choice = None;
        if let Some((path, recovered)) = &self.session.recovery {
            egui::Window::new("Recover unsaved work")
                .collapsible(false)
                .resizable(false)
                .anchor(egui::Align2::CENTER_CENTER, [0.0, 0.0])
                .show(ctx, |ui| {
                    let pairs: usize = recovered.sensors.iter().map(|s| s.pairs.len()).sum();
                    ui.label(format!(
                        "tiepoint did not close normally last time. An autosave newer than the project holds {pairs} pairs ({}).",
                        path.display()
                    ));
                    ui.horizontal(|ui| {
                        if ui.button("Recover").clicked() {
                            choice = Some(true);
                        }
                        if ui.button("Discard the autosave").clicked() {
                            choice = Some(false);
                        }
                    });
                });
        }
        match choice {
            Some(true) => {
                self.session.recover();
                self.status = Some(Ok("Recovered the autosave; save to keep it.".into()));
            }
            Some(false) => self.session.discard_recovery(),
            None => {}
        }
    }
}

impl eframe::App for App {
    /// The last autosave lands before the process ends.
    fn on_exit(&mut self) {
        let _ = self.session.flush_autosave();
    }

    fn ui(&mut self, ui: &mut egui::Ui, frame: &mut eframe::Frame) {
        let ctx = ui.ctx().clone();
        let title = self.title();
        if title != self.shown_title {
            ctx.send_viewport_cmd(egui::ViewportCommand::Title(title.clone()));
            self.shown_title = title;
        }
        self.poll_session(&ctx);
        self.poll_report();
        self.dropped_files_ui(&ctx);
        let mut keys = Vec::new();
        self.shortcuts(&ctx, &mut keys);
        self.commands.extend(keys);
        self.poll_dialog(&ctx);
        self.dialogs_ui(&ctx);
        // The session's document (made once per fit): the dialogs borrow it while `self`
        // changes, so they get a cheap handle.
        let doc = self.session.document();
        let folder = self.session.folder();
        self.export.ui(&ctx, doc.as_deref(), folder.as_deref());
        let capture = self.loader.as_ref().map(|l| (l.path.clone(), l.frames));
        self.map.ui(
            &ctx,
            doc.as_deref(),
            capture.as_ref().map(|(p, n)| (p, *n)),
            folder.as_ref(),
        );
        if self.live.listening() {
            self.poll_live(&ctx);
            self.live.was_listening = true;
        } else {
            if std::mem::take(&mut self.live.was_listening) {
                self.show_capture_again();
            }
            self.poll_frames(&ctx);
            if self.merge.on {
                self.poll_merge();
            }
        }
        self.poll_offset_estimate();
        self.poll_refinement();
        self.live_ui(&ctx);
        self.help.ui(&ctx);
        let mut menu = Vec::new();
        egui::Panel::top("menu").show(ui, |ui| self.menu_ui(ui, &mut menu));
        self.commands.extend(menu);
        egui::Panel::left("side")
            .resizable(true)
            .default_size(460.0)
            .size_range(300.0..=680.0)
            .show(ui, |ui| {
                // Text wraps at the panel's width (which content never widens: the panel
                // keeps the width it is given); the wide tables scroll sideways on their
                // own, anything else wider scrolls the panel.
                let width = ui.available_width();
                egui::ScrollArea::vertical()
                    .auto_shrink([false, false])
                    .show(ui, |ui| {
                        ui.set_max_width(width);
                        self.side_panel_ui(ui)
                    })
            });
        egui::Panel::bottom("status").show(ui, |ui| self.status_bar_ui(ui));
        let render_state = frame.wgpu_render_state();
        match self.layout {
            Layout::Both => {
                egui::CentralPanel::default().show(ui, |ui| {
                    let [cloud, map] = split_ui(ui, &mut self.map_share);
                    let mut child =
                        |rect: egui::Rect| ui.new_child(egui::UiBuilder::new().max_rect(rect));
                    let mut left = child(cloud);
                    left.set_clip_rect(cloud);
                    self.point_panel_ui(&mut left, render_state);
                    let mut right = child(map);
                    right.set_clip_rect(map);
                    self.map_panel_ui(&mut right);
                });
            }
            Layout::Cloud => {
                egui::CentralPanel::default().show(ui, |ui| self.point_panel_ui(ui, render_state));
            }
            Layout::Map => {
                egui::CentralPanel::default().show(ui, |ui| self.map_panel_ui(ui));
            }
        }
        self.apply_commands(&ctx);
    }
}

/// Splits `ui`'s area into the 3-D view (left) and the map (right) at `map_share` of the
/// width, with a divider to drag between them; the split stays proportional when the window
/// is resized.
fn split_ui(ui: &mut egui::Ui, map_share: &mut f32) -> [egui::Rect; 2] {
    const GAP: f32 = 8.0;
    let rect = ui.max_rect();
    let x = rect.right() - rect.width() * *map_share;
    let handle = egui::Rect::from_x_y_ranges(x - GAP / 2.0..=x + GAP / 2.0, rect.y_range());
    let response = ui
        .interact(
            handle,
            ui.scope_id().with("cloud|map divider"),
            egui::Sense::drag(),
        )
        .on_hover_cursor(egui::CursorIcon::ResizeHorizontal);
    if response.dragged()
        && let Some(p) = response.interact_pointer_pos()
    {
        *map_share = ((rect.right() - p.x) / rect.width()).clamp(0.15, 0.85);
    }
    let stroke = if response.hovered() || response.dragged() {
        ui.visuals().widgets.hovered.fg_stroke
    } else {
        ui.visuals().widgets.noninteractive.bg_stroke
    };
    ui.painter().vline(x, rect.y_range(), stroke);
    [
        egui::Rect::from_min_max(rect.min, egui::pos2(x - GAP / 2.0, rect.max.y)),
        egui::Rect::from_min_max(egui::pos2(x + GAP / 2.0, rect.min.y), rect.max),
    ]
}
