//! *Find pairs* on the survey tab: the surveyed points not yet paired, searched for in the
//! active sensor's capture from the current fit (on a worker), listed with their confidence,
//! most useful first; accepted ones become pairs (one undo step), the fit follows, and the
//! next round searches again with it until a round finds nothing more to accept.

use std::collections::HashSet;
use std::ops::ControlFlow;

use eframe::egui;
use tiepoint_cloud::{OpenOptions, open_path};
use tiepoint_pick::autopair::{
    DEFAULT_MIN_CONFIDENCE, Proposal, Round, SEARCH_FRAMES, find, search_points,
};
use tiepoint_workflow::jobs::Job;

use super::App;
use super::commands::Command;

/// The search, its proposals and what the user said about them.
pub struct FoundPairs {
    job: Option<Job<Round>>,
    /// The last round's proposals and misses.
    pub round: Option<Round>,
    /// *Accept all* takes the proposals at or above this.
    pub min_confidence: f64,
    /// Proposals the user rejected (by surveyed id): not proposed again.
    rejected: HashSet<String>,
    /// Accepted: search again once the fit has them.
    again: bool,
    /// Rounds run since *Find pairs* was pressed.
    rounds: usize,
    /// Pairs accepted since *Find pairs* was pressed.
    accepted: usize,
}

impl Default for FoundPairs {
    fn default() -> Self {
        Self {
            job: None,
            round: None,
            min_confidence: DEFAULT_MIN_CONFIDENCE,
            rejected: HashSet::new(),
            again: false,
            rounds: 0,
            accepted: 0,
        }
    }
}

impl FoundPairs {
    /// A search is running or waits for the fit to start the next round.
    pub fn busy(&self) -> bool {
        self.job.is_some() || self.again
    }

    /// The proposals still to decide on: not rejected, not paired since.
    fn open<'a>(&'a self, paired: &'a HashSet<&str>) -> impl Iterator<Item = &'a Proposal> + 'a {
        self.round
            .iter()
            .flat_map(|r| &r.proposals)
            .filter(move |p| {
                !self.rejected.contains(&p.pair.id) && !paired.contains(p.pair.id.as_str())
            })
    }
}

impl App {
    /// Starts a round of the search on a worker: ten frames of the active sensor's capture
    /// from the shown one, the current pairs and the survey.
    pub(super) fn find_pairs(&mut self, ctx: &egui::Context, first: bool) {
        let Some(loader) = &self.loader else {
            self.status = Some(Err(
                "Open a capture first: pairs are found in its points.".into()
            ));
            return;
        };
        if self.session.fit().is_err() {
            self.status = Some(Err(
                "Finding pairs needs a fit first: pair at least three surveyed points by hand."
                    .into(),
            ));
            return;
        }
        let path = loader.path.clone();
        let frames = loader.frames.max(1);
        let start = self.frame.min(frames - 1);
        let range = start..(start + SEARCH_FRAMES).min(frames);
        let pairs = self.pairs().to_vec();
        let survey: Vec<_> = self
            .project()
            .survey
            .iter()
            .filter(|s| !self.found.rejected.contains(&s.id))
            .cloned()
            .collect();
        let options = match self.project().sensors.get(self.session.active()) {
            Some(sensor) => tiepoint_workflow::fitting::app_options(sensor),
            None => return,
        };
        if first {
            self.found.rounds = 0;
            self.found.accepted = 0;
        }
        self.found.again = false;
        self.found.job = Some(Job::spawn(
            "finding pairs",
            super::waker(ctx),
            move |progress| {
                let mut source = open_path(&path, &OpenOptions::default(), &mut |_| {
                    if progress.is_cancelled() {
                        ControlFlow::Break(())
                    } else {
                        ControlFlow::Continue(())
                    }
                })
                .map_err(|e| format!("{e}"))?;
                let points = search_points(&mut source, range, &OpenOptions::default().decode)
                    .map_err(|e| format!("{}, {e}", path.display()))?;
                find(&points, &pairs, &survey, &options)
            },
        ));
    }

    /// Takes a finished round; starts the next once accepted pairs are fitted.
    pub(super) fn poll_found_pairs(&mut self, ctx: &egui::Context) {
        if let Some(job) = &mut self.found.job
            && let Some(r) = job.poll()
        {
            self.found.job = None;
            match r {
                Ok(round) => {
                    self.found.rounds += 1;
                    let n = round.proposals.len();
                    self.status = Some(Ok(if self.found.accepted > 0 {
                        format!(
                            "Round {}: {} more found; {} accepted so far.",
                            self.found.rounds, n, self.found.accepted
                        )
                    } else {
                        format!(
                            "Found {n} of the survey's points in the cloud; {} not found.",
                            round.misses.len()
                        )
                    }));
                    self.found.round = Some(round);
                }
                Err(e) => self.status = Some(Err(format!("Finding pairs failed: {e}"))),
            }
        }
        if self.found.again && !self.session.fit_pending() {
            self.find_pairs(ctx, false);
        }
    }

    /// Accepts the proposals for `ids` as pairs of the active sensor, in one undo step.
    pub(super) fn accept_found(&mut self, ids: &[String]) {
        let Some(round) = &self.found.round else {
            return;
        };
        let take: Vec<_> = round
            .proposals
            .iter()
            .filter(|p| ids.contains(&p.pair.id))
            .map(|p| p.pair.clone())
            .collect();
        if take.is_empty() {
            return;
        }
        let n = take.len();
        let active = self.session.active();
        self.session.edit(&format!("accept {n} found pairs"), |p| {
            if let Some(s) = p.sensors.get_mut(active) {
                for pair in take {
                    if !s.pairs.iter().any(|q| q.id == pair.id) {
                        s.pairs.push(pair);
                    }
                }
            }
        });
        self.found.accepted += n;
        self.found.round = None;
        self.found.again = true;
        self.status = Some(Ok(format!(
            "Accepted {n} found pairs; searching again with the new fit."
        )));
    }

    /// The *Find pairs* section above the survey list.
    pub(super) fn found_pairs_ui(&mut self, ui: &mut egui::Ui) {
        let paired: HashSet<&str> = self.session.pairs().iter().map(|p| p.id.as_str()).collect();
        let mut out = Vec::new();
        let open: Vec<Proposal> = self.found.open(&paired).cloned().collect();
        let above = open
            .iter()
            .filter(|p| p.confidence >= self.found.min_confidence)
            .count();
        ui.horizontal_wrapped(|ui| {
            let can = self.loader.is_some() && self.session.fit().is_ok();
            if self.found.busy() {
                ui.spinner();
                ui.label("finding pairs…");
            } else {
                let b = ui
                    .add_enabled(can, egui::Button::new("Find pairs"))
                    .on_hover_text(
                        "Search the cloud where the fit puts every surveyed point not yet paired, \
                         snap there as a click would, and list what is found with a confidence",
                    )
                    .on_disabled_hover_text("Needs a capture and a fit (three pairs or more)");
                super::name_widget(&b, egui::Role::Button, "find pairs");
                if b.clicked() {
                    out.push(Command::FindPairs);
                }
            }
            ui.label("accept ≥");
            let c = ui.add(
                egui::DragValue::new(&mut self.found.min_confidence)
                    .range(0.0..=1.0)
                    .speed(0.01)
                    .fixed_decimals(2),
            );
            super::name_widget(&c, egui::Role::SpinButton, "minimum confidence");
            let b = ui.add_enabled(
                above > 0,
                egui::Button::new(format!("Accept all ({above})")),
            );
            super::name_widget(&b, egui::Role::Button, "accept all found pairs");
            if b.clicked() {
                let ids = open
                    .iter()
                    .filter(|p| p.confidence >= self.found.min_confidence)
                    .map(|p| p.pair.id.clone())
                    .collect();
                out.push(Command::AcceptFound(ids));
            }
        });
        if !open.is_empty() {
            egui::CollapsingHeader::new(format!("{} found, most useful first", open.len()))
                .id_salt("found pairs")
                .default_open(true)
                .show(ui, |ui| {
                    egui::ScrollArea::vertical()
                        .id_salt("found list")
                        .max_height(160.0)
                        .show(ui, |ui| {
                            egui::Grid::new("found").striped(true).show(ui, |ui| {
                                for h in ["", "", "id", "label", "confidence", "off fit", "snapped by"] {
                                    ui.strong(h);
                                }
                                ui.end_row();
                                for p in &open {
                                    let a = ui.small_button("accept");
                                    super::name_widget(&a, egui::Role::Button, &format!("accept {}", p.pair.id));
                                    if a.clicked() {
                                        out.push(Command::AcceptFound(vec![p.pair.id.clone()]));
                                    }
                                    let r = ui.small_button("reject");
                                    super::name_widget(&r, egui::Role::Button, &format!("reject {}", p.pair.id));
                                    if r.clicked() {
                                        out.push(Command::RejectFound(p.pair.id.clone()));
                                    }
                                    let id = ui.add(egui::Button::new(&p.pair.id).frame(false));
                                    if id.clicked() {
                                        out.push(Command::ShowSurveyPoint(p.pair.id.clone()));
                                    }
                                    ui.label(&p.pair.label);
                                    let text = format!("{:.2}", p.confidence);
                                    if p.confidence >= self.found.min_confidence {
                                        ui.label(text);
                                    } else {
                                        ui.weak(text);
                                    }
                                    ui.label(format!("{:.1} cm", p.offset_m * 100.0))
                                        .on_hover_text(format!(
                                            "From where the fit puts it (its σ there {:.1} cm, searched {:.2} m around); the leave-one-out RMSE {} with it",
                                            p.predicted_sigma_m * 100.0,
                                            p.search_radius_m,
                                            p.loo_gain_m.map_or("—".into(), |g| if g >= 0.0 {
                                                format!("drops {:.1} mm", g * 1e3)
                                            } else {
                                                format!("rises {:.1} mm", -g * 1e3)
                                            })
                                        ));
                                    ui.label(&p.how);
                                    ui.end_row();
                                }
                            });
                        });
                });
        } else if let Some(round) = &self.found.round
            && !self.found.busy()
        {
            ui.weak(format!(
                "Nothing more to propose; {} surveyed points not found (hover for why).",
                round.misses.len()
            ))
            .on_hover_text(
                round
                    .misses
                    .iter()
                    .map(|m| format!("{}: {}", m.id, m.why))
                    .collect::<Vec<_>>()
                    .join("\n"),
            );
        }
        self.commands.extend(out);
    }

    /// A proposal rejected: not proposed again this session.
    pub(super) fn reject_found(&mut self, id: String) {
        self.status = Some(Ok(format!("{id} will not be proposed again.")));
        self.found.rejected.insert(id);
    }
}
