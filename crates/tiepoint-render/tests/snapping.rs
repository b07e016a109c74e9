//! Picking and snapping on synthetic scans: a VLP-32C's beam table, 0.2° azimuth steps and
//! Gaussian range noise, cast at poles, posts and walls with known positions.

use nalgebra::Vector3;
use tiepoint_cloud::velodyne::{LaserTable, SensorModel};
use tiepoint_pick::points::pack_attributes;
use tiepoint_pick::{CornerHeight, PackedPoints, SnapError, SnapMode, snap};
use tiepoint_render::{Camera, Viewport, pick};

const GROUND_Z: f64 = -2.7;

#[derive(Clone, Copy)]
enum Shape {
    /// Vertical cylinder: centre x, y, radius, top z.
    Cylinder([f64; 2], f64, f64),
    /// Vertical wall from a to b (x, y), from bottom to top z.
    Wall([f64; 2], [f64; 2], f64, f64),
}

struct Scan {
    points: PackedPoints,
    /// Which shape each point hit (None: ground).
    hit: Vec<Option<usize>>,
}

struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform().max(1e-300), self.uniform());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

fn intersect(shape: &Shape, d: &Vector3<f64>) -> Option<f64> {
    match *shape {
        Shape::Cylinder(c, r, top) => {
            let (a, b) = (d.x * d.x + d.y * d.y, -2.0 * (d.x * c[0] + d.y * c[1]));
            let cc = c[0] * c[0] + c[1] * c[1] - r * r;
            let disc = b * b - 4.0 * a * cc;
            if disc < 0.0 {
                return None;
            }
            let t = (-b - disc.sqrt()) / (2.0 * a);
            let z = t * d.z;
            (t > 0.0 && z > GROUND_Z && z < top).then_some(t)
        }
        Shape::Wall(p, q, bottom, top) => {
            // o + t d = p + s (q - p), in x, y.
            let e = [q[0] - p[0], q[1] - p[1]];
            let den = d.x * e[1] - d.y * e[0];
            if den.abs() < 1e-12 {
                return None;
            }
            let t = (p[0] * e[1] - p[1] * e[0]) / den;
            let s = (p[0] * d.y - p[1] * d.x) / den;
            let z = t * d.z;
            (t > 0.0 && (0.0..=1.0).contains(&s) && z > bottom && z < top).then_some(t)
        }
    }
}

/// Scans the shapes from a sensor at the origin, 2.7 m above the ground, with `noise_m` range
/// noise. Only the azimuths within `sector_deg` of `towards` are cast (the rest is ground).
/// `frames` rotations are accumulated, each starting at its own azimuth phase (as a spinning
/// sensor's do).
fn scan(shapes: &[Shape], towards: [f64; 2], sector_deg: f64, noise_m: f64, seed: u64) -> Scan {
    scan_frames(shapes, towards, sector_deg, noise_m, seed, 1)
}

fn scan_frames(
    shapes: &[Shape],
    towards: [f64; 2],
    sector_deg: f64,
    noise_m: f64,
    seed: u64,
    frames: usize,
) -> Scan {
    let table = LaserTable::built_in(SensorModel::Vlp32c);
    let mut rng = Rng(seed | 1);
    let centre = towards[1].atan2(towards[0]).to_degrees();
    let mut points = Vec::new();
    let mut hit = Vec::new();
    let steps = (2.0 * sector_deg / 0.2) as i32;
    let phases: Vec<f64> = (0..frames).map(|_| rng.uniform() * 0.2).collect();
    for k in (0..=steps).flat_map(|k| phases.iter().map(move |ph| (k, *ph))) {
        let (k, phase) = k;
        let az = (centre - sector_deg + k as f64 * 0.2 + phase).to_radians();
        for laser in &table.lasers {
            let el = laser.vertical_deg.to_radians();
            let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let mut best: Option<(f64, Option<usize>)> = (d.z < 0.0)
                .then(|| (GROUND_Z / d.z, None))
                .filter(|(t, _)| *t < 120.0);
            for (i, s) in shapes.iter().enumerate() {
                if let Some(t) = intersect(s, &d)
                    && best.is_none_or(|(b, _)| t < b)
                {
                    best = Some((t, Some(i)));
                }
            }
            if let Some((t, which)) = best {
                let p = d * (t + noise_m * rng.gauss());
                let a = pack_attributes(50.0, Some(0), 0, 0, false);
                points.push([p.x as f32, p.y as f32, p.z as f32, f32::from_bits(a)]);
                hit.push(which);
            }
        }
    }
    let mut points = PackedPoints::from_points(points);
    points.sensors = vec![[0.0; 3]];
    Scan { points, hit }
}

/// The point of shape `s` nearest to `at` (what an operator would click).
fn click_near(scan: &Scan, s: usize, at: [f64; 3]) -> usize {
    (0..scan.points.len())
        .filter(|&i| scan.hit[i] == Some(s))
        .min_by(|&a, &b| {
            let d = |i: usize| {
                let p = scan.points.position(i);
                (0..3)
                    .map(|k| (f64::from(p[k]) - at[k]).powi(2))
                    .sum::<f64>()
            };
            d(a).total_cmp(&d(b))
        })
        .expect("the shape was hit")
}

/// The point of shape `s` nearest to height `z` (what an operator would click).
fn click_on(scan: &Scan, s: usize, z: f64) -> usize {
    (0..scan.points.len())
        .filter(|&i| scan.hit[i] == Some(s))
        .min_by(|&a, &b| {
            let da = (f64::from(scan.points.position(a)[2]) - z).abs();
            let db = (f64::from(scan.points.position(b)[2]) - z).abs();
            da.total_cmp(&db)
        })
        .expect("the shape was hit")
}

fn horizontal_error(p: [f64; 3], c: [f64; 2]) -> f64 {
    (p[0] - c[0]).hypot(p[1] - c[1])
}

#[test]
fn pole_axis_within_2_cm_at_20_m() {
    // Street-light and signal poles (10–25 cm radius), 5 accumulated frames, 2 cm range noise.
    let mut worst: f64 = 0.0;
    for (k, radius) in [0.1, 0.13, 0.16, 0.2, 0.25].into_iter().enumerate() {
        for bearing_deg in [10.0f64, 100.0, 200.0, 290.0] {
            let b = bearing_deg.to_radians();
            let c = [20.0 * b.cos(), 20.0 * b.sin()];
            let s = scan_frames(
                &[Shape::Cylinder(c, radius, 5.0)],
                c,
                3.0,
                0.02,
                11 + k as u64,
                5,
            );
            let picked = click_on(&s, 0, GROUND_Z + 1.5);
            let got = snap(
                &s.points,
                picked,
                SnapMode::Pole { at_ground: true },
                &|_| true,
            )
            .unwrap();
            let e = horizontal_error(got.position, c);
            worst = worst.max(e);
            assert!(
                e < 0.02,
                "radius {radius} at {bearing_deg}°: {e:.4} m off ({})",
                got.how
            );
            assert!(
                (got.position[2] - GROUND_Z).abs() < 0.05,
                "ground {:.3}",
                got.position[2]
            );
            assert!(
                got.spread_m > 0.0 && got.spread_m < 0.02,
                "spread {}",
                got.spread_m
            );
            assert!((got.radius_m.unwrap() - radius).abs() < 0.03, "{}", got.how);
            let at_click = snap(
                &s.points,
                picked,
                SnapMode::Pole { at_ground: false },
                &|_| true,
            )
            .unwrap();
            assert!((at_click.position[2] - f64::from(s.points.position(picked)[2])).abs() < 1e-6);
        }
    }
    eprintln!("worst pole axis error at 20 m, 2 cm range noise: {worst:.4} m");
}

#[test]
fn thin_sign_posts_and_poles_carrying_signs() {
    // A 7 cm post 14 m away, 5 frames: too few points per ring for a circle.
    let c = [10.0, -10.0];
    let s = scan_frames(&[Shape::Cylinder(c, 0.035, 3.0)], c, 3.0, 0.01, 5, 5);
    let picked = click_on(&s, 0, GROUND_Z + 1.2);
    let got = snap(
        &s.points,
        picked,
        SnapMode::Pole { at_ground: true },
        &|_| true,
    )
    .unwrap();
    assert!(
        horizontal_error(got.position, c) < 0.03,
        "{:.4} {}",
        horizontal_error(got.position, c),
        got.how
    );

    // A pole with a sign plate beside it, within the searched band: the plate is rejected.
    // Over 20 noise draws (one frame, five returns across the pole per ring): each within
    // 2.5 cm, half within 1 cm.
    let c = [-19.0, 6.0];
    let n = [-c[1] / 20.0, c[0] / 20.0];
    let plate = Shape::Wall(
        [c[0] + n[0] * 0.2 - 0.05, c[1] + n[1] * 0.2],
        [c[0] + n[0] * 0.6 - 0.05, c[1] + n[1] * 0.6],
        GROUND_Z + 2.0,
        GROUND_Z + 2.8,
    );
    let mut errors: Vec<f64> = (1..=20)
        .map(|seed| {
            let s = scan(&[Shape::Cylinder(c, 0.15, 6.0), plate], c, 4.0, 0.02, seed);
            let picked = click_on(&s, 0, GROUND_Z + 1.5);
            let got = snap(
                &s.points,
                picked,
                SnapMode::Pole { at_ground: true },
                &|_| true,
            )
            .unwrap();
            let e = horizontal_error(got.position, c);
            assert!(e < 0.025, "seed {seed}: {e:.4} {}", got.how);
            e
        })
        .collect();
    errors.sort_by(f64::total_cmp);
    assert!(errors[10] < 0.01, "median {:.4} m", errors[10]);
}

#[test]
fn building_corner_where_two_walls_meet() {
    // A building corner 18 m away pointing at the sensor, walls 8 m long, 100° apart.
    let corner = [15.0, 10.0];
    let bearing = 10f64.atan2(15.0);
    let (a1, a2) = (bearing + 50f64.to_radians(), bearing - 50f64.to_radians());
    let w1 = Shape::Wall(
        corner,
        [corner[0] + 8.0 * a1.cos(), corner[1] + 8.0 * a1.sin()],
        GROUND_Z,
        6.0,
    );
    let w2 = Shape::Wall(
        corner,
        [corner[0] + 8.0 * a2.cos(), corner[1] + 8.0 * a2.sin()],
        GROUND_Z,
        6.0,
    );
    let s = scan(&[w1, w2], corner, 8.0, 0.02, 3);
    let picked = click_near(&s, 0, [corner[0], corner[1], 0.0]);
    let got = snap(
        &s.points,
        picked,
        SnapMode::Corner {
            height: CornerHeight::Ground,
        },
        &|_| true,
    )
    .unwrap();
    let e = horizontal_error(got.position, corner);
    assert!(e < 0.03, "{e:.4} m off: {}", got.how);
    assert!(got.spread_m < 0.02, "{}", got.spread_m);

    // One flat wall is not a corner.
    let flat = Shape::Wall([20.0, -5.0], [20.0, 5.0], GROUND_Z, 6.0);
    let s = scan(&[flat], [20.0, 0.0], 8.0, 0.02, 4);
    let picked = click_on(&s, 0, 0.0);
    let err = snap(
        &s.points,
        picked,
        SnapMode::Corner {
            height: CornerHeight::Ground,
        },
        &|_| true,
    )
    .unwrap_err();
    assert!(matches!(err, SnapError::NotACorner { .. }), "{err}");
    assert!(err.to_string().contains("corner"));
}

#[test]
fn highest_point_and_refusals() {
    let c = [10.0, 3.0];
    let s = scan(&[Shape::Cylinder(c, 0.1, 1.0)], c, 3.0, 0.0, 8);
    let picked = click_on(&s, 0, GROUND_Z + 1.0);
    let got = snap(&s.points, picked, SnapMode::Highest, &|_| true).unwrap();
    let top = (0..s.points.len())
        .filter(|&i| s.hit[i] == Some(0))
        .map(|i| f64::from(s.points.position(i)[2]))
        .fold(f64::MIN, f64::max);
    assert!((got.position[2] - top).abs() < 1e-6);
    let nearest = snap(&s.points, picked, SnapMode::Nearest, &|_| true).unwrap();
    assert_eq!(nearest.position, s.points.position(picked).map(f64::from));

    // Open ground: no pole.
    let ground = (0..s.points.len()).find(|&i| s.hit[i].is_none()).unwrap();
    let err = snap(
        &s.points,
        ground,
        SnapMode::Pole { at_ground: true },
        &|_| true,
    )
    .unwrap_err();
    assert!(
        matches!(
            err,
            SnapError::TooFewPoints { .. } | SnapError::NotAPole { .. }
        ),
        "{err}"
    );
}

#[test]
fn a_click_on_the_screen_picks_the_pole_not_the_ground_behind() {
    let c = [20.0, 0.0];
    let s = scan(&[Shape::Cylinder(c, 0.15, 5.0)], c, 5.0, 0.02, 21);
    let cam = Camera {
        target: Vector3::new(c[0], c[1], GROUND_Z + 1.0),
        yaw_deg: 180.0,
        pitch_deg: 15.0,
        distance_m: 20.0,
        ..Camera::default()
    };
    let v = Viewport::new(1280.0, 720.0);
    let on_pole = cam
        .project(&Vector3::new(c[0] - 0.15, c[1], GROUND_Z + 1.0), &v)
        .unwrap();
    let hit = pick(&s.points, &cam, &v, on_pole.x, on_pole.y, 6.0, &|_| true).unwrap();
    assert_eq!(s.hit[hit.index], Some(0), "picked the pole");
    assert!(hit.pixels <= 6.0);
    let got = snap(
        &s.points,
        hit.index,
        SnapMode::Pole { at_ground: true },
        &|_| true,
    )
    .unwrap();
    assert!(horizontal_error(got.position, c) < 0.02);
}
