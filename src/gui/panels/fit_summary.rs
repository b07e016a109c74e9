//! The fit in words and numbers: pose, RMSE, warnings, the matrices, and the residual plot.
//! Reads the session only.

use eframe::egui::{self, Color32, RichText};
use nalgebra::Matrix4;
use tiepoint_workflow::session::Session;

pub fn fit_ui(ui: &mut egui::Ui, session: &Session) {
    let fmt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3} m"));
    // The fit runs on a worker: a slow one (hundreds of pairs) shows the last result with
    // this note until the new one arrives. The row is always there, so nothing below moves.
    ui.horizontal(|ui| {
        ui.set_min_height(ui.spacing().interact_size.y);
        if session.fit_pending() && session.pending_for().as_millis() > 150 {
            ui.spinner();
            ui.label(format!(
                "fitting the changed pairs ({:.1} s)… the figures below are the last fit's",
                session.pending_for().as_secs_f64()
            ));
            ui.ctx()
                .request_repaint_after(std::time::Duration::from_millis(100));
        } else {
            let pairs = session.pairs();
            let fit = pairs.iter().filter(|p| p.is_fit()).count();
            let check = pairs.iter().filter(|p| p.is_check()).count();
            ui.strong(format!(
                "Fit: {} model · {fit} fit pairs, {check} check pairs",
                session.model().as_str()
            ));
        }
    });
    match session.fit() {
        Err(e) => {
            ui.colored_label(Color32::LIGHT_RED, format!("No fit: {e}."));
        }
        Ok(cal) => {
            let s = &cal.sensor;
            ui.label(format!(
                "Sensor at {:.8}°, {:.8}°, h {:.3} m (ellipsoidal) · heading {:.2}°",
                s.lat_deg, s.lon_deg, s.h_m, s.heading_deg
            ));
            let known = cal.vertical.source != tiepoint_core::calibrate::VerticalSource::Unknown;
            let above_sea = tiepoint_core::geodesy::GeoidModel::Egm96
                .orthometric_m(s.lat_deg, s.lon_deg, s.h_m)
                .filter(|_| known)
                .map_or(String::new(), |h| {
                    format!(" · sensor {h:.2} m above sea level (EGM96)")
                });
            ui.label(format!(
                "Heights from {}{above_sea}",
                cal.heights_sentence()
            ))
            .on_hover_text(
                "Where the fit's heights come from. Map clicks have none: give the ground's \
                     height above sea level (and, for the horizontal model, the sensor's height \
                     above the ground) so that the sensor and every exported height sit right.",
            );
            let k = cal.transform.condition_number;
            let condition = if !k.is_finite() {
                "condition infinite".to_string()
            } else if k >= 1e4 {
                format!("condition {k:.1e}")
            } else {
                format!("condition {k:.1}")
            };
            ui.label(format!(
                "roll {:.2}°, pitch {:.2}°, yaw {:.2}° · scale {:.6} · {condition}",
                s.roll_deg, s.pitch_deg, s.yaw_deg, cal.transform.scale,
            ))
            .on_hover_text(
                "Condition: the pairs' largest spread over their smallest, in the directions the \
                 model needs; near 1 is good, and a poor geometry is warned about below.",
            );
            ui.label(
                RichText::new(format!(
                    "RMSE horizontal {}, vertical {}, total {} · leave-one-out {}",
                    fmt(Some(cal.rmse.horizontal)),
                    fmt(cal.rmse.vertical),
                    fmt(cal.rmse.total),
                    fmt(cal.loo_rmse.map(|l| l.total.unwrap_or(l.horizontal))),
                ))
                .strong(),
            );
            if let Some(c) = &cal.check {
                ui.label(check_line(c));
            }
            // The fit's own warnings, the same list the exported document carries.
            for w in &cal.warnings {
                ui.colored_label(Color32::YELLOW, format!("Warning: {w}."));
            }
            egui::CollapsingHeader::new("Fitted matrices").show(ui, |ui| {
                ui.label("ecef_from_lidar (LiDAR metres to ECEF metres)");
                matrix_ui(ui, "ecef", &cal.ecef_from_lidar);
                let o = cal.frame.origin();
                ui.label(format!(
                    "enu_from_lidar (ENU about {:.8}°, {:.8}°, h {:.3} m)",
                    o.lat_deg, o.lon_deg, o.h_m
                ));
                matrix_ui(ui, "enu", &cal.transform.enu_from_lidar);
            });
        }
    }
}

/// Per pair, the fit residual and the leave-one-out residual as bars (metres).
pub fn residual_plot_ui(ui: &mut egui::Ui, session: &Session) {
    let Ok(cal) = session.fit() else { return };
    if cal.pairs.is_empty() {
        return;
    }
    // By pair, through the session's id lookup: the fit shown may be older than the pairs
    // (it runs on a worker), and a deletion must not shift the bars onto other pairs.
    let rows: Vec<(String, f64, Option<f64>, bool)> = session
        .pairs()
        .iter()
        .enumerate()
        .filter_map(|(i, p)| {
            let r = session.pair_result(i)?;
            Some((
                p.id.clone(),
                r.residual.offset_m(),
                r.loo_residual.map(|l| l.offset_m()),
                r.outlier,
            ))
        })
        .collect();
    let top = rows
        .iter()
        .map(|r| r.1.max(r.2.unwrap_or(0.0)))
        .fold(0.01, f64::max);
    let (rect, _) = ui.allocate_exact_size(
        egui::vec2(ui.available_width().min(520.0), 110.0),
        egui::Sense::hover(),
    );
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_gray(24));
    let plot = rect.shrink2(egui::vec2(8.0, 16.0));
    let w = plot.width() / rows.len() as f32;
    let font = egui::FontId::proportional(10.0);
    for (k, (id, fit, loo, outlier)) in rows.iter().enumerate() {
        let x = plot.left() + w * k as f32;
        let h = |v: f64| (v / top) as f32 * plot.height();
        let bar = |x0: f32, v: f64, c: Color32| {
            painter.rect_filled(
                egui::Rect::from_min_max(
                    egui::pos2(x0, plot.bottom() - h(v)),
                    egui::pos2(x0 + w * 0.38, plot.bottom()),
                ),
                0.0,
                c,
            );
        };
        bar(
            x + w * 0.08,
            *fit,
            if *outlier {
                Color32::LIGHT_RED
            } else {
                Color32::from_rgb(80, 200, 120)
            },
        );
        if let Some(l) = loo {
            bar(x + w * 0.5, *l, Color32::from_rgb(120, 150, 255));
        }
        painter.text(
            egui::pos2(x + w * 0.5, rect.bottom() - 2.0),
            egui::Align2::CENTER_BOTTOM,
            id,
            font.clone(),
            Color32::GRAY,
        );
    }
    painter.text(
        rect.left_top() + egui::vec2(6.0, 2.0),
        egui::Align2::LEFT_TOP,
        format!(
            "residual per pair: fit (green) and leave-one-out (blue); top {:.3} m",
            top
        ),
        font,
        Color32::GRAY,
    );
}

fn matrix_ui(ui: &mut egui::Ui, id: &str, m: &Matrix4<f64>) {
    egui::Grid::new(id).striped(true).show(ui, |ui| {
        for r in 0..4 {
            for c in 0..4 {
                ui.label(RichText::new(format!("{:>16.6}", m[(r, c)])).monospace());
            }
            ui.end_row();
        }
    });
}

/// The check pairs in words: how many, their RMSE (horizontal, vertical, total) and the
/// largest offset, in metres.
pub fn check_line(c: &tiepoint_core::calibrate::CheckStats) -> String {
    let fmt = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3} m"));
    format!(
        "Check pairs ({}): RMSE horizontal {}, vertical {}, total {} · largest offset {:.3} m",
        c.count,
        fmt(Some(c.rmse_m.horizontal)),
        fmt(c.rmse_m.vertical),
        fmt(c.rmse_m.total),
        c.max_offset_m,
    )
}
