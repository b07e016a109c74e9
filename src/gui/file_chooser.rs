//! Choosing a file or a folder: the desktop's own dialog (its portal, or zenity) on a thread
//! of its own, since it blocks the one it runs on — or, where the desktop has none (a window
//! manager without a portal, a cabinet computer, CI), tiepoint's own, drawn in the window.
//! Both answer through [`Chooser::ui`], so a caller never knows which one the user saw.
//!
//! `TIEPOINT_FILE_DIALOG=builtin` (or `native`) overrides the choice.

use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use eframe::egui;
use tiepoint_workflow::jobs::Job;

use super::{name_widget, waker};

/// What is being chosen.
#[derive(Clone, Debug, PartialEq)]
pub enum Pick {
    /// An existing file.
    OpenFile,
    /// A file to write, suggested name first.
    SaveFile { name: String },
    /// A folder (to write several files into, or a folder of tiles).
    Folder,
}

/// One question to the user.
#[derive(Clone, Debug, PartialEq)]
pub struct Request {
    /// The dialog's title, e.g. "Save the project".
    pub title: String,
    pub pick: Pick,
    /// (what they are, their extensions without the dot): which files are listed.
    pub filter: Option<(String, Vec<String>)>,
    /// The folder to start in (the project's, the typed path's); else where the last choice
    /// was made.
    pub start: Option<PathBuf>,
}

impl Request {
    pub fn new(title: &str, pick: Pick) -> Self {
        Self {
            title: title.to_string(),
            pick,
            filter: None,
            start: None,
        }
    }

    pub fn starting_in(mut self, folder: Option<PathBuf>) -> Self {
        self.start = folder.filter(|d| d.is_dir());
        self
    }

    pub fn filter(mut self, what: &str, extensions: &[&str]) -> Self {
        self.filter = Some((
            what.to_string(),
            extensions.iter().map(|e| e.to_string()).collect(),
        ));
        self
    }
}

/// Set once the desktop's dialog answered "nothing" faster than a person can cancel: there
/// is none, and the built-in one is used from then on.
static NATIVE_MISSING: AtomicBool = AtomicBool::new(false);
/// Tests use the built-in dialog whatever the desktop offers.
static BUILTIN_ONLY: AtomicBool = AtomicBool::new(false);
/// Where the last choice was made: the next dialog starts there.
static LAST_FOLDER: Mutex<Option<PathBuf>> = Mutex::new(None);

/// An answer of "nothing" sooner than this after opening is the desktop failing, not a
/// person pressing Cancel.
const TOO_FAST_TO_BE_A_PERSON: Duration = Duration::from_millis(400);

/// From now on, only the built-in dialog (tests: what CI's desktop has anyway).
#[cfg(test)]
pub fn use_builtin_only() {
    BUILTIN_ONLY.store(true, Ordering::Relaxed);
}

/// Whether the desktop offers a file dialog: a portal running, or zenity / kdialog (what
/// rfd falls back to) on the PATH.
fn native_available() -> bool {
    match std::env::var("TIEPOINT_FILE_DIALOG").as_deref() {
        Ok("builtin") => return false,
        Ok("native") => return true,
        _ => {}
    }
    if BUILTIN_ONLY.load(Ordering::Relaxed) || NATIVE_MISSING.load(Ordering::Relaxed) {
        return false;
    }
    if !cfg!(target_os = "linux") {
        return true;
    }
    let on_path = |exe: &str| {
        std::env::var_os("PATH")
            .is_some_and(|p| std::env::split_paths(&p).any(|d| d.join(exe).is_file()))
    };
    on_path("zenity") || on_path("kdialog") || portal_running()
}

/// Whether an xdg-desktop-portal process runs (its name is cut to 15 bytes in `comm`).
fn portal_running() -> bool {
    std::fs::read_dir("/proc").is_ok_and(|entries| {
        entries.filter_map(Result::ok).any(|e| {
            std::fs::read_to_string(e.path().join("comm"))
                .is_ok_and(|c| c.trim_end().starts_with("xdg-desktop-por"))
        })
    })
}

/// A file dialog in progress.
pub enum Chooser {
    Native {
        /// The answer, and how long the desktop took to give it.
        job: Job<(Option<PathBuf>, Duration)>,
        request: Request,
    },
    Builtin(Box<Browser>),
}

impl Chooser {
    /// Opens the desktop's dialog where there is one, else the built-in one.
    pub fn open(request: Request, ctx: &egui::Context) -> Self {
        if !native_available() {
            return Self::Builtin(Box::new(Browser::new(request)));
        }
        let r = request.clone();
        let start = request.start.clone().or_else(last_folder);
        let job = Job::spawn("the file dialog", waker(ctx), move |_| {
            // Timed here, not when the window polls: a slow frame must not make a missing
            // dialog look like a person's Cancel.
            let opened = Instant::now();
            let mut d = rfd::FileDialog::new().set_title(&r.title);
            if let Some(dir) = start {
                d = d.set_directory(dir);
            }
            if let Some((what, ext)) = &r.filter {
                d = d.add_filter(what, ext);
            }
            let answer = match &r.pick {
                Pick::OpenFile => d.pick_file(),
                Pick::SaveFile { name } => d.set_file_name(name).save_file(),
                Pick::Folder => d.pick_folder(),
            };
            Ok((answer, opened.elapsed()))
        });
        Self::Native { job, request }
    }

    /// Polls the desktop's dialog or draws the built-in one. `Some(answer)` once the user
    /// is done: `Some(None)` when they cancelled.
    pub fn ui(&mut self, ctx: &egui::Context) -> Option<Option<PathBuf>> {
        let answer = match self {
            Self::Native { job, request } => match job.poll()? {
                Ok((Some(path), _)) => Some(path),
                Ok((None, took)) if took < TOO_FAST_TO_BE_A_PERSON => {
                    NATIVE_MISSING.store(true, Ordering::Relaxed);
                    let request = request.clone();
                    *self = Self::Builtin(Box::new(Browser::new(request)));
                    return None;
                }
                // The dialog failed to run at all: the built-in one instead.
                Err(_) => {
                    NATIVE_MISSING.store(true, Ordering::Relaxed);
                    let request = request.clone();
                    *self = Self::Builtin(Box::new(Browser::new(request)));
                    return None;
                }
                Ok((None, _)) => None,
            },
            Self::Builtin(b) => b.ui(ctx)?,
        };
        if let Some(p) = &answer {
            let folder = if p.is_dir() {
                Some(p.as_path())
            } else {
                p.parent()
            };
            if let (Some(f), Ok(mut last)) = (folder, LAST_FOLDER.lock()) {
                *last = Some(f.to_path_buf());
            }
        }
        Some(answer)
    }
}

fn open_marker() -> egui::Id {
    egui::Id::unique("tiepoint built-in file dialog open")
}

/// Whether the built-in dialog was drawn in this frame or the last: Esc is then its own
/// (it closes the dialog, not the windows and picks behind it).
pub fn is_open(ctx: &egui::Context) -> bool {
    let shown: Option<u64> = ctx.data(|d| d.get_temp(open_marker()));
    shown.is_some_and(|f| f + 1 >= ctx.cumulative_frame_nr())
}

fn last_folder() -> Option<PathBuf> {
    LAST_FOLDER.lock().ok().and_then(|l| l.clone())
}

/// One entry of a folder.
#[derive(Clone, Debug)]
struct Entry {
    name: String,
    is_dir: bool,
    bytes: u64,
}

/// Entries listed at most (a folder of a million tiles must not stall the dialog).
const MAX_ENTRIES: usize = 5000;

/// A folder's entries, folders first, then by name (case-insensitive); hidden ones left out.
fn list(dir: &Path) -> Result<(Vec<Entry>, bool), String> {
    let read = std::fs::read_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let mut out = Vec::new();
    let mut cut = false;
    for e in read.filter_map(Result::ok) {
        if out.len() == MAX_ENTRIES {
            cut = true;
            break;
        }
        let name = e.file_name().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue;
        }
        // Follows links: a link to a folder is a folder.
        let meta = std::fs::metadata(e.path()).ok();
        out.push(Entry {
            name,
            is_dir: meta.as_ref().is_some_and(|m| m.is_dir()),
            bytes: meta.map_or(0, |m| m.len()),
        });
    }
    out.sort_by(|a, b| {
        b.is_dir
            .cmp(&a.is_dir)
            .then_with(|| a.name.to_lowercase().cmp(&b.name.to_lowercase()))
    });
    Ok((out, cut))
}

/// tiepoint's own file dialog: a folder's entries, a path that can be typed or pasted, a
/// file name for saving; Enter accepts, Esc cancels.
pub struct Browser {
    request: Request,
    /// The folder shown.
    folder: PathBuf,
    /// The path field: the folder shown, or what the user typed there.
    folder_text: String,
    /// The file name (saving), or the entry chosen.
    name: String,
    listing: Option<Job<(Vec<Entry>, bool)>>,
    entries: Vec<Entry>,
    cut: bool,
    show_all: bool,
    error: Option<String>,
    /// The file the user was told exists; saving it again replaces it.
    confirm_replace: Option<PathBuf>,
    focus_name: bool,
}

impl Browser {
    pub fn new(request: Request) -> Self {
        let folder = request
            .start
            .clone()
            .or_else(last_folder)
            .filter(|d| d.is_dir())
            .or_else(|| std::env::current_dir().ok())
            .or_else(tiepoint_core::dirs::home)
            .unwrap_or_else(|| PathBuf::from("/"));
        let name = match &request.pick {
            Pick::SaveFile { name } => name.clone(),
            _ => String::new(),
        };
        let mut b = Self {
            request,
            folder_text: folder.display().to_string(),
            folder: folder.clone(),
            name,
            listing: None,
            entries: Vec::new(),
            cut: false,
            show_all: false,
            error: None,
            confirm_replace: None,
            focus_name: true,
        };
        b.go(folder);
        b
    }

    /// Shows `folder` (listed on a worker).
    fn go(&mut self, folder: PathBuf) {
        self.folder_text = folder.display().to_string();
        self.folder = folder.clone();
        self.error = None;
        self.confirm_replace = None;
        self.listing = Some(Job::spawn(
            "listing a folder",
            tiepoint_workflow::jobs::no_waker(),
            move |_| list(&folder),
        ));
    }

    /// Types `text` into the path field and presses Enter (tests).
    #[cfg(test)]
    pub fn type_folder(&mut self, text: &str) {
        self.folder_text = text.to_string();
        self.folder_entered();
    }

    /// Sets the file name field (tests).
    #[cfg(test)]
    pub fn set_name(&mut self, name: &str) {
        self.name = name.to_string();
    }

    fn folder_entered(&mut self) {
        // A relative path is taken from the folder shown, not the program's own.
        let typed = self.folder.join(expand_home(self.folder_text.trim()));
        if typed.is_dir() {
            self.go(typed);
        } else if typed.is_file() && typed.parent().is_some() {
            // A whole file path pasted: its folder, and the file chosen.
            let name = typed.file_name().map(|n| n.to_string_lossy().into_owned());
            self.go(typed.parent().map(Path::to_path_buf).unwrap_or_default());
            self.name = name.unwrap_or_default();
        } else if let Some(parent) = typed.parent().filter(|p| p.is_dir())
            && matches!(self.request.pick, Pick::SaveFile { .. })
        {
            // A new file's whole path pasted, to save into.
            let name = typed.file_name().map(|n| n.to_string_lossy().into_owned());
            self.go(parent.to_path_buf());
            self.name = name.unwrap_or_default();
        } else {
            self.error = Some(format!("{}: no such folder.", typed.display()));
        }
    }

    fn matches(&self, e: &Entry) -> bool {
        if e.is_dir || self.show_all {
            return true;
        }
        let Some((_, exts)) = &self.request.filter else {
            return true;
        };
        let lower = e.name.to_lowercase();
        exts.iter()
            .any(|x| lower.ends_with(&format!(".{}", x.to_lowercase())))
    }

    /// What pressing the main button gives now, or why it cannot.
    fn answer(&mut self) -> Result<PathBuf, String> {
        let name = self.name.trim();
        let chosen = (!name.is_empty()).then(|| self.folder.join(expand_home(name)));
        match &self.request.pick {
            Pick::Folder => Ok(chosen.filter(|p| p.is_dir()).unwrap_or(self.folder.clone())),
            Pick::OpenFile => match chosen {
                Some(p) if p.is_file() => Ok(p),
                Some(p) => Err(format!("{}: no such file.", p.display())),
                None => Err("Choose a file in the list (or type its name).".into()),
            },
            Pick::SaveFile { .. } => {
                let Some(mut p) = chosen else {
                    return Err("Type a file name to save as.".into());
                };
                if p.is_dir() {
                    return Err(format!(
                        "{} is a folder: type a file name to save as.",
                        p.display()
                    ));
                }
                // The filter's extension, if the name has none.
                if p.extension().is_none()
                    && let Some((_, exts)) = &self.request.filter
                    && let Some(first) = exts.first()
                {
                    p.set_extension(first);
                }
                if p.exists() && self.confirm_replace.as_ref() != Some(&p) {
                    self.confirm_replace = Some(p.clone());
                    return Err(format!(
                        "{} exists: press Save again to replace it.",
                        p.display()
                    ));
                }
                match p.parent() {
                    Some(d) if d.is_dir() => Ok(p),
                    _ => Err(format!("{}: the folder does not exist.", p.display())),
                }
            }
        }
    }

    /// Draws the dialog; `Some(answer)` once the user is done.
    pub fn ui(&mut self, ctx: &egui::Context) -> Option<Option<PathBuf>> {
        // Esc is this dialog's while it is open (see `is_open`).
        let frame = ctx.cumulative_frame_nr();
        ctx.data_mut(|d| d.insert_temp(open_marker(), frame));
        if let Some(job) = &mut self.listing {
            match job.poll() {
                Some(Ok((entries, cut))) => {
                    (self.entries, self.cut) = (entries, cut);
                    self.listing = None;
                }
                Some(Err(e)) => {
                    self.entries.clear();
                    self.error = Some(format!("{e}."));
                    self.listing = None;
                }
                None => ctx.request_repaint_after(Duration::from_millis(30)),
            }
        }
        let mut done = None;
        let mut go_to = None;
        let accept_label = match self.request.pick {
            Pick::OpenFile => "Open",
            Pick::SaveFile { .. } => "Save",
            Pick::Folder => "Choose",
        };
        let modal = egui::Modal::new(egui::Id::unique("built-in file dialog")).show(ctx, |ui| {
            ui.set_width(620.0);
            ui.heading(&self.request.title);
            ui.horizontal(|ui| {
                if ui.button("Up").on_hover_text("The folder above").clicked()
                    && let Some(p) = self.folder.parent()
                {
                    go_to = Some(p.to_path_buf());
                }
                if ui.button("Home").clicked()
                    && let Some(h) = tiepoint_core::dirs::home()
                {
                    go_to = Some(h);
                }
                let field = ui.add(
                    egui::TextEdit::singleline(&mut self.folder_text).desired_width(f32::INFINITY),
                );
                name_widget(&field, egui::Role::TextInput, "folder");
                if field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter)) {
                    self.folder_entered();
                }
            });
            let shown: Vec<usize> = (0..self.entries.len())
                .filter(|&i| self.matches(&self.entries[i]))
                .collect();
            let row = ui.text_style_height(&egui::TextStyle::Body) + ui.spacing().item_spacing.y;
            egui::ScrollArea::vertical()
                .max_height(300.0)
                .min_scrolled_height(300.0)
                .auto_shrink([false, false])
                // Only the rows in sight are laid out (a folder of thousands of files).
                .show_rows(ui, row, shown.len().max(1), |ui, rows| {
                    if self.listing.is_some() {
                        ui.spinner();
                    }
                    if shown.is_empty() && self.listing.is_none() {
                        ui.weak("(nothing here)");
                    }
                    for &i in shown.get(rows).unwrap_or_default() {
                        let e = self.entries[i].clone();
                        let label = if e.is_dir {
                            format!("{}/", e.name)
                        } else {
                            format!("    {}  ({})", e.name, human_bytes(e.bytes))
                        };
                        let r = ui.selectable_label(self.name == e.name, label);
                        if r.double_clicked() {
                            if e.is_dir {
                                go_to = Some(self.folder.join(&e.name));
                            } else {
                                self.name = e.name.clone();
                                done = Some(true);
                            }
                        } else if r.clicked() {
                            self.name = e.name.clone();
                            self.confirm_replace = None;
                        }
                    }
                });
            if self.cut {
                ui.weak(format!(
                    "Only the first {MAX_ENTRIES} entries are listed: type the name."
                ));
            }
            ui.horizontal(|ui| {
                let label = match self.request.pick {
                    Pick::SaveFile { .. } => "File name:",
                    Pick::Folder => "Folder:",
                    _ => "Name:",
                };
                ui.label(label);
                let field =
                    ui.add(egui::TextEdit::singleline(&mut self.name).desired_width(f32::INFINITY));
                name_widget(&field, egui::Role::TextInput, "file name");
                if std::mem::take(&mut self.focus_name) {
                    field.request_focus();
                }
                if field.changed() {
                    self.confirm_replace = None;
                }
                if field.lost_focus() && ui.input(|i| i.key_pressed(egui::Key::Enter)) {
                    done = Some(true);
                }
            });
            ui.horizontal(|ui| {
                if let Some((what, exts)) = &self.request.filter {
                    ui.weak(format!("{what} (.{})", exts.join(", .")));
                    ui.checkbox(&mut self.show_all, "all files");
                }
            });
            super::sentence_row(ui, self.error.as_deref(), ui.available_width());
            ui.separator();
            ui.horizontal(|ui| {
                if ui.button(accept_label).clicked() {
                    done = Some(true);
                }
                if ui.button("Cancel").clicked() {
                    done = Some(false);
                }
                ui.weak(format!("in {}", self.folder.display()));
            });
        });
        if modal.should_close() && done.is_none() {
            done = Some(false);
        }
        if let Some(p) = go_to {
            self.go(p);
            // A name typed for saving goes along; a chosen entry belonged to the old folder.
            if !matches!(self.request.pick, Pick::SaveFile { .. }) {
                self.name.clear();
            }
        }
        let done = done?;
        // A folder chosen where a file is wanted: go into it.
        let named = self.folder.join(expand_home(self.name.trim()));
        if done
            && !self.name.trim().is_empty()
            && named.is_dir()
            && matches!(self.request.pick, Pick::OpenFile | Pick::SaveFile { .. })
        {
            self.go(named);
            // The folder was typed where the name goes: the suggested name comes back.
            self.name = match &self.request.pick {
                Pick::SaveFile { name } => name.clone(),
                _ => String::new(),
            };
            self.focus_name = true;
            return None;
        }
        match done {
            false => Some(None),
            true => match self.answer() {
                Ok(p) => Some(Some(p)),
                Err(why) => {
                    self.error = Some(why);
                    // Typing goes on in the field, not into the views behind.
                    self.focus_name = true;
                    None
                }
            },
        }
    }
}

/// `~/x` → `$HOME/x`.
fn expand_home(text: &str) -> PathBuf {
    match (text.strip_prefix("~/"), tiepoint_core::dirs::home()) {
        (Some(rest), Some(home)) => home.join(rest),
        _ => PathBuf::from(text),
    }
}

fn human_bytes(n: u64) -> String {
    match n {
        n if n >= 1 << 30 => format!("{:.1} GB", n as f64 / f64::from(1u32 << 30)),
        n if n >= 1 << 20 => format!("{:.1} MB", n as f64 / f64::from(1u32 << 20)),
        n if n >= 1 << 10 => format!("{:.0} kB", n as f64 / 1024.0),
        n => format!("{n} B"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wait_listed(b: &mut Browser, ctx: &egui::Context) {
        for _ in 0..500 {
            if b.listing.is_none() {
                return;
            }
            let _ = ctx.run_ui(Default::default(), |ui| {
                b.ui(ui.ctx());
            });
            std::thread::sleep(Duration::from_millis(2));
        }
        panic!("the folder was never listed");
    }

    /// The built-in dialog on a real folder: it lists folders first and only the files of its
    /// filter, goes into a pasted path, refuses a missing file, asks before replacing, and
    /// gives the save name the filter's extension.
    #[test]
    fn the_built_in_dialog_lists_navigates_and_asks_before_replacing() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("exports")).unwrap();
        std::fs::write(dir.path().join("b.json"), "{}").unwrap();
        std::fs::write(dir.path().join("a.txt"), "x").unwrap();
        std::fs::write(dir.path().join(".hidden.json"), "x").unwrap();
        let ctx = egui::Context::default();
        let mut open = Browser::new(
            Request::new("Open a project", Pick::OpenFile).filter("projects", &["json"]),
        );
        open.type_folder(&dir.path().display().to_string());
        wait_listed(&mut open, &ctx);
        let shown: Vec<&str> = open
            .entries
            .iter()
            .filter(|e| open.matches(e))
            .map(|e| e.name.as_str())
            .collect();
        assert_eq!(shown, ["exports", "b.json"]);
        open.set_name("missing.json");
        assert!(open.answer().unwrap_err().contains("no such file"));
        open.set_name("b.json");
        assert_eq!(open.answer().unwrap(), dir.path().join("b.json"));

        let mut save = Browser::new(
            Request::new(
                "Save",
                Pick::SaveFile {
                    name: "project.json".into(),
                },
            )
            .filter("projects", &["json"]),
        );
        // A whole path pasted into the folder field: its folder, and the name.
        save.type_folder(&dir.path().join("b.json").display().to_string());
        assert_eq!(save.name, "b.json");
        let first = save.answer().unwrap_err();
        assert!(first.contains("press Save again to replace"), "{first}");
        assert_eq!(save.answer().unwrap(), dir.path().join("b.json"));
        save.set_name("new");
        assert_eq!(save.answer().unwrap(), dir.path().join("new.json"));
        save.set_name("exports");
        assert!(save.answer().unwrap_err().contains("is a folder"));
        save.type_folder("/no/such/folder/anywhere");
        assert!(save.error.as_deref().unwrap().contains("no such folder"));
        let mut folder = Browser::new(Request::new("Export into", Pick::Folder));
        folder.type_folder(&dir.path().display().to_string());
        assert_eq!(folder.answer().unwrap(), dir.path());
    }
}
