//! The pair table and the selected pair's editor: reads the session, asks for changes as
//! commands (toggle, delete, re-pick, select, edit), so it never edits the document itself.

use eframe::egui::{self, Color32};
use tiepoint_core::calibrate::Residual;
use tiepoint_core::pairs::{Pair, Role};
use tiepoint_workflow::session::Session;

use crate::gui::commands::Command;

/// Widest the label column gets before labels are cut (the whole label shows on hover).
const LABEL_COLUMN_PX: f32 = 110.0;

/// A pair's fit residual, its leave-one-out offset (m) and whether it is an outlier.
type Row = Option<(Residual, Option<f64>, bool)>;

/// The pairs of the active sensor: buttons, the table, the editor of the selected one.
pub struct PairTable;

impl PairTable {
    pub fn ui(ui: &mut egui::Ui, session: &Session, out: &mut Vec<Command>) {
        Self::toolbar_ui(ui, session, out);
        Self::table_ui(ui, session, out);
        if let Some(i) = session.selected()
            && let Some(p) = session.pairs().get(i)
        {
            Self::editor_ui(ui, session, i, p, out);
        }
    }

    /// Toggle, Delete, Re-pick for the selected pair.
    fn toolbar_ui(ui: &mut egui::Ui, session: &Session, out: &mut Vec<Command>) {
        ui.horizontal(|ui| {
            ui.strong(format!("Pairs ({})", session.pairs().len()));
            let sel = session.selected();
            if ui
                .add_enabled(sel.is_some(), egui::Button::new("Toggle"))
                .on_hover_text("Space")
                .clicked()
                && let Some(i) = sel
            {
                out.push(Command::TogglePair(i));
            }
            if ui
                .add_enabled(sel.is_some(), egui::Button::new("Delete"))
                .on_hover_text("Del")
                .clicked()
                && let Some(i) = sel
            {
                out.push(Command::DeletePair(i));
            }
            if ui
                .add_enabled(
                    sel.is_some() && session.pairing.cloud().is_some(),
                    egui::Button::new("Re-pick"),
                )
                .on_hover_text("Give the selected pair the point picked in the 3-D view")
                .clicked()
            {
                out.push(Command::RepickSelected);
            }
        });
    }

    /// One row per pair: on, id (selects), label, role, source, residuals, state.
    fn table_ui(ui: &mut egui::Ui, session: &Session, out: &mut Vec<Command>) {
        let rows: Vec<Row> = (0..session.pairs().len())
            .map(|i| {
                session
                    .pair_result(i)
                    .map(|r| (r.residual, r.loo_residual.map(|l| l.offset_m()), r.outlier))
            })
            .collect();
        // A solid scroll bar below the table: a floating one lies over the last row and takes
        // its clicks.
        ui.spacing_mut().scroll = egui::style::ScrollStyle::solid();
        egui::ScrollArea::horizontal()
            .id_salt("pair table")
            .show(ui, |ui| {
                egui::Grid::new("pairs")
                    .striped(true)
                    .min_col_width(20.0)
                    .show(ui, |ui| {
                        for h in [
                            "on", "id", "label", "role", "source", "dE m", "dN m", "dU m", "LOO",
                            "",
                        ] {
                            ui.strong(h);
                        }
                        ui.end_row();
                        for (i, p) in session.pairs().iter().enumerate() {
                            Self::row_ui(ui, session, i, p, rows[i], out);
                            ui.end_row();
                        }
                    });
            });
    }

    fn row_ui(
        ui: &mut egui::Ui,
        session: &Session,
        i: usize,
        p: &Pair,
        row: Row,
        out: &mut Vec<Command>,
    ) {
        let mut q = p.clone();
        let on = ui.checkbox(&mut q.enabled, "");
        let enabled = q.enabled;
        on.widget_info(|| {
            egui::WidgetInfo::selected(egui::Role::CheckBox, true, enabled, format!("use {}", p.id))
        });
        let selected = session.selected() == Some(i);
        if ui.selectable_label(selected, &p.id).clicked() {
            out.push(Command::SelectPair(i));
        }
        // Long labels are cut to keep the residual columns in sight; the whole on hover.
        ui.scope(|ui| {
            ui.set_max_width(LABEL_COLUMN_PX);
            ui.add(egui::Label::new(&p.label).truncate())
                .on_hover_text(&p.label);
        });
        let role = egui::ComboBox::from_id_salt(("role", i))
            .selected_text(q.role.as_str())
            .width(56.0)
            .show_ui(ui, |ui| {
                ui.selectable_value(&mut q.role, Role::Fit, "fit");
                ui.selectable_value(&mut q.role, Role::Check, "check");
            });
        crate::gui::name_widget(
            &role.response,
            egui::Role::ComboBox,
            &format!("role of {}", p.id),
        );
        ui.label(p.source.as_str());
        match row {
            Some((r, loo, outlier)) => {
                ui.label(format!("{:+.3}", r.e));
                ui.label(format!("{:+.3}", r.n));
                ui.label(r.u.map_or("—".into(), |u| format!("{u:+.3}")));
                ui.label(loo.map_or("—".into(), |l| format!("{l:.3} m")));
                if outlier {
                    ui.colored_label(Color32::LIGHT_RED, "outlier").on_hover_text(
                        "Its leave-one-out residual is far beyond the others': a mis-click, or the wrong feature",
                    );
                } else if p.role == Role::Check {
                    ui.colored_label(Color32::from_rgb(90, 170, 255), "check");
                } else if p.is_fit() && p.h_m.is_none() && session.model().needs_heights() {
                    ui.colored_label(Color32::from_rgb(90, 170, 255), "checked")
                        .on_hover_text(format!(
                            "No height: the {} model checks it horizontally instead of fitting it. Tick h to fit it.",
                            session.model().as_str()
                        ));
                } else {
                    ui.label("");
                }
            }
            None => {
                for _ in 0..4 {
                    ui.label("");
                }
                ui.label(if p.point_in_lidar.is_none() {
                    "not picked"
                } else {
                    ""
                });
            }
        }
        if q != *p {
            let what = if q.enabled != p.enabled {
                "toggle pair"
            } else {
                "change role"
            };
            out.push(Command::SetPair {
                sensor: session.active(),
                index: i,
                pair: Box::new(q),
                what: what.into(),
                merging: false,
            });
        }
    }

    /// The ellipsoidal height and its *h* box: unticked, the value stays (greyed) and the pair
    /// is horizontal-only (a horizontal check for models that need heights); ticked again,
    /// the value comes back. A pair that never had one starts at the fit's prediction for
    /// its point, not at 0 m.
    /// Returns whether *h* was toggled (its own undo step, not merged with dragging).
    fn height_ui(ui: &mut egui::Ui, session: &Session, q: &mut Pair) -> bool {
        let mut has_h = q.h_m.is_some();
        let predicted = session.fit().as_ref().ok().and_then(|c| {
            q.lidar()
                .map(|l| c.geodetic_from_lidar(&l).h_m)
                .filter(|h| h.is_finite())
        });
        // Nothing to tick to (no height kept, no fit to predict one): said, not a box that
        // springs back.
        let can_tick = has_h || q.held_h_m.is_some() || predicted.is_some();
        let r = ui
            .add_enabled(can_tick, egui::Checkbox::new(&mut has_h, "h"))
            .on_hover_text(
                "Use the reference's ellipsoidal height. Unticked, the pair counts horizontally only; its height is kept.",
            )
            .on_disabled_hover_text(
                "No height to use yet: it starts at the fit's prediction for this point once there is a fit (pick the point in the cloud first).",
            );
        let (on, name) = (has_h, format!("use the height of {}", q.id));
        r.widget_info(|| egui::WidgetInfo::selected(egui::Role::CheckBox, can_tick, on, &name));
        let toggled = has_h != q.h_m.is_some();
        if toggled {
            q.use_height(has_h, predicted);
        }
        // Shown and typed above sea level (EGM96) when the user asks: surveys and maps give
        // heights that way; the pair keeps its ellipsoidal height either way.
        let asl_id = egui::Id::unique("pair heights above sea level");
        let mut asl = ui.data(|d| d.get_temp::<bool>(asl_id)).unwrap_or(false);
        let n = tiepoint_core::geodesy::GeoidModel::Egm96.undulation_m(q.lat_deg, q.lon_deg);
        match (&mut q.h_m, q.held_h_m) {
            (Some(h), _) => {
                let name = format!("height of {}", q.id);
                match n.filter(|_| asl) {
                    Some(n) => {
                        let mut above_sea = *h - n;
                        let r = ui.add(
                            egui::DragValue::new(&mut above_sea)
                                .speed(0.001)
                                .max_decimals(4)
                                .suffix(" m a.s.l."),
                        );
                        crate::gui::name_widget(&r, egui::Role::SpinButton, &name);
                        if r.changed() {
                            *h = (above_sea + n).clamp(
                                *tiepoint_core::geodesy::PLAUSIBLE_HEIGHT_M.start(),
                                *tiepoint_core::geodesy::PLAUSIBLE_HEIGHT_M.end(),
                            );
                        }
                    }
                    None => {
                        let r = ui.add(
                            egui::DragValue::new(h)
                                .range(tiepoint_core::geodesy::PLAUSIBLE_HEIGHT_M)
                                .speed(0.001)
                                .max_decimals(4)
                                .suffix(" m"),
                        );
                        crate::gui::name_widget(&r, egui::Role::SpinButton, &name);
                    }
                }
                if ui
                    .selectable_label(asl, "a.s.l.")
                    .on_hover_text(
                        "Show and type the height above sea level (EGM96) instead of above the \
                         WGS 84 ellipsoid; the pair keeps its ellipsoidal height",
                    )
                    .clicked()
                {
                    asl = !asl;
                    ui.data_mut(|d| d.insert_temp(asl_id, asl));
                }
            }
            (None, Some(held)) => {
                ui.add_enabled(false, egui::Label::new(format!("{held:.4} m (not used)")))
                    .on_disabled_hover_text("Kept: tick h to use it again.");
            }
            (None, None) => {
                ui.weak("no height");
            }
        }
        toggled
    }

    /// The selected pair's label, reference, LiDAR point and source; typing and dragging a
    /// value are one step each to undo.
    fn editor_ui(ui: &mut egui::Ui, session: &Session, i: usize, p: &Pair, out: &mut Vec<Command>) {
        let mut q = p.clone();
        let mut toggled = false;
        egui::Frame::group(ui.style()).show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.strong(&p.id);
                ui.label("label");
                let r = ui.add(egui::TextEdit::singleline(&mut q.label).desired_width(200.0));
                crate::gui::name_widget(&r, egui::Role::TextInput, &format!("label of {}", p.id));
            });
            egui::Grid::new("selected pair").show(ui, |ui| {
                ui.label("reference");
                ui.add(
                    egui::DragValue::new(&mut q.lat_deg)
                        .range(-90.0..=90.0)
                        .speed(1e-7)
                        .max_decimals(9)
                        .suffix("°"),
                );
                ui.add(
                    egui::DragValue::new(&mut q.lon_deg)
                        .range(-180.0..=180.0)
                        .speed(1e-7)
                        .max_decimals(9)
                        .suffix("°"),
                );
                toggled = Self::height_ui(ui, session, &mut q);
                ui.end_row();
                ui.label("in the cloud");
                match &mut q.point_in_lidar {
                    Some(xyz) => {
                        for v in xyz.iter_mut() {
                            ui.add(
                                egui::DragValue::new(v)
                                    .speed(0.001)
                                    .max_decimals(4)
                                    .suffix(" m"),
                            );
                        }
                    }
                    None => {
                        ui.label("not picked yet: pick it in the 3-D view and press Re-pick");
                    }
                }
                ui.end_row();
                if session.project().elevation.is_some() {
                    ui.label("");
                    if ui
                        .button("height from the elevation layer")
                        .on_hover_text(
                            "The ground's height at the reference from the site's elevation \
                             layer (σ 3 m): for a feature on the ground — a kerb corner, a \
                             pole's foot, a marking — not a roof or a tree",
                        )
                        .clicked()
                    {
                        out.push(Command::PairHeightFromElevation(i));
                    }
                    ui.end_row();
                }
                ui.label("source");
                egui::ComboBox::from_id_salt("selected source")
                    .selected_text(q.source.as_str())
                    .show_ui(ui, |ui| {
                        use tiepoint_core::pairs::Source;
                        for s in [Source::Gnss, Source::Map, Source::Manual] {
                            ui.selectable_value(&mut q.source, s, s.as_str());
                        }
                    });
                ui.end_row();
            });
        });
        if q != *p {
            out.push(Command::SetPair {
                sensor: session.active(),
                index: i,
                what: match (toggled, q.h_m.is_some()) {
                    (true, true) => format!("use the height of {}", q.id),
                    (true, false) => format!("set the height of {} aside", q.id),
                    _ => format!("edit {}", q.id),
                },
                pair: Box::new(q),
                merging: !toggled,
            });
        }
    }
}
