//! The desktop app. Until the calibration workflow lands (issue 7) this is a plain window
//! that fits the bundled sample site's pairs with the core and shows the result.

use tiepoint_core::calibrate::{CalibrateOptions, Calibration, calibrate};
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::{Pair, read_pairs_csv_str};

const SAMPLE_PAIRS: &str = include_str!("../../sample_data/ne_pairs.csv");
const SAMPLE_NAME: &str = "sample_data/ne_pairs.csv";

pub fn run() -> anyhow::Result<()> {
    let options = eframe::NativeOptions {
        viewport: eframe::egui::ViewportBuilder::default()
            .with_title("tiepoint")
            .with_inner_size([1100.0, 720.0]),
        ..Default::default()
    };
    eframe::run_native(
        "tiepoint",
        options,
        Box::new(|_cc| Ok(Box::new(SampleApp::new()))),
    )
    .map_err(|e| anyhow::anyhow!("cannot open the window: {e}"))
}

struct SampleApp {
    pairs: Vec<Pair>,
    model: Model,
    result: Result<Calibration, String>,
}

impl SampleApp {
    fn new() -> Self {
        let pairs = read_pairs_csv_str(SAMPLE_PAIRS, SAMPLE_NAME).unwrap_or_default();
        let mut app = Self {
            pairs,
            model: Model::Rigid,
            result: Err(String::new()),
        };
        app.refit();
        app
    }

    fn refit(&mut self) {
        self.result =
            calibrate(&self.pairs, &CalibrateOptions::new(self.model)).map_err(|e| e.to_string());
    }
}

impl eframe::App for SampleApp {
    fn ui(&mut self, ui: &mut eframe::egui::Ui, _frame: &mut eframe::Frame) {
        use eframe::egui;
        egui::CentralPanel::default().show(ui, |ui| {
            ui.heading("tiepoint — sample site: N McCarran Blvd & Evans Ave, Reno (sensor NE)");
            ui.label(
                "The 3-D view, the basemap and pair clicking arrive with the workflow app. \
                 Here: the bundled pairs, fitted live. Click a pair's checkbox to leave it out.",
            );
            ui.horizontal(|ui| {
                ui.label("Model:");
                let before = self.model;
                for m in Model::ALL {
                    ui.selectable_value(&mut self.model, m, m.as_str());
                }
                if self.model != before {
                    self.refit();
                }
            });
            ui.separator();
            let mut changed = false;
            match &self.result {
                Err(e) => {
                    ui.colored_label(egui::Color32::LIGHT_RED, e);
                }
                Ok(cal) => {
                    let s = &cal.sensor;
                    ui.label(format!(
                        "Sensor: lat {:.8}°, lon {:.8}°, h {:.3} m · roll {:.2}°, pitch {:.2}°, yaw {:.2}°, heading {:.2}°",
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
                    ui.separator();
                    egui::ScrollArea::vertical().show(ui, |ui| {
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
                    });
                }
            }
            if changed {
                self.refit();
            }
        });
    }
}
