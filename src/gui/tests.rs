//! The real app driven through egui_kittest on the CPU adapter (lavapipe): the sample site
//! opened, a pair added by clicking a pole in the 3-D view and on the map, pairs toggled,
//! edited, deleted, undone and redone, the project saved and reopened, a crash recovered,
//! and snapshots of the main screen. On CI (`CI=true`) a missing adapter is a failure.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use eframe::egui::{self, Pos2};
use egui_kittest::Harness;
use egui_kittest::kittest::{NodeT, Queryable};
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::Geodetic;

use super::{App, Start};

/// A copy of the sample site in a temporary folder (the tests write projects there).
fn site_copy() -> (tempfile::TempDir, PathBuf) {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site");
    let dir = tempfile::tempdir().unwrap();
    copy_dir(&src, dir.path());
    let project = dir.path().join("project.json");
    (dir, project)
}

fn copy_dir(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap().flatten() {
        let target = to.join(e.file_name());
        if e.path().is_dir() {
            copy_dir(&e.path(), &target);
        } else if !e.file_name().to_string_lossy().contains("autosave") {
            std::fs::copy(e.path(), target).unwrap();
        }
    }
}

/// A harness on the CPU adapter, or None (skipped) when there is none outside CI.
fn harness(start: Start) -> Option<Harness<'static, App>> {
    let mut h = harness_with(start, tiepoint_workflow::fitting::default_fit())?;
    h.settle();
    Some(h)
}

/// Steps that also wait for the session's fits: they run on a worker, so what an edit does
/// to the fit shows a few milliseconds (frames) later.
trait Settled {
    /// Steps until the fit and analysis answer the last edit.
    fn settle(&mut self);
    fn step_settled(&mut self);
    fn run_steps_settled(&mut self, n: usize);
}

impl Settled for Harness<'static, App> {
    fn settle(&mut self) {
        let deadline = Instant::now() + Duration::from_secs(60);
        while self.state().session.fit_pending() || self.state().session.analysis_pending() {
            assert!(
                Instant::now() < deadline,
                "the fit never arrived (fit pending {}, analysis pending {}): {:?}",
                self.state().session.fit_pending(),
                self.state().session.analysis_pending(),
                self.state().session.fit().as_ref().err()
            );
            std::thread::sleep(Duration::from_millis(2));
            self.step();
        }
    }

    fn step_settled(&mut self) {
        self.step();
        self.settle();
    }

    fn run_steps_settled(&mut self, n: usize) {
        self.run_steps(n);
        self.settle();
    }
}

/// Keeps the user's autosaves, recent files and tile cache out of the tests: set once, before
/// any test thread of this module reads them.
fn private_home() {
    static HOME: std::sync::Once = std::sync::Once::new();
    HOME.call_once(|| {
        let home = std::env::temp_dir().join(format!("tiepoint-gui-tests-{}", std::process::id()));
        // SAFETY: runs once, before the harnesses (and their threads) exist.
        unsafe {
            std::env::set_var("XDG_CONFIG_HOME", home.join("config"));
            std::env::set_var("XDG_DATA_HOME", home.join("data"));
            // A capture without a project shows OpenStreetMap: its (failing, offline) tile
            // requests must not fill the user's cache either.
            std::env::set_var("XDG_CACHE_HOME", home.join("cache"));
        }
    });
}

/// A harness whose fits use `fit` (a solver forced to fail or never to end).
fn harness_with(
    start: Start,
    fit: tiepoint_workflow::fitting::FitFn,
) -> Option<Harness<'static, App>> {
    let has_adapter = tiepoint_render::Offscreen::new(tiepoint_render::AdapterChoice::Cpu).is_ok();
    if !has_adapter {
        assert!(
            std::env::var_os("CI").is_none(),
            "no CPU adapter on CI: .ci/run must install mesa-vulkan-drivers"
        );
        eprintln!("skipping: no CPU adapter (apt-get install mesa-vulkan-drivers)");
        return None;
    }
    private_home();
    let mut h = Harness::builder()
        .with_size(egui::vec2(1600.0, 960.0))
        .wgpu()
        .build_eframe(move |cc| App::new(&cc.egui_ctx, start, fit));
    wait_unsettled(&mut h, "frames decoded", |app| app.view.has_points());
    Some(h)
}

/// Steps until `done`, at most 30 s of wall time.
fn wait(h: &mut Harness<'static, App>, what: &str, done: impl Fn(&App) -> bool) {
    wait_unsettled(h, what, done);
    h.settle();
}

/// Like `wait`, without waiting for the fits (for a solver that never ends).
fn wait_unsettled(h: &mut Harness<'static, App>, what: &str, done: impl Fn(&App) -> bool) {
    let deadline = Instant::now() + Duration::from_secs(30);
    while !done(h.state()) {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        h.step();
        std::thread::sleep(Duration::from_millis(10));
    }
    h.step();
}

fn click_at(h: &mut Harness<'static, App>, pos: Pos2) {
    h.hover_at(pos);
    h.step_settled();
    h.drag_at(pos);
    h.step_settled();
    h.event(egui::Event::PointerButton {
        pos,
        button: egui::PointerButton::Primary,
        pressed: false,
        modifiers: egui::Modifiers::NONE,
    });
    h.step_settled();
    h.step_settled();
}

/// Clicks the widget labelled `label`; what it changed shows from the next frame on.
fn click_label(h: &mut Harness<'static, App>, label: &str) {
    h.get_by_label(label).click();
    h.step_settled();
    h.step_settled();
}

/// Clicks the first widget labelled `label` (the model names also head the guidance table).
fn click_first(h: &mut Harness<'static, App>, label: &str) {
    h.get_all_by_label(label)
        .next()
        .unwrap_or_else(|| panic!("no widget labelled {label}"))
        .click();
    h.step_settled();
    h.step_settled();
}

/// Opens the side panel's tab whose name starts with `name` ("Pairs", "Survey", …).
fn open_tab(h: &mut Harness<'static, App>, name: &str) {
    h.get_all_by_role(egui::accesskit::Role::Button)
        .chain(h.get_all_by_role(egui::accesskit::Role::Label))
        .find(|n| {
            n.accesskit_node()
                .label()
                .is_some_and(|l| l.starts_with(&format!("{name} (")) || l == name)
        })
        .unwrap_or_else(|| panic!("no tab {name}"))
        .click();
    h.step_settled();
    h.step_settled();
}

/// The sample site's ground truth (poses, clock offsets) from its `truth.json`.
fn truth(site: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(site.join("truth.json")).unwrap()).unwrap()
}

fn rmse(app: &App) -> f64 {
    app.session
        .fit()
        .as_ref()
        .map_or(f64::NAN, |c| c.rmse.horizontal)
}

/// Where surveyed point `id` lies in the LiDAR frame under the current fit.
fn lidar_of(app: &App, id: &str) -> [f64; 3] {
    let s = app
        .session
        .project()
        .survey
        .iter()
        .find(|s| s.id == id)
        .unwrap();
    let cal = app.session.fit().as_ref().unwrap();
    let e = Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, s.h_m.unwrap()).to_ecef();
    let p = cal
        .ecef_from_lidar
        .try_inverse()
        .unwrap()
        .transform_point(&e.into());
    p.coords.into()
}

/// Clicks 1.5 m up surveyed pole `id` in the 3-D view (centred on it first).
fn click_pole(h: &mut Harness<'static, App>, id: &str) {
    let at = lidar_of(h.state(), id);
    h.state_mut().view.focus_lidar(at);
    h.step_settled();
    let up = [at[0], at[1], at[2] + 1.5];
    let pos = h.state().view.screen_of_lidar(up).unwrap();
    click_at(h, pos);
}

/// Picks surveyed pole `id` in the 3-D view: where the snap put it.
fn pick_pole(h: &mut Harness<'static, App>, id: &str) -> [f64; 3] {
    click_pole(h, id);
    h.state()
        .session
        .pairing
        .cloud()
        .unwrap_or_else(|| panic!("no pick at {id}: {:?}", h.state().status))
}

#[test]
fn a_pair_clicked_in_the_cloud_and_on_the_map_changes_the_fit_and_edits_undo() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let app = h.state();
    assert_eq!(app.pairs().len(), 5);
    assert!(
        app.session.fit().is_ok(),
        "{:?}",
        app.session.fit().as_ref().err()
    );
    let (rmse0, pose0) = (rmse(app), app.session.fit().as_ref().unwrap().sensor);

    // A map click has no height: fit it with the horizontal model.
    click_first(&mut h, "horizontal");
    assert_eq!(h.state().model(), Model::Horizontal);
    let rmse_h = rmse(h.state());

    // Light pole 5, 18 m north of the sensor: in the cloud, snapped to its axis...
    let truth = lidar_of(h.state(), "F25");
    let picked = pick_pole(&mut h, "F25");
    let off = ((picked[0] - truth[0]).powi(2) + (picked[1] - truth[1]).powi(2)).sqrt();
    assert!(off < 0.1, "pole axis {off:.3} m from the surveyed pole");
    // ...then on the map, at the surveyed position.
    let s = h
        .state()
        .session
        .project()
        .survey
        .iter()
        .find(|s| s.id == "F25")
        .unwrap()
        .clone();
    let on_map = h.state().map_view.screen_of(s.lat_deg, s.lon_deg).unwrap();
    click_at(&mut h, on_map);
    assert!(h.state().session.pairing.map().is_some());
    click_label(&mut h, "Add pair from the two clicks");
    let app = h.state();
    assert_eq!(app.pairs().len(), 6);
    let added = app.pairs().last().unwrap();
    assert_eq!(added.source, tiepoint_core::pairs::Source::Map);
    assert!(
        app.session
            .fit()
            .as_ref()
            .unwrap()
            .pairs
            .iter()
            .any(|r| r.index == 5)
    );
    assert_ne!(rmse(app), rmse_h, "the new pair takes part in the fit");
    click_label(&mut h, "M1"); // it shows in the pair table
    assert_eq!(h.state().session.selected(), Some(5));
    // A pair's marker on the map selects it (and the map centres on it).
    let f05 = h.state().pairs()[0].clone();
    let at = h
        .state()
        .map_view
        .screen_of(f05.lat_deg, f05.lon_deg)
        .unwrap();
    click_at(&mut h, at);
    assert_eq!(h.state().session.selected(), Some(0));

    // Back to rigid: it needs heights, so M1 (no height) is checked horizontally and the
    // fit says so, instead of the whole fit going; making it a check pair says it outright.
    click_first(&mut h, "rigid");
    let why: Vec<String> = h
        .state()
        .session
        .fit()
        .as_ref()
        .map(|c| c.warnings.iter().map(ToString::to_string).collect())
        .unwrap_or_default();
    assert!(
        why.iter()
            .any(|w| w.contains("M1") && w.contains("checked horizontally")),
        "{why:?}"
    );
    // Its role combo box in the table: check.
    h.get_by_label("role of M1").click();
    h.run_steps_settled(2);
    click_first(&mut h, "check");
    assert_eq!(h.state().pairs()[5].role, tiepoint_core::pairs::Role::Check);
    let fit = h.state().session.fit().clone().unwrap();
    assert!(!fit.warnings.iter().any(|w| w.to_string().contains("M1")));
    // A surveyed pole paired through the survey list (with its height): first its row, then
    // its pole in the cloud.
    let before = h.state().pairs().len();
    assert!(
        h.state().session.pairing.cloud().is_none(),
        "{:?}",
        h.state().session.pairing.cloud()
    );
    // The row is below the fold of the survey tab's list: pressed as a screen reader
    // would, through AccessKit.
    open_tab(&mut h, "Survey");
    h.get_by_label("pair F23").click_accesskit();
    h.run_steps_settled(2);
    assert_eq!(
        h.state().session.pairing.awaiting(),
        Some("F23"),
        "{:?}",
        h.state().status
    );
    click_pole(&mut h, "F23");
    assert_eq!(h.state().pairs().len(), before + 1);
    assert_eq!(h.state().pairs().last().unwrap().id, "F23");
    assert!(h.state().session.pairing.awaiting().is_none());
    let pose1 = h.state().session.fit().as_ref().unwrap().sensor;
    assert_ne!(pose1, pose0, "the fitted pose moved");
    assert!(rmse(h.state()).is_finite() && rmse0.is_finite());

    // Toggle (Space), delete (Del), undo and redo on the keyboard.
    open_tab(&mut h, "Pairs");
    click_first(&mut h, "F05");
    let n = h.state().pairs().len();
    h.key_press(egui::Key::Space);
    h.step_settled();
    assert!(!h.state().pairs()[0].enabled);
    let r_off = rmse(h.state());
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.step_settled();
    assert!(h.state().pairs()[0].enabled);
    assert_ne!(rmse(h.state()), r_off);
    h.key_press_modifiers(
        egui::Modifiers::COMMAND | egui::Modifiers::SHIFT,
        egui::Key::Z,
    );
    h.step_settled();
    assert!(!h.state().pairs()[0].enabled);
    h.key_press(egui::Key::Delete);
    h.step_settled();
    assert_eq!(h.state().pairs().len(), n - 1);
    assert_ne!(h.state().pairs()[0].id, "F05");
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.step_settled();
    assert_eq!(h.state().pairs().len(), n);
    assert_eq!(h.state().pairs()[0].id, "F05");

    // Edit the selected pair's label in its editor: typed (a space must not toggle the pair),
    // Enter to finish; the typing is one step to undo.
    click_first(&mut h, "F42");
    let i = h.state().session.selected().unwrap();
    let enabled = h.state().pairs()[i].enabled;
    h.get_by_label("label of F42").focus();
    h.step_settled();
    h.key_press(egui::Key::End);
    h.get_by_label("label of F42").type_text(" (north face)");
    h.step_settled();
    h.key_press(egui::Key::Enter);
    h.step_settled();
    assert_eq!(h.state().pairs()[i].label, "sign post 6 (north face)");
    assert_eq!(
        h.state().pairs()[i].enabled,
        enabled,
        "typing a space is not Space"
    );
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.step_settled();
    assert_eq!(h.state().pairs()[i].label, "sign post 6");
    assert!(h.state().session.is_dirty());
}

#[test]
fn saved_projects_reopen_the_same_and_a_crash_offers_the_autosave() {
    let (dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project.clone())) else {
        return;
    };
    click_first(&mut h, "similarity");
    click_first(&mut h, "F11");
    h.key_press(egui::Key::Space);
    h.step_settled();
    // The divider between the 3-D view and the map, dragged 150 px right: a narrower map.
    let map = h.state().map_view.rect().unwrap();
    let from = egui::pos2(map.left() - 4.0, map.center().y);
    h.hover_at(from);
    h.step_settled();
    h.drag_at(from);
    h.step_settled();
    for dx in [50.0, 100.0, 150.0] {
        h.hover_at(from + egui::vec2(dx, 0.0));
        h.step_settled();
    }
    h.drop_at(from + egui::vec2(150.0, 0.0));
    h.step_settled();
    let share = h.state().map_share;
    assert!(share < 0.45, "the map's share is {share}");
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::S);
    h.step_settled();
    assert!(!h.state().session.is_dirty(), "{:?}", h.state().status);
    let saved = h.state().session.project().clone();
    drop(h);
    let text = std::fs::read_to_string(&project).unwrap();
    assert!(text.contains("\"version\": 2") && text.contains("\"capture\": \"ne.pcap\""));

    let mut h = harness(Start::Project(project.clone())).unwrap();
    assert!(
        h.state().session.recovery.is_none(),
        "nothing to recover after a save"
    );
    let mut reopened = h.state().session.project().clone();
    reopened.view = saved.view.clone();
    assert_eq!(reopened, saved);
    assert_eq!(h.state().model(), Model::Similarity);
    assert_eq!(
        h.state().map_share,
        share,
        "the layout comes back with the project"
    );

    // An edit, then the app dies without saving: the autosave is there...
    click_first(&mut h, "F26");
    h.key_press(egui::Key::Delete);
    h.step_settled();
    let edited = h.state().session.project().clone();
    // The autosave is written on its own thread: on a loaded machine, a few frames later.
    let autosave = dir.path().join("project.autosave.json");
    wait(&mut h, "the autosave", |_| autosave.is_file());
    drop(h);
    // ...and the next start offers it back; recovering loses nothing.
    let mut h = harness(Start::Project(project)).unwrap();
    assert!(h.state().session.recovery.is_some());
    click_label(&mut h, "Recover");
    let app = h.state();
    assert!(app.session.recovery.is_none());
    assert_eq!(app.session.project().sensors, edited.sensors);
    assert!(app.session.is_dirty());
}

/// With no file named the app opens the sample site, which may be installed read-only
/// (`/usr/share/tiepoint`): as the start of a new project, its files left as shipped.
#[test]
fn the_sample_site_opens_as_a_new_project_and_stays_as_shipped() {
    let (dir, _project) = site_copy();
    let Some(mut h) = harness(Start::Sample(dir.path().to_path_buf())) else {
        return;
    };
    let app = h.state();
    assert!(app.session.path().is_none(), "{:?}", app.session.path());
    assert!(
        app.title().starts_with("tiepoint — Sample site") && app.title().ends_with("(not saved)")
    );
    assert!(
        matches!(&app.status, Some(Ok(s)) if s.contains(&dir.path().display().to_string())),
        "{:?}",
        app.status
    );
    assert!(
        app.session.fit().is_ok(),
        "the starter pairs fit: {:?}",
        app.session.fit()
    );
    click_first(&mut h, "F26");
    h.key_press(egui::Key::Delete);
    h.step_settled();
    assert!(h.state().session.is_dirty());
    assert_eq!(
        h.state_mut().session.flush_autosave(),
        None,
        "the autosave was written"
    );
    // Its own autosave, not the one an unsaved capture's work may be in.
    let autosave = tiepoint_core::dirs::data_dir()
        .unwrap()
        .join("sample-site.autosave.json");
    assert!(autosave.is_file());
    assert!(
        !dir.path().join("project.autosave.json").exists(),
        "nothing is written beside the sample site"
    );
    // A crash, and the next start on the sample site offers the work back.
    drop(h);
    let mut h = harness(Start::Sample(dir.path().to_path_buf())).unwrap();
    assert!(
        h.state().session.recovery.is_some(),
        "the work on the sample site is offered back"
    );
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::S);
    h.step();
    assert!(h.state().asking.is_some(), "Ctrl+S asks where to save");
}

/// A program installed without its sample site writes it in the user's data folder (File →
/// Open the sample site): the bundled bytes, moved there whole.
#[test]
fn a_missing_sample_site_is_written_byte_for_byte_in_the_data_folder() {
    private_home();
    assert!(crate::sample_site::missing().contains("Open the sample site"));
    let dir = crate::sample_site::write_user_copy(&mut |_| {}).unwrap();
    let data = tiepoint_core::dirs::data_dir()
        .unwrap()
        .canonicalize()
        .unwrap();
    assert!(dir.starts_with(&data), "{dir:?} is not in {data:?}");
    let bundled = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site");
    for name in [
        "project.json",
        "ne.pcap",
        "survey.csv",
        "tiles/21/350635/797386.jpg",
    ] {
        assert!(
            std::fs::read(dir.join(name)).unwrap() == std::fs::read(bundled.join(name)).unwrap(),
            "{name} differs from the bundled one"
        );
    }
    let left: Vec<_> = std::fs::read_dir(dir.parent().unwrap())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().contains("partial"))
        .collect();
    assert!(left.is_empty(), "a partial copy was left: {left:?}");
}

/// The window's icon decodes (it is set when the window opens).
#[test]
fn the_app_icon_is_a_square_png() {
    let icon = super::app_icon();
    assert_eq!((icon.width, icon.height), (256, 256));
    assert_eq!(icon.rgba.len(), 256 * 256 * 4);
}

#[test]
fn snapshots_of_the_main_screen_on_the_cpu_adapter() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    wait(&mut h, "tiles", |app| app.map_view.tiles_loading() == 0);
    h.step_settled();
    // The paths in the title and the status line differ per run; the rest must not.
    h.state_mut().status = None;
    h.state_mut().session.detach_path();
    h.step_settled();
    let options = egui_kittest::SnapshotOptions::default()
        .threshold(2.0)
        .max_failed_pixels(4000);
    h.snapshot_options("main_window", &options);
    // The survey tab, sorted by distance from the sensor; then the guidance.
    open_tab(&mut h, "Survey");
    h.state_mut().survey_list.sort = crate::gui::panels::survey_list::SurveySort::Distance;
    h.run_steps_settled(2);
    h.snapshot_options("survey_tab", &options);
    open_tab(&mut h, "Guidance");
    h.run_steps_settled(2);
    h.snapshot_options("guidance_tab", &options);
    open_tab(&mut h, "Pairs");
    click_label(&mut h, "Top-down");
    h.step_settled();
    h.snapshot_options("main_window_top_down", &options);
    // The export dialog over it, previewing the calibration document.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::E);
    h.run_steps_settled(3);
    assert!(h.state().export.open);
    h.snapshot_options("export_dialog", &options);
    // On site: the live sensors (a row per project sensor) and the rover, not yet connected.
    h.key_press(egui::Key::Escape);
    h.state_mut().export.open = false;
    h.state_mut().live.open = true;
    h.state_mut().live.rover_open = true;
    h.run_steps_settled(3);
    h.snapshot_options("on_site_windows", &options);
}

/// Closing the window: nothing asked when all is saved; with unsaved changes a prompt, where
/// Cancel keeps the window and the work, Save writes the project and closes, and Close
/// without saving closes and leaves the file as it was.
#[test]
fn closing_with_unsaved_changes_asks_first() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project.clone())) else {
        return;
    };
    fn request_close(h: &mut Harness<'static, App>) {
        h.input_mut()
            .viewports
            .entry(egui::ViewportId::ROOT)
            .or_default()
            .events
            .push(egui::ViewportEvent::Close);
        h.step_settled();
    }
    fn sent(h: &Harness<'static, App>, cmd: &egui::ViewportCommand) -> bool {
        h.output().viewport_output[&egui::ViewportId::ROOT]
            .commands
            .contains(cmd)
    }
    let prompt = "Save the changes to";
    request_close(&mut h);
    assert!(
        !sent(&h, &egui::ViewportCommand::CancelClose),
        "saved: it just closes"
    );
    h.step_settled();
    assert!(h.query_by_label_contains(prompt).is_none());

    let disable_first =
        |p: &mut tiepoint_workflow::project::Project| p.sensors[0].pairs[0].enabled = false;
    h.state_mut().session.edit("disable", disable_first);
    h.step_settled();
    request_close(&mut h);
    assert!(sent(&h, &egui::ViewportCommand::CancelClose));
    h.run_steps_settled(2);
    assert!(
        h.query_by_label_contains(prompt).is_some(),
        "the prompt is up"
    );
    click_label(&mut h, "Cancel");
    assert!(h.query_by_label_contains(prompt).is_none());
    // Issue 37, item 12: File → Quit (Ctrl+Q) asks the same.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Q);
    h.run_steps_settled(2);
    assert!(
        h.query_by_label_contains(prompt).is_some(),
        "Ctrl+Q with unsaved changes did not ask"
    );
    click_label(&mut h, "Cancel");
    assert!(h.query_by_label_contains(prompt).is_none());
    assert!(
        !h.state().session.project().sensors[0].pairs[0].enabled,
        "the work is kept"
    );

    let on_disk = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
    };
    assert_ne!(
        on_disk(&project)["sensors"][0]["pairs"][0]["enabled"],
        false
    );
    request_close(&mut h);
    h.run_steps_settled(2);
    h.get_by_label("Save").click();
    h.step_settled();
    assert!(
        sent(&h, &egui::ViewportCommand::Close),
        "saved, then closed"
    );
    assert_eq!(
        on_disk(&project)["sensors"][0]["pairs"][0]["enabled"],
        false
    );

    // Once more with a change, closed without saving: the file keeps the saved state.
    let saved = std::fs::read_to_string(&project).unwrap();
    h.state_mut().allow_close = false;
    h.state_mut()
        .session
        .edit("enable", |p| p.sensors[0].pairs[0].enabled = true);
    h.step_settled();
    request_close(&mut h);
    h.run_steps_settled(2);
    let autosave = project.with_file_name("project.autosave.json");
    assert!(
        h.state_mut().session.flush_autosave().is_none() && autosave.is_file(),
        "the change was autosaved"
    );
    h.get_by_label("Close without saving").click();
    h.step_settled();
    assert!(sent(&h, &egui::ViewportCommand::Close));
    assert_eq!(std::fs::read_to_string(&project).unwrap(), saved);
    // An intentional close is no crash: nothing is offered back at the next start.
    assert!(!autosave.exists(), "the discarded work's autosave is gone");
    drop(h);
    let h = harness(Start::Project(project)).unwrap();
    assert!(h.state().session.recovery.is_none());
    assert!(
        h.query_by_label_contains("did not close normally")
            .is_none()
    );
}

/// F1 lists every key and mouse action; Help → About names the version and the licence.
#[test]
fn f1_lists_the_keys_and_about_names_the_version() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    h.key_press(egui::Key::F1);
    h.run_steps_settled(3);
    for (_, keys, what) in super::help::SHORTCUTS {
        assert!(
            h.query_all_by_label(keys).next().is_some(),
            "{keys} not listed"
        );
        assert!(
            h.query_all_by_label(what).next().is_some(),
            "{what} not listed"
        );
    }
    h.key_press(egui::Key::F1);
    h.run_steps_settled(2);
    assert!(
        h.query_by_label("focus on the point under the cursor")
            .is_none()
    );
    click_label(&mut h, "Help");
    click_label(&mut h, "About tiepoint");
    h.run_steps_settled(2);
    let version = format!("tiepoint {}", env!("CARGO_PKG_VERSION"));
    assert!(h.query_by_label(&version).is_some());
}

/// The engineer's session on the sample site: starter pairs, then poles clicked in the cloud
/// and paired with their surveyed points until the study's ~13 pairs are in, then the
/// calibration exported. The pose ends within the site's noise of the truth.
#[test]
fn walk_through_from_the_sample_site_to_an_exported_calibration() {
    let (dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let truth = truth(dir.path());
    let ne = &truth["sensors"][0];
    let offset_from_truth = |app: &App| {
        let s = app.session.fit().as_ref().unwrap().sensor;
        let t = Geodetic::lat_lon_h(
            ne["lat_deg"].as_f64().unwrap(),
            ne["lon_deg"].as_f64().unwrap(),
            ne["h_m"].as_f64().unwrap(),
        );
        (Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, s.h_m).to_ecef() - t.to_ecef()).norm()
    };
    let start = offset_from_truth(h.state());
    let mut added = Vec::new();
    open_tab(&mut h, "Survey");
    let poles: Vec<String> = (17..=36).map(|k| format!("F{k}")).collect();
    for id in &poles {
        if h.state().pairs().len() >= 13 {
            break;
        }
        // Poles 5–35 m from the sensor: nearer, the ground around the foot is in the blind
        // circle under the sensor; farther, a pole is thin in a few frames.
        let at = lidar_of(h.state(), id);
        if !(5.0..35.0).contains(&at[0].hypot(at[1])) {
            continue;
        }
        h.state_mut().session.pairing.clear();
        let focus = at;
        h.state_mut().view.focus_lidar(focus);
        h.step_settled();
        let pos = h
            .state()
            .view
            .screen_of_lidar([at[0], at[1], at[2] + 1.5])
            .unwrap();
        click_at(&mut h, pos);
        let Some(picked) = h.state().session.pairing.cloud() else {
            eprintln!("{id}: {:?}", h.state().status);
            continue;
        };
        eprintln!(
            "{id}: picked {:.3} {:.3} {:.3}, survey {:.3} {:.3} {:.3} (range {:.1} m)",
            picked[0],
            picked[1],
            picked[2],
            at[0],
            at[1],
            at[2],
            at[0].hypot(at[1])
        );
        if picked[0].hypot(picked[1]) > 0.0 && (picked[0] - at[0]).hypot(picked[1] - at[1]) < 0.15 {
            // Its survey row's "pair" button (below the fold: through AccessKit).
            let label = format!("pair {id}");
            h.get_by_label(&label).click_accesskit();
            h.run_steps_settled(2);
            assert!(
                h.state().pairs().iter().any(|p| &p.id == id),
                "{id} not paired"
            );
            added.push(id.clone());
        }
    }
    let app = h.state();
    assert!(added.len() >= 6, "only {added:?} could be paired");
    let cal = app.session.fit().as_ref().unwrap();
    let end = offset_from_truth(app);
    eprintln!(
        "walk-through: {} pairs (added {added:?}); RMSE h {:.4} m v {:?}; sensor {:.4} m from the truth (was {:.4} m)",
        app.pairs().len(),
        cal.rmse.horizontal,
        cal.rmse.vertical,
        end,
        start
    );
    // The survey's σ is 8.5 mm and a click's ~2 cm: the fit sits within that. (Before pole
    // axes were fitted as leaning lines, the sensor's 1.8° tilt put every pick 5–9 cm off.)
    assert!(cal.rmse.horizontal < 0.03, "{:?}", cal.rmse);
    assert!(
        cal.rmse.vertical.is_some_and(|v| v < 0.03),
        "{:?}",
        cal.rmse
    );
    assert!(end < 0.03, "sensor {end:.3} m from the truth");
    assert!(!cal.pairs.iter().any(|r| r.outlier));

    // Export: Ctrl+E, then into the project's exports/ folder.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::E);
    h.step_settled();
    h.step_settled();
    click_label(&mut h, "Save to the project folder");
    let exports = dir.path().join("exports");
    let written: Vec<_> = std::fs::read_dir(&exports).unwrap().flatten().collect();
    assert!(!written.is_empty(), "nothing in {}", exports.display());
    let text = std::fs::read_to_string(written[0].path()).unwrap();
    assert!(
        text.contains("ecef_from_lidar") || text.contains("lat"),
        "{text}"
    );
}

/// On site with both sensors streaming: the live window listens on a port per sensor, the
/// replayed captures stream in, SW's frames land in NE's frame through its fit, pausing keeps
/// the frames still, and stopping brings the capture back.
#[test]
fn live_frames_from_two_replayed_sensors_reach_the_3d_view_merged() {
    let (dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    give_sw_true_pairs(&mut h, &truth(dir.path()));
    let capture_points = h.state().view.point_count();
    h.state_mut().live.open = true;
    h.state_mut().live.bind = "127.0.0.1".into();
    // A new window sizes itself on its first frames before it takes clicks.
    h.run_steps_settled(3);
    assert_eq!(h.state().live.streams.len(), 2, "a stream per sensor");
    for s in &mut h.state_mut().live.streams {
        s.data_port = 0; // any free port
        s.position_port = 0; // none
    }
    click_first(&mut h, "Start listening");
    click_first(&mut h, "Start listening");
    let to: Vec<std::net::SocketAddr> = h
        .state()
        .live
        .streams
        .iter()
        .map(|s| s.listener.as_ref().expect("listening").data_addr)
        .collect();
    assert_ne!(to[0], to[1]);
    let before = h.state().view.points_generation();
    let senders: Vec<_> = ["ne.pcap", "sw.pcap"]
        .into_iter()
        .zip(to)
        .map(|(file, to)| {
            let options = tiepoint_cloud::live::ReplayOptions {
                to,
                position_to: Some("127.0.0.1:9".parse().unwrap()),
                rate: 2.0,
                looping: false,
            };
            let capture = dir.path().join(file);
            std::thread::spawn(move || {
                tiepoint_cloud::live::replay(
                    &capture,
                    &options,
                    &std::sync::atomic::AtomicBool::new(false),
                )
            })
        })
        .collect();
    wait(&mut h, "live frames of both sensors", |app| {
        app.view.points_generation() > before + 2
            && app.view.has_sensor(0)
            && app.view.has_sensor(1)
    });
    let status = h.state().live.status().unwrap();
    assert_eq!(status.matches("packets/s").count(), 2, "{status}");
    // The view accumulates live frames as it does the capture's (the site shows 3).
    let accumulate = h.state().accumulate;
    assert!(accumulate > 1);
    wait(&mut h, "accumulated live frames", |app| {
        app.live
            .streams
            .iter()
            .all(|s| s.recent.len() == accumulate)
    });
    // The frame line says what is shown: the live frames, not the capture's.
    let before_them = format!("and {} before", accumulate - 1);
    assert!(h.query_by_label_contains("NE frame").is_some());
    assert!(h.query_by_label_contains("SW frame").is_some());
    assert!(h.query_by_label_contains(&before_them).is_some());
    // Accumulated, the traffic is told from the static scene, as for a capture.
    wait(&mut h, "moving points in the live view", |app| {
        app.view.packed().is_some_and(|p| {
            (0..p.len()).any(|i| tiepoint_pick::points::is_moving(p.attributes(i)))
        })
    });
    // SW's points brought into NE's frame: some lie on NE's light pole F20.
    let pole = lidar_of(h.state(), "F20");
    let pts = h.state().view.packed().unwrap();
    let sw_on_pole = (0..pts.len())
        .filter(|&i| tiepoint_pick::points::sensor_of(pts.attributes(i)) == 1)
        .map(|i| pts.position(i))
        .filter(|q| {
            let x = f64::from(q[0]) + pts.origin[0] - pole[0];
            let y = f64::from(q[1]) + pts.origin[1] - pole[1];
            x.hypot(y) < 0.3 && f64::from(q[2]) > pole[2] + 0.5
        })
        .count();
    assert!(sw_on_pole > 5, "{sw_on_pole} SW points on pole F20");
    h.state_mut().live.paused = true;
    h.step_settled();
    let frozen = h.state().view.points_generation();
    std::thread::sleep(Duration::from_millis(300));
    h.step_settled();
    h.step_settled();
    assert_eq!(
        h.state().view.points_generation(),
        frozen,
        "paused: the frames stay"
    );
    for s in senders {
        s.join().unwrap().unwrap();
    }
    click_first(&mut h, "Stop");
    click_first(&mut h, "Stop");
    assert!(!h.state().live.listening());
    h.step_settled();
    assert_eq!(
        h.state().view.point_count(),
        capture_points,
        "the capture's frame is back"
    );
    assert!(!h.state().view.has_sensor(1));
}

/// On site with a rover on a serial port (a pseudo-terminal standing in for the USB-serial
/// adapter): connect at a chosen speed, see the RTK-fixed solution, record a point into the
/// survey with its ellipsoidal height.
#[cfg(target_os = "linux")]
#[test]
fn a_rover_on_a_serial_port_records_a_survey_point() {
    use std::io::Write;
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let (mut master, slave) = tiepoint_cloud::live::serial::pseudo_terminal().unwrap();
    let surveyed = h.state().session.project().survey.len();
    h.state_mut().live.rover_open = true;
    h.state_mut().live.rover_addr = slave;
    h.state_mut().live.rover_baud = Some(9600);
    h.state_mut().live.seconds = 1.0;
    h.run_steps_settled(3);
    assert!(
        h.query_by_label("serial speed").is_some(),
        "a serial port offers its speed"
    );
    click_label(&mut h, "Connect");
    // One RTK-fixed GGA per 50 ms at (39.5446700 N, 119.8088400 W), MSL 1392.512 m, N -22.381 m.
    let feeding = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let more = feeding.clone();
    let feeder = std::thread::spawn(move || {
        let body =
            "GNGGA,180000.00,3932.68020,N,11948.53040,W,4,14,0.7,1392.512,M,-22.381,M,1.0,0001";
        let cs = body.bytes().fold(0u8, |a, b| a ^ b);
        while more.load(std::sync::atomic::Ordering::Relaxed) {
            if master
                .write_all(format!("${body}*{cs:02X}\r\n").as_bytes())
                .is_err()
            {
                return;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
    });
    wait(&mut h, "an RTK fix", |app| {
        app.live
            .rover
            .as_ref()
            .is_some_and(|r| r.state().last.is_some_and(|f| f.quality == 4))
    });
    h.run_steps_settled(2);
    assert!(
        h.query_by_label_contains("RTK fixed").is_some(),
        "the fix quality is shown"
    );
    click_label(&mut h, "Record point");
    assert!(
        h.state().live.rover.as_ref().unwrap().averaging().is_some(),
        "averaging"
    );
    assert!(
        h.query_by_label_contains("fixes kept").is_some(),
        "its progress is shown"
    );
    wait(&mut h, "the recorded point", |app| {
        app.session.project().survey.len() > surveyed
    });
    feeding.store(false, std::sync::atomic::Ordering::Relaxed);
    feeder.join().unwrap();
    let p = h.state().session.project().survey.last().unwrap().clone();
    // Nothing was picked yet: the next pick in the 3-D view pairs it (here a pole, as the
    // operator standing at it would click it).
    assert_eq!(h.state().session.pairing.awaiting(), Some(p.id.as_str()));
    click_pole(&mut h, "F25");
    let paired = h.state().pairs().last().unwrap().clone();
    assert_eq!(paired.id, p.id);
    assert_eq!(paired.source, tiepoint_core::pairs::Source::Gnss);
    assert!(paired.point_in_lidar.is_some());
    assert!((p.lat_deg - 39.54467).abs() < 1e-8, "{}", p.lat_deg);
    assert!((p.lon_deg + 119.80884).abs() < 1e-8, "{}", p.lon_deg);
    let eh = p.h_m.unwrap();
    assert!((eh - (1392.512 - 22.381)).abs() < 1e-6, "ellipsoidal {eh}");
    click_label(&mut h, "Disconnect");
    assert!(h.state().live.rover.is_none());
}

/// Eight of SW's surveyed poles as pairs, placed in SW's frame by the site's truth (what a
/// careful operator would click). Returns SW's true `ecef_from_lidar`.
fn give_sw_true_pairs(
    h: &mut Harness<'static, App>,
    truth: &serde_json::Value,
) -> nalgebra::Matrix4<f64> {
    let sw = &truth["sensors"][1];
    let m: Vec<Vec<f64>> = serde_json::from_value(sw["ecef_from_lidar"].clone()).unwrap();
    let ecef_from_lidar = nalgebra::Matrix4::from_fn(|r, c| m[r][c]);
    let lidar_from_ecef = ecef_from_lidar.try_inverse().unwrap();
    let pairs: Vec<tiepoint_core::pairs::Pair> = h
        .state()
        .session
        .project()
        .survey
        .iter()
        .filter(|s| s.label.contains("pole"))
        .take(8)
        .map(|s| {
            let e = Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, s.h_m.unwrap()).to_ecef();
            let p = lidar_from_ecef.transform_point(&e.into());
            let mut q = s.clone();
            q.point_in_lidar = Some(p.coords.into());
            q
        })
        .collect();
    h.state_mut()
        .session
        .edit("SW pairs", move |p| p.sensors[1].pairs = pairs);
    h.step_settled();
    ecef_from_lidar
}

/// Two sensors: SW gets pairs (its surveyed poles, placed in its frame by the truth), the
/// views merge it into NE's frame with frames matched in time, the clock offset is estimated
/// from the traffic both see (the site plants 37.25 ms), and ICP refines a spoiled SW.
#[test]
fn a_second_sensor_with_its_own_pairs_merges_into_the_first_ones_frame() {
    let (dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let truth = truth(dir.path());
    let ecef_from_lidar = give_sw_true_pairs(&mut h, &truth);
    let ne_points = h
        .state()
        .loader
        .as_ref()
        .unwrap()
        .current
        .as_ref()
        .unwrap()
        .points
        .len();
    open_tab(&mut h, "Sensors");
    click_label(&mut h, "merge the sensors in both views");
    assert!(h.state().merge.on);
    wait(&mut h, "merged frames", |app| {
        app.view.points_generation() > 0
            && app.merge.others.iter().all(|(_, l)| l.current.is_some())
            && app.view.has_sensor(1)
    });
    let merged = h.state().view.point_count();
    assert!(merged > ne_points, "merged {merged} ≤ NE alone {ne_points}");
    // Light pole 5 in NE's frame: both sensors' points are on it (SW's brought over right).
    let pts = h.state().view.packed().unwrap();
    let on = |pole: [f64; 3], k: usize| {
        (0..pts.len())
            .filter(|&i| tiepoint_pick::points::sensor_of(pts.attributes(i)) == k)
            .map(|i| pts.position(i))
            .filter(|q| {
                let (x, y) = (
                    f64::from(q[0]) + pts.origin[0],
                    f64::from(q[1]) + pts.origin[1],
                );
                (x - pole[0]).hypot(y - pole[1]) < 0.3 && f64::from(q[2]) > pole[2] + 0.5
            })
            .count()
    };
    let counts: Vec<(String, usize, usize)> = (17..=36)
        .map(|k| {
            let id = format!("F{k}");
            let pole = lidar_of(h.state(), &id);
            (id, on(pole, 0), on(pole, 1))
        })
        .collect();
    let both = counts.iter().filter(|c| c.1 > 5 && c.2 > 5).count();
    assert!(both >= 3, "poles with points from both sensors: {counts:?}");
    // The clock offset, from the traffic both sensors see: 37.25 ms planted.
    click_label(&mut h, "estimate");
    wait(&mut h, "offset", |app| {
        app.merge
            .status
            .as_ref()
            .is_some_and(|s| s.as_ref().is_ok_and(|t| t.contains("clock is")))
    });
    let offset = h.state().session.project().sensors[1].clock_offset_us;
    // Within a few ms with the starter-pair fit of NE (frames are 100 ms apart).
    assert!((offset - 37_250.0).abs() < 5_000.0, "offset {offset} µs");
    let said = h.state().merge.status.clone().unwrap().unwrap();
    assert!(said.contains("moving objects"), "{said}");
    // ICP against NE: SW's pairs spoiled by 0.3 m first, as a rushed pairing would be.
    let active = 1;
    h.state_mut().session.edit("spoil SW", move |p| {
        for q in &mut p.sensors[active].pairs {
            if let Some(x) = &mut q.point_in_lidar {
                x[0] += 0.3;
            }
        }
    });
    h.step_settled();
    click_label(&mut h, "ICP");
    wait(&mut h, "ICP", |app| {
        app.session.project().sensors[1].refined.is_some()
            || app.merge.status.as_ref().is_some_and(|s| s.is_err())
    });
    let r = h.state().session.project().sensors[1]
        .refined
        .clone()
        .unwrap_or_else(|| panic!("{:?}", h.state().merge.status));
    eprintln!(
        "ICP in the app: {:.3} m to {:.3} m RMS, {:.0} % inliers, {} iterations",
        r.rms_before_m,
        r.rms_after_m,
        r.inlier_fraction * 100.0,
        r.iterations
    );
    assert!(r.rms_after_m < r.rms_before_m && r.converged, "{r:?}");
    assert_eq!(r.against, "NE");
    // The refined SW lands where the truth puts it, within a few centimetres.
    let t = nalgebra::Matrix4::from_fn(|i, j| r.ecef_from_lidar[i][j]);
    let moved = (t.fixed_view::<3, 1>(0, 3) - ecef_from_lidar.fixed_view::<3, 1>(0, 3)).norm();
    assert!(
        moved < 0.06,
        "refined SW origin {moved:.3} m from the truth"
    );
    // Undo takes the refinement back; the pair fit is the original all along.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.step_settled();
    assert!(h.state().session.project().sensors[1].refined.is_none());
}

/// A capture opened on its own (never saved as a project): a crash still loses nothing.
#[test]
fn a_never_saved_capture_session_is_recovered_too() {
    let (dir, _) = site_copy();
    let capture = dir.path().join("sw.pcap");
    let Some(mut h) = harness(Start::Capture(capture.clone())) else {
        return;
    };
    assert!(h.state().session.path().is_none());
    click_first(&mut h, "similarity");
    assert!(h.state().session.is_dirty());
    drop(h);
    let mut h = harness(Start::Capture(capture)).unwrap();
    assert!(
        h.state().session.recovery.is_some(),
        "the unsaved session's autosave is offered"
    );
    click_label(&mut h, "Recover");
    assert_eq!(h.state().model(), Model::Similarity);
}

/// A solver that never finishes (it only stops when a newer edit supersedes it) must not
/// take the window with it: the UI keeps taking edits and says that it is fitting; a newer
/// edit cancels the hung fit, and a solver that fails says why in the window.
#[test]
fn a_fit_that_never_ends_leaves_the_window_responsive_and_a_failing_one_says_why() {
    use std::ops::ControlFlow;
    use std::sync::Arc;
    use std::sync::atomic::{AtomicBool, Ordering};
    use tiepoint_core::calibrate::CalibrateError;
    use tiepoint_core::fit::FitError;

    let (_dir, project) = site_copy();
    // While `hang` is set, every fit spins (honouring cancellation, as the real LOO does);
    // then each fit fails as a solver that cannot converge.
    let hang = Arc::new(AtomicBool::new(true));
    let solver_hang = Arc::clone(&hang);
    let fit: tiepoint_workflow::fitting::FitFn = Arc::new(move |_pairs, _options, progress| {
        while solver_hang.load(Ordering::Relaxed) {
            if progress(0, 1).is_break() {
                return Err(CalibrateError::Cancelled);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let _ = progress(1, 1) == ControlFlow::Continue(());
        Err(CalibrateError::Fit(FitError::NoConvergence {
            what: "rotation of the pairs",
        }))
    });
    // Frames decode and draw although the fit never answers.
    let Some(mut h) = harness_with(Start::Project(project), fit) else {
        return;
    };
    assert!(h.state().session.fit_pending());
    std::thread::sleep(Duration::from_millis(200));
    h.run_steps(3);
    assert!(
        h.get_all_by_label_contains("fitting").next().is_some(),
        "the window says it is fitting"
    );
    // Edits still go through: select a pair, toggle it with Space, undo it.
    h.get_all_by_label("F05").next().unwrap().click();
    h.run_steps(2);
    assert_eq!(h.state().session.selected(), Some(0));
    h.key_press(egui::Key::Space);
    h.run_steps(2);
    assert!(!h.state().pairs()[0].enabled);
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.run_steps(2);
    assert!(h.state().pairs()[0].enabled);
    assert!(
        h.state().session.fit_pending(),
        "still hung, nothing shown as fitted"
    );

    // The solver now fails: the next edit supersedes the hung fit and the failure is a
    // sentence in the window.
    hang.store(false, Ordering::Relaxed);
    h.key_press(egui::Key::Space);
    h.run_steps(2);
    h.settle();
    h.run_steps(2);
    let why = h
        .state()
        .session
        .fit()
        .as_ref()
        .err()
        .cloned()
        .unwrap_or_default();
    assert!(why.contains("did not converge"), "{why}");
    assert!(
        h.get_all_by_label_contains("No fit: the rotation of the pairs did not converge")
            .next()
            .is_some(),
        "the side panel says why"
    );
}

/// Dragging a pair's reference on the map moves it, refits, and is one step to undo.
#[test]
fn dragging_a_marker_on_the_map_is_one_undoable_step() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let before = h.state().pairs()[0].clone();
    let rmse0 = rmse(h.state());
    let from = h
        .state()
        .map_view
        .screen_of(before.lat_deg, before.lon_deg)
        .unwrap();
    h.hover_at(from);
    h.step();
    h.drag_at(from);
    h.step();
    // Small steps first: the drag starts once the pointer moved 6 px, still on the marker.
    for d in [2.0, 4.0, 6.5, 8.0, 12.0, 18.0, 24.0, 30.0] {
        h.hover_at(from + egui::vec2(0.8 * d, 0.6 * d));
        h.step();
    }
    h.event(egui::Event::PointerButton {
        pos: from + egui::vec2(24.0, 18.0),
        button: egui::PointerButton::Primary,
        pressed: false,
        modifiers: egui::Modifiers::NONE,
    });
    h.step_settled();
    let after = h.state().pairs()[0].clone();
    assert!(
        after.lat_deg < before.lat_deg && after.lon_deg > before.lon_deg,
        "moved south-east: {before:?} → {after:?}"
    );
    assert_ne!(rmse(h.state()), rmse0, "refitted");
    assert_eq!(
        h.state().session.can_undo(),
        Some(format!("move {} on the map", before.id).as_str())
    );
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.step_settled();
    assert_eq!(h.state().pairs()[0], before, "one undo brings it back");
    assert_eq!(rmse(h.state()), rmse0);
}

/// File → Quality report writes the HTML report into the project's exports/ folder on a
/// worker, and says where.
#[test]
fn the_quality_report_is_written_from_the_menu() {
    let (dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    click_label(&mut h, "File");
    // The item's label carries its shortcut too.
    h.query_all_by_label_contains("Quality report")
        .next()
        .expect("the menu item")
        .click();
    h.step_settled();
    wait(&mut h, "the report", |app| app.report.is_none());
    let status = format!("{:?}", h.state().status);
    let out = dir.path().join("exports/ne_report.html");
    assert!(status.contains("Report written to"), "{status}");
    let html = std::fs::read_to_string(&out).unwrap();
    assert!(html.contains("<svg") && html.contains("rigid"), "{out:?}");
}

/// Trust in every pick and number (issue 24): heights kept, panel text, warnings, layout.
#[path = "trust_tests.rs"]
mod trust;

/// The first real job on someone else's data (issue 17): a real cloud and orthophoto.
#[path = "newcomer_tests.rs"]
mod newcomer;

/// Memory over a long session (issue 24, item 10): caches within their budgets.
#[path = "memory_tests.rs"]
mod memory;

/// Issue 22 through the window: NE with its five starter pairs only, *Find pairs*, *Accept
/// all* at the default confidence, the rounds that follow; the survey's features are paired
/// (at most one wrong by the truth), the pairs say they were found, and one undo takes a
/// round back.
#[test]
fn find_pairs_from_five_starters_pairs_the_survey() {
    let (dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let starters =
        tiepoint_core::pairs::read_pairs_csv(&dir.path().join("ne_starter_pairs.csv")).unwrap();
    h.state_mut()
        .session
        .edit("starters", move |p| p.sensors[0].pairs = starters);
    wait(&mut h, "the starter fit", |app| {
        app.session.fit().is_ok() && app.loader.as_ref().is_some_and(|l| l.current.is_some())
    });
    open_tab(&mut h, "Survey");
    click_label(&mut h, "find pairs");
    wait(&mut h, "the first round", |app| {
        !app.found.busy() && app.found.round.is_some()
    });
    let mut rounds = 0;
    while h.state().found.round.as_ref().is_some_and(|r| {
        r.proposals
            .iter()
            .any(|p| p.confidence >= DEFAULT_CONFIDENCE)
    }) && rounds < 6
    {
        click_label(&mut h, "accept all found pairs");
        wait(&mut h, "the next round", |app| {
            !app.found.busy() && app.found.round.is_some()
        });
        rounds += 1;
    }
    let truth = truth(dir.path());
    let ne = &truth["sensors"][0];
    let m: Vec<Vec<f64>> = serde_json::from_value(ne["enu_from_lidar"].clone()).unwrap();
    let lidar_from_enu = nalgebra::Matrix4::from_fn(|r, c| m[r][c])
        .try_inverse()
        .unwrap();
    let pairs = h.state().pairs().to_vec();
    let found: Vec<_> = pairs
        .iter()
        .filter(|p| p.source == tiepoint_core::pairs::Source::Auto)
        .collect();
    let wrong: Vec<&str> = found
        .iter()
        .filter(|p| {
            let f = truth["features"]
                .as_array()
                .unwrap()
                .iter()
                .find(|f| f["id"] == p.id.as_str())
                .unwrap();
            let e: Vec<f64> = serde_json::from_value(f["enu_m"].clone()).unwrap();
            let t = lidar_from_enu.transform_point(&nalgebra::Point3::new(e[0], e[1], e[2]));
            (nalgebra::Vector3::from(p.point_in_lidar.unwrap()) - t.coords).norm() > 0.2
        })
        .map(|p| p.id.as_str())
        .collect();
    assert!(
        found.len() >= 30 && found.iter().all(|p| p.confidence.is_some()),
        "{} found in {rounds} rounds",
        found.len()
    );
    assert!(wrong.len() <= 1, "wrong: {wrong:?}");
    // The fit of them all puts NE where it stands.
    let cal = h.state().session.fit().clone().unwrap();
    let frame = tiepoint_core::geodesy::LocalFrame::new(Geodetic::lat_lon_h(
        ne["lat_deg"].as_f64().unwrap(),
        ne["lon_deg"].as_f64().unwrap(),
        ne["h_m"].as_f64().unwrap(),
    ));
    let off = frame.forward(&cal.sensor.position()).norm();
    println!(
        "window: {} found in {rounds} rounds, {} wrong; sensor {off:.3} m from the truth",
        found.len(),
        wrong.len()
    );
    assert!(off < 0.02, "sensor {off} m off");
    // Undo takes the last accepted round back, as one step.
    let before = h.state().pairs().len();
    let undone = h.state_mut().session.undo();
    h.step_settled();
    assert!(
        undone.as_deref().is_some_and(|w| w.contains("found pairs")),
        "{undone:?}"
    );
    assert!(h.state().pairs().len() < before);
}

const DEFAULT_CONFIDENCE: f64 = tiepoint_pick::autopair::DEFAULT_MIN_CONFIDENCE;

/// *Level from the ground* on NE (horizontal model): the roll and pitch the site planted
/// (0.9°, −1.6°), within 0.05°, in the project as one undo step.
#[test]
fn level_from_the_ground_finds_nes_tilt() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    h.state_mut()
        .session
        .edit("horizontal", |p| p.sensors[0].model = Model::Horizontal);
    wait(&mut h, "the capture", |app| {
        app.loader.as_ref().is_some_and(|l| l.current.is_some())
    });
    open_tab(&mut h, "Sensors");
    click_label(&mut h, "level from the ground");
    wait(&mut h, "the level", |app| {
        app.level_job.is_none() && app.session.project().sensors[0].level.is_some()
    });
    let level = h.state().session.project().sensors[0]
        .level
        .clone()
        .unwrap();
    assert!((level.roll_deg - 0.9).abs() < 0.05, "{level:?}");
    assert!((level.pitch_deg + 1.6).abs() < 0.05, "{level:?}");
    assert_eq!(
        h.state().session.fit().as_ref().unwrap().level.as_ref(),
        Some(&level)
    );
    assert_eq!(
        h.state_mut().session.undo().as_deref(),
        Some("level from the ground")
    );
}
