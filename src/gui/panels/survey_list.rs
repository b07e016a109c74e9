//! The surveyed points still to pair, each with its *pair* button (either order: with a pick
//! waiting the two become a pair; without, the next pick completes it).

use eframe::egui;
use tiepoint_core::pairs::Pair;
use tiepoint_workflow::session::Session;

use crate::gui::commands::Command;

pub fn survey_ui(ui: &mut egui::Ui, session: &Session, out: &mut Vec<Command>) {
    let picked: std::collections::HashSet<&str> =
        session.pairs().iter().map(|p| p.id.as_str()).collect();
    let waiting: Vec<Pair> = session
        .project()
        .survey
        .iter()
        .filter(|s| !picked.contains(&s.id.as_str()))
        .cloned()
        .collect();
    ui.label(format!(
        "Survey: {} GNSS points, {} not yet picked in the cloud. Pick the feature in the 3-D view and press \u{201c}pair\u{201d}, or the other way round.",
        session.project().survey.len(),
        waiting.len()
    ));
    let mut paired = None;
    // Both ways: its coordinate columns are wider than a narrow panel (solid bars: see
    // the pair table).
    ui.spacing_mut().scroll = egui::style::ScrollStyle::solid();
    egui::ScrollArea::both()
        .id_salt("survey list")
        .max_height(220.0)
        .show(ui, |ui| {
            egui::Grid::new("survey").striped(true).show(ui, |ui| {
                for s in &waiting {
                    // Either order: with a pick waiting the two become a pair; without,
                    // the next pick in the 3-D view completes it (click again to cancel).
                    let waiting_for_pick = session.pairing.awaiting() == Some(s.id.as_str());
                    let button = ui
                        .add(egui::Button::selectable(waiting_for_pick, "pair"))
                        .on_hover_text(if session.pairing.cloud().is_some() {
                            "Pair this surveyed point with the point picked in the 3-D view"
                        } else if waiting_for_pick {
                            "Waiting for its pick in the 3-D view; click to cancel"
                        } else {
                            "Then click its feature in the 3-D view"
                        });
                    crate::gui::name_widget(&button, egui::Role::Button, &format!("pair {}", s.id));
                    if button.clicked() {
                        paired = Some(s.id.clone());
                    }
                    ui.label(&s.id);
                    ui.label(&s.label);
                    ui.label(format!("{:.8}°, {:.8}°", s.lat_deg, s.lon_deg));
                    ui.label(s.h_m.map_or("—".into(), |h| format!("h {h:.3} m")));
                    ui.end_row();
                }
            });
        });
    if let Some(id) = paired {
        out.push(Command::PairSurveyPoint(id));
    }
}
