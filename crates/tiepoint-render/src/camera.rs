//! The orbit camera: a target point, a direction and a distance, in f64 metres about the
//! render origin. Matrices use wgpu's clip space (depth 0..1) with **reverse Z** (near → 1,
//! far → 0), which keeps Depth32Float precise from centimetres to kilometres.

use nalgebra::{Matrix4, Point3, Vector3, Vector4};

/// How the camera projects.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Projection {
    /// Perspective with the vertical field of view `fov_y_deg`.
    Perspective,
    /// Parallel projection; the visible height is the perspective one at `distance_m`.
    Orthographic,
}

/// Screen coordinates are logical pixels from the top-left corner of the view, y down.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Viewport {
    /// Width, logical pixels (at least 1).
    pub width: f64,
    /// Height, logical pixels (at least 1).
    pub height: f64,
}

impl Viewport {
    /// A viewport of at least 1 × 1 pixels.
    pub fn new(width: f64, height: f64) -> Self {
        Self {
            width: width.max(1.0),
            height: height.max(1.0),
        }
    }

    /// Width over height.
    pub fn aspect(&self) -> f64 {
        self.width / self.height
    }
}

/// The orbit camera (see the module docs), in f64 metres about the render origin, z up.
#[derive(Clone, Debug, PartialEq)]
pub struct Camera {
    /// The point orbited about.
    pub target: Vector3<f64>,
    /// Azimuth of the eye seen from the target, degrees counter-clockwise from +X.
    pub yaw_deg: f64,
    /// Elevation of the eye above the target's horizon, degrees; 90 looks straight down.
    pub pitch_deg: f64,
    /// Distance of the eye from the target, m ([`MIN_DISTANCE_M`]..[`MAX_DISTANCE_M`]).
    pub distance_m: f64,
    /// Vertical field of view, degrees (perspective).
    pub fov_y_deg: f64,
    /// Perspective or orthographic.
    pub projection: Projection,
    /// Radius of what is shown (sets the far plane).
    pub scene_radius_m: f64,
}

impl Default for Camera {
    fn default() -> Self {
        Self {
            target: Vector3::zeros(),
            yaw_deg: -120.0,
            pitch_deg: 35.0,
            distance_m: 60.0,
            fov_y_deg: 50.0,
            projection: Projection::Perspective,
            scene_radius_m: 150.0,
        }
    }
}

/// The closest the eye may come to the target, m.
pub const MIN_DISTANCE_M: f64 = 0.2;
/// The farthest the eye may go from the target, m.
pub const MAX_DISTANCE_M: f64 = 100_000.0;

/// A point projected onto the screen.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScreenPoint {
    /// Logical pixels from the view's left edge.
    pub x: f64,
    /// Logical pixels from the view's top edge, down.
    pub y: f64,
    /// Reverse-Z depth, 1 at the near plane, 0 at the far plane.
    pub depth: f64,
}

impl Camera {
    /// Unit vector from the target towards the eye.
    pub fn back(&self) -> Vector3<f64> {
        let (sy, cy) = self.yaw_deg.to_radians().sin_cos();
        let (sp, cp) = self.pitch_deg.to_radians().sin_cos();
        Vector3::new(cp * cy, cp * sy, sp)
    }

    /// Screen right; defined from the yaw alone so looking straight down is not degenerate.
    pub fn right(&self) -> Vector3<f64> {
        let (sy, cy) = self.yaw_deg.to_radians().sin_cos();
        Vector3::new(-sy, cy, 0.0)
    }

    /// Screen up, perpendicular to `right` and the view direction.
    pub fn up(&self) -> Vector3<f64> {
        self.right().cross(&-self.back())
    }

    /// The eye's position, m about the render origin.
    pub fn eye(&self) -> Vector3<f64> {
        self.target + self.back() * self.distance_m
    }

    /// World (render-origin metres) → view space: right, up, back.
    pub fn view(&self) -> Matrix4<f64> {
        let (r, u, b) = (self.right(), self.up(), self.back());
        let e = self.eye();
        #[rustfmt::skip]
        let m = Matrix4::new(
            r.x, r.y, r.z, -r.dot(&e),
            u.x, u.y, u.z, -u.dot(&e),
            b.x, b.y, b.z, -b.dot(&e),
            0.0, 0.0, 0.0, 1.0,
        );
        m
    }

    fn tan_half_fov(&self) -> f64 {
        (self.fov_y_deg.clamp(1.0, 150.0).to_radians() / 2.0).tan()
    }

    /// Near and far planes: far just past the scene, near a small share of the distance.
    pub fn clip_planes(&self) -> (f64, f64) {
        let far = self.distance_m + 2.0 * self.scene_radius_m.max(1.0) + 10.0;
        match self.projection {
            Projection::Perspective => ((self.distance_m * 1e-3).max(0.01), far),
            // Parallel rays: also show what lies behind the eye position.
            Projection::Orthographic => (-(2.0 * self.scene_radius_m.max(1.0) + 10.0), far),
        }
    }

    /// Metres per logical pixel at the target's distance.
    pub fn metres_per_pixel(&self, viewport: &Viewport) -> f64 {
        2.0 * self.distance_m * self.tan_half_fov() / viewport.height
    }

    /// View space → wgpu clip space, reverse Z.
    pub fn projection_matrix(&self, viewport: &Viewport) -> Matrix4<f64> {
        let (near, far) = self.clip_planes();
        let a = viewport.aspect();
        match self.projection {
            Projection::Perspective => {
                let f = 1.0 / self.tan_half_fov();
                // Reverse Z: depth = near / -z_view.
                #[rustfmt::skip]
                let m = Matrix4::new(
                    f / a, 0.0, 0.0, 0.0,
                    0.0, f, 0.0, 0.0,
                    0.0, 0.0, 0.0, near,
                    0.0, 0.0, -1.0, 0.0,
                );
                m
            }
            Projection::Orthographic => {
                let h = self.distance_m * self.tan_half_fov();
                let w = h * a;
                let k = 1.0 / (far - near);
                #[rustfmt::skip]
                let m = Matrix4::new(
                    1.0 / w, 0.0, 0.0, 0.0,
                    0.0, 1.0 / h, 0.0, 0.0,
                    0.0, 0.0, k, far * k,
                    0.0, 0.0, 0.0, 1.0,
                );
                m
            }
        }
    }

    /// World (render-origin metres) → clip space.
    pub fn view_projection(&self, viewport: &Viewport) -> Matrix4<f64> {
        self.projection_matrix(viewport) * self.view()
    }

    /// Logical pixels per unit of `size / w` in clip space: what a size in metres is
    /// multiplied by (and divided by clip w) to get pixels.
    pub fn pixels_per_metre_at_unit_w(&self, viewport: &Viewport) -> f64 {
        match self.projection {
            Projection::Perspective => viewport.height / (2.0 * self.tan_half_fov()),
            Projection::Orthographic => 1.0 / self.metres_per_pixel(viewport),
        }
    }

    /// Where `p` appears, or None when it is behind the eye or outside the depth range.
    pub fn project(&self, p: &Vector3<f64>, viewport: &Viewport) -> Option<ScreenPoint> {
        project_with(&self.view_projection(viewport), p, viewport)
    }

    /// The ray through screen point (x, y): origin and unit direction.
    pub fn ray(&self, x: f64, y: f64, viewport: &Viewport) -> (Vector3<f64>, Vector3<f64>) {
        let ndc_x = 2.0 * x / viewport.width - 1.0;
        let ndc_y = 1.0 - 2.0 * y / viewport.height;
        let (r, u, b) = (self.right(), self.up(), self.back());
        let th = self.tan_half_fov();
        match self.projection {
            Projection::Perspective => {
                let d = (r * (ndc_x * th * viewport.aspect()) + u * (ndc_y * th) - b).normalize();
                (self.eye(), d)
            }
            Projection::Orthographic => {
                let h = self.distance_m * th;
                let o = self.eye() + r * (ndc_x * h * viewport.aspect()) + u * (ndc_y * h);
                (o, -b)
            }
        }
    }

    /// Turns about the target by a mouse drag of (dx, dy) logical pixels.
    pub fn orbit(&mut self, dx: f64, dy: f64) {
        self.yaw_deg = (self.yaw_deg - dx * 0.3).rem_euclid(360.0);
        self.pitch_deg = (self.pitch_deg + dy * 0.3).clamp(-89.0, 90.0);
    }

    /// Moves the target so the scene follows a drag of (dx, dy) logical pixels.
    pub fn pan(&mut self, dx: f64, dy: f64, viewport: &Viewport) {
        let m = self.metres_per_pixel(viewport);
        self.target += self.right() * (-dx * m) + self.up() * (dy * m);
    }

    /// Zooms by `factor` (< 1 closer), keeping `anchor` (a point under the cursor) where
    /// it is on the screen when given.
    pub fn zoom(&mut self, factor: f64, anchor: Option<Vector3<f64>>) {
        let new = (self.distance_m * factor).clamp(MIN_DISTANCE_M, MAX_DISTANCE_M);
        let applied = new / self.distance_m;
        if let Some(a) = anchor {
            self.target = a + (self.target - a) * applied;
        }
        self.distance_m = new;
    }

    /// Centres on `p` at the same distance.
    pub fn focus(&mut self, p: Vector3<f64>) {
        // The distance stays: jumping to a close-up loses the user's sense of where it is.
        self.target = p;
    }

    /// Frames the box (min, max): looking at its centre from the south-west, above.
    pub fn reset(&mut self, min: Vector3<f64>, max: Vector3<f64>) {
        let centre = (min + max) / 2.0;
        let radius = ((max - min).norm() / 2.0).max(1.0);
        *self = Self {
            target: centre,
            scene_radius_m: radius,
            ..Self::default()
        };
        self.distance_m = (radius / (self.fov_y_deg.to_radians() / 2.0).sin())
            .clamp(MIN_DISTANCE_M, MAX_DISTANCE_M);
    }

    /// Straight down, parallel projection, +Y up on the screen.
    pub fn top_down(&mut self) {
        self.pitch_deg = 90.0;
        self.yaw_deg = -90.0;
        self.projection = Projection::Orthographic;
    }
}

/// Projects with a precomputed view-projection matrix.
pub fn project_with(
    view_proj: &Matrix4<f64>,
    p: &Vector3<f64>,
    viewport: &Viewport,
) -> Option<ScreenPoint> {
    let c = view_proj * Vector4::new(p.x, p.y, p.z, 1.0);
    if c.w <= 0.0 {
        return None;
    }
    let (x, y, z) = (c.x / c.w, c.y / c.w, c.z / c.w);
    if !(0.0..=1.0).contains(&z) {
        return None;
    }
    Some(ScreenPoint {
        x: (x + 1.0) / 2.0 * viewport.width,
        y: (1.0 - y) / 2.0 * viewport.height,
        depth: z,
    })
}

/// The point of the ray's closest approach to `p`, and that distance.
pub fn ray_distance(origin: &Vector3<f64>, dir: &Vector3<f64>, p: &Vector3<f64>) -> f64 {
    let v = p - origin;
    (v - dir * v.dot(dir)).norm()
}

/// Column-major f32 matrix for a uniform buffer.
pub fn to_gpu(m: &Matrix4<f64>) -> [[f32; 4]; 4] {
    let mut out = [[0.0f32; 4]; 4];
    for (c, col) in out.iter_mut().enumerate() {
        for (r, v) in col.iter_mut().enumerate() {
            *v = m[(r, c)] as f32;
        }
    }
    out
}

/// Where the ray meets the horizontal plane z = `z`, if in front of the origin.
pub fn ray_plane_z(origin: &Vector3<f64>, dir: &Vector3<f64>, z: f64) -> Option<Point3<f64>> {
    if dir.z.abs() < 1e-12 {
        return None;
    }
    let t = (z - origin.z) / dir.z;
    (t > 0.0).then(|| Point3::from(origin + dir * t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn viewport() -> Viewport {
        Viewport::new(1280.0, 720.0)
    }

    #[test]
    fn target_lands_in_the_middle_at_any_angle() {
        for projection in [Projection::Perspective, Projection::Orthographic] {
            for (yaw, pitch) in [(0.0, 0.0), (37.0, 20.0), (-120.0, 89.0), (200.0, 90.0)] {
                let c = Camera {
                    target: Vector3::new(3.0, -4.0, 1.5),
                    yaw_deg: yaw,
                    pitch_deg: pitch,
                    projection,
                    ..Camera::default()
                };
                let s = c.project(&c.target, &viewport()).unwrap();
                assert!(
                    (s.x - 640.0).abs() < 1e-9 && (s.y - 360.0).abs() < 1e-9,
                    "{s:?}"
                );
                assert!(s.depth > 0.0 && s.depth < 1.0);
            }
        }
    }

    #[test]
    fn rays_pass_through_what_they_project_from() {
        for projection in [Projection::Perspective, Projection::Orthographic] {
            let c = Camera {
                yaw_deg: 17.0,
                pitch_deg: 31.0,
                distance_m: 42.0,
                projection,
                ..Camera::default()
            };
            let v = viewport();
            for p in [
                Vector3::new(5.0, 2.0, 1.0),
                Vector3::new(-20.0, 11.0, -2.0),
                Vector3::new(0.3, -7.0, 6.0),
            ] {
                let s = c.project(&p, &v).unwrap();
                let (o, d) = c.ray(s.x, s.y, &v);
                assert!(ray_distance(&o, &d, &p) < 1e-9, "{projection:?} {p}");
            }
        }
    }

    #[test]
    fn nearer_points_have_larger_reverse_z_depth() {
        let c = Camera::default();
        let v = viewport();
        let near = c.project(&(c.target + c.back() * 10.0), &v).unwrap();
        let far = c.project(&(c.target - c.back() * 10.0), &v).unwrap();
        assert!(near.depth > far.depth);
        let behind = c.eye() + c.back() * 1.0;
        assert!(c.project(&behind, &v).is_none());
    }

    #[test]
    fn top_down_is_a_map_with_y_up() {
        let mut c = Camera::default();
        c.top_down();
        let v = viewport();
        let o = c.project(&c.target, &v).unwrap();
        let east = c.project(&(c.target + Vector3::x()), &v).unwrap();
        let north = c.project(&(c.target + Vector3::y()), &v).unwrap();
        let ppm = 1.0 / c.metres_per_pixel(&v);
        assert!((east.x - o.x - ppm).abs() < 1e-9 && (east.y - o.y).abs() < 1e-9);
        assert!((o.y - north.y - ppm).abs() < 1e-9 && (north.x - o.x).abs() < 1e-9);
        // Height does not move a point in a parallel top-down view.
        let up = c.project(&(c.target + Vector3::z() * 5.0), &v).unwrap();
        assert!((up.x - o.x).abs() < 1e-9 && (up.y - o.y).abs() < 1e-9);
    }

    #[test]
    fn pan_follows_the_mouse_and_zoom_keeps_the_anchor() {
        let mut c = Camera::default();
        let v = viewport();
        let p = c.target;
        let before = c.project(&p, &v).unwrap();
        c.pan(25.0, -13.0, &v);
        let after = c.project(&p, &v).unwrap();
        // Exact at the target's depth.
        assert!(
            (after.x - before.x - 25.0).abs() < 1e-6,
            "{before:?} {after:?}"
        );
        assert!((after.y - before.y + 13.0).abs() < 1e-6);

        let anchor = c.target + c.right() * 10.0;
        let s0 = c.project(&anchor, &v).unwrap();
        c.zoom(0.5, Some(anchor));
        let s1 = c.project(&anchor, &v).unwrap();
        assert!((s0.x - s1.x).abs() < 1e-6 && (s0.y - s1.y).abs() < 1e-6);
        assert!((c.distance_m - 30.0).abs() < 1e-9);
        c.zoom(1e-9, None);
        assert_eq!(c.distance_m, MIN_DISTANCE_M);
    }

    #[test]
    fn orbit_keeps_the_target_and_clamps_the_pitch() {
        let mut c = Camera::default();
        let t = c.target;
        c.orbit(100.0, 1000.0);
        assert_eq!(c.target, t);
        assert_eq!(c.pitch_deg, 90.0);
        c.orbit(0.0, -5000.0);
        assert_eq!(c.pitch_deg, -89.0);
        assert!(((c.eye() - c.target).norm() - c.distance_m).abs() < 1e-9);
    }

    #[test]
    fn reset_shows_the_whole_box() {
        let mut c = Camera::default();
        let (min, max) = (
            Vector3::new(-50.0, -30.0, -3.0),
            Vector3::new(70.0, 40.0, 12.0),
        );
        c.reset(min, max);
        let v = viewport();
        for corner in [
            min,
            max,
            Vector3::new(min.x, max.y, 0.0),
            Vector3::new(max.x, min.y, 0.0),
        ] {
            let s = c.project(&corner, &v).unwrap();
            assert!(
                s.x > 0.0 && s.x < v.width && s.y > 0.0 && s.y < v.height,
                "{corner} {s:?}"
            );
        }
    }
}
