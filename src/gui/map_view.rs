//! The basemap: tiles from the chosen source (loaded and decoded on tiepoint-tiles' workers,
//! kept as an LRU of textures), pan and zoom, the scale bar and the cursor's position, and
//! the overlays — reference markers (draggable), residual arrows, the sensor with its heading
//! and zone rings, the pending click, and the current frame's cloud drawn top-down through the
//! live fit.

use std::collections::HashMap;
use std::sync::Arc;

use eframe::egui::{self, Color32, Pos2, Rect, Sense, Stroke, Vec2};
use nalgebra::{Matrix4, Vector3, Vector4};
use tiepoint_pick::PackedPoints;

use super::map_tools::SourceDialog;
use super::waker;
use tiepoint_render::ColourMode;
use tiepoint_render::colour;
use tiepoint_tiles::{
    Bounds, Coverage, DiskCache, LoaderOptions, MapCamera, TileId, TileLoader, TilePlan,
    TileSource, TileState, open_reader, plan, scale_bar,
};
use tiepoint_workflow::jobs::Job;

/// Textures kept at most, whatever their size; each 256 × 256 tile is 256 KiB.
pub const MAX_TEXTURES: usize = 320;
/// Tile textures kept at most, bytes (RGBA8, on the GPU, or in memory on a software
/// adapter): the tiles used longest ago go first. 80 MiB is 320 standard 256 px tiles or 80
/// of the 512 px tiles some servers send — more than a 4K map view shows at once with its
/// stand-in ancestors. Tiles drawn in the current frame are never evicted.
pub const MAX_TILE_BYTES: usize = 80 << 20;
/// Points of the cloud drawn on the map at most (every k-th point beyond).
const MAX_MAP_POINTS: usize = 80_000;
const ZONE_RADII_M: [f64; 2] = [
    tiepoint_core::quality::NEAR_ZONE_M,
    tiepoint_core::quality::FAR_ZONE_M,
];

/// What a marker on the map stands for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MarkerId {
    /// A pair of the active sensor (its index): selectable and draggable.
    Pair(usize),
    /// Where the pending cloud pick lands under the fit.
    CloudPick,
    /// A surveyed point not yet paired (its index in the survey).
    Survey(usize),
    /// An image pair *Align to the map* proposes (its index), not yet accepted.
    Proposed(usize),
}

impl MarkerId {
    /// The pair's index, for markers that are pairs.
    pub fn pair(self) -> Option<usize> {
        match self {
            Self::Pair(i) => Some(i),
            _ => None,
        }
    }
}

/// A reference drawn on the map.
pub struct MapMarker {
    pub id: MarkerId,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub label: String,
    pub colour: Color32,
    pub selected: bool,
    /// Where the pair's LiDAR point lands under the current fit.
    pub predicted: Option<(f64, f64)>,
}

/// The fit, as the map needs it.
#[derive(Clone)]
pub struct Georef {
    pub sensor: (f64, f64),
    /// Compass bearing of the LiDAR's +x axis, degrees.
    pub heading_deg: f64,
    /// ENU (about `frame_origin`) from LiDAR.
    pub enu_from_lidar: Matrix4<f64>,
    pub frame_origin: (f64, f64),
    /// Changes whenever the fit does.
    pub generation: u64,
}

pub enum MapEvent {
    /// A pair's marker was clicked.
    Selected(usize),
    Clicked {
        lat_deg: f64,
        lon_deg: f64,
    },
    MarkerMoved {
        index: usize,
        lat_deg: f64,
        lon_deg: f64,
    },
}

/// The presets offered besides the project's own source.
pub fn presets() -> Vec<TileSource> {
    vec![
        TileSource::openstreetmap(),
        TileSource::esri_world_imagery(),
    ]
}

/// (points generation, fit generation): what the cached ENU cloud was made from.
type CloudKey = (u64, u64);

/// A point of the map's overlay: ENU metres, intensity, and its own colour (RGB8).
#[derive(Clone, Copy)]
struct MapPoint {
    enu: [f32; 3],
    intensity: f32,
    rgb: [u8; 3],
    /// The packed attribute word (ring, return, sensor).
    attributes: u32,
    /// Distance from its sensor, m.
    range_m: f32,
}

pub struct MapView {
    pub camera: MapCamera,
    source: Option<TileSource>,
    loader: Option<TileLoader>,
    pub error: Option<String>,
    textures: HashMap<TileId, (egui::TextureHandle, u64)>,
    /// Bytes of the textures in `textures` (RGBA8).
    texture_bytes: usize,
    frame: u64,
    pub show_cloud: bool,
    /// How the cloud on the map is coloured: the 3-D view's modes.
    pub cloud_colour: ColourMode,
    pub cloud_opacity: f32,
    pub show_rings: bool,
    pub show_residuals: bool,
    pub residual_scale: f64,
    /// The pending reference half of a pair, drawn as a white cross (set from the session's
    /// pairing before each frame; the map only reports clicks).
    pub pending: Option<(f64, f64)>,
    /// Remote sources the user accepted the terms of.
    pub accepted_terms: Vec<String>,
    /// The *Other source…* dialog: a URL template, a tile folder or an .mbtiles file.
    pub source_dialog: SourceDialog,
    /// The one line shown when a remote basemap answers none of the tiles in view.
    pub offline: Option<String>,
    /// The elevation layer's dialog, and the layer chosen in it (taken by the window).
    pub elevation_dialog: SourceDialog,
    /// `Some(None)`: the layer was removed.
    pub elevation_chosen: Option<Option<tiepoint_tiles::ElevationSource>>,
    dragging: Option<usize>,
    /// Zoom levels and attribution an MBTiles file states in its metadata.
    mbtiles_info: Option<tiepoint_tiles::readers::MbtilesInfo>,
    /// What the source holds (zooms, area): the file's or folder's own, else its settings.
    coverage: Coverage,
    /// What the source holds, being found on a worker (a folder is listed, a file queried).
    coverage_job: Option<Job<Coverage>>,
    /// Show the source's area once it is known (the user chose the source, or a project
    /// opened with no view of its own), unless the view already looks into it by then.
    frame_extent: bool,
    /// The place *Go to…* went to, marked with a ring.
    place: Option<(f64, f64)>,
    /// The cloud in ENU (decimated), keyed by (points generation, fit generation).
    cloud: Option<(CloudKey, Arc<Vec<MapPoint>>)>,
    /// What the colouring was chosen for, by what the cloud has: (RGB, intensity flat). It is
    /// chosen again only when that changes (a new kind of cloud), not every frame played.
    colour_for: Option<(bool, bool)>,
    cursor: Option<(f64, f64)>,
    centred: bool,
    last_rect: Option<Rect>,
}

impl MapView {
    pub fn new() -> Self {
        Self {
            camera: MapCamera::looking_at(0.0, 0.0, 2.0, [400.0, 400.0]),
            source: None,
            loader: None,
            error: None,
            textures: HashMap::new(),
            texture_bytes: 0,
            frame: 0,
            show_cloud: true,
            cloud_colour: ColourMode::Height,
            cloud_opacity: 0.8,
            show_rings: true,
            show_residuals: true,
            residual_scale: 10.0,
            pending: None,
            accepted_terms: Vec::new(),
            source_dialog: SourceDialog::default(),
            offline: None,
            elevation_dialog: SourceDialog::for_elevation(),
            elevation_chosen: None,
            dragging: None,
            mbtiles_info: None,
            coverage: Coverage::default(),
            coverage_job: None,
            frame_extent: false,
            place: None,
            cloud: None,
            colour_for: None,
            cursor: None,
            centred: false,
            last_rect: None,
        }
    }

    pub fn source(&self) -> Option<&TileSource> {
        self.source.as_ref()
    }

    /// Switches to `source` (paths resolved); the old tiles go. The view stays (a project
    /// reopened keeps where it looked); [`Self::choose_source`] also goes to its area.
    pub fn set_source(&mut self, source: TileSource, ctx: &egui::Context) {
        let cache_root = source.is_remote().then(DiskCache::default_root).flatten();
        self.open_source(source, ctx, cache_root);
    }

    /// The user chose `source`: as [`Self::set_source`], and the map goes to the source's
    /// area as soon as that is known, unless it already looks into it.
    pub fn choose_source(&mut self, source: TileSource, ctx: &egui::Context) {
        self.set_source(source, ctx);
        self.frame_extent = true;
    }

    /// Goes to the source's area once it is known, unless something else (a fit, the
    /// user) chooses the view first.
    pub fn frame_extent_when_known(&mut self) {
        self.frame_extent = true;
    }

    fn open_source(
        &mut self,
        source: TileSource,
        ctx: &egui::Context,
        cache_root: Option<std::path::PathBuf>,
    ) {
        self.textures.clear();
        self.texture_bytes = 0;
        self.loader = None;
        self.error = None;
        self.offline = None;
        self.frame_extent = false;
        self.mbtiles_info = None;
        let reader = match &source {
            TileSource::Mbtiles { path, .. } => tiepoint_tiles::readers::MbtilesReader::open(path)
                .map(|r| {
                    self.mbtiles_info = Some(r.info.clone());
                    Box::new(r) as Box<dyn tiepoint_tiles::TileReader>
                }),
            other => open_reader(other),
        };
        // Until the worker says what the source holds, its settings' word stands.
        self.coverage = source.declared_coverage();
        let of = source.clone();
        self.coverage_job = Some(Job::spawn(
            "finding the map's area",
            waker(ctx),
            move |_| Ok(tiepoint_tiles::readers::coverage_of(&of)),
        ));
        match reader {
            Ok(reader) => {
                let cache = cache_root.map(|root| {
                    trim_cache_once(&root);
                    DiskCache::new(&root, &source)
                });
                let ctx = ctx.clone();
                self.loader = Some(TileLoader::new(
                    reader,
                    LoaderOptions {
                        cache,
                        ..LoaderOptions::default()
                    },
                    Box::new(move || ctx.request_repaint()),
                ));
            }
            Err(e) => self.error = Some(format!("{e}.")),
        }
        self.source = Some(source);
    }

    /// Takes the source's coverage when the worker has it, and goes to its area if asked.
    fn poll_coverage(&mut self) {
        let Some(job) = &mut self.coverage_job else {
            return;
        };
        let Some(found) = job.poll() else {
            return;
        };
        self.coverage_job = None;
        if let Ok(c) = found {
            self.coverage = c;
        }
        if std::mem::take(&mut self.frame_extent)
            && let Some(b) = self.coverage.bounds
        {
            let (lat, lon) = self.camera.centre_lat_lon();
            let (lo, _) = self.coverage.zoom_range();
            let looks_into = b.contains(lat, lon) && self.camera.zoom + 2.0 >= f64::from(lo);
            if !looks_into && let Some(c) = self.coverage.camera(self.camera.size) {
                // Not the user's choice of view: a later fit may still centre on its sensor.
                self.camera = c;
            }
        }
    }

    /// Whether the worker still looks for what the source holds (tests).
    #[cfg(test)]
    pub fn finding_coverage(&self) -> bool {
        self.coverage_job.is_some()
    }

    /// The map's area in the window (as last drawn).
    #[cfg(test)]
    pub fn rect(&self) -> Option<Rect> {
        self.last_rect
    }

    /// Where (lat, lon) appears in the window (as last drawn).
    #[cfg(test)]
    pub fn screen_of(&self, lat_deg: f64, lon_deg: f64) -> Option<Pos2> {
        let rect = self.last_rect?;
        let p = self.camera.to_screen(lat_deg, lon_deg);
        Some(rect.min + Vec2::new(p[0] as f32, p[1] as f32))
    }

    /// (tile textures kept, their bytes, tiles the loader tracks): what the memory test
    /// watches.
    #[cfg(test)]
    pub fn tile_counts(&self) -> (usize, usize, usize) {
        (
            self.textures.len(),
            self.texture_bytes,
            self.loader.as_ref().map_or(0, TileLoader::tracked),
        )
    }

    /// Requests waiting for the loader's workers (tests).
    #[cfg(test)]
    pub fn tiles_queued(&self) -> usize {
        self.loader.as_ref().map_or(0, TileLoader::queued)
    }

    /// (lat, lon) under the cursor.
    pub fn cursor(&self) -> Option<(f64, f64)> {
        self.cursor
    }

    /// A sentence for the user while tiles do come (a source refused while another shows:
    /// its terms not accepted). Without tiles the map itself says why, in its middle.
    pub fn notice(&self) -> Option<&str> {
        self.loader.as_ref().and(self.error.as_deref())
    }

    /// Tiles still loading.
    pub fn tiles_loading(&self) -> usize {
        self.loader.as_ref().map_or(0, TileLoader::loading)
    }

    /// Centres on a place the first time there is one (the sensor, or the first reference),
    /// unless the user chose the view already (moved the map, went to a place): the first
    /// pair of a new site must not move the map the user just clicked on.
    pub fn centre_once(&mut self, lat_deg: f64, lon_deg: f64) {
        if !self.centred {
            self.frame_extent = false;
            self.centred = true;
            self.camera = MapCamera::looking_at(lat_deg, lon_deg, 19.5, self.camera.size);
        }
    }

    /// *Go to…*: centres on the place, marked, at street level (or deeper if already).
    pub fn go_to(&mut self, lat_deg: f64, lon_deg: f64) {
        let z = self.camera.zoom.max(18.0);
        self.camera = MapCamera::looking_at(lat_deg, lon_deg, z, self.camera.size);
        self.user_chose_view();
        self.place = Some((lat_deg, lon_deg));
    }

    /// The view a project was saved with.
    pub fn restore_view(&mut self, lat_deg: f64, lon_deg: f64, zoom: f64) {
        self.camera = MapCamera::looking_at(lat_deg, lon_deg, zoom, self.camera.size);
        self.user_chose_view();
    }

    /// The user (or a command of theirs) chose what the map shows: nothing moves it for
    /// them from now on.
    fn user_chose_view(&mut self) {
        self.centred = true;
        self.frame_extent = false;
    }

    pub fn centre_on(&mut self, lat_deg: f64, lon_deg: f64) {
        self.frame_extent = false;
        let z = self.camera.zoom;
        self.camera = MapCamera::looking_at(lat_deg, lon_deg, z, self.camera.size);
    }

    /// The area the source covers, if it says.
    pub fn extent(&self) -> Option<Bounds> {
        self.coverage.bounds
    }

    /// Shows the whole of the source's area; false when its area is unknown (a tile server
    /// that declares none).
    pub fn zoom_to_extent(&mut self) -> bool {
        match self.coverage.camera(self.camera.size) {
            Some(c) => {
                self.camera = c;
                self.user_chose_view();
                true
            }
            None => false,
        }
    }

    /// Shows all of `places` (lat, lon) with a margin: one place at zoom 19, several not
    /// deeper than zoom 20.
    pub fn zoom_to(&mut self, places: &[(f64, f64)]) {
        let Some(&(lat0, lon0)) = places.first() else {
            return;
        };
        let (mut south, mut north, mut west, mut east) = (lat0, lat0, lon0, lon0);
        for &(lat, lon) in places {
            (south, north) = (south.min(lat), north.max(lat));
            (west, east) = (west.min(lon), east.max(lon));
        }
        // A margin of a sixth of the span each side (~1 m at least: one place is an area),
        // so no marker sits under the map's corner badges.
        let pad_lat = ((north - south) / 6.0).max(1e-5);
        let pad_lon = ((east - west) / 6.0).max(1e-5);
        let area = Coverage {
            zooms: Some((0, 18)),
            bounds: Bounds::new(
                (west - pad_lon).max(-180.0),
                (south - pad_lat).max(-90.0),
                (east + pad_lon).min(180.0),
                (north + pad_lat).min(90.0),
            ),
        };
        if let Some(mut c) = area.camera(self.camera.size) {
            c.zoom = c.zoom.min(if places.len() == 1 { 19.0 } else { 20.0 });
            self.camera = c;
            self.user_chose_view();
        }
    }

    pub fn attribution(&self) -> String {
        match &self.source {
            Some(TileSource::Xyz { attribution, .. })
            | Some(TileSource::Folder { attribution, .. }) => attribution.clone(),
            Some(TileSource::Mbtiles { name, .. }) => self
                .mbtiles_info
                .as_ref()
                .and_then(|i| i.attribution.clone())
                .unwrap_or_else(|| name.clone()),
            None => String::new(),
        }
    }

    /// Source choice, overlay toggles, opacity. Returns the source the user chose, if any.
    pub fn toolbar_ui(
        &mut self,
        ui: &mut egui::Ui,
        project_source: Option<&TileSource>,
    ) -> Option<TileSource> {
        let mut picked = None;
        ui.horizontal_wrapped(|ui| {
            let current = self
                .source
                .as_ref()
                .map_or("none".to_string(), |s| s.name().to_string());
            let mut chosen = None;
            // A fixed width (the name cut with "…"): a long file name must not push the
            // toolbar's other controls along.
            let shown: String = if current.chars().count() > 22 {
                current.chars().take(21).collect::<String>() + "…"
            } else {
                current.clone()
            };
            let combo = egui::ComboBox::from_id_salt("basemap")
                .width(190.0)
                .selected_text(format!("Map: {shown}"))
                .show_ui(ui, |ui| {
                    if let Some(p) = project_source
                        && ui
                            .selectable_label(
                                self.source.as_ref() == Some(p),
                                format!("{} (project)", p.name()),
                            )
                            .clicked()
                    {
                        chosen = Some(p.clone());
                    }
                    for p in presets() {
                        let label = format!("{} (online)", p.name());
                        if ui
                            .selectable_label(self.source.as_ref() == Some(&p), label)
                            .clicked()
                        {
                            chosen = Some(p);
                        }
                    }
                });
            super::name_widget(&combo.response, egui::Role::ComboBox, "map source");
            if let Some(TileSource::Xyz {
                terms: Some(t),
                name,
                ..
            }) = &chosen
                && name != "OpenStreetMap"
                && !self.accepted_terms.contains(name)
            {
                // Opt-in: the first choice only shows the terms.
                self.error = Some(format!(
                    "{name}: {t}. Tick \u{201c}accept imagery terms\u{201d} and choose it again to use it."
                ));
                chosen = None;
            }
            if let Some(s) = chosen {
                self.choose_source(s.clone(), ui.ctx());
                picked = Some(s);
            }
            if let Some(TileSource::Xyz { name, .. }) = presets().get(1) {
                let mut accepted = self.accepted_terms.contains(name);
                if ui
                    .checkbox(&mut accepted, "accept imagery terms")
                    .on_hover_text("Esri World Imagery may be used only under Esri's terms")
                    .changed()
                {
                    if accepted {
                        self.accepted_terms.push(name.clone());
                    } else {
                        self.accepted_terms.retain(|n| n != name);
                    }
                }
            }
            if ui
                .button("Other source…")
                .on_hover_text("A tile URL template, a folder of tiles or an .mbtiles file")
                .clicked()
            {
                self.source_dialog.show();
            }
            if let Some(s) = self.source_dialog.ui(ui.ctx()) {
                self.choose_source(s.clone(), ui.ctx());
                picked = Some(s);
            }
            if let Some(source) = self.elevation_dialog.ui(ui.ctx()) {
                self.elevation_chosen = Some(Some(tiepoint_tiles::ElevationSource {
                    source,
                    encoding: self.elevation_dialog.encoding,
                }));
            }
            if std::mem::take(&mut self.elevation_dialog.removed) {
                self.elevation_chosen = Some(None);
            }
            ui.checkbox(&mut self.show_cloud, "cloud");
            let combo = egui::ComboBox::from_id_salt("map cloud colour")
                .width(110.0)
                .selected_text(format!("by {}", self.cloud_colour.name()))
                .show_ui(ui, |ui| {
                    for c in ColourMode::ALL {
                        ui.selectable_value(&mut self.cloud_colour, c, c.name());
                    }
                });
            super::name_widget(
                &combo.response,
                egui::Role::ComboBox,
                "cloud colour on the map",
            );
            // One widget (no `.text`, which makes a group that a wrapping row cannot break).
            ui.label("opacity");
            let opacity = ui.add(egui::Slider::new(&mut self.cloud_opacity, 0.0..=1.0));
            super::name_widget(&opacity, egui::Role::Slider, "cloud opacity");
            opacity.on_hover_text("Opacity of the cloud drawn on the map");
            ui.checkbox(&mut self.show_rings, "zones");
            ui.checkbox(&mut self.show_residuals, "residuals");
            ui.add(
                egui::DragValue::new(&mut self.residual_scale)
                    .range(1.0..=500.0)
                    .prefix("×"),
            )
            .on_hover_text("Residual arrows are drawn this many times their length");
        });
        picked
    }

    /// The map. `cloud`: the shown points with their generation.
    pub fn map_ui(
        &mut self,
        ui: &mut egui::Ui,
        markers: &[MapMarker],
        georef: Option<&Georef>,
        cloud: Option<(u64, &Arc<PackedPoints>)>,
    ) -> Vec<MapEvent> {
        let mut events = Vec::new();
        let size = ui.available_size().max(Vec2::new(64.0, 64.0));
        let (rect, response) = ui.allocate_exact_size(size, Sense::click_and_drag());
        self.camera.size = [f64::from(rect.width()), f64::from(rect.height())];
        self.poll_coverage();
        let before = self.camera;
        self.last_rect = Some(rect);
        self.frame += 1;
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 0.0, Color32::from_gray(28));
        let to_screen = |cam: &MapCamera, lat: f64, lon: f64| -> Pos2 {
            let p = cam.to_screen(lat, lon);
            rect.min + Vec2::new(p[0] as f32, p[1] as f32)
        };

        // Input: drag a marker or the map, wheel zoom at the cursor, keys, clicks.
        let pointer = response.hover_pos();
        if response.drag_started_by(egui::PointerButton::Primary)
            && let Some(p) = response.interact_pointer_pos()
        {
            // Only pairs' references move: the pick and the survey are not the user's edits.
            self.dragging = markers
                .iter()
                .filter(|m| to_screen(&self.camera, m.lat_deg, m.lon_deg).distance(p) < 9.0)
                .find_map(|m| m.id.pair());
        }
        if response.dragged() {
            match (self.dragging, response.interact_pointer_pos()) {
                (Some(index), Some(p)) => {
                    let (lat, lon) = self
                        .camera
                        .to_lat_lon(f64::from(p.x - rect.min.x), f64::from(p.y - rect.min.y));
                    events.push(MapEvent::MarkerMoved {
                        index,
                        lat_deg: lat,
                        lon_deg: lon,
                    });
                }
                _ => {
                    let d = response.drag_delta();
                    self.camera.pan(f64::from(d.x), f64::from(d.y));
                }
            }
        }
        if response.drag_stopped() {
            self.dragging = None;
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y + i.zoom_delta().ln() * 200.0);
            if scroll.abs() > 0.0 {
                let a = pointer.map_or(
                    [self.camera.size[0] / 2.0, self.camera.size[1] / 2.0],
                    |p| [f64::from(p.x - rect.min.x), f64::from(p.y - rect.min.y)],
                );
                self.camera.zoom_by(f64::from(scroll) * 0.004, a);
            }
            let typing = super::keys_taken(ui.ctx());
            ui.input(|i| {
                if typing {
                    return;
                }
                let step = 60.0;
                for (k, dx, dy) in [
                    (egui::Key::ArrowLeft, step, 0.0),
                    (egui::Key::ArrowRight, -step, 0.0),
                    (egui::Key::ArrowUp, 0.0, step),
                    (egui::Key::ArrowDown, 0.0, -step),
                ] {
                    if i.key_pressed(k) {
                        self.camera.pan(dx, dy);
                    }
                }
                let centre = [self.camera.size[0] / 2.0, self.camera.size[1] / 2.0];
                if i.key_pressed(egui::Key::Plus) || i.key_pressed(egui::Key::Equals) {
                    self.camera.zoom_by(1.0, centre);
                }
                if i.key_pressed(egui::Key::Minus) {
                    self.camera.zoom_by(-1.0, centre);
                }
            });
            if response.double_clicked()
                && let Some(p) = pointer
            {
                self.camera.zoom_by(
                    1.0,
                    [f64::from(p.x - rect.min.x), f64::from(p.y - rect.min.y)],
                );
            }
        }
        let on_marker = |p: Pos2| {
            markers
                .iter()
                .filter(|m| to_screen(&self.camera, m.lat_deg, m.lon_deg).distance(p) < 9.0)
                .find_map(|m| m.id.pair())
        };
        if response.clicked()
            && let Some(p) = response.interact_pointer_pos()
            && let Some(i) = on_marker(p)
        {
            events.push(MapEvent::Selected(i));
        } else if response.clicked()
            && let Some(p) = response.interact_pointer_pos()
        {
            let (lat, lon) = self
                .camera
                .to_lat_lon(f64::from(p.x - rect.min.x), f64::from(p.y - rect.min.y));
            events.push(MapEvent::Clicked {
                lat_deg: lat,
                lon_deg: lon,
            });
        }
        // Panned, zoomed (wheel, keys, double-click, pinch) or clicked on: the user works
        // here, and no first fit or late source area moves the map for them.
        if self.camera != before || events.iter().any(|e| matches!(e, MapEvent::Clicked { .. })) {
            self.user_chose_view();
        }
        self.cursor = pointer.map(|p| {
            self.camera
                .to_lat_lon(f64::from(p.x - rect.min.x), f64::from(p.y - rect.min.y))
        });

        self.tiles_ui(ui.ctx(), &painter, rect);
        if let (true, Some(g), Some((generation, points))) = (self.show_cloud, georef, cloud) {
            self.cloud_ui(&painter, rect, g, generation, points);
        }
        if let (true, Some(g)) = (self.show_rings, georef) {
            self.sensor_ui(&painter, rect, g);
        }
        self.markers_ui(&painter, rect, markers);
        if let Some((lat, lon)) = self.place {
            let p = to_screen(&self.camera, lat, lon);
            let orange = Color32::from_rgb(255, 160, 40);
            painter.circle_stroke(p, 7.0, Stroke::new(2.0, orange));
            painter.text(
                p + Vec2::new(10.0, -10.0),
                egui::Align2::LEFT_BOTTOM,
                "Go to",
                egui::FontId::proportional(11.0),
                orange,
            );
        }
        if let Some((lat, lon)) = self.pending {
            let p = to_screen(&self.camera, lat, lon);
            let s = Stroke::new(2.0, Color32::WHITE);
            painter.line_segment([p - Vec2::new(9.0, 0.0), p + Vec2::new(9.0, 0.0)], s);
            painter.line_segment([p - Vec2::new(0.0, 9.0), p + Vec2::new(0.0, 9.0)], s);
        }
        self.furniture_ui(&painter, rect);
        events
    }

    fn tiles_ui(&mut self, ctx: &egui::Context, painter: &egui::Painter, rect: Rect) {
        let Some(loader) = &mut self.loader else {
            let text = self.error.as_deref().map_or_else(
                || "No map source: choose one above.".to_string(),
                |e| wrap(e, 60),
            );
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                text,
                egui::FontId::proportional(13.0),
                Color32::LIGHT_RED,
            );
            return;
        };
        for (tile, img) in loader.poll() {
            let image = egui::ColorImage::from_rgba_unmultiplied(
                [img.width as usize, img.height as usize],
                &img.rgba,
            );
            let name = format!("tile {}/{}/{}", tile.z, tile.x, tile.y);
            let handle = ctx.load_texture(name, image, egui::TextureOptions::LINEAR);
            self.texture_bytes += texture_bytes(&handle);
            if let Some((old, _)) = self.textures.insert(tile, (handle, self.frame)) {
                self.texture_bytes -= texture_bytes(&old);
            }
        }
        // The tiles in view and in the source's area, never more than the screen holds (a
        // world view of a site's orthophoto from z 14 would be 10⁸ specks): beyond that, a
        // sentence instead of requests.
        let tiles = match plan(&self.camera, &self.coverage) {
            TilePlan::Draw { tiles, .. } => tiles,
            other => {
                let text = match other {
                    TilePlan::TooFarOut { min_zoom } => format!(
                        "This basemap starts at zoom {min_zoom}: zoom in, or use Map > Zoom to the map's area."
                    ),
                    _ => "This basemap has no tiles here: Map > Zoom to the map's area shows where it has.".into(),
                };
                painter.text(
                    rect.center(),
                    egui::Align2::CENTER_CENTER,
                    text,
                    egui::FontId::proportional(13.0),
                    Color32::LIGHT_GRAY,
                );
                Vec::new()
            }
        };
        let font = egui::FontId::proportional(11.0);
        loader.begin_frame();
        // Tiles drawn (or stood in for) and the failures' sentences, drawn after the loop:
        // a server that answers none of them is one line, not a sentence per tile.
        let mut any_drawn = false;
        let mut failures: Vec<(Pos2, String, bool)> = Vec::new();
        for tile in tiles {
            let r = self.camera.tile_rect(tile);
            let screen = Rect::from_min_max(
                rect.min + Vec2::new(r[0] as f32, r[1] as f32),
                rect.min + Vec2::new(r[2] as f32, r[3] as f32),
            );
            let state = loader.request(tile);
            if let Some((tex, used)) = self.textures.get_mut(&tile) {
                *used = self.frame;
                any_drawn = true;
                painter.image(
                    tex.id(),
                    screen,
                    Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)),
                    Color32::WHITE,
                );
                continue;
            }
            // While it loads, an ancestor's part of the tile stands in.
            let mut drawn = false;
            for up in 1..=4u8 {
                if up > tile.z {
                    break;
                }
                let a = TileId {
                    z: tile.z - up,
                    x: tile.x >> up,
                    y: tile.y >> up,
                };
                if let Some((tex, used)) = self.textures.get_mut(&a) {
                    *used = self.frame;
                    let n = f32::from(1u16 << up);
                    let (u, v) = (
                        (tile.x - (a.x << up)) as f32 / n,
                        (tile.y - (a.y << up)) as f32 / n,
                    );
                    let uv =
                        Rect::from_min_max(Pos2::new(u, v), Pos2::new(u + 1.0 / n, v + 1.0 / n));
                    painter.image(tex.id(), screen, uv, Color32::WHITE);
                    drawn = true;
                    any_drawn = true;
                    break;
                }
            }
            if !drawn {
                painter.rect_stroke(
                    screen.shrink(1.0),
                    0.0,
                    Stroke::new(1.0, Color32::from_gray(50)),
                    egui::StrokeKind::Inside,
                );
                let (text, failed) = match state {
                    TileState::Loading => (String::new(), false),
                    TileState::Missing => ("no tile here".into(), false),
                    TileState::Failed { error, retry_in } => (
                        match retry_in {
                            Some(d) => {
                                format!("{error}; retrying in {:.0} s", d.as_secs_f64().ceil())
                            }
                            None => error,
                        },
                        true,
                    ),
                    TileState::Ready => (String::new(), false),
                };
                if !text.is_empty() {
                    failures.push((screen.center(), text, failed));
                }
            }
        }
        let remote = self.source.as_ref().is_some_and(TileSource::is_remote);
        let unreachable =
            remote && !any_drawn && !failures.is_empty() && failures.iter().all(|f| f.2);
        self.offline = unreachable.then(|| {
            format!(
                "{} cannot be reached (this machine may be offline). Choose a tile folder or an .mbtiles file with Other source…, or wait: tiles are tried again.",
                self.source.as_ref().map_or("The basemap", TileSource::name)
            )
        });
        if let Some(line) = &self.offline {
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                wrap(line, 70),
                egui::FontId::proportional(13.0),
                Color32::LIGHT_RED,
            );
        } else {
            for (at, text, _) in failures {
                painter.text(
                    at,
                    egui::Align2::CENTER_CENTER,
                    wrap(&text, 40),
                    font.clone(),
                    Color32::from_gray(150),
                );
            }
        }
        // Only this frame's tiles stay queued.
        loader.end_frame();
        // The LRU: drop the longest unused textures, and the loader's memory of them, until
        // both budgets hold (what this frame drew stays).
        let over = |count: usize, bytes: usize| count > MAX_TEXTURES || bytes > MAX_TILE_BYTES;
        if over(self.textures.len(), self.texture_bytes) {
            let mut by_age: Vec<(u64, TileId, usize)> = self
                .textures
                .iter()
                .map(|(t, (h, u))| (*u, *t, texture_bytes(h)))
                .collect();
            by_age.sort_unstable_by_key(|&(u, _, _)| u);
            for (used, t, bytes) in by_age {
                if used == self.frame || !over(self.textures.len(), self.texture_bytes) {
                    break;
                }
                self.textures.remove(&t);
                self.texture_bytes -= bytes;
                loader.forget(t);
            }
        }
    }

    /// Ground metres → screen pixels near the frame origin, north up.
    fn enu_to_screen(&self, rect: Rect, g: &Georef) -> impl Fn(f64, f64) -> Pos2 {
        let o = self.camera.to_screen(g.frame_origin.0, g.frame_origin.1);
        let k = 1.0 / self.camera.metres_per_pixel_at(g.frame_origin.0);
        let min = rect.min;
        move |e: f64, n: f64| min + Vec2::new((o[0] + e * k) as f32, (o[1] - n * k) as f32)
    }

    fn cloud_ui(
        &mut self,
        painter: &egui::Painter,
        rect: Rect,
        g: &Georef,
        generation: u64,
        points: &Arc<PackedPoints>,
    ) {
        let key = (generation, g.generation);
        // A new cloud opens coloured by what it has, as the 3-D view does.
        let has = (
            points.rgb.is_some(),
            points.intensity.max <= points.intensity.min,
        );
        if self.colour_for != Some(has) {
            self.colour_for = Some(has);
            if has.1 {
                self.cloud_colour = if points.rgb.is_some() {
                    ColourMode::Rgb
                } else {
                    ColourMode::Height
                };
            }
        }
        if self.cloud.as_ref().is_none_or(|(k, _)| *k != key) {
            let stride = points.len().div_ceil(MAX_MAP_POINTS).max(1);
            let o = points.origin;
            let enu: Vec<MapPoint> = (0..points.len())
                .step_by(stride)
                .map(|i| {
                    let p = points.points[i];
                    let q = g.enu_from_lidar
                        * Vector4::new(
                            f64::from(p[0]) + o[0],
                            f64::from(p[1]) + o[1],
                            f64::from(p[2]) + o[2],
                            1.0,
                        );
                    let rgb = points.rgb.as_ref().map_or([255; 4], |c| c[i].to_le_bytes());
                    let attributes = p[3].to_bits();
                    // From the first sensor, as the 3-D view's shader measures it.
                    let sensor = points.sensors.first().copied().unwrap_or([0.0; 3]);
                    let range = ((p[0] - sensor[0]).powi(2)
                        + (p[1] - sensor[1]).powi(2)
                        + (p[2] - sensor[2]).powi(2))
                    .sqrt();
                    MapPoint {
                        enu: [q.x as f32, q.y as f32, q.z as f32],
                        intensity: tiepoint_pick::points::intensity_of(attributes),
                        rgb: [rgb[0], rgb[1], rgb[2]],
                        attributes,
                        range_m: range,
                    }
                })
                .collect();
            self.cloud = Some((key, Arc::new(enu)));
        }
        let Some((_, enu)) = &self.cloud else { return };
        let to = self.enu_to_screen(rect, g);
        let mode = self.cloud_colour;
        let range = match mode {
            ColourMode::Height => {
                let ground = (g.enu_from_lidar * Vector4::new(0.0, 0.0, 0.0, 1.0)).z as f32 - 6.0;
                (ground, ground + 8.0)
            }
            ColourMode::Distance => (0.0, 60.0),
            _ => (points.intensity.min, points.intensity.max.min(100.0)),
        };
        let alpha = (self.cloud_opacity * 255.0) as u8;
        let half = 1.0;
        let mut mesh = egui::Mesh::default();
        for p in enu.iter() {
            let s = to(f64::from(p.enu[0]), f64::from(p.enu[1]));
            if !rect.contains(s) {
                continue;
            }
            let value = match mode {
                ColourMode::Height => p.enu[2],
                ColourMode::Distance => p.range_m,
                _ => p.intensity,
            };
            let [r, gg, b] = colour::to_bytes(colour::of_point(
                mode,
                p.attributes,
                value,
                range,
                p.rgb,
                [0.9, 0.9, 0.9],
            ));
            let c = Color32::from_rgba_unmultiplied(r, gg, b, alpha);
            mesh.add_colored_rect(Rect::from_center_size(s, Vec2::splat(2.0 * half)), c);
        }
        painter.add(egui::Shape::mesh(mesh));
    }

    fn sensor_ui(&self, painter: &egui::Painter, rect: Rect, g: &Georef) {
        let s = {
            let p = self.camera.to_screen(g.sensor.0, g.sensor.1);
            rect.min + Vec2::new(p[0] as f32, p[1] as f32)
        };
        let k = (1.0 / self.camera.metres_per_pixel_at(g.sensor.0)) as f32;
        let ring = Stroke::new(1.5, Color32::from_rgba_unmultiplied(240, 200, 80, 220));
        for r in ZONE_RADII_M {
            painter.circle_stroke(s, r as f32 * k, ring);
            painter.text(
                s + Vec2::new(1.0, -1.0) * (r as f32 * k * std::f32::consts::FRAC_1_SQRT_2),
                egui::Align2::LEFT_BOTTOM,
                format!("{r} m"),
                egui::FontId::proportional(11.0),
                Color32::from_rgb(240, 200, 80),
            );
        }
        let outer = ZONE_RADII_M[1] as f32 * k * 1.2;
        let quad = Stroke::new(1.0, Color32::from_rgba_unmultiplied(240, 200, 80, 140));
        for d in [
            Vec2::new(0.0, -1.0),
            Vec2::new(1.0, 0.0),
            Vec2::new(0.0, 1.0),
            Vec2::new(-1.0, 0.0),
        ] {
            painter.line_segment([s, s + d * outer], quad);
        }
        // The sensor and its heading (+x of the LiDAR).
        let h = g.heading_deg.to_radians() as f32;
        let dir = Vec2::new(h.sin(), -h.cos());
        painter.arrow(
            s,
            dir * 40.0,
            Stroke::new(2.5, Color32::from_rgb(255, 120, 40)),
        );
        painter.circle_filled(s, 5.0, Color32::from_rgb(255, 120, 40));
        painter.circle_stroke(s, 5.0, Stroke::new(1.0, Color32::BLACK));
    }

    fn markers_ui(&self, painter: &egui::Painter, rect: Rect, markers: &[MapMarker]) {
        let at = |lat: f64, lon: f64| {
            let p = self.camera.to_screen(lat, lon);
            rect.min + Vec2::new(p[0] as f32, p[1] as f32)
        };
        let font = egui::FontId::proportional(12.0);
        for m in markers {
            let p = at(m.lat_deg, m.lon_deg);
            if self.show_residuals
                && let Some((lat, lon)) = m.predicted
            {
                let q = at(lat, lon);
                let v = (q - p) * self.residual_scale as f32;
                if v.length() > 1.0 {
                    painter.arrow(p, v, Stroke::new(2.0, Color32::from_rgb(255, 90, 200)));
                }
            }
            let r = if m.selected { 7.0 } else { 5.0 };
            painter.circle_filled(p, r, m.colour);
            painter.circle_stroke(p, r, Stroke::new(1.5, Color32::BLACK));
            painter.text(
                p + Vec2::new(8.0, -8.0),
                egui::Align2::LEFT_BOTTOM,
                &m.label,
                font.clone(),
                Color32::WHITE,
            );
        }
    }

    /// Scale bar, cursor position, attribution, residual legend.
    fn furniture_ui(&self, painter: &egui::Painter, rect: Rect) {
        let font = egui::FontId::proportional(12.0);
        let shade = Color32::from_black_alpha(170);
        let mpp = self.camera.metres_per_pixel();
        let (m, px) = scale_bar(mpp, 140.0);
        let base = rect.left_bottom() + Vec2::new(12.0, -14.0);
        let bar = Rect::from_min_size(
            base - Vec2::new(4.0, 20.0),
            Vec2::new(px as f32 + 70.0, 26.0),
        );
        painter.rect_filled(bar, 3.0, shade);
        let s = Stroke::new(2.0, Color32::WHITE);
        painter.line_segment([base, base + Vec2::new(px as f32, 0.0)], s);
        painter.line_segment([base, base - Vec2::new(0.0, 6.0)], s);
        painter.line_segment(
            [
                base + Vec2::new(px as f32, 0.0),
                base + Vec2::new(px as f32, -6.0),
            ],
            s,
        );
        let label = if m >= 1000.0 {
            format!("{} km", m / 1000.0)
        } else if m >= 1.0 {
            format!("{m} m")
        } else {
            format!("{} cm", m * 100.0)
        };
        painter.text(
            base + Vec2::new(px as f32 + 6.0, 0.0),
            egui::Align2::LEFT_BOTTOM,
            label,
            font.clone(),
            Color32::WHITE,
        );
        if self.show_residuals {
            // What 10 cm of residual looks like at the current scale.
            let len = (0.1 * self.residual_scale / mpp) as f32;
            if (4.0..300.0).contains(&len) {
                let at = base + Vec2::new(0.0, -30.0);
                painter.rect_filled(
                    Rect::from_min_size(at - Vec2::new(4.0, 14.0), Vec2::new(len + 150.0, 22.0)),
                    3.0,
                    shade,
                );
                painter.arrow(
                    at,
                    Vec2::new(len, 0.0),
                    Stroke::new(2.0, Color32::from_rgb(255, 90, 200)),
                );
                painter.text(
                    at + Vec2::new(len + 6.0, 5.0),
                    egui::Align2::LEFT_BOTTOM,
                    format!("10 cm residual (×{})", self.residual_scale),
                    font.clone(),
                    Color32::WHITE,
                );
            }
        }
        let attribution = self.attribution();
        if !attribution.is_empty() {
            let g = painter.layout_no_wrap(
                attribution,
                egui::FontId::proportional(11.0),
                Color32::WHITE,
            );
            let r = Rect::from_min_size(
                rect.right_bottom() - g.size() - Vec2::new(8.0, 4.0),
                g.size() + Vec2::new(8.0, 4.0),
            );
            painter.rect_filled(r, 2.0, shade);
            painter.galley(r.min + Vec2::new(4.0, 2.0), g, Color32::WHITE);
        }
        let mut top = format!("zoom {:.1}", self.camera.zoom);
        if let Some((lat, lon)) = self.cursor {
            top = format!("{lat:.7}°, {lon:.7}° · {top}");
        }
        let g = painter.layout_no_wrap(top, font, Color32::WHITE);
        let r = Rect::from_min_size(
            rect.left_top() + Vec2::new(6.0, 6.0),
            g.size() + Vec2::new(8.0, 4.0),
        );
        painter.rect_filled(r, 2.0, shade);
        painter.galley(r.min + Vec2::new(4.0, 2.0), g, Color32::WHITE);
    }
}

impl MapCameraExt for MapCamera {
    fn metres_per_pixel_at(&self, lat_deg: f64) -> f64 {
        let (clat, _) = self.centre_lat_lon();
        self.metres_per_pixel() / clat.to_radians().cos() * lat_deg.to_radians().cos()
    }
}

trait MapCameraExt {
    /// Ground metres per pixel at latitude `lat_deg` (Mercator's scale changes with it).
    fn metres_per_pixel_at(&self, lat_deg: f64) -> f64;
}

/// A tile texture's size, bytes (RGBA8).
fn texture_bytes(t: &egui::TextureHandle) -> usize {
    let [w, h] = t.size();
    w * h * 4
}

/// A source from what the user typed or dropped (see [`TileSource::custom`]).
pub fn custom_source(text: &str) -> TileSource {
    TileSource::custom(text)
}

/// Breaks a long sentence into lines of about `width` characters, at spaces (for painter
/// text, which does not wrap by itself). Shared by the map and the 3-D view.
pub(crate) fn wrap(text: &str, width: usize) -> String {
    let mut out = String::new();
    let mut line = 0;
    for word in text.split(' ') {
        if line > 0 && line + word.len() > width {
            out.push('\n');
            line = 0;
        } else if line > 0 {
            out.push(' ');
            line += 1;
        }
        out.push_str(word);
        line += word.len();
    }
    out
}

/// The fit's view for the map: ENU about the fit's frame, sensor, heading.
pub fn georef_of(c: &tiepoint_core::calibrate::Calibration, generation: u64) -> Georef {
    let o = c.frame.origin();
    Georef {
        sensor: (c.sensor.lat_deg, c.sensor.lon_deg),
        heading_deg: c.sensor.heading_deg,
        enu_from_lidar: c.transform.enu_from_lidar,
        frame_origin: (o.lat_deg, o.lon_deg),
        generation,
    }
}

/// Where a LiDAR point lands under the fit, (lat, lon).
pub fn landing(c: &tiepoint_core::calibrate::Calibration, point_in_lidar: [f64; 3]) -> (f64, f64) {
    let g = c.geodetic_from_lidar(&Vector3::from(point_in_lidar));
    (g.lat_deg, g.lon_deg)
}

/// Trims the tile cache to its size limit once per run, on its own thread (a large cache
/// takes a while to list), when the first online source opens.
fn trim_cache_once(root: &std::path::Path) {
    static STARTED: std::sync::Once = std::sync::Once::new();
    let root = root.to_path_buf();
    STARTED.call_once(|| {
        let _ = std::thread::Builder::new()
            .name("tile cache trim".into())
            .spawn(move || {
                match tiepoint_tiles::trim(&root, tiepoint_tiles::cache::DEFAULT_MAX_BYTES) {
                    Ok(r) if r.removed_files > 0 => eprintln!(
                        "tile cache {}: removed {} old files ({:.0} MB), kept {:.0} MB",
                        root.display(),
                        r.removed_files,
                        r.removed_bytes as f64 / 1e6,
                        r.kept_bytes as f64 / 1e6
                    ),
                    Ok(_) => {}
                    Err(e) => eprintln!("tile cache {}: cannot trim: {e}", root.display()),
                }
            });
    });
}

#[cfg(test)]
mod tests {
    use egui_kittest::Harness;
    use tiepoint_tiles::request_budget;

    use super::*;

    fn autzen_mbtiles() -> TileSource {
        let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures/autzen/autzen_ortho_z14-18.mbtiles");
        custom_source(&p.display().to_string())
    }

    /// A source chosen by the user takes the map to its area once known; a first fit then
    /// centres on its sensor — unless the user clicked on the map (or moved it) first: the
    /// first pair of a new site must not move the map the user is pairing on.
    #[test]
    fn the_map_goes_to_a_chosen_source_and_stays_where_the_user_works() {
        let build = || {
            let mut h = Harness::builder()
                .with_size(egui::vec2(1000.0, 700.0))
                .build_ui_state(
                    |ui, map: &mut MapView| {
                        map.map_ui(ui, &[], None, None);
                    },
                    MapView::new(),
                );
            h.step();
            let ctx = h.ctx.clone();
            h.state_mut().choose_source(autzen_mbtiles(), &ctx);
            for _ in 0..200 {
                h.step();
                if !h.state().finding_coverage() {
                    break;
                }
                std::thread::sleep(std::time::Duration::from_millis(5));
            }
            h.step();
            h
        };
        let mut h = build();
        let b = h.state().extent().expect("the file's bounds");
        let (lat, lon) = h.state().camera.centre_lat_lon();
        assert!(b.contains(lat, lon) && h.state().camera.zoom > 14.0);
        // No click yet: a first fit centres on its sensor.
        h.state_mut().centre_once(44.0565, -123.0692);
        assert_eq!(h.state().camera.zoom, 19.5);

        let mut h = build();
        let before = h.state().camera;
        let at = h.state().rect().unwrap().center();
        h.event(egui::Event::PointerMoved(at));
        h.event(egui::Event::PointerButton {
            pos: at,
            button: egui::PointerButton::Primary,
            pressed: true,
            modifiers: egui::Modifiers::NONE,
        });
        h.step();
        h.event(egui::Event::PointerButton {
            pos: at,
            button: egui::PointerButton::Primary,
            pressed: false,
            modifiers: egui::Modifiers::NONE,
        });
        h.step();
        h.state_mut().centre_once(44.0565, -123.0692);
        assert_eq!(h.state().camera, before, "the first fit moved the map");

        // A project reopened keeps its saved view even though its source has an area.
        let mut h = build();
        h.state_mut().restore_view(44.06, -123.07, 20.0);
        let ctx = h.ctx.clone();
        h.state_mut().set_source(autzen_mbtiles(), &ctx);
        h.run_steps(20);
        assert_eq!(h.state().camera.zoom, 20.0);
    }

    /// Whatever the zoom, the place and the source (a site's MBTiles from z14, a tile folder
    /// from z17, a server that declares no area and does not answer), the map never has more
    /// tile requests waiting than its screen's tiles plus a margin, nor asks for more in one
    /// frame; and its textures stay within their budget.
    #[test]
    fn the_loader_never_queues_more_than_the_screen_holds() {
        let fixtures =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/autzen");
        // A port nobody listens on: every request fails (and is retried later).
        let dead = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = dead.local_addr().unwrap().port();
        drop(dead);
        let sources = [
            custom_source(
                &fixtures
                    .join("autzen_ortho_z14-18.mbtiles")
                    .display()
                    .to_string(),
            ),
            custom_source(&fixtures.join("autzen_ortho_xyz").display().to_string()),
            custom_source(&format!("http://127.0.0.1:{port}/{{z}}/{{x}}/{{y}}.png")),
        ];
        let places = [(44.0563, -123.0695), (0.0, 0.0), (70.0, 30.0)];
        for source in sources {
            let mut h = Harness::builder()
                .with_size(egui::vec2(1280.0, 800.0))
                .build_ui_state(
                    |ui, map: &mut MapView| {
                        map.map_ui(ui, &[], None, None);
                    },
                    MapView::new(),
                );
            let ctx = h.ctx.clone();
            // No disk cache: the dead server's failures must not touch the user's.
            h.state_mut().open_source(source.clone(), &ctx, None);
            h.step();
            let budget = request_budget(h.state().camera.size);
            for &(lat, lon) in &places {
                for step in 0..=48 {
                    let zoom = f64::from(step) * 0.5;
                    let size = h.state().camera.size;
                    h.state_mut().camera = MapCamera::looking_at(lat, lon, zoom, size);
                    h.step();
                    let queued = h.state().tiles_queued();
                    assert!(
                        queued <= budget,
                        "{}: {queued} queued at zoom {zoom} over {lat}, {lon} (budget {budget})",
                        source.name()
                    );
                    let (textures, bytes, _) = h.state().tile_counts();
                    assert!(textures <= MAX_TEXTURES && bytes <= MAX_TILE_BYTES);
                }
            }
        }
    }
}
