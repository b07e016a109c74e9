//! Help → Keyboard and mouse (F1), and About: what the window's keys and the mouse do, and
//! where tiepoint and its sample data come from.

use eframe::egui;

/// (where, keys, what). The one list the help window shows; keep it with the handlers in
/// `mod.rs` (`shortcuts`), `point_view.rs`, `map_view.rs` and `views.rs`.
pub const SHORTCUTS: &[(&str, &str, &str)] = &[
    ("Project", "Ctrl+O / Ctrl+S", "open / save the project"),
    ("Project", "Ctrl+Z · Ctrl+Shift+Z or Ctrl+Y", "undo · redo"),
    (
        "Project",
        "Ctrl+E / Ctrl+M / Ctrl+R",
        "export a calibration / map frames to the Earth / write the quality report",
    ),
    ("Pairs", "Space / Del", "toggle / delete the selected pair"),
    (
        "Pairs",
        "Esc",
        "drop the pending clicks; close dialogs and this list",
    ),
    (
        "Window",
        "Ctrl+1 / 2 / 3",
        "cloud and map / cloud only / map only",
    ),
    ("Window", "F1", "this list"),
    (
        "Window",
        "Ctrl+Q",
        "quit (unsaved changes are asked about first)",
    ),
    ("3-D view", "left drag · arrows", "orbit"),
    (
        "3-D view",
        "right or middle drag, Shift+left drag · W A S D",
        "pan (Shift: faster keys)",
    ),
    ("3-D view", "wheel · + −", "zoom"),
    ("3-D view", "click", "pick (snapped as the snap mode says)"),
    ("3-D view", "F", "focus on the point under the cursor"),
    ("3-D view", "T / R or Home", "top-down / reset the camera"),
    (
        "3-D view",
        "N",
        "north up (once a fit knows where north is)",
    ),
    (
        "Frames",
        "P · PageDown or . · PageUp or ,",
        "play or pause · next · previous frame",
    ),
    (
        "Map",
        "drag · arrows",
        "pan (a marker drags the pair's reference)",
    ),
    ("Map", "wheel · + − · double-click", "zoom"),
    (
        "Map",
        "Ctrl+G",
        "go to a coordinate (decimal or degrees, minutes, seconds)",
    ),
    (
        "Map",
        "click",
        "the map half of a new pair; a marker selects its pair",
    ),
];

#[derive(Default)]
pub struct Help {
    pub shortcuts_open: bool,
    pub about_open: bool,
}

impl Help {
    pub fn ui(&mut self, ctx: &egui::Context) {
        if ctx.input(|i| i.key_pressed(egui::Key::F1)) {
            self.shortcuts_open = !self.shortcuts_open;
        }
        egui::Window::new("Keyboard and mouse")
            .open(&mut self.shortcuts_open)
            .resizable(false)
            .show(ctx, |ui| {
                egui::Grid::new("shortcuts").striped(true).show(ui, |ui| {
                    for (area, keys, what) in SHORTCUTS {
                        ui.label(*area);
                        ui.strong(*keys);
                        ui.label(*what);
                        ui.end_row();
                    }
                });
            });
        egui::Window::new("About tiepoint")
            .open(&mut self.about_open)
            .resizable(false)
            .show(ctx, |ui| {
                ui.heading(format!("tiepoint {}", env!("CARGO_PKG_VERSION")));
                ui.label("Georeferences roadside LiDAR sensors: reference pairs clicked in the cloud and on a map (or surveyed), a live fit of the LiDAR-to-Earth transform, exports for the tools that use it.");
                ui.label(format!("Licence: {}.", env!("CARGO_PKG_LICENSE")));
                ui.label("The method follows a dissertation on roadside-LiDAR coordinate conversion, with exact WGS 84 geodesy in place of its spherical shortcut.");
                ui.label("Street tiles © OpenStreetMap contributors (ODbL) when the OpenStreetMap source is chosen; the bundled sample site and its orthophoto are simulated by tiepoint.");
            });
    }
}
