//! The desktop app. Until the calibration workflow lands (issue 7) this is a plain window on
//! the bundled sample site: its captures described, the starter pairs of the first sensor
//! fitted live (toggle pairs, switch models), and the surveyed points still to be picked.

mod export_dialog;
mod map_dialog;

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use export_dialog::ExportDialog;
use map_dialog::MapDialog;
use tiepoint_core::calibration::CalibrationDocument;

use tiepoint_cloud::{CloudSource, OpenOptions, open_path};
use tiepoint_core::calibrate::{CalibrateOptions, Calibration, calibrate};
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::{Pair, read_pairs_csv};

pub fn run() -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default()
            .with_title("tiepoint")
            .with_inner_size([1180.0, 760.0]),
        ..Default::default()
    };
    eframe::run_native(
        "tiepoint",
        options,
        Box::new(|_cc| Ok(Box::new(SampleApp::new(find_site())))),
    )
    .map_err(|e| anyhow::anyhow!("cannot open the window: {e}"))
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
}

impl SampleApp {
    fn new(site: Option<PathBuf>) -> Self {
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
        };
        match site {
            Some(dir) => app.load(&dir),
            None => app.problems.push("The sample site is missing: run `tiepoint simulate --out sample_data/site` in the source folder.".into()),
        }
        app.refit();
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

    fn document(&self) -> Option<CalibrationDocument> {
        self.result
            .as_ref()
            .ok()
            .map(|c| CalibrationDocument::new(c, &self.pairs, crate::cli::GENERATOR))
    }
}

impl eframe::App for SampleApp {
    fn ui(&mut self, ui: &mut eframe::egui::Ui, _frame: &mut eframe::Frame) {
        use eframe::egui;
        let ctx = ui.ctx().clone();
        let doc = self.document();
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
        egui::CentralPanel::default().show(ui, |ui| {
            ui.heading(format!("tiepoint — {}", if self.name.is_empty() { "no site" } else { &self.name }));
            ui.label("The 3-D view, the basemap and clicking pairs arrive with the workflow app. Here: the bundled site's captures, the first sensor's starter pairs fitted live, and the survey points still to pick.");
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
            egui::ScrollArea::vertical().max_height(220.0).show(ui, |ui| {
                egui::Grid::new("survey").striped(true).show(ui, |ui| {
                    for s in waiting {
                        ui.label(&s.id);
                        ui.label(&s.label);
                        ui.label(format!("{:.8}°, {:.8}°", s.lat_deg, s.lon_deg));
                        ui.label(s.h_m.map_or("—".into(), |h| format!("h {h:.3} m")));
                        ui.end_row();
                    }
                });
            });
        });
    }
}
