//! The menu bar and the window's keys: both read the app and push commands.

use eframe::egui;

use super::commands::Command;
use super::{App, Ask, Layout};

/// A menu item with its shortcut on the right, as the platform writes it (Ctrl or ⌘).
fn item<'a>(text: &str, key: &egui::KeyboardShortcut) -> egui::Button<'a> {
    // The platform's modifier names (Ctrl on Linux and Windows, ⌘ on macOS).
    let mac = cfg!(target_os = "macos");
    egui::Button::new(text.to_string()).shortcut_text(key.format(&egui::ModifierNames::NAMES, mac))
}

impl App {
    /// The menu bar: reads the app, asks for what was chosen.
    pub(super) fn menu_ui(&self, ui: &mut egui::Ui, out: &mut Vec<Command>) {
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                if ui.add(item("Open project…", &keys::OPEN)).clicked() {
                    out.push(Command::Ask(Ask::OpenProject));
                }
                if ui.button("Open capture or point cloud…").clicked() {
                    out.push(Command::Ask(Ask::OpenCapture));
                }
                if ui
                    .button("Open the sample site")
                    .on_hover_text(
                        "The simulated site tiepoint ships with, as a new project (written in \
                         your data folder first where it is not installed)",
                    )
                    .clicked()
                {
                    out.push(Command::OpenSampleSite);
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
                if ui.add(item("Save", &keys::SAVE)).clicked() {
                    out.push(Command::Save);
                }
                if ui.button("Save as…").clicked() {
                    out.push(Command::Ask(Ask::SaveAs));
                }
                ui.separator();
                if ui.button("Import GNSS survey (CSV)…").clicked() {
                    out.push(Command::Ask(Ask::ImportSurvey));
                }
                if ui.add(item("Export calibration…", &keys::EXPORT)).clicked() {
                    out.push(Command::OpenExport);
                }
                if ui
                    .add(item("Map frames to the Earth…", &keys::MAP_FRAMES))
                    .clicked()
                {
                    out.push(Command::OpenMapping);
                }
                if ui
                    .add(item("Quality report", &keys::REPORT))
                    .on_hover_text("Into the project's exports/ folder, as HTML")
                    .clicked()
                {
                    out.push(Command::WriteReport);
                }
                ui.separator();
                if ui
                    .add(item("Quit", &keys::QUIT))
                    .on_hover_text("Close the window (unsaved changes are asked about first)")
                    .clicked()
                {
                    out.push(Command::Quit);
                }
            });
            ui.menu_button("Edit", |ui| {
                let undo = self.session.can_undo().map(|w| format!("Undo {w}"));
                if ui
                    .add_enabled(
                        undo.is_some(),
                        item(&undo.unwrap_or("Undo".into()), &keys::UNDO),
                    )
                    .clicked()
                {
                    out.push(Command::Undo);
                }
                let redo = self.session.can_redo().map(|w| format!("Redo {w}"));
                if ui
                    .add_enabled(
                        redo.is_some(),
                        item(&redo.unwrap_or("Redo".into()), &keys::REDO),
                    )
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
                    ("Cloud and map", keys::BOTH, Layout::Both),
                    ("3-D view only", keys::CLOUD, Layout::Cloud),
                    ("Map only", keys::MAP, Layout::Map),
                ] {
                    if ui
                        .add(item(name, &key).selected(self.layout == layout))
                        .clicked()
                    {
                        out.push(Command::SetLayout(layout));
                        ui.close();
                    }
                }
            });
            ui.menu_button("Map", |ui| {
                if ui.add(item("Go to…", &keys::GO_TO)).clicked() {
                    out.push(Command::OpenGoTo);
                    ui.close();
                }
                let can_align = self.loader.is_some() && self.map_view.source().is_some();
                if ui
                    .add_enabled(can_align, egui::Button::new("Align to the map"))
                    .on_hover_text(
                        "Place the cloud on the photo around the map's centre, no pairs needed",
                    )
                    .on_disabled_hover_text("Needs the sensor's capture and an aerial basemap")
                    .clicked()
                {
                    out.push(Command::AlignToMap);
                    ui.close();
                }
                let extent = self.map_view.extent().is_some();
                if ui
                    .add_enabled(extent, egui::Button::new("Zoom to the map's area"))
                    .on_disabled_hover_text("This basemap does not say what area it covers")
                    .clicked()
                {
                    out.push(Command::ZoomToExtent);
                    ui.close();
                }
                if ui
                    .add_enabled(
                        !self.pairs().is_empty(),
                        egui::Button::new("Zoom to the pairs"),
                    )
                    .clicked()
                {
                    out.push(Command::ZoomToPairs);
                    ui.close();
                }
                if ui
                    .add_enabled(
                        self.session.fit().is_ok(),
                        egui::Button::new("Centre on the sensor"),
                    )
                    .on_disabled_hover_text("Once a fit places the sensor")
                    .clicked()
                {
                    out.push(Command::CentreOnSensor);
                    ui.close();
                }
                ui.separator();
                if ui.button("Elevation layer…").clicked() {
                    out.push(Command::OpenElevationDialog);
                    ui.close();
                }
                if ui.button("Other basemap source…").clicked() {
                    out.push(Command::OpenSourceDialog);
                    ui.close();
                }
            });
            ui.menu_button("Help", |ui| {
                if ui.add(item("Keyboard and mouse", &keys::HELP)).clicked() {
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

    /// The window's keys, as commands (the same table as the menus show).
    pub(super) fn shortcuts(&self, ctx: &egui::Context, out: &mut Vec<Command>) {
        use egui::Key;
        let typing = super::keys_taken(ctx);
        let consume = |k: &egui::KeyboardShortcut| ctx.input_mut(|i| i.consume_shortcut(k));
        // Undo and redo in a text field are the field's.
        if !typing {
            // Redo first: Ctrl+Shift+Z would also match Ctrl+Z.
            if consume(&keys::REDO) || consume(&keys::REDO_Y) {
                out.push(Command::Redo);
            } else if consume(&keys::UNDO) {
                out.push(Command::Undo);
            }
        }
        for (key, command) in [
            (keys::SAVE, Command::Save),
            (keys::OPEN, Command::Ask(Ask::OpenProject)),
            (keys::EXPORT, Command::OpenExport),
            (keys::MAP_FRAMES, Command::OpenMapping),
            (keys::REPORT, Command::WriteReport),
            (keys::BOTH, Command::SetLayout(Layout::Both)),
            (keys::CLOUD, Command::SetLayout(Layout::Cloud)),
            (keys::MAP, Command::SetLayout(Layout::Map)),
            (keys::GO_TO, Command::OpenGoTo),
            (keys::QUIT, Command::Quit),
        ] {
            if consume(&key) {
                out.push(command);
            }
        }
        let pressed = |k: Key| ctx.input(|i| i.key_pressed(k));
        let cmd = ctx.input(|i| i.modifiers.command);
        // Esc in the built-in file dialog closes that dialog alone.
        if pressed(Key::Escape) && !super::file_chooser::is_open(ctx) {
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
}

/// The window's keyboard shortcuts: one table for the handlers and the menus' hints.
pub(super) mod keys {
    use eframe::egui::{Key, KeyboardShortcut, Modifiers};

    pub const OPEN: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::O);
    pub const SAVE: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::S);
    pub const EXPORT: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::E);
    pub const MAP_FRAMES: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::M);
    /// R alone resets the 3-D camera; with Ctrl it writes the report.
    pub const REPORT: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::R);
    pub const UNDO: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::Z);
    pub const REDO: KeyboardShortcut = KeyboardShortcut::new(
        Modifiers {
            shift: true,
            ..Modifiers::COMMAND
        },
        Key::Z,
    );
    pub const REDO_Y: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::Y);
    pub const BOTH: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::Num1);
    pub const CLOUD: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::Num2);
    pub const MAP: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::Num3);
    pub const GO_TO: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::G);
    pub const HELP: KeyboardShortcut = KeyboardShortcut::new(Modifiers::NONE, Key::F1);
    pub const QUIT: KeyboardShortcut = KeyboardShortcut::new(Modifiers::COMMAND, Key::Q);
}
