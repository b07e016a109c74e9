//! The left panel: the sensor and model, then the panels (`panels/`) that read the session —
//! the fitted pose and matrices, the pair table (editable: label, role, on/off, delete,
//! re-pick), the residual plot, the guidance from the sensitivity study, and the surveyed
//! points still to pick.

use eframe::egui::{self, Color32};
use tiepoint_core::fit::Model;

use super::commands::{Command, VerticalEdit};
use super::{App, panels};
use tiepoint_workflow::jobs::Job;

/// The vertical σ a pair's height from an elevation layer gets, m: global terrain models
/// (SRTM, Copernicus) are good to a few metres.
const ELEVATION_SIGMA_V_M: f64 = 3.0;

/// Height of the message strip at the top, in text rows: a longer message is cut (whole on
/// hover), so what lies below never moves when a message comes or goes.
const MESSAGE_ROWS: f32 = 2.0;
/// Height of the fit summary box, in text rows (its warnings and matrices scroll inside).
const FIT_ROWS: f32 = 9.0;

/// The tabs below the fit: each list gets the rest of the panel's height.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SideTab {
    #[default]
    Pairs,
    Survey,
    Guidance,
    /// With several sensors: each one's fit and visibility, merging, clock offsets.
    Sensors,
}

impl App {
    /// Fixed places for what people click: the header, a message strip of fixed height, the
    /// sensor and model, the fit summary in a box of fixed height, then tabs (pairs, survey,
    /// guidance) that fill the rest. Nothing above a list changes its height when a message,
    /// a warning or a fit arrives.
    pub(super) fn side_panel_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading(&self.session.project().name);
        message_strip_ui(ui, &self.problems, &self.status);
        self.sensor_ui(ui);
        ui.separator();
        let row = ui.text_style_height(&egui::TextStyle::Body) + ui.spacing().item_spacing.y;
        egui::ScrollArea::vertical()
            .id_salt("fit summary")
            .max_height(FIT_ROWS * row)
            .min_scrolled_height(FIT_ROWS * row)
            .auto_shrink([false, false])
            .show(ui, |ui| panels::fit_summary::fit_ui(ui, &self.session));
        ui.separator();
        let unpaired = {
            let paired: std::collections::HashSet<&str> =
                self.pairs().iter().map(|p| p.id.as_str()).collect();
            self.project()
                .survey
                .iter()
                .filter(|s| !paired.contains(s.id.as_str()))
                .count()
        };
        ui.horizontal(|ui| {
            let sensors = self.project().sensors.len();
            let tabs = [
                (SideTab::Pairs, format!("Pairs ({})", self.pairs().len())),
                (SideTab::Survey, format!("Survey ({unpaired} to pair)")),
                (SideTab::Guidance, "Guidance".to_string()),
                (SideTab::Sensors, format!("Sensors ({sensors})")),
            ];
            for (tab, name) in tabs {
                if tab == SideTab::Sensors && sensors < 2 {
                    continue;
                }
                let r = ui.selectable_label(self.side_tab == tab, name);
                if r.clicked() {
                    self.side_tab = tab;
                }
            }
        });
        ui.separator();
        if self.side_tab == SideTab::Sensors {
            if self.project().sensors.len() < 2 {
                self.side_tab = SideTab::Pairs;
            } else {
                egui::ScrollArea::vertical()
                    .id_salt("sensors tab")
                    .auto_shrink([false, false])
                    .show(ui, |ui| self.sensors_ui(ui));
                return;
            }
        }
        // Only the guidance reads it (it scans the cloud when the fit changes).
        let supply = if self.side_tab == SideTab::Guidance {
            self.zone_supply()
        } else {
            None
        };
        if self.side_tab == SideTab::Pairs {
            self.map_align_ui(ui);
        }
        let session = &self.session;
        let mut out = Vec::new();
        match self.side_tab {
            SideTab::Pairs => {
                egui::ScrollArea::vertical()
                    .id_salt("pairs tab")
                    .auto_shrink([false, false])
                    .show(ui, |ui| {
                        panels::pair_table::PairTable::ui(ui, session, &mut out);
                        panels::fit_summary::residual_plot_ui(ui, session);
                    });
            }
            SideTab::Survey => {
                self.found_pairs_ui(ui);
                let session = &self.session;
                panels::survey_list::survey_ui(ui, session, &mut self.survey_list, &mut out);
            }
            SideTab::Guidance => {
                egui::ScrollArea::vertical()
                    .id_salt("guidance tab")
                    .auto_shrink([false, false])
                    .show(ui, |ui| {
                        panels::guidance::guidance_ui(ui, session, supply.as_ref(), &mut out);
                    });
            }
            SideTab::Sensors => {}
        }
        self.commands.extend(out);
    }

    fn sensor_ui(&mut self, ui: &mut egui::Ui) {
        // Wraps: the model names go to a second line in a narrow panel instead of off its edge.
        ui.horizontal_wrapped(|ui| {
            let names: Vec<String> = self
                .project()
                .sensors
                .iter()
                .map(|s| s.name.clone())
                .collect();
            if names.len() > 1 {
                let mut active = self.session.active();
                let combo = egui::ComboBox::from_id_salt("sensor")
                    .selected_text(format!(
                        "Sensor {}",
                        names.get(active).cloned().unwrap_or_default()
                    ))
                    .show_ui(ui, |ui| {
                        for (k, n) in names.iter().enumerate() {
                            ui.selectable_value(&mut active, k, n);
                        }
                    });
                super::name_widget(&combo.response, egui::Role::ComboBox, "sensor");
                if active != self.session.active() {
                    self.commands.push(Command::SetActive(active));
                }
            } else if let Some(n) = names.first() {
                ui.label(format!("Sensor {n}"));
            }
            let before = self.model();
            let mut model = before;
            ui.label("Model:");
            for m in Model::ALL {
                ui.selectable_value(&mut model, m, m.as_str());
            }
            if model != before {
                self.commands.push(Command::SetModel(model));
            }
        });
        self.horizontal_options_ui(ui);
        if let Some(l) = &self.loader {
            let m = l.meta.first();
            let file = l
                .path
                .file_name()
                .map_or(String::new(), |f| f.to_string_lossy().to_string());
            match m.and_then(|m| m.sensor()) {
                Some(model) => ui.label(format!(
                    "{file} · {}, {} frames at {:.1} Hz",
                    model,
                    l.frames,
                    1.0 / l.frame_period_s()
                )),
                // A point-cloud file: one frame, no sensor, no rate.
                None if l.frames == 1 => ui.label(format!("{file} · a point cloud (one frame)")),
                None => ui.label(format!("{file} · {} frames", l.frames)),
            };
        }
    }

    /// Selects pair `i` and centres both views on it.
    /// The vertical of a fit whose pairs have no heights (map clicks) and the horizontal
    /// model's own settings: the sensor's height above the ground (the horizontal model's
    /// vertical), the ground's height above sea level (EGM96; used when no fit pair has a
    /// height), and whether to fit a scale. Always shown, so the panel below does not move.
    fn horizontal_options_ui(&mut self, ui: &mut egui::Ui) {
        let active = self.session.active();
        let Some(sensor) = self.project().sensors.get(active) else {
            return;
        };
        let (height_now, ground_now, scale_now) = (
            sensor.sensor_height_m,
            sensor.ground_orthometric_m,
            sensor.horizontal_scale,
        );
        let horizontal = sensor.model == Model::Horizontal;
        let level_now = sensor.level.clone();
        self.level_ui(ui, horizontal, level_now.as_ref());
        ui.add_enabled_ui(horizontal, |ui| {
            ui.horizontal(|ui| {
                ui.label("Height above ground:");
                let typed = number_field(
                    ui,
                    &mut self.sensor_height_text,
                    height_now,
                    "e.g. 6.0",
                    "sensor height above ground",
                    tiepoint_workflow::project::check_sensor_height,
                    "The LiDAR's height above the ground under it: the horizontal model's \
                     vertical when no pair has a height (map clicks)",
                );
                match typed {
                    Some(Ok(h)) if h != height_now => self
                        .commands
                        .push(Command::SetVertical(VerticalEdit::SensorHeight(h))),
                    Some(Err(e)) => self.status = Some(Err(format!("Sensor height: {e}."))),
                    _ => {}
                }
                ui.label("m");
                let mut scale = scale_now;
                if ui
                    .checkbox(&mut scale, "fit a scale")
                    .on_hover_text("Also fit a scale (a basemap whose scale is off)")
                    .changed()
                {
                    self.commands
                        .push(Command::SetVertical(VerticalEdit::Scale(scale)));
                }
            });
        })
        .response
        .on_disabled_hover_text(
            "For the horizontal model: pairs clicked on a map, without heights",
        );
        ui.horizontal(|ui| {
            ui.label("Ground:");
            let typed = number_field(
                ui,
                &mut self.ground_height_text,
                ground_now,
                "e.g. 120",
                "ground height above sea level",
                tiepoint_workflow::project::check_ground_height,
                "The ground's height above sea level at the site (a map's spot height, a \
                 benchmark, an elevation model), turned into an ellipsoidal height through \
                 the EGM96 geoid: the fit's height when no fit pair has one (map clicks). \
                 Without it such a fit's heights are relative to 0 m and wrong by the site's \
                 height. Pairs with heights take precedence.",
            );
            match typed {
                Some(Ok(g)) if g != ground_now => self
                    .commands
                    .push(Command::SetVertical(VerticalEdit::Ground(g))),
                Some(Err(e)) => self.status = Some(Err(format!("Ground height: {e}."))),
                _ => {}
            }
            ui.label("m above sea level (EGM96)");
            let has_layer = self.project().elevation.is_some();
            if self.ground_job.is_some() {
                ui.spinner();
            } else if ui
                .add_enabled(has_layer && horizontal, egui::Button::new("from layer"))
                .on_hover_text(
                    "Read the ground under the sensor from the site's elevation layer \
                     (the pairs place the sensor in plan)",
                )
                .on_disabled_hover_text(
                    "Needs an elevation layer (Map > Elevation layer…) and the horizontal model",
                )
                .clicked()
            {
                self.commands.push(Command::GroundFromElevation);
            }
        });
    }

    /// Makes the map visible (from the 3-D view alone: both side by side).
    pub(super) fn show_map(&mut self) {
        if self.layout == super::Layout::Cloud {
            self.layout = super::Layout::Both;
        }
    }

    pub(super) fn select_pair(&mut self, i: usize) {
        self.session.select(Some(i));
        if let Some(p) = self.pairs().get(i).cloned() {
            self.map_view.centre_on(p.lat_deg, p.lon_deg);
            if let Some(at) = p.point_in_lidar {
                self.view.focus_lidar(at);
            }
        }
    }

    /// Writes the quality report of the current pairs into the project's `exports/` folder,
    /// on a worker (the sensitivity study grows with the pairs); `poll_report` shows the end.
    pub(super) fn write_report(&mut self) {
        let Some(dir) = self.session.folder() else {
            self.status = Some(Err(
                "Save the project first: the report goes into its exports/ folder.".into(),
            ));
            return;
        };
        // As the window fits them, so the report agrees with the panel.
        let Some(sensor) = self.session.project().sensors.get(self.session.active()) else {
            self.status = Some(Err("There is no sensor to write a report for.".into()));
            return;
        };
        // One name stem per sensor for the report and its pairs: another sensor's report
        // never replaces this one.
        let stem = match tiepoint_core::export::name_part(&sensor.name) {
            n if n.is_empty() => "sensor".to_string(),
            n => n,
        };
        let out = dir.join("exports").join(format!("{stem}_report.html"));
        let options = tiepoint_workflow::fitting::app_options(sensor);
        let pairs = self.pairs().to_vec();
        // The report's input: the pairs as a pairs CSV beside it, named by its SHA-256, so
        // `tiepoint analyze --pairs` on that file makes the same report.
        let file_name = format!("{stem}_report_pairs.csv");
        let pairs_out = dir.join("exports").join(&file_name);
        self.status = Some(Ok("Writing the quality report…".into()));
        self.report = Some(Job::spawn(
            "the quality report",
            super::waker(&self.ctx),
            move |progress| {
                let mut csv = Vec::new();
                // Into memory: cannot fail.
                let _ = tiepoint_core::pairs::write_pairs_csv_to(&mut csv, &pairs);
                std::fs::create_dir_all(out.parent().unwrap_or(&dir))
                    .and_then(|_| tiepoint_core::io::write_atomically(&pairs_out, &csv))
                    .map_err(|e| format!("Cannot write {}: {e}.", pairs_out.display()))?;
                let inputs = vec![(
                    format!("exports/{file_name}"),
                    tiepoint_core::report::sha256_hex(&csv),
                )];
                let a = tiepoint_core::report::analyze_with_progress(
                    &pairs,
                    &options,
                    tiepoint_workflow::fitting::WINDOW_DRAWS,
                    tiepoint_workflow::GENERATOR,
                    inputs,
                    &mut |_, done, total| progress.report(done, total),
                )
                .map_err(|e| format!("No report: {e}."))?;
                std::fs::create_dir_all(out.parent().unwrap_or(&dir))
                    .and_then(|_| {
                        tiepoint_core::io::write_atomically(
                            &out,
                            tiepoint_core::report::to_html(&a).as_bytes(),
                        )
                    })
                    .map_err(|e| format!("Cannot write {}: {e}.", out.display()))?;
                Ok(format!(
                    "Report written to {} with its pairs beside it (recommended model: {}).",
                    out.display(),
                    a.models.recommended
                ))
            },
        ));
    }

    /// Reads the ground under the active sensor from the site's elevation layer on a worker
    /// (tiles are read from disk or a server): a fit without it places the sensor in plan.
    pub(super) fn ground_from_elevation(&mut self, ctx: &egui::Context) {
        let Some(layer) = self.project().elevation.clone() else {
            self.status = Some(Err(
                "There is no elevation layer: choose one with Map > Elevation layer….".into(),
            ));
            return;
        };
        let Some(sensor) = self.project().sensors.get(self.session.active()) else {
            return;
        };
        let options = tiepoint_workflow::fitting::app_options(sensor);
        let pairs = self.pairs().to_vec();
        let sensor = self.session.active();
        self.ground_job = Some((
            sensor,
            Job::spawn(
                "reading the ground from the elevation layer",
                super::waker(ctx),
                move |_| {
                    let name = layer.source.name().to_string();
                    let sampler = tiepoint_tiles::ElevationSampler::open(&layer)
                        .map_err(|e| format!("The elevation layer {name}: {e}."))?;
                    tiepoint_workflow::elevation::ground_under_sensor(
                        &pairs, &options, &sampler, &name,
                    )
                    .map_err(|e| format!("The ground cannot be read: {e}."))
                },
            ),
        ));
    }

    /// The ground from the layer, once read: it becomes the sensor's ground height.
    pub(super) fn poll_ground(&mut self) {
        if let Some((sensor, job)) = &mut self.ground_job
            && let Some(r) = job.poll()
        {
            let sensor = *sensor;
            self.ground_job = None;
            match r {
                // Another sensor is shown now: its ground is not this one's.
                Ok(_) if sensor != self.session.active() => {
                    self.status = Some(Err(
                        "The ground read from the elevation layer was for another sensor: read it again for this one.".into(),
                    ));
                }
                Ok(g) => {
                    // Centimetres: what the field shows and a layer can tell.
                    let h = (g.orthometric_m * 100.0).round() / 100.0;
                    self.commands
                        .push(Command::SetVertical(VerticalEdit::Ground(Some(h))));
                    self.status = Some(Ok(format!(
                        "Ground under the sensor ({:.6}°, {:.6}°): {h:.2} m above sea level, from the elevation layer.",
                        g.lat_deg, g.lon_deg
                    )));
                }
                Err(e) => self.status = Some(Err(e)),
            }
        }
    }

    /// Reads the ground's height at pair `index`'s reference from the elevation layer (a
    /// worker): for a feature on the ground (a kerb corner, a pole's foot, a marking).
    pub(super) fn pair_height_from_elevation(&mut self, index: usize, ctx: &egui::Context) {
        let Some(layer) = self.project().elevation.clone() else {
            return;
        };
        let sensor = self.session.active();
        let Some(pair) = self.pairs().get(index).cloned() else {
            return;
        };
        let (lat, lon) = (pair.lat_deg, pair.lon_deg);
        self.pair_height_job = Some((
            sensor,
            index,
            pair,
            Job::spawn(
                "reading a height from the elevation layer",
                super::waker(ctx),
                move |_| {
                    let name = layer.source.name().to_string();
                    let sampler = tiepoint_tiles::ElevationSampler::open(&layer)
                        .map_err(|e| format!("The elevation layer {name}: {e}."))?;
                    let h = match sampler.height_at(lat, lon) {
                        Ok(Some(h)) => tiepoint_workflow::elevation::checked_ground(h, &name)?,
                        Ok(None) => {
                            return Err(format!(
                                "The elevation layer {name} has no height at {lat:.6}°, {lon:.6}°."
                            ));
                        }
                        Err(e) => return Err(format!("The elevation layer {name}: {e}.")),
                    };
                    tiepoint_core::geodesy::GeoidModel::Egm96
                        .ellipsoidal_m(lat, lon, h)
                        .ok_or_else(|| "No geoid height there.".to_string())
                },
            ),
        ));
    }

    /// A pair's height from the layer, once read: the pair becomes a 3-D pair weighted by
    /// the layer's σ (unless it was edited, or another sensor is shown, meanwhile).
    pub(super) fn poll_pair_height(&mut self) {
        let Some((sensor, index, asked, job)) = &mut self.pair_height_job else {
            return;
        };
        let Some(r) = job.poll() else {
            return;
        };
        let (sensor, index, asked) = (*sensor, *index, asked.clone());
        self.pair_height_job = None;
        match r {
            Ok(h) if sensor == self.session.active() && self.pairs().get(index) == Some(&asked) => {
                let mut pair = asked;
                pair.h_m = Some(h);
                pair.held_h_m = None;
                pair.sigma_v_m = Some(ELEVATION_SIGMA_V_M);
                self.status = Some(Ok(format!(
                    "{}: h {h:.3} m (ellipsoidal) from the elevation layer, σ {ELEVATION_SIGMA_V_M} m vertically.",
                    pair.id
                )));
                self.commands.push(Command::SetPair {
                    sensor,
                    index,
                    pair: Box::new(pair),
                    what: "height from the elevation layer".into(),
                    merging: false,
                });
            }
            Ok(_) => {
                self.status = Some(Err(
                    "The height from the elevation layer arrived after the pair changed: read it again.".into(),
                ));
            }
            Err(e) => self.status = Some(Err(e)),
        }
    }

    /// The report's end, once it is written (or why not).
    pub(super) fn poll_report(&mut self) {
        if let Some(job) = &mut self.report
            && let Some(r) = job.poll()
        {
            self.report = None;
            self.status = Some(r);
        }
    }
}

/// The message of the last action (green) or why it failed (red), and the problems of
/// opening the project, in a strip of fixed height: cut to fit, whole on hover.
fn message_strip_ui(
    ui: &mut egui::Ui,
    problems: &[String],
    status: &Option<Result<String, String>>,
) {
    let row = ui.text_style_height(&egui::TextStyle::Body);
    let height = MESSAGE_ROWS * row + ui.spacing().item_spacing.y;
    let width = ui.available_width();
    let (rect, _) = ui.allocate_exact_size(egui::vec2(width, height), egui::Sense::hover());
    let lines: Vec<(Color32, &str)> = problems
        .iter()
        .map(|p| (Color32::LIGHT_RED, p.as_str()))
        .chain(status.iter().map(|s| match s {
            Ok(m) => (Color32::LIGHT_GREEN, m.as_str()),
            Err(m) => (Color32::LIGHT_RED, m.as_str()),
        }))
        .collect();
    if lines.is_empty() {
        return;
    }
    // One layout of at most MESSAGE_ROWS rows, "…" where it is cut.
    let font = egui::TextStyle::Body.resolve(ui.style());
    let mut job = egui::text::LayoutJob::default();
    for (k, (colour, text)) in lines.iter().enumerate() {
        let sep = if k + 1 < lines.len() { "\n" } else { "" };
        job.append(
            &format!("{text}{sep}"),
            0.0,
            egui::TextFormat::simple(font.clone(), *colour),
        );
    }
    job.wrap = egui::text::TextWrapping {
        max_width: width,
        max_rows: MESSAGE_ROWS as usize,
        break_anywhere: false,
        overflow_character: Some('…'),
    };
    let galley = ui.fonts_mut(|f| f.layout_job(job));
    let cut = galley.elided;
    ui.painter().galley(rect.min, galley, Color32::WHITE);
    let full: String = lines.iter().map(|(_, t)| *t).collect::<Vec<_>>().join("\n");
    let hover = ui.interact(
        rect,
        ui.scope_id().with("message strip"),
        egui::Sense::hover(),
    );
    // Screen readers (and the tests) read the whole message.
    hover.widget_info(|| egui::WidgetInfo::labeled(egui::Role::Label, true, &full));
    if cut {
        hover.on_hover_text(full);
    }
}

/// A metres field committed on leaving it: Some(Ok(None)) when emptied, Some(Ok(value))
/// when a number `check` accepts was typed, Some(Err(sentence)) otherwise; None while typed
/// into or untouched. Esc puts back the value; while not typed into, it follows `current`
/// (an undo, another sensor).
fn number_field(
    ui: &mut egui::Ui,
    text: &mut String,
    current: Option<f64>,
    hint: &str,
    name: &str,
    check: fn(f64) -> Result<f64, String>,
    help: &str,
) -> Option<Result<Option<f64>, String>> {
    let field = ui.add(
        egui::TextEdit::singleline(text)
            .desired_width(56.0)
            .hint_text(hint),
    );
    super::name_widget(&field, egui::Role::TextInput, name);
    let shown = || current.map_or(String::new(), |h| format!("{h}"));
    let escaped = ui.input(|i| i.key_pressed(egui::Key::Escape));
    let typed = if field.lost_focus() && escaped {
        *text = shown();
        None
    } else if field.lost_focus() {
        let t = text.trim().replace(',', ".");
        Some(if t.is_empty() {
            Ok(None)
        } else {
            t.parse::<f64>()
                .map_err(|_| format!("\"{t}\" is not a number"))
                .and_then(check)
                .map(Some)
        })
    } else {
        if !field.has_focus() {
            *text = shown();
        }
        None
    };
    field.on_hover_text(help);
    typed
}
