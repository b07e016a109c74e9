//! The desktop app. Until the calibration workflow lands (issue 7) this is one window on
//! the bundled sample site: the first sensor's frames in the 3-D view (click to pick and
//! snap), its starter pairs fitted live (toggle pairs, switch models, pair a surveyed point
//! with a picked one), the quality analysis and the exports.

mod export_dialog;
mod frames;
mod map_dialog;
mod map_view;
mod point_view;

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use export_dialog::ExportDialog;
use frames::{FrameLoader, FrameRequest};
use map_dialog::MapDialog;
use map_view::{MapEvent, MapMarker, MapView};
use point_view::{Marker, Picked, PointView};
use tiepoint_core::calibration::CalibrationDocument;

use tiepoint_cloud::{CloudSource, OpenOptions, open_path};
use tiepoint_core::calibrate::{CalibrateOptions, Calibration, calibrate};
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::{Pair, read_pairs_csv};

pub fn run() -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default()
            .with_title("tiepoint")
            .with_inner_size([1600.0, 960.0]),
        ..Default::default()
    };
    eframe::run_native(
        "tiepoint",
        options,
        Box::new(|cc| Ok(Box::new(SampleApp::new(find_site(), &cc.egui_ctx)))),
    )
    .map_err(|e| {
        anyhow::anyhow!(
            "cannot open the window: {e}. tiepoint draws with wgpu; without a graphics card it \
             needs Mesa's software Vulkan (Debian: mesa-vulkan-drivers) and a display (or Xvfb)"
        )
    })
}

/// A result line: green when done, red with the sentence when not.
fn status_ui(ui: &mut eframe::egui::Ui, status: &Option<Result<String, String>>) {
    match status {
        Some(Ok(m)) => {
            ui.colored_label(eframe::egui::Color32::LIGHT_GREEN, m);
        }
        Some(Err(m)) => {
            ui.colored_label(eframe::egui::Color32::LIGHT_RED, m);
        }
        None => {}
    }
}

/// A frame's start time: UTC clock time, or µs past the hour when the capture did not say
/// which hour.
fn format_frame_time(t_us: i64, utc: bool) -> String {
    let s = t_us.rem_euclid(86_400_000_000);
    let (h, m, sec) = (
        s / 3_600_000_000,
        s / 60_000_000 % 60,
        (s % 60_000_000) as f64 / 1e6,
    );
    if utc {
        format!("{h:02}:{m:02}:{sec:06.3} UTC")
    } else {
        format!("{m:02}:{sec:06.3} past the hour")
    }
}

/// The project's `basemap` entry: a folder of tiles (`template` = `tiles/{z}/{x}/{y}.jpg`)
/// or a full tile source as tiepoint-tiles writes it.
fn basemap_of(v: &serde_json::Value, dir: &Path) -> Option<tiepoint_tiles::TileSource> {
    use tiepoint_tiles::TileSource;
    if let Ok(s) = serde_json::from_value::<TileSource>(v.clone()) {
        return Some(s.resolved(dir));
    }
    let template = v["template"].as_str()?;
    let folder = template.split("{z}").next()?.trim_end_matches('/');
    let zoom = |k: &str, d: u8| v[k].as_u64().map_or(d, |z| z.min(24) as u8);
    Some(TileSource::Folder {
        name: v["name"].as_str().unwrap_or("Site imagery").to_string(),
        path: dir.join(folder),
        tms: v["tms"].as_bool().unwrap_or(false),
        min_zoom: zoom("min_zoom", 0),
        max_zoom: zoom("max_zoom", 21),
        attribution: v["attribution"].as_str().unwrap_or("").to_string(),
    })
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

struct CaptureSummary {
    name: String,
    text: String,
}

struct SampleApp {
    site: Option<PathBuf>,
    name: String,
    captures: Vec<CaptureSummary>,
    pairs: Vec<Pair>,
    survey: Vec<Pair>,
    model: Model,
    result: Result<Calibration, String>,
    problems: Vec<String>,
    /// The first sensor's capture and its frame count.
    capture: Option<(PathBuf, usize)>,
    export: ExportDialog,
    map: MapDialog,
    report_status: Option<Result<String, String>>,
    /// The quality analysis of the current pairs, redone with every fit.
    quality: Option<tiepoint_core::report::Analysis>,
    view: PointView,
    loader: Option<FrameLoader>,
    /// Shown frame (0-based) and how many are accumulated from it.
    frame: usize,
    accumulate: usize,
    playing: bool,
    /// UI time of the last playback step, seconds.
    last_step: f64,
    pick_status: Option<Result<String, String>>,
    map_view: MapView,
    /// The project's own basemap (the sample site's orthophoto folder).
    project_tiles: Option<tiepoint_tiles::TileSource>,
    /// Bumped by every refit, so views redo what depends on the fit.
    fit_generation: u64,
}

impl SampleApp {
    fn new(site: Option<PathBuf>, ctx: &eframe::egui::Context) -> Self {
        let mut app = Self {
            site: site.clone(),
            name: String::new(),
            captures: Vec::new(),
            pairs: Vec::new(),
            survey: Vec::new(),
            model: Model::Rigid,
            result: Err("no pairs yet".into()),
            problems: Vec::new(),
            capture: None,
            export: ExportDialog::default(),
            map: MapDialog::default(),
            report_status: None,
            quality: None,
            view: PointView::new(0),
            loader: None,
            frame: 0,
            accumulate: 3,
            playing: false,
            last_step: 0.0,
            pick_status: None,
            map_view: MapView::new(),
            project_tiles: None,
            fit_generation: 0,
        };
        match site {
            Some(dir) => app.load(&dir),
            None => app.problems.push("The sample site is missing: run `tiepoint simulate --out sample_data/site` in the source folder.".into()),
        }
        app.refit();
        match app.project_tiles.clone() {
            Some(t) => app.map_view.set_source(t, ctx),
            None => app
                .map_view
                .set_source(tiepoint_tiles::TileSource::openstreetmap(), ctx),
        }
        if let Some((path, _)) = &app.capture {
            app.loader = Some(FrameLoader::open(
                path,
                FrameRequest { first: 0, count: 3 },
                ctx,
            ));
        }
        app
    }

    fn load(&mut self, dir: &Path) {
        let project: serde_json::Value = match std::fs::read_to_string(dir.join("project.json"))
            .map_err(|e| e.to_string())
            .and_then(|t| serde_json::from_str(&t).map_err(|e| e.to_string()))
        {
            Ok(v) => v,
            Err(e) => {
                self.problems
                    .push(format!("{}: {e}", dir.join("project.json").display()));
                return;
            }
        };
        self.name = project["name"]
            .as_str()
            .unwrap_or("sample site")
            .to_string();
        for s in project["sensors"].as_array().into_iter().flatten() {
            let name = s["name"].as_str().unwrap_or("?").to_string();
            if let Some(capture) = s["capture"].as_str() {
                let path = dir.join(capture);
                match open_path(&path, &OpenOptions::default(), &mut |_| {
                    ControlFlow::Continue(())
                }) {
                    Ok(CloudSource::Capture { capture: c, .. }) => {
                        let i = &c.index;
                        if self.capture.is_none() {
                            self.capture = Some((path.clone(), i.frames.len()));
                        }
                        let pts: Vec<u32> = i.frames.iter().map(|f| f.points).collect();
                        let median = {
                            let mut p = pts.clone();
                            p.sort_unstable();
                            p.get(p.len() / 2).copied().unwrap_or(0)
                        };
                        let span = i.frames.last().map_or(0, |l| l.end_time_us)
                            - i.frames.first().map_or(0, |f| f.start_time_us);
                        self.captures.push(CaptureSummary {
                            name: name.clone(),
                            text: format!("{capture}: {} {} return, {} frames ({median} points each), {:.2} s, hour from {}", i.model.name(), i.return_mode.name(), i.frames.len(), span as f64 / 1e6, i.time_reference),
                        });
                    }
                    Ok(_) => self
                        .problems
                        .push(format!("{}: not a capture", path.display())),
                    Err(e) => self.problems.push(e.to_string()),
                }
            }
            if let Some(pairs) = s["pairs"].as_str() {
                match read_pairs_csv(&dir.join(pairs)) {
                    Ok(p) => self.pairs = p,
                    Err(e) => self.problems.push(e.to_string()),
                }
            }
        }
        self.project_tiles = basemap_of(&project["basemap"], dir);
        if let Some(survey) = project["survey"].as_str() {
            match read_pairs_csv(&dir.join(survey)) {
                Ok(p) => self.survey = p,
                Err(e) => self.problems.push(e.to_string()),
            }
        }
    }

    fn refit(&mut self) {
        self.result =
            calibrate(&self.pairs, &CalibrateOptions::new(self.model)).map_err(|e| e.to_string());
        self.view.north_deg = self.north_in_lidar_deg();
        self.fit_generation += 1;
        if let Ok(c) = &self.result {
            self.map_view
                .centre_once(c.sensor.lat_deg, c.sensor.lon_deg);
        }
        // Small: a few pairs × 10 draws; the workflow app moves this to a worker with the rest.
        self.quality = tiepoint_core::report::analyze(
            &self.pairs,
            &CalibrateOptions::new(self.model),
            10,
            crate::cli::GENERATOR,
            Vec::new(),
        )
        .ok();
    }

    fn quality_ui(&self, ui: &mut eframe::egui::Ui) {
        use eframe::egui;
        use tiepoint_core::quality::{QUADRANTS, RINGS};
        let Some(a) = &self.quality else {
            ui.label("No analysis: the fit needs more pairs.");
            return;
        };
        ui.label(format!("Advice: {}", a.coverage.advice));
        ui.horizontal(|ui| {
            egui::Grid::new("zones").striped(true).show(ui, |ui| {
                ui.strong("zone");
                for q in QUADRANTS {
                    ui.strong(q.name());
                }
                ui.end_row();
                for (i, r) in RINGS.iter().enumerate() {
                    ui.label(r.name());
                    for q in 0..4 {
                        let n = a.coverage.counts[i][q];
                        if n == 0 {
                            ui.colored_label(egui::Color32::LIGHT_RED, "0");
                        } else {
                            ui.label(n.to_string());
                        }
                    }
                    ui.end_row();
                }
            });
            ui.separator();
            egui::Grid::new("models").striped(true).show(ui, |ui| {
                ui.strong("model");
                ui.strong("leave-one-out RMSE");
                ui.end_row();
                for sc in &a.models.scores {
                    ui.label(sc.model.as_str());
                    ui.label(sc.loo_rmse_m.map_or(
                        sc.error.clone().map_or("—".into(), |_| "cannot fit".into()),
                        |v| format!("{v:.3} m"),
                    ));
                    ui.end_row();
                }
            });
        });
        ui.label(format!(
            "Recommended model: {} — {}.",
            a.models.recommended, a.models.why
        ));
        for st in &a.sensitivity {
            ui.label(format!(
                "Offset against pair count ({}): lowest {:.3} m with {} pairs.",
                st.model, st.best_offset_m, st.best_count
            ));
        }
    }

    /// Writes the quality report of the current pairs into the project's `exports/` folder.
    fn write_report(&mut self) {
        let Some(dir) = &self.site else { return };
        let out = dir.join("exports").join("calibration_report.html");
        let options = CalibrateOptions::new(self.model);
        let inputs = vec![("pairs (in the app)".to_string(), String::from("—"))];
        self.report_status = Some(
            match tiepoint_core::report::analyze(
                &self.pairs,
                &options,
                10,
                crate::cli::GENERATOR,
                inputs,
            ) {
                Err(e) => Err(format!("No report: {e}.")),
                Ok(a) => std::fs::create_dir_all(out.parent().unwrap_or(dir))
                    .and_then(|_| {
                        tiepoint_core::io::write_atomically(
                            &out,
                            tiepoint_core::report::to_html(&a).as_bytes(),
                        )
                    })
                    .map(|_| {
                        format!(
                            "Report written to {} (recommended model: {}).",
                            out.display(),
                            a.models.recommended
                        )
                    })
                    .map_err(|e| format!("Cannot write {}: {e}.", out.display())),
            },
        );
    }

    /// Takes new frames from the loader and steps playback at the capture's rate.
    fn poll_frames(&mut self, ctx: &eframe::egui::Context) {
        let Some(loader) = &mut self.loader else {
            return;
        };
        if loader.poll()
            && let Some(c) = &loader.current
        {
            self.view.set_points(c.points.clone(), c.ground_z);
        }
        if self.playing && loader.frames > 0 {
            let period = loader.frame_period_s();
            let now = ctx.input(|i| i.time);
            // Steps only once the last frame arrived, so a slow machine plays slower, in order.
            if now - self.last_step >= period && !loader.busy() {
                self.last_step = now;
                self.frame = (self.frame + 1) % loader.frames;
            }
            ctx.request_repaint_after(std::time::Duration::from_secs_f64(period / 2.0));
        }
        let request = FrameRequest {
            first: self.frame,
            count: self.accumulate,
        };
        loader.request(request);
    }

    /// Slider, step and play buttons, accumulation, the frame's time and point count.
    fn frames_ui(&mut self, ui: &mut eframe::egui::Ui) {
        use eframe::egui;
        let Some(loader) = &self.loader else {
            ui.label("No capture to show.");
            return;
        };
        if let Some(e) = &loader.error {
            ui.colored_label(
                egui::Color32::LIGHT_RED,
                format!("{}: {e}", loader.path.display()),
            );
        }
        let n = loader.frames;
        if n == 0 {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label(format!("Opening {}…", loader.path.display()));
            });
            return;
        }
        let keys = ui.ctx().input(|i| {
            (
                i.key_pressed(egui::Key::Space) && !i.modifiers.any(),
                i.key_pressed(egui::Key::PageDown) || i.key_pressed(egui::Key::Period),
                i.key_pressed(egui::Key::PageUp) || i.key_pressed(egui::Key::Comma),
            )
        });
        let wants_keys = ui.ctx().egui_wants_keyboard_input();
        ui.horizontal(|ui| {
            if ui.button("|<").on_hover_text("First frame").clicked() {
                self.frame = 0;
            }
            if ui.button("<").on_hover_text("Previous frame (PageUp or ,)").clicked()
                || (keys.2 && !wants_keys)
            {
                self.frame = (self.frame + n - 1) % n;
            }
            let play = if self.playing { "Pause" } else { "Play" };
            if ui
                .button(play)
                .on_hover_text(format!(
                    "Play at the capture rate ({:.1} frames/s); Space",
                    1.0 / loader.frame_period_s()
                ))
                .clicked()
                || (keys.0 && !wants_keys)
            {
                self.playing = !self.playing;
            }
            if ui.button(">").on_hover_text("Next frame (PageDown or .)").clicked()
                || (keys.1 && !wants_keys)
            {
                self.frame = (self.frame + 1) % n;
            }
            let mut shown = self.frame + 1;
            if ui
                .add(egui::Slider::new(&mut shown, 1..=n).text(format!("of {n}")))
                .changed()
            {
                self.frame = shown - 1;
                self.playing = false;
            }
            ui.label("accumulate");
            ui.add(egui::DragValue::new(&mut self.accumulate).range(1..=n.min(50)).suffix(" frames"))
                .on_hover_text("Draws several consecutive frames together: the static scene gets denser; moving objects can be hidden");
            if loader.busy() {
                ui.spinner();
            }
        });
        if let Some(c) = &loader.current {
            let first = c.meta.first();
            let time = first
                .and_then(|m| m.start_time_us.map(|t| (t, m.time_is_utc)))
                .map_or("no time".to_string(), |(t, utc)| format_frame_time(t, utc));
            ui.label(format!(
                "Frame {}{} · {time} · {} points{} · loaded in {:.0} ms",
                c.request.first + 1,
                if c.meta.len() > 1 {
                    format!("–{}", c.request.first + c.meta.len())
                } else {
                    String::new()
                },
                c.points.len(),
                if c.meta.len() >= 3 {
                    format!(" ({} moving)", c.moving_points)
                } else {
                    String::new()
                },
                c.load_ms
            ));
        }
    }

    /// The fitted pairs as markers in the LiDAR frame, each with where its reference lands.
    fn markers(&self) -> Vec<Marker> {
        use eframe::egui::Color32;
        use tiepoint_core::geodesy::Geodetic;
        let fit = self.result.as_ref().ok();
        let lidar_from_ecef = fit.and_then(|c| c.ecef_from_lidar.try_inverse());
        self.pairs
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                let at = p.point_in_lidar?;
                let result = fit.and_then(|c| c.pairs.iter().find(|r| r.index == i));
                let colour = match (p.enabled, p.role, result.is_some_and(|r| r.outlier)) {
                    (false, _, _) => Color32::GRAY,
                    (_, _, true) => Color32::from_rgb(255, 80, 80),
                    (_, tiepoint_core::pairs::Role::Check, _) => Color32::from_rgb(90, 170, 255),
                    _ => Color32::from_rgb(80, 230, 120),
                };
                let reference = fit.zip(lidar_from_ecef).map(|(c, inv)| {
                    // A reference without a height lands at the height the fit gives the point.
                    let h = p.h_m.unwrap_or_else(|| {
                        let e = c.ecef_from_lidar.transform_point(&at.into());
                        Geodetic::from_ecef(&e.coords).h_m
                    });
                    let e = Geodetic::lat_lon_h(p.lat_deg, p.lon_deg, h).to_ecef();
                    inv.transform_point(&e.into()).coords.into()
                });
                Some(Marker {
                    at,
                    label: p.id.clone(),
                    colour,
                    reference,
                    selected: false,
                })
            })
            .collect()
    }

    /// Direction of north in the LiDAR frame under the current fit.
    fn north_in_lidar_deg(&self) -> Option<f32> {
        let c = self.result.as_ref().ok()?;
        let enu_from_lidar = c.frame.ecef_from_enu_matrix().try_inverse()? * c.ecef_from_lidar;
        // Row 1 of the rotation is north expressed in LiDAR axes.
        let (x, y) = (enu_from_lidar[(1, 0)], enu_from_lidar[(1, 1)]);
        Some(y.atan2(x).to_degrees() as f32)
    }

    /// Makes a pair of surveyed point `id` and the point picked in the 3-D view.
    fn pair_with_survey(&mut self, id: &str) {
        let (Some(at), Some(s)) = (self.view.pending, self.survey.iter().find(|s| s.id == id))
        else {
            return;
        };
        let mut pair = s.clone();
        pair.point_in_lidar = Some(at);
        pair.enabled = true;
        self.pairs.push(pair);
        self.view.pending = None;
        self.pick_status = Some(Ok(format!(
            "Paired {id} with the picked point; {} pairs now.",
            self.pairs.len()
        )));
        self.refit();
    }

    /// Files dropped on the window: tiles become the basemap, point clouds and captures
    /// open in the 3-D view.
    fn dropped_files_ui(&mut self, ctx: &eframe::egui::Context) {
        let dropped: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .filter(|p| !p.as_os_str().is_empty())
                .collect()
        });
        for path in dropped {
            let ext = path
                .extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase())
                .unwrap_or_default();
            if ext == "mbtiles" || path.is_dir() {
                let s = map_view::custom_source(&path.to_string_lossy());
                self.map_view.set_source(s, ctx);
            } else {
                self.loader = Some(FrameLoader::open(
                    &path,
                    FrameRequest {
                        first: 0,
                        count: self.accumulate,
                    },
                    ctx,
                ));
                self.frame = 0;
                self.playing = false;
                self.pick_status = Some(Ok(format!(
                    "Opening {} in the 3-D view (its pairs are not part of this site).",
                    path.display()
                )));
            }
        }
    }

    /// The basemap with its toolbar, and the pair made of a cloud pick and a map click.
    fn map_panel_ui(&mut self, ui: &mut eframe::egui::Ui) {
        use eframe::egui;
        let project_tiles = self.project_tiles.clone();
        self.map_view.toolbar_ui(ui, project_tiles.as_ref());
        if let Some(e) = &self.map_view.error {
            ui.colored_label(egui::Color32::LIGHT_RED, e);
        }
        ui.horizontal(|ui| {
            let both = self.view.pending.is_some() && self.map_view.pending.is_some();
            if ui
                .add_enabled(both, egui::Button::new("Add pair from the two clicks"))
                .on_disabled_hover_text("Click the feature in the 3-D view and on the map first")
                .clicked()
            {
                self.pair_from_clicks();
            }
            if let Ok(c) = &self.result
                && ui.button("Centre on sensor").clicked()
            {
                self.map_view.centre_on(c.sensor.lat_deg, c.sensor.lon_deg);
            }
        });
        let markers = self.map_markers();
        let georef = self
            .result
            .as_ref()
            .ok()
            .and_then(|c| map_view::georef_of(c, self.fit_generation));
        let cloud = self
            .loader
            .as_ref()
            .and_then(|l| l.current.as_ref())
            .map(|c| {
                (
                    c.request.first as u64 * 1000 + c.request.count as u64,
                    &c.points,
                )
            });
        let events = self.map_view.map_ui(ui, &markers, georef.as_ref(), cloud);
        let mut moved = false;
        for e in events {
            match e {
                MapEvent::Clicked { lat_deg, lon_deg } => {
                    self.pick_status = Some(Ok(format!(
                        "Map click at {lat_deg:.7}°, {lon_deg:.7}°{}",
                        if self.view.pending.is_some() {
                            "; \u{201c}Add pair from the two clicks\u{201d} makes a pair of it and the cloud pick."
                        } else {
                            "; now click the same feature in the 3-D view."
                        }
                    )));
                }
                MapEvent::MarkerMoved {
                    index,
                    lat_deg,
                    lon_deg,
                } => {
                    if let Some(p) = self.pairs.get_mut(index) {
                        p.lat_deg = lat_deg;
                        p.lon_deg = lon_deg;
                        moved = true;
                    }
                }
            }
        }
        if moved {
            self.refit();
        }
    }

    /// The pairs' references (coloured by state, with where their LiDAR points land) and the
    /// surveyed points still to pick (grey).
    fn map_markers(&self) -> Vec<MapMarker> {
        use eframe::egui::Color32;
        let fit = self.result.as_ref().ok();
        let colours: Vec<Color32> = self.markers().iter().map(|m| m.colour).collect();
        let mut k = 0;
        let mut out: Vec<MapMarker> = self
            .pairs
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let colour = if p.point_in_lidar.is_some() {
                    k += 1;
                    colours.get(k - 1).copied().unwrap_or(Color32::GRAY)
                } else {
                    Color32::GRAY
                };
                MapMarker {
                    index: i,
                    lat_deg: p.lat_deg,
                    lon_deg: p.lon_deg,
                    label: p.id.clone(),
                    colour,
                    selected: false,
                    predicted: fit
                        .zip(p.point_in_lidar)
                        .map(|(c, at)| map_view::landing(c, at)),
                }
            })
            .collect();
        let picked: Vec<&str> = self.pairs.iter().map(|p| p.id.as_str()).collect();
        for (j, s) in self
            .survey
            .iter()
            .filter(|s| !picked.contains(&s.id.as_str()))
            .enumerate()
        {
            out.push(MapMarker {
                index: self.pairs.len() + j + usize::MAX / 2,
                lat_deg: s.lat_deg,
                lon_deg: s.lon_deg,
                label: s.id.clone(),
                colour: Color32::from_gray(170),
                selected: false,
                predicted: None,
            });
        }
        out
    }

    /// A pair from the point picked in the cloud and the place clicked on the map. A map
    /// click has no height: models that need heights take it as a check pair.
    fn pair_from_clicks(&mut self) {
        use tiepoint_core::pairs::{Role, Source};
        let (Some(at), Some((lat, lon))) = (self.view.pending, self.map_view.pending) else {
            return;
        };
        let n = (1..)
            .map(|k| format!("M{k}"))
            .find(|id| !self.pairs.iter().any(|p| &p.id == id))
            .unwrap_or_default();
        let needs_heights = self.model != Model::Horizontal;
        let mut pair = Pair {
            id: n.clone(),
            label: "map click".into(),
            point_in_lidar: Some(at),
            lat_deg: lat,
            lon_deg: lon,
            h_m: None,
            source: Source::Map,
            sigma_h_m: None,
            sigma_v_m: None,
            enabled: true,
            role: Role::Fit,
        };
        if needs_heights {
            pair.role = Role::Check;
        }
        self.pairs.push(pair);
        self.view.pending = None;
        self.map_view.pending = None;
        self.pick_status = Some(Ok(if needs_heights {
            format!(
                "Added {n} as a check pair: a map click has no height and the {} model needs one; the horizontal model fits with it.",
                self.model.as_str()
            )
        } else {
            format!("Added {n}; {} pairs now.", self.pairs.len())
        }));
        self.refit();
    }

    fn document(&self) -> Option<CalibrationDocument> {
        self.result
            .as_ref()
            .ok()
            .map(|c| CalibrationDocument::new(c, &self.pairs, crate::cli::GENERATOR))
    }
}

impl eframe::App for SampleApp {
    fn ui(&mut self, ui: &mut eframe::egui::Ui, frame: &mut eframe::Frame) {
        use eframe::egui;
        let ctx = ui.ctx().clone();
        let doc = self.document();
        self.dropped_files_ui(&ctx);
        ctx.input(|i| {
            if i.modifiers.command && i.key_pressed(egui::Key::E) {
                self.export.open = true;
            }
            if i.modifiers.command && i.key_pressed(egui::Key::M) {
                self.map.open = true;
            }
            if i.key_pressed(egui::Key::Escape) {
                self.export.open = false;
                self.map.open = false;
            }
        });
        self.export.ui(&ctx, doc.as_ref(), self.site.as_deref());
        self.map.ui(
            &ctx,
            doc.as_ref(),
            self.capture.as_ref().map(|(p, n)| (p, *n)),
            self.site.as_ref(),
        );
        self.poll_frames(&ctx);
        egui::Panel::left("side")
            .resizable(true)
            .default_size(400.0)
            .size_range(280.0..=640.0)
            .show(ui, |ui| egui::ScrollArea::both().auto_shrink([false, false]).show(ui, |ui| {
            ui.heading(format!("tiepoint — {}", if self.name.is_empty() { "no site" } else { &self.name }));
            ui.label("Click a pole or a corner in the 3-D view, then \u{201c}pair\u{201d} it with its surveyed point below; the fit follows. The basemap arrives with the workflow app.");
            if let Some(site) = &self.site {
                ui.label(format!("Folder: {}", site.display()));
            }
            for p in &self.problems {
                ui.colored_label(egui::Color32::LIGHT_RED, p);
            }
            for c in &self.captures {
                ui.label(format!("Sensor {} · {}", c.name, c.text));
            }
            ui.separator();
            ui.horizontal(|ui| {
                if ui.button("Export…").on_hover_text("Ctrl+E").clicked() {
                    self.export.open = true;
                }
                if ui.button("Map frames to the Earth…").on_hover_text("Ctrl+M").clicked() {
                    self.map.open = true;
                }
                if ui.button("Quality report").on_hover_text("Check points, offset against pair count, zones and models, as HTML").clicked() {
                    self.write_report();
                }
                ui.separator();
                ui.label("Model:");
                let before = self.model;
                for m in Model::ALL {
                    ui.selectable_value(&mut self.model, m, m.as_str());
                }
                if self.model != before {
                    self.refit();
                }
            });
            status_ui(ui, &self.report_status);
            let mut changed = false;
            match &self.result {
                Err(e) => {
                    ui.colored_label(egui::Color32::LIGHT_RED, e);
                }
                Ok(cal) => {
                    let s = &cal.sensor;
                    ui.label(format!(
                        "Sensor {}: lat {:.8}°, lon {:.8}°, h {:.3} m · roll {:.2}°, pitch {:.2}°, yaw {:.2}°, heading {:.2}°",
                        self.captures.first().map_or("", |c| c.name.as_str()),
                        s.lat_deg, s.lon_deg, s.h_m, s.roll_deg, s.pitch_deg, s.yaw_deg, s.heading_deg
                    ));
                    let fmt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3} m"));
                    ui.label(format!(
                        "RMSE horizontal {}, vertical {} · leave-one-out total {}",
                        fmt(Some(cal.rmse.horizontal)),
                        fmt(cal.rmse.vertical),
                        fmt(cal.loo_rmse.and_then(|l| l.total)),
                    ));
                    for w in &cal.warnings {
                        ui.colored_label(egui::Color32::YELLOW, format!("Warning: {w}"));
                    }
                    egui::Grid::new("pairs").striped(true).show(ui, |ui| {
                        for h in ["on", "id", "label", "role", "dE", "dN", "dU", "LOO", ""] {
                            ui.strong(h);
                        }
                        ui.end_row();
                        for r in &cal.pairs {
                            let p = &mut self.pairs[r.index];
                            changed |= ui.checkbox(&mut p.enabled, "").changed();
                            ui.label(&p.id);
                            ui.label(&p.label);
                            ui.label(p.role.as_str());
                            ui.label(format!("{:+.3} m", r.residual.e));
                            ui.label(format!("{:+.3} m", r.residual.n));
                            ui.label(r.residual.u.map_or("—".into(), |u| format!("{u:+.3} m")));
                            ui.label(fmt(r.loo_residual.map(|l| l.offset_m())));
                            if r.outlier {
                                ui.colored_label(egui::Color32::LIGHT_RED, "outlier");
                            } else {
                                ui.label("");
                            }
                            ui.end_row();
                        }
                    });
                }
            }
            if changed {
                self.refit();
            }
            ui.separator();
            egui::CollapsingHeader::new("Quality: zones, models, what to collect next").default_open(true).show(ui, |ui| self.quality_ui(ui));
            ui.separator();
            let picked: Vec<&str> = self.pairs.iter().map(|p| p.id.as_str()).collect();
            let waiting: Vec<&Pair> = self.survey.iter().filter(|s| !picked.contains(&s.id.as_str())).collect();
            ui.label(format!("Survey: {} GNSS points, {} not yet picked in a capture", self.survey.len(), waiting.len()));
            let mut paired = None;
            egui::ScrollArea::vertical().id_salt("survey list").max_height(220.0).show(ui, |ui| {
                egui::Grid::new("survey").striped(true).show(ui, |ui| {
                    for s in waiting {
                        if ui
                            .add_enabled(self.view.pending.is_some(), egui::Button::new("pair"))
                            .on_hover_text("Pair this surveyed point with the point picked in the 3-D view")
                            .on_disabled_hover_text("Pick its feature in the 3-D view first")
                            .clicked()
                        {
                            paired = Some(s.id.clone());
                        }
                        ui.label(&s.id);
                        ui.label(&s.label);
                        ui.label(format!("{:.8}°, {:.8}°", s.lat_deg, s.lon_deg));
                        ui.label(s.h_m.map_or("—".into(), |h| format!("h {h:.3} m")));
                        ui.end_row();
                    }
                });
            });
            if let Some(id) = paired {
                self.pair_with_survey(&id);
            }
        }));
        egui::Panel::right("map")
            .resizable(true)
            .default_size(520.0)
            .show(ui, |ui| self.map_panel_ui(ui));
        let render_state = frame.wgpu_render_state();
        egui::CentralPanel::default().show(ui, |ui| {
            self.view.toolbar_ui(ui);
            self.frames_ui(ui);
            status_ui(ui, &self.pick_status);
            let markers = self.markers();
            if let Some(picked) = self.view.view_ui(ui, render_state, &markers) {
                self.pick_status = Some(match picked {
                    Picked::Snapped(s) => Ok(format!(
                        "Picked ({}): x {:.3}, y {:.3}, z {:.3} m · spread {:.1} cm · {} points{} — {}.",
                        self.view.snap_mode.name(),
                        self.view.pending.map_or(s.position[0], |p| p[0]),
                        self.view.pending.map_or(s.position[1], |p| p[1]),
                        self.view.pending.map_or(s.position[2], |p| p[2]),
                        s.spread_m * 100.0,
                        s.points_used,
                        s.radius_m.map_or(String::new(), |r| format!(" · pole radius {:.1} cm", r * 100.0)),
                        s.how
                    )),
                    Picked::Refused(why) => Err(format!("Not picked: {why}")),
                });
            }
        });
    }
}
