//! Snapping a picked point to what the operator meant: the point itself, the highest point
//! nearby, the axis of a pole, or the corner where two walls (or two kerb edges) meet. Works
//! on the points about the render origin, z up (the sensor's frame, so a tilted sensor leans
//! every pole and wall). Every result carries its horizontal and vertical one-sigma, which
//! include the systematic parts (range noise, the beam spacing at range, a thin post's
//! set-back, the ground height), not only the fit's statistical spread.

use nalgebra::{Matrix3, Vector3};

use crate::points::{PackedPoints, sensor_of};

mod corner;
mod fits;
mod ground;
mod kerb;
mod pole;
#[cfg(test)]
mod tests;

use corner::*;
use fits::*;
use ground::*;
use kerb::*;
use pole::*;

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
/// Points a pole's circle needs (here, as the circle fits share it).
const MIN_POLE_POINTS: usize = 8;
/// Points a wall's line needs.
const MIN_WALL_POINTS: usize = 12;
/// How far around the click a corner is looked for, m.
const CORNER_SEARCH_M: f64 = 1.5;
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
