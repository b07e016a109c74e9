//! What the window's parts ask for. Menus, shortcuts and panels read the session and push
//! `Command`s; `App::apply_commands` carries them out once per frame, after everything was
//! drawn — one place where the document, the dialogs and the layout change (the pattern of
//! rerun's viewer: panels never reach into each other).

use std::path::PathBuf;

use tiepoint_core::geodesy::Geodetic;
use tiepoint_core::pairs::Pair;
use tiepoint_workflow::session::Session;

use super::{App, Ask, Layout};

/// A change to one of a sensor's vertical settings.
#[derive(Clone, Debug, PartialEq)]
pub enum VerticalEdit {
    /// The LiDAR's height above the ground, m (the horizontal model's vertical).
    SensorHeight(Option<f64>),
    /// The ground's height above sea level (EGM96), m.
    Ground(Option<f64>),
    /// The horizontal model fits a scale.
    Scale(bool),
    /// The horizontal model's level from the ground (None: taken as level).
    Level(Option<Box<tiepoint_core::level::Level>>),
}

/// The step name of typing a map origin: one step however many numbers are typed.
const ORIGIN_EDIT: &str = "Change the map origin";
/// The map origin the dialog asked for ([`Command::SetMapOrigin`], from the export dialog), carried out: an origin
/// typed is one undoable step however many numbers are typed; `None` goes back to the first
/// sensor's.
pub(super) fn set_map_origin(session: &mut Session, origin: Option<Geodetic>) {
    match origin {
        Some(o) => session.edit_merging(ORIGIN_EDIT, |p| p.origin = Some(o)),
        None => session.edit("Use the first sensor's map origin", |p| p.origin = None),
    };
}

/// One thing to do.
#[derive(Clone, Debug, PartialEq)]
pub enum Command {
    /// Open a native file dialog for this.
    Ask(Ask),
    /// Open a project (`.json`) or start one around a capture or cloud.
    Open(PathBuf),
    /// Save where the project lives (or ask where).
    Save,
    Undo,
    Redo,
    /// Turn pair `i` of the active sensor off or on.
    TogglePair(usize),
    /// Delete pair `i` of the active sensor.
    DeletePair(usize),
    /// Select pair `i` and centre both views on it.
    SelectPair(usize),
    /// Replace pair `index` of sensor `sensor` with `pair` (of the same id); `merging` joins
    /// the previous step of the same name (typing, dragging). Carried out only if that slot
    /// still holds that pair (a deletion earlier in the same frame moved it).
    SetPair {
        sensor: usize,
        index: usize,
        pair: Box<Pair>,
        what: String,
        merging: bool,
    },
    /// Give the selected pair the pending cloud pick.
    RepickSelected,
    /// The *pair* button beside a surveyed point.
    PairSurveyPoint(String),
    /// A surveyed point's id clicked: centre the map on it and the 3-D view on where the
    /// fit predicts it.
    ShowSurveyPoint(String),
    /// *Add pair from the two clicks*.
    PairFromClicks,
    /// *Find pairs*: search the cloud for the surveyed points not yet paired.
    FindPairs,
    /// *Align to the map*: match the active sensor's ground to the photo (on a worker).
    AlignToMap,
    /// Add the alignment's image pairs (one undo step).
    AcceptAlignment,
    /// Drop the alignment offered.
    DiscardAlignment,
    /// *Level from the ground*: roll and pitch for the horizontal model from the capture.
    LevelFromGround,
    /// Accept these found pairs (by surveyed id).
    AcceptFound(Vec<String>),
    /// Reject the pair found for this surveyed id.
    RejectFound(String),
    /// File → Quit (Ctrl+Q): close the window as its close button does (unsaved changes are
    /// asked about first).
    Quit,
    /// Esc: drop the pending clicks and close the dialogs.
    Cancel,
    OpenExport,
    OpenMapping,
    WriteReport,
    OpenLive,
    OpenRover,
    ShowShortcuts,
    ShowAbout,
    /// Open the sample site (written first where it is not installed).
    OpenSampleSite,
    SetLayout(Layout),
    /// *Go to…* a typed coordinate on the map.
    OpenGoTo,
    /// Show the whole of the basemap source's area.
    ZoomToExtent,
    /// Show all of the active sensor's pairs on the map.
    ZoomToPairs,
    CentreOnSensor,
    /// The basemap source dialog (a URL, a folder, an .mbtiles file).
    OpenSourceDialog,
    /// Calibrate sensor `i` (its capture loads, its fit and analysis show).
    SetActive(usize),
    /// The site's elevation layer dialog.
    OpenElevationDialog,
    /// The site's elevation layer (None: no layer).
    SetElevation(Option<tiepoint_tiles::ElevationSource>),
    /// Read the ground under the active sensor from the elevation layer (on a worker).
    GroundFromElevation,
    /// Give pair `index` of the active sensor the ground's height at its reference from the
    /// elevation layer (on a worker): a 3-D pair weighted by the layer's σ.
    PairHeightFromElevation(usize),
    /// One of the active sensor's vertical and horizontal-model settings (one each, so two
    /// edits in one frame do not undo each other).
    SetVertical(VerticalEdit),
    /// Fit the active sensor with this model.
    SetModel(tiepoint_core::fit::Model),
    /// The map origin of the exports (None: the first sensor's), from the export dialog.
    SetMapOrigin(Option<tiepoint_core::geodesy::Geodetic>),
    /// The project's basemap: chosen on the map, or a tile source dropped on the window.
    SetBasemap(tiepoint_tiles::TileSource),
    /// Sensor `sensor`'s clock offset, µs (typed, or estimated by a job); `merging` joins
    /// the step before of the same name (typing).
    SetClockOffset {
        sensor: usize,
        offset_us: f64,
        what: String,
        merging: bool,
    },
    /// Sensor `sensor`'s ICP refinement: a job's result, or `None` to discard it.
    SetRefinement {
        sensor: usize,
        refined: Option<Box<tiepoint_workflow::project::Refinement>>,
        what: String,
    },
    /// A point the GNSS rover recorded, added to the survey.
    RecordSurveyPoint(Box<Pair>),
}

impl App {
    /// Carries out what this frame's parts asked for, in order.
    pub(super) fn apply_commands(&mut self, ctx: &eframe::egui::Context) {
        for command in std::mem::take(&mut self.commands) {
            self.apply(command, ctx);
        }
    }

    fn apply(&mut self, command: Command, ctx: &eframe::egui::Context) {
        match command {
            Command::Ask(what) => self.ask(what, ctx),
            Command::Open(p) => {
                if p.extension()
                    .is_some_and(|e| e.eq_ignore_ascii_case("json"))
                {
                    self.open_project(&p, ctx);
                } else {
                    self.open_capture(&p, ctx);
                }
            }
            Command::Save => self.save_or_ask(ctx),
            Command::Undo => self.undo(),
            Command::Redo => self.redo(),
            Command::TogglePair(i) => self.session.toggle_pair(i),
            Command::DeletePair(i) => {
                if let Some(id) = self.session.delete_pair(i) {
                    self.status = Some(Ok(format!("Deleted {id} (Ctrl+Z brings it back).")));
                }
            }
            Command::SelectPair(i) => self.select_pair(i),
            Command::SetPair {
                sensor,
                index,
                pair,
                what,
                merging,
            } => {
                let set = move |p: &mut tiepoint_workflow::project::Project| {
                    if let Some(q) = p
                        .sensors
                        .get_mut(sensor)
                        .and_then(|s| s.pairs.get_mut(index))
                        .filter(|q| q.id == pair.id)
                    {
                        *q = *pair;
                    }
                };
                if merging {
                    self.session.edit_merging(&what, set);
                } else {
                    self.session.edit(&what, set);
                }
            }
            Command::RepickSelected => self.status = self.session.repick_selected().map(Ok),
            Command::PairSurveyPoint(id) => {
                self.status = Some(Ok(self.session.pair_survey_point(&id)));
            }
            Command::ShowSurveyPoint(id) => self.show_survey_point(&id),
            Command::FindPairs => self.find_pairs(ctx, true),
            Command::AlignToMap => self.align_to_map(ctx),
            Command::AcceptAlignment => self.accept_alignment(),
            Command::DiscardAlignment => self.discard_alignment(),
            Command::LevelFromGround => self.level_from_ground(ctx),
            Command::AcceptFound(ids) => self.accept_found(&ids),
            Command::RejectFound(id) => self.reject_found(id),
            Command::PairFromClicks => {
                if let Some(m) = self.session.pair_from_clicks() {
                    self.status = Some(Ok(m));
                }
            }
            Command::Cancel => {
                self.export.open = false;
                self.map.open = false;
                self.help.shortcuts_open = false;
                self.help.about_open = false;
                self.go_to.open = false;
                self.map_view.source_dialog.open = false;
                self.map_view.elevation_dialog.open = false;
                self.session.pairing.clear();
            }
            Command::OpenExport => self.export.open = true,
            Command::OpenMapping => self.map.open = true,
            Command::WriteReport => self.write_report(),
            // Unsaved changes: the prompt the close button shows; else close.
            Command::Quit if self.session.is_dirty() && !self.allow_close => self.closing = true,
            Command::Quit => ctx.send_viewport_cmd(eframe::egui::ViewportCommand::Close),
            Command::OpenLive => self.live.open = true,
            Command::OpenRover => self.live.rover_open = true,
            Command::ShowShortcuts => self.help.shortcuts_open = true,
            Command::ShowAbout => self.help.about_open = true,
            Command::OpenSampleSite => self.open_sample_site(ctx),
            Command::SetLayout(layout) => self.layout = layout,
            Command::OpenGoTo => {
                self.show_map();
                self.go_to.show();
            }
            Command::OpenSourceDialog => {
                self.show_map();
                self.map_view.source_dialog.show();
            }
            Command::OpenElevationDialog => {
                self.show_map();
                self.map_view.elevation_dialog.show();
            }
            Command::SetElevation(layer) => {
                self.status = Some(Ok(match &layer {
                    Some(l) => format!(
                        "Elevation layer: {} ({}). The ground under a map-click fit's sensor can now be read from it (Ground: from the layer).",
                        l.source.name(),
                        l.encoding.name()
                    ),
                    None => "No elevation layer.".into(),
                }));
                self.session
                    .edit("elevation layer", |p| p.elevation = layer);
            }
            Command::GroundFromElevation => self.ground_from_elevation(ctx),
            Command::PairHeightFromElevation(index) => self.pair_height_from_elevation(index, ctx),
            Command::ZoomToExtent => {
                self.show_map();
                if !self.map_view.zoom_to_extent() {
                    self.status = Some(Ok(
                        "This basemap does not say what area it covers: use Map > Go to…".into(),
                    ));
                }
            }
            Command::ZoomToPairs => {
                self.show_map();
                let places: Vec<(f64, f64)> = self
                    .pairs()
                    .iter()
                    .map(|p| (p.lat_deg, p.lon_deg))
                    .collect();
                self.map_view.zoom_to(&places);
            }
            Command::CentreOnSensor => {
                self.show_map();
                if let Ok(c) = self.session.fit() {
                    let (lat, lon) = (c.sensor.lat_deg, c.sensor.lon_deg);
                    self.map_view.centre_on(lat, lon);
                }
            }
            Command::SetActive(i) => {
                self.session.set_active(i);
                self.load_sensor(ctx);
                self.fit_arrived();
            }
            Command::SetVertical(change) => {
                let active = self.session.active();
                let what = match change {
                    VerticalEdit::SensorHeight(_) => "sensor height",
                    VerticalEdit::Ground(_) => "ground height",
                    VerticalEdit::Scale(_) => "fit a scale",
                    VerticalEdit::Level(Some(_)) => "level from the ground",
                    VerticalEdit::Level(None) => "take the sensor as level",
                };
                self.session.edit(what, |p| {
                    if let Some(s) = p.sensors.get_mut(active) {
                        match change {
                            VerticalEdit::SensorHeight(h) => s.sensor_height_m = h,
                            VerticalEdit::Ground(g) => s.ground_orthometric_m = g,
                            VerticalEdit::Scale(on) => s.horizontal_scale = on,
                            VerticalEdit::Level(l) => s.level = l.map(|l| *l),
                        }
                    }
                });
            }
            Command::SetBasemap(source) => {
                self.edit("basemap", |p| p.basemap = Some(source));
            }
            Command::SetClockOffset {
                sensor,
                offset_us,
                what,
                merging,
            } => {
                let set = |p: &mut tiepoint_workflow::project::Project| {
                    if let Some(s) = p.sensors.get_mut(sensor) {
                        s.clock_offset_us = offset_us;
                    }
                };
                if merging {
                    self.edit_merging(&what, set);
                } else {
                    self.edit(&what, set);
                }
            }
            Command::SetRefinement {
                sensor,
                refined,
                what,
            } => {
                self.edit(&what, |p| {
                    if let Some(s) = p.sensors.get_mut(sensor) {
                        s.refined = refined.map(|r| *r);
                    }
                });
            }
            Command::RecordSurveyPoint(point) => {
                let what = format!("record {}", point.id);
                self.edit(&what, |d| d.survey.push(*point));
            }
            Command::SetMapOrigin(origin) => {
                set_map_origin(&mut self.session, origin);
            }
            Command::SetModel(model) => {
                let active = self.session.active();
                self.session
                    .edit(&format!("model {}", model.as_str()), |p| {
                        if let Some(s) = p.sensors.get_mut(active) {
                            s.model = model;
                        }
                    });
            }
        }
    }
}
