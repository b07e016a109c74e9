//! The left panel: the sensor and model, the fitted pose and matrices, the pair table
//! (editable: label, role, on/off, delete, re-pick), the residual plot, the guidance from
//! the sensitivity study, and the surveyed points still to pick.

use eframe::egui::{self, Color32, RichText};
use nalgebra::Matrix4;
use tiepoint_core::calibrate::CalibrateOptions;
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::Pair;

use super::commands::Command;
use super::{App, status_ui};
use tiepoint_workflow::jobs::Job;

fn matrix_ui(ui: &mut egui::Ui, id: &str, m: &Matrix4<f64>) {
    egui::Grid::new(id).striped(true).show(ui, |ui| {
        for r in 0..4 {
            for c in 0..4 {
                ui.label(RichText::new(format!("{:>16.6}", m[(r, c)])).monospace());
            }
            ui.end_row();
        }
    });
}

impl App {
    pub(super) fn side_panel_ui(&mut self, ui: &mut egui::Ui) {
        ui.heading(&self.session.project().name);
        for p in &self.problems {
            ui.colored_label(Color32::LIGHT_RED, p);
        }
        status_ui(ui, &self.status);
        self.sensor_ui(ui);
        self.sensors_ui(ui);
        ui.separator();
        self.fit_ui(ui);
        ui.separator();
        self.pair_table_ui(ui);
        self.residual_plot_ui(ui);
        ui.separator();
        egui::CollapsingHeader::new("Guidance: zones, models, what to collect next")
            .default_open(true)
            .show(ui, |ui| self.quality_ui(ui));
        ui.separator();
        self.survey_ui(ui);
    }

    fn sensor_ui(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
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
                    self.session.set_active(active);
                    self.load_sensor(&ctx);
                    self.fit_arrived();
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
                let active = self.session.active();
                self.edit(&format!("model {}", model.as_str()), |p| {
                    if let Some(s) = p.sensors.get_mut(active) {
                        s.model = model;
                    }
                });
            }
        });
        if let Some(l) = &self.loader {
            let m = l.meta.first();
            let model = m
                .and_then(|m| m.sensor_model)
                .map_or("?".to_string(), |s| s.name().to_string());
            ui.label(format!(
                "{} · {model}, {} frames at {:.1} Hz",
                l.path
                    .file_name()
                    .map_or(String::new(), |f| f.to_string_lossy().to_string()),
                l.frames,
                1.0 / l.frame_period_s()
            ));
        }
    }

    fn fit_ui(&mut self, ui: &mut egui::Ui) {
        let fmt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3} m"));
        // The fit runs on a worker: a slow one (hundreds of pairs) shows the last result
        // with this note until the new one arrives.
        if self.session.fit_pending() && self.session.pending_for().as_millis() > 150 {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label(format!(
                    "fitting the changed pairs ({:.1} s)… the figures below are the last fit's",
                    self.session.pending_for().as_secs_f64()
                ));
            });
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_millis(100));
        }
        match self.session.fit() {
            Err(e) => {
                ui.colored_label(Color32::LIGHT_RED, format!("No fit: {e}."));
            }
            Ok(cal) => {
                let s = &cal.sensor;
                ui.label(format!(
                    "Sensor at {:.8}°, {:.8}°, h {:.3} m (ellipsoidal) · heading {:.2}°",
                    s.lat_deg, s.lon_deg, s.h_m, s.heading_deg
                ));
                ui.label(format!(
                    "roll {:.2}°, pitch {:.2}°, yaw {:.2}° · scale {:.6} · condition {:.1}",
                    s.roll_deg,
                    s.pitch_deg,
                    s.yaw_deg,
                    cal.transform.scale,
                    cal.transform.condition_number
                ));
                ui.label(
                    RichText::new(format!(
                        "RMSE horizontal {}, vertical {}, total {} · leave-one-out {}",
                        fmt(Some(cal.rmse.horizontal)),
                        fmt(cal.rmse.vertical),
                        fmt(cal.rmse.total),
                        fmt(cal.loo_rmse.map(|l| l.total.unwrap_or(l.horizontal))),
                    ))
                    .strong(),
                );
                if let Some(c) = &cal.check {
                    ui.label(format!("Check points: {c:?}"));
                }
                for w in &cal.warnings {
                    ui.colored_label(Color32::YELLOW, format!("Warning: {w}."));
                }
                let n_fit = self.pairs().iter().filter(|p| p.is_fit()).count();
                let needed = self.model().min_pairs();
                if n_fit < needed + 2 {
                    ui.colored_label(Color32::YELLOW, format!("{n_fit} fit pairs: the {} model needs {needed}; with so few, one mis-click cannot be seen. Add more.", self.model().as_str()));
                }
                let map_pairs = self
                    .pairs()
                    .iter()
                    .filter(|p| p.is_fit() && p.h_m.is_none())
                    .count();
                if map_pairs > 0 && self.model() == Model::Affine {
                    ui.colored_label(Color32::YELLOW, format!("{map_pairs} basemap pairs have no height: the affine model's vertical part rests on the others only."));
                }
                egui::CollapsingHeader::new("Fitted matrices").show(ui, |ui| {
                    ui.label("ecef_from_lidar (LiDAR metres to ECEF metres)");
                    matrix_ui(ui, "ecef", &cal.ecef_from_lidar);
                    let o = cal.frame.origin();
                    ui.label(format!(
                        "enu_from_lidar (ENU about {:.8}°, {:.8}°, h {:.3} m)",
                        o.lat_deg, o.lon_deg, o.h_m
                    ));
                    matrix_ui(ui, "enu", &cal.transform.enu_from_lidar);
                });
            }
        }
    }

    fn pair_table_ui(&mut self, ui: &mut egui::Ui) {
        let mut out = Vec::new();
        super::pair_table::PairTable::ui(ui, &self.session, &mut out);
        self.commands.extend(out);
    }

    /// Selects pair `i` and centres both views on it.
    pub(super) fn select_pair(&mut self, i: usize) {
        self.session.select(Some(i));
        if let Some(p) = self.pairs().get(i).cloned() {
            self.map_view.centre_on(p.lat_deg, p.lon_deg);
            if let Some(at) = p.point_in_lidar {
                self.view.focus_lidar(at);
            }
        }
    }

    /// Per pair, the fit residual and the leave-one-out residual as bars (metres).
    fn residual_plot_ui(&mut self, ui: &mut egui::Ui) {
        let Ok(cal) = self.session.fit() else { return };
        if cal.pairs.is_empty() {
            return;
        }
        let rows: Vec<(String, f64, Option<f64>, bool)> = cal
            .pairs
            .iter()
            // The fit shown may be a frame older than the pairs (it runs on a worker).
            .filter_map(|r| {
                let p = self.pairs().get(r.index)?;
                Some((
                    p.id.clone(),
                    r.residual.offset_m(),
                    r.loo_residual.map(|l| l.offset_m()),
                    r.outlier,
                ))
            })
            .collect();
        let top = rows
            .iter()
            .map(|r| r.1.max(r.2.unwrap_or(0.0)))
            .fold(0.01, f64::max);
        let (rect, _) = ui.allocate_exact_size(
            egui::vec2(ui.available_width().min(520.0), 110.0),
            egui::Sense::hover(),
        );
        let painter = ui.painter_at(rect);
        painter.rect_filled(rect, 2.0, Color32::from_gray(24));
        let plot = rect.shrink2(egui::vec2(8.0, 16.0));
        let w = plot.width() / rows.len() as f32;
        let font = egui::FontId::proportional(10.0);
        for (k, (id, fit, loo, outlier)) in rows.iter().enumerate() {
            let x = plot.left() + w * k as f32;
            let h = |v: f64| (v / top) as f32 * plot.height();
            let bar = |x0: f32, v: f64, c: Color32| {
                painter.rect_filled(
                    egui::Rect::from_min_max(
                        egui::pos2(x0, plot.bottom() - h(v)),
                        egui::pos2(x0 + w * 0.38, plot.bottom()),
                    ),
                    0.0,
                    c,
                );
            };
            bar(
                x + w * 0.08,
                *fit,
                if *outlier {
                    Color32::LIGHT_RED
                } else {
                    Color32::from_rgb(80, 200, 120)
                },
            );
            if let Some(l) = loo {
                bar(x + w * 0.5, *l, Color32::from_rgb(120, 150, 255));
            }
            painter.text(
                egui::pos2(x + w * 0.5, rect.bottom() - 2.0),
                egui::Align2::CENTER_BOTTOM,
                id,
                font.clone(),
                Color32::GRAY,
            );
        }
        painter.text(
            rect.left_top() + egui::vec2(6.0, 2.0),
            egui::Align2::LEFT_TOP,
            format!(
                "residual per pair: fit (green) and leave-one-out (blue); top {:.3} m",
                top
            ),
            font,
            Color32::GRAY,
        );
    }

    fn survey_ui(&mut self, ui: &mut egui::Ui) {
        let picked: Vec<&str> = self.pairs().iter().map(|p| p.id.as_str()).collect();
        let waiting: Vec<Pair> = self
            .project()
            .survey
            .iter()
            .filter(|s| !picked.contains(&s.id.as_str()))
            .cloned()
            .collect();
        ui.label(format!(
            "Survey: {} GNSS points, {} not yet picked in the cloud. Pick the feature in the 3-D view and press \u{201c}pair\u{201d}, or the other way round.",
            self.session.project().survey.len(),
            waiting.len()
        ));
        let mut paired = None;
        // Both ways: its coordinate columns are wider than a narrow panel (solid bars: see
        // the pair table).
        ui.spacing_mut().scroll = egui::style::ScrollStyle::solid();
        egui::ScrollArea::both()
            .id_salt("survey list")
            .max_height(220.0)
            .show(ui, |ui| {
                egui::Grid::new("survey").striped(true).show(ui, |ui| {
                    for s in &waiting {
                        // Either order: with a pick waiting the two become a pair; without,
                        // the next pick in the 3-D view completes it (click again to cancel).
                        let waiting_for_pick =
                            self.session.pairing.awaiting() == Some(s.id.as_str());
                        let button = ui
                            .add(egui::Button::selectable(waiting_for_pick, "pair"))
                            .on_hover_text(if self.session.pairing.cloud().is_some() {
                                "Pair this surveyed point with the point picked in the 3-D view"
                            } else if waiting_for_pick {
                                "Waiting for its pick in the 3-D view; click to cancel"
                            } else {
                                "Then click its feature in the 3-D view"
                            });
                        super::name_widget(&button, egui::Role::Button, &format!("pair {}", s.id));
                        if button.clicked() {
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
            self.commands.push(Command::PairSurveyPoint(id));
        }
    }

    fn quality_ui(&self, ui: &mut egui::Ui) {
        use tiepoint_core::quality::{QUADRANTS, RINGS};
        if self.session.analysis_pending() {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label("analysing the changed pairs (zones, models, sensitivity)…");
            });
        }
        let Some(a) = self.session.analysis() else {
            if !self.session.analysis_pending() {
                ui.label("No analysis: the fit needs more pairs.");
            }
            return;
        };
        ui.label(format!("Advice: {}", a.coverage.advice));
        ui.vertical(|ui| {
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
            ui.add_space(4.0);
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
    /// Writes the quality report of the current pairs into the project's `exports/` folder,
    /// on a worker (the sensitivity study grows with the pairs); `poll_report` shows the end.
    pub(super) fn write_report(&mut self) {
        let Some(dir) = self.session.folder() else {
            self.status = Some(Err(
                "Save the project first: the report goes into its exports/ folder.".into(),
            ));
            return;
        };
        let out = dir.join("exports").join("calibration_report.html");
        let options = CalibrateOptions::new(self.model());
        let pairs = self.pairs().to_vec();
        let inputs = vec![("pairs (in the app)".to_string(), String::from("—"))];
        self.status = Some(Ok("Writing the quality report…".into()));
        self.report = Some(Job::spawn(
            "the quality report",
            super::waker(&self.ctx),
            move |progress| {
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
                    "Report written to {} (recommended model: {}).",
                    out.display(),
                    a.models.recommended
                ))
            },
        ));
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
