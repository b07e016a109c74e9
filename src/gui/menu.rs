//! The menu bar and the window's keys: both read the app and push commands.

use eframe::egui;

use super::commands::Command;
use super::{App, Ask, Layout};

impl App {
    /// The menu bar: reads the app, asks for what was chosen.
    pub(super) fn menu_ui(&self, ui: &mut egui::Ui, out: &mut Vec<Command>) {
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

    /// The window's keys, as commands.
    pub(super) fn shortcuts(&self, ctx: &egui::Context, out: &mut Vec<Command>) {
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
}
