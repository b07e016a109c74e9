//! Mapping frames of the capture to WGS 84 (or ENU, UTM) from the app: on a named worker
//! thread, with progress and cancel; the output appears only when complete.

use std::ops::ControlFlow;
use std::path::PathBuf;
use std::sync::Arc;

use eframe::egui;
use tiepoint_cloud::{OpenOptions, open_path};
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::mapping::{Mapper, OutputCrs};

use tiepoint_workflow::jobs::{Job, Waker};
use tiepoint_workflow::map_files::map_frames_to_file;

pub struct MapDialog {
    pub open: bool,
    from: usize,
    to: usize,
    crs: OutputCrs,
    ext: &'static str,
    /// The mapping on its worker: progress in frames, cancel, its note or error.
    job: Option<Job<String>>,
    /// Frames the running job maps.
    job_frames: usize,
    status: Option<Result<String, String>>,
}

impl Default for MapDialog {
    fn default() -> Self {
        Self {
            open: false,
            from: 0,
            to: 1,
            crs: OutputCrs::Wgs84,
            ext: "las",
            job: None,
            job_frames: 0,
            status: None,
        }
    }
}

impl MapDialog {
    pub fn ui(
        &mut self,
        ctx: &egui::Context,
        doc: Option<&CalibrationDocument>,
        capture: Option<(&PathBuf, usize)>,
        project_dir: Option<&PathBuf>,
    ) {
        if let Some(job) = &mut self.job {
            if let Some(r) = job.poll() {
                self.status = Some(r);
                self.job = None;
            } else {
                ctx.request_repaint_after(std::time::Duration::from_millis(100));
            }
        }
        let mut open = self.open;
        egui::Window::new("Map frames to the Earth")
            .open(&mut open)
            .show(ctx, |ui| {
                let (Some(doc), Some((capture, frames)), Some(dir)) = (doc, capture, project_dir)
                else {
                    ui.label("Mapping needs a capture and a calibration.");
                    return;
                };
                self.to = self.to.clamp(1, frames);
                self.from = self.from.min(self.to - 1);
                ui.horizontal(|ui| {
                    ui.label("Frames");
                    ui.add(egui::DragValue::new(&mut self.from).range(0..=frames - 1));
                    ui.label("to (excluded)");
                    ui.add(egui::DragValue::new(&mut self.to).range(1..=frames));
                    ui.label(format!("of {frames}"));
                });
                ui.horizontal(|ui| {
                    ui.label("Coordinates:");
                    ui.selectable_value(
                        &mut self.crs,
                        OutputCrs::Wgs84,
                        "WGS 84 lon/lat/h (EPSG:4979)",
                    );
                    ui.selectable_value(&mut self.crs, OutputCrs::Utm, "UTM");
                    ui.selectable_value(&mut self.crs, OutputCrs::Enu, "local ENU");
                });
                ui.horizontal(|ui| {
                    ui.label("File:");
                    for e in ["las", "laz", "csv", "parquet"] {
                        ui.selectable_value(&mut self.ext, e, e);
                    }
                });
                let out = dir.join("exports").join(format!(
                    "mapped_frames_{}_{}.{}",
                    self.from, self.to, self.ext
                ));
                ui.label(format!("Writes {}", out.display()));
                match &self.job {
                    None => {
                        if ui.button("Map").clicked() {
                            self.start(doc, capture.clone(), out, ctx);
                        }
                    }
                    Some(job) => {
                        let (done, total) = (job.progress().0, self.job_frames);
                        ui.add(
                            egui::ProgressBar::new(done as f32 / total.max(1) as f32)
                                .text(format!("{done} of {total} frames")),
                        );
                        if ui.button("Cancel").clicked() {
                            job.cancel();
                        }
                    }
                }
                super::status_ui(ui, &self.status);
            });
        self.open = open;
    }

    fn start(
        &mut self,
        doc: &CalibrationDocument,
        capture: PathBuf,
        out: PathBuf,
        ctx: &egui::Context,
    ) {
        let (doc, range, crs) = (doc.clone(), self.from..self.to, self.crs);
        let ctx = ctx.clone();
        let waker: Waker = Arc::new(move || ctx.request_repaint());
        let job = Job::spawn("the mapping", waker, move |progress| {
            let run = || -> anyhow::Result<String> {
                if let Some(parent) = out.parent() {
                    std::fs::create_dir_all(parent)?;
                }
                let options = OpenOptions::default();
                let mut source = open_path(&capture, &options, &mut |_| ControlFlow::Continue(()))?;
                let mapper = Mapper::new(&doc, crs);
                let (start, total) = (range.start, range.len());
                let points = map_frames_to_file(
                    &mut source,
                    range,
                    &options.decode,
                    &mapper,
                    &doc,
                    &out,
                    // Break when the dialog cancelled (or dropped) the job.
                    &mut |k, _| progress.report(k + 1 - start, total),
                )?;
                let mut note = format!("{points} points written to {}.", out.display());
                for w in source.read_warnings() {
                    note.push_str(&format!(" Warning: {w}."));
                }
                Ok(note)
            };
            run().map_err(|e| format!("{e:#}."))
        });
        self.status = None;
        self.job_frames = self.to - self.from;
        self.job = Some(job);
    }
}
