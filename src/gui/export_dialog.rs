//! The export dialog: pick a format, see the file before writing it, save it (native dialog,
//! or into the project's `exports/` folder when no dialog is available).

use std::path::{Path, PathBuf};
use std::sync::mpsc;

use eframe::egui;
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::export::{ExportFile, ExportFormat, export};

pub struct ExportDialog {
    pub open: bool,
    format: ExportFormat,
    preview: Vec<ExportFile>,
    status: Option<Result<String, String>>,
    picking: Option<mpsc::Receiver<Option<PathBuf>>>,
}

impl Default for ExportDialog {
    fn default() -> Self {
        Self {
            open: false,
            format: ExportFormat::Pdal,
            preview: Vec::new(),
            status: None,
            picking: None,
        }
    }
}

fn default_name(format: ExportFormat) -> String {
    match format {
        ExportFormat::Autoware => "autoware".into(),
        f => format!(
            "calibration_{}.{}",
            f.name().replace('-', "_"),
            f.extension()
        ),
    }
}

/// Writes the export's files at `target` (a file, or a folder for multi-file exports).
fn write(files: &[ExportFile], target: &Path) -> Result<String, String> {
    let save = |path: &Path, text: &str| {
        tiepoint_core::io::write_atomically(path, text.as_bytes())
            .map_err(|e| format!("Cannot write {}: {e}.", path.display()))
    };
    match files {
        [one] if one.name.is_empty() => {
            save(target, &one.text)?;
            Ok(format!("Saved {}.", target.display()))
        }
        many => {
            std::fs::create_dir_all(target)
                .map_err(|e| format!("Cannot create the folder {}: {e}.", target.display()))?;
            for f in many {
                save(&target.join(f.name), &f.text)?;
            }
            Ok(format!(
                "Saved {} files in {}.",
                many.len(),
                target.display()
            ))
        }
    }
}

impl ExportDialog {
    pub fn ui(
        &mut self,
        ctx: &egui::Context,
        doc: Option<&CalibrationDocument>,
        project_dir: Option<&Path>,
    ) {
        if let Some(rx) = &self.picking {
            match rx.try_recv() {
                Ok(Some(path)) => {
                    self.status = Some(write(&self.preview, &path));
                    self.picking = None;
                }
                Ok(None) => {
                    self.status = Some(Err("No file was chosen (or no file dialog is available here: use \"Save to the project folder\").".into()));
                    self.picking = None;
                }
                Err(mpsc::TryRecvError::Empty) => {}
                Err(mpsc::TryRecvError::Disconnected) => self.picking = None,
            }
        }
        let mut open = self.open;
        egui::Window::new("Export calibration")
            .open(&mut open)
            .default_width(720.0)
            .show(ctx, |ui| {
                let Some(doc) = doc else {
                    ui.label("There is no calibration to export yet: the fit needs more pairs.");
                    return;
                };
                ui.horizontal(|ui| {
                    ui.label("Format:");
                    egui::ComboBox::from_id_salt("export_format")
                        .selected_text(self.format.name())
                        .show_ui(ui, |ui| {
                            for f in ExportFormat::ALL {
                                ui.selectable_value(&mut self.format, f, f.name());
                            }
                        });
                });
                // The preview is the file itself, rebuilt every frame from the current fit.
                self.preview = export(doc, self.format);
                egui::ScrollArea::vertical()
                    .max_height(380.0)
                    .show(ui, |ui| {
                        for f in &self.preview {
                            if !f.name.is_empty() {
                                ui.strong(f.name);
                            }
                            let mut text = f.text.as_str();
                            ui.add(
                                egui::TextEdit::multiline(&mut text)
                                    .font(egui::TextStyle::Monospace)
                                    .desired_width(f32::INFINITY),
                            );
                        }
                    });
                ui.horizontal(|ui| {
                    let busy = self.picking.is_some();
                    if ui
                        .add_enabled(!busy, egui::Button::new("Save as…"))
                        .clicked()
                    {
                        let (tx, rx) = mpsc::channel();
                        let name = default_name(self.format);
                        let folder = self.preview.len() > 1;
                        let ctx = ctx.clone();
                        // The native dialog blocks its thread until it closes: not the UI's.
                        let spawned = std::thread::Builder::new()
                            .name("tiepoint-file-dialog".into())
                            .spawn(move || {
                                let dialog = rfd::FileDialog::new().set_file_name(&name);
                                let picked = if folder {
                                    dialog.pick_folder()
                                } else {
                                    dialog.save_file()
                                };
                                let _ = tx.send(picked);
                                ctx.request_repaint();
                            });
                        match spawned {
                            Ok(_) => self.picking = Some(rx),
                            Err(e) => {
                                self.status = Some(Err(format!("Cannot open a file dialog: {e}.")))
                            }
                        }
                    }
                    if let Some(dir) = project_dir
                        && ui.button("Save to the project folder").clicked()
                    {
                        let target = dir.join("exports").join(default_name(self.format));
                        if let Some(parent) = target.parent() {
                            let _ = std::fs::create_dir_all(parent);
                        }
                        self.status = Some(write(&self.preview, &target));
                    }
                    if busy {
                        ui.spinner();
                    }
                });
                super::status_ui(ui, &self.status);
            });
        self.open = open;
    }
}
