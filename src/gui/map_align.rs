//! *Align to the map*: the active sensor's capture placed on the basemap by matching its
//! ground to the photo (tiepoint_workflow::align), on a worker, around what the map shows —
//! after *Go to…* the place typed. The result is offered, not imposed: the proposed pose with
//! its σ, and image pairs that *Accept* adds to the pair list in one undo step (with the
//! level it used), to refine with clicked pairs as usual.

use std::ops::ControlFlow;

use eframe::egui;
use tiepoint_cloud::{OpenOptions, open_path};
use tiepoint_workflow::align::{AlignJob, AlignResult, Imagery, align_clouds};
use tiepoint_workflow::jobs::Job;
use tiepoint_workflow::levelling::{LEVEL_FRAMES, spread_frames};

use super::App;
use super::commands::Command;

/// The search radius follows what the map shows: half its shorter side, within these, m.
const RADIUS_M: std::ops::RangeInclusive<f64> = 20.0..=300.0;

/// The alignment running, or the one offered.
#[derive(Default)]
pub struct MapAlign {
    /// The sensor it is for, and the job.
    job: Option<(usize, Job<AlignResult>)>,
    /// The sensor it was for, and what it found, until accepted or discarded.
    pub proposal: Option<(usize, Box<AlignResult>)>,
}

impl MapAlign {
    /// An alignment is running.
    #[cfg(test)]
    pub fn busy(&self) -> bool {
        self.job.is_some()
    }
}

impl App {
    /// Starts the alignment of the active sensor around the map's centre.
    pub(super) fn align_to_map(&mut self, ctx: &egui::Context) {
        let Some(loader) = &self.loader else {
            self.status = Some(Err(
                "Open the sensor's capture first: its ground is what is matched to the photo."
                    .into(),
            ));
            return;
        };
        let Some(source) = self.map_view.source().cloned() else {
            self.status = Some(Err(
                "Choose a basemap with aerial imagery first (Map > Basemap source…).".into(),
            ));
            return;
        };
        let Some(sensor) = self.project().sensors.get(self.session.active()).cloned() else {
            return;
        };
        let camera = &self.map_view.camera;
        let near = camera.centre_lat_lon();
        let half = camera.metres_per_pixel() * camera.size[0].min(camera.size[1]) / 2.0;
        let radius_m = half.clamp(*RADIUS_M.start(), *RADIUS_M.end());
        let path = loader.path.clone();
        let frames = spread_frames(0..loader.frames.max(1), LEVEL_FRAMES);
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        let job = AlignJob {
            near,
            radius_m,
            pairs: sensor.pairs.clone(),
            sensor_height_m: sensor.sensor_height_m,
            ground: sensor.ground_orthometric_m.map(|h_m| {
                tiepoint_core::calibrate::GroundHeight::Orthometric {
                    h_m,
                    geoid: tiepoint_core::geodesy::GeoidModel::Egm96,
                }
            }),
            level: true,
            name,
        };
        let basemap = source.name().to_string();
        self.proposal_cleared();
        self.status = Some(Ok(format!(
            "Aligning {} to the map within {radius_m:.0} m of its centre…",
            sensor.name
        )));
        self.map_align.job = Some((
            self.session.active(),
            Job::spawn("aligning to the map", super::waker(ctx), move |progress| {
                let options = OpenOptions::default();
                let mut opened = open_path(&path, &options, &mut |_| {
                    if progress.is_cancelled() {
                        ControlFlow::Break(())
                    } else {
                        ControlFlow::Continue(())
                    }
                })
                .map_err(|e| format!("{e}"))?;
                let mut clouds = Vec::with_capacity(frames.len());
                for k in frames {
                    let (cloud, _) = opened
                        .frame_view(k, &options.decode, 4_000_000)
                        .map_err(|e| format!("{}, frame {k}: {e}", path.display()))?;
                    clouds.push(cloud);
                }
                let imagery =
                    Imagery::from_source(&source, &basemap, near).map_err(|e| format!("{e:#}"))?;
                align_clouds(&clouds, &imagery, &job, &|done, total| {
                    progress.report(done, total)
                })
                .map_err(|e| format!("{e:#}"))
            }),
        ));
    }

    fn proposal_cleared(&mut self) {
        self.map_align.proposal = None;
    }

    /// Takes a finished alignment.
    pub(super) fn poll_map_align(&mut self) {
        if let Some((sensor, job)) = &mut self.map_align.job
            && let Some(r) = job.poll()
        {
            let sensor = *sensor;
            self.map_align.job = None;
            match r {
                Ok(result) => {
                    let a = &result.alignment;
                    self.status = Some(Ok(format!(
                        "Aligned to the map: σ east {:.2} m, north {:.2} m, yaw {:.3}°. Accept adds its image pairs (one undo step takes them back).",
                        a.sigma_east_m, a.sigma_north_m, a.sigma_yaw_deg
                    )));
                    self.map_align.proposal = Some((sensor, Box::new(result)));
                }
                Err(e) => {
                    self.status = Some(Err(format!("Aligning to the map failed: {e}.")));
                }
            }
        }
    }

    /// Adds the proposal's image pairs (and the level it used, when the sensor has none) to
    /// the active sensor, in one undo step.
    pub(super) fn accept_alignment(&mut self) {
        // Only the active sensor's offer is shown, so only it can be accepted.
        if self
            .map_align
            .proposal
            .as_ref()
            .is_none_or(|(sensor, _)| *sensor != self.session.active())
        {
            return;
        }
        let Some((sensor, result)) = self.map_align.proposal.take() else {
            return;
        };
        // An earlier alignment's image pairs are replaced; ids that do not clash with the
        // other pairs: I1, I2, …
        let image = tiepoint_core::pairs::Source::Image;
        let replaced = self.pairs().iter().filter(|p| p.source == image).count();
        let given = self.pairs().len() - replaced;
        let mut take: Vec<_> = result
            .pairs
            .iter()
            .filter(|p| p.source == image)
            .cloned()
            .collect();
        let taken: std::collections::HashSet<String> = self
            .pairs()
            .iter()
            .filter(|p| p.source != image)
            .map(|p| p.id.clone())
            .collect();
        let mut k = 1;
        for p in &mut take {
            while taken.contains(&format!("I{k}")) {
                k += 1;
            }
            p.id = format!("I{k}");
            k += 1;
        }
        let n = take.len();
        let level = result.level.clone();
        self.session.edit(
            &format!("accept the map alignment ({n} image pairs)"),
            |p| {
                if let Some(s) = p.sensors.get_mut(sensor) {
                    s.pairs.retain(|q| q.source != image);
                    s.pairs.extend(take);
                    if s.level.is_none() {
                        s.level = level;
                    }
                    if s.model != tiepoint_core::fit::Model::Horizontal {
                        // Image pairs have no height: the horizontal model fits them.
                        s.model = tiepoint_core::fit::Model::Horizontal;
                    }
                }
            },
        );
        let instead = if replaced > 0 {
            format!(" (instead of the {replaced} of the last alignment)")
        } else {
            String::new()
        };
        self.status = Some(Ok(format!(
            "Added {n} image pairs{instead} to the {given} there; refine with clicked pairs, or undo (Ctrl+Z)."
        )));
    }

    /// The button and the proposal, at the top of the Pairs tab.
    pub(super) fn map_align_ui(&mut self, ui: &mut egui::Ui) {
        let mut out = Vec::new();
        ui.horizontal_wrapped(|ui| {
            if let Some((_, job)) = &self.map_align.job {
                ui.spinner();
                let (done, total) = job.progress();
                ui.label((100 * done).checked_div(total).map_or_else(
                    || "aligning to the map…".to_string(),
                    |pc| format!("aligning to the map… {pc} %"),
                ));
                let c = ui.small_button("cancel");
                super::name_widget(&c, egui::Role::Button, "cancel the alignment");
                if c.clicked() {
                    job.cancel();
                }
                return;
            }
            let can = self.loader.is_some() && self.map_view.source().is_some();
            let b = ui
                .add_enabled(can, egui::Button::new("Align to the map"))
                .on_hover_text(
                    "Match the cloud's ground (markings, kerbs, paths, verges) to the photo \
                     around the map's centre, for the sensor's east, north and heading: Go to \
                     the place first, zoomed so that the sensor is in view",
                )
                .on_disabled_hover_text("Needs the sensor's capture and an aerial basemap");
            super::name_widget(&b, egui::Role::Button, "align to the map");
            if b.clicked() {
                out.push(Command::AlignToMap);
            }
        });
        if let Some((_, result)) = self
            .map_align
            .proposal
            .as_ref()
            .filter(|(sensor, _)| *sensor == self.session.active())
        {
            let a = &result.alignment;
            let image = result
                .pairs
                .iter()
                .filter(|p| p.source == tiepoint_core::pairs::Source::Image)
                .count();
            egui::Frame::group(ui.style()).show(ui, |ui| {
                ui.label(format!(
                    "Sensor at {:.7}°, {:.7}°, heading {:.2}°",
                    result.fitted.calibration.sensor.lat_deg,
                    result.fitted.calibration.sensor.lon_deg,
                    result.fitted.calibration.sensor.heading_deg
                ));
                ui.label(format!(
                    "σ east {:.2} m, north {:.2} m, yaw {:.3}°; match {:.2} (next best {:.2})",
                    a.sigma_east_m, a.sigma_north_m, a.sigma_yaw_deg, a.score, a.runner_up
                ));
                for w in &result.warnings {
                    ui.colored_label(egui::Color32::YELLOW, w);
                }
                ui.horizontal(|ui| {
                    let b = ui.button(format!("Accept {image} image pairs"));
                    super::name_widget(&b, egui::Role::Button, "accept the alignment");
                    if b.clicked() {
                        out.push(Command::AcceptAlignment);
                    }
                    let d = ui.button("Discard");
                    super::name_widget(&d, egui::Role::Button, "discard the alignment");
                    if d.clicked() {
                        out.push(Command::DiscardAlignment);
                    }
                });
            });
        }
        ui.separator();
        self.commands.extend(out);
    }

    /// The proposal dropped.
    pub(super) fn discard_alignment(&mut self) {
        if self.map_align.proposal.take().is_some() {
            self.status = Some(Ok("The alignment was discarded.".into()));
        }
    }
}
