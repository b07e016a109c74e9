//! Poles: the axis of a cylinder of returns (a circle per height band, robust to a sign on
//! it), refined along the beams, its lean, and thin sign posts from the rays that pass them.

use super::*;

/// Search radius around the click for a pole, metres (poles up to 0.5 m across).
const POLE_SEARCH_M: f64 = 0.8;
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
    pub(super) cx: f64,
    pub(super) cy: f64,
    pub(super) zm: f64,
    pub(super) ax: f64,
    pub(super) ay: f64,
    /// Variance of the centre (per axis) at zm, of the lean (per axis), and their covariance.
    pub(super) var_c: f64,
    pub(super) var_a: f64,
    pub(super) cov_ca: f64,
}

impl Axis {
    pub(super) fn at(&self, z: f64) -> [f64; 2] {
        [
            self.cx + self.ax * (z - self.zm),
            self.cy + self.ay * (z - self.zm),
        ]
    }

    /// Radial one-sigma of the axis at height z.
    pub(super) fn sigma_at(&self, z: f64) -> f64 {
        let dz = z - self.zm;
        (2.0 * (self.var_c + 2.0 * dz * self.cov_ca + dz * dz * self.var_a))
            .max(0.0)
            .sqrt()
    }
}

/// What the pole fit found, before the height is chosen.
struct PoleFit {
    pub(super) axis: Axis,
    /// Systematic horizontal sigma on top of the axis' own (set-back, beam spacing), m.
    pub(super) sigma_sys: f64,
    pub(super) radius: f64,
    pub(super) used: usize,
    /// Lowest point of the pole seen, m.
    pub(super) z_low: f64,
    /// Whether the axis' lean was measured (its own or the ground's), not assumed upright.
    pub(super) lean_known: bool,
    /// The sensor that saw it.
    pub(super) sensor: Option<Vector3<f64>>,
    pub(super) how: String,
}

pub(super) fn pole(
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
    pub(super) cx: f64,
    pub(super) cy: f64,
    pub(super) r: f64,
    /// Variance of the centre per axis, m².
    pub(super) var_c: f64,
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
