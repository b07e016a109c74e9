//! The two views and pairing between them: the 3-D view with its frame controls, the basemap
//! with its overlays, and the pairs made of a pick in one and a click (or a surveyed point)
//! in the other.

use std::path::PathBuf;

use eframe::egui;
use eframe::egui_wgpu;

use super::App;
use super::commands::Command;
use super::frames::FrameRequest;
use super::map_view::{self, MapEvent, MapMarker};
use super::point_view::{Marker, Picked};

/// A frame's start time: UTC clock time, or µs past the hour when the capture did not say
/// which hour.
/// The frame line's note for a cloud shown thinned.
pub(super) fn decimation_note(d: tiepoint_cloud::Decimation) -> String {
    format!(
        "showing 1 in {} of {} points (the view holds at most {} M; picking and the fit use the points shown)",
        d.every,
        d.total,
        super::frames::VIEW_BUDGET_POINTS / 1_000_000
    )
}

fn format_frame_time(t_us: i64, utc: bool) -> String {
    let s = t_us.rem_euclid(86_400_000_000);
    let (h, m, sec) = (
        s / 3_600_000_000,
        s / 60_000_000 % 60,
        (s % 60_000_000) as f64 / 1e6,
    );
    if utc {
        format!("{h:02}:{m:02}:{sec:06.3} UTC")
    } else {
        format!("{m:02}:{sec:06.3} past the hour")
    }
}

/// The colour of an image pair proposed but not yet accepted (both views).
const PROPOSED: eframe::egui::Color32 = eframe::egui::Color32::from_rgb(255, 190, 60);

impl App {
    /// The 3-D view: its toolbar, the frame controls, the last pick's result.
    pub(super) fn point_panel_ui(
        &mut self,
        ui: &mut egui::Ui,
        render_state: Option<&egui_wgpu::RenderState>,
    ) {
        self.view.toolbar_ui(ui);
        self.frames_ui(ui);
        let markers = self.markers();
        self.view.pending = self.session.pairing.cloud();
        if let Some(picked) = self.view.view_ui(ui, render_state, &markers) {
            if let Picked::Snapped(s) = &picked
                && let Some(paired) = self.session.picked(s.position)
            {
                self.status = Some(Ok(paired));
                return;
            }
            self.status = Some(match picked {
                Picked::Snapped(s) => Ok(format!(
                    "Picked ({}): x {:.3}, y {:.3}, z {:.3} m · σ {:.1} cm across, {:.1} cm up · {} points{} — {}.{}",
                    self.view.snap_mode.name(),
                    s.position[0],
                    s.position[1],
                    s.position[2],
                    s.spread_m * 100.0,
                    s.sigma_v_m * 100.0,
                    s.points_used,
                    s.radius_m.map_or(String::new(), |r| format!(
                        " · pole radius {:.1} cm",
                        r * 100.0
                    )),
                    s.how,
                    if self.session.pairing.map().is_some() {
                        " \u{201c}Add pair from the two clicks\u{201d} pairs it with the map click."
                    } else {
                        " Click it on the map, or \u{201c}pair\u{201d} a surveyed point."
                    }
                )),
                Picked::Refused(why) => Err(format!("Not picked: {why}")),
            });
        }
    }

    /// Takes new frames from the loader and steps playback at the capture's rate.
    pub(super) fn poll_frames(&mut self, ctx: &eframe::egui::Context) {
        let Some(loader) = &mut self.loader else {
            return;
        };
        if loader.poll()
            && let Some(c) = &loader.current
            && !self.merge.on
        {
            self.view.set_points(c.points.clone(), c.ground_z);
        }
        if self.playing && loader.frames > 0 {
            let period = loader.frame_period_s();
            let now = ctx.input(|i| i.time);
            // Steps only once the last frame arrived, so a slow machine plays slower, in order.
            if now - self.last_step >= period && !loader.busy() {
                self.last_step = now;
                self.frame = (self.frame + 1) % loader.frames;
            }
            // Woken at the next step (a frame still loading wakes it when it arrives): no
            // repaint between steps, each of which costs a composite on a software renderer.
            let due_in = self.last_step + period - now;
            if due_in > 0.0 {
                ctx.request_repaint_after(std::time::Duration::from_secs_f64(due_in));
            } else if !loader.busy() {
                ctx.request_repaint();
            }
        }
        let request = FrameRequest {
            first: self.frame,
            count: self.accumulate,
        };
        loader.request(request);
    }

    /// Slider, step and play buttons, accumulation, the frame's time and point count.
    pub(super) fn frames_ui(&mut self, ui: &mut eframe::egui::Ui) {
        if self.live.listening() {
            // Live frames replace the capture's: say what is shown, not the file's frame.
            let placed: Vec<usize> = self.placed_sensors();
            let parts: Vec<String> = self
                .live
                .streams
                .iter()
                .zip(&self.session.project().sensors)
                .enumerate()
                .filter(|(_, (s, _))| s.listener.is_some())
                .map(|(k, (s, sensor))| match s.newest() {
                    Some(f) => format!(
                        "{} frame {}{} · {} points{}",
                        sensor.name,
                        f.meta.start_time_us.map_or("no time".to_string(), |t| {
                            format_frame_time(t, f.meta.time_is_utc)
                        }),
                        if s.recent.len() > 1 {
                            format!(" and {} before", s.recent.len() - 1)
                        } else {
                            String::new()
                        },
                        s.recent.iter().map(|f| f.len()).sum::<usize>(),
                        if k == self.session.active() || placed.contains(&k) {
                            ""
                        } else {
                            " (not shown: no fit)"
                        }
                    ),
                    None => format!("{}: waiting for a frame", sensor.name),
                })
                .collect();
            ui.label(format!(
                "Live{}: {} (the capture comes back when the streams stop)",
                if self.live.paused { ", paused" } else { "" },
                parts.join(" | ")
            ));
            return;
        }
        let Some(loader) = &self.loader else {
            ui.label("No capture to show.");
            return;
        };
        if let Some(e) = &loader.error {
            ui.colored_label(
                egui::Color32::LIGHT_RED,
                format!("{}: {e}", loader.path.display()),
            );
        }
        let n = loader.frames;
        if n == 0 {
            if loader.error.is_none() {
                ui.horizontal(|ui| {
                    ui.add(
                        egui::ProgressBar::new(loader.opening_progress())
                            .desired_width(240.0)
                            .show_percentage(),
                    );
                    ui.label(format!("Indexing {}…", loader.path.display()));
                    if ui.button("Cancel").clicked() {
                        loader.cancel();
                    }
                });
            }
            return;
        }
        let keys = ui.ctx().input(|i| {
            (
                i.key_pressed(egui::Key::P) && !i.modifiers.any(),
                i.key_pressed(egui::Key::PageDown) || i.key_pressed(egui::Key::Period),
                i.key_pressed(egui::Key::PageUp) || i.key_pressed(egui::Key::Comma),
            )
        });
        let wants_keys = super::keys_taken(ui.ctx());
        ui.horizontal(|ui| {
            if ui.button("|<").on_hover_text("First frame").clicked() {
                self.frame = 0;
            }
            if ui.button("<").on_hover_text("Previous frame (PageUp or ,)").clicked()
                || (keys.2 && !wants_keys)
            {
                self.frame = (self.frame + n - 1) % n;
            }
            let play = if self.playing { "Pause" } else { "Play" };
            // One width for both words: the slider beside it must not move.
            let size = egui::vec2(52.0, ui.spacing().interact_size.y);
            if ui
                .add_sized(size, egui::Button::new(play))
                .on_hover_text(format!(
                    "Play at the capture rate ({:.1} frames/s); P",
                    1.0 / loader.frame_period_s()
                ))
                .clicked()
                || (keys.0 && !wants_keys)
            {
                self.playing = !self.playing;
            }
            if ui.button(">").on_hover_text("Next frame (PageDown or .)").clicked()
                || (keys.1 && !wants_keys)
            {
                self.frame = (self.frame + 1) % n;
            }
            let mut shown = self.frame + 1;
            let slider = ui.add(egui::Slider::new(&mut shown, 1..=n));
            super::name_widget(&slider, egui::Role::Slider, "frame");
            if slider.changed() {
                self.frame = shown - 1;
                self.playing = false;
            }
            ui.label(format!("of {n}"));
            ui.label("accumulate");
            let unit = if self.accumulate == 1 { " frame" } else { " frames" };
            ui.add(egui::DragValue::new(&mut self.accumulate).range(1..=n.min(50)).suffix(unit))
                .on_hover_text("Draws several consecutive frames together: the static scene gets denser; moving objects can be hidden");
            if loader.busy() {
                ui.spinner();
            }
        });
        if let Some(c) = &loader.current {
            let first = c.meta.first();
            let time = first
                .and_then(|m| m.start_time_us.map(|t| (t, m.time_is_utc)))
                .map_or("no time".to_string(), |(t, utc)| format_frame_time(t, utc));
            ui.label(format!(
                "Frame {}{} · {time} · {} points{} · loaded in {:.0} ms",
                c.request.first + 1,
                if c.meta.len() > 1 {
                    format!("–{}", c.request.first + c.meta.len())
                } else {
                    String::new()
                },
                c.points.len(),
                if c.meta.len() >= 3 {
                    format!(" ({} moving)", c.moving_points)
                } else {
                    String::new()
                },
                c.load_ms
            ));
            if let Some(d) = c.decimation {
                ui.label(decimation_note(d));
            }
            for w in &c.warnings {
                ui.colored_label(egui::Color32::from_rgb(230, 160, 40), format!("⚠ {w}"));
            }
        }
    }

    /// The fitted pairs as markers in the LiDAR frame, each with where its reference lands.
    pub(super) fn markers(&self) -> Vec<Marker> {
        use eframe::egui::Color32;
        use tiepoint_core::geodesy::Geodetic;
        let fit = self.session.fit().as_ref().ok();
        let lidar_from_ecef = fit.and_then(|c| c.ecef_from_lidar.try_inverse());
        self.pairs()
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                let at = p.point_in_lidar?;
                let colour = self.pair_colour(i, p);
                let reference = fit.zip(lidar_from_ecef).map(|(c, inv)| {
                    // A reference without a height lands at the height the fit gives the point.
                    let h = p.h_m.unwrap_or_else(|| {
                        let e = c.ecef_from_lidar.transform_point(&at.into());
                        Geodetic::from_ecef(&e.coords).h_m
                    });
                    let e = Geodetic::lat_lon_h(p.lat_deg, p.lon_deg, h).to_ecef();
                    inv.transform_point(&e.into()).coords.into()
                });
                Some(Marker {
                    at,
                    label: p.id.clone(),
                    colour,
                    reference,
                    selected: self.session.selected() == Some(i),
                })
            })
            .chain(self.pending_map_in_lidar().map(|at| Marker {
                at,
                label: "map click".into(),
                colour: Color32::WHITE,
                reference: None,
                selected: true,
            }))
            .chain(self.predicted_survey_markers())
            .chain(self.proposed_pairs().map(|(_, p)| Marker {
                at: p.point_in_lidar.unwrap_or_default(),
                label: format!("{}?", p.id),
                colour: PROPOSED,
                reference: None,
                selected: false,
            }))
            .collect()
    }

    /// The image pairs *Align to the map* offers for the active sensor, until accepted or
    /// discarded: shown in both views (amber, "I3?") so that they can be checked first.
    fn proposed_pairs(&self) -> impl Iterator<Item = (usize, &tiepoint_core::pairs::Pair)> {
        self.map_align
            .proposal
            .iter()
            .filter(|(sensor, _)| *sensor == self.session.active())
            .flat_map(|(_, r)| r.pairs.iter())
            .filter(|p| {
                p.source == tiepoint_core::pairs::Source::Image && p.point_in_lidar.is_some()
            })
            .enumerate()
    }

    /// The surveyed points not yet paired, where the fit predicts them in the cloud (dim,
    /// labelled by id): what is left to pick, and where to look.
    fn predicted_survey_markers(&self) -> Vec<Marker> {
        let Some(cal) = self.session.fit().as_ref().ok() else {
            return Vec::new();
        };
        let paired: std::collections::HashSet<&str> =
            self.pairs().iter().map(|p| p.id.as_str()).collect();
        self.project()
            .survey
            .iter()
            .filter(|s| !paired.contains(s.id.as_str()))
            .filter_map(|s| {
                let h = s.h_m.unwrap_or(cal.frame.origin().h_m);
                let g = tiepoint_core::geodesy::Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, h);
                let at = cal.lidar_from_geodetic(&g)?;
                Some(Marker {
                    at: at.into(),
                    label: format!("{}?", s.id),
                    colour: eframe::egui::Color32::from_rgb(150, 150, 170),
                    reference: None,
                    selected: false,
                })
            })
            .collect()
    }

    /// A surveyed point's id clicked in the list: the map centres on it; the 3-D view on
    /// its pair's point, else on where the fit predicts it.
    pub(super) fn show_survey_point(&mut self, id: &str) {
        let Some(s) = self.project().survey.iter().find(|s| s.id == id).cloned() else {
            return;
        };
        self.map_view.centre_on(s.lat_deg, s.lon_deg);
        let paired = self
            .pairs()
            .iter()
            .find(|p| p.id == id)
            .and_then(|p| p.point_in_lidar);
        let predicted = || {
            let cal = self.session.fit().as_ref().ok()?;
            let h = s.h_m.unwrap_or(cal.frame.origin().h_m);
            let g = tiepoint_core::geodesy::Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, h);
            cal.lidar_from_geodetic(&g).map(<[f64; 3]>::from)
        };
        match paired.or_else(predicted) {
            Some(at) => {
                self.view.focus_lidar(at);
                let where_ = if paired.is_some() {
                    "its pair's point".to_string()
                } else {
                    format!("where the fit predicts it, marked \u{201c}{id}?\u{201d},")
                };
                self.status = Some(Ok(format!(
                    "{id} ({}): {where_} in the middle of the 3-D view.",
                    s.label
                )));
            }
            None => {
                self.status = Some(Ok(format!(
                    "{id} ({}): centred on the map; the 3-D view needs a fit to know where it is.",
                    s.label
                )));
            }
        }
    }

    /// What can still be paired in each zone (surveyed points not yet paired, the cloud's
    /// returns), under the fit; recomputed when the fit or the points change.
    pub(super) fn zone_supply(&mut self) -> Option<tiepoint_core::quality::ZoneSupply> {
        use tiepoint_core::quality::{ZoneSupply, zone_of_enu};
        let cal = self.session.fit().as_ref().ok()?;
        let shown = self.view.shown_points();
        let key = (
            self.session.fit_generation(),
            shown.map_or(0, |(g, _)| g + 1),
            self.session.revision(),
        );
        if let Some((k, s)) = &self.zone_supply
            && *k == key
        {
            return Some(s.clone());
        }
        // An edit (a drag, every frame) changes only the survey part: the cloud's returns
        // per zone are kept while the fit and the points are the same.
        let kept_returns = self
            .zone_supply
            .as_ref()
            .filter(|(k, _)| (k.0, k.1) == (key.0, key.1))
            .and_then(|(_, s)| s.returns);
        let mut supply = ZoneSupply::default();
        let paired: std::collections::HashSet<&str> =
            self.pairs().iter().map(|p| p.id.as_str()).collect();
        for s in self
            .project()
            .survey
            .iter()
            .filter(|s| !paired.contains(s.id.as_str()))
        {
            let h = s.h_m.unwrap_or(cal.frame.origin().h_m);
            let g = tiepoint_core::geodesy::Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, h);
            let (r, q) = zone_of_enu(cal, &cal.frame.forward(&g));
            supply.survey[r as usize][q as usize] += 1;
        }
        if kept_returns.is_some() {
            supply.returns = kept_returns;
        } else if let Some((_, points)) = shown {
            // The capture's own returns (sensor 0 of the view), one in STRIDE: counts only
            // need to tell "something to pick" from "nothing".
            const STRIDE: usize = 7;
            let mut returns = [[0usize; 4]; 3];
            let o = points.origin;
            for i in (0..points.len()).step_by(STRIDE) {
                if tiepoint_pick::points::sensor_of(points.attributes(i)) != 0 {
                    continue;
                }
                let q = points.position(i);
                let l = nalgebra::Vector3::new(
                    f64::from(q[0]) + o[0],
                    f64::from(q[1]) + o[1],
                    f64::from(q[2]) + o[2],
                );
                let (r, qd) = zone_of_enu(cal, &cal.transform.apply(&l));
                returns[r as usize][qd as usize] += STRIDE;
            }
            supply.returns = Some(returns);
        }
        self.zone_supply = Some((key, supply.clone()));
        Some(supply)
    }

    /// The pending map click in the LiDAR frame (on the ground), so both views show it.
    fn pending_map_in_lidar(&self) -> Option<[f64; 3]> {
        use tiepoint_core::geodesy::Geodetic;
        let (lat, lon) = self.session.pairing.map()?;
        let c = self.session.fit().as_ref().ok()?;
        let e = Geodetic::lat_lon_h(lat, lon, c.sensor.h_m).to_ecef();
        let p = c.ecef_from_lidar.try_inverse()?.transform_point(&e.into());
        Some([p.x, p.y, self.view.ground_z()])
    }

    /// Direction of north in the LiDAR frame under the current fit.
    pub(super) fn north_in_lidar_deg(&self) -> Option<f32> {
        let c = self.session.fit().as_ref().ok()?;
        let enu_from_lidar = c.transform.enu_from_lidar;
        // Row 1 of the rotation is north expressed in LiDAR axes.
        let (x, y) = (enu_from_lidar[(1, 0)], enu_from_lidar[(1, 1)]);
        Some(y.atan2(x).to_degrees() as f32)
    }

    /// Files dropped on the window: a project opens; tiles become the basemap; a PAIRS.csv
    /// joins the survey; captures and point clouds open in a new project.
    pub(super) fn dropped_files_ui(&mut self, ctx: &egui::Context) {
        let dropped: Vec<PathBuf> = ctx.input(|i| {
            i.raw
                .dropped_files
                .iter()
                .map(|f| f.path().to_path_buf())
                .filter(|p| !p.as_os_str().is_empty())
                .collect()
        });
        for path in dropped {
            let ext = path
                .extension()
                .map(|e| e.to_string_lossy().to_ascii_lowercase())
                .unwrap_or_default();
            // A ROS 2 bag is a folder with its metadata.yaml: a capture, not a tile folder.
            let bag = path.is_dir() && path.join("metadata.yaml").is_file();
            if ext == "json" {
                self.open_project(&path, ctx);
            } else if ext == "mbtiles" || (path.is_dir() && !bag) {
                let s = map_view::custom_source(&path.to_string_lossy());
                self.commands.push(Command::SetBasemap(s.clone()));
                self.map_view.choose_source(s, ctx);
            } else if ext == "csv" && tiepoint_core::pairs::read_pairs_csv(&path).is_ok() {
                self.import_survey(&path);
            } else {
                self.open_capture(&path, ctx);
            }
        }
    }

    /// The basemap with its toolbar, and the pair made of a cloud pick and a map click.
    pub(super) fn map_panel_ui(&mut self, ui: &mut eframe::egui::Ui) {
        use eframe::egui;
        let project_tiles = self.session.project().basemap.clone();
        // A source chosen on the map is the project's from now on (saved with it).
        if let Some(s) = self.map_view.toolbar_ui(ui, project_tiles.as_ref()) {
            self.commands.push(Command::SetBasemap(s));
        }
        if let Some(e) = self.map_view.notice() {
            ui.colored_label(ui.visuals().warn_fg_color, e);
        }
        ui.horizontal(|ui| {
            let both = self.session.pairing.is_complete();
            if ui
                .add_enabled(both, egui::Button::new("Add pair from the two clicks"))
                .on_disabled_hover_text("Click the feature in the 3-D view and on the map first")
                .clicked()
            {
                self.commands.push(Command::PairFromClicks);
            }
            let loading = self.map_view.tiles_loading();
            if loading > 0 {
                ui.spinner();
                ui.label(format!("loading {loading} tiles"));
            }
            if let Ok(c) = self.session.fit()
                && ui.button("Centre on sensor").clicked()
            {
                self.map_view.centre_on(c.sensor.lat_deg, c.sensor.lon_deg);
            }
        });
        let markers = self.map_markers();
        let georef = self
            .session
            .fit()
            .as_ref()
            .ok()
            .map(|c| map_view::georef_of(c, self.session.fit_generation()));
        // What the 3-D view shows (one sensor's frames, a merge, or the live frame).
        let shown = self.view.shown_points().map(|(g, p)| (g, p.clone()));
        let cloud = shown.as_ref().map(|(g, p)| (*g, p));
        self.map_view.pending = self.session.pairing.map();
        let events = self.map_view.map_ui(ui, &markers, georef.as_ref(), cloud);
        let mut moved: Option<(usize, f64, f64)> = None;
        let mut selected = None;
        for e in events {
            match e {
                MapEvent::Selected(i) => selected = Some(i),
                MapEvent::Clicked { lat_deg, lon_deg } => {
                    let stopped = self.session.pairing.map_clicked(lat_deg, lon_deg);
                    self.status = Some(Ok(format!(
                        "Map click at {lat_deg:.7}°, {lon_deg:.7}°{}{}",
                        stopped.map_or(String::new(), |id| format!(
                            " ({id} no longer waits for its pick: press its \u{201c}pair\u{201d} again)"
                        )),
                        if self.session.pairing.cloud().is_some() {
                            "; \u{201c}Add pair from the two clicks\u{201d} makes a pair of it and the cloud pick."
                        } else {
                            "; now click the same feature in the 3-D view."
                        }
                    )));
                }
                MapEvent::MarkerMoved {
                    index,
                    lat_deg,
                    lon_deg,
                } => {
                    if index < self.pairs().len() {
                        moved = Some((index, lat_deg, lon_deg));
                    }
                }
            }
        }
        // A pair's own marker selects it; a surveyed point's (not yet a pair) does nothing.
        if let Some(i) = selected.filter(|&i| i < self.pairs().len()) {
            self.commands.push(Command::SelectPair(i));
        }
        if let Some((i, lat, lon)) = moved
            && let Some(p) = self.pairs().get(i)
        {
            let mut q = p.clone();
            (q.lat_deg, q.lon_deg) = (lat, lon);
            // One drag is one step: successive moves of the same marker merge.
            self.commands.push(Command::SetPair {
                sensor: self.session.active(),
                index: i,
                what: format!("move {} on the map", q.id),
                pair: Box::new(q),
                merging: true,
            });
        }
    }

    /// The pairs' references (coloured by state, with where their LiDAR points land) and the
    /// surveyed points still to pick (grey).
    /// A pair's marker colour in both views: off grey, outlier red, check blue, fit green;
    /// not yet picked grey.
    fn pair_colour(&self, i: usize, p: &tiepoint_core::pairs::Pair) -> eframe::egui::Color32 {
        use eframe::egui::Color32;
        let outlier = self.session.pair_result(i).is_some_and(|r| r.outlier);
        match (p.is_paired() && p.enabled, p.role, outlier) {
            (false, _, _) => Color32::GRAY,
            (_, _, true) => Color32::from_rgb(255, 80, 80),
            (_, tiepoint_core::pairs::Role::Check, _) => Color32::from_rgb(90, 170, 255),
            _ => Color32::from_rgb(80, 230, 120),
        }
    }

    pub(super) fn map_markers(&self) -> Vec<MapMarker> {
        use eframe::egui::Color32;
        let fit = self.session.fit().as_ref().ok();
        let mut out: Vec<MapMarker> = self
            .pairs()
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let colour = self.pair_colour(i, p);
                MapMarker {
                    id: map_view::MarkerId::Pair(i),
                    lat_deg: p.lat_deg,
                    lon_deg: p.lon_deg,
                    label: p.id.clone(),
                    colour,
                    selected: self.session.selected() == Some(i),
                    predicted: fit
                        .zip(p.point_in_lidar)
                        .map(|(c, at)| map_view::landing(c, at)),
                }
            })
            .collect();
        // The pending cloud pick, where it lands under the fit.
        if let (Some(at), Ok(c)) = (self.session.pairing.cloud(), self.session.fit()) {
            let (lat_deg, lon_deg) = map_view::landing(c, at);
            out.push(MapMarker {
                id: map_view::MarkerId::CloudPick,
                lat_deg,
                lon_deg,
                label: "cloud pick".into(),
                colour: Color32::WHITE,
                selected: true,
                predicted: None,
            });
        }
        let picked: std::collections::HashSet<&str> =
            self.pairs().iter().map(|p| p.id.as_str()).collect();
        for (j, s) in self
            .project()
            .survey
            .iter()
            .enumerate()
            .filter(|(_, s)| !picked.contains(&s.id.as_str()))
        {
            out.push(MapMarker {
                id: map_view::MarkerId::Survey(j),
                lat_deg: s.lat_deg,
                lon_deg: s.lon_deg,
                label: s.id.clone(),
                colour: Color32::from_gray(170),
                selected: false,
                predicted: None,
            });
        }
        for (k, p) in self.proposed_pairs() {
            out.push(MapMarker {
                id: map_view::MarkerId::Proposed(k),
                lat_deg: p.lat_deg,
                lon_deg: p.lon_deg,
                label: format!("{}?", p.id),
                colour: PROPOSED,
                selected: false,
                predicted: None,
            });
        }
        out
    }
}
