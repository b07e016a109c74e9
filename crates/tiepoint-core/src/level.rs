//! The sensor's level from the ground it sees: roll and pitch from a robust plane through
//! the lowest returns around it. The horizontal model takes the sensor as level; a pole-mounted
//! sensor is rarely so (1–5°), and at 50 m every degree costs 0.9 m of height. The ground is
//! found without a classification:
//!
//! 1. the cloud is cut into square cells (sized to its density) and each cell keeps its lowest
//!    return: the road under a car, not the car; what moved between frames never is the lowest;
//! 2. RANSAC finds the plane (within 20° of the sensor's up) holding most of those cells;
//! 3. Tukey-weighted least squares refines it from there, its scale the residuals' MAD, so a
//!    kerb, a verge or the terrain's undulation pulls on it less the further it lies;
//! 4. the cells are taken again in the levelled frame and 2–3 repeated, so the cell's lowest
//!    return does not depend on the tilt;
//! 5. its σ is a block jackknife over eight sectors around the sensor: a sloping road on one
//!    side shows as spread, where the plane's own statistics would claim millidegrees.

use nalgebra::{Matrix3, Vector3};

/// Returns nearer than this to the sensor (horizontally) are its own pole and mount, m.
const MIN_RANGE_M: f64 = 1.5;
/// Returns further than this are not the ground around a roadside sensor, m.
const MAX_RANGE_M: f64 = 1_500.0;
/// The ground plane's normal is within this of the sensor's up, degrees.
const MAX_TILT_DEG: f64 = 20.0;
/// Cells the plane needs.
const MIN_CELLS: usize = 30;
/// Sectors of the jackknife.
const SECTORS: usize = 8;
/// Beyond this range a ground cell's pull on the plane falls off as 1/r², m.
const NEAR_M: f64 = 40.0;
/// Cells "the ground around the sensor" holds at least ([`near_reach`]).
const NEAR_CELLS: usize = 200;
/// The sensor's height above the ground is taken from this many of the nearest ground cells.
const UNDER_CELLS: usize = 12;

/// Roll and pitch that level the sensor, as found from its ground.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Level {
    /// What the ground was taken from (a file and its frames), for the document.
    #[serde(default)]
    pub from: String,
    /// Roll about the LiDAR x axis, degrees (tiepoint's convention, [`crate::pose`]).
    pub roll_deg: f64,
    /// Pitch about the rotated y axis, degrees (positive tips +x down).
    pub pitch_deg: f64,
    /// One-sigma of the tilt (the ground normal's direction), degrees.
    pub sigma_deg: f64,
    /// Height of the sensor's origin above the ground plane, along the plane's normal, m.
    pub above_ground_m: f64,
    /// Cells (one lowest return each) the plane was fitted to.
    pub cells: usize,
    /// Robust spread of those cells about the plane (1.4826 × MAD), m.
    pub spread_m: f64,
    /// Horizontal reach of the cells used, m (the furthest, about the sensor).
    pub reach_m: f64,
}

impl Level {
    /// The rotation that levels the sensor: `R = Ry(pitch)·Rx(roll)`, so `R·p` has z up.
    pub fn rotation(&self) -> Matrix3<f64> {
        crate::pose::rotation_from_roll_pitch_yaw(
            self.roll_deg.to_radians(),
            self.pitch_deg.to_radians(),
            0.0,
        )
    }

    /// The tilt: the angle between the sensor's z axis and the ground's normal, degrees.
    pub fn tilt_deg(&self) -> f64 {
        let n = self.normal();
        n.z.clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// The ground's normal in the LiDAR frame.
    pub fn normal(&self) -> Vector3<f64> {
        self.rotation().transpose() * Vector3::z()
    }

    /// The level of the ground normal `n` (LiDAR frame, pointing up).
    fn from_normal(n: &Vector3<f64>) -> (f64, f64) {
        // n = Rᵀ·ẑ = (−sin p, sin r·cos p, cos r·cos p).
        let pitch = (-n.x).clamp(-1.0, 1.0).asin();
        let roll = n.y.atan2(n.z);
        (roll.to_degrees(), pitch.to_degrees())
    }

    /// One line for the terminal and the window, e.g. "roll 0.91°, pitch −1.58° (tilt
    /// 1.83° ± 0.02°) from 4,200 ground cells out to 118 m".
    pub fn sentence(&self) -> String {
        format!(
            "roll {:.2}°, pitch {:.2}° (tilt {:.2}° ± {:.2}°) from {} ground cells out to {:.0} m; the sensor is {:.2} m above that ground",
            self.roll_deg,
            self.pitch_deg,
            self.tilt_deg(),
            self.sigma_deg,
            self.cells,
            self.reach_m,
            self.above_ground_m
        )
    }
}

/// Why no level could be found.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum LevelError {
    /// Too little ground around the sensor.
    #[error(
        "only {found} patches of ground were found around the sensor (between {MIN_RANGE_M} and {MAX_RANGE_M} m); levelling needs at least {MIN_CELLS}: use more frames, or a capture that sees the road"
    )]
    TooLittleGround {
        /// Cells found.
        found: usize,
    },
    /// No plane near the sensor's horizontal.
    #[error("no ground plane within {MAX_TILT_DEG}° of the sensor's horizontal was found: {why}")]
    NoPlane {
        /// Why, as a sentence fragment.
        why: String,
    },
}

/// A plane n·p = d with n pointing up (n.z > 0).
#[derive(Clone, Copy, Debug)]
struct Plane {
    n: Vector3<f64>,
    d: f64,
}

impl Plane {
    fn distance(&self, p: &Vector3<f64>) -> f64 {
        self.n.dot(p) - self.d
    }
}

/// Levels the sensor from `points` (LiDAR frame, m, the sensor at the origin; several frames
/// may be given, and should be when traffic crosses the ground).
pub fn level_from_ground(points: &[[f64; 3]]) -> Result<Level, LevelError> {
    let near: Vec<Vector3<f64>> = points
        .iter()
        .map(|p| Vector3::new(p[0], p[1], p[2]))
        .filter(|p| {
            let r = p.x.hypot(p.y);
            p.iter().all(|v| v.is_finite()) && (MIN_RANGE_M..=MAX_RANGE_M).contains(&r)
        })
        .collect();
    let cell = cell_size(&near);
    // Pass 1 in the sensor's frame, pass 2 with the cells taken level.
    let mut rotation = Matrix3::identity();
    let mut result = None;
    for _ in 0..2 {
        let cells = lowest_per_cell(&near, &rotation, cell);
        if cells.len() < MIN_CELLS {
            return Err(LevelError::TooLittleGround { found: cells.len() });
        }
        // The plane is found in the ground around the sensor (what it stands on), then
        // refined with all of it; terrain that falls away further off is outlying to it.
        let reach = near_reach(&cells);
        let near_cells: Vec<Vector3<f64>> = cells
            .iter()
            .filter(|c| c.x.hypot(c.y) <= reach)
            .copied()
            .collect();
        let start = ransac(&near_cells)?;
        let (plane, weights, spread) = refine(&cells, start, 40);
        // The cells were in the levelled frame: the normal back in the LiDAR frame.
        let n = (rotation.transpose() * plane.n).normalize();
        let (roll, pitch) = Level::from_normal(&n);
        rotation =
            crate::pose::rotation_from_roll_pitch_yaw(roll.to_radians(), pitch.to_radians(), 0.0);
        result = Some((cells, plane, weights, spread, n));
    }
    let (cells, plane, weights, spread, n) = result.expect("two passes ran");
    let (roll_deg, pitch_deg) = Level::from_normal(&n);
    if n.z < MAX_TILT_DEG.to_radians().cos() {
        return Err(LevelError::NoPlane {
            why: format!(
                "the best plane is tilted {:.1}°",
                n.z.clamp(-1.0, 1.0).acos().to_degrees()
            ),
        });
    }
    let used: Vec<&Vector3<f64>> = cells
        .iter()
        .zip(&weights)
        .filter(|(_, w)| **w > 0.0)
        .map(|(c, _)| c)
        .collect();
    let reach_m = used.iter().map(|c| c.x.hypot(c.y)).fold(0.0, f64::max);
    Ok(Level {
        from: String::new(),
        roll_deg,
        pitch_deg,
        sigma_deg: jackknife_sigma_deg(&cells, plane).hypot(bend_deg(&cells, plane)),
        above_ground_m: height_above(&cells, &weights, &plane),
        cells: used.len(),
        spread_m: spread,
        reach_m,
    })
}

/// The sensor's height above the ground it stands on: the median height of the nearest
/// ground cells (the plane's inliers) below it, along the plane's normal. The plane's own
/// offset is the ground's height averaged over its whole reach, metres off on real terrain.
fn height_above(cells: &[Vector3<f64>], weights: &[f64], plane: &Plane) -> f64 {
    let mut near: Vec<(f64, f64)> = cells
        .iter()
        .zip(weights)
        .filter(|(_, w)| **w > 0.0)
        .map(|(p, _)| (p.x.hypot(p.y), -plane.n.dot(p)))
        .collect();
    if near.is_empty() {
        return plane.d.abs();
    }
    near.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut heights: Vec<f64> = near.iter().take(UNDER_CELLS).map(|c| c.1).collect();
    heights.sort_by(f64::total_cmp);
    heights[heights.len() / 2]
}

/// How far the ground around the sensor is from one plane: the angle between the planes of
/// its inner and outer halves (each fitted robustly from `plane`), degrees. A level road
/// gives hundredths; a creek bank, degrees — the level cannot be better than that, so it
/// goes into the σ.
fn bend_deg(cells: &[Vector3<f64>], plane: Plane) -> f64 {
    let reach = near_reach(cells);
    let ring = |lo: f64, hi: f64| -> Vec<Vector3<f64>> {
        cells
            .iter()
            .filter(|c| (lo..hi).contains(&c.x.hypot(c.y)))
            .copied()
            .collect()
    };
    let (inner, outer) = (ring(0.0, reach / 2.0), ring(reach / 2.0, reach));
    if inner.len() < MIN_CELLS / 2 || outer.len() < MIN_CELLS / 2 {
        return 0.0;
    }
    let a = refine(&inner, plane, 10).0.n;
    let b = refine(&outer, plane, 10).0.n;
    a.dot(&b).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The reach of "the ground around the sensor": [`NEAR_M`], or as far as it takes to hold
/// [`NEAR_CELLS`] cells (a thin cloud's cells are tens of metres wide).
fn near_reach(cells: &[Vector3<f64>]) -> f64 {
    let mut d: Vec<f64> = cells.iter().map(|c| c.x.hypot(c.y)).collect();
    d.sort_by(f64::total_cmp);
    let k = NEAR_CELLS.min(d.len()).saturating_sub(1);
    d.get(k).copied().unwrap_or(NEAR_M).max(NEAR_M)
}

/// A cell about four times the mean spacing of the returns (a dense scan: 0.5–2 m; an aerial
/// survey's thin cloud: up to 40 m), so a cell holds several returns to take the lowest of.
fn cell_size(points: &[Vector3<f64>]) -> f64 {
    if points.is_empty() {
        return 1.0;
    }
    // The area the returns cover, as occupied 1 m cells would overstate a sparse far field:
    // the mean spacing from the occupied cells of a coarse grid.
    let mut occupied = std::collections::HashSet::new();
    for p in points {
        occupied.insert(((p.x / 5.0).floor() as i64, (p.y / 5.0).floor() as i64));
    }
    let area = occupied.len() as f64 * 25.0;
    let spacing = (area / points.len() as f64).sqrt();
    (4.0 * spacing).clamp(0.5, 40.0)
}

/// The lowest return of every cell, in the frame `rotation` takes the points to. A cell of
/// one return is kept: a far wall's lone return lies off the plane, and the weights drop it.
fn lowest_per_cell(
    points: &[Vector3<f64>],
    rotation: &Matrix3<f64>,
    cell: f64,
) -> Vec<Vector3<f64>> {
    let mut lowest: std::collections::HashMap<(i64, i64), Vector3<f64>> =
        std::collections::HashMap::new();
    for p in points {
        let q = rotation * p;
        let key = ((q.x / cell).floor() as i64, (q.y / cell).floor() as i64);
        lowest
            .entry(key)
            .and_modify(|low| {
                if q.z < low.z {
                    *low = q;
                }
            })
            .or_insert(q);
    }
    let mut cells: Vec<((i64, i64), Vector3<f64>)> = lowest.into_iter().collect();
    // Hash order is arbitrary; a fixed order keeps the result the same run to run.
    cells.sort_unstable_by_key(|(k, _)| *k);
    cells.into_iter().map(|(_, p)| p).collect()
}

/// The plane within [`MAX_TILT_DEG`] of up holding the most cells within a tolerance that
/// grows with the cells' reach (5 cm at 20 m, 0.5 m at 500 m: terrain is not a plane).
fn ransac(cells: &[Vector3<f64>]) -> Result<Plane, LevelError> {
    let reach = cells.iter().map(|c| c.x.hypot(c.y)).fold(0.0, f64::max);
    let tolerance = (reach * 1e-3).clamp(0.05, 0.5);
    let cos_max = MAX_TILT_DEG.to_radians().cos();
    let mut rng = XorShift(0x2545_f491_4f6c_dd1d);
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..600 {
        let pick = |rng: &mut XorShift| cells[rng.below(cells.len())];
        let (a, b, c) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
        let mut n = (b - a).cross(&(c - a));
        let norm = n.norm();
        if norm < 1e-6 {
            continue;
        }
        n /= norm;
        if n.z < 0.0 {
            n = -n;
        }
        if n.z < cos_max {
            continue;
        }
        let plane = Plane { n, d: n.dot(&a) };
        let count = cells
            .iter()
            .filter(|p| plane.distance(p).abs() < tolerance)
            .count();
        if best.is_none_or(|(k, _)| count > k) {
            best = Some((count, plane));
        }
    }
    match best {
        Some((k, plane)) if k >= 3 => Ok(plane),
        _ => Err(LevelError::NoPlane {
            why: "the lowest returns around the sensor do not lie on one surface".into(),
        }),
    }
}

/// Tukey-biweighted total least squares from `start`: the plane, the cells' weights and the
/// robust scale.
fn refine(cells: &[Vector3<f64>], start: Plane, iterations: usize) -> (Plane, Vec<f64>, f64) {
    let mut plane = start;
    let mut weights = vec![1.0; cells.len()];
    let mut scale = 0.0;
    for _ in 0..iterations {
        let residuals: Vec<f64> = cells.iter().map(|p| plane.distance(p)).collect();
        // The scale is the near ground's: far terrain that is not on the plane must not
        // widen the window that lets it pull.
        let reach = near_reach(cells);
        let mut abs: Vec<f64> = cells
            .iter()
            .zip(&residuals)
            .filter(|(c, _)| c.x.hypot(c.y) <= reach)
            .map(|(_, r)| r.abs())
            .collect();
        if abs.is_empty() {
            break;
        }
        let mid = abs.len() / 2;
        abs.select_nth_unstable_by(mid, f64::total_cmp);
        // A floor of 1 cm: a synthetic flat road must not shrink the window to nothing.
        scale = (1.4826 * abs[mid]).max(0.01);
        let c = 4.685 * scale;
        for (w, r) in weights.iter_mut().zip(&residuals) {
            let u = r / c;
            *w = if u.abs() < 1.0 {
                (1.0 - u * u).powi(2)
            } else {
                0.0
            };
        }
        // The ground a roadside sensor stands on is the road around it: a cell's pull on
        // the plane falls off beyond NEAR_M, so that a river bank or a slope hundreds of
        // metres away tilts it no more than a few cells at NEAR_M would.
        let pulls: Vec<f64> = cells
            .iter()
            .zip(&weights)
            .map(|(p, w)| w / (1.0 + (p.x.hypot(p.y) / NEAR_M).powi(2)))
            .collect();
        let Some(next) = weighted_plane(cells, &pulls) else {
            break;
        };
        let moved = (next.n - plane.n).norm() + (next.d - plane.d).abs() * 1e-3;
        plane = next;
        if moved < 1e-10 {
            break;
        }
    }
    (plane, weights, scale)
}

/// The weighted total-least-squares plane (normal up), None when the weights are degenerate.
fn weighted_plane(cells: &[Vector3<f64>], weights: &[f64]) -> Option<Plane> {
    let total: f64 = weights.iter().sum();
    if total <= 0.0 {
        return None;
    }
    let mean = cells
        .iter()
        .zip(weights)
        .fold(Vector3::zeros(), |acc, (p, w)| acc + p * *w)
        / total;
    let mut cov = Matrix3::zeros();
    for (p, w) in cells.iter().zip(weights) {
        let d = p - mean;
        cov += d * d.transpose() * *w;
    }
    let eigen = cov.symmetric_eigen();
    let k = eigen.eigenvalues.imin();
    let mut n: Vector3<f64> = eigen.eigenvectors.column(k).into_owned();
    if n.z < 0.0 {
        n = -n;
    }
    n.iter()
        .all(|v| v.is_finite())
        .then(|| Plane { n, d: n.dot(&mean) })
}

/// The spread of the normal when each sector of the ground around the sensor is left out in
/// turn (block jackknife), degrees.
fn jackknife_sigma_deg(cells: &[Vector3<f64>], plane: Plane) -> f64 {
    let sector = |p: &Vector3<f64>| {
        let a = p.y.atan2(p.x).rem_euclid(std::f64::consts::TAU);
        ((a / std::f64::consts::TAU * SECTORS as f64) as usize).min(SECTORS - 1)
    };
    let normals: Vec<Vector3<f64>> = (0..SECTORS)
        .filter_map(|s| {
            let rest: Vec<Vector3<f64>> =
                cells.iter().filter(|p| sector(p) != s).copied().collect();
            // A sector that holds (nearly) everything leaves too little to refit.
            (rest.len() >= MIN_CELLS && rest.len() < cells.len())
                .then(|| refine(&rest, plane, 20).0.n)
        })
        .collect();
    let k = normals.len() as f64;
    if k < 2.0 {
        return 0.0;
    }
    let mean = normals.iter().sum::<Vector3<f64>>() / k;
    let var: f64 = normals
        .iter()
        .map(|n| (n - mean).norm_squared())
        .sum::<f64>()
        * (k - 1.0)
        / k;
    // Small angles: the normal's displacement is the angle, in radians.
    var.sqrt().to_degrees()
}

/// A small deterministic generator: the same cloud gives the same level.
struct XorShift(u64);

impl XorShift {
    fn below(&mut self, n: usize) -> usize {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 % n as u64) as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A tilted sensor 3 m over a plane road with a raised sidewalk along one side and a car.
    fn scene(roll: f64, pitch: f64) -> Vec<[f64; 3]> {
        let r =
            crate::pose::rotation_from_roll_pitch_yaw(roll.to_radians(), pitch.to_radians(), 0.0)
                .transpose();
        let mut out = Vec::new();
        let mut k = 0u64;
        for i in -80..80 {
            for j in -80..80 {
                let (x, y) = (f64::from(i) * 0.5 + 0.1, f64::from(j) * 0.5 + 0.2);
                k = k
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                let noise = ((k >> 40) as f64 / (1u64 << 24) as f64 - 0.5) * 0.04;
                let z = if y > 25.0 {
                    0.15
                } else if (5.0..9.0).contains(&x) && (2.0..4.0).contains(&y) {
                    1.4 // a car roof
                } else {
                    0.0
                };
                let level = Vector3::new(x, y, z - 3.0 + noise);
                out.push((r * level).into());
            }
        }
        out
    }

    #[test]
    fn finds_the_tilt_of_a_sensor_over_a_road() {
        let level = level_from_ground(&scene(0.9, -1.6)).unwrap();
        assert!((level.roll_deg - 0.9).abs() < 0.02, "{level:?}");
        assert!((level.pitch_deg + 1.6).abs() < 0.02, "{level:?}");
        assert!((level.above_ground_m - 3.0).abs() < 0.02, "{level:?}");
        assert!(level.sigma_deg < 0.05, "{level:?}");
        // Levelled, the ground's normal is the z axis.
        let n = level.rotation() * level.normal();
        assert!((n.z - 1.0).abs() < 1e-12);
    }

    /// A sensor tilted (roll 0.8°, pitch −1.2°) 2 m over ground `z(x, y)`, sampled every
    /// metre out to 200 m: the tilt found's error, degrees, and the level.
    fn level_over(z: impl Fn(f64, f64) -> f64) -> (f64, Level) {
        let r = crate::pose::rotation_from_roll_pitch_yaw(
            0.8f64.to_radians(),
            -1.2f64.to_radians(),
            0.0,
        );
        let mut pts = Vec::new();
        for i in -200..200 {
            for j in -200..200 {
                let (x, y) = (f64::from(i) + 0.3, f64::from(j) + 0.6);
                if x.hypot(y) > 200.0 {
                    continue;
                }
                pts.push((r.transpose() * Vector3::new(x, y, z(x, y) - 2.0)).into());
            }
        }
        let level = level_from_ground(&pts).unwrap();
        let err = level
            .normal()
            .dot(&(r.transpose() * Vector3::z()))
            .clamp(-1.0, 1.0)
            .acos();
        (err.to_degrees(), level)
    }

    #[test]
    fn a_level_car_park_in_falling_terrain_is_levelled_by_its_near_ground() {
        // Level within 40 m; beyond, the terrain falls 3° to the east (autzen_trim's car park
        // was 2.5° off when the plane took the whole reach).
        let (err, level) = level_over(|x, _| -(x - 40.0).max(0.0) * 3f64.to_radians().tan());
        assert!(err < 0.1, "{err:.3}° off: {level:?}");
        assert!((level.above_ground_m - 2.0).abs() < 0.05, "{level:?}");
    }

    #[test]
    fn on_a_bank_the_sigma_covers_what_the_ground_cannot_tell() {
        // On a creek bank: 6° down to the east within 15 m of the sensor, 2° beyond.
        let (err, level) = level_over(|x, _| {
            let t = |d: f64| d.to_radians().tan();
            if x.abs() < 15.0 {
                -x * t(6.0)
            } else {
                -x.signum() * 15.0 * t(6.0) - (x - x.signum() * 15.0) * t(2.0)
            }
        });
        assert!(err > 0.5, "the bank is not level ground: {err:.3}°");
        assert!(
            err <= 2.0 * level.sigma_deg,
            "{err:.3}° off, σ {:.3}°",
            level.sigma_deg
        );
    }

    #[test]
    fn too_little_ground_says_so() {
        let err = level_from_ground(&[[5.0, 0.0, -3.0]; 10]).unwrap_err();
        assert!(matches!(err, LevelError::TooLittleGround { .. }), "{err}");
        assert!(level_from_ground(&[]).is_err());
        let junk = vec![[f64::NAN, 1.0, 2.0]; 100];
        assert!(level_from_ground(&junk).is_err());
    }

    #[test]
    fn a_slope_steeper_than_a_tilted_mount_is_refused() {
        // Everything on a 30° hillside: not the ground under a roadside sensor.
        let mut pts = Vec::new();
        for i in -60..60 {
            for j in -60..60 {
                let (x, y) = (f64::from(i) * 0.5, f64::from(j) * 0.5);
                pts.push([x, y, x * 30f64.to_radians().tan() - 3.0]);
            }
        }
        let err = level_from_ground(&pts).unwrap_err();
        assert!(matches!(err, LevelError::NoPlane { .. }), "{err}");
    }
}
