//! The 3-D point view in the window: tiepoint-render's renderer behind one egui_wgpu paint
//! callback, the camera driven by mouse and keys, picking and snapping on click, and the
//! overlays (grid, axes, zone rings, pair markers, residual vectors) with their labels.
//!
//! Points go to the GPU once per loaded frame set (a generation number tells the callback);
//! the overlay's few thousand line vertices only when they change.

use std::collections::HashMap;
use std::sync::Arc;

use eframe::egui::{self, Color32, Pos2, Rect, Sense, Stroke, Vec2};
use eframe::egui_wgpu::{self, wgpu};
use nalgebra::Vector3;
use tiepoint_pick::{PackedPoints, SnapMode, Snapped, snap};
use tiepoint_render::colour::{self, ColourMode};
use tiepoint_render::overlay::{self, Overlay};
use tiepoint_render::{
    Camera, GpuLines, GpuPoints, LineVertex, Pick, PointStyle, Projection, Renderer, Targets,
    Viewport, pick,
};

/// A reference pair drawn in the view, in the LiDAR frame.
pub struct Marker {
    pub at: [f64; 3],
    pub label: String,
    pub colour: Color32,
    /// Where the pair's reference lands in the LiDAR frame under the current fit.
    pub reference: Option<[f64; 3]>,
    pub selected: bool,
}

/// What a click in the view produced.
pub enum Picked {
    Snapped(Snapped),
    /// The click found a point but the snap mode could not use it (the sentence says why).
    Refused(String),
}

/// How far from the cursor a point may be to be picked, logical pixels.
const PICK_RADIUS_PX: f64 = 6.0;
/// Zone ring radii of the dissertation's sensitivity study, metres.
const ZONE_RADII: [f32; 2] = [
    tiepoint_core::quality::NEAR_ZONE_M as f32,
    tiepoint_core::quality::FAR_ZONE_M as f32,
];
pub(super) const SNAP_MODES: [SnapMode; 7] = [
    SnapMode::Pole { at_ground: true },
    SnapMode::Pole { at_ground: false },
    SnapMode::Corner {
        height: tiepoint_pick::CornerHeight::Ground,
    },
    SnapMode::Corner {
        height: tiepoint_pick::CornerHeight::Top,
    },
    SnapMode::Corner {
        height: tiepoint_pick::CornerHeight::Clicked,
    },
    SnapMode::Highest,
    SnapMode::Nearest,
];

pub struct PointView {
    pub camera: Camera,
    pub style: PointStyle,
    pub snap_mode: SnapMode,
    pub show_grid: bool,
    pub show_axes: bool,
    pub show_rings: bool,
    pub edl: bool,
    /// Residual vectors are drawn this many times their length.
    pub residual_scale: f32,
    /// Direction of north in the LiDAR frame, degrees counter-clockwise from +x (from the fit).
    pub north_deg: Option<f32>,
    /// The pending LiDAR half of a pair, drawn as a white marker (set from the session's
    /// pairing before each frame; the view only reports picks).
    pub pending: Option<[f64; 3]>,
    points: Option<Arc<PackedPoints>>,
    points_generation: u64,
    ground_z: f32,
    hover: Option<Pick>,
    lines: Arc<Vec<LineVertex>>,
    lines_generation: u64,
    framed: bool,
    id: u64,
    /// Where the view was drawn last (for tests and tools that click into it).
    last_rect: Option<Rect>,
}

impl PointView {
    pub fn new(id: u64) -> Self {
        Self {
            camera: Camera::default(),
            style: PointStyle {
                edl_strength: 0.6,
                ..PointStyle::default()
            },
            snap_mode: SnapMode::Pole { at_ground: true },
            show_grid: true,
            show_axes: true,
            show_rings: true,
            edl: true,
            residual_scale: 10.0,
            north_deg: None,
            pending: None,
            points: None,
            points_generation: generation_base(),
            ground_z: 0.0,
            hover: None,
            lines: Arc::new(Vec::new()),
            lines_generation: generation_base(),
            framed: false,
            id,
            last_rect: None,
        }
    }

    /// Shows new points; the first set frames the camera on the sensor's surroundings.
    pub fn set_points(&mut self, points: Arc<PackedPoints>, ground_z: f32) {
        self.points = Some(points);
        self.points_generation += 1;
        self.ground_z = ground_z;
        self.hover = None;
        if !self.framed {
            self.framed = true;
            self.reset_camera();
            // A sparse cloud (an aerial survey, a few thousand points) in 2 px specks looks
            // empty: its points are drawn larger.
            if let Some(p) = &self.points
                && p.len() < 30_000
                && !self.style.size_in_metres
            {
                self.style.size = self.style.size.max(4.0);
            }
            // Open with what the cloud has: its own colours when its intensity says nothing
            // (an aerial cloud with RGB and no intensity would be one colour).
            if let Some(p) = &self.points
                && p.intensity.max <= p.intensity.min
            {
                self.style.mode = if p.rgb.is_some() {
                    ColourMode::Rgb
                } else {
                    ColourMode::Height
                };
            }
            self.style.range = self.default_range(self.style.mode);
        }
    }

    /// The points shown, with the generation that changes whenever they do.
    pub fn shown_points(&self) -> Option<(u64, &Arc<PackedPoints>)> {
        self.points.as_ref().map(|p| (self.points_generation, p))
    }

    /// Height of the ground under the sensor in the view's points, LiDAR frame.
    pub fn ground_z(&self) -> f64 {
        f64::from(self.ground_z) + self.origin()[2]
    }

    /// The point under the cursor, LiDAR frame.
    pub fn hover_lidar(&self) -> Option<[f64; 3]> {
        let (h, p) = (self.hover?, self.points.as_ref()?);
        let q = p.position(h.index);
        Some(std::array::from_fn(|k| f64::from(q[k]) + p.origin[k]))
    }

    #[cfg(test)]
    pub fn packed(&self) -> Option<&PackedPoints> {
        self.points.as_deref()
    }

    #[cfg(test)]
    pub fn point_count(&self) -> usize {
        self.points.as_ref().map_or(0, |p| p.len())
    }

    #[cfg(test)]
    pub fn has_sensor(&self, k: usize) -> bool {
        self.points.as_ref().is_some_and(|p| {
            (0..p.len()).any(|i| tiepoint_pick::points::sensor_of(p.attributes(i)) == k)
        })
    }

    /// The render origin: the view's coordinates are LiDAR metres minus this.
    #[cfg(test)]
    pub fn lidar_origin(&self) -> [f64; 3] {
        self.origin()
    }

    /// Where the view was last drawn in the window.
    #[cfg(test)]
    pub fn last_rect(&self) -> Option<Rect> {
        self.last_rect
    }

    /// Points set on this view so far.
    #[cfg(test)]
    pub fn points_generation(&self) -> u64 {
        self.points_generation & 0xffff_ffff
    }

    #[cfg(test)]
    pub fn has_points(&self) -> bool {
        self.points.is_some()
    }

    /// Where a LiDAR-frame point appears in the window (as last drawn).
    #[cfg(test)]
    pub fn screen_of_lidar(&self, at: [f64; 3]) -> Option<Pos2> {
        let rect = self.last_rect?;
        let o = self.origin();
        let v = Viewport::new(f64::from(rect.width()), f64::from(rect.height()));
        let s = self
            .camera
            .project(&Vector3::new(at[0] - o[0], at[1] - o[1], at[2] - o[2]), &v)?;
        Some(rect.min + Vec2::new(s.x as f32, s.y as f32))
    }

    /// Centres the camera on a point given in the LiDAR frame.
    pub fn focus_lidar(&mut self, at: [f64; 3]) {
        let o = self.origin();
        self.camera
            .focus(Vector3::new(at[0] - o[0], at[1] - o[1], at[2] - o[2]));
    }

    fn reset_camera(&mut self) {
        // An empty frame (a live sensor between frames, an empty file) has nothing to frame.
        let Some(p) = self.points.as_ref().filter(|p| !p.is_empty()) else {
            return;
        };
        let (lo, hi) = p.bounds();
        let s = p.sensors.first().copied().unwrap_or([0.0; 3]);
        // Roadside captures reach 100 m+ but most returns are near: frame the 40 m around the
        // sensor, where pairs are. A cloud whose points mostly lie farther (an aerial survey
        // moved into a sensor frame) is framed whole instead, its outer 2 % left out.
        const NEAR_M: f32 = 40.0;
        let n = p.len().max(1);
        let step = n.div_ceil(20_000).max(1);
        let sample: Vec<[f32; 3]> = (0..n).step_by(step).map(|i| p.position(i)).collect();
        let near = sample
            .iter()
            .filter(|q| (q[0] - s[0]).abs() < NEAR_M && (q[1] - s[1]).abs() < NEAR_M)
            .count();
        let (x, y) = if near * 10 >= sample.len() {
            let clamp = |k: usize| {
                (
                    f64::from(lo[k].max(s[k] - NEAR_M)),
                    f64::from(hi[k].min(s[k] + NEAR_M)),
                )
            };
            (clamp(0), clamp(1))
        } else {
            let range = |k: usize| {
                let mut v: Vec<f32> = sample.iter().map(|q| q[k]).collect();
                v.sort_unstable_by(f32::total_cmp);
                let at = |f: f64| f64::from(v[((v.len() - 1) as f64 * f) as usize]);
                (at(0.01), at(0.99))
            };
            (range(0), range(1))
        };
        let z = (
            f64::from(self.ground_z),
            f64::from(hi[2].min(self.ground_z + 8.0)),
        );
        self.camera
            .reset(Vector3::new(x.0, y.0, z.0), Vector3::new(x.1, y.1, z.1));
        self.camera.distance_m *= 0.8;
    }

    fn default_range(&self, mode: ColourMode) -> (f32, f32) {
        let Some(p) = &self.points else {
            return (0.0, 1.0);
        };
        match mode {
            ColourMode::Intensity => (p.intensity.min, intensity_top(p)),
            ColourMode::Height => (self.ground_z - 0.5, self.ground_z + 8.0),
            ColourMode::Distance => (0.0, 60.0),
            ColourMode::Ring => (0.0, p.rings.saturating_sub(1).max(1) as f32),
            _ => self.style.range,
        }
    }

    /// The toolbar: colour, size, overlays, snapping, camera.
    pub fn toolbar_ui(&mut self, ui: &mut egui::Ui) {
        ui.horizontal_wrapped(|ui| {
            let before = self.style.mode;
            let has_rgb = self.points.as_ref().is_some_and(|p| p.rgb.is_some());
            // Fixed widths: another choice must not reflow the toolbar and move the view.
            let mut mode = self.style.mode;
            let combo = super::fixed_combo(
                ui,
                "colour by",
                format!("Colour: {}", mode.name()),
                ColourMode::ALL.map(|m| format!("Colour: {}", m.name())),
                |ui| {
                    for m in ColourMode::ALL {
                        let enabled = m != ColourMode::Rgb || has_rgb;
                        ui.add_enabled_ui(enabled, |ui| ui.selectable_value(&mut mode, m, m.name()));
                    }
                },
            );
            self.style.mode = mode;
            super::name_widget(&combo, egui::Role::ComboBox, "colour by");
            if self.style.mode != before {
                self.style.range = self.default_range(self.style.mode);
            }
            ui.label("Size");
            let unit = if self.style.size_in_metres { " m" } else { " px" };
            let (speed, lo, hi) = if self.style.size_in_metres {
                (0.005, 0.005, 5.0)
            } else {
                (0.1, 1.0, 16.0)
            };
            let size = ui.add(
                egui::DragValue::new(&mut self.style.size)
                    .speed(speed)
                    .range(lo..=hi)
                    .suffix(unit)
                    // Typing "0.05" must not be clamped at its first "0".
                    .update_while_editing(false),
            );
            super::name_widget(&size, egui::Role::SpinButton, "point size");
            if ui
                .checkbox(&mut self.style.size_in_metres, "in metres")
                .on_hover_text("Points keep their size on the ground and shrink with distance")
                .changed()
            {
                // The same size on screen at the camera's target, in the new unit: 4 px
                // became 0.05 m, and a sparse cloud seen from a kilometre vanished.
                let per_px = self.last_rect.map_or(0.0, |r| {
                    let v = Viewport::new(f64::from(r.width()), f64::from(r.height()));
                    self.camera.metres_per_pixel(&v)
                });
                let size = f64::from(self.style.size);
                let converted = if per_px > 0.0 {
                    if self.style.size_in_metres {
                        (size * per_px).clamp(0.005, 5.0)
                    } else {
                        (size / per_px).clamp(1.0, 16.0)
                    }
                } else if self.style.size_in_metres {
                    0.05
                } else {
                    2.0
                };
                self.style.size = converted as f32;
            }
            ui.checkbox(&mut self.edl, "EDL")
                .on_hover_text("Eye-dome lighting: shades depth edges so shapes stand out");
            ui.checkbox(&mut self.show_grid, "grid");
            ui.checkbox(&mut self.show_axes, "axes");
            ui.checkbox(&mut self.show_rings, "zones")
                .on_hover_text("Rings at 12.5 m and 25 m and the quadrant lines: the 12 zones of the sensitivity study");
            ui.checkbox(&mut self.style.hide_moving, "hide moving")
                .on_hover_text("Hides points in voxels few of the accumulated frames hit (needs 3 frames or more)");
            ui.separator();
            let mut snap_mode = self.snap_mode;
            let combo = super::fixed_combo(
                ui,
                "snap",
                format!("Snap: {}", snap_mode.name()),
                SNAP_MODES.map(|m| format!("Snap: {}", m.name())),
                |ui| {
                    for m in SNAP_MODES {
                        ui.selectable_value(&mut snap_mode, m, m.name());
                    }
                },
            );
            self.snap_mode = snap_mode;
            super::name_widget(&combo, egui::Role::ComboBox, "snap mode");
            ui.separator();
            let mut top = self.camera.projection == Projection::Orthographic;
            if ui
                .toggle_value(&mut top, "Top-down")
                .on_hover_text("T: straight down, parallel projection")
                .changed()
            {
                self.toggle_top_down();
            }
            if ui
                .add_enabled(self.north_deg.is_some(), egui::Button::new("North up"))
                .on_hover_text("N: turn the view so north is up, as on the map")
                .on_disabled_hover_text("Once a fit knows where north is")
                .clicked()
            {
                self.north_up();
            }
            if ui.button("Reset").on_hover_text("R or Home").clicked() {
                self.reset_camera();
            }
        });
    }

    fn toggle_top_down(&mut self) {
        if self.camera.projection == Projection::Orthographic {
            self.camera.projection = Projection::Perspective;
            self.camera.pitch_deg = 35.0;
        } else {
            self.camera.top_down();
            // Once a fit knows where north is, top-down looks like the map beside it.
            self.north_up();
        }
    }

    /// Turns the view so north (under the fit) is up on the screen; nothing without a fit.
    pub fn north_up(&mut self) {
        if let Some(north) = self.north_deg {
            // Yaw −90° puts the LiDAR's +y up; a direction at angle a is up at yaw a − 180°.
            self.camera.yaw_deg = (f64::from(north) - 180.0).rem_euclid(360.0);
        }
    }

    /// The view itself. Returns what a click picked.
    pub fn view_ui(
        &mut self,
        ui: &mut egui::Ui,
        render_state: Option<&egui_wgpu::RenderState>,
        markers: &[Marker],
    ) -> Option<Picked> {
        let size = ui.available_size().max(Vec2::new(64.0, 64.0));
        let (rect, response) = ui.allocate_exact_size(size, Sense::click_and_drag());
        let painter = ui.painter_at(rect);
        let Some(render_state) = render_state else {
            painter.rect_filled(rect, 0.0, Color32::from_gray(20));
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "No GPU adapter: the 3-D view needs wgpu. Without a graphics card install Mesa's \
                 software Vulkan (Debian: mesa-vulkan-drivers) and start tiepoint again.",
                egui::FontId::proportional(14.0),
                Color32::LIGHT_RED,
            );
            return None;
        };
        let viewport = Viewport::new(f64::from(rect.width()), f64::from(rect.height()));
        self.last_rect = Some(rect);
        self.handle_input(ui, &response, rect, &viewport);
        let mut picked = if response.clicked() && self.points.is_some() {
            Some(
                match response
                    .interact_pointer_pos()
                    .and_then(|p| self.pick_at(p - rect.min, &viewport))
                {
                    Some(hit) => self.snap(hit),
                    None => Picked::Refused(format!(
                        "no point within {PICK_RADIUS_PX} px of the click; click on the points or zoom in"
                    )),
                },
            )
        } else {
            None
        };
        // The pick in the LiDAR frame (the points are kept about a local origin).
        if let Some(Picked::Snapped(s)) = &mut picked {
            let o = self.origin();
            s.position = std::array::from_fn(|k| s.position[k] + o[k]);
        }
        self.hover = response
            .hover_pos()
            .filter(|_| !response.dragged())
            .and_then(|p| self.pick_at(p - rect.min, &viewport));

        let ov = self.overlay(markers);
        if *self.lines != ov.lines {
            self.lines = Arc::new(ov.lines.clone());
            self.lines_generation += 1;
        }
        let ppp = ui.ctx().pixels_per_point();
        let missing = ensure_resources(render_state);
        let size_px = [
            ((rect.width() * ppp).round() as u32).max(1),
            ((rect.height() * ppp).round() as u32).max(1),
        ];
        let mut style = self.style.clone();
        style.edl_strength = if self.edl { 0.6 } else { 0.0 };
        style.sensor_position = self
            .points
            .as_ref()
            .and_then(|p| p.sensors.first().copied())
            .unwrap_or([0.0; 3]);
        if missing.is_some() {
            // No cloud drawn (the reason is shown on top, below); picking, snapping and the
            // markers work as before.
            painter.rect_filled(rect, 0.0, ui.visuals().extreme_bg_color);
        } else {
            painter.add(egui_wgpu::Callback::new_paint_callback(
                rect,
                ViewCallback {
                    id: self.id,
                    points: self.points.clone().map(|p| (self.points_generation, p)),
                    lines: (self.lines_generation, self.lines.clone()),
                    camera: self.camera.clone(),
                    style,
                    pixels_per_point: ppp,
                    size_px,
                    origin_px: [(rect.min.x * ppp).round(), (rect.min.y * ppp).round()],
                },
            ));
        }
        self.labels_ui(&painter, rect, &viewport, &ov);
        self.hover_ui(&painter, rect, &viewport);
        self.pending_ui(&painter, rect, &viewport);
        self.legend_ui(&painter, rect);
        if let Some(why) = &missing {
            let colour = ui.visuals().warn_fg_color;
            let galley = painter.layout(
                super::map_view::wrap(why, 60),
                egui::FontId::proportional(14.0),
                colour,
                f32::INFINITY,
            );
            let pad = egui::vec2(12.0, 8.0);
            let boxed = Rect::from_center_size(rect.center(), galley.size() + 2.0 * pad);
            painter.rect_filled(boxed, 6.0, ui.visuals().window_fill);
            painter.galley(boxed.min + pad, galley, colour);
        } else if self.points.is_none() {
            painter.text(
                rect.center(),
                egui::Align2::CENTER_CENTER,
                "Loading frames…",
                egui::FontId::proportional(16.0),
                Color32::GRAY,
            );
        }
        picked
    }

    fn origin(&self) -> [f64; 3] {
        self.points.as_ref().map_or([0.0; 3], |p| p.origin)
    }

    fn handle_input(
        &mut self,
        ui: &egui::Ui,
        response: &egui::Response,
        rect: Rect,
        viewport: &Viewport,
    ) {
        let shift = ui.input(|i| i.modifiers.shift);
        let delta = response.drag_delta();
        if response.dragged_by(egui::PointerButton::Secondary)
            || response.dragged_by(egui::PointerButton::Middle)
            || (shift && response.dragged_by(egui::PointerButton::Primary))
        {
            self.camera
                .pan(f64::from(delta.x), f64::from(delta.y), viewport);
        } else if response.dragged_by(egui::PointerButton::Primary) {
            if self.camera.projection == Projection::Orthographic {
                // Top-down: dragging moves the map, as on the basemap.
                self.camera
                    .pan(f64::from(delta.x), f64::from(delta.y), viewport);
            } else {
                self.camera.orbit(f64::from(delta.x), f64::from(delta.y));
            }
        }
        if response.hovered() {
            let scroll = ui.input(|i| i.smooth_scroll_delta.y + i.zoom_delta().ln() * 200.0);
            if scroll.abs() > 0.0 {
                let anchor = response
                    .hover_pos()
                    .and_then(|p| self.anchor_at(p - rect.min, viewport));
                // One wheel notch (50 points) zooms as far as + or − does (×0.8).
                self.camera
                    .zoom((-f64::from(scroll) * 0.0045).exp(), anchor);
            }
            if response.double_clicked()
                && let Some(p) = response
                    .interact_pointer_pos()
                    .and_then(|p| self.anchor_at(p - rect.min, viewport))
            {
                self.camera.focus(p);
            }
            self.keys(ui, viewport);
        }
    }

    fn keys(&mut self, ui: &egui::Ui, viewport: &Viewport) {
        use egui::Key;
        let (step, ctrl) = ui.input(|i| {
            (
                if i.modifiers.shift { 40.0 } else { 12.0 },
                i.modifiers.command,
            )
        });
        // Typing in a field (the survey filter, a label) is not driving the camera.
        if ctrl || super::keys_taken(ui.ctx()) {
            return;
        }
        ui.input(|i| {
            for (key, dx, dy) in [
                (Key::ArrowLeft, -step, 0.0),
                (Key::ArrowRight, step, 0.0),
                (Key::ArrowUp, 0.0, -step),
                (Key::ArrowDown, 0.0, step),
            ] {
                if i.key_down(key) {
                    self.camera.orbit(dx * 0.5, dy * 0.5);
                }
            }
            for (key, dx, dy) in [
                (Key::A, step, 0.0),
                (Key::D, -step, 0.0),
                (Key::W, 0.0, step),
                (Key::S, 0.0, -step),
            ] {
                if i.key_down(key) {
                    self.camera.pan(dx, dy, viewport);
                }
            }
            if i.key_pressed(Key::Plus) || i.key_pressed(Key::Equals) {
                self.camera.zoom(0.8, None);
            }
            if i.key_pressed(Key::Minus) {
                self.camera.zoom(1.25, None);
            }
        });
        if ui.input(|i| i.key_pressed(Key::T)) {
            self.toggle_top_down();
        }
        if ui.input(|i| i.key_pressed(Key::N)) {
            self.north_up();
        }
        if ui.input(|i| i.key_pressed(Key::R) || i.key_pressed(Key::Home)) {
            self.reset_camera();
        }
        if ui.input(|i| i.key_pressed(Key::F))
            && let Some(h) = self.hover
            && let Some(p) = &self.points
        {
            self.camera
                .focus(Vector3::from(p.position(h.index)).map(f64::from));
        }
    }

    fn visible(&self) -> impl Fn(u32) -> bool + Sync + '_ {
        let hidden = self.style.hidden_sensors;
        let hide_moving = self.style.hide_moving;
        move |a: u32| {
            let sensor = tiepoint_pick::points::sensor_of(a);
            let moving = tiepoint_pick::points::is_moving(a);
            hidden & (1 << sensor) == 0 && !(hide_moving && moving)
        }
    }

    fn pick_at(&self, at: Vec2, viewport: &Viewport) -> Option<Pick> {
        let points = self.points.as_ref()?;
        let visible = self.visible();
        pick(
            points,
            &self.camera,
            viewport,
            f64::from(at.x),
            f64::from(at.y),
            PICK_RADIUS_PX,
            &visible,
        )
    }

    /// What zooming and focusing aim at: the point under the cursor, else where the
    /// cursor's ray meets the ground.
    fn anchor_at(&self, at: Vec2, viewport: &Viewport) -> Option<Vector3<f64>> {
        if let (Some(h), Some(p)) = (self.pick_at(at, viewport), &self.points) {
            return Some(Vector3::from(p.position(h.index)).map(f64::from));
        }
        let (o, d) = self.camera.ray(f64::from(at.x), f64::from(at.y), viewport);
        tiepoint_render::camera::ray_plane_z(&o, &d, f64::from(self.ground_z))
            .map(|p| p.coords)
            .filter(|p| (p - o).norm() < self.camera.scene_radius_m * 4.0)
    }

    fn snap(&self, hit: Pick) -> Picked {
        let Some(points) = &self.points else {
            return Picked::Refused("no points loaded".into());
        };
        let visible = self.visible();
        match snap(points, hit.index, self.snap_mode, &visible) {
            Ok(s) => Picked::Snapped(s),
            Err(e) => Picked::Refused(format!("{e}.")),
        }
    }

    fn overlay(&self, markers: &[Marker]) -> Overlay {
        let mut ov = Overlay::default();
        let Some(p) = &self.points else { return ov };
        let s = p.sensors.first().copied().unwrap_or([0.0; 3]);
        let g = self.ground_z;
        if self.show_grid {
            ov.grid([s[0], s[1], g], 50.0, 5.0, g);
        }
        if self.show_axes {
            ov.axes(s, 2.0);
        }
        if self.show_rings {
            match self.north_deg {
                Some(north) => ov.zone_rings(s, g + 0.05, &ZONE_RADII, north),
                // Without a fit nobody knows where north is: rings, no quadrants.
                None => {
                    for r in ZONE_RADII {
                        ov.circle([s[0], s[1], g + 0.05], r, overlay::RINGS, 96);
                    }
                }
            }
        }
        let o = p.origin;
        let local = |q: &[f64; 3]| -> [f32; 3] { std::array::from_fn(|k| (q[k] - o[k]) as f32) };
        for m in markers {
            let c = m.colour.to_array();
            let size = if m.selected { 0.6 } else { 0.35 };
            ov.marker(local(&m.at), size, c, &m.label);
            if let Some(r) = &m.reference {
                ov.residual(
                    local(&m.at),
                    local(r),
                    self.residual_scale,
                    [255, 90, 200, 255],
                );
            }
        }
        if let Some(q) = &self.pending {
            ov.marker(local(q), 0.5, [255, 255, 255, 255], "");
        }
        ov
    }

    fn labels_ui(&self, painter: &egui::Painter, rect: Rect, viewport: &Viewport, ov: &Overlay) {
        let vp = self.camera.view_projection(viewport);
        for l in &ov.labels {
            let p = Vector3::from(l.position).map(f64::from);
            if let Some(s) = tiepoint_render::camera::project_with(&vp, &p, viewport) {
                let at = rect.min + Vec2::new(s.x as f32, s.y as f32);
                if rect.contains(at) {
                    painter.text(
                        at + Vec2::new(3.0, -3.0),
                        egui::Align2::LEFT_BOTTOM,
                        &l.text,
                        egui::FontId::proportional(12.0),
                        Color32::from_rgb(220, 220, 200),
                    );
                }
            }
        }
    }

    /// The pending pick as a ring of fixed screen size beside its world-size marker, so it
    /// is seen from a kilometre away as from 5 m.
    fn pending_ui(&self, painter: &egui::Painter, rect: Rect, viewport: &Viewport) {
        let Some(q) = &self.pending else { return };
        let o = self.origin();
        let local = Vector3::new(q[0] - o[0], q[1] - o[1], q[2] - o[2]);
        let Some(s) = self.camera.project(&local, viewport) else {
            return;
        };
        let at = rect.min + Vec2::new(s.x as f32, s.y as f32);
        if !rect.contains(at) {
            return;
        }
        let stroke = Stroke::new(2.0, Color32::WHITE);
        painter.circle_stroke(at, 10.0, stroke);
        for d in [Vec2::X, Vec2::Y] {
            painter.line_segment([at - d * 16.0, at - d * 6.0], stroke);
            painter.line_segment([at + d * 6.0, at + d * 16.0], stroke);
        }
        painter.text(
            at + Vec2::new(14.0, -14.0),
            egui::Align2::LEFT_BOTTOM,
            "pick",
            egui::FontId::proportional(12.0),
            Color32::WHITE,
        );
    }

    fn hover_ui(&self, painter: &egui::Painter, rect: Rect, viewport: &Viewport) {
        let (Some(h), Some(p)) = (self.hover, &self.points) else {
            return;
        };
        let q = p.position(h.index);
        let Some(s) = self
            .camera
            .project(&Vector3::from(q).map(f64::from), viewport)
        else {
            return;
        };
        let at = rect.min + Vec2::new(s.x as f32, s.y as f32);
        painter.circle_stroke(at, 6.0, Stroke::new(2.0, Color32::WHITE));
        let o = p.origin;
        let r = (f64::from(q[0]) + o[0]).hypot(f64::from(q[1]) + o[1]);
        // Right of the point in the view's left half, left of it in the right half: the
        // label stays inside the view.
        let (offset, align) = if at.x < rect.center().x {
            (Vec2::new(10.0, 10.0), egui::Align2::LEFT_TOP)
        } else {
            (Vec2::new(-10.0, 10.0), egui::Align2::RIGHT_TOP)
        };
        let text = format!(
            "x {:.2}  y {:.2}  z {:.2} m · range {r:.1} m · intensity {:.0}",
            f64::from(q[0]) + o[0],
            f64::from(q[1]) + o[1],
            f64::from(q[2]) + o[2],
            tiepoint_pick::points::intensity_of(p.attributes(h.index)),
        );
        let galley = painter.layout_no_wrap(text, egui::FontId::proportional(12.0), Color32::WHITE);
        // Beside the point, pushed back inside the view where it would leave it.
        let w = galley.size().x;
        let mut x = match align.x() {
            egui::Align::Max => at.x + offset.x - w,
            _ => at.x + offset.x,
        };
        x = x.min(rect.right() - w - 4.0).max(rect.left() + 4.0);
        painter.galley(egui::pos2(x, at.y + offset.y), galley, Color32::WHITE);
    }

    /// The colour legend in the lower left: a ramp with its range and unit, or categories.
    fn legend_ui(&self, painter: &egui::Painter, rect: Rect) {
        let mode = self.style.mode;
        let base = rect.left_bottom() + Vec2::new(12.0, -16.0);
        let font = egui::FontId::proportional(12.0);
        let text = Color32::from_gray(230);
        if mode.is_ramp() {
            let (lo, hi) = self.style.range;
            let (w, h) = (180.0, 10.0);
            let top_left = base + Vec2::new(0.0, -h);
            let mut mesh = egui::Mesh::default();
            let steps = 32;
            for k in 0..=steps {
                let t = k as f32 / steps as f32;
                let [r, g, b] = colour::to_bytes(colour::ramp(t, 0.0, 1.0));
                let c = Color32::from_rgb(r, g, b);
                let x = top_left.x + t * w;
                mesh.colored_vertex(Pos2::new(x, top_left.y), c);
                mesh.colored_vertex(Pos2::new(x, top_left.y + h), c);
                if k > 0 {
                    let i = 2 * k;
                    mesh.add_triangle(i - 2, i - 1, i);
                    mesh.add_triangle(i - 1, i + 1, i);
                }
            }
            painter.add(egui::Shape::mesh(mesh));
            let unit = mode.unit();
            let fmt = |v: f32| {
                if unit.is_empty() {
                    format!("{v:.0}")
                } else {
                    format!("{v:.1} {unit}")
                }
            };
            painter.text(
                top_left + Vec2::new(0.0, -2.0),
                egui::Align2::LEFT_BOTTOM,
                fmt(lo),
                font.clone(),
                text,
            );
            painter.text(
                top_left + Vec2::new(w, -2.0),
                egui::Align2::RIGHT_BOTTOM,
                fmt(hi),
                font.clone(),
                text,
            );
            painter.text(
                top_left + Vec2::new(w * 0.5, -2.0),
                egui::Align2::CENTER_BOTTOM,
                mode.name(),
                font,
                text,
            );
        } else if matches!(mode, ColourMode::Ring | ColourMode::Return) {
            let names: Vec<String> = if mode == ColourMode::Return {
                vec!["strongest".into(), "last".into(), "both".into()]
            } else {
                (0..self.points.as_ref().map_or(0, |p| p.rings).min(8))
                    .map(|r| format!("ring {r}"))
                    .collect()
            };
            for (k, n) in names.iter().enumerate() {
                let [r, g, b] = colour::to_bytes(colour::category(k as u32));
                let at = base + Vec2::new(k as f32 * 74.0, -10.0);
                painter.rect_filled(
                    Rect::from_min_size(at, Vec2::splat(10.0)),
                    2.0,
                    Color32::from_rgb(r, g, b),
                );
                painter.text(
                    at + Vec2::new(14.0, 5.0),
                    egui::Align2::LEFT_CENTER,
                    n,
                    font.clone(),
                    text,
                );
            }
        }
    }
}

/// Where a new view's generations start, unique in the process: the GPU side keeps a view's
/// buffers by its id across a new `PointView` (a project opened), so counts restarting at 0
/// would leave the last project's points (or lines) on screen.
fn generation_base() -> u64 {
    static VIEWS: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    VIEWS.fetch_add(1, std::sync::atomic::Ordering::Relaxed) << 32
}

/// Everything the paint callback needs, copied out of the UI state for this frame.
struct ViewCallback {
    id: u64,
    points: Option<(u64, Arc<PackedPoints>)>,
    lines: (u64, Arc<Vec<LineVertex>>),
    camera: Camera,
    style: PointStyle,
    pixels_per_point: f32,
    size_px: [u32; 2],
    origin_px: [f32; 2],
}

/// GPU state kept in egui_wgpu's callback resources: one renderer, per view its buffers.
struct ViewResources {
    renderer: Renderer,
    views: HashMap<u64, ViewGpu>,
}

#[derive(Default)]
struct ViewGpu {
    targets: Option<Targets>,
    points: Option<GpuPoints>,
    /// The generation of the points in `points`.
    points_generation: Option<u64>,
    lines: (u64, GpuLines),
    /// What the targets hold: drawn again only when this changes. A repaint for anything
    /// else (hover, a spinner, another panel) only composites, which on a software renderer
    /// is the difference between a few milliseconds and a point pass of some 100 ms.
    drawn: Option<Drawn>,
}

/// The inputs of the last point pass into a view's targets.
#[derive(PartialEq)]
struct Drawn {
    points: Option<u64>,
    lines: u64,
    camera: Camera,
    style: PointStyle,
    pixels_per_point: f32,
    size_px: [u32; 2],
    origin_px: [f32; 2],
}

/// Why the 3-D view cannot draw on this adapter (kept so that it is tried once).
struct RendererMissing(String);

/// Builds the renderer on first use; the sentence saying why it cannot be built, if so.
fn ensure_resources(render_state: &egui_wgpu::RenderState) -> Option<String> {
    let mut renderer = render_state.renderer.write();
    let resources = &mut renderer.callback_resources;
    if let Some(RendererMissing(why)) = resources.get::<RendererMissing>() {
        return Some(why.clone());
    }
    if resources.get::<ViewResources>().is_none() {
        match Renderer::new(
            &render_state.adapter,
            &render_state.device,
            render_state.target_format,
        ) {
            Ok(r) => {
                resources.insert(ViewResources {
                    renderer: r,
                    views: HashMap::new(),
                });
            }
            Err(e) => {
                let why = e.to_string();
                eprintln!("tiepoint: {why}");
                resources.insert(RendererMissing(why.clone()));
                return Some(why);
            }
        }
    }
    None
}

impl egui_wgpu::CallbackTrait for ViewCallback {
    fn prepare(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        _screen: &egui_wgpu::ScreenDescriptor,
        _encoder: &mut wgpu::CommandEncoder,
        resources: &mut egui_wgpu::CallbackResources,
    ) -> Vec<wgpu::CommandBuffer> {
        let Some(res) = resources.get_mut::<ViewResources>() else {
            return Vec::new();
        };
        let view = res.views.entry(self.id).or_default();
        if view.targets.as_ref().map(|t| t.size) != Some(self.size_px) {
            view.targets = Some(res.renderer.targets(device, self.size_px));
        }
        match &self.points {
            Some((generation, points)) => {
                if view.points_generation != Some(*generation) {
                    // Into the buffers of the last frame where it fits (no buffer per frame).
                    res.renderer
                        .update_points(device, queue, &mut view.points, points);
                    view.points_generation = Some(*generation);
                }
            }
            None => (view.points, view.points_generation) = (None, None),
        }
        if view.lines.0 != self.lines.0 {
            view.lines = (
                self.lines.0,
                res.renderer.upload_lines(device, &self.lines.1),
            );
        }
        let drawn = Drawn {
            points: view.points_generation,
            lines: view.lines.0,
            camera: self.camera.clone(),
            style: self.style.clone(),
            pixels_per_point: self.pixels_per_point,
            size_px: self.size_px,
            origin_px: self.origin_px,
        };
        if view.drawn.as_ref() == Some(&drawn) {
            return Vec::new();
        }
        if let Some(targets) = &view.targets {
            // Submitted here, not with egui's encoder: egui drops a frame whose surface is
            // not ready (a resize, an occluded window) without submitting it, and the
            // targets would then never hold what `drawn` says they hold.
            let mut own = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("tiepoint view"),
            });
            res.renderer.render(
                queue,
                &mut own,
                targets,
                view.points.as_ref(),
                &view.lines.1,
                &self.camera,
                &self.style,
                self.pixels_per_point,
                self.origin_px,
            );
            queue.submit([own.finish()]);
            view.drawn = Some(drawn);
        }
        Vec::new()
    }

    fn paint(
        &self,
        _info: egui::PaintCallbackInfo,
        render_pass: &mut wgpu::RenderPass<'static>,
        resources: &egui_wgpu::CallbackResources,
    ) {
        if let Some(res) = resources.get::<ViewResources>()
            && let Some(targets) = res.views.get(&self.id).and_then(|v| v.targets.as_ref())
        {
            res.renderer.composite(render_pass, targets);
        }
    }
}

/// The top of the intensity ramp: Velodyne's 0–255 returns mostly lie below 100, so 100
/// (or the largest, if lower) shows them; a cloud whose intensities run higher (LAS files
/// store up to 65,535) gets its 98th percentile, from a sample of at most 20,000 points.
fn intensity_top(p: &PackedPoints) -> f32 {
    let n = p.len();
    let step = n.div_ceil(20_000).max(1);
    let mut v: Vec<f32> = (0..n)
        .step_by(step)
        .map(|i| tiepoint_pick::points::intensity_of(p.attributes(i)))
        .filter(|v| v.is_finite())
        .collect();
    if v.is_empty() {
        return p.intensity.max.min(100.0);
    }
    let k = ((v.len() - 1) as f64 * 0.98) as usize;
    let (_, p98, _) = v.select_nth_unstable_by(k, f32::total_cmp);
    if *p98 > 100.0 {
        *p98
    } else {
        p.intensity.max.min(100.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An empty frame (a live sensor between frames, an empty file) opens and resets
    /// without a panic.
    #[test]
    fn empty_and_sparse_clouds_open() {
        let mut view = PointView::new(0);
        view.set_points(Arc::new(PackedPoints::from_points(Vec::new())), 0.0);
        view.reset_camera();
        assert!(view.camera.distance_m.is_finite());
    }

    /// A Velodyne's intensities keep the ramp's top at 100 (or their largest); a LAS
    /// file's, which run into the hundreds, get their 98th percentile.
    #[test]
    fn the_intensity_ramp_fits_the_cloud() {
        let cloud = |top: f32| {
            let points = (0..1000)
                .map(|i| {
                    let v = top * i as f32 / 999.0;
                    let a = tiepoint_pick::points::pack_attributes(v, None, 0, 0, false);
                    [i as f32, 0.0, 0.0, f32::from_bits(a)]
                })
                .collect();
            PackedPoints::from_points(points)
        };
        assert_eq!(intensity_top(&cloud(80.0)), 80.0);
        let top = intensity_top(&cloud(250.0));
        assert!((240.0..=250.0).contains(&top), "{top}");
        let top = intensity_top(&cloud(1000.0));
        assert!((970.0..=990.0).contains(&top), "{top}");
    }
}
