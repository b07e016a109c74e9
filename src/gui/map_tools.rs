//! Finding the place on the map: *Go to…* a typed or pasted coordinate, and the source
//! dialog of the basemap or the elevation layer (a URL template, a tile folder or an
//! `.mbtiles` file, typed, pasted or browsed to). Windows that stay open while the user
//! types, unlike a menu.

use eframe::egui;
use tiepoint_core::geodesy::parse_lat_lon;

use super::file_chooser::{Chooser, Pick, Request};
use super::name_widget;
use tiepoint_tiles::{ElevationEncoding, TileSource};

/// A small fixed-size window that takes typing (single keys leave the views alone while it
/// is open).
fn typing_window(
    ctx: &egui::Context,
    title: &str,
    open: &mut bool,
    contents: impl FnOnce(&mut egui::Ui),
) {
    super::dialog_takes_keys(ctx);
    egui::Window::new(title)
        .open(open)
        .resizable(false)
        .collapsible(false)
        .show(ctx, contents);
}

/// *Go to…*: a coordinate typed as people copy them from maps or surveys.
#[derive(Default)]
pub struct GoTo {
    pub open: bool,
    text: String,
    error: Option<String>,
    focus: bool,
}

impl GoTo {
    pub fn show(&mut self) {
        self.open = true;
        self.focus = true;
        self.error = None;
    }

    /// Draws the window; `Some((lat, lon))` when the user asked to go there.
    pub fn ui(&mut self, ctx: &egui::Context) -> Option<(f64, f64)> {
        if !self.open {
            return None;
        }
        let mut go = false;
        let mut open = self.open;
        typing_window(ctx, "Go to a place", &mut open, |ui| {
            ui.label("Latitude, longitude — decimal degrees or degrees, minutes and seconds:");
            ui.weak("44.0505, -123.0714   ·   44°03'01.8\"N 123°04'17.0\"W   ·   44 03.03 N 123 04.28 W");
            ui.horizontal(|ui| {
                let mut shown = egui::TextEdit::singleline(&mut self.text)
                    .desired_width(320.0)
                    .hint_text("44.0505, -123.0714")
                    .show(ui);
                let field = shown.response.clone();
                name_widget(&field, egui::Role::TextInput, "place to go to");
                if std::mem::take(&mut self.focus) {
                    field.request_focus();
                    // The last place stays, selected: what is typed (or pasted) replaces it
                    // rather than being appended to it ("44.0505, -123.071544.0583, …").
                    shown
                        .state
                        .cursor
                        .set_char_range(Some(egui::text::CCursorRange::select_all_str(&self.text)));
                    shown.state.store(ui.ctx(), field.id);
                }
                if field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter)) {
                    go = true;
                }
                if ui.button("Go").clicked() {
                    go = true;
                }
            });
            super::sentence_row(ui, self.error.as_deref(), 420.0);
        });
        self.open = open;
        if !go {
            return None;
        }
        match parse_lat_lon(&self.text) {
            Ok(place) => {
                self.error = None;
                self.open = false;
                Some(place)
            }
            Err(e) => {
                self.error = Some(e);
                // Typing goes on in the field, not into the views' keys.
                self.focus = true;
                None
            }
        }
    }
}

/// The basemap source dialog: type or paste a URL template or a path, or browse to it.
pub struct SourceDialog {
    pub open: bool,
    pub text: String,
    /// The elevation layer's dialog (terrain tiles and their encoding), not the basemap's.
    pub elevation: bool,
    /// How the elevation tiles hold heights.
    pub encoding: ElevationEncoding,
    /// *No layer* was pressed (the elevation dialog): taken by the map view.
    pub removed: bool,
    browsing: Option<Chooser>,
    focus: bool,
    /// Why the last choice is not a source (the map keeps the one it has).
    error: Option<String>,
}

impl Default for SourceDialog {
    fn default() -> Self {
        Self {
            open: false,
            text: String::new(),
            elevation: false,
            encoding: ElevationEncoding::Terrarium,
            removed: false,
            browsing: None,
            focus: false,
            error: None,
        }
    }
}

impl SourceDialog {
    /// The elevation layer's dialog.
    pub fn for_elevation() -> Self {
        Self {
            elevation: true,
            ..Self::default()
        }
    }

    /// "a basemap" or "an elevation layer", for sentences.
    fn what(&self) -> &'static str {
        if self.elevation {
            "an elevation layer"
        } else {
            "a basemap"
        }
    }

    pub fn show(&mut self) {
        self.open = true;
        self.focus = true;
        self.error = None;
    }

    /// Draws the dialog; `Some(source)` when the user chose one that can be.
    pub fn ui(&mut self, ctx: &egui::Context) -> Option<TileSource> {
        if let Some(chooser) = &mut self.browsing
            && let Some(answer) = chooser.ui(ctx)
        {
            self.browsing = None;
            if let Some(p) = answer {
                self.text = p.display().to_string();
                return self.take(&self.text.clone());
            }
        }
        if !self.open {
            return None;
        }
        let mut chosen = None;
        let mut open = self.open;
        let (title, name) = if self.elevation {
            ("Elevation layer", "elevation source")
        } else {
            ("Basemap source", "basemap source")
        };
        typing_window(ctx, title, &mut open, |ui| {
            if self.elevation {
                ui.label("Terrain tiles whose pixels are heights above sea level: a tile URL template, a folder of {z}/{x}/{y}.png tiles, or an .mbtiles file:");
            } else {
                ui.label(
                    "A tile URL template, a folder of {z}/{x}/{y} tiles, or an .mbtiles file:",
                );
            }
            ui.weak("https://tiles.example.org/{z}/{x}/{y}.png   ·   /data/site_tiles   ·   /data/site.mbtiles");
            let field = ui.add(
                egui::TextEdit::singleline(&mut self.text)
                    .desired_width(460.0)
                    .hint_text("paste a path or a URL (Ctrl+V)"),
            );
            name_widget(&field, egui::Role::TextInput, name);
            if self.elevation {
                ui.horizontal(|ui| {
                    ui.label("Encoding:");
                    for e in [ElevationEncoding::Terrarium, ElevationEncoding::TerrainRgb] {
                        ui.radio_value(&mut self.encoding, e, e.name());
                    }
                });
            }
            if std::mem::take(&mut self.focus) {
                field.request_focus();
            }
            let entered = field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter));
            ui.horizontal(|ui| {
                    let text = self.text.trim();
                    if (ui
                        .add_enabled(!text.is_empty(), egui::Button::new("Use"))
                        .clicked()
                        || entered)
                        && !text.is_empty()
                    {
                        chosen = Some(cleaned(text));
                    }
                    let free = self.browsing.is_none();
                    if ui
                        .add_enabled(free, egui::Button::new("Browse .mbtiles…"))
                        .on_hover_text("An MBTiles file (SQLite) of raster tiles")
                        .clicked()
                    {
                        self.browsing = Some(Chooser::open(
                            Request::new("Choose an .mbtiles file", Pick::OpenFile)
                                .filter("MBTiles", &["mbtiles"])
                                .starting_in(self.typed_folder()),
                            ctx,
                        ));
                    }
                    if self.elevation
                        && ui
                            .button("No layer")
                            .on_hover_text("Stop using an elevation layer for this site")
                            .clicked()
                    {
                        self.removed = true;
                    }
                    if ui
                        .add_enabled(free, egui::Button::new("Browse folder…"))
                        .on_hover_text("A folder of {z}/{x}/{y} tiles: choose the folder that holds the zoom folders")
                        .clicked()
                    {
                        self.browsing = Some(Chooser::open(
                            Request::new("Choose a folder of tiles", Pick::Folder)
                                .starting_in(self.typed_folder()),
                            ctx,
                        ));
                    }
                });
            super::sentence_row(ui, self.error.as_deref(), 460.0);
        });
        self.open = open && !self.removed;
        chosen.and_then(|text: String| self.take(&text))
    }

    /// The source `text` names, closing the dialog; or the sentence why not, kept open.
    fn take(&mut self, text: &str) -> Option<TileSource> {
        // A relative path is the working folder's: made whole now, so that the project
        // (saved elsewhere, or autosaved) finds the same tiles again.
        let whole = if TileSource::is_url(text) {
            text.to_string()
        } else {
            std::path::absolute(text).map_or(text.to_string(), |p| p.display().to_string())
        };
        match TileSource::from_text(&whole, self.what()) {
            Ok(s) => {
                self.error = None;
                self.open = false;
                Some(s)
            }
            Err(e) => {
                self.error = Some(e);
                self.open = true;
                self.focus = true;
                None
            }
        }
    }

    /// Where *Browse…* starts: the folder of what is typed, if it is one.
    fn typed_folder(&self) -> Option<std::path::PathBuf> {
        let p = std::path::Path::new(self.text.trim());
        if p.is_dir() {
            p.parent().map(std::path::Path::to_path_buf)
        } else {
            p.parent()
                .filter(|d| d.is_dir())
                .map(std::path::Path::to_path_buf)
        }
    }
}

/// A path or URL as pasted: surrounding quotes gone, a `file://` URI (what file managers
/// copy) made a path, `%20` and the like decoded in it.
pub fn cleaned(text: &str) -> String {
    let t = text.trim().trim_matches(|c| c == '"' || c == '\'');
    let Some(rest) = t.strip_prefix("file://") else {
        return t.to_string();
    };
    let bytes = rest.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        let hex = |b: u8| (b as char).to_digit(16);
        if bytes[i] == b'%'
            && let (Some(h), Some(l)) = (
                bytes.get(i + 1).copied().and_then(hex),
                bytes.get(i + 2).copied().and_then(hex),
            )
        {
            out.push((h * 16 + l) as u8);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8_lossy(&out).into_owned()
}

#[cfg(test)]
mod tests {
    use super::cleaned;

    #[test]
    fn pasted_paths_are_cleaned() {
        assert_eq!(cleaned("  '/data/site tiles'  "), "/data/site tiles");
        assert_eq!(cleaned("\"/a/b.mbtiles\""), "/a/b.mbtiles");
        assert_eq!(
            cleaned("file:///home/me/My%20Tiles/site.mbtiles"),
            "/home/me/My Tiles/site.mbtiles"
        );
        assert_eq!(cleaned("file:///x/%zz"), "/x/%zz");
        assert_eq!(
            cleaned("https://t.example.org/{z}/{x}/{y}.png"),
            "https://t.example.org/{z}/{x}/{y}.png"
        );
    }
}
