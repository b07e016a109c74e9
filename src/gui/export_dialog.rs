//! The export dialog: pick a format and the sensors (the active one, or all of them in one
//! map frame), set the project's map origin, see the files before writing them, save them
//! (native dialog, or into the project's `exports/` folder when no dialog is available).
//!
//! The window has a fixed size and its buttons sit in a bottom panel: they stay where they
//! are whatever the format, the preview's length or the status line.

use std::path::Path;
use std::sync::Arc;

use eframe::egui;

use super::commands::Command;
use super::file_chooser::{Chooser, Pick, Request};
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::export::{
    AutowareParent, ExportFile, ExportFormat, Sensor, export, export_sensors, name_part,
};
use tiepoint_core::geodesy::Geodetic;
use tiepoint_workflow::exports::{at_map_origin, map_origin, write_export};
use tiepoint_workflow::session::Session;

/// What the export covers.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Scope {
    /// The active sensor's calibration.
    Active,
    /// Every sensor with a calibration, in one map frame.
    All,
}

/// The window's size: fixed, so the bottom panel (and its buttons) never moves.
const SIZE: egui::Vec2 = egui::vec2(760.0, 560.0);
/// The bottom panel's height: the buttons and one status line.
const ACTIONS_HEIGHT: f32 = 58.0;

/// What the preview was made from: it is remade only when one of these changes.
struct PreviewOf {
    /// The fits it was made from (the session's fit generation).
    generation: u64,
    /// The active sensor's document (held, so another at the same address cannot pass).
    active: Option<Arc<CalibrationDocument>>,
    format: ExportFormat,
    scope: Scope,
    parent: AutowareParent,
    origin: Option<Geodetic>,
    /// The active sensor: a status line about one sensor's export is not another's.
    sensor: usize,
}

impl PreviewOf {
    fn same(&self, other: &PreviewOf) -> bool {
        let active = match (&self.active, &other.active) {
            (Some(a), Some(b)) => Arc::ptr_eq(a, b),
            (None, None) => true,
            _ => false,
        };
        active
            && self.generation == other.generation
            && self.format == other.format
            && self.scope == other.scope
            && self.parent == other.parent
            && self.origin == other.origin
            && self.sensor == other.sensor
    }
}

pub struct ExportDialog {
    pub open: bool,
    /// The format shown; it stays what was last chosen for the rest of the session.
    format: ExportFormat,
    scope: Scope,
    parent: AutowareParent,
    /// The files to be written, or why there are none.
    preview: Result<Vec<ExportFile>, String>,
    preview_of: Option<PreviewOf>,
    /// Every sensor's calibration (name, document), made once per fit generation.
    sensors: Vec<(String, Arc<CalibrationDocument>)>,
    sensors_of: Option<u64>,
    status: Option<Result<String, String>>,
    /// The file dialog (the desktop's or the built-in one), with the files to be written
    /// where it points and whose they are.
    picking: Option<(ExportFormat, Vec<ExportFile>, String, Chooser)>,
    /// A save to the project folder that would replace other contents: it waits for Replace.
    replace: Option<Replace>,
}

impl Default for ExportDialog {
    fn default() -> Self {
        Self {
            open: false,
            // Until one is chosen: the calibration document itself. It is what most users
            // need first: lossless, read back by `tiepoint apply` and `tiepoint export`
            // (every other format can be made from it later, without the app), and the
            // record to keep with the site. PDAL, the former default, serves only LAS work.
            format: ExportFormat::Json,
            scope: Scope::Active,
            parent: AutowareParent::default(),
            preview: Ok(Vec::new()),
            preview_of: None,
            sensors: Vec::new(),
            sensors_of: None,
            status: None,
            picking: None,
            replace: None,
        }
    }
}

/// The file (or folder) name an export is offered under. One sensor's carry its name, as
/// its file in an export of all sensors does (`ne_calibration.json`, `ne_pdal.json`),
/// so that another sensor's export never lands on it.
fn default_name(format: ExportFormat, scope: Scope, files: &[ExportFile], sensor: &str) -> String {
    let folder = !matches!(files, [one] if one.name.is_empty());
    let prefix = match scope {
        Scope::Active => name_part(sensor),
        Scope::All => "sensors".to_string(),
    };
    // The calibration document is the calibration itself: not `calibration_json.json`.
    let what = match format {
        ExportFormat::Json if !folder => "calibration".to_string(),
        f => f.name().replace('-', "_"),
    };
    let stem = match (prefix.is_empty(), what == "calibration") {
        (false, _) => format!("{prefix}_{what}"),
        (true, true) => what,
        (true, false) => format!("calibration_{what}"),
    };
    if folder {
        stem
    } else {
        format!("{stem}.{}", format.extension())
    }
}

/// A save that waits for the user's word because its target exists.
struct Replace {
    format: ExportFormat,
    files: Vec<ExportFile>,
    target: std::path::PathBuf,
    /// Whose export it is ("NE", or "all sensors").
    of: String,
}

/// Whether writing `files` at `target` would change something there: an existing file or
/// folder with other contents.
fn would_replace(files: &[ExportFile], target: &Path) -> bool {
    match files {
        [one] if one.name.is_empty() => {
            target.exists() && std::fs::read(target).ok().as_deref() != Some(one.text.as_bytes())
        }
        many => many.iter().any(|f| {
            let p = target.join(&f.name);
            p.exists() && std::fs::read(&p).ok().as_deref() != Some(f.text.as_bytes())
        }),
    }
}

/// Writes the export's files at `target` (a file, or a folder for multi-file exports), as
/// `tiepoint export -o` does; the status line says whose export was saved, or why not.
fn write(
    format: ExportFormat,
    files: &[ExportFile],
    target: &Path,
    of: &str,
) -> Result<String, String> {
    write_export(format, files, target)
        .map(|w| format!("{of}: {w}"))
        .map_err(|e| format!("{of}: {e}"))
}

/// One line, green when done, red when not; the whole sentence on hover.
fn status_line(ui: &mut egui::Ui, status: &Option<Result<String, String>>) {
    let (text, colour) = match status {
        Some(Ok(m)) => (m, egui::Color32::LIGHT_GREEN),
        Some(Err(m)) => (m, egui::Color32::LIGHT_RED),
        None => return,
    };
    ui.add(egui::Label::new(egui::RichText::new(text).color(colour)).truncate())
        .on_hover_text(text);
}

impl ExportDialog {
    /// The format the dialog shows (the one last chosen this session).
    #[cfg(test)]
    pub fn format(&self) -> ExportFormat {
        self.format
    }

    /// Another project opened: what was made from the last one goes (its fit generations
    /// count from 0 again, so they cannot tell); the format chosen stays.
    pub fn forget_project(&mut self) {
        self.sensors.clear();
        self.sensors_of = None;
        self.preview = Ok(Vec::new());
        self.preview_of = None;
        self.status = None;
        self.replace = None;
    }

    /// Every sensor's calibration, remade when new fits arrived (and none is on its way:
    /// a pending fit's pairs may not be the ones its result indexes).
    fn refresh_sensors(&mut self, session: &Session) {
        let generation = session.fit_generation();
        if self.sensors_of == Some(generation)
            || (session.any_fit_pending() && self.sensors_of.is_some())
        {
            return;
        }
        let active = session.document();
        self.sensors = session
            .project()
            .sensors
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                let doc = if i == session.active() {
                    active.clone()?
                } else {
                    let fit = session.sensor_fit(i)?;
                    Arc::new(
                        CalibrationDocument::with_frame(
                            fit,
                            &s.pairs,
                            tiepoint_workflow::GENERATOR,
                            s.lidar_frame(),
                        )
                        .named(&s.name),
                    )
                };
                Some((s.name.clone(), doc))
            })
            .collect();
        self.sensors_of = Some(generation);
    }

    /// The files of the current choice at `origin`, or why there are none.
    fn make_preview(
        &self,
        active: Option<&Arc<CalibrationDocument>>,
        origin: Option<Geodetic>,
    ) -> Result<Vec<ExportFile>, String> {
        match self.scope {
            Scope::Active => {
                let doc = active
                    .ok_or("There is no calibration to export yet: the fit needs more pairs.")?;
                let doc = match origin {
                    Some(o) => doc.at_origin(o)?,
                    None => (**doc).clone(),
                };
                if self.format == ExportFormat::Autoware {
                    // One sensor keeps its single-sensor frame name (`velodyne`).
                    export_sensors(
                        &[Sensor {
                            name: "",
                            doc: &doc,
                        }],
                        self.format,
                        self.parent,
                    )
                    .map_err(|e| e.to_string())
                } else {
                    Ok(export(&doc, self.format))
                }
            }
            Scope::All => {
                let named: Vec<(String, CalibrationDocument)> = self
                    .sensors
                    .iter()
                    .map(|(n, d)| (n.clone(), (**d).clone()))
                    .collect();
                let docs = at_map_origin(&named, origin)?;
                let sensors: Vec<Sensor<'_>> = docs
                    .iter()
                    .map(|(name, doc)| Sensor { name, doc })
                    .collect();
                export_sensors(&sensors, self.format, self.parent)
                    .map_err(|e| format!("{}.", capitalised(&e.to_string())))
            }
        }
    }

    /// The status line's sentence (tests).
    #[cfg(test)]
    pub fn status_line(&self) -> Option<&Result<String, String>> {
        self.status.as_ref()
    }

    /// Whether a file dialog for the export is open (tests).
    #[cfg(test)]
    pub fn choosing(&self) -> bool {
        self.picking.is_some()
    }

    pub fn ui(
        &mut self,
        ctx: &egui::Context,
        session: &Session,
        project_dir: Option<&Path>,
        commands: &mut Vec<Command>,
    ) {
        if let Some((format, files, of, chooser)) = &mut self.picking
            && let Some(picked) = chooser.ui(ctx)
        {
            let (format, files, of) = (*format, std::mem::take(files), std::mem::take(of));
            self.picking = None;
            self.status = Some(match picked {
                Some(path) => write(format, &files, &path, &of),
                None => Err("Nothing was saved: no file was chosen.".into()),
            });
        }
        if !self.open {
            return;
        }
        self.refresh_sensors(session);
        let active = session.document();
        let chosen = session.project().origin;
        let origin = map_origin(chosen, self.sensors.iter().map(|(_, d)| &**d));
        // The preview is the files themselves, from the current fits; a new choice also
        // clears the status line, which spoke of the previous one.
        let of = PreviewOf {
            generation: session.fit_generation(),
            active: active.clone(),
            format: self.format,
            scope: self.scope,
            parent: self.parent,
            origin,
            sensor: session.active(),
        };
        if !self.preview_of.as_ref().is_some_and(|p| p.same(&of)) {
            let choice_changed = self.preview_of.as_ref().is_some_and(|p| {
                p.format != of.format
                    || p.scope != of.scope
                    || p.parent != of.parent
                    || p.origin != of.origin
                    || p.sensor != of.sensor
            });
            if choice_changed {
                self.status = None;
                self.replace = None;
            }
            self.preview = self.make_preview(active.as_ref(), origin);
            self.preview_of = Some(of);
            // A question about replacing a file was about the files as they were.
            self.replace = None;
        }
        let (of_format, of_scope, of_parent) = (self.format, self.scope, self.parent);
        let mut open = self.open;
        egui::Window::new("Export calibration")
            .open(&mut open)
            .fixed_size(SIZE)
            .collapsible(false)
            .show(ctx, |ui| {
                egui::Panel::bottom("export_actions")
                    .exact_size(ACTIONS_HEIGHT)
                    .show_separator_line(true)
                    .show(ui, |ui| self.actions_ui(ui, ctx, session, project_dir));
                egui::CentralPanel::default().show(ui, |ui| {
                    self.choices_ui(ui, session, origin, chosen.is_some(), commands);
                    ui.separator();
                    self.preview_ui(ui);
                });
            });
        self.open = open;
        // A choice made in this frame is previewed (and the status line cleared) in the
        // next one: ask for it now rather than at the next mouse move.
        if (self.format, self.scope, self.parent) != (of_format, of_scope, of_parent) {
            ctx.request_repaint();
        }
    }

    /// Format, sensors, Autoware's parent frame and the map origin. Every row is always
    /// there (greyed when it does not apply), so nothing below them jumps.
    fn choices_ui(
        &mut self,
        ui: &mut egui::Ui,
        session: &Session,
        origin: Option<Geodetic>,
        origin_chosen: bool,
        commands: &mut Vec<Command>,
    ) {
        let active_name = session
            .project()
            .sensors
            .get(session.active())
            .map_or("none".to_string(), |s| s.name.clone());
        egui::Grid::new("export_choices")
            .num_columns(2)
            .spacing([12.0, 6.0])
            .show(ui, |ui| {
                ui.label("Format:");
                let combo = egui::ComboBox::from_id_salt("export_format")
                    .selected_text(self.format.name())
                    .width(180.0)
                    .show_ui(ui, |ui| {
                        for f in ExportFormat::ALL {
                            ui.selectable_value(&mut self.format, f, f.name());
                        }
                    });
                super::name_widget(&combo.response, egui::Role::ComboBox, "export format");
                ui.end_row();

                ui.label("Sensors:");
                ui.horizontal(|ui| {
                    ui.radio_value(
                        &mut self.scope,
                        Scope::Active,
                        format!("This sensor ({active_name})"),
                    );
                    ui.radio_value(
                        &mut self.scope,
                        Scope::All,
                        format!("All sensors ({})", self.sensors.len()),
                    )
                    .on_hover_text(
                        "Every sensor with a calibration, in one map frame: one launch file, one URDF, one Autoware description; the other formats write a file per sensor.",
                    );
                });
                ui.end_row();

                ui.label("Autoware parent:");
                ui.add_enabled_ui(self.format == ExportFormat::Autoware, |ui| {
                    let combo = egui::ComboBox::from_id_salt("export_parent")
                        .selected_text(self.parent.name())
                        .width(180.0)
                        .show_ui(ui, |ui| {
                            for p in AutowareParent::ALL {
                                ui.selectable_value(&mut self.parent, p, p.name());
                            }
                        });
                    super::name_widget(&combo.response, egui::Role::ComboBox, "Autoware parent frame");
                    combo.response.on_hover_text(
                        "sensor_kit_base_link: what a standard Autoware sensor kit loads (it sits at the map origin). map: for a launch of your own; a standard kit will not load a LiDAR under map.",
                    );
                });
                ui.end_row();

                ui.label("Map origin:");
                self.origin_ui(ui, origin, origin_chosen, commands);
                ui.end_row();
            });
    }

    /// The project's map origin as latitude, longitude (degrees) and ellipsoidal height (m);
    /// an edit is one undoable step and goes into the project file.
    fn origin_ui(
        &mut self,
        ui: &mut egui::Ui,
        origin: Option<Geodetic>,
        origin_chosen: bool,
        commands: &mut Vec<Command>,
    ) {
        ui.horizontal(|ui| {
            let Some(o) = origin else {
                ui.label("none yet: the first sensor's calibration origin, once it has one");
                return;
            };
            let mut edited = o;
            let mut changed = false;
            // (value, range, speed, decimals, unit, accessible name)
            let fields = [
                (&mut edited.lat_deg, -90.0..=90.0, 1e-6, 8, " °", "lat", "map origin latitude"),
                (&mut edited.lon_deg, -180.0..=180.0, 1e-6, 8, " °", "lon", "map origin longitude"),
                (&mut edited.h_m, -1000.0..=10000.0, 0.01, 3, " m", "h", "map origin ellipsoidal height"),
            ];
            for (value, range, speed, decimals, unit, label, name) in fields {
                ui.label(label);
                let r = ui.add(
                    egui::DragValue::new(value)
                        .range(range)
                        .speed(speed)
                        .fixed_decimals(decimals)
                        .suffix(unit)
                        // Typed numbers count when entered, not at every keystroke (a
                        // half-typed latitude is no origin).
                        .update_while_editing(false),
                );
                super::name_widget(&r, egui::Role::SpinButton, name);
                changed |= r.changed();
            }
            if changed && edited != o {
                commands.push(Command::SetMapOrigin(Some(edited)));
            }
            let first = self
                .sensors
                .first()
                .map_or("the first sensor".to_string(), |(n, _)| n.clone());
            if ui
                .add_enabled(origin_chosen, egui::Button::new("First sensor's"))
                .on_hover_text(format!(
                    "Use {first}'s calibration origin (the default): WGS 84, ellipsoidal height."
                ))
                .on_disabled_hover_text(format!(
                    "This is {first}'s calibration origin (WGS 84, ellipsoidal height): edit the numbers to choose another."
                ))
                .clicked()
            {
                commands.push(Command::SetMapOrigin(None));
            }
        });
    }

    fn preview_ui(&mut self, ui: &mut egui::Ui) {
        match &self.preview {
            Err(e) => {
                ui.colored_label(egui::Color32::LIGHT_RED, e);
            }
            Ok(files) => {
                egui::ScrollArea::vertical()
                    .auto_shrink([false, false])
                    .show(ui, |ui| {
                        for f in files {
                            if !f.name.is_empty() {
                                ui.strong(&f.name);
                            }
                            let mut text = f.text.as_str();
                            ui.add(
                                egui::TextEdit::multiline(&mut text)
                                    .font(egui::TextStyle::Monospace)
                                    .desired_width(f32::INFINITY),
                            );
                        }
                    });
            }
        }
    }

    /// The buttons at the bottom, the status line (or the question whether to replace a
    /// file) above them.
    fn actions_ui(
        &mut self,
        ui: &mut egui::Ui,
        ctx: &egui::Context,
        session: &Session,
        project_dir: Option<&Path>,
    ) {
        let of = match self.scope {
            Scope::Active => session
                .project()
                .sensors
                .get(session.active())
                .map_or_else(|| "This sensor".to_string(), |s| s.name.clone()),
            Scope::All => "All sensors".to_string(),
        };
        let sensor = match self.scope {
            Scope::Active => of.as_str(),
            Scope::All => "",
        };
        ui.with_layout(egui::Layout::bottom_up(egui::Align::Min), |ui| {
            ui.add_space(4.0);
            ui.horizontal(|ui| {
                let files = self.preview.as_ref().ok().filter(|f| !f.is_empty());
                let busy = self.picking.is_some();
                if ui
                    .add_enabled(!busy && files.is_some(), egui::Button::new("Save as…"))
                    .clicked()
                    && let Some(files) = files
                {
                    let name = default_name(self.format, self.scope, files, sensor);
                    let folder = !matches!(files.as_slice(), [one] if one.name.is_empty());
                    let request = if folder {
                        Request::new("Export into a folder", Pick::Folder)
                    } else {
                        Request::new("Export the calibration", Pick::SaveFile { name })
                            .filter(self.format.name(), &[self.format.extension()])
                    }
                    .starting_in(project_dir.map(Path::to_path_buf));
                    let chooser = Chooser::open(request, ctx);
                    self.picking = Some((self.format, files.clone(), of.clone(), chooser));
                }
                let save_here = ui
                    .add_enabled(
                        project_dir.is_some() && files.is_some(),
                        egui::Button::new("Save to the project folder"),
                    )
                    .on_disabled_hover_text(
                        "Save the project first: its folder gets an exports/ folder.",
                    );
                if save_here.clicked()
                    && let (Some(dir), Some(files)) = (project_dir, files)
                {
                    let target = dir.join("exports").join(default_name(
                        self.format,
                        self.scope,
                        files,
                        sensor,
                    ));
                    if would_replace(files, &target) {
                        // Nothing the user made is replaced without asking.
                        self.status = None;
                        self.replace = Some(Replace {
                            format: self.format,
                            files: files.clone(),
                            target,
                            of: of.clone(),
                        });
                    } else {
                        self.replace = None;
                        self.status = Some(save_into(self.format, files, &target, &of));
                    }
                }
                if busy {
                    ui.spinner();
                }
            });
            self.replace_ui(ui);
            status_line(ui, &self.status);
        });
    }

    /// The question a save into an occupied place asks, in the status line's row.
    fn replace_ui(&mut self, ui: &mut egui::Ui) {
        let Some(r) = &self.replace else {
            return;
        };
        let mut answer = None;
        ui.horizontal(|ui| {
            if ui.button("Replace").clicked() {
                answer = Some(true);
            }
            if ui.button("Keep it").clicked() {
                answer = Some(false);
            }
            let what = r.target.file_name().map_or_else(
                || r.target.display().to_string(),
                |n| n.to_string_lossy().to_string(),
            );
            let text = format!(
                "exports/{what} exists with other contents. Replace it with {}'s export?",
                r.of
            );
            ui.add(
                egui::Label::new(egui::RichText::new(&text).color(egui::Color32::YELLOW))
                    .truncate(),
            )
            .on_hover_text(r.target.display().to_string());
        });
        match answer {
            Some(true) => {
                if let Some(r) = self.replace.take() {
                    self.status = Some(save_into(r.format, &r.files, &r.target, &r.of));
                }
            }
            Some(false) => {
                self.replace = None;
                self.status = Some(Err("Nothing was saved: the file there was kept.".into()));
            }
            None => {}
        }
    }
}

/// [`write()`] into the project's `exports/` folder, made when missing.
fn save_into(
    format: ExportFormat,
    files: &[ExportFile],
    target: &Path,
    of: &str,
) -> Result<String, String> {
    if let Some(parent) = target.parent()
        && let Err(e) = std::fs::create_dir_all(parent)
    {
        return Err(format!(
            "{of}: cannot create the folder {}: {e}.",
            parent.display()
        ));
    }
    write(format, files, target, of)
}

fn capitalised(s: &str) -> String {
    let mut c = s.chars();
    c.next().map_or(String::new(), |f| {
        f.to_uppercase().collect::<String>() + c.as_str()
    })
}

/// The dialog alone on the sample site's session (no window around it, no GPU), driven as a
/// user drives it: its buttons stay put, its status line follows the choice, its default
/// format, the URDF's extension and the map origin.
#[cfg(test)]
mod tests {
    use std::time::Duration;

    use egui_kittest::Harness;
    use egui_kittest::kittest::{NodeT, Queryable};

    use super::*;

    struct State {
        dialog: ExportDialog,
        session: Session,
        dir: tempfile::TempDir,
    }

    /// The sample project in a temporary folder (the session autosaves beside it), SW given
    /// NE's pairs so that both sensors have a calibration, the dialog open.
    fn harness() -> Harness<'static, State> {
        let site = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site");
        let dir = tempfile::tempdir().unwrap();
        // The project and its pair and survey tables (not the captures: nothing here draws).
        for e in std::fs::read_dir(&site).unwrap().flatten() {
            let name = e.file_name().to_string_lossy().to_string();
            if (name.ends_with(".csv") || name.ends_with(".json")) && !name.contains("autosave") {
                std::fs::copy(e.path(), dir.path().join(&name)).unwrap();
            }
        }
        let project = dir.path().join("project.json");
        let waker: tiepoint_workflow::jobs::Waker = Arc::new(|| {});
        let mut session =
            Session::open(&project, tiepoint_workflow::fitting::default_fit(), waker).unwrap();
        session.edit("SW pairs", |p| {
            p.sensors[1].pairs = p.sensors[0].pairs.clone()
        });
        assert!(session.wait_for_fit(false, Duration::from_secs(60)));
        let state = State {
            dialog: ExportDialog {
                open: true,
                ..ExportDialog::default()
            },
            session,
            dir,
        };
        let mut h = Harness::builder()
            .with_size(egui::vec2(1200.0, 800.0))
            .build_ui_state(
                |ui, s: &mut State| {
                    s.session.poll();
                    let ctx = ui.ctx().clone();
                    let dir = s.dir.path().to_path_buf();
                    let mut commands = Vec::new();
                    s.dialog.ui(&ctx, &s.session, Some(&dir), &mut commands);
                    // What the window's command handling does with the dialog's commands.
                    for c in commands {
                        if let Command::SetMapOrigin(o) = c {
                            super::super::commands::set_map_origin(&mut s.session, o);
                        }
                    }
                },
                state,
            );
        h.run_steps(3);
        h
    }

    fn settle(h: &mut Harness<'static, State>) {
        h.state_mut()
            .session
            .wait_for_fit(false, Duration::from_secs(60));
        h.run_steps(3);
    }

    fn choose_format(h: &mut Harness<'static, State>, f: ExportFormat) {
        h.get_by_label("export format").click();
        h.run_steps(2);
        h.get_all_by_label(f.name()).last().unwrap().click();
        h.run_steps(3);
        assert_eq!(h.state().dialog.format, f);
    }

    #[test]
    fn the_buttons_stay_put_whatever_the_format_the_sensors_or_the_status() {
        let mut h = harness();
        let save_as = h.get_by_label("Save as…").rect();
        let here = h.get_by_label("Save to the project folder").rect();
        for scope in [Scope::Active, Scope::All] {
            for f in ExportFormat::ALL {
                h.state_mut().dialog.scope = scope;
                h.state_mut().dialog.format = f;
                h.run_steps(3);
                assert!(h.state().dialog.preview.is_ok(), "{f:?} {scope:?}");
                assert_eq!(
                    h.get_by_label("Save as…").rect(),
                    save_as,
                    "{f:?} {scope:?}"
                );
                assert_eq!(
                    h.get_by_label("Save to the project folder").rect(),
                    here,
                    "{f:?} {scope:?}"
                );
            }
        }
        // A status line (saved) does not move them either.
        h.get_by_label("Save to the project folder").click();
        h.run_steps(3);
        assert!(matches!(h.state().dialog.status, Some(Ok(_))));
        assert_eq!(h.get_by_label("Save as…").rect(), save_as);
    }

    #[test]
    fn a_new_format_clears_the_status_line_of_the_last_save() {
        let mut h = harness();
        h.get_by_label("Save to the project folder").click();
        h.run_steps(3);
        let said = match &h.state().dialog.status {
            Some(Ok(m)) => m.clone(),
            other => panic!("{other:?}"),
        };
        assert!(
            h.query_by_label(&said).is_some(),
            "the status line shows {said}"
        );
        choose_format(&mut h, ExportFormat::Ros2);
        assert_eq!(h.state().dialog.status, None);
        assert!(h.query_by_label(&said).is_none(), "{said} still shown");
    }

    #[test]
    fn the_default_is_the_calibration_document_and_the_last_choice_stays() {
        let mut h = harness();
        assert_eq!(h.state().dialog.format(), ExportFormat::Json);
        let preview = h.state().dialog.preview.clone().unwrap();
        assert!(
            preview[0]
                .text
                .contains("\"format\": \"tiepoint-calibration\"")
        );
        choose_format(&mut h, ExportFormat::Kml);
        h.state_mut().dialog.open = false;
        h.run_steps(2);
        h.state_mut().dialog.open = true;
        h.run_steps(3);
        assert_eq!(h.state().dialog.format(), ExportFormat::Kml);
    }

    #[test]
    fn the_urdf_is_saved_as_plain_urdf() {
        let mut h = harness();
        choose_format(&mut h, ExportFormat::Urdf);
        h.get_by_label("Save to the project folder").click();
        h.run_steps(3);
        let file = h.state().dir.path().join("exports/ne_urdf.urdf");
        let text = std::fs::read_to_string(&file)
            .unwrap_or_else(|e| panic!("{}: {e}; {:?}", file.display(), h.state().dialog.status));
        assert!(text.starts_with("<?xml") && text.contains("<robot name="));
        assert!(!text.contains("xacro"), "{text}");
        // All sensors: one URDF with both.
        h.get_by_label("All sensors (2)").click();
        h.run_steps(3);
        h.get_by_label("Save to the project folder").click();
        h.run_steps(3);
        let all = std::fs::read_to_string(h.state().dir.path().join("exports/sensors_urdf.urdf"))
            .unwrap();
        assert!(
            all.contains("velodyne_ne") && all.contains("velodyne_sw"),
            "{all}"
        );
    }

    fn saved_line(h: &Harness<'static, State>) -> String {
        match &h.state().dialog.status {
            Some(Ok(m)) => m.clone(),
            other => panic!("not saved: {other:?}"),
        }
    }

    /// Issue 37, item 1: NE's document was replaced by SW's, both saved to the project folder
    /// as `exports/calibration.json`.
    #[test]
    fn each_sensors_export_keeps_its_own_file_and_nothing_is_replaced_without_asking() {
        let mut h = harness();
        let exports = h.state().dir.path().join("exports");
        h.get_by_label("Save to the project folder").click();
        h.run_steps(3);
        assert!(saved_line(&h).starts_with("NE: "), "{}", saved_line(&h));
        let ne = exports.join("ne_calibration.json");
        let ne_bytes = std::fs::read(&ne).unwrap();
        let doc = CalibrationDocument::load(&ne).unwrap();
        assert_eq!(doc.sensor_name.as_deref(), Some("NE"));

        // SW: the status line spoke of NE's export, so it goes; SW's file is its own.
        h.state_mut().session.set_active(1);
        settle(&mut h);
        assert_eq!(h.state().dialog.status, None, "NE's line shown for SW");
        h.get_by_label("Save to the project folder").click();
        h.run_steps(3);
        assert!(saved_line(&h).starts_with("SW: "), "{}", saved_line(&h));
        let sw = exports.join("sw_calibration.json");
        let doc = CalibrationDocument::load(&sw).unwrap();
        assert_eq!(doc.sensor_name.as_deref(), Some("SW"));
        assert_eq!(
            std::fs::read(&ne).unwrap(),
            ne_bytes,
            "NE's file was touched"
        );

        // SW's fit changes: saving again asks before replacing, and Keep keeps.
        let sw_bytes = std::fs::read(&sw).unwrap();
        h.state_mut()
            .session
            .edit("Disable a pair", |p| p.sensors[1].pairs[0].enabled = false);
        settle(&mut h);
        h.get_by_label("Save to the project folder").click();
        h.run_steps(3);
        assert_eq!(h.state().dialog.status, None);
        assert!(
            h.query_by_label_contains("sw_calibration.json exists")
                .is_some(),
            "no question asked"
        );
        assert_eq!(
            std::fs::read(&sw).unwrap(),
            sw_bytes,
            "replaced without asking"
        );
        h.get_by_label("Keep it").click();
        h.run_steps(3);
        assert!(matches!(&h.state().dialog.status, Some(Err(m)) if m.contains("kept")));
        assert_eq!(std::fs::read(&sw).unwrap(), sw_bytes);
        // Asked again, and Replace replaces.
        h.get_by_label("Save to the project folder").click();
        h.run_steps(3);
        h.get_by_label("Replace").click();
        h.run_steps(3);
        assert!(saved_line(&h).starts_with("SW: "), "{}", saved_line(&h));
        let doc = CalibrationDocument::load(&sw).unwrap();
        assert!(!doc.pairs[0].enabled, "the new fit was not written");
        assert_eq!(std::fs::read(&ne).unwrap(), ne_bytes);
    }

    #[test]
    fn the_map_origin_is_the_first_sensors_until_edited_and_the_edit_is_saved() {
        let mut h = harness();
        let first = h.state().dialog.sensors[0].1.origin;
        assert_eq!(h.state().session.project().origin, None);
        h.get_by_label("All sensors (2)").click();
        choose_format(&mut h, ExportFormat::Ros2);
        let text =
            |h: &Harness<'static, State>| h.state().dialog.preview.clone().unwrap()[0].text.clone();
        assert!(
            text(&h).contains(&format!("lat {:?} deg", first.lat_deg)),
            "{}",
            text(&h)
        );
        // Typing a latitude.
        let lat = first.lat_deg + 1e-4;
        h.get_by_label("map origin latitude")
            .set_value_accesskit(lat);
        settle(&mut h);
        let chosen = h
            .state()
            .session
            .project()
            .origin
            .expect("an origin was set");
        assert!((chosen.lat_deg - lat).abs() < 1e-9, "{chosen:?}");
        assert_eq!((chosen.lon_deg, chosen.h_m), (first.lon_deg, first.h_m));
        assert!(text(&h).contains(&format!("lat {:?} deg", chosen.lat_deg)));
        // It is saved with the project and read back.
        let path = h.state().dir.path().join("project.json");
        let view = h.state().session.project().view.clone();
        h.state_mut()
            .session
            .save(Some(path.clone()), view)
            .unwrap();
        let back = tiepoint_workflow::project::Project::open(&path).unwrap();
        assert_eq!(back.origin, Some(chosen));
        // Back to the first sensor's: one click, one undoable step.
        h.get_by_label("First sensor's").click();
        settle(&mut h);
        assert_eq!(h.state().session.project().origin, None);
        assert!(text(&h).contains(&format!("lat {:?} deg", first.lat_deg)));
        assert_eq!(
            h.state_mut().session.undo().as_deref(),
            Some("Use the first sensor's map origin")
        );
    }

    #[test]
    fn an_origin_far_from_the_sensors_is_refused_in_words_and_nothing_can_be_saved() {
        let mut h = harness();
        let first = h.state().dialog.sensors[0].1.origin;
        // Two degrees north: some 220 km away.
        h.get_by_label("map origin latitude")
            .set_value_accesskit(first.lat_deg + 2.0);
        settle(&mut h);
        let said = h.state().dialog.preview.clone().unwrap_err();
        assert!(said.contains("km from the sensor"), "{said}");
        assert!(h.query_by_label(&said).is_some(), "the reason is shown");
        assert!(h.get_by_label("Save as…").accesskit_node().is_disabled());
        assert!(
            h.get_by_label("Save to the project folder")
                .accesskit_node()
                .is_disabled()
        );
        // Undo brings the first sensor's back, and the files with it.
        h.state_mut().session.undo();
        settle(&mut h);
        assert!(h.state().dialog.preview.is_ok());
        assert!(!h.get_by_label("Save as…").accesskit_node().is_disabled());
    }
}
