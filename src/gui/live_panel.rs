//! On site: sensors streaming over UDP, each on its own port, shown live in the 3-D view and
//! merged through their fits (pause to click on a frame, record each to pcap), and a GNSS rover whose averaged fixes become surveyed points.

use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;
use tiepoint_workflow::jobs::Job;

use eframe::egui::{self, Color32};
use nalgebra::Matrix4;
use tiepoint_cloud::PointCloud;
use tiepoint_cloud::background::{STATIC_SHARE, VOXEL_M, moving_mask};
use tiepoint_cloud::live::rover::{Rover, quality_name};
use tiepoint_cloud::live::serial::{BAUD_RATES, looks_like_port};
use tiepoint_cloud::live::{ListenOptions, Listener};
use tiepoint_core::pairs::{Pair, Role, Source};
use tiepoint_pick::{Layer, PackedPoints};

use super::App;
use super::commands::Command;
use super::merge::transformed;

/// Live frames accumulated at most (the 3-D view's "accumulate", capped: a dual-return
/// VLP-32C frame is 1.2 M points).
const LIVE_ACCUMULATE_MAX: usize = 10;

/// A rover position older than this is said to be old (receivers send 1–20 a second).
const ROVER_STALE_AFTER: Duration = Duration::from_secs(3);

/// A sensor that stops sending for this long is reported silent.
const SILENT_AFTER: Duration = Duration::from_secs(2);

/// One sensor's stream: the project sensor it feeds, where it listens, and its newest frame.
pub struct LiveStream {
    pub data_port: u16,
    /// 0: no position packets.
    pub position_port: u16,
    pub listener: Option<Listener>,
    pub record_path: String,
    /// An Ouster sensor's metadata JSON (its lidar packets need it); empty: none.
    pub ouster_metadata: String,
    /// The latest frames received, newest last: as many as the 3-D view accumulates (kept
    /// while paused, and for the merge with the others).
    pub recent: VecDeque<Arc<PointCloud>>,
    pub message: Option<Result<String, String>>,
}

impl LiveStream {
    pub fn newest(&self) -> Option<&Arc<PointCloud>> {
        self.recent.back()
    }

    /// Velodyne's factory ports for the first sensor; the next ones one port up each, as a
    /// site with several sensors must set them apart.
    fn for_sensor(k: usize) -> Self {
        let k = k.min(100) as u16;
        Self {
            data_port: 2368 + k,
            position_port: 8308 + k,
            listener: None,
            record_path: if k == 0 {
                "live.pcap".into()
            } else {
                format!("live-{}.pcap", k + 1)
            },
            ouster_metadata: String::new(),
            recent: VecDeque::new(),
            message: None,
        }
    }
}

pub struct LivePanel {
    pub open: bool,
    pub bind: String,
    /// One per project sensor, in the project's order.
    pub streams: Vec<LiveStream>,
    /// Keep the frames on screen (to click on them) while packets keep coming.
    pub paused: bool,
    /// Live frames were shown: the capture's go back in when the last stream stops.
    pub was_listening: bool,
    /// Frames arrived since the points on screen were built.
    changed: bool,
    /// The points being built from the newest frames on a worker (packing, placing the other
    /// sensors and the picking grid take tens of ms at a million points: not on the UI thread).
    building: Option<Job<(Arc<PackedPoints>, f32)>>,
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
            streams: Vec::new(),
            paused: false,
            was_listening: false,
            changed: false,
            building: None,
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
    /// Whether any sensor is listening (live frames then replace the capture's).
    pub fn listening(&self) -> bool {
        self.streams.iter().any(|s| s.listener.is_some())
    }

    /// A stream for every project sensor (new sensors get the next free ports); one at least,
    /// so that a project without a sensor yet can still listen.
    pub fn match_sensors(&mut self, sensors: usize) {
        let want = sensors.max(1);
        while self.streams.len() < want {
            let k = self.streams.len();
            self.streams.push(LiveStream::for_sensor(k));
        }
        self.streams.truncate(want);
    }

    /// The streams' state for the status bar.
    pub fn status(&self) -> Option<String> {
        let parts: Vec<String> = self
            .streams
            .iter()
            .filter_map(|s| {
                let l = s.listener.as_ref()?;
                let h = l.health();
                Some(format!(
                    "live {}: {}{}",
                    l.data_addr.port(),
                    h.summary(SILENT_AFTER),
                    h.recording
                        .as_ref()
                        .filter(|_| l.is_recording())
                        .map_or(String::new(), |p| format!(" · recording {}", p.display()))
                ))
            })
            .collect();
        (!parts.is_empty()).then(|| parts.join(" | ") + if self.paused { " · paused" } else { "" })
    }
}

impl App {
    /// Shows the newest live frames in the 3-D view (unless paused): the shown sensor's as
    /// they come, the other sensors' placed in its frame through their fits.
    pub(super) fn poll_live(&mut self, ctx: &egui::Context) {
        ctx.request_repaint_after(Duration::from_millis(50));
        let paused = self.live.paused;
        let keep = self.accumulate.clamp(1, LIVE_ACCUMULATE_MAX);
        for s in &mut self.live.streams {
            let Some(l) = &s.listener else { continue };
            let frames = l.take_frames();
            if paused || frames.is_empty() {
                continue;
            }
            s.recent.extend(frames.into_iter().map(Arc::new));
            self.live.changed = true;
        }
        for s in &mut self.live.streams {
            while s.recent.len() > keep {
                s.recent.pop_front();
            }
        }
        if let Some(job) = &mut self.live.building {
            match job.poll() {
                Some(Ok((points, ground))) => {
                    self.live.building = None;
                    // Built before a pause: the frame on screen stays the one paused on.
                    if !paused {
                        self.view.set_points(points, ground);
                    }
                }
                None => return,
                Some(Err(e)) => {
                    self.live.building = None;
                    self.status = Some(Err(e));
                }
            }
        }
        if paused || !std::mem::take(&mut self.live.changed) {
            return;
        }
        let to_active = self.transforms_to_active();
        let active = self.session.active();
        let frames: Vec<LiveFrame> = self
            .live
            .streams
            .iter()
            .enumerate()
            .filter_map(|(k, s)| {
                let place = if k == active {
                    None
                } else {
                    Some(to_active.iter().find(|(j, _)| *j == k)?.1)
                };
                Some(s.recent.iter().map(move |cloud| (k, cloud.clone(), place)))
            })
            .flatten()
            .collect();
        if frames.is_empty() {
            return;
        }
        self.live.building = Some(Job::spawn("the live view", super::waker(ctx), move |_| {
            Ok(build_points(&frames))
        }));
    }

    /// After the last live stream stops: the capture's frames (or their merge) again.
    pub(super) fn show_capture_again(&mut self) {
        self.live.building = None;
        self.live.changed = false;
        self.merge.shown.clear();
        if !self.merge.on
            && let Some(c) = self.loader.as_ref().and_then(|l| l.current.as_ref())
        {
            self.view.set_points(c.points.clone(), c.ground_z);
        }
    }

    pub(super) fn live_ui(&mut self, ctx: &egui::Context) {
        let mut open = self.live.open;
        self.live
            .match_sensors(self.session.project().sensors.len());
        let names: Vec<String> = self
            .project()
            .sensors
            .iter()
            .map(|s| s.name.clone())
            .collect();
        let placed: Vec<usize> = self.placed_sensors();
        let active = self.session.active();
        egui::Window::new("Live sensors").open(&mut open).show(ctx, |ui| {
            let live = &mut self.live;
            ui.label("Listen for Velodyne, Hesai and Ouster sensors on this computer's network: each project sensor on its own port (set the sensor to send there; Ouster: 7502).");
            ui.horizontal(|ui| {
                ui.label("address");
                let r = ui.add(egui::TextEdit::singleline(&mut live.bind).desired_width(110.0));
                super::name_widget(&r, egui::Role::TextInput, "listen address");
                ui.checkbox(&mut live.paused, "pause")
                    .on_hover_text("Keeps the current frames in the 3-D view so you can click on them");
            });
            let several = live.streams.len() > 1;
            for (k, s) in live.streams.iter_mut().enumerate() {
                let name = names.get(k).map_or("sensor", String::as_str);
                ui.separator();
                ui.push_id(k, |ui| {
                    stream_ui(ui, s, name, &live.bind);
                    if several && k != active && s.listener.is_some() && !placed.contains(&k) {
                        ui.colored_label(
                            Color32::YELLOW,
                            format!("{name} has no fit yet: its frames are received and recorded but not shown in {}'s frame.", names.get(active).map_or("this", String::as_str)),
                        );
                    }
                });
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
                        let (h, from_geoid) = rover_height(f.h_m, f.altitude_msl_m, f.lat_deg, f.lon_deg);
                        ui.label(format!(
                            "{:.9}°, {:.9}°, h {} (ellipsoidal{})",
                            f.lat_deg,
                            f.lon_deg,
                            h.map_or("—".into(), |h| format!("{h:.3} m")),
                            if from_geoid {
                                ": its altitude above sea level + EGM96, as the receiver gives no geoid separation"
                            } else {
                                ""
                            }
                        ));
                        if f.geoid_separation_m == Some(0.0) {
                            ui.colored_label(Color32::YELLOW, separation_zero_sentence(f.lat_deg, f.lon_deg));
                        }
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
                } else if !s.connected {
                    ui.colored_label(
                        Color32::LIGHT_RED,
                        "The rover's stream ended (the receiver or NTRIP client closed it): Disconnect, then Connect again.",
                    );
                }
                if let Some(age) = s.last_at.map(|t| t.elapsed())
                    && age > ROVER_STALE_AFTER
                {
                    ui.colored_label(
                        Color32::YELLOW,
                        format!("The last position is {:.0} s old.", age.as_secs_f64()),
                    );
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
                if let Some(a) = rover.averaging() {
                    ui.add(egui::ProgressBar::new(a.done as f32).text(format!(
                        "averaging: {} fixes kept, {} left out",
                        a.fixes, a.rejected
                    )));
                }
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
                .find(|id| !self.session.project().survey.iter().any(|s| &s.id == id))
                .unwrap_or_default();
            let (rover_h, from_geoid) = rover_height(p.h_m, p.altitude_msl_m, p.lat_deg, p.lon_deg);
            let point = Pair {
                id: id.clone(),
                label: "rover point".into(),
                point_in_lidar: None,
                lat_deg: p.lat_deg,
                lon_deg: p.lon_deg,
                h_m: rover_h,
                held_h_m: None,
                source: Source::Gnss,
                sigma_h_m: Some(p.sigma_h_m),
                sigma_v_m: p.sigma_v_m,
                enabled: true,
                role: Role::Fit,
                confidence: None,
            };
            self.commands
                .push(Command::RecordSurveyPoint(Box::new(point)));
            let recorded = format!(
                "{id} recorded from {} fixes (σ {:.3} m, {} rejected){}{}",
                p.fixes,
                p.sigma_h_m,
                p.rejected,
                if from_geoid {
                    "; its height is the receiver's altitude above sea level + EGM96, as it gives no geoid separation"
                } else {
                    ""
                },
                if p.separation_zero {
                    format!(". {}", separation_zero_sentence(p.lat_deg, p.lon_deg))
                } else {
                    String::new()
                }
            );
            // On site the feature is usually picked next (or was just picked): pair it then.
            let had_pick = self.session.pairing.cloud().is_some();
            let said = self.session.await_pick(&id);
            let next = match (had_pick, said.starts_with("Paired")) {
                (true, true) => "and paired with the point picked in the 3-D view".to_string(),
                (true, false) => format!("but not paired: {said}"),
                _ => format!(
                    "now click its feature in the 3-D view to pair it (Esc: keep {id} for later)"
                ),
            };
            self.live.rover_status = Some(Ok(format!("{recorded}, {next}.")));
        }
    }
}

/// A sensor's newest frame and, for a sensor other than the shown one, what places it in the
/// shown one's frame.
type LiveFrame = (usize, Arc<PointCloud>, Option<Matrix4<f64>>);

/// The 3-D view's points from the latest frames of each sensor, the other sensors' moved into
/// the shown one's frame by `t`; with the picking grid and the ground height.
fn build_points(frames: &[LiveFrame]) -> (Arc<PackedPoints>, f32) {
    // Moving points per sensor, from its own accumulated frames (as for a capture), so that
    // "hide moving" and the colours work live too.
    let mut moving: Vec<Vec<bool>> = vec![Vec::new(); frames.len()];
    let mut sensors: Vec<usize> = frames.iter().map(|(k, _, _)| *k).collect();
    sensors.dedup();
    for k in sensors {
        let mine: Vec<usize> = (0..frames.len()).filter(|&i| frames[i].0 == k).collect();
        let clouds: Vec<&PointCloud> = mine.iter().map(|&i| &*frames[i].1).collect();
        for (i, mask) in mine
            .into_iter()
            .zip(moving_mask(&clouds, VOXEL_M, STATIC_SHARE))
        {
            moving[i] = mask;
        }
    }
    let placed: Vec<Option<PointCloud>> = frames
        .iter()
        .map(|(_, cloud, t)| t.as_ref().map(|t| transformed(cloud, t)))
        .collect();
    let layers: Vec<Layer<'_>> = frames
        .iter()
        .zip(&placed)
        .zip(&moving)
        .map(|(((k, cloud, t), moved), m)| Layer {
            cloud: moved.as_ref().unwrap_or(cloud),
            sensor_position: t.map_or([0.0; 3], |t| [t[(0, 3)], t[(1, 3)], t[(2, 3)]]),
            sensor: *k,
            moving: Some(m),
        })
        .collect();
    let points = PackedPoints::from_layers(&layers);
    points.grid();
    let ground = super::frames::ground_height(&points);
    (Arc::new(points), ground)
}

/// One sensor's row: its ports, start and stop, recording, and how its stream is doing.
fn stream_ui(ui: &mut egui::Ui, s: &mut LiveStream, name: &str, bind: &str) {
    ui.horizontal(|ui| {
        ui.strong(name);
        ui.label("data port");
        let r = ui.add_enabled(s.listener.is_none(), egui::DragValue::new(&mut s.data_port));
        super::name_widget(&r, egui::Role::SpinButton, &format!("{name} data port"));
        ui.label("position port");
        let r = ui.add_enabled(
            s.listener.is_none(),
            egui::DragValue::new(&mut s.position_port),
        );
        super::name_widget(&r, egui::Role::SpinButton, &format!("{name} position port"));
        if s.listener.is_none() {
            if ui.button("Start listening").clicked() {
                s.message = start_listening(s, bind).err().map(Err);
            }
        } else if ui.button("Stop").clicked() {
            s.listener = None;
            s.recent.clear();
        }
    });
    ui.horizontal(|ui| {
        ui.label("Ouster metadata");
        let r = ui.add_enabled(
            s.listener.is_none(),
            egui::TextEdit::singleline(&mut s.ouster_metadata)
                .hint_text("Ouster only: its metadata .json")
                .desired_width(260.0),
        );
        super::name_widget(
            &r,
            egui::Role::TextInput,
            &format!("{name} Ouster metadata"),
        );
    });
    ui.horizontal(|ui| {
        ui.label("record to");
        let r = ui.add(egui::TextEdit::singleline(&mut s.record_path).desired_width(220.0));
        super::name_widget(&r, egui::Role::TextInput, &format!("{name} recording file"));
        if let Some(l) = &s.listener {
            if l.is_recording() {
                if ui.button("Stop recording").clicked()
                    && let Some(p) = l.finish_recording()
                {
                    s.message = Some(Ok(format!(
                        "Recorded {} (opens like any capture).",
                        p.display()
                    )));
                }
            } else if ui.button("Record").clicked() {
                let path = PathBuf::from(s.record_path.trim());
                s.message = l
                    .start_recording(&path, 1 << 30)
                    .err()
                    .map(|e| Err(format!("{e}.")));
            }
        }
    });
    super::status_ui(ui, &s.message);
    if let Some(l) = &s.listener {
        let h = l.health();
        ui.label(format!(
            "port {}: {}",
            l.data_addr.port(),
            h.summary(SILENT_AFTER)
        ));
        if l.is_recording() {
            ui.label(format!(
                "recording {} · {:.1} MB",
                h.recording
                    .as_ref()
                    .map_or(String::new(), |p| p.display().to_string()),
                h.recorded_bytes as f64 / 1e6
            ));
        }
        if let Some(n) = &h.last_nmea {
            ui.label(format!("GPS in position packets: {n}"));
        }
    }
}

fn start_listening(s: &mut LiveStream, bind: &str) -> Result<(), String> {
    let parse = |port: u16| {
        format!("{}:{port}", bind.trim())
            .parse::<SocketAddr>()
            .map_err(|_| {
                format!(
                    "\u{201c}{bind}\u{201d} is not an IP address (0.0.0.0 listens on every network)."
                )
            })
    };
    let ouster_metadata = match s.ouster_metadata.trim() {
        "" => None,
        path => Some(
            tiepoint_cloud::ouster::OusterMetadata::load(std::path::Path::new(path))
                .map_err(|e| format!("{e}."))?,
        ),
    };
    let options = ListenOptions {
        data: parse(s.data_port)?,
        position: (s.position_port != 0)
            .then(|| parse(s.position_port))
            .transpose()?,
        ouster_metadata,
        ..ListenOptions::on_port(s.data_port)
    };
    s.listener = Some(Listener::start(options).map_err(|e| format!("{e}."))?);
    Ok(())
}

/// A rover's ellipsoidal height: the receiver's own (altitude + its geoid separation) first;
/// from its altitude above sea level and EGM96 when it sends no separation (true then).
fn rover_height(
    h_m: Option<f64>,
    altitude_msl_m: Option<f64>,
    lat: f64,
    lon: f64,
) -> (Option<f64>, bool) {
    match (h_m, altitude_msl_m) {
        (Some(h), _) => (Some(h), false),
        (None, Some(a)) => {
            let h = tiepoint_core::geodesy::GeoidModel::Egm96.ellipsoidal_m(lat, lon, a);
            (h, h.is_some())
        }
        (None, None) => (None, false),
    }
}

/// What a geoid separation of exactly 0 m means, with EGM96's at the place.
fn separation_zero_sentence(lat: f64, lon: f64) -> String {
    let n = tiepoint_core::geodesy::GeoidModel::Egm96
        .undulation_m(lat, lon)
        .map_or(String::new(), |n| {
            format!(" (EGM96 puts it {n:+.1} m here)")
        });
    format!(
        "The receiver reports a geoid separation of 0 m: its height is either ellipsoidal already or above sea level with the geoid left out{n}; check the receiver's height setting before trusting the heights"
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rover_without_a_geoid_separation_gets_egm96s_and_a_zero_one_is_questioned() {
        let (lat, lon) = (39.5446, -119.8088);
        let n = tiepoint_core::geodesy::GeoidModel::Egm96
            .undulation_m(lat, lon)
            .unwrap();
        // The receiver's own ellipsoidal height first.
        assert_eq!(
            rover_height(Some(1370.0), Some(1392.0), lat, lon),
            (Some(1370.0), false)
        );
        // No separation: its altitude above sea level plus EGM96's.
        let (h, from_geoid) = rover_height(None, Some(1392.0), lat, lon);
        assert!(from_geoid && (h.unwrap() - (1392.0 + n)).abs() < 1e-9);
        assert_eq!(rover_height(None, None, lat, lon), (None, false));
        let said = separation_zero_sentence(lat, lon);
        assert!(
            said.contains("0 m") && said.contains("EGM96") && said.contains("-23."),
            "{said}"
        );
    }
}
