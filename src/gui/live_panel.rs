//! On site: a sensor streaming over UDP shown live in the 3-D view (pause to click on a
//! frame, record to pcap), and a GNSS rover whose averaged fixes become surveyed points.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use eframe::egui::{self, Color32};
use tiepoint_cloud::live::rover::{Rover, quality_name};
use tiepoint_cloud::live::serial::{BAUD_RATES, looks_like_port};
use tiepoint_cloud::live::{ListenOptions, Listener};
use tiepoint_core::pairs::{Pair, Role, Source};
use tiepoint_render::{Layer, PackedPoints};

use super::App;

/// A sensor that stops sending for this long is reported silent.
const SILENT_AFTER: Duration = Duration::from_secs(2);

pub struct LivePanel {
    pub open: bool,
    pub bind: String,
    pub data_port: u16,
    pub position_port: u16,
    pub listener: Option<Listener>,
    /// Keep the frame on screen (to click on it) while packets keep coming.
    pub paused: bool,
    pub record_path: String,
    pub error: Option<String>,
    pub rover_open: bool,
    pub rover_addr: String,
    /// The serial port's speed; None keeps what the port is set to.
    pub rover_baud: Option<u32>,
    pub rover: Option<Rover>,
    pub seconds: f64,
    pub accept_float: bool,
    pub rover_status: Option<Result<String, String>>,
}

impl Default for LivePanel {
    fn default() -> Self {
        Self {
            open: false,
            bind: "0.0.0.0".into(),
            data_port: 2368,
            position_port: 8308,
            listener: None,
            paused: false,
            record_path: "live.pcap".into(),
            error: None,
            rover_open: false,
            rover_addr: "192.168.1.50:5017".into(),
            rover_baud: Some(115_200),
            rover: None,
            seconds: 10.0,
            accept_float: false,
            rover_status: None,
        }
    }
}

impl LivePanel {
    /// The stream's state for the status bar.
    pub fn status(&self) -> Option<String> {
        let l = self.listener.as_ref()?;
        let h = l.health();
        Some(format!(
            "live {}: {}{}{}",
            l.data_addr.port(),
            h.summary(SILENT_AFTER),
            if self.paused { " · paused" } else { "" },
            h.recording
                .as_ref()
                .filter(|_| l.is_recording())
                .map_or(String::new(), |p| format!(" · recording {}", p.display()))
        ))
    }
}

impl App {
    /// Shows the newest live frame in the 3-D view (unless paused).
    pub(super) fn poll_live(&mut self, ctx: &egui::Context) {
        let Some(l) = &self.live.listener else { return };
        let frames = l.take_frames();
        ctx.request_repaint_after(Duration::from_millis(50));
        if self.live.paused {
            return;
        }
        if let Some(cloud) = frames.last() {
            let points = PackedPoints::from_layers(&[Layer {
                cloud,
                sensor_position: [0.0; 3],
                sensor: 0,
                moving: None,
            }]);
            points.grid();
            let ground = super::frames::ground_height(&points);
            self.view.set_points(Arc::new(points), ground);
        }
    }

    pub(super) fn live_ui(&mut self, ctx: &egui::Context) {
        let mut open = self.live.open;
        egui::Window::new("Live sensor").open(&mut open).show(ctx, |ui| {
            let live = &mut self.live;
            ui.label("Listen for a Velodyne on this computer's network (the sensor sends to this address).");
            ui.horizontal(|ui| {
                ui.label("address");
                ui.add(egui::TextEdit::singleline(&mut live.bind).desired_width(110.0));
                ui.label("data port");
                ui.add(egui::DragValue::new(&mut live.data_port));
                ui.label("position port");
                ui.add(egui::DragValue::new(&mut live.position_port));
            });
            ui.horizontal(|ui| {
                if live.listener.is_none() {
                    if ui.button("Start listening").clicked() {
                        let parse = |port: u16| format!("{}:{port}", live.bind.trim()).parse::<SocketAddr>();
                        match (parse(live.data_port), parse(live.position_port)) {
                            (Ok(data), Ok(position)) => {
                                let options = ListenOptions {
                                    data,
                                    position: (live.position_port != 0).then_some(position),
                                    ..ListenOptions::on_port(live.data_port)
                                };
                                match Listener::start(options) {
                                    Ok(l) => {
                                        live.listener = Some(l);
                                        live.error = None;
                                    }
                                    Err(e) => live.error = Some(format!("{e}.")),
                                }
                            }
                            _ => {
                                live.error = Some(format!(
                                    "\u{201c}{}\u{201d} is not an IP address (0.0.0.0 listens on every network)",
                                    live.bind
                                ))
                            }
                        }
                    }
                } else if ui.button("Stop").clicked() {
                    live.listener = None;
                }
                ui.checkbox(&mut live.paused, "pause")
                    .on_hover_text("Keeps the current frame in the 3-D view so you can click on it");
            });
            ui.horizontal(|ui| {
                ui.label("record to");
                ui.add(egui::TextEdit::singleline(&mut live.record_path).desired_width(220.0));
                if let Some(l) = &live.listener {
                    if l.is_recording() {
                        if ui.button("Stop recording").clicked()
                            && let Some(p) = l.finish_recording()
                        {
                            live.error = None;
                            live.rover_status = Some(Ok(format!("Recorded {} (opens like any capture).", p.display())));
                        }
                    } else if ui.button("Record").clicked() {
                        let path = PathBuf::from(live.record_path.trim());
                        if let Err(e) = l.start_recording(&path, 1 << 30) {
                            live.error = Some(format!("{e}."));
                        }
                    }
                }
            });
            if let Some(e) = &live.error {
                ui.colored_label(Color32::LIGHT_RED, e);
            }
            if let Some(s) = live.status() {
                ui.label(s);
            }
            if let Some(h) = live.listener.as_ref().map(|l| l.health())
                && let Some(n) = &h.last_nmea
            {
                ui.label(format!("GPS in position packets: {n}"));
            }
        });
        self.live.open = open;
        self.rover_ui(ctx);
    }

    fn rover_ui(&mut self, ctx: &egui::Context) {
        let mut open = self.live.rover_open;
        let mut recorded = None;
        egui::Window::new("GNSS rover")
            .open(&mut open)
            .show(ctx, |ui| {
                let live = &mut self.live;
                ui.label("NMEA (GGA, GST) from the receiver or NTRIP client's TCP port (host:port), or a serial port (/dev/ttyUSB0):");
                ui.horizontal(|ui| {
                    ui.add(egui::TextEdit::singleline(&mut live.rover_addr).desired_width(180.0));
                    let serial = looks_like_port(&live.rover_addr);
                    if serial {
                        let shown = |b: Option<u32>| b.map_or("speed as set".to_string(), |b| format!("{b} baud"));
                        let combo = egui::ComboBox::from_id_salt("rover baud")
                            .selected_text(shown(live.rover_baud))
                            .show_ui(ui, |ui| {
                                for b in std::iter::once(None).chain(BAUD_RATES.map(Some)) {
                                    ui.selectable_value(&mut live.rover_baud, b, shown(b));
                                }
                            });
                        super::name_widget(&combo.response, egui::Role::ComboBox, "serial speed");
                        combo
                            .response
                            .on_hover_text("The receiver's serial speed (USB receivers ignore it)");
                    }
                    if live.rover.is_none() {
                        if ui.button("Connect").clicked() {
                            let addr = live.rover_addr.trim();
                        let opened = if serial {
                            Rover::open_serial(addr, live.rover_baud)
                        } else {
                            Rover::connect_tcp(addr)
                        };
                        match opened {
                                Ok(r) => {
                                    live.rover = Some(r);
                                    live.rover_status = None;
                                }
                                Err(e) => live.rover_status = Some(Err(format!("{e}."))),
                            }
                        }
                    } else if ui.button("Disconnect").clicked() {
                        live.rover = None;
                    }
                });
                let Some(rover) = &live.rover else {
                    super::status_ui(ui, &live.rover_status);
                    return;
                };
                let s = rover.state();
                match &s.last {
                    Some(f) => {
                        let colour = if f.quality == 4 {
                            Color32::LIGHT_GREEN
                        } else {
                            Color32::YELLOW
                        };
                        ui.colored_label(
                            colour,
                            format!(
                                "{} · {} satellites · HDOP {} · σ {}",
                                quality_name(f.quality),
                                f.satellites.map_or("?".into(), |n| n.to_string()),
                                f.hdop.map_or("?".into(), |h| format!("{h:.1}")),
                                s.sigma_h_m
                                    .map_or("—".into(), |v| format!("{:.3} m horizontal", v)),
                            ),
                        );
                        ui.label(format!(
                            "{:.9}°, {:.9}°, h {} (ellipsoidal)",
                            f.lat_deg,
                            f.lon_deg,
                            f.h_m.map_or("—".into(), |h| format!("{h:.3} m"))
                        ));
                    }
                    None => {
                        ui.label("No position yet.");
                    }
                }
                ui.label(format!(
                    "{} sentences, {} with bad checksums, {} unreadable lines",
                    s.sentences, s.checksum_errors, s.other_errors
                ));
                if s.sentences == 0 && s.checksum_errors + s.other_errors >= 3 {
                    ui.colored_label(
                        Color32::YELLOW,
                        "Nothing readable arrives: the serial speed is probably wrong; try another one (Disconnect, choose, Connect).",
                    );
                }
                if let Some(e) = &s.error {
                    ui.colored_label(Color32::LIGHT_RED, e);
                }
                ui.horizontal(|ui| {
                    ui.add(
                        egui::DragValue::new(&mut live.seconds)
                            .range(1.0..=300.0)
                            .suffix(" s"),
                    );
                    ui.checkbox(&mut live.accept_float, "accept float / DGPS");
                    if ui.button("Record point").clicked() {
                        rover.record_point(live.seconds, live.accept_float);
                        live.rover_status =
                            Some(Ok(format!("Averaging {:.0} s of fixes…", live.seconds)));
                    }
                });
                if let Some(r) = rover.recorded() {
                    match r {
                        Ok(p) => recorded = Some(p),
                        Err(e) => live.rover_status = Some(Err(format!("{e}."))),
                    }
                }
                super::status_ui(ui, &live.rover_status);
                ctx.request_repaint_after(Duration::from_millis(200));
            });
        self.live.rover_open = open;
        if let Some(p) = recorded {
            let id = (1..)
                .map(|k| format!("R{k}"))
                .find(|id| !self.project.survey.iter().any(|s| &s.id == id))
                .unwrap_or_default();
            let point = Pair {
                id: id.clone(),
                label: "rover point".into(),
                point_in_lidar: None,
                lat_deg: p.lat_deg,
                lon_deg: p.lon_deg,
                h_m: p.h_m,
                source: Source::Gnss,
                sigma_h_m: Some(p.sigma_h_m),
                sigma_v_m: p.sigma_v_m,
                enabled: true,
                role: Role::Fit,
            };
            self.edit(&format!("record {id}"), |d| d.survey.push(point));
            self.live.rover_status = Some(Ok(format!(
                "{id} recorded from {} fixes (σ {:.3} m, {} rejected): pick it in the 3-D view and press \u{201c}pair\u{201d}.",
                p.fixes, p.sigma_h_m, p.rejected
            )));
        }
    }
}
