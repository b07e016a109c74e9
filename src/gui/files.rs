//! The file dialogs the menus open and where Save goes; recently opened files (`~/.config/tiepoint/recent.json`).

use std::path::{Path, PathBuf};

use super::file_chooser::{Chooser, Pick, Request};
use super::{App, Ask};
use eframe::egui;

impl App {
    /// Opens a file dialog (the desktop's, or the built-in one where there is none);
    /// `poll_dialog` acts on the answer.
    pub(super) fn ask(&mut self, what: Ask, ctx: &egui::Context) {
        if self.asking.is_some() {
            return;
        }
        let request = match what {
            Ask::OpenProject => Request::new("Open a tiepoint project", Pick::OpenFile)
                .filter("tiepoint projects", &["json"]),
            Ask::OpenCapture => Request::new("Open a capture or a point cloud", Pick::OpenFile)
                .filter(
                    "captures and point clouds",
                    &[
                        "pcap", "pcapng", "db3", "mcap", "yaml", "pcd", "las", "laz", "ply", "csv",
                        "xyz", "txt",
                    ],
                ),
            Ask::SaveAs => Request::new(
                "Save the project",
                Pick::SaveFile {
                    name: self.save_as_name(),
                },
            )
            .filter("tiepoint projects", &["json"]),
            Ask::ImportSurvey => Request::new("Import a GNSS survey", Pick::OpenFile)
                .filter("survey CSV (PAIRS.csv)", &["csv"]),
        };
        // Start where the work is: the project's folder, else the capture's — but never the
        // bundled sample site's, which stays as shipped (the home folder instead).
        let bundled = crate::sample_site::find().and_then(|d| d.canonicalize().ok());
        let here = self
            .session
            .folder()
            .or_else(|| {
                self.loader
                    .as_ref()
                    .and_then(|l| l.path.parent().map(Path::to_path_buf))
            })
            .filter(|d| d.canonicalize().ok() != bundled || bundled.is_none())
            .or_else(tiepoint_core::dirs::home);
        let request = request.starting_in(here);
        self.asking = Some((what, Chooser::open(request, ctx)));
    }

    /// The name *Save as…* proposes: the project's own file name, else one made from the
    /// project's name ("autzen_sensor.json").
    fn save_as_name(&self) -> String {
        if let Some(name) = self.session.path().and_then(|p| p.file_name()) {
            return name.to_string_lossy().into_owned();
        }
        match tiepoint_core::export::name_part(&self.project().name) {
            n if n.is_empty() => "project.json".into(),
            n => format!("{n}.json"),
        }
    }

    pub(super) fn poll_dialog(&mut self, ctx: &egui::Context) {
        let Some((what, chooser)) = &mut self.asking else {
            return;
        };
        let what = *what;
        let Some(answer) = chooser.ui(ctx) else {
            return;
        };
        self.asking = None;
        let Some(path) = answer else {
            self.status = Some(Ok("No file chosen.".into()));
            return;
        };
        match what {
            Ask::OpenProject => self.open_project(&path, ctx),
            Ask::OpenCapture => self.open_capture(&path, ctx),
            Ask::SaveAs => self.save(Some(path)),
            Ask::ImportSurvey => self.import_survey(&path),
        }
    }

    /// Ctrl+S: saves where the project lives, or asks where when it never was saved. The
    /// bundled sample site stays as shipped: work on it is saved as a new project.
    pub(super) fn save_or_ask(&mut self, ctx: &egui::Context) {
        let bundled =
            crate::sample_site::find().and_then(|d| d.join("project.json").canonicalize().ok());
        let here = self.session.path().and_then(|p| p.canonicalize().ok());
        if bundled.is_some() && bundled == here {
            self.status = Some(Ok(
                "The sample site stays as shipped: choose where to save your project.".into(),
            ));
            self.ask(Ask::SaveAs, ctx);
        } else if self.session.path().is_some() {
            self.save(None);
        } else {
            self.ask(Ask::SaveAs, ctx);
        }
    }
}

/// Recently opened projects and captures, newest first (`~/.config/tiepoint/recent.json`).
fn recent_path() -> Option<PathBuf> {
    tiepoint_core::dirs::config_dir().map(|c| c.join("recent.json"))
}

pub(super) fn load_recent() -> Vec<PathBuf> {
    recent_path()
        .and_then(|p| std::fs::read_to_string(p).ok())
        .and_then(|t| serde_json::from_str(&t).ok())
        .unwrap_or_default()
}

pub(super) fn remember_recent(recent: &mut Vec<PathBuf>, path: &Path) {
    let path = path.canonicalize().unwrap_or_else(|_| path.to_path_buf());
    recent.retain(|p| *p != path);
    recent.insert(0, path);
    recent.truncate(10);
    if let Some(file) = recent_path() {
        let _ = file.parent().map(std::fs::create_dir_all);
        let _ = tiepoint_core::io::write_atomically(
            &file,
            serde_json::to_string_pretty(&recent)
                .unwrap_or_default()
                .as_bytes(),
        );
    }
}
