//! Snapping a picked point to what the operator meant: the point itself, the highest point
//! nearby, the axis of a pole, or the corner where two walls (or two kerb edges) meet. Works
//! on the points about the render origin, z up (the sensor's frame, so a tilted sensor leans
//! every pole and wall). Every result carries its horizontal and vertical one-sigma, which
//! include the systematic parts (range noise, the beam spacing at range, a thin post's
//! set-back, the ground height), not only the fit's statistical spread.

use nalgebra::{Matrix3, Vector3};

use crate::points::{PackedPoints, sensor_of};

/// The height a corner snap reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CornerHeight {
    /// The ground at the corner's foot: where a GNSS rover is held on a building corner.
    Ground,
    /// The height of the clicked point.
    Clicked,
    /// The top of the walls as the sensor sees them.
    Top,
}

/// What a picked point snaps to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SnapMode {
    /// The picked point itself.
    Nearest,
    /// The highest point within a small radius of the click.
    Highest,
    /// The axis of the vertical cylinder around the click, at the ground or clicked height.
    Pole {
        /// Snap to the pole's foot (the ground) rather than the clicked height.
        at_ground: bool,
    },
    /// Where two vertical planes meet (or two kerb edges, where there are no walls).
    Corner {
        /// Which height on the corner's edge.
        height: CornerHeight,
    },
}

impl SnapMode {
    /// Lower-case name for menus, e.g. "pole (at ground)".
    pub fn name(self) -> &'static str {
        match self {
            Self::Nearest => "nearest point",
            Self::Highest => "highest point",
            Self::Pole { at_ground: true } => "pole (at ground)",
            Self::Pole { at_ground: false } => "pole (clicked height)",
            Self::Corner {
                height: CornerHeight::Ground,
            } => "corner (at ground)",
            Self::Corner {
                height: CornerHeight::Clicked,
            } => "corner (clicked height)",
            Self::Corner {
                height: CornerHeight::Top,
            } => "corner (top of wall)",
        }
    }
}

/// Where a snap landed, and how sure it is.
#[derive(Clone, Debug, PartialEq)]
pub struct Snapped {
    /// The snapped position, m about the render origin.
    pub position: [f64; 3],
    /// One-sigma horizontal (radial) uncertainty of `position`, metres.
    pub spread_m: f64,
    /// One-sigma vertical uncertainty of `position`, metres.
    pub sigma_v_m: f64,
    /// Points the result was computed from.
    pub points_used: usize,
    /// Pole radius, metres, when a circle was fitted.
    pub radius_m: Option<f64>,
    /// How it was found, for the status line.
    pub how: String,
}

/// Why a snap found nothing to snap to.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum SnapError {
    /// Too few points around the click for the fit.
    #[error(
        "only {found} points within {radius_m} m of the click above the ground; a {what} needs at least {needed}"
    )]
    TooFewPoints {
        /// What was being fitted ("pole", "corner").
        what: &'static str,
        /// Points found.
        found: usize,
        /// Points needed.
        needed: usize,
        /// The search radius, m.
        radius_m: f64,
    },
    /// The points do not fit a vertical cylinder.
    #[error(
        "the points around the click are not a pole: {why}; try 'nearest point' or click the pole's middle"
    )]
    NotAPole {
        /// Why, as a sentence fragment.
        why: String,
    },
    /// The points do not fit two vertical planes.
    #[error("no corner here: {why}")]
    NotACorner {
        /// Why and what to do, as a sentence fragment.
        why: String,
    },
    /// Too few ground points at the pole's foot to give its height.
    #[error(
        "the ground around the pole is not in the cloud ({found} points within 1 m of its foot; the sensor may not see it, as under its own pole); snap at the clicked height instead"
    )]
    NoGround {
        /// Ground points found within 1 m of the foot.
        found: usize,
    },
}

/// One-sigma range noise of a spinning LiDAR (VLP-32C class), metres.
const RANGE_NOISE_M: f64 = 0.02;
/// Azimuth step between firings at 10 Hz (0.2°), radians: the beam spacing across a target.
const AZIMUTH_STEP_RAD: f64 = 0.0035;
/// How much a pole or wall leans per metre in the sensor's frame when its tilt is not
/// measured (2° of sensor tilt), for the sigma of an extrapolated height.
const UNKNOWN_LEAN: f64 = 0.035;

fn pos(points: &PackedPoints, i: usize) -> Vector3<f64> {
    let p = points.position(i);
    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
}

/// Indices of visible points within `radius` (horizontally) of `c`.
fn column(
    points: &PackedPoints,
    c: &Vector3<f64>,
    radius: f64,
    visible: &dyn Fn(u32) -> bool,
) -> Vec<usize> {
    if !(c.x.is_finite() && c.y.is_finite() && radius.is_finite()) {
        return Vec::new();
    }
    let mut found = points
        .grid()
        .within_xy(&points.points, c.x as f32, c.y as f32, radius as f32);
    found.retain(|&i| visible(points.attributes(i)));
    // Cell order is arbitrary; index order keeps results independent of the grid.
    found.sort_unstable();
    found
}

fn percentile(mut v: Vec<f64>, q: f64) -> Option<f64> {
    v.retain(|x| x.is_finite());
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    Some(v[((v.len() - 1) as f64 * q).round() as usize])
}

/// Ground height near `c`: a low percentile of the heights in a 2.5 m disc.
fn ground_height(points: &PackedPoints, c: &Vector3<f64>, visible: &dyn Fn(u32) -> bool) -> f64 {
    let zs: Vec<f64> = column(points, c, 2.5, visible)
        .into_iter()
        .map(|i| pos(points, i).z)
        .collect();
    percentile(zs, 0.05).unwrap_or(c.z)
}

/// The sensor that took point `i`, about the render origin.
fn sensor_at(points: &PackedPoints, i: usize) -> Option<Vector3<f64>> {
    points
        .sensors
        .get(sensor_of(points.attributes(i)))
        .map(|s| Vector3::new(f64::from(s[0]), f64::from(s[1]), f64::from(s[2])))
}

/// Snaps the point `picked` of `points` by `mode`, using only points whose attribute word
/// `visible` accepts.
pub fn snap(
    points: &PackedPoints,
    picked: usize,
    mode: SnapMode,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    if picked >= points.len() {
        return Err(SnapError::TooFewPoints {
            what: "snap",
            found: 0,
            needed: 1,
            radius_m: 0.0,
        });
    }
    let p = pos(points, picked);
    match mode {
        // A single return is off by its range noise.
        SnapMode::Nearest => Ok(Snapped {
            position: p.into(),
            spread_m: RANGE_NOISE_M,
            sigma_v_m: RANGE_NOISE_M,
            points_used: 1,
            radius_m: None,
            how: "the picked point".into(),
        }),
        SnapMode::Highest => {
            let around = column(points, &p, 0.3, visible);
            let top = around
                .iter()
                .copied()
                .max_by(|&a, &b| pos(points, a).z.total_cmp(&pos(points, b).z))
                .unwrap_or(picked);
            Ok(Snapped {
                position: pos(points, top).into(),
                spread_m: RANGE_NOISE_M,
                sigma_v_m: RANGE_NOISE_M,
                points_used: around.len().max(1),
                radius_m: None,
                how: format!("highest of {} points within 0.3 m", around.len().max(1)),
            })
        }
        SnapMode::Pole { at_ground } => pole(points, picked, at_ground, visible),
        SnapMode::Corner { height } => corner(points, picked, height, visible),
    }
}

/// Search radius around the click for a pole, metres (poles up to 0.5 m across).
const POLE_SEARCH_M: f64 = 0.8;
const MIN_POLE_POINTS: usize = 8;
/// Street furniture is no wider than this (radius, m); the sensor's ground ring or a sign
/// plate fits a circle of metres.
const MAX_POLE_RADIUS_M: f64 = 0.5;
/// Below this radius the points of a ring are too few and too close for a circle: the thin
/// post fit takes over.
const THIN_POST_M: f64 = 0.06;

/// A pole's axis as a line: centre (cx, cy) at height zm, leaning by (ax, ay) metres per
/// metre, with the covariance of (cx, ax) and of (cy, ay) to evaluate its sigma at a height.
#[derive(Clone, Copy, Debug)]
struct Axis {
    cx: f64,
    cy: f64,
    zm: f64,
    ax: f64,
    ay: f64,
    /// Variance of the centre (per axis) at zm, of the lean (per axis), and their covariance.
    var_c: f64,
    var_a: f64,
    cov_ca: f64,
}

impl Axis {
    fn at(&self, z: f64) -> [f64; 2] {
        [
            self.cx + self.ax * (z - self.zm),
            self.cy + self.ay * (z - self.zm),
        ]
    }

    /// Radial one-sigma of the axis at height z.
    fn sigma_at(&self, z: f64) -> f64 {
        let dz = z - self.zm;
        (2.0 * (self.var_c + 2.0 * dz * self.cov_ca + dz * dz * self.var_a))
            .max(0.0)
            .sqrt()
    }
}

/// What the pole fit found, before the height is chosen.
struct PoleFit {
    axis: Axis,
    /// Systematic horizontal sigma on top of the axis' own (set-back, beam spacing), m.
    sigma_sys: f64,
    radius: f64,
    used: usize,
    /// Lowest point of the pole seen, m.
    z_low: f64,
    /// Whether the axis' lean was measured (its own or the ground's), not assumed upright.
    lean_known: bool,
    /// The sensor that saw it.
    sensor: Option<Vector3<f64>>,
    how: String,
}

fn pole(
    points: &PackedPoints,
    picked: usize,
    at_ground: bool,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let p = pos(points, picked);
    let sensor = sensor_at(points, picked);
    // Heights levelled about the click with the ground's lean: a 2° tilt lifts the ground
    // 0.09 m across the 2.5 m looked at, enough to lift a ring of the sidewalk into the
    // band fitted.
    let ground_lean = ground_lean(points, sensor);
    let lean = ground_lean.unwrap_or((0.0, 0.0));
    let level = |q: &Vector3<f64>| q.z + lean.0 * (q.x - p.x) + lean.1 * (q.y - p.y);
    let ground = percentile(
        column(points, &p, 2.5, visible)
            .into_iter()
            .map(|i| level(&pos(points, i)))
            .collect(),
        0.05,
    )
    .unwrap_or(p.z);
    // Only what stands clear of the local ground (and a kerb on it): the sensor's ground
    // ring would otherwise make circles of metres.
    let floor = ground + 0.2;
    // The pole's lower part first: bare on street furniture (sign plates, arms and signal
    // heads hang higher), and a top-down click on a pole's top then fits the pole, not its
    // arm. Then the band around the click, for poles whose lower part is hidden.
    let mut bands = vec![(floor, floor + 4.0)];
    let (lo, hi) = ((p.z - 2.5).max(floor), p.z + 1.0);
    if hi > floor + 4.1 {
        bands.push((lo, hi));
    }
    let mut failure = None;
    let mut fit = None;
    for (lo, hi) in bands {
        match pole_in_band(points, &p, (lo, hi), sensor, lean, visible) {
            Ok(f) => {
                fit = Some(f);
                break;
            }
            Err(e) => failure = failure.or(Some(e)),
        }
    }
    let Some(mut fit) = fit else {
        return Err(failure.unwrap_or(SnapError::NotAPole {
            why: "no circle fits".into(),
        }));
    };
    // The pole's own lean, weighed with the ground's (which every pole shares).
    let own_lean = fit.axis.var_a < UNKNOWN_LEAN.powi(2) / 2.0 * 0.99;
    // An upright fit's zero lean is no measurement: the ground's alone then.
    let ((ax, ay), var_a) = match ground_lean {
        Some(g) if !own_lean => (g, GROUND_LEAN_SIGMA.powi(2)),
        _ => combine_lean((fit.axis.ax, fit.axis.ay), fit.axis.var_a, ground_lean),
    };
    fit.axis.ax = ax;
    fit.axis.ay = ay;
    fit.axis.var_a = var_a;
    fit.axis.cov_ca = 0.0;
    fit.lean_known = own_lean || ground_lean.is_some();
    let z = if at_ground {
        let foot = foot_height(points, &fit, visible)?;
        let xy = fit.axis.at(foot.z);
        let mut how = fit.how.clone();
        if fit.z_low - foot.z > 0.5 {
            how += &format!(
                "; its foot is hidden (lowest point seen {:.1} m up), the ground is taken from the surface around",
                fit.z_low - foot.z
            );
        }
        if foot.distance > 1.5 {
            how += &format!(
                "; the ground is taken {:.1} m away (check the height)",
                foot.distance
            );
        }
        // Between the pole's lowest return and the ground taken nothing is seen (a kerb's
        // face may stand there): the foot may lie anywhere in that gap, up to a kerb.
        let r = fit.radius + 0.03;
        let lowest_on_pole = column(points, &Vector3::new(xy[0], xy[1], 0.0), r + 0.1, visible)
            .into_iter()
            .map(|i| pos(points, i))
            .filter(|q| {
                let a = fit.axis.at(q.z);
                (q.x - a[0]).hypot(q.y - a[1]) <= r && q.z > foot.z + 0.02
            })
            .map(|q| q.z)
            .fold(fit.z_low, f64::min);
        let gap = lowest_on_pole - foot.z;
        let sigma_v = if gap > 0.05 {
            foot.sigma.hypot((gap / 2.0).min(0.08))
        } else {
            foot.sigma
        };
        return Ok(Snapped {
            position: [xy[0], xy[1], foot.z],
            spread_m: fit.axis.sigma_at(foot.z).hypot(fit.sigma_sys),
            sigma_v_m: sigma_v,
            points_used: fit.used,
            radius_m: Some(fit.radius),
            how,
        });
    } else {
        p.z
    };
    let xy = fit.axis.at(z);
    Ok(Snapped {
        position: [xy[0], xy[1], z],
        spread_m: fit.axis.sigma_at(z).hypot(fit.sigma_sys),
        sigma_v_m: RANGE_NOISE_M,
        points_used: fit.used,
        radius_m: Some(fit.radius),
        how: fit.how,
    })
}

/// The pole in the band lo..hi of the column around `p`: a circle where the pole is wide
/// enough, else the thin-post fit.
fn pole_in_band(
    points: &PackedPoints,
    p: &Vector3<f64>,
    (lo, hi): (f64, f64),
    sensor: Option<Vector3<f64>>,
    lean: (f64, f64),
    visible: &dyn Fn(u32) -> bool,
) -> Result<PoleFit, SnapError> {
    // The band is in heights levelled about the click (see `pole`).
    let level = |i: usize| {
        let q = pos(points, i);
        q.z + lean.0 * (q.x - p.x) + lean.1 * (q.y - p.y)
    };
    let gather = |c: &Vector3<f64>, radius: f64| -> Vec<usize> {
        column(points, c, radius, visible)
            .into_iter()
            .filter(|&i| (lo..=hi).contains(&level(i)))
            .collect()
    };
    let xy_of = |idx: &[usize]| -> Vec<[f64; 2]> {
        idx.iter()
            .map(|&i| {
                let q = pos(points, i);
                [q.x, q.y]
            })
            .collect()
    };
    let plausible = |c: &Circle| {
        (THIN_POST_M..=MAX_POLE_RADIUS_M).contains(&c.r)
            && c.sigma_centre < (0.5 * c.r).min(0.03)
            && (c.cx - p.x).hypot(c.cy - p.y) < POLE_SEARCH_M
    };
    let mut used = gather(p, POLE_SEARCH_M);
    if used.len() < MIN_POLE_POINTS {
        return Err(SnapError::TooFewPoints {
            what: "pole",
            found: used.len(),
            needed: MIN_POLE_POINTS,
            radius_m: POLE_SEARCH_M,
        });
    }
    let all = used.clone();
    // Close around the click first (a sign or a neighbour may sit within the wider radius).
    let near = gather(p, 0.4);
    let mut fit = (near.len() >= MIN_POLE_POINTS)
        .then(|| robust_circle(&xy_of(&near)))
        .flatten()
        .filter(|(c, _)| plausible(c));
    if fit.is_some() {
        used = near;
    } else {
        fit = robust_circle(&xy_of(&used)).filter(|(c, _)| plausible(c));
    }
    // Once the pole is found, look again around its axis, just wider than the pole, so
    // neighbours within the first search radius drop out.
    if let Some((c, _)) = fit {
        let again = gather(
            &Vector3::new(c.cx, c.cy, p.z),
            (c.r + 0.25).min(POLE_SEARCH_M),
        );
        if again.len() >= MIN_POLE_POINTS
            && let Some(f) = robust_circle(&xy_of(&again)).filter(|(c, _)| plausible(c))
        {
            fit = Some(f);
            used = again;
        }
    }
    let range = sensor.map_or(20.0, |s| (p.xy() - s.xy()).norm());
    // A circle on a sign's plate or a signal head, above the post that carries it: the
    // points near its axis reach well below what it fits.
    let fit = fit.filter(|(c, _)| {
        let near_axis = |q: &Vector3<f64>| (q.x - c.cx).hypot(q.y - c.cy) < c.r + 0.1;
        let on_it = |q: &Vector3<f64>| ((q.x - c.cx).hypot(q.y - c.cy) - c.r).abs() < 0.06;
        let low = |f: &dyn Fn(&Vector3<f64>) -> bool| {
            all.iter()
                .map(|&i| pos(points, i))
                .filter(|q| f(q))
                .map(|q| q.z)
                .fold(f64::INFINITY, f64::min)
        };
        // And a circle needs a few returns across the pole per ring to show its curve;
        // one or two per ring (a far post) fit any circle through a plate's edge.
        // Judged on the bare lower part, where a plate adds none.
        let mut rings: Vec<i64> = all
            .iter()
            .map(|&i| pos(points, i))
            .filter(|q| on_it(q) && q.z + lean.0 * (q.x - p.x) + lean.1 * (q.y - p.y) <= lo + 1.6)
            .map(|q| (q.z / 0.05).floor() as i64)
            .collect();
        let n = rings.len();
        rings.sort_unstable();
        rings.dedup();
        low(&on_it) <= low(&near_axis) + 0.3 && (n < 5 || n as f64 >= 2.0 * rings.len() as f64)
    });
    if let Some((c, n)) = fit {
        // The pole stands upright in the world, not in the sensor's frame (a sensor tilted
        // 2° leans every pole by 2°): the axis is fitted as a line with its covariance,
        // and evaluated at the height asked for.
        let q: Vec<Vector3<f64>> = used
            .iter()
            .map(|&i| pos(points, i))
            .filter(|q| ((q.x - c.cx).hypot(q.y - c.cy) - c.r).abs() < 0.06)
            .collect();
        let z_low = q.iter().map(|q| q.z).fold(f64::INFINITY, f64::min);
        let mut axis = leaning_axis(&q, &c).unwrap_or_else(|| upright(&q, &c));
        // How far the sensor-model centre lies from the circle's: on a real sensor a beam's
        // footprint (mixed returns at a pole's edges) or a shape that is no cylinder can
        // pull either, and the sigma must then cover the gap.
        let mut disagreement = 0.0;
        let mut c = c;
        if let Some(s) = sensor {
            // Levelled with the ground's lean where it is known (a short pole's own lean is
            // mostly noise), else the pole's own.
            let tilt = if lean != (0.0, 0.0) {
                lean
            } else {
                (axis.ax, axis.ay)
            };
            let sensor_index = sensor_of(points.attributes(used[0]));
            let passing = passing_rays(points, sensor_index, s, &axis, tilt, &q, visible);
            if let Some(r) = range_refine(&q, &passing, s, &axis, tilt, c.r) {
                disagreement = (r.cx - axis.cx).hypot(r.cy - axis.cy);
                axis.cx = r.cx;
                axis.cy = r.cy;
                axis.var_c = r.var_c;
                axis.cov_ca = 0.0;
                c.r = r.r;
            }
        }
        // Beam spacing across the pole: few rays per ring bias a circle on a far pole.
        let spacing = range * AZIMUTH_STEP_RAD;
        // The centre lies one radius behind the face: a radius the face's width across the
        // line of sight disagrees with moves it by as much.
        let width_term = sensor
            .and_then(|s| (Vector3::new(c.cx, c.cy, 0.0) - s).xy().try_normalize(1e-9))
            .and_then(|los| {
                let lateral: Vec<f64> = q
                    .iter()
                    .map(|p| (p.x - c.cx) * -los.y + (p.y - c.cy) * los.x)
                    .collect();
                let half = (percentile(lateral.clone(), 0.95)? - percentile(lateral, 0.05)?) / 2.0;
                Some(((c.r - half).abs() - spacing).max(0.0))
            })
            .unwrap_or(0.0);
        return Ok(PoleFit {
            axis,
            sigma_sys: 0.004_f64
                .hypot(0.1 * spacing)
                .hypot(0.05 * c.r)
                .hypot(width_term)
                .hypot(disagreement / 2.0),
            radius: c.r,
            used: n,
            z_low,
            lean_known: false,
            sensor,
            how: format!(
                "pole axis from a circle fit to {n} points: radius {:.3} m, RMS {:.3} m{}",
                c.r,
                c.rms,
                if disagreement > 0.03 {
                    format!(
                        "; the circle and the sensor's noise model put the axis {:.0} cm apart (not a clean cylinder?)",
                        disagreement * 100.0
                    )
                } else {
                    String::new()
                }
            ),
        });
    }
    // Thin posts carry too few points per ring for a circle. Their lower 1.6 m first: a
    // sign's plate (from 2 m up) is wider than the post and would pull the line.
    let lower: Vec<usize> = all
        .iter()
        .copied()
        .filter(|&i| level(i) <= lo + 1.6)
        .collect();
    thin_post(points, &lower, sensor, range)
        .or_else(|| thin_post(points, &all, sensor, range))
        .ok_or_else(|| SnapError::NotAPole {
        why: match robust_circle(&xy_of(&all)) {
            Some((c, _)) if c.r > MAX_POLE_RADIUS_M => format!(
                "the best circle has radius {:.2} m, far wider than a pole (a wall, a sign plate or the ground); click on the pole itself",
                c.r
            ),
            Some((c, _)) => format!(
                "the best circle has radius {:.2} m and centre uncertainty {:.2} m, and no thin post stands out",
                c.r, c.sigma_centre
            ),
            None => "no circle fits and no thin post stands out".into(),
        },
    })
}

/// The upright axis through a circle, with the lean unknown (its sigma grows with the
/// distance from the band's middle).
fn upright(q: &[Vector3<f64>], c: &Circle) -> Axis {
    let zm = q.iter().map(|p| p.z).sum::<f64>() / q.len().max(1) as f64;
    Axis {
        cx: c.cx,
        cy: c.cy,
        zm: if zm.is_finite() { zm } else { 0.0 },
        ax: 0.0,
        ay: 0.0,
        var_c: c.sigma_centre.powi(2) / 2.0,
        var_a: UNKNOWN_LEAN.powi(2) / 2.0,
        cov_ca: 0.0,
    }
}

/// Rays of the same sensor that went past the pole at the heights it was seen at (their
/// returns lie well behind it): its edges lie inside them. Horizontal unit directions from
/// the sensor, levelled like the pole's returns.
fn passing_rays(
    points: &PackedPoints,
    sensor_index: usize,
    s: Vector3<f64>,
    axis: &Axis,
    (ax, ay): (f64, f64),
    q: &[Vector3<f64>],
    visible: &dyn Fn(u32) -> bool,
) -> Vec<nalgebra::Vector2<f64>> {
    use nalgebra::Vector2;
    let c = Vector2::new(axis.cx, axis.cy) - s.xy();
    let range = c.norm();
    let Some(los) = c.try_normalize(1e-9) else {
        return Vec::new();
    };
    // The pole's returns: (across the line of sight, as the rays' directions give it, height).
    let hits: Vec<(f64, f64)> = q
        .iter()
        .filter_map(|p| {
            let u = (p.xy() - s.xy()).try_normalize(1e-9)?;
            Some((u.x * los.y - u.y * los.x, p.z))
        })
        .collect();
    // Within 0.6 m across the line of sight at the pole's distance.
    let window = 0.6 / range;
    points
        .points
        .iter()
        .filter(|p| visible(p[3].to_bits()) && sensor_of(p[3].to_bits()) == sensor_index)
        .filter_map(|p| {
            let d = Vector2::new(f64::from(p[0]) - s.x, f64::from(p[1]) - s.y);
            let rho = d.norm();
            if rho < range + 0.5 {
                return None;
            }
            let u = d / rho;
            if u.dot(&los) < 0.0 || (u.x * los.y - u.y * los.x).abs() > window {
                return None;
            }
            // The ray's height where it crosses the pole's distance; it bounds an edge only
            // beyond the pole's returns at that height (its own ring): a ring that grazes the
            // top passes over the middle and hits the sides.
            let slope = (f64::from(p[2]) - s.z) / rho;
            let z = s.z + slope * range;
            let lat = u.x * los.y - u.y * los.x;
            let tolerance = 0.03 + slope.abs() * 0.2;
            let ring = hits.iter().filter(|h| (h.1 - z).abs() < tolerance);
            let (lo, hi) = ring.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), h| {
                (a.min(h.0), b.max(h.0))
            });
            if !(lo <= hi && (lat > hi || lat < lo)) {
                return None;
            }
            (u * range - Vector2::new(ax, ay) * (z - axis.zm)).try_normalize(1e-9)
        })
        .collect()
}

/// A cylinder's centre and radius refined with the sensor's own noise model.
struct RangeFit {
    cx: f64,
    cy: f64,
    r: f64,
    /// Variance of the centre per axis, m².
    var_c: f64,
}

/// Refines a pole's centre (at the axis' mid-height `zm`) and radius the way the sensor
/// measures: a return's direction is exact and its range noisy (2 cm), so on a thin pole the
/// few returns at its edges say most about the radius, and a distance-to-circle fit, which
/// treats every error as across the surface, lets a short arc shrink (0.08 for 0.1 m) and
/// pulls the centre towards the sensor by as much. Over a grid of (offset across the line
/// of sight, radius), the depth along it is solved for; the result is the posterior mean
/// under flat priors, with no return allowed outside the cylinder, and its covariance.
/// None when the grid cannot hold the answer (the circle fit stays).
fn range_refine(
    q: &[Vector3<f64>],
    passing: &[nalgebra::Vector2<f64>],
    s: Vector3<f64>,
    axis: &Axis,
    (ax, ay): (f64, f64),
    r0: f64,
) -> Option<RangeFit> {
    use nalgebra::Vector2;
    // At most 100 returns: the grid costs their number.
    let step = q.len().div_ceil(100).max(1);
    let rays: Vec<(Vector2<f64>, f64)> = q
        .iter()
        .step_by(step)
        .filter_map(|p| {
            let lev = Vector2::new(p.x - ax * (p.z - axis.zm), p.y - ay * (p.z - axis.zm));
            let d = lev - s.xy();
            let rho = d.norm();
            (rho > 0.3).then(|| (d / rho, rho))
        })
        .collect();
    let n = rays.len();
    if n < 5 {
        return None;
    }
    let c0 = Vector2::new(axis.cx, axis.cy) - s.xy();
    let los = c0.try_normalize(1e-9)?;
    let perp = Vector2::new(-los.y, los.x);
    let cross = |a: &Vector2<f64>, b: &Vector2<f64>| a.x * b.y - a.y * b.x;
    // Depth along the line of sight for a lateral offset and radius, and the misfit: range
    // residuals, plus returns outside the cylinder (allowed 3 mm).
    let solve = |cl: f64, r: f64, sigma: f64| -> (f64, f64, f64) {
        let mut cd = 0.0;
        let mut ss = 0.0;
        let mut outside = 0.0;
        // Two updates of the depth, the misfit taken at the last one.
        for pass in 0..3 {
            let c = c0 + perp * cl + los * cd;
            let (mut sum, mut w) = (0.0, 0.0);
            ss = 0.0;
            outside = 0.0;
            for (u, rho) in &rays {
                let l = cross(&c, u);
                let behind = (r * r - l * l).max(0.0).sqrt();
                let along = c.dot(u);
                let res = rho - (along - behind);
                let k = los.dot(u);
                sum += res * k;
                w += k * k;
                ss += res * res;
                let e = (l.abs() - r).max(0.0);
                outside += e * e;
            }
            for u in passing {
                let e = (r - cross(&c, u).abs()).max(0.0);
                outside += e * e;
            }
            if pass < 2 {
                cd += sum / w;
            }
        }
        (cd, ss, ss / (sigma * sigma) + outside / 0.003_f64.powi(2))
    };
    // Cells (offset, radius, depth, squared residuals, misfit), 41 × 41 about a centre.
    type Cell = (f64, f64, f64, f64, f64);
    const CELLS: usize = 41;
    let grid = |centre: (f64, f64), cell: f64, sigma: f64| -> Vec<Cell> {
        let half = cell * (CELLS / 2) as f64;
        let mut out = Vec::with_capacity(CELLS * CELLS);
        for i in 0..CELLS {
            let cl = centre.0 - half + i as f64 * cell;
            for j in 0..CELLS {
                let r = centre.1 - half + j as f64 * cell;
                if (0.01..=MAX_POLE_RADIUS_M).contains(&r) {
                    let (cd, ss, chi2) = solve(cl, r, sigma);
                    out.push((cl, r, cd, ss, chi2));
                }
            }
        }
        out
    };
    let best = |g: &[Cell]| g.iter().copied().min_by(|a, b| a.4.total_cmp(&b.4));
    let on_edge = |c: &Cell, centre: (f64, f64), cell: f64| {
        let half = cell * (CELLS / 2) as f64 - cell / 2.0;
        (c.0 - centre.0).abs() > half || (c.1 - centre.1).abs() > half
    };
    // The answer on a coarse grid (2.5 mm, ±5 cm) with the nominal noise, moved once if it
    // lies on the grid's edge; then the posterior with the noise its residuals show, on a
    // 1 mm grid about it, or the coarse one where that would cut the posterior off.
    const COARSE: f64 = 0.0025;
    let mut centre = (0.0, r0);
    let mut m = best(&grid(centre, COARSE, RANGE_NOISE_M))?;
    if on_edge(&m, centre, COARSE) {
        centre = (m.0, m.1);
        m = best(&grid(centre, COARSE, RANGE_NOISE_M))?;
        if on_edge(&m, centre, COARSE) {
            return None;
        }
    }
    let sigma = (m.3 / (n as f64 - 3.0).max(1.0)).sqrt().clamp(0.005, 0.05);
    // (weight, offset, depth, radius) per cell, and the share of the weight on the edge.
    type Weighted = (Vec<(f64, f64, f64, f64)>, f64);
    let posterior = |cell: f64| -> Option<Weighted> {
        let g = grid((m.0, m.1), cell, sigma);
        let chi_min = best(&g)?.4;
        let weighted: Vec<(f64, f64, f64, f64)> = g
            .iter()
            .map(|&(cl, r, cd, _, chi2)| ((-(chi2 - chi_min) / 2.0).exp(), cl, cd, r))
            .collect();
        let total: f64 = weighted.iter().map(|w| w.0).sum();
        let edge: f64 = g
            .iter()
            .zip(&weighted)
            .filter(|(c, _)| on_edge(c, (m.0, m.1), cell))
            .map(|(_, w)| w.0)
            .sum();
        Some((weighted, edge / total))
    };
    let (mut weighted, cut) = posterior(0.001)?;
    let mut cell = 0.001;
    if cut.is_nan() || cut >= 1e-3 {
        (weighted, _) = posterior(COARSE)?;
        cell = COARSE;
    }
    let (mut w_sum, mut ml, mut md, mut mr) = (0.0, 0.0, 0.0, 0.0);
    for &(w, cl, cd, r) in &weighted {
        w_sum += w;
        ml += w * cl;
        md += w * cd;
        mr += w * r;
    }
    if w_sum.is_nan() || w_sum <= 0.0 {
        return None;
    }
    let (ml, md, mr) = (ml / w_sum, md / w_sum, mr / w_sum);
    let (mut vl, mut vd) = (0.0, 0.0);
    for &(w, cl, cd, _) in &weighted {
        vl += w * (cl - ml).powi(2);
        vd += w * (cd - md).powi(2);
    }
    // The depth's own spread for a given offset and radius: the ranges' noise averaged.
    let vd = vd / w_sum + sigma * sigma / n as f64;
    let vl = vl / w_sum + cell * cell / 12.0;
    let c = s.xy() + c0 + perp * ml + los * md;
    (c.x.is_finite() && c.y.is_finite() && mr.is_finite()).then_some(RangeFit {
        cx: c.x,
        cy: c.y,
        r: mr,
        var_c: (vl + vd) / 2.0,
    })
}

/// Fits a leaning cylinder of one radius to the pole's points (Gauss-Newton on the centre at
/// mid-height, the lean and the radius), starting from the upright circle. None when the
/// band is too short to tell a lean, or the lean is not a pole's (over 6°).
fn leaning_axis(q: &[Vector3<f64>], c: &Circle) -> Option<Axis> {
    let (zmin, zmax) = q
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.z), b.max(p.z))
        });
    if zmax - zmin < 0.5 || q.len() < 2 * MIN_POLE_POINTS {
        return None;
    }
    let zm = q.iter().map(|p| p.z).sum::<f64>() / q.len() as f64;
    let mut x = nalgebra::SVector::<f64, 5>::new(c.cx, c.cy, 0.0, 0.0, c.r);
    let mut jtj = nalgebra::SMatrix::<f64, 5, 5>::zeros();
    let mut ss = 0.0;
    for _ in 0..12 {
        jtj = nalgebra::SMatrix::<f64, 5, 5>::zeros();
        let mut jtr = nalgebra::SVector::<f64, 5>::zeros();
        ss = 0.0;
        for p in q {
            let dz = p.z - zm;
            let (ex, ey) = (p.x - x[0] - x[2] * dz, p.y - x[1] - x[3] * dz);
            let d = ex.hypot(ey).max(1e-9);
            let (ux, uy) = (ex / d, ey / d);
            let j = nalgebra::SVector::<f64, 5>::new(-ux, -uy, -ux * dz, -uy * dz, -1.0);
            let r = d - x[4];
            jtj += j * j.transpose();
            jtr += j * r;
            ss += r * r;
        }
        let step = jtj.lu().solve(&(-jtr))?;
        x += step;
        if step.norm() < 1e-7 {
            break;
        }
    }
    let lean = x[2].hypot(x[3]);
    if !(lean < 0.1
        && (0.01..=MAX_POLE_RADIUS_M).contains(&x[4])
        && x.iter().all(|v| v.is_finite()))
    {
        return None;
    }
    let s2 = ss / (q.len() as f64 - 5.0).max(1.0);
    let cov = jtj.try_inverse()? * s2;
    Some(Axis {
        cx: x[0],
        cy: x[1],
        zm,
        ax: x[2],
        ay: x[3],
        var_c: (cov[(0, 0)] + cov[(1, 1)]) / 2.0,
        var_a: (cov[(2, 2)] + cov[(3, 3)]) / 2.0,
        cov_ca: (cov[(0, 2)] + cov[(1, 3)]) / 2.0,
    })
}

/// The ground under a pole or corner: its height, one-sigma and how far from the axis it
/// was taken.
struct Foot {
    z: f64,
    sigma: f64,
    distance: f64,
}

/// Height of the ground at a pole's foot: the ground points nearest the pole (the surface it
/// stands on, not the road beyond a kerb), their median, tilted back to the axis with the
/// pole's lean (the ground is level where the pole is upright). None of the pole's own
/// points count, so a pole whose foot the sensor cannot see takes the ground from the
/// surface around (and says so) rather than a height half-way up.
fn foot_height(
    points: &PackedPoints,
    fit: &PoleFit,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Foot, SnapError> {
    let clear = fit.radius + 0.05;
    let keep = |q: &Vector3<f64>| {
        let a = fit.axis.at(q.z);
        (q.x - a[0]).hypot(q.y - a[1]) > clear
    };
    ground_at(
        points,
        |z| fit.axis.at(z),
        &keep,
        fit.z_low,
        fit.lean_known.then_some((fit.axis.ax, fit.axis.ay)),
        fit.sensor,
        visible,
    )
    .ok_or_else(|| {
        let c = fit.axis.at(fit.z_low);
        let found = column(
            points,
            &Vector3::new(c[0], c[1], 0.0),
            fit.radius + 1.0,
            visible,
        )
        .into_iter()
        .filter(|&i| pos(points, i).z < fit.z_low)
        .count();
        SnapError::NoGround { found }
    })
}

/// The ground next to a vertical thing whose axis (or edge) at height z is `axis(z)` and
/// whose lowest seen point is at `z_low`, from the points `keep` accepts (not the thing's
/// own): the surface nearest the axis (not the road beyond a kerb, not a cabinet top or a
/// car roof), the median of its nearest returns, tilted back to the axis with `lean`.
fn ground_at(
    points: &PackedPoints,
    axis: impl Fn(f64) -> [f64; 2],
    keep: &dyn Fn(&Vector3<f64>) -> bool,
    z_low: f64,
    lean: Option<(f64, f64)>,
    sensor: Option<Vector3<f64>>,
    visible: &dyn Fn(u32) -> bool,
) -> Option<Foot> {
    let a = axis(z_low);
    let c = Vector3::new(a[0], a[1], 0.0);
    // (horizontal offset from the axis, height) of everything around but the thing itself,
    // tilted back to the axis first: the ground is square to an upright pole, and a 2° tilt
    // over the 6 m looked at is 0.2 m, more than a kerb.
    let around: Vec<(f64, f64, f64)> = column(points, &c, 6.0, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .filter(|q| q.z < z_low + 0.1 && keep(q))
        .map(|q| {
            let (dx, dy) = (q.x - c.x, q.y - c.y);
            (dx, dy, lean.map_or(q.z, |(ax, ay)| q.z + ax * dx + ay * dy))
        })
        .collect();
    if around.len() < 6 {
        return None;
    }
    // The lowest surface around (a low percentile, not the minimum: a stray return below
    // the ground) and what lies up to a kerb or two above it.
    let lowest = percentile(around.iter().map(|a| a.2).collect(), 0.02)?;
    let low: Vec<&(f64, f64, f64)> = around.iter().filter(|a| a.2 < lowest + 0.35).collect();
    // A return with a higher surface just beyond it along the ray is the foot of a step
    // (a kerb's face seen from the road, the road before it), not what stands behind it.
    let los = sensor.and_then(|s| (c.xy() - s.xy()).try_normalize(1e-9));
    let before_step = |a: &(f64, f64, f64)| {
        let Some(l) = los else { return false };
        low.iter().any(|b| {
            let (dx, dy) = (b.0 - a.0, b.1 - a.1);
            let along = dx * l.x + dy * l.y;
            let across = (dy * l.x - dx * l.y).abs();
            (0.02..3.0).contains(&along) && across < 0.3 && (0.05..0.3).contains(&(b.2 - a.2))
        })
    };
    let low_kept: Vec<(f64, f64, f64)> = low
        .iter()
        .filter(|a| a.0.hypot(a.1) > 3.0 || !before_step(a))
        .map(|&&a| a)
        .collect();
    let mut ground: Vec<(f64, f64)> = low_kept
        .iter()
        .map(|&(dx, dy, z)| (dx.hypot(dy), z))
        .collect();
    ground.sort_by(|a, b| a.0.total_cmp(&b.0));
    if ground.len() < 6 {
        return None;
    }
    // The level of the very nearest returns is the surface it stands on; of the next ones
    // only those on that level count (a kerb 0.15 m down stays out).
    // The level of the nearest returns that lie on a level surface: many returns around
    // share its height, where a kerb's face seen from the road spreads over the kerb's
    // height and would put the foot between road and sidewalk.
    let within: Vec<f64> = ground.iter().filter(|a| a.0 < 2.0).map(|a| a.1).collect();
    let support = |z: f64| within.iter().filter(|w| (*w - z).abs() < 0.02).count();
    let need = (within.len() / 6).max(4);
    let on_level: Vec<f64> = ground
        .iter()
        .map(|a| a.1)
        .filter(|&z| support(z) >= need)
        .take(3)
        .collect();
    let mut z0 = percentile(
        if on_level.is_empty() {
            ground.iter().take(3).map(|a| a.1).collect()
        } else {
            on_level
        },
        0.5,
    )?;
    // Street furniture stands on the raised side of a kerb: where the nearest returns are
    // the road and a kerb-high level shows within 2 m, that level is the one.
    let upper: Vec<f64> = ground
        .iter()
        .filter(|a| a.0 < 2.0 && (0.07..0.3).contains(&(a.1 - z0)) && a.1 < z_low + 0.03)
        .map(|a| a.1)
        .collect();
    let raised = upper.len() >= 3;
    if raised {
        z0 = percentile(upper, 0.5)?;
    }
    let nearest: Vec<(f64, f64)> = ground
        .iter()
        .copied()
        .filter(|a| (a.1 - z0).abs() < 0.07)
        .take(12)
        .collect();
    if nearest.is_empty() {
        return None;
    }
    let zs: Vec<f64> = nearest.iter().map(|a| a.1).collect();
    let mut z = percentile(zs.clone(), 0.5)?;
    let distance = nearest.iter().map(|a| a.0).sum::<f64>() / nearest.len() as f64;
    // Far rings only (a short post at range): the level's returns on both sides of the foot
    // give it by a plane between them, where the nearest ring alone carries the slope and
    // the tilt's error over its distance.
    let between = (distance > 1.0)
        .then(|| level_between(&low_kept, z, distance + 1.5))
        .flatten();
    if let Some((zp, _)) = between {
        z = zp;
    }
    let mad = percentile(zs.iter().map(|v| (v - z).abs()).collect(), 0.5).unwrap_or(0.0);
    // Range noise on the ground returns and their scatter; the surface in between (a slope
    // or the tilt's own sigma, a few cm per metre), and beyond a metre the nearest ground
    // seen may be the other side of a kerb.
    let tilt = if lean.is_some() {
        GROUND_LEAN_SIGMA
    } else {
        UNKNOWN_LEAN
    };
    let kerb = if distance > 1.0 {
        0.08
    } else if raised {
        0.03
    } else {
        0.0
    };
    let sigma = match between {
        // The plane's own sigma, and a surface that bends between the rings (1 cm a metre).
        Some((_, sigma_plane)) => (RANGE_NOISE_M / 4.0)
            .hypot(sigma_plane)
            .hypot(0.01 * distance)
            .hypot(kerb / 2.0),
        None => (RANGE_NOISE_M / 2.0)
            .hypot(1.4826 * mad / (nearest.len() as f64).sqrt())
            .hypot(tilt * distance)
            .hypot(kerb),
    };
    Some(Foot { z, sigma, distance })
}

/// The height at the axis (0, 0) of a plane through the returns of one level (within 7 cm
/// of `z0`, `reach` m around) when they lie on both sides of it, with its sigma: an
/// interpolation, not a reach outward. None when they lie to one side or are too few.
fn level_between(around: &[(f64, f64, f64)], z0: f64, reach: f64) -> Option<(f64, f64)> {
    let on: Vec<&(f64, f64, f64)> = around
        .iter()
        .filter(|a| (a.2 - z0).abs() < 0.07 && a.0.hypot(a.1) < reach)
        .collect();
    if on.len() < 8 {
        return None;
    }
    // On both sides: some of them lie well behind the axis, seen from their mean.
    let n = on.len() as f64;
    let (mx, my) = (
        on.iter().map(|a| a.0).sum::<f64>() / n,
        on.iter().map(|a| a.1).sum::<f64>() / n,
    );
    let dir = nalgebra::Vector2::new(mx, my).try_normalize(1e-6)?;
    let behind = on
        .iter()
        .filter(|a| a.0 * dir.x + a.1 * dir.y < -0.5)
        .count();
    if behind < 3 {
        return None;
    }
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for a in &on {
        let row = Vector3::new(1.0, a.0, a.1);
        ata += row * row.transpose();
        atb += row * a.2;
    }
    let k = ata.lu().solve(&atb)?;
    let ss: f64 = on
        .iter()
        .map(|a| (a.2 - k.x - k.y * a.0 - k.z * a.1).powi(2))
        .sum();
    let s2 = ss / (n - 3.0).max(1.0);
    let var0 = ata.try_inverse()?[(0, 0)] * s2;
    // A plane that tilts more than a ramp's 10% is two surfaces, not one.
    (k.y.hypot(k.z) < 0.1 && k.x.is_finite()).then(|| (k.x, var0.max(0.0).sqrt()))
}

/// One-sigma of the lean taken from the ground plane (roads slope by a percent or two), m/m.
const GROUND_LEAN_SIGMA: f64 = 0.02;

/// The lean of an upright pole in the sensor's frame, (ax, ay) metres per metre, from the
/// ground plane around the sensor (the largest level surface within 4–25 m): a tilted sensor
/// leans every pole and wall alike, and a pole's own few points tell it poorly.
fn ground_lean(points: &PackedPoints, sensor: Option<Vector3<f64>>) -> Option<(f64, f64)> {
    let s = sensor?;
    let cand: Vec<Vector3<f64>> = points
        .points
        .iter()
        .map(|p| Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2])))
        .filter(|q| {
            let d = (q.xy() - s.xy()).norm();
            (4.0..25.0).contains(&d) && q.z < s.z - 1.0
        })
        .collect();
    if cand.len() < 50 {
        return None;
    }
    let step = cand.len().div_ceil(3000);
    let q: Vec<Vector3<f64>> = cand.into_iter().step_by(step).collect();
    let mut rng = 0x2f8b_5c3a_71d4_e069u64;
    let mut best: Option<(usize, Vector3<f64>, Vector3<f64>)> = None;
    for _ in 0..200 {
        let pick = |rng: &mut u64| q[(next(rng) % q.len() as u64) as usize];
        let (a, b, c) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
        let Some(n) = (b - a).cross(&(c - a)).try_normalize(1e-9) else {
            continue;
        };
        if n.z.abs() < 0.985 {
            continue; // steeper than 10°: not the ground
        }
        let count = q.iter().filter(|p| (*p - a).dot(&n).abs() < 0.03).count();
        if best.as_ref().is_none_or(|(m, _, _)| count > *m) {
            best = Some((count, a, n));
        }
    }
    let (count, a, n) = best?;
    if count < 30 {
        return None;
    }
    // Least squares z = k + b x + c y on the inliers.
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    for p in q.iter().filter(|p| (*p - a).dot(&n).abs() < 0.03) {
        let row = Vector3::new(1.0, p.x - s.x, p.y - s.y);
        ata += row * row.transpose();
        atb += row * p.z;
    }
    let k = ata.lu().solve(&atb)?;
    let (ax, ay) = (-k.y, -k.z);
    (ax.hypot(ay) < 0.1 && ax.is_finite() && ay.is_finite()).then_some((ax, ay))
}

/// Combines an object's own lean (with its variance per axis) with the ground's: the
/// weighted mean and its variance.
fn combine_lean(own: (f64, f64), var_own: f64, ground: Option<(f64, f64)>) -> ((f64, f64), f64) {
    match ground {
        Some(g) => {
            let (wo, wg) = (1.0 / var_own.max(1e-12), 1.0 / GROUND_LEAN_SIGMA.powi(2));
            let w = wo + wg;
            (
                ((own.0 * wo + g.0 * wg) / w, (own.1 * wo + g.1 * wg) / w),
                1.0 / w,
            )
        }
        None => (own, var_own),
    }
}

/// Fit, drop what is far off the circle (signs, arms, a passer-by), refit until the kept
/// set settles. Returns the circle and how many points it kept.
fn robust_circle(xy: &[[f64; 2]]) -> Option<(Circle, usize)> {
    // Seeded RANSAC over pole-sized circles picks the points of one pole among signs and
    // neighbours; least squares on those, trimmed until the kept set settles.
    let inliers = ransac_circle_inliers(xy).unwrap_or_else(|| xy.to_vec());
    let mut c = fit_circle(&inliers)?;
    let mut kept_n = inliers.len();
    for _ in 0..6 {
        let r: Vec<f64> = xy.iter().map(|q| c.residual(q).abs()).collect();
        let cut = (2.5 * percentile(r, 0.5).unwrap_or(0.0) * 1.4826).clamp(0.025, 0.06);
        let kept: Vec<[f64; 2]> = xy
            .iter()
            .copied()
            .filter(|q| c.residual(q).abs() <= cut)
            .collect();
        if kept.len() < MIN_POLE_POINTS || kept.len() == kept_n {
            break;
        }
        kept_n = kept.len();
        c = fit_circle(&kept)?;
    }
    Some((c, kept_n))
}

const CIRCLE_TOLERANCE_M: f64 = 0.03;

fn ransac_circle_inliers(xy: &[[f64; 2]]) -> Option<Vec<[f64; 2]>> {
    if xy.len() < MIN_POLE_POINTS {
        return None;
    }
    let mut rng = 0x2545_f491_4f6c_dd1du64;
    let mut best: Option<(usize, Circle)> = None;
    for _ in 0..400 {
        let pick = |rng: &mut u64| xy[(next(rng) % xy.len() as u64) as usize];
        let (a, b, c) = (pick(&mut rng), pick(&mut rng), pick(&mut rng));
        let Some(circle) = fit_circle(&[a, b, c]) else {
            continue;
        };
        if !(0.015..=0.5).contains(&circle.r) {
            continue;
        }
        let n = xy
            .iter()
            .filter(|q| circle.residual(q).abs() <= CIRCLE_TOLERANCE_M)
            .count();
        if best.as_ref().is_none_or(|(m, _)| n > *m) {
            best = Some((n, circle));
        }
    }
    let (n, circle) = best?;
    (n >= MIN_POLE_POINTS).then(|| {
        xy.iter()
            .copied()
            .filter(|q| circle.residual(q).abs() <= CIRCLE_TOLERANCE_M)
            .collect()
    })
}

/// A thin post (a sign post, 5–12 cm across): the points within a few cm of a leaning
/// vertical line, found as the column holding the most of them (the plate of a sign, the
/// ground, a neighbour lie aside), moved away from the sensor by the mean depth of a
/// cylinder's visible face (π/4 of its radius, the radius from the points' spread across
/// the line of sight).
fn thin_post(
    points: &PackedPoints,
    used: &[usize],
    sensor: Option<Vector3<f64>>,
    range: f64,
) -> Option<PoleFit> {
    const HALF: f64 = 0.08;
    let sensor = sensor?;
    let q: Vec<Vector3<f64>> = used.iter().map(|&i| pos(points, i)).collect();
    if q.len() < MIN_POLE_POINTS {
        return None;
    }
    // The densest column: every point (up to 400 of them) tried as its centre.
    let step = q.len().div_ceil(400);
    let count = |c: &Vector3<f64>| {
        q.iter()
            .filter(|p| (p.xy() - c.xy()).norm() <= HALF)
            .count()
    };
    let seed = q.iter().step_by(step).max_by_key(|c| count(c))?;
    // Line x = cx + ax (z - zm), y likewise, refitted to the points near it (a leaning post
    // drifts out of an upright column).
    let mut line = (seed.x, seed.y, 0.0, 0.0, seed.z);
    let mut members: Vec<Vector3<f64>> = Vec::new();
    for _ in 0..4 {
        let at = |z: f64| {
            Vector3::new(
                line.0 + line.2 * (z - line.4),
                line.1 + line.3 * (z - line.4),
                z,
            )
        };
        members = q
            .iter()
            .copied()
            .filter(|p| (p.xy() - at(p.z).xy()).norm() <= HALF)
            .collect();
        if members.len() < MIN_POLE_POINTS {
            return None;
        }
        line = fit_line_z(&members)?;
    }
    let n = members.len() as f64;
    let (zmin, zmax) = members
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.z), b.max(p.z))
        });
    // A post stands: the column must rise, not be a patch of ground or a plate's edge.
    if zmax - zmin < 0.3 {
        return None;
    }
    let centre = Vector3::new(line.0, line.1, line.4);
    let los = (centre - sensor).xy().try_normalize(1e-9)?;
    let across = nalgebra::Vector2::new(-los.y, los.x);
    let off = |p: &Vector3<f64>| {
        let c = nalgebra::Vector2::new(
            line.0 + line.2 * (p.z - line.4),
            line.1 + line.3 * (p.z - line.4),
        );
        p.xy() - c
    };
    let lateral: Vec<f64> = members.iter().map(|p| off(p).dot(&across)).collect();
    let depth: Vec<f64> = members.iter().map(|p| off(p).dot(&los)).collect();
    let sd = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let (sd_lat, sd_depth) = (sd(&lateral), sd(&depth));
    // Rays cross the post evenly, so the lateral offsets are uniform over ±r: sd = r/√3.
    let r = (3f64.sqrt() * sd_lat).clamp(0.015, THIN_POST_M + 0.02);
    // A wall or a car goes on beside the column at the same depth; a post stands alone
    // (the column itself is never wider than HALF, so its spread cannot say).
    let beside = |side: f64| {
        q.iter()
            .filter(|p| (zmin..=zmax).contains(&p.z))
            .filter(|p| {
                let o = off(p);
                let l = o.dot(&across) * side;
                l > HALF + 0.02 && l <= 4.0 * HALF && o.dot(&los).abs() < 0.2
            })
            .count() as f64
    };
    // (Either side: the click's neighbourhood may end beside the column.)
    if beside(1.0).max(beside(-1.0)) > n {
        return None;
    }
    let setback = r * std::f64::consts::FRAC_PI_4;
    let mut axis = Axis {
        cx: line.0 + los.x * setback,
        cy: line.1 + los.y * setback,
        zm: line.4,
        ax: line.2,
        ay: line.3,
        var_c: 0.0,
        var_a: 0.0,
        cov_ca: 0.0,
    };
    // The lean's sigma from the scatter about the line; the centre's from the scatter and
    // the set-back's: a quarter of it for the radius read from a few rays, plus half the
    // beam spacing that quantises the post's edges.
    let sz = (members.iter().map(|p| (p.z - line.4).powi(2)).sum::<f64>() / n).sqrt();
    let scatter = sd_lat.hypot(sd_depth) / 2f64.sqrt();
    axis.var_c = scatter.powi(2) / n;
    axis.var_a = if sz * sz > 0.05 {
        (scatter / (sz * n.sqrt())).powi(2)
    } else {
        UNKNOWN_LEAN.powi(2) / 2.0
    };
    let spacing = range * AZIMUTH_STEP_RAD;
    Some(PoleFit {
        axis,
        sigma_sys: (0.25 * setback).hypot(0.5 * spacing).hypot(0.005),
        radius: r,
        used: members.len(),
        z_low: zmin,
        lean_known: false,
        sensor: Some(sensor),
        how: format!(
            "thin post: {} points along a line, set back by π/4 of its radius {:.3} m",
            members.len(),
            r
        ),
    })
}

/// Least-squares line x = cx + ax (z - zm), y = cy + ay (z - zm): (cx, cy, ax, ay, zm).
fn fit_line_z(q: &[Vector3<f64>]) -> Option<(f64, f64, f64, f64, f64)> {
    let n = q.len() as f64;
    let m = q.iter().sum::<Vector3<f64>>() / n;
    let szz: f64 = q.iter().map(|p| (p.z - m.z).powi(2)).sum();
    // Too short to tell a lean: upright.
    let (ax, ay) = if szz / n > 0.05 {
        (
            q.iter().map(|p| (p.x - m.x) * (p.z - m.z)).sum::<f64>() / szz,
            q.iter().map(|p| (p.y - m.y) * (p.z - m.z)).sum::<f64>() / szz,
        )
    } else {
        (0.0, 0.0)
    };
    // A lean beyond a pole's (6°) is noise or clutter.
    let (ax, ay) = if ax.hypot(ay) < 0.1 {
        (ax, ay)
    } else {
        (0.0, 0.0)
    };
    m.iter()
        .all(|v| v.is_finite())
        .then_some((m.x, m.y, ax, ay, m.z))
}

#[derive(Clone, Copy, Debug)]
struct Circle {
    cx: f64,
    cy: f64,
    r: f64,
    rms: f64,
    sigma_centre: f64,
}

impl Circle {
    fn residual(&self, q: &[f64; 2]) -> f64 {
        (q[0] - self.cx).hypot(q[1] - self.cy) - self.r
    }
}

/// Geometric circle fit: algebraic (Kåsa) start, then Gauss-Newton on the distances.
fn fit_circle(xy: &[[f64; 2]]) -> Option<Circle> {
    let n = xy.len();
    if n < 3 {
        return None;
    }
    let (mx, my) = (
        xy.iter().map(|q| q[0]).sum::<f64>() / n as f64,
        xy.iter().map(|q| q[1]).sum::<f64>() / n as f64,
    );
    // Kåsa on centred coordinates: x² + y² + D x + E y + F = 0.
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for q in xy {
        let (x, y) = (q[0] - mx, q[1] - my);
        let row = Vector3::new(x, y, 1.0);
        a += row * row.transpose();
        b -= row * (x * x + y * y);
    }
    let s = a.lu().solve(&b)?;
    let (mut cx, mut cy) = (-s.x / 2.0, -s.y / 2.0);
    let mut r = (cx * cx + cy * cy - s.z).max(0.0).sqrt();
    let mut cov = Matrix3::identity();
    let mut rms = 0.0;
    for _ in 0..30 {
        let mut jtj = Matrix3::zeros();
        let mut jtr = Vector3::zeros();
        let mut ss = 0.0;
        for q in xy {
            let (dx, dy) = (q[0] - mx - cx, q[1] - my - cy);
            let d = dx.hypot(dy).max(1e-12);
            let res = d - r;
            let j = Vector3::new(-dx / d, -dy / d, -1.0);
            jtj += j * j.transpose();
            jtr += j * res;
            ss += res * res;
        }
        rms = (ss / n as f64).sqrt();
        cov = jtj.try_inverse()?;
        let step = -(cov * jtr);
        cx += step.x;
        cy += step.y;
        r += step.z;
        if step.norm() < 1e-10 {
            break;
        }
    }
    let dof = (n as f64 - 3.0).max(1.0);
    let s2 = rms * rms * n as f64 / dof;
    let sigma_centre = ((cov[(0, 0)] + cov[(1, 1)]) * s2).sqrt();
    (r.is_finite() && cx.is_finite() && cy.is_finite()).then_some(Circle {
        cx: cx + mx,
        cy: cy + my,
        r: r.abs(),
        rms,
        sigma_centre,
    })
}

const CORNER_SEARCH_M: f64 = 1.5;
const MIN_WALL_POINTS: usize = 12;
const PLANE_TOLERANCE_M: f64 = 0.04;

/// A vertical (within a few degrees) wall: the offset e of a point from it, along the
/// horizontal normal n, is a + b s + c z about the centroid m (s along the wall, t its
/// direction), with the covariance of (a, b, c).
#[derive(Clone, Copy, Debug)]
struct Wall {
    m: Vector3<f64>,
    n: nalgebra::Vector2<f64>,
    t: nalgebra::Vector2<f64>,
    abc: Vector3<f64>,
    cov: Matrix3<f64>,
    inliers: usize,
    /// Extent of the inliers along the wall (s) and in height, about m.
    s_range: (f64, f64),
    z_max: f64,
}

impl Wall {
    fn offset(&self, p: &Vector3<f64>) -> f64 {
        let d = p.xy() - self.m.xy();
        let (s, e, z) = (d.dot(&self.t), d.dot(&self.n), p.z - self.m.z);
        e - (self.abc.x + self.abc.y * s + self.abc.z * z)
    }

    /// The wall's line at height z as (normal, value): normal · xy = value.
    fn line_at(&self, z: f64) -> (nalgebra::Vector2<f64>, f64) {
        let k = self.n - self.t * self.abc.y;
        let v = k.dot(&self.m.xy()) + self.abc.x + self.abc.z * (z - self.m.z);
        (k, v)
    }

    /// Weighs the wall's own lean (c) with the ground's component across the wall.
    fn lean_with(&mut self, ground: Option<(f64, f64)>) {
        if let Some((ax, ay)) = ground {
            let g = ax * self.n.x + ay * self.n.y;
            let (wo, wg) = (
                1.0 / self.cov[(2, 2)].max(1e-12),
                1.0 / GROUND_LEAN_SIGMA.powi(2),
            );
            self.abc.z = (self.abc.z * wo + g * wg) / (wo + wg);
            let var = 1.0 / (wo + wg);
            for k in 0..2 {
                self.cov[(k, 2)] = 0.0;
                self.cov[(2, k)] = 0.0;
            }
            self.cov[(2, 2)] = var;
        }
    }

    /// One-sigma of the wall's offset at (s along it, height z).
    fn sigma_at(&self, xy: &nalgebra::Vector2<f64>, z: f64) -> f64 {
        let s = (xy - self.m.xy()).dot(&self.t);
        let v = Vector3::new(1.0, s, z - self.m.z);
        (v.dot(&(self.cov * v))).max(0.0).sqrt()
    }
}

/// Least squares for a wall through `q` whose rough normal is `n`.
fn fit_wall(q: &[Vector3<f64>], n: nalgebra::Vector2<f64>) -> Option<Wall> {
    let len = q.len() as f64;
    let m = q.iter().sum::<Vector3<f64>>() / len;
    let n = n.try_normalize(1e-12)?;
    let t = nalgebra::Vector2::new(-n.y, n.x);
    let mut ata = Matrix3::zeros();
    let mut atb = Vector3::zeros();
    let mut rows = Vec::with_capacity(q.len());
    for p in q {
        let d = p.xy() - m.xy();
        let row = Vector3::new(1.0, d.dot(&t), p.z - m.z);
        let e = d.dot(&n);
        ata += row * row.transpose();
        atb += row * e;
        rows.push((row, e));
    }
    let inv = ata.try_inverse()?;
    let abc = inv * atb;
    let ss: f64 = rows.iter().map(|(r, e)| (e - r.dot(&abc)).powi(2)).sum();
    let s2 = ss / (len - 3.0).max(1.0);
    let (mut s_lo, mut s_hi, mut z_max) = (f64::INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for (r, _) in &rows {
        s_lo = s_lo.min(r.y);
        s_hi = s_hi.max(r.y);
        z_max = z_max.max(r.z + m.z);
    }
    abc.iter().all(|v| v.is_finite()).then_some(Wall {
        m,
        n,
        t,
        abc,
        cov: inv * s2,
        inliers: q.len(),
        s_range: (s_lo, s_hi),
        z_max,
    })
}

/// The vertical plane with most points within the tolerance (seeded RANSAC on pairs of
/// points, the plane through them and up), refined by least squares with its lean.
fn ransac_wall(
    q: &[Vector3<f64>],
    rng: &mut u64,
    lean: Option<(f64, f64)>,
) -> Option<(Wall, Vec<Vector3<f64>>)> {
    if q.len() < MIN_WALL_POINTS {
        return None;
    }
    // Near the vertical plane through a with normal n, leaning as the ground says (within
    // 1 cm per metre of height), or by up to a 2° tilt when the ground is not known: a
    // looser test lets a diagonal through both faces of a small corner win.
    let near_plane = |p: &Vector3<f64>, a: &Vector3<f64>, n: &nalgebra::Vector2<f64>| {
        let dz = p.z - a.z;
        let (shift, slack) = lean.map_or((0.0, UNKNOWN_LEAN), |(ax, ay)| {
            ((ax * n.x + ay * n.y) * dz, 0.01)
        });
        ((p.xy() - a.xy()).dot(n) - shift).abs() <= PLANE_TOLERANCE_M + slack * dz.abs()
    };
    let mut best: Option<(usize, nalgebra::Vector2<f64>, Vector3<f64>)> = None;
    for _ in 0..300 {
        let a = q[(next(rng) % q.len() as u64) as usize];
        let b = q[(next(rng) % q.len() as u64) as usize];
        let d = (b - a).xy();
        if d.norm() < 0.1 {
            continue;
        }
        let n = nalgebra::Vector2::new(-d.y, d.x).normalize();
        let count = q.iter().filter(|p| near_plane(p, &a, &n)).count();
        if best.as_ref().is_none_or(|(m, _, _)| count > *m) {
            best = Some((count, n, a));
        }
    }
    let (_, n, a) = best?;
    let mut inl: Vec<Vector3<f64>> = q
        .iter()
        .copied()
        .filter(|p| near_plane(p, &a, &n))
        .collect();
    if inl.len() < MIN_WALL_POINTS {
        return None;
    }
    let mut wall = fit_wall(&inl, n)?;
    // Refit to the points near the leaning plane until they settle.
    for _ in 0..3 {
        let again: Vec<Vector3<f64>> = q
            .iter()
            .copied()
            .filter(|p| wall.offset(p).abs() <= PLANE_TOLERANCE_M)
            .collect();
        if again.len() < MIN_WALL_POINTS || again.len() == inl.len() {
            break;
        }
        inl = again;
        wall = fit_wall(&inl, wall.n)?;
    }
    Some((wall, inl))
}

fn corner(
    points: &PackedPoints,
    picked: usize,
    height: CornerHeight,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let p = pos(points, picked);
    let ground = ground_height(points, &p, visible);
    // The walls' whole visible height above the ground, not a band at the click: more points,
    // a lean to tell (a tilted sensor leans every wall), and a top-down click on a roof edge
    // still finds the walls below it.
    let (lo, hi) = (ground + 0.3, (p.z + 1.0).max(ground + 2.5));
    let q: Vec<Vector3<f64>> = column(points, &p, CORNER_SEARCH_M, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .filter(|q| (lo..=hi).contains(&q.z))
        .collect();
    // No walls: a kerb corner is a step in the ground.
    let no_walls = |why: String| {
        kerb_corner(points, picked, height, visible).map_err(|e| match e {
            SnapError::NotACorner { why: kerb } => SnapError::NotACorner {
                why: format!("{why}, and no kerb corner: {kerb}"),
            },
            e => e,
        })
    };
    if q.len() < 2 * MIN_WALL_POINTS {
        return no_walls(format!(
            "only {} points stand 0.3 m above the ground within {CORNER_SEARCH_M} m (no walls)",
            q.len()
        ));
    }
    let sensor = sensor_at(points, picked);
    let lean = ground_lean(points, sensor);
    let mut rng = 0x9e37_79b9_7f4a_7c15u64;
    // A wall runs on (0.4 m at least, a cabinet's face less what the other face's margin
    // takes): a pole, a post or a passer-by near the corner is narrower.
    let find_wall = |q: &[Vector3<f64>], rng: &mut u64| -> Option<(Wall, Vec<Vector3<f64>>)> {
        let mut q = q.to_vec();
        for _ in 0..3 {
            let (mut w, inl) = ransac_wall(&q, rng, lean)?;
            if w.s_range.1 - w.s_range.0 >= 0.4 {
                w.lean_with(lean);
                return Some((w, inl));
            }
            q.retain(|r| w.offset(r).abs() > 2.0 * PLANE_TOLERANCE_M);
        }
        None
    };
    let Some((first, in1)) = find_wall(&q, &mut rng) else {
        return no_walls("no straight wall 0.4 m long near the click".into());
    };
    let rest: Vec<Vector3<f64>> = q
        .iter()
        .copied()
        .filter(|r| first.offset(r).abs() > 2.0 * PLANE_TOLERANCE_M)
        .collect();
    let second = find_wall(&rest, &mut rng)
        .map(|w| w.0)
        .filter(|w| w.n.perp(&first.n).abs() >= 0.42);
    let Some(second) = second else {
        let around = Around {
            ground,
            sensor,
            lean,
        };
        return wall_end(points, &p, (&first, &in1), height, &around, visible);
    };
    let sin = first.n.perp(&second.n).abs();
    let z_at = |z: f64| -> Option<nalgebra::Vector2<f64>> {
        let (k1, v1) = first.line_at(z);
        let (k2, v2) = second.line_at(z);
        nalgebra::Matrix2::new(k1.x, k1.y, k2.x, k2.y)
            .lu()
            .solve(&nalgebra::Vector2::new(v1, v2))
    };
    let at_click = z_at(p.z).ok_or_else(|| SnapError::NotACorner {
        why: "the walls do not meet".into(),
    })?;
    if (at_click - p.xy()).norm() > 1.0 {
        return Err(SnapError::NotACorner {
            why: format!(
                "the walls meet {:.1} m from the click; click close to where the two walls meet",
                (at_click - p.xy()).norm()
            ),
        });
    }
    let edge = |z: f64| -> [f64; 2] { z_at(z).map_or([at_click.x, at_click.y], |c| [c.x, c.y]) };
    // The top: the highest returns on either wall near the edge, whatever the band.
    let top = column(points, &at_click.push(p.z), 0.5, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .filter(|q| first.offset(q).abs() < 0.05 || second.offset(q).abs() < 0.05)
        .map(|q| q.z)
        .fold(first.z_max.min(second.z_max), f64::max);
    let (z, sigma_v, what) = match height {
        CornerHeight::Clicked => (p.z, RANGE_NOISE_M, "at the clicked height"),
        // The highest returns on the walls: the sensor's top beam may stop short of the
        // roof, so one ring spacing (1.5° at range) below it is within the sigma.
        CornerHeight::Top => (
            top,
            RANGE_NOISE_M.hypot(0.026 * range_of(points, picked, &p) / 2.0),
            "at the top of the walls seen",
        ),
        CornerHeight::Ground => {
            let keep =
                |r: &Vector3<f64>| first.offset(r).abs() > 0.1 && second.offset(r).abs() > 0.1;
            let foot = ground_at(points, edge, &keep, lo, lean, sensor, visible)
                .ok_or(SnapError::NoGround { found: 0 })?;
            (foot.z, foot.sigma, "at the ground")
        }
    };
    let c = edge(z);
    let cv = nalgebra::Vector2::new(c[0], c[1]);
    // Each wall's offset sigma at the corner (its lean and direction extrapolated there) and
    // a floor for the range noise common to both walls.
    let spread = (first.sigma_at(&cv, z).hypot(second.sigma_at(&cv, z)) / sin)
        .hypot(0.006)
        .hypot(0.1 * range_of(points, picked, &p) * AZIMUTH_STEP_RAD);
    Ok(Snapped {
        position: [c[0], c[1], z],
        spread_m: spread,
        sigma_v_m: sigma_v,
        points_used: first.inliers + second.inliers,
        radius_m: None,
        how: format!(
            "corner of two walls {what} ({} and {} points, {:.0}° apart)",
            first.inliers,
            second.inliers,
            sin.asin().to_degrees()
        ),
    })
}

/// Horizontal distance of `p` from the sensor that took point `i` (20 m when unknown).
fn range_of(points: &PackedPoints, i: usize, p: &Vector3<f64>) -> f64 {
    sensor_at(points, i).map_or(20.0, |s| (p.xy() - s.xy()).norm())
}

/// What is known around a click: the ground height, the sensor, the ground's lean.
#[derive(Clone, Copy)]
struct Around {
    ground: f64,
    sensor: Option<Vector3<f64>>,
    lean: Option<(f64, f64)>,
}

/// One wall only (the other face turned away from the sensor): the wall's end nearest the
/// click, when it is clear (nothing in front of the wall beyond it that could hide more of
/// it) and the click is near it.
fn wall_end(
    points: &PackedPoints,
    p: &Vector3<f64>,
    (wall, inliers): (&Wall, &[Vector3<f64>]),
    height: CornerHeight,
    around: &Around,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let Around {
        ground,
        sensor,
        lean,
    } = *around;
    let advice = "only one wall is seen here (the other faces away from the sensor); click on the wall's end, pick the corner in the other sensor's capture, or use 'nearest point'";
    let s_click = (p.xy() - wall.m.xy()).dot(&wall.t);
    let (lo, hi) = wall.s_range;
    let (s_end, out) = if (s_click - lo).abs() < (s_click - hi).abs() {
        (lo, -1.0)
    } else {
        (hi, 1.0)
    };
    if (s_click - s_end).abs() > 0.6 {
        return Err(SnapError::NotACorner { why: advice.into() });
    }
    let Some(sensor) = sensor else {
        return Err(SnapError::NotACorner { why: advice.into() });
    };
    // Which side of the wall the sensor is on.
    let facing = (sensor.xy() - wall.m.xy()).dot(&wall.n).signum();
    let everything: Vec<Vector3<f64>> = column(points, p, 4.0, visible)
        .into_iter()
        .map(|i| pos(points, i))
        .collect();
    // The sensor looked past the end (returns beyond it, the ground at least): else the
    // data stop there (a cropped cloud, a gap), not the wall.
    let seen_past = everything.iter().any(|q| {
        let d = q.xy() - wall.m.xy();
        let s = (d.dot(&wall.t) - s_end) * out;
        (0.1..3.0).contains(&s) && d.dot(&wall.n).abs() < 3.0
    });
    if !seen_past {
        return Err(SnapError::NotACorner {
            why: format!("{advice} (nothing is seen beyond its end, so it may go on)"),
        });
    }
    let wider: Vec<Vector3<f64>> = everything
        .into_iter()
        .filter(|q| q.z > ground + 0.3 && (q.xy() - p.xy()).norm() < CORNER_SEARCH_M + 1.0)
        .collect();
    // The end of what was searched is not the wall's end: it must stop short of it.
    let runs_on = wider.iter().any(|q| {
        let s = (q.xy() - wall.m.xy()).dot(&wall.t);
        wall.offset(q).abs() <= 2.0 * PLANE_TOLERANCE_M && (s - s_end) * out > 0.15
    });
    if runs_on {
        return Err(SnapError::NotACorner {
            why: "one flat wall runs on past the click; click close to where two walls meet, or on a wall's end".into(),
        });
    }
    // Anything beyond the end, on the sensor's side and above the ground, could be hiding
    // the rest of the wall: then the end seen is not the corner.
    let blocked = wider.iter().any(|q| {
        let d = q.xy() - wall.m.xy();
        let (s, e) = (d.dot(&wall.t), d.dot(&wall.n) * facing);
        (s - s_end) * out > 0.05 && e > 0.15
    });
    if blocked {
        return Err(SnapError::NotACorner {
            why: format!("{advice} (something in front of it may hide its end)"),
        });
    }
    // Rays along the wall land `spacing` apart: the true end lies up to one spacing beyond
    // the last return of each ring, less with several rings and frames.
    let range = (p.xy() - sensor.xy()).norm();
    let los = (p.xy() - sensor.xy()).try_normalize(1e-9).unwrap_or(wall.n);
    let cos = los.dot(&wall.n).abs().max(0.1);
    let spacing = range * AZIMUTH_STEP_RAD / cos;
    let ends: Vec<&Vector3<f64>> = inliers
        .iter()
        .filter(|q| ((q.xy() - wall.m.xy()).dot(&wall.t) - s_end).abs() < spacing.max(0.05))
        .collect();
    let rings = ends.len().max(1) as f64;
    let s_corner = s_end + out * spacing / (rings + 1.0);
    // The edge leans with the sensor's tilt along the wall too (the plane fit tells only the
    // lean across it): the ground's lean, about the height of the end's returns.
    let z_ends = ends.iter().map(|q| q.z).sum::<f64>() / rings;
    let lean_t = lean.map_or(0.0, |(ax, ay)| ax * wall.t.x + ay * wall.t.y);
    let edge_at = |z: f64| -> nalgebra::Vector2<f64> {
        let (k, v) = wall.line_at(z);
        let base = wall.m.xy() + wall.t * (s_corner + lean_t * (z - z_ends));
        base + wall.n * ((v - k.dot(&base)) / k.dot(&wall.n).max(1e-6))
    };
    let (z, sigma_v) = match height {
        CornerHeight::Clicked => (p.z, RANGE_NOISE_M),
        CornerHeight::Top => (wall.z_max, RANGE_NOISE_M.hypot(0.026 * range / 2.0)),
        CornerHeight::Ground => {
            let keep = |r: &Vector3<f64>| wall.offset(r).abs() > 0.1;
            let at = |z: f64| {
                let e = edge_at(z);
                [e.x, e.y]
            };
            let foot = ground_at(points, at, &keep, ground + 0.3, lean, Some(sensor), visible)
                .ok_or(SnapError::NoGround { found: 0 })?;
            (foot.z, foot.sigma)
        }
    };
    let xy = edge_at(z);
    // Along the wall: the end's spacing and the edge's lean; across it: the wall's own
    // offset sigma.
    let lean_sigma = if lean.is_some() {
        GROUND_LEAN_SIGMA
    } else {
        UNKNOWN_LEAN
    };
    let along = (spacing / (rings + 1.0))
        .hypot(lean_sigma * (z - z_ends).abs())
        .hypot(0.01);
    let foot_sigma = sigma_v;
    Ok(Snapped {
        position: [xy.x, xy.y, z],
        spread_m: along.hypot(wall.sigma_at(&xy, z)).hypot(0.006),
        sigma_v_m: foot_sigma,
        points_used: wall.inliers,
        radius_m: None,
        how: format!(
            "end of the one wall seen ({} points; the other face is turned away): check it is the corner",
            wall.inliers
        ),
    })
}

/// A kerb corner: where the top edges of two kerb lines meet. The edges are found along
/// each ring, where consecutive returns step up by a kerb's height; two lines through them.
fn kerb_corner(
    points: &PackedPoints,
    picked: usize,
    height: CornerHeight,
    visible: &dyn Fn(u32) -> bool,
) -> Result<Snapped, SnapError> {
    let p = pos(points, picked);
    let Some(sensor) = sensor_at(points, picked) else {
        return Err(SnapError::NotACorner {
            why: "the sensor's position is unknown".into(),
        });
    };
    // Wider than for walls: the ground rings lie half a metre or more apart.
    let idx = column(points, &p, 2.0 * CORNER_SEARCH_M, visible);
    // (ring, azimuth, position) of the low points around the click.
    let mut rows: Vec<(u32, f64, Vector3<f64>)> = idx
        .iter()
        .map(|&i| (i, pos(points, i)))
        .filter(|(_, q)| (q.z - p.z).abs() < 0.4)
        .map(|(i, q)| {
            let ring = (points.attributes(i) >> 16) & 0xff;
            let d = q - sensor;
            (ring, d.y.atan2(d.x), q)
        })
        .collect();
    rows.sort_by(|a, b| a.0.cmp(&b.0).then(a.1.total_cmp(&b.1)));
    // Heights tilted back to level (the sensor's tilt is 0.1 m over 3 m, near a kerb's
    // height), then each return is road or raised side by the middle of the two levels.
    let lean = ground_lean(points, Some(sensor)).unwrap_or((0.0, 0.0));
    let level = |q: &Vector3<f64>| q.z + lean.0 * (q.x - p.x) + lean.1 * (q.y - p.y);
    let zs: Vec<f64> = rows.iter().map(|r| level(&r.2)).collect();
    let (lo, hi) = (
        percentile(zs.clone(), 0.05).unwrap_or(p.z),
        percentile(zs, 0.95).unwrap_or(p.z),
    );
    if !(0.08..=0.3).contains(&(hi - lo)) {
        return Err(SnapError::NotACorner {
            why: format!(
                "no kerb step near the click (the ground within {} m spans {:.2} m of height); click on the kerb's corner",
                2.0 * CORNER_SEARCH_M,
                hi - lo
            ),
        });
    }
    let mid = (lo + hi) / 2.0;
    // Top-edge points: where a ring passes from the road (or the kerb's face) to the raised
    // side; the raised side's trace is a circle about the sensor, and the edge crosses it
    // between the two azimuths.
    let mut edges: Vec<[f64; 2]> = Vec::new();
    for w in rows.windows(2) {
        let ((ra, aa, qa), (rb, ab, qb)) = (w[0], w[1]);
        if ra != rb || ra == crate::points::NO_RING || (ab - aa).abs() > 3.0 * AZIMUTH_STEP_RAD {
            continue;
        }
        let (up_a, up_b) = (level(&qa) > mid, level(&qb) > mid);
        if up_a != up_b {
            let top = if up_b { qb } else { qa };
            let r = (top.xy() - sensor.xy()).norm();
            let az = (aa + ab) / 2.0;
            edges.push([sensor.x + r * az.cos(), sensor.y + r * az.sin()]);
        }
    }
    // Each ring crosses each edge once (per frame): a few rings are all there is.
    const MIN_EDGE_POINTS: usize = 2;
    if edges.len() < 2 * MIN_EDGE_POINTS {
        return Err(SnapError::NotACorner {
            why: format!(
                "{} kerb edge returns near the click, a kerb corner needs {} (at {:.0} m the rings lie too far apart to show both kerb edges); pair a kerb corner nearer the sensor, or use 'nearest point' on the kerb top",
                edges.len(),
                2 * MIN_EDGE_POINTS,
                (p.xy() - sensor.xy()).norm()
            ),
        });
    }
    let mut rng = 0x5851_f42d_4c95_7f2du64;
    let first = ransac_line_n(&edges, &mut rng, MIN_EDGE_POINTS, 0.05).ok_or_else(|| {
        SnapError::NotACorner {
            why: "no straight kerb edge".into(),
        }
    })?;
    let rest: Vec<[f64; 2]> = edges
        .iter()
        .copied()
        .filter(|q| first.distance(q) > 0.1)
        .collect();
    let second = ransac_line_n(&rest, &mut rng, MIN_EDGE_POINTS, 0.05).ok_or_else(|| {
        SnapError::NotACorner {
            why: "only one kerb edge; click where two kerb lines meet".into(),
        }
    })?;
    let sin = (first.dir[0] * second.dir[1] - first.dir[1] * second.dir[0]).abs();
    if sin < 0.42 {
        return Err(SnapError::NotACorner {
            why: format!(
                "the kerb edges meet at {:.0}°; a corner needs 25° or more",
                sin.asin().to_degrees()
            ),
        });
    }
    let c = intersect(&first, &second);
    if (c[0] - p.x).hypot(c[1] - p.y) > 1.0 {
        return Err(SnapError::NotACorner {
            why: format!(
                "the kerb edges meet {:.1} m from the click; click on the kerb's corner",
                (c[0] - p.x).hypot(c[1] - p.y)
            ),
        });
    }
    // The kerb top next to the corner (the surveyed point is its top edge): the raised
    // side's returns clear of the kerb's face, levelled, brought back to the corner.
    let near_top: Vec<f64> = rows
        .iter()
        .map(|r| r.2)
        .filter(|q| {
            (q.x - c[0]).hypot(q.y - c[1]) < 1.5
                && level(q) > mid + 0.03
                && first.distance(&[q.x, q.y]) > 0.1
                && second.distance(&[q.x, q.y]) > 0.1
        })
        .map(|q| level(&q))
        .collect();
    let n_top = near_top.len().max(1) as f64;
    let z_top = percentile(near_top, 0.5)
        .map_or(p.z, |l| l - lean.0 * (c[0] - p.x) - lean.1 * (c[1] - p.y));
    let z = match height {
        CornerHeight::Clicked => p.z,
        _ => z_top,
    };
    // Each edge return is only known to within half the beam spacing along its ring.
    let range = (p.xy() - sensor.xy()).norm();
    let spacing = range * AZIMUTH_STEP_RAD;
    let spread = ((first.sigma_offset.powi(2) + second.sigma_offset.powi(2)).sqrt() / sin)
        .hypot(0.5 * spacing / sin)
        .hypot(0.01);
    Ok(Snapped {
        position: [c[0], c[1], z],
        spread_m: spread,
        sigma_v_m: RANGE_NOISE_M.hypot(0.02 / n_top.sqrt()).hypot(0.01),
        points_used: first.inliers + second.inliers,
        radius_m: None,
        how: format!(
            "kerb corner: two kerb edges ({} and {} step returns, {:.0}° apart)",
            first.inliers,
            second.inliers,
            sin.asin().to_degrees()
        ),
    })
}

/// Where two lines meet (the caller checks they are not parallel).
fn intersect(a: &Line, b: &Line) -> [f64; 2] {
    let (d1, d2) = (a.dir, b.dir);
    let w = [b.point[0] - a.point[0], b.point[1] - a.point[1]];
    let den = d1[0] * d2[1] - d1[1] * d2[0];
    let t = (w[0] * d2[1] - w[1] * d2[0]) / den;
    [a.point[0] + t * d1[0], a.point[1] + t * d1[1]]
}

#[cfg(test)]
const LINE_TOLERANCE_M: f64 = 0.04;

#[derive(Clone, Copy, Debug)]
struct Line {
    point: [f64; 2],
    dir: [f64; 2],
    inliers: usize,
    /// One-sigma uncertainty of the line's offset near its centre, metres.
    sigma_offset: f64,
}

impl Line {
    fn distance(&self, q: &[f64; 2]) -> f64 {
        ((q[0] - self.point[0]) * self.dir[1] - (q[1] - self.point[1]) * self.dir[0]).abs()
    }
}

fn next(rng: &mut u64) -> u64 {
    *rng ^= *rng << 13;
    *rng ^= *rng >> 7;
    *rng ^= *rng << 17;
    *rng
}

/// The line with most points within the tolerance (seeded RANSAC), refined by total least
/// squares on its inliers.
#[cfg(test)]
fn ransac_line(xy: &[[f64; 2]], rng: &mut u64) -> Option<Line> {
    ransac_line_n(xy, rng, MIN_WALL_POINTS, LINE_TOLERANCE_M)
}

/// `ransac_line` with its least number of inliers and tolerance.
fn ransac_line_n(xy: &[[f64; 2]], rng: &mut u64, min: usize, tolerance: f64) -> Option<Line> {
    if xy.len() < min {
        return None;
    }
    let mut best: Option<(usize, Line)> = None;
    for _ in 0..300 {
        let a = xy[(next(rng) % xy.len() as u64) as usize];
        let b = xy[(next(rng) % xy.len() as u64) as usize];
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if len < 0.1 {
            continue;
        }
        let l = Line {
            point: a,
            dir: [(b[0] - a[0]) / len, (b[1] - a[1]) / len],
            inliers: 0,
            sigma_offset: 0.0,
        };
        let n = xy.iter().filter(|q| l.distance(q) <= tolerance).count();
        if best.as_ref().is_none_or(|(m, _)| n > *m) {
            best = Some((n, l));
        }
    }
    let (_, l) = best?;
    let inl: Vec<[f64; 2]> = xy
        .iter()
        .copied()
        .filter(|q| l.distance(q) <= tolerance)
        .collect();
    if inl.len() < min {
        return None;
    }
    let n = inl.len() as f64;
    let m = [
        inl.iter().map(|q| q[0]).sum::<f64>() / n,
        inl.iter().map(|q| q[1]).sum::<f64>() / n,
    ];
    let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
    for q in &inl {
        let (x, y) = (q[0] - m[0], q[1] - m[1]);
        sxx += x * x;
        sxy += x * y;
        syy += y * y;
    }
    let theta = 0.5 * (2.0 * sxy).atan2(sxx - syy);
    let dir = [theta.cos(), theta.sin()];
    let mut line = Line {
        point: m,
        dir,
        inliers: inl.len(),
        sigma_offset: 0.0,
    };
    let ss: f64 = inl.iter().map(|q| line.distance(q).powi(2)).sum();
    // With a handful of points their scatter says little (two fit exactly): no point is
    // taken as better placed than the tolerance allows, a uniform spread over ±tolerance.
    let per_point = if n > 4.0 {
        (ss / (n - 2.0)).sqrt()
    } else {
        tolerance / 3f64.sqrt()
    };
    line.sigma_offset = per_point / n.sqrt();
    Some(line)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// What the test scans are made of.
    enum Solid {
        /// Vertical cylinder: centre, radius, bottom and top z.
        Cylinder([f64; 2], f64, f64, f64),
        /// Axis-aligned box.
        Box([f64; 3], [f64; 3]),
    }

    /// A spinning sensor at the origin: 32 rings from -25° to +15°, 0.2° steps over
    /// `sector` (degrees, from..to), 1 cm of range noise, the ground at `ground(x, y)` (a
    /// kerb is a step in it) and the solids; the ring in the attribute word.
    fn scan(
        solids: &[Solid],
        ground: &dyn Fn(f64, f64) -> f64,
        sector: (f64, f64),
    ) -> PackedPoints {
        scan_with(solids, ground, sector, 0.2, 0.02)
    }

    /// `scan` with an azimuth step (degrees) and a range noise (uniform, this wide, m).
    fn scan_with(
        solids: &[Solid],
        ground: &dyn Fn(f64, f64) -> f64,
        sector: (f64, f64),
        step_deg: f64,
        noise_m: f64,
    ) -> PackedPoints {
        let mut rng = 0x1234_5678_9abc_def1u64;
        let mut pts = Vec::new();
        let steps = ((sector.1 - sector.0) / step_deg) as usize;
        for k in 0..=steps {
            let az = (sector.0 + k as f64 * step_deg).to_radians();
            for ring in 0..32u16 {
                let el = (-25.0 + 40.0 * f64::from(ring) / 31.0).to_radians();
                let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
                let mut best = f64::INFINITY;
                // The ground: march to the first crossing below it (steps of 2 cm).
                if d.z < 0.0 {
                    let mut t = 0.5;
                    while t < 80.0 {
                        let q = d * t;
                        if q.z <= ground(q.x, q.y) {
                            best = t;
                            break;
                        }
                        t += 0.02;
                    }
                }
                for solid in solids {
                    let t = match *solid {
                        Solid::Cylinder(c, r, z0, z1) => {
                            let a = d.x * d.x + d.y * d.y;
                            let b = -2.0 * (d.x * c[0] + d.y * c[1]);
                            let cc = c[0] * c[0] + c[1] * c[1] - r * r;
                            let disc = b * b - 4.0 * a * cc;
                            let t = (-b - disc.max(0.0).sqrt()) / (2.0 * a);
                            (disc >= 0.0 && (z0..z1).contains(&(t * d.z))).then_some(t)
                        }
                        Solid::Box(lo, hi) => {
                            let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
                            for k in 0..3 {
                                let (a, b) = ((lo[k]) / d[k], (hi[k]) / d[k]);
                                t0 = t0.max(a.min(b));
                                t1 = t1.min(a.max(b));
                            }
                            (t0 <= t1 && t0 > 0.0).then_some(t0)
                        }
                    };
                    if let Some(t) = t.filter(|t| *t < best) {
                        best = t;
                    }
                }
                if best.is_finite() {
                    let u = (next(&mut rng) >> 11) as f64 / (1u64 << 53) as f64;
                    let q = d * (best + noise_m * (u - 0.5));
                    let a = crate::points::pack_attributes(10.0, Some(ring), 0, 0, false);
                    pts.push([q.x as f32, q.y as f32, q.z as f32, f32::from_bits(a)]);
                }
            }
        }
        let mut p = PackedPoints::from_points(pts);
        p.sensors = vec![[0.0; 3]];
        p
    }

    /// The point nearest `at` (what a click picks there).
    fn nearest(p: &PackedPoints, at: [f64; 3]) -> usize {
        (0..p.len())
            .min_by(|&a, &b| {
                let d = |i: usize| (pos(p, i) - Vector3::from(at)).norm();
                d(a).total_cmp(&d(b))
            })
            .unwrap()
    }

    fn flat(z: f64) -> impl Fn(f64, f64) -> f64 {
        move |_, _| z
    }

    #[test]
    fn a_top_down_click_on_a_pole_top_snaps_to_its_foot_and_says_how_sure() {
        // A 0.15 m pole 12 m away with a mast arm at its top; the click lands on the top.
        let c = [12.0, 2.0];
        let s = scan(
            &[
                Solid::Cylinder(c, 0.15, -2.7, 3.5),
                Solid::Box([11.9, 2.0, 3.3], [12.1, 6.0, 3.5]),
            ],
            &flat(-2.7),
            (0.0, 20.0),
        );
        let top = (0..s.len())
            .filter(|&i| (pos(&s, i).xy() - Vector3::new(c[0], c[1], 0.0).xy()).norm() < 0.2)
            .max_by(|&a, &b| pos(&s, a).z.total_cmp(&pos(&s, b).z))
            .unwrap();
        let got = snap(&s, top, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
        let e = (got.position[0] - c[0]).hypot(got.position[1] - c[1]);
        assert!(e < 0.02, "{e:.3} m off: {}", got.how);
        assert!(
            e <= 2.0 * got.spread_m,
            "{e:.3} m off, spread {:.3}",
            got.spread_m
        );
        assert!((got.position[2] + 2.7).abs() < 0.03, "{got:?}");
        assert!((got.position[2] + 2.7).abs() <= 2.0 * got.sigma_v_m);
    }

    #[test]
    fn a_thin_sign_post_snaps_to_its_axis_not_its_plate_or_the_ground_ring() {
        // A 5 cm post 15 m away with a 0.76 m plate from 2.1 to 2.85 m up; clicks on the
        // plate, on the post and on the ground ring beside it.
        let c = [15.0, 3.0];
        let g = -2.7;
        let s = scan(
            &[
                Solid::Cylinder(c, 0.05, g, g + 2.9),
                Solid::Box(
                    [c[0] - 0.03, c[1] - 0.38, g + 2.1],
                    [c[0] + 0.03, c[1] + 0.38, g + 2.85],
                ),
            ],
            &flat(g),
            (0.0, 25.0),
        );
        for at in [g + 2.5, g + 1.0, g + 0.05] {
            let picked = nearest(&s, [c[0] - 0.05, c[1], at]);
            let got = snap(&s, picked, SnapMode::Pole { at_ground: true }, &|_| true)
                .unwrap_or_else(|e| panic!("click at {at}: {e}"));
            let e = (got.position[0] - c[0]).hypot(got.position[1] - c[1]);
            assert!(e < 0.02, "click at {at}: {e:.3} m off: {}", got.how);
            assert!(
                e <= 2.0 * got.spread_m,
                "{e:.3} m off, spread {:.3}",
                got.spread_m
            );
        }
        // Only ground and its ring: too few points above it, never a 10 m "pole".
        let ground = scan(&[], &flat(g), (0.0, 25.0));
        let picked = nearest(&ground, [10.0, 2.0, g]);
        let e = snap(&ground, picked, SnapMode::Pole { at_ground: true }, &|_| {
            true
        })
        .unwrap_err();
        assert!(matches!(e, SnapError::TooFewPoints { .. }), "{e}");
    }

    #[test]
    fn a_bollard_at_range_keeps_its_radius_and_its_foot_on_a_tilted_sensor() {
        // A 0.1 m bollard 14–20 m away: a few returns a ring with 2 cm of range noise, where
        // a circle through them shrank to 0.075–0.088 m and came nearer by as much. On a
        // sidewalk (a 0.15 m kerb just before it, the road seen nearest) its foot is
        // levelled with the ground's lean, which its own upright fit does not know: a 2°
        // tilt put it 1.1–1.3 cm off.
        let flat_ground = flat(-2.7);
        let kerb = |x: f64, _: f64| -2.7 + if x > 19.7 { 0.15 } else { 0.0 };
        // (distance, azimuth step, ground, the bollard's base, the tilt's axis)
        type Ground<'a> = &'a dyn Fn(f64, f64) -> f64;
        let cases: [(f64, f64, Ground<'_>, f64, _); 5] = [
            (14.0, 0.1, &flat_ground, -2.7, Vector3::x_axis()),
            (16.0, 0.1, &flat_ground, -2.7, Vector3::x_axis()),
            (20.0, 0.09, &flat_ground, -2.7, Vector3::x_axis()),
            (20.0, 0.09, &kerb, -2.55, Vector3::y_axis()),
            (20.0, 0.09, &kerb, -2.55, -Vector3::y_axis()),
        ];
        for (x, step_deg, ground, base, axis) in cases {
            let c = [x, 1.5];
            let level = scan_with(
                &[Solid::Cylinder(c, 0.1, base, -1.7)],
                ground,
                (-15.0, 25.0),
                step_deg,
                0.07,
            );
            let tilt = nalgebra::Rotation3::from_axis_angle(&axis, 2f64.to_radians());
            let tilted = |v: Vector3<f64>| tilt * v;
            let pts: Vec<[f32; 4]> = level
                .points
                .iter()
                .map(|p| {
                    let q = tilted(Vector3::new(
                        f64::from(p[0]),
                        f64::from(p[1]),
                        f64::from(p[2]),
                    ));
                    [q.x as f32, q.y as f32, q.z as f32, p[3]]
                })
                .collect();
            let mut s = PackedPoints::from_points(pts);
            s.sensors = vec![[0.0; 3]];
            let foot = tilted(Vector3::new(c[0], c[1], base));
            let picked = nearest(&s, tilted(Vector3::new(c[0] - 0.1, c[1], -2.3)).into());
            let got = snap(&s, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
            let e = Vector3::from(got.position) - foot;
            let (eh, ev) = (e.xy().norm(), e.z.abs());
            let r = got.radius_m.unwrap();
            let case = format!("bollard at {x} m: {}", got.how);
            assert!((r - 0.1).abs() < 0.012, "radius {r:.3} m, {case}");
            assert!(eh < 0.02, "{eh:.3} m off across, {case}");
            assert!(ev < 0.008, "{:+.3} m off in height, {case}", e.z);
            assert!(
                eh <= 2.0 * got.spread_m,
                "{eh:.3} m off, spread {:.3}",
                got.spread_m
            );
            assert!(
                ev <= 2.0 * got.sigma_v_m,
                "{ev:.3} m off, σ {:.3}",
                got.sigma_v_m
            );
        }
    }

    #[test]
    fn a_short_pole_on_tilted_ground_keeps_the_ground_ring_out_of_its_fit() {
        // A hydrant (0.14 m, 0.75 m tall) 12 m away on a sidewalk (a 0.15 m kerb at x = 11)
        // rising 3.5 cm per metre, as a 2° tilted sensor sees level ground: the sidewalk's
        // rings 2.5 m beyond it stand 0.24 m above the road before it.
        let c = [12.0, 1.0];
        let g = |x: f64, _: f64| -2.7 + 0.035 * (x - 12.0) + if x > 11.0 { 0.15 } else { 0.0 };
        let s = scan(
            &[Solid::Cylinder(c, 0.14, -3.0, -2.55 + 0.75)],
            &g,
            (-10.0, 20.0),
        );
        let picked = nearest(&s, [c[0] - 0.14, c[1], -2.2]);
        let got = snap(&s, picked, SnapMode::Pole { at_ground: false }, &|_| true).unwrap();
        let e = (got.position[0] - c[0]).hypot(got.position[1] - c[1]);
        assert!(e < 0.03, "{e:.3} m off: {}", got.how);
        assert!(
            e <= 2.0 * got.spread_m,
            "{e:.3} m off, spread {:.3}",
            got.spread_m
        );
        assert!((got.radius_m.unwrap() - 0.14).abs() < 0.03, "{}", got.how);
    }

    #[test]
    fn a_pole_whose_foot_is_hidden_takes_the_ground_around_and_says_so() {
        // A pole 3 m from the sensor: the lowest ring meets it 1.3 m up; a 1.4 m cabinet
        // beside it, the ground beyond.
        let c = [3.0, 0.5];
        let g = -2.7;
        let s = scan(
            &[
                Solid::Cylinder(c, 0.15, g, 3.0),
                Solid::Box([3.3, 0.0, g], [3.9, 1.0, g + 1.4]),
            ],
            &flat(g),
            (-20.0, 40.0),
        );
        let picked = nearest(&s, [c[0] - 0.15, c[1], 0.0]);
        let got = snap(&s, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
        assert!(
            (got.position[2] - g).abs() < 0.05,
            "foot at {:.3}: {}",
            got.position[2],
            got.how
        );
        assert!(
            (got.position[2] - g).abs() <= 2.0 * got.sigma_v_m,
            "{got:?}"
        );
        assert!(got.how.contains("hidden"), "{}", got.how);
    }

    #[test]
    fn a_corner_snaps_at_ground_clicked_or_wall_top_height() {
        // A building corner 14 m away, pointing at the sensor, walls 5 m high on ground -2.7.
        let g = -2.7;
        let s = scan(
            &[Solid::Box([14.0, 1.0, g], [20.0, 7.0, g + 5.0])],
            &flat(g),
            (-10.0, 40.0),
        );
        let picked = nearest(&s, [14.0, 1.0, g + 1.5]);
        let click_z = pos(&s, picked).z;
        let at = |height| {
            snap(&s, picked, SnapMode::Corner { height }, &|_| true)
                .unwrap_or_else(|e| panic!("{e}"))
        };
        let ground = at(CornerHeight::Ground);
        let e = (ground.position[0] - 14.0).hypot(ground.position[1] - 1.0);
        assert!(
            e < 0.03 && e <= 2.0 * ground.spread_m,
            "{e:.3} m off: {ground:?}"
        );
        assert!((ground.position[2] - g).abs() < 0.03, "{ground:?}");
        assert!((ground.position[2] - g).abs() <= 2.0 * ground.sigma_v_m);
        assert!((at(CornerHeight::Clicked).position[2] - click_z).abs() < 1e-9);
        let top = at(CornerHeight::Top);
        assert!(
            top.position[2] > g + 3.0 && top.position[2] <= g + 5.01,
            "{top:?}"
        );
        assert_eq!(
            SnapMode::Corner {
                height: CornerHeight::Ground
            }
            .name(),
            "corner (at ground)"
        );
    }

    #[test]
    fn a_pole_click_on_a_flat_wall_is_refused_not_taken_for_a_thin_post() {
        let g = -2.7;
        let s = scan(
            &[Solid::Box([10.0, -3.0, g], [12.0, 3.0, g + 4.0])],
            &flat(g),
            (-30.0, 30.0),
        );
        let picked = nearest(&s, [10.0, 0.0, g + 1.5]);
        for at_ground in [true, false] {
            let got = snap(&s, picked, SnapMode::Pole { at_ground }, &|_| true);
            assert!(got.is_err(), "a wall snapped as a pole: {got:?}");
        }
    }

    #[test]
    fn one_wall_snaps_to_its_clear_end_or_says_what_to_do() {
        // Seen from the origin, the box's west face (x = 14) is seen and its north face
        // (y = 6, facing away) is not: the corner (14, 6) is the west wall's end.
        let g = -2.7;
        let s = scan(
            &[Solid::Box([14.0, 0.0, g], [20.0, 6.0, g + 4.0])],
            &flat(g),
            (-10.0, 45.0),
        );
        let picked = nearest(&s, [14.0, 5.8, g + 1.0]);
        let got = snap(
            &s,
            picked,
            SnapMode::Corner {
                height: CornerHeight::Ground,
            },
            &|_| true,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let e = (got.position[0] - 14.0).hypot(got.position[1] - 6.0);
        assert!(e < 0.05 && e <= 2.0 * got.spread_m, "{e:.3} m off: {got:?}");
        assert!(got.how.contains("one wall"), "{}", got.how);
        // The middle of the wall is no corner: the sentence says what to do.
        let picked = nearest(&s, [14.0, 3.0, g + 1.0]);
        let err = snap(
            &s,
            picked,
            SnapMode::Corner {
                height: CornerHeight::Ground,
            },
            &|_| true,
        )
        .unwrap_err();
        assert!(err.to_string().contains("click"), "{err}");
    }

    #[test]
    fn a_kerb_corner_is_where_two_kerb_edges_meet() {
        // A 0.15 m kerb: the sidewalk is x > 8, y > 2 (the corner at (8, 2)), the road below.
        let g = -2.7;
        let ground = move |x: f64, y: f64| if x > 8.0 && y > 2.0 { g + 0.15 } else { g };
        let s = scan(&[], &ground, (-10.0, 50.0));
        let picked = nearest(&s, [8.2, 2.2, g + 0.15]);
        let got = snap(
            &s,
            picked,
            SnapMode::Corner {
                height: CornerHeight::Ground,
            },
            &|_| true,
        )
        .unwrap_or_else(|e| panic!("{e}"));
        let e = (got.position[0] - 8.0).hypot(got.position[1] - 2.0);
        assert!(e < 0.05, "{e:.3} m off: {}", got.how);
        assert!(
            e <= 2.0 * got.spread_m,
            "{e:.3} m off, spread {:.3}",
            got.spread_m
        );
        assert!((got.position[2] - (g + 0.15)).abs() < 0.02, "{got:?}");
    }

    /// A 0.12 m pole at (5, 0) seen from the origin (the front half), from z -2 to +2, and
    /// optionally the ground at z -3 around it.
    fn pole_scene(ground: bool) -> PackedPoints {
        leaning_pole_scene(ground, 0.0)
    }

    /// The pole leaning by `lean` m/m along +x from its foot at (5, 0, -3), as a tilted
    /// sensor sees an upright pole.
    fn leaning_pole_scene(ground: bool, lean: f32) -> PackedPoints {
        let mut pts = Vec::new();
        let a = crate::points::pack_attributes(10.0, None, 0, 0, false);
        for k in 0..40 {
            let z = -2.0 + k as f32 * 0.1;
            let cx = 5.0 + lean * (z + 3.0);
            for j in 0..9 {
                let t = std::f32::consts::PI * (0.5 + j as f32 / 8.0);
                pts.push([cx + 0.12 * t.cos(), 0.12 * t.sin(), z, f32::from_bits(a)]);
            }
        }
        if ground {
            for i in 0..40 {
                for j in 0..40 {
                    let (x, y) = (3.0 + i as f32 * 0.1, -2.0 + j as f32 * 0.1);
                    if (x - 5.0).hypot(y) > 0.2 {
                        pts.push([x, y, -3.0, f32::from_bits(a)]);
                    }
                }
            }
        }
        let mut p = PackedPoints::from_points(pts);
        p.sensors = vec![[0.0; 3]];
        p
    }

    #[test]
    fn a_leaning_pole_snaps_to_its_foot_not_below_the_clicked_height() {
        // 2° of sensor tilt: 1.9 cm per metre; the click is 3 m above the foot.
        let s = leaning_pole_scene(true, 0.035);
        let picked = (0..s.len())
            .find(|&i| s.position(i)[2].abs() < 0.05)
            .unwrap();
        let got = snap(&s, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
        assert!(
            (got.position[0] - 5.0).abs() < 0.01 && got.position[1].abs() < 0.01,
            "foot at {:?}, want (5, 0)",
            got.position
        );
        let at_click = snap(&s, picked, SnapMode::Pole { at_ground: false }, &|_| true).unwrap();
        assert!(
            (at_click.position[0] - (5.0 + 0.035 * 3.0)).abs() < 0.01,
            "{at_click:?}"
        );
    }

    #[test]
    fn a_pole_snaps_to_the_ground_it_stands_on_or_says_it_cannot_see_it() {
        let with = pole_scene(true);
        let picked = (0..with.len())
            .find(|&i| with.position(i)[2].abs() < 0.05)
            .unwrap();
        let s = snap(&with, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
        assert!(
            (s.position[0] - 5.0).abs() < 0.02 && s.position[1].abs() < 0.02,
            "{s:?}"
        );
        assert!((s.position[2] + 3.0).abs() < 1e-6, "{s:?}");
        let without = pole_scene(false);
        let picked = (0..without.len())
            .find(|&i| without.position(i)[2].abs() < 0.05)
            .unwrap();
        let e = snap(
            &without,
            picked,
            SnapMode::Pole { at_ground: true },
            &|_| true,
        )
        .unwrap_err();
        assert!(matches!(e, SnapError::NoGround { .. }), "{e}");
        assert!(e.to_string().contains("clicked height"));
        let s = snap(
            &without,
            picked,
            SnapMode::Pole { at_ground: false },
            &|_| true,
        )
        .unwrap();
        assert!((s.position[2] - f64::from(without.position(picked)[2])).abs() < 1e-6);
    }

    #[test]
    fn circle_fit_recovers_a_half_arc() {
        let xy: Vec<[f64; 2]> = (0..40)
            .map(|k| {
                let a = -1.4 + 2.8 * k as f64 / 39.0;
                [3.0 + 0.12 * a.cos(), -2.0 + 0.12 * a.sin()]
            })
            .collect();
        let c = fit_circle(&xy).unwrap();
        assert!(
            (c.cx - 3.0).abs() < 1e-9 && (c.cy + 2.0).abs() < 1e-9 && (c.r - 0.12).abs() < 1e-9
        );
        assert!(c.rms < 1e-9);
    }

    #[test]
    fn ransac_finds_the_wall() {
        let mut xy: Vec<[f64; 2]> = (0..50)
            .map(|k| [k as f64 * 0.02, 0.5 + k as f64 * 0.02])
            .collect();
        xy.extend((0..10).map(|k| [k as f64 * 0.1, -3.0]));
        let mut rng = 7u64;
        let l = ransac_line(&xy, &mut rng).unwrap();
        assert_eq!(l.inliers, 50);
        assert!((l.dir[0].abs() - l.dir[1].abs()).abs() < 1e-9);
    }
}
