//! *Level from the ground* for the horizontal model: the active sensor's capture read on a
//! worker (ten frames spread over it), the roll and pitch of its ground plane put in the
//! project as one undo step; unticked, the sensor is taken as level again.

use eframe::egui;
use tiepoint_cloud::{OpenOptions, open_path};
use tiepoint_core::level::Level;
use tiepoint_workflow::jobs::Job;
use tiepoint_workflow::levelling::level_from_source;

use super::App;
use super::commands::{Command, VerticalEdit};

impl App {
    /// Starts the level of the active sensor on a worker.
    pub(super) fn level_from_ground(&mut self, ctx: &egui::Context) {
        let Some(loader) = &self.loader else {
            self.status = Some(Err(
                "Open the sensor's capture first: the level comes from the ground in it.".into(),
            ));
            return;
        };
        let path = loader.path.clone();
        let frames = loader.frames.max(1);
        let sensor = self.session.active();
        self.level_job = Some((
            sensor,
            Job::spawn("levelling", super::waker(ctx), move |_| {
                let options = OpenOptions::default();
                let mut source =
                    open_path(
                        &path,
                        &options,
                        &mut |_| std::ops::ControlFlow::Continue(()),
                    )
                    .map_err(|e| format!("{e}"))?;
                let name = path.file_name().map_or_else(
                    || path.display().to_string(),
                    |n| n.to_string_lossy().into(),
                );
                level_from_source(&mut source, 0..frames, &options.decode, &name)
                    .map_err(|e| format!("{e:#}"))
            }),
        ));
    }

    /// Takes a finished level.
    pub(super) fn poll_level(&mut self) {
        if let Some((sensor, job)) = &mut self.level_job
            && let Some(r) = job.poll()
        {
            let sensor = *sensor;
            self.level_job = None;
            match r {
                Ok(_) if sensor != self.session.active() => {
                    self.status = Some(Err(
                        "The level found was another sensor's: level this one again.".into(),
                    ));
                }
                Ok(level) => {
                    self.status = Some(Ok(format!(
                        "Levelled from the ground: {}.",
                        level.sentence()
                    )));
                    self.commands
                        .push(Command::SetVertical(VerticalEdit::Level(Some(Box::new(
                            level,
                        )))));
                }
                Err(e) => self.status = Some(Err(format!("Levelling failed: {e}."))),
            }
        }
    }

    /// The toggle and what it found, for the horizontal model's settings.
    pub(super) fn level_ui(&mut self, ui: &mut egui::Ui, horizontal: bool, level: Option<&Level>) {
        ui.horizontal_wrapped(|ui| {
            if self.level_job.is_some() {
                ui.spinner();
                ui.label("levelling from the ground…");
                return;
            }
            let mut on = level.is_some();
            let r = ui
                .add_enabled(
                    horizontal && self.loader.is_some(),
                    egui::Checkbox::new(&mut on, "level from the ground"),
                )
                .on_hover_text(
                    "Fit the ground plane around the sensor (its lowest returns, what moves left \
                     out) for its roll and pitch; the map pairs give yaw and position. Without \
                     it the horizontal model takes the sensor as level, and a tilt of 1° costs \
                     0.9 m of height at 50 m.",
                )
                .on_disabled_hover_text("For the horizontal model, with the sensor's capture open");
            super::name_widget(&r, egui::Role::CheckBox, "level from the ground");
            if r.changed() {
                self.commands.push(if on {
                    Command::LevelFromGround
                } else {
                    Command::SetVertical(VerticalEdit::Level(None))
                });
            }
            match level {
                Some(l) if horizontal => {
                    ui.label(format!(
                        "roll {:.2}°, pitch {:.2}° (± {:.2}°)",
                        l.roll_deg, l.pitch_deg, l.sigma_deg
                    ))
                    .on_hover_text(l.sentence());
                }
                _ if horizontal => {
                    ui.weak("taken as level");
                }
                _ => {}
            }
        });
    }
}
