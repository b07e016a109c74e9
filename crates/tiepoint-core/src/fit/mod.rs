//! Transform models from the LiDAR frame to a local ENU frame, solved by least squares with
//! SVD (never the normal equations).
//!
//! Every model maps a LiDAR point x to `enu = M·[x 1]ᵀ` with a 4×4 `enu_from_lidar` M:
//! - [`Model::Rigid`]: rotation + translation (6 DoF), the physically right model: a LiDAR
//!   measures metric distances. ≥ 3 non-collinear pairs.
//! - [`Model::Similarity`]: rotation + translation + one scale (7). ≥ 3 non-collinear pairs.
//! - [`Model::Affine`]: any 3×3 matrix + translation (12), the dissertation's eq. 13.
//!   ≥ 4 non-coplanar pairs; roadside points are nearly coplanar, so watch its condition.
//! - [`Model::Horizontal`]: yaw + East/North translation (+ optional scale) from the
//!   horizontal coordinates only, for basemap clicks that carry no height; the sensor is
//!   taken as level and the vertical offset comes from pairs with heights or a given sensor
//!   height. ≥ 2 pairs.

mod affine;
mod horizontal;
mod rotation;

use std::fmt;

use nalgebra::{Matrix3, Matrix4, Vector3};
use serde::{Deserialize, Serialize};

/// Below this RMS spread (metres) along a direction the model needs, the pairs are
/// degenerate: no click is that precise.
const MIN_SPREAD_M: f64 = 0.005;
/// Above this ratio of principal spreads the geometry is numerically degenerate.
const MAX_CONDITION: f64 = 1e6;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    Rigid,
    Similarity,
    Affine,
    Horizontal,
}

impl Model {
    pub const ALL: [Model; 4] = [
        Model::Rigid,
        Model::Similarity,
        Model::Affine,
        Model::Horizontal,
    ];

    pub fn as_str(&self) -> &'static str {
        match self {
            Model::Rigid => "rigid",
            Model::Similarity => "similarity",
            Model::Affine => "affine",
            Model::Horizontal => "horizontal",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL
            .into_iter()
            .find(|m| m.as_str().eq_ignore_ascii_case(s.trim()))
    }

    /// The fewest pairs that determine the model.
    pub fn min_pairs(&self) -> usize {
        match self {
            Model::Rigid | Model::Similarity => 3,
            Model::Affine => 4,
            Model::Horizontal => 2,
        }
    }

    /// Whether every fit pair needs an ellipsoidal height.
    pub fn needs_heights(&self) -> bool {
        !matches!(self, Model::Horizontal)
    }

    /// Condition number above which the fit is reported as poorly determined.
    pub fn condition_warning(&self) -> f64 {
        match self {
            Model::Rigid | Model::Similarity => 50.0,
            Model::Affine => 10.0,
            Model::Horizontal => f64::INFINITY,
        }
    }
}

impl fmt::Display for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One pair as the solver sees it: the LiDAR point and the reference in ENU metres, with
/// least-squares weights (1/σ²) for the horizontal and vertical components.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Observation {
    pub point_in_lidar: Vector3<f64>,
    /// The reference in ENU; `z` (Up) only counts when `has_height`.
    pub point_in_enu: Vector3<f64>,
    pub has_height: bool,
    pub weight_h: f64,
    pub weight_v: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveOptions {
    /// Horizontal model: also fit a scale.
    pub horizontal_scale: bool,
    /// Horizontal model with no heights: the sensor's height above the frame origin, metres.
    pub sensor_up_m: Option<f64>,
}

/// A solved transform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    pub enu_from_lidar: Matrix4<f64>,
    /// 1 for rigid; the fitted scale for similarity and horizontal; det^(1/3) for affine.
    pub scale: f64,
    /// Ratio of the largest to the smallest principal spread of the LiDAR points among the
    /// directions the model needs (2 for rigid/similarity, 3 for affine, the 2-D ratio for
    /// horizontal). 1 is ideal; large means the fit is poorly determined in some direction.
    pub condition_number: f64,
}

impl Transform {
    pub fn apply(&self, point_in_lidar: &Vector3<f64>) -> Vector3<f64> {
        self.enu_from_lidar
            .transform_point(&(*point_in_lidar).into())
            .coords
    }

    pub(crate) fn from_parts(linear: Matrix3<f64>, translation: Vector3<f64>) -> Matrix4<f64> {
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&linear);
        m.fixed_view_mut::<3, 1>(0, 3).copy_from(&translation);
        m
    }
}

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    #[error("the {model} model needs at least {needed} enabled fit pairs, there are {got}; add {} more", needed - got)]
    TooFewPairs {
        model: Model,
        needed: usize,
        got: usize,
    },
    #[error(
        "the pairs lie on one line (their LiDAR points spread {spread_m:.3} m across it), so the rotation about that line is unknown; add a pair away from the line"
    )]
    Collinear { spread_m: f64 },
    #[error(
        "the pairs lie in one plane (their LiDAR points spread {spread_m:.3} m out of it), so the affine model cannot be solved; add a pair well above or below the others (a pole top, a roof corner) or use the rigid model"
    )]
    Coplanar { spread_m: f64 },
    #[error(
        "the pairs are all at one place (they spread {spread_m:.3} m), so no direction can be fitted; add pairs further apart"
    )]
    Coincident { spread_m: f64 },
    #[error(
        "no pair has an ellipsoidal height and no sensor height was given, so the vertical is unknown; give the sensor height above the ground or add a surveyed pair"
    )]
    NoVertical,
    #[error("the least-squares solution is not finite; the pairs are degenerate")]
    NotFinite,
}

/// Fits `model` to the observations.
pub fn solve(
    model: Model,
    obs: &[Observation],
    options: &SolveOptions,
) -> Result<Transform, FitError> {
    if obs.len() < model.min_pairs() {
        return Err(FitError::TooFewPairs {
            model,
            needed: model.min_pairs(),
            got: obs.len(),
        });
    }
    let t = match model {
        Model::Rigid => rotation::solve(obs, false)?,
        Model::Similarity => rotation::solve(obs, true)?,
        Model::Affine => affine::solve(obs)?,
        Model::Horizontal => horizontal::solve(obs, options)?,
    };
    if t.enu_from_lidar.iter().all(|v| v.is_finite()) && t.scale.is_finite() {
        Ok(t)
    } else {
        Err(FitError::NotFinite)
    }
}

/// Principal RMS spreads (largest first) of the LiDAR points about their weighted centroid.
pub(crate) fn principal_spreads(
    obs: &[Observation],
    weight: impl Fn(&Observation) -> f64,
) -> Vector3<f64> {
    let (centroid, total) = weighted_centroid(obs.iter().map(|o| (o.point_in_lidar, weight(o))));
    let mut cov = Matrix3::zeros();
    for o in obs {
        let d = o.point_in_lidar - centroid;
        cov += weight(o) * d * d.transpose();
    }
    cov /= total;
    let mut s: Vec<f64> = cov
        .symmetric_eigenvalues()
        .iter()
        .map(|v| v.max(0.0).sqrt())
        .collect();
    s.sort_by(|a, b| b.total_cmp(a));
    Vector3::new(s[0], s[1], s[2])
}

pub(crate) fn weighted_centroid(
    points: impl Iterator<Item = (Vector3<f64>, f64)>,
) -> (Vector3<f64>, f64) {
    let mut sum = Vector3::zeros();
    let mut total = 0.0;
    for (p, w) in points {
        sum += w * p;
        total += w;
    }
    (sum / total, total)
}

/// Checks that the spread along the `dims`-th principal direction is usable; returns the
/// condition number s1/s_dims.
pub(crate) fn check_spread(
    spreads: &Vector3<f64>,
    dims: usize,
    make_error: impl Fn(f64) -> FitError,
) -> Result<f64, FitError> {
    let smallest = spreads[dims - 1];
    let condition = if smallest > 0.0 {
        spreads[0] / smallest
    } else {
        f64::INFINITY
    };
    if smallest < MIN_SPREAD_M || condition > MAX_CONDITION {
        return Err(make_error(smallest));
    }
    Ok(condition)
}
