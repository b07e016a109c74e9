//! Several sensors at one site in one view: every sensor with a fit is brought into the
//! calibrated sensor's LiDAR frame through the Earth (its `ecef_from_lidar`, then the active
//! one's inverse), its frames matched in time (nearest start, after its clock offset), and
//! packed with its own sensor number so both views can colour or hide sensors.

use std::sync::Arc;

use eframe::egui;
use nalgebra::{Matrix4, Point3};
use tiepoint_cloud::PointCloud;
use tiepoint_cloud::sync::nearest_frame;
use tiepoint_pick::{Layer, PackedPoints};
use tiepoint_render::ColourMode;

use super::App;
use super::commands::Command;
use super::frames::{FrameLoader, FrameRequest, ground_height};
use tiepoint_workflow::clock_offset::{OffsetEstimate, estimate_offset};
use tiepoint_workflow::jobs::Job;
use tiepoint_workflow::project::Refinement;

#[derive(Default)]
pub struct Merge {
    pub on: bool,
    /// Loaders of the other sensors, by sensor index.
    pub others: Vec<(usize, FrameLoader)>,
    /// What the shown merge was made of: (sensor, first frame, count) per part.
    pub shown: Vec<(usize, usize, usize)>,
    /// The placements (`transforms_to_active`) the shown merge was made with: a new fit that
    /// leaves them as they were (another sensor's, a label's edit) redoes nothing.
    pub placed_with: Vec<(usize, Matrix4<f64>)>,
    /// A clock-offset estimate running on a worker, for sensor `.0`.
    estimating: Option<(usize, Job<OffsetEstimate>)>,
    /// An ICP refinement running on a worker, for sensor `.0`.
    refining: Option<(usize, Job<Refinement>)>,
    pub status: Option<Result<String, String>>,
}

/// `q = t · p` for every point, in f64, onto origin 0.
pub(super) fn transformed(cloud: &PointCloud, t: &Matrix4<f64>) -> PointCloud {
    let mut c = cloud.clone();
    c.origin = [0.0; 3];
    c.positions = (0..cloud.len())
        .map(|i| {
            let p = t.transform_point(&Point3::from(cloud.position_f64(i)));
            [p.x as f32, p.y as f32, p.z as f32]
        })
        .collect();
    c
}

impl App {
    /// `lidar_active_from_lidar_s` for every sensor with a fit of its own pairs.
    pub(super) fn transforms_to_active(&self) -> Vec<(usize, Matrix4<f64>)> {
        let Ok(active) = self.session.fit() else {
            return Vec::new();
        };
        let Some(inv) = active.ecef_from_lidar.try_inverse() else {
            return Vec::new();
        };
        self.session
            .project()
            .sensors
            .iter()
            .enumerate()
            .filter(|(k, _)| *k != self.session.active())
            .filter_map(|(k, s)| {
                // The ICP-refined calibration when there is one, else the pair fit.
                let ecef_from_lidar = match &s.refined {
                    Some(r) => Matrix4::from_fn(|i, j| r.ecef_from_lidar[i][j]),
                    None => self.session.sensor_fit(k)?.ecef_from_lidar,
                };
                Some((k, inv * ecef_from_lidar))
            })
            .collect()
    }

    /// The other sensors that can be shown in the active one's frame (they have a fit).
    pub(super) fn placed_sensors(&self) -> Vec<usize> {
        self.transforms_to_active()
            .into_iter()
            .map(|(k, _)| k)
            .collect()
    }

    pub(super) fn set_merge(&mut self, on: bool, ctx: &egui::Context) {
        self.merge.on = on;
        self.merge.others.clear();
        self.merge.shown.clear();
        if on {
            for (k, _) in self.transforms_to_active() {
                if let Some(path) = self.session.project().sensors[k].capture.clone() {
                    let first = FrameRequest {
                        first: self.frame,
                        count: self.accumulate,
                    };
                    self.merge
                        .others
                        .push((k, FrameLoader::open(&path, first, ctx)));
                }
            }
            self.view.style.mode = ColourMode::Sensor;
            self.merge.status = Some(if self.merge.others.is_empty() {
                Err(
                    "No other sensor has a fit yet: pair features for it first (choose it above)."
                        .into(),
                )
            } else {
                Ok(format!(
                    "Merging {} other sensor(s) into this one's frame.",
                    self.merge.others.len()
                ))
            });
        } else if let Some(c) = self.loader.as_ref().and_then(|l| l.current.as_ref()) {
            self.view.set_points(c.points.clone(), c.ground_z);
        }
    }

    /// Asks every other sensor for the frames matching the active one's, and shows the merge
    /// once all have arrived.
    pub(super) fn poll_merge(&mut self) {
        let Some(active) = self.loader.as_ref().and_then(|l| l.current.as_ref()) else {
            return;
        };
        let start = active.meta.first().and_then(|m| m.start_time_us);
        let count = active.request.count;
        let offsets: Vec<f64> = self
            .project()
            .sensors
            .iter()
            .map(|s| s.clock_offset_us)
            .collect();
        let own_offset = offsets.get(self.session.active()).copied().unwrap_or(0.0);
        let mut parts = vec![(self.session.active(), active.request.first, count)];
        let mut ready = true;
        for (k, loader) in &mut self.merge.others {
            loader.poll();
            let starts: Vec<i64> = loader
                .meta
                .iter()
                .map(|m| m.start_time_us.unwrap_or(0))
                .collect();
            let Some(j) = start.and_then(|t| nearest_frame(&starts, t, offsets[*k] - own_offset))
            else {
                ready = false;
                continue;
            };
            let want = FrameRequest { first: j, count };
            loader.request(want);
            match &loader.current {
                Some(c) if c.request == want => parts.push((*k, j, count)),
                _ => ready = false,
            }
        }
        if !ready || parts == self.merge.shown {
            return;
        }
        let to_active = self.transforms_to_active();
        let mut clouds: Vec<(usize, PointCloud, Vec<bool>)> = Vec::new();
        for (c, m) in active.clouds.iter().zip(active.moving.iter()) {
            clouds.push((self.session.active(), c.clone(), m.clone()));
        }
        for (k, loader) in &self.merge.others {
            let (Some(c), Some((_, t))) = (&loader.current, to_active.iter().find(|(s, _)| s == k))
            else {
                continue;
            };
            for (cloud, m) in c.clouds.iter().zip(c.moving.iter()) {
                clouds.push((*k, transformed(cloud, t), m.clone()));
            }
        }
        let layers: Vec<Layer<'_>> = clouds
            .iter()
            .map(|(k, cloud, m)| Layer {
                cloud,
                sensor_position: to_active
                    .iter()
                    .find(|(s, _)| s == k)
                    .map_or([0.0; 3], |(_, t)| [t[(0, 3)], t[(1, 3)], t[(2, 3)]]),
                sensor: *k,
                moving: Some(m),
            })
            .collect();
        let points = PackedPoints::from_layers(&layers);
        points.grid();
        let ground = ground_height(&points);
        self.view.set_points(Arc::new(points), ground);
        self.merge.shown = parts;
    }

    /// Estimates sensor `k`'s clock offset against the active one on a worker: from the moving
    /// objects both see when both sensors have a fit (it works across recording computers),
    /// else from the recording host's clock.
    pub(super) fn estimate_offset(&mut self, k: usize) {
        let (Some(a), Some(b)) = (
            self.session
                .project()
                .sensors
                .get(self.session.active())
                .and_then(|s| s.capture.clone()),
            self.session
                .project()
                .sensors
                .get(k)
                .and_then(|s| s.capture.clone()),
        ) else {
            return;
        };
        // Both sensors in the active fit's ENU frame, when both have a fit.
        let enu = |c: &tiepoint_core::calibrate::Calibration, frame: &Matrix4<f64>| {
            frame * c.ecef_from_lidar
        };
        let motion = match (self.session.fit().as_ref().ok(), self.session.sensor_fit(k)) {
            (Some(ca), Some(cb)) => {
                let enu_from_ecef = ca.frame.enu_from_ecef_matrix();
                Some((enu(ca, &enu_from_ecef), enu(cb, &enu_from_ecef)))
            }
            _ => None,
        };
        let job = Job::spawn(
            "the clock offset estimate",
            super::waker(&self.ctx),
            move |_| estimate_offset(&a, &b, motion),
        );
        self.merge.estimating = Some((k, job));
    }

    /// Refines sensor `k`'s calibration by point-to-plane ICP against the shown sensor, on
    /// the static background of 5 frames of each, on a worker.
    pub(super) fn refine_sensor(&mut self, k: usize) {
        let (Ok(target), Some(t_sensor), Some(s_sensor)) = (
            self.session.fit(),
            self.session.project().sensors.get(self.session.active()),
            self.session.project().sensors.get(k),
        ) else {
            return;
        };
        let Some(source) = self.session.sensor_fit(k) else {
            self.merge.status = Some(Err(format!(
                "{} has no fit to refine: pair features for it first.",
                s_sensor.name
            )));
            return;
        };
        let (Some(tc), Some(sc)) = (t_sensor.capture.clone(), s_sensor.capture.clone()) else {
            return;
        };
        let generator = tiepoint_workflow::GENERATOR;
        let target = tiepoint_core::calibration::CalibrationDocument::new(
            target,
            &t_sensor.pairs,
            generator,
        );
        let source = tiepoint_core::calibration::CalibrationDocument::new(
            source,
            &s_sensor.pairs,
            generator,
        );
        let against = t_sensor.name.clone();
        let job = Job::spawn("the ICP refinement", super::waker(&self.ctx), move |_| {
            tiepoint_workflow::refine::refine_sensor(&target, &tc, &source, &sc, 5, &against)
                .map_err(|e| format!("{e:#}"))
        });
        self.merge.refining = Some((k, job));
    }

    pub(super) fn poll_refinement(&mut self) {
        let Some((k, job)) = &mut self.merge.refining else {
            return;
        };
        let k = *k;
        let Some(r) = job.poll() else { return };
        self.merge.refining = None;
        let name = self.session.project().sensors[k].name.clone();
        match r {
            Ok(refined) => {
                self.merge.status = Some(Ok(format!(
                    "{name} refined against {}: RMS {:.3} m before, {:.3} m after, {:.0} % inliers, {} iterations{}; the pair fit is kept as the original.",
                    refined.against,
                    refined.rms_before_m,
                    refined.rms_after_m,
                    refined.inlier_fraction * 100.0,
                    refined.iterations,
                    if refined.converged {
                        ""
                    } else {
                        " (not converged)"
                    }
                )));
                self.commands.push(Command::SetRefinement {
                    sensor: k,
                    refined: Some(Box::new(refined)),
                    what: format!("refine {name}"),
                });
            }
            Err(e) => {
                self.merge.status = Some(Err(format!(
                    "{name} not refined (its calibration is unchanged): {e}."
                )))
            }
        }
    }

    pub(super) fn poll_offset_estimate(&mut self) {
        let Some((k, job)) = &mut self.merge.estimating else {
            return;
        };
        let k = *k;
        let Some(r) = job.poll() else { return };
        self.merge.estimating = None;
        match r {
            Ok(OffsetEstimate {
                offset_us: offset,
                source: how,
            }) => {
                let own = self.session.project().sensors[self.session.active()].clock_offset_us;
                self.commands.push(Command::SetClockOffset {
                    sensor: k,
                    offset_us: own + offset,
                    what: "clock offset".into(),
                    merging: false,
                });
                self.merge.shown.clear();
                self.merge.status = Some(Ok(format!(
                    "{}'s clock is {:+.3} ms from {}'s ({how}).",
                    self.session.project().sensors[k].name,
                    offset / 1e3,
                    self.session.project().sensors[self.session.active()].name
                )));
            }
            Err(e) => self.merge.status = Some(Err(format!("No offset estimate: {e}."))),
        }
    }

    /// Per sensor: its fit, visibility in the views, clock offset; the merge switch.
    pub(super) fn sensors_ui(&mut self, ui: &mut egui::Ui) {
        if self.session.project().sensors.len() < 2 {
            return;
        }
        let ctx = ui.ctx().clone();
        let mut on = self.merge.on;
        if ui
            .checkbox(&mut on, "merge the sensors in both views")
            .on_hover_text("Every sensor with a fit of its own, brought into this sensor's frame through the Earth, frames matched in time")
            .changed()
        {
            self.set_merge(on, &ctx);
        }
        let mut estimate = None;
        let mut refine = None;
        let mut discard = None;
        let mut offset_edit = None;
        egui::Grid::new("sensors").striped(true).show(ui, |ui| {
            for (k, s) in self.session.project().sensors.iter().enumerate() {
                let fit = self.session.sensor_fit(k);
                let mut shown = self.view.style.hidden_sensors & (1 << k) == 0;
                if ui.checkbox(&mut shown, &s.name).changed() {
                    self.view.style.hidden_sensors ^= 1 << k;
                }
                ui.label(match (fit, &s.refined) {
                    (Some(c), None) => format!("{} pairs, RMSE {:.3} m", s.pairs.len(), c.rmse.horizontal),
                    (Some(c), Some(r)) => format!(
                        "{} pairs, RMSE {:.3} m; ICP RMS {:.3} m, then {:.3} m",
                        s.pairs.len(),
                        c.rmse.horizontal,
                        r.rms_before_m,
                        r.rms_after_m
                    ),
                    (None, _) => format!("{} pairs, no fit", s.pairs.len()),
                });
                if k == self.session.active() {
                    ui.label("(shown)");
                } else {
                    let mut ms = (s.clock_offset_us - self.session.project().sensors[self.session.active()].clock_offset_us) / 1e3;
                    if ui
                        .add(egui::DragValue::new(&mut ms).speed(0.1).suffix(" ms"))
                        .on_hover_text("Its clock minus the shown sensor's: frames are matched by start time after this")
                        .changed()
                    {
                        offset_edit = Some((k, ms));
                    }
                    if ui.button("estimate").clicked() {
                        estimate = Some(k);
                    }
                    if ui
                        .button(if s.refined.is_some() { "ICP again" } else { "ICP" })
                        .on_hover_text("Refine its calibration against the shown sensor by point-to-plane ICP on their static background")
                        .clicked()
                    {
                        refine = Some(k);
                    }
                    if s.refined.is_some() && ui.button("discard ICP").clicked() {
                        discard = Some(k);
                    }
                }
                ui.end_row();
            }
        });
        if let Some((k, ms)) = offset_edit {
            let own = self.session.project().sensors[self.session.active()].clock_offset_us;
            self.commands.push(Command::SetClockOffset {
                sensor: k,
                offset_us: own + ms * 1e3,
                what: format!("clock offset {}", self.session.project().sensors[k].name),
                merging: true,
            });
            self.merge.shown.clear();
        }
        if let Some(k) = estimate {
            self.estimate_offset(k);
        }
        if let Some(k) = refine {
            self.refine_sensor(k);
        }
        if let Some(k) = discard {
            let name = self.session.project().sensors[k].name.clone();
            self.commands.push(Command::SetRefinement {
                sensor: k,
                refined: None,
                what: format!("discard {name}'s ICP"),
            });
        }
        if self.merge.refining.is_some() {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label("refining by ICP…");
            });
        }
        if self.merge.estimating.is_some() {
            ui.horizontal(|ui| {
                ui.spinner();
                ui.label("estimating the clock offset…");
            });
        }
        super::status_ui(ui, &self.merge.status);
        if self.merge.on {
            for (k, l) in &self.merge.others {
                if let (Some(c), Some(a)) = (
                    &l.current,
                    self.loader.as_ref().and_then(|l| l.current.as_ref()),
                ) {
                    let dt = match (
                        c.meta.first().and_then(|m| m.start_time_us),
                        a.meta.first().and_then(|m| m.start_time_us),
                    ) {
                        (Some(b), Some(a)) => format!(
                            "{:+.1} ms",
                            (b as f64
                                - self.session.project().sensors[*k].clock_offset_us
                                - a as f64)
                                / 1e3
                        ),
                        _ => "—".into(),
                    };
                    ui.label(format!(
                        "{}: frame {} matched to frame {} (start Δt {dt})",
                        self.session.project().sensors[*k].name,
                        c.request.first + 1,
                        a.request.first + 1
                    ));
                }
            }
        }
    }
}
