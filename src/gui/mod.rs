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
//! Menus, keys and panels do not change anything themselves: they push `commands::Command`s,
//! carried out once per frame after everything was drawn (`App::apply_commands`).
//!
//! `menu.rs` the menu bar and keys; `files.rs` file dialogs and recent files; `status.rs` the
//! status bar and the close/recover prompts; `side_panel.rs` the sensor choice and the
//! `panels/` of the session (fit, pair table, guidance, survey); `views.rs` the 3-D view, the
//! map and pairing between them; `frames.rs` decodes frames on a worker.

mod commands;
mod export_dialog;
mod file_chooser;
mod files;
mod found_pairs;
mod frames;
mod help;
mod levelling;
mod live_panel;
mod map_align;
mod map_dialog;
mod map_tools;
mod map_view;
mod menu;
mod merge;
mod panels;
mod point_view;
mod side_panel;
mod status;
#[cfg(test)]
mod tests;
mod views;

use std::path::{Path, PathBuf};

use commands::Command;
use eframe::egui;
use export_dialog::ExportDialog;
use files::{load_recent, remember_recent};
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
    /// The sample site's folder: its project opened as a template (the files stay as shipped).
    Sample(PathBuf),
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
            None => crate::sample_site::find().map_or(Self::Nothing, Self::Sample),
        }
    }
}

pub fn run(open: Option<PathBuf>) -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: egui::ViewportBuilder::default()
            .with_title("tiepoint")
            // The desktop entry's name (X11 WM_CLASS, Wayland app id) and its icon.
            .with_app_id("tiepoint")
            .with_icon(app_icon())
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
        let needs = if cfg!(windows) {
            "Direct3D 12 or Vulkan from the graphics driver (update it, or use a machine with \
             one); the commands (tiepoint --help) need no graphics"
        } else {
            "Vulkan; without a graphics card, Mesa's software Vulkan (Debian: \
             mesa-vulkan-drivers) and a display (or Xvfb)"
        };
        anyhow::anyhow!(
            "cannot open the window: {e}. tiepoint draws with wgpu, which needs {needs}"
        )
    })
}

/// The application icon (`assets/icons`, drawn from `tiepoint.svg` by `scripts/make_icons.sh`).
fn app_icon() -> egui::IconData {
    eframe::icon_data::from_png_bytes(include_bytes!("../../assets/icons/tiepoint-256.png"))
        .expect("the bundled icon is a PNG")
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

/// A combo box as wide as its widest choice (`choices`, as shown on the button), so picking
/// another never moves what follows it in a row.
fn fixed_combo(
    ui: &mut egui::Ui,
    id_salt: &str,
    selected: String,
    choices: impl IntoIterator<Item = String>,
    add_contents: impl FnOnce(&mut egui::Ui),
) -> egui::Response {
    let font = egui::TextStyle::Button.resolve(ui.style());
    let widest = choices
        .into_iter()
        .chain(std::iter::once(selected.clone()))
        .map(|t| {
            ui.fonts_mut(|f| f.layout_no_wrap(t, font.clone(), egui::Color32::WHITE))
                .size()
                .x
        })
        .fold(0.0, f32::max);
    let s = ui.spacing();
    let width = widest + 2.0 * s.button_padding.x + s.icon_width + s.icon_spacing + 2.0;
    let (rect, _) =
        ui.allocate_exact_size(egui::vec2(width, s.interact_size.y), egui::Sense::hover());
    let mut slot = ui.new_child(
        egui::UiBuilder::new()
            .max_rect(rect)
            .layout(egui::Layout::left_to_right(egui::Align::Center)),
    );
    egui::ComboBox::from_id_salt(id_salt)
        .selected_text(selected)
        .width(width)
        .show_ui(&mut slot, add_contents)
        .response
}

/// Whether the keyboard belongs to something other than the views: a text field being
/// typed into, a modal dialog (the built-in file dialog), or a dialog that takes typing
/// (Go to, the basemap source). Then single keys (P, T, Space, arrows, comma…) do nothing.
pub(super) fn keys_taken(ctx: &egui::Context) -> bool {
    ctx.egui_wants_keyboard_input()
        || ctx.memory(|m| m.top_modal_layer().is_some())
        || ctx
            .data(|d| d.get_temp::<u64>(typing_dialog_id()))
            .is_some_and(|f| f + 1 >= ctx.cumulative_frame_nr())
}

fn typing_dialog_id() -> egui::Id {
    egui::Id::unique("tiepoint typing dialog open")
}

/// A row of fixed height for a dialog's sentence (a refusal, an error), so the window does
/// not change size and the buttons below it do not move when one appears.
pub(super) fn sentence_row(ui: &mut egui::Ui, sentence: Option<&str>, width: f32) {
    ui.allocate_ui(egui::vec2(width, 36.0), |ui| {
        ui.set_min_height(36.0);
        if let Some(s) = sentence {
            ui.colored_label(ui.visuals().warn_fg_color, s);
        }
    });
}

/// Called by a dialog that takes typing, each frame it is open (see [`keys_taken`]).
pub(super) fn dialog_takes_keys(ctx: &egui::Context) {
    let frame = ctx.cumulative_frame_nr();
    ctx.data_mut(|d| d.insert_temp(typing_dialog_id(), frame));
}

/// Gives a widget without a visible label its name for screen readers (and the UI tests).
fn name_widget(r: &egui::Response, role: egui::Role, name: &str) {
    r.widget_info(|| egui::WidgetInfo::labeled(role, true, name));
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
    /// A file dialog open: the desktop's (on its own thread) or the built-in one.
    asking: Option<(Ask, file_chooser::Chooser)>,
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
    /// The ground under a sensor (its index) being read from the elevation layer.
    ground_job: Option<(usize, Job<tiepoint_workflow::elevation::GroundUnderSensor>)>,
    /// A pair's ground height being read from the elevation layer: sensor, pair index, the
    /// pair as it was asked for (an edit meanwhile drops the answer), its ellipsoidal height.
    pair_height_job: Option<(usize, usize, tiepoint_core::pairs::Pair, Job<f64>)>,
    /// *Go to…* a coordinate on the map.
    go_to: map_tools::GoTo,
    /// The sensor height field as typed (the project's value while it is not typed into).
    sensor_height_text: String,
    /// The ground-height field's text while typed into.
    ground_height_text: String,
    /// Which list fills the side panel below the fit.
    side_tab: side_panel::SideTab,
    /// The survey list's filter and order.
    survey_list: panels::survey_list::SurveyListState,
    /// *Find pairs*: the search on a worker and its proposals.
    found: found_pairs::FoundPairs,
    /// *Align to the map*: the job, or what it offers.
    map_align: map_align::MapAlign,
    /// The sample site being written to the user's data folder (File → Open the sample site).
    sample_job: Option<Job<PathBuf>>,
    /// The level of a sensor (its index) being found from its ground.
    level_job: Option<(usize, Job<tiepoint_core::level::Level>)>,
    /// What can still be paired per zone, for the guidance; by (fit, points, project) version.
    zone_supply: Option<((u64, u64, u64), tiepoint_core::quality::ZoneSupply)>,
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
            go_to: map_tools::GoTo::default(),
            sensor_height_text: String::new(),
            ground_height_text: String::new(),
            merge: merge::Merge::default(),
            shown_title: String::new(),
            seen_revision: 0,
            commands: Vec::new(),
            report: None,
            ground_job: None,
            found: Default::default(),
            map_align: Default::default(),
            level_job: None,
            sample_job: None,
            pair_height_job: None,
            side_tab: side_panel::SideTab::default(),
            survey_list: Default::default(),
            zone_supply: None,
        };
        match start {
            Start::Project(p) => app.open_project(&p, ctx),
            Start::Capture(p) => app.open_capture(&p, ctx),
            Start::Sample(dir) => app.open_sample(&dir, ctx),
            Start::Nothing => {
                let missing = crate::sample_site::missing();
                let mut chars = missing.chars();
                let first = chars.next().map(|c| c.to_uppercase().to_string());
                app.problems
                    .push(format!("{}{}.", first.unwrap_or_default(), chars.as_str()));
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

    /// The sample site as the start of a project: it stays as shipped (it may be installed
    /// read-only), so work on it is autosaved in the user's folder and saved where asked.
    fn open_sample(&mut self, dir: &Path, ctx: &egui::Context) {
        let path = dir.join("project.json");
        match Session::open_template(&path, "sample-site", self.fit.clone(), waker(ctx)) {
            Ok(session) => {
                self.session = session;
                self.status = Some(Ok(format!(
                    "The sample site from {}: save your work as a project of your own (Ctrl+S).",
                    dir.display()
                )));
            }
            Err(e) => self.status = Some(Err(format!("{e:#}."))),
        }
        self.show_project(ctx);
    }

    /// File → Open the sample site: where it is installed, else written first (on a worker).
    fn open_sample_site(&mut self, ctx: &egui::Context) {
        if let Some(dir) = crate::sample_site::find() {
            self.open_sample(&dir, ctx);
            return;
        }
        if self.sample_job.is_some() {
            return;
        }
        let to = crate::sample_site::write_target()
            .map_or("your data folder".into(), |d| d.display().to_string());
        self.status = Some(Ok(format!(
            "Writing the sample site in {to} (a few seconds)…"
        )));
        self.sample_job = Some(Job::spawn(
            "writing the sample site",
            waker(ctx),
            |progress| {
                let mut steps = 0;
                crate::sample_site::write_user_copy(&mut |_| {
                    steps += 1;
                    let _ = progress.report(steps, 0);
                })
                .map_err(|e| format!("{e:#}"))
            },
        ));
    }

    fn poll_sample_site(&mut self, ctx: &egui::Context) {
        if let Some(job) = &mut self.sample_job
            && let Some(r) = job.poll()
        {
            self.sample_job = None;
            match r {
                Ok(dir) => {
                    self.problems.clear();
                    self.open_sample(&dir, ctx);
                }
                Err(e) => self.status = Some(Err(format!("Writing the sample site failed: {e}."))),
            }
        }
    }

    fn open_capture(&mut self, path: &Path, ctx: &egui::Context) {
        self.session = Session::for_capture(path, self.fit.clone(), waker(ctx));
        remember_recent(&mut self.recent, path);
        self.show_project(ctx);
    }

    /// After the document was replaced: views, frames, basemap and fit follow it.
    fn show_project(&mut self, ctx: &egui::Context) {
        // A ground being read belongs to the project that asked for it.
        self.ground_job = None;
        self.found = Default::default();
        self.map_align = Default::default();
        self.level_job = None;
        self.pair_height_job = None;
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
        match (v.map_centre, v.map_zoom) {
            // Where the project looked when saved, as it was.
            (Some((lat, lon)), Some(z)) => self.map_view.restore_view(lat, lon, z),
            // No view of its own: its basemap's area, until a fit centres on the sensor.
            _ => self.map_view.frame_extent_when_known(),
        }
        self.view = PointView::new(0);
        // Caches keyed by the session's counters: a new session counts from 0 again.
        self.export.forget_project();
        self.zone_supply = None;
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
        // A merge made with other placements is redone (on the UI thread: only when they moved).
        let placed = self.transforms_to_active();
        if placed != self.merge.placed_with {
            self.merge.placed_with = placed;
            self.merge.shown.clear();
        }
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
        self.poll_ground();
        self.poll_found_pairs(&ctx);
        self.poll_level();
        self.poll_map_align();
        self.poll_sample_site(&ctx);
        self.poll_pair_height();
        if let Some(layer) = self.map_view.elevation_chosen.take() {
            self.commands.push(Command::SetElevation(layer));
        }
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
        self.export
            .ui(&ctx, &self.session, folder.as_deref(), &mut self.commands);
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
        if let Some((lat, lon)) = self.go_to.ui(&ctx) {
            self.map_view.go_to(lat, lon);
            self.status = Some(Ok(format!("The map is centred on {lat:.6}°, {lon:.6}°.")));
        }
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
                // own. The panel itself does not scroll: its parts have fixed places and
                // the lists scroll inside their tabs.
                let width = ui.available_width();
                ui.set_max_width(width);
                self.side_panel_ui(ui)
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
