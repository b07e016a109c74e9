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
mod loo;
mod rotation;

pub use loo::leave_one_out_residuals;

use std::fmt;

use nalgebra::{DMatrix, DVector, Matrix3, Matrix4, Vector3};
use serde::{Deserialize, Serialize};

/// Below this RMS spread (metres) along a direction the model needs, the pairs are
/// degenerate: no click is that precise.
const MIN_SPREAD_M: f64 = 0.005;
/// Above this ratio of principal spreads the geometry is numerically degenerate.
const MAX_CONDITION: f64 = 1e6;
/// Iteration cap for every SVD and eigen solve. nalgebra's plain constructors iterate until
/// they converge, which on some inputs (a NaN, extreme magnitudes from a mistyped
/// coordinate) is never; a 3×3 or 3n×7 problem converges in well under a hundred sweeps.
pub(crate) const MAX_SOLVER_ITERATIONS: usize = 10_000;
/// A fitted scale outside this is not a LiDAR measuring metres (millimetres? feet? a wrong
/// pair?): similarity, horizontal and affine fits beyond it are refused, and so are
/// documents that carry one.
pub const SCALE_RANGE: std::ops::RangeInclusive<f64> = 0.5..=2.0;
/// Why a scale outside [`SCALE_RANGE`] is refused, as the fit and the document reader say it.
pub const SCALE_RANGE_SENTENCE: &str = "a sensor measuring metres scales by close to 1, and a scale outside 0.5 to 2 is not one (millimetres or feet? a wrong pair?)";
/// Coordinates beyond this (metres, about 5 Earth diameters) are not a place on Earth nor a
/// LiDAR point: the solve refuses them rather than trusting float arithmetic on them.
const MAX_COORDINATE_M: f64 = 1e8;

/// The LiDAR → ENU transform models.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Model {
    /// Rotation and translation (6 parameters): what a LiDAR physically is.
    Rigid,
    /// Rigid plus one scale (7 parameters).
    Similarity,
    /// Any linear map plus translation (12 parameters); needs pairs out of one plane.
    Affine,
    /// Heading and East/North translation (optionally a scale) from 2-D pairs; the vertical
    /// from heights or the sensor height.
    Horizontal,
}

impl Model {
    /// Every model, in the order they are offered.
    pub const ALL: [Model; 4] = [
        Model::Rigid,
        Model::Similarity,
        Model::Affine,
        Model::Horizontal,
    ];

    /// The model's name in documents and on the command line.
    pub fn as_str(&self) -> &'static str {
        match self {
            Model::Rigid => "rigid",
            Model::Similarity => "similarity",
            Model::Affine => "affine",
            Model::Horizontal => "horizontal",
        }
    }

    /// A model by its name, ignoring case; `None` for an unknown name.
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
    /// The feature in the LiDAR frame, m.
    pub point_in_lidar: Vector3<f64>,
    /// The reference in ENU; `z` (Up) only counts when `has_height`.
    pub point_in_enu: Vector3<f64>,
    /// Whether `point_in_enu.z` is a measured height.
    pub has_height: bool,
    /// Weight of the East and North components, 1/σ_h² (1/m²).
    pub weight_h: f64,
    /// Weight of the Up component, 1/σ_v² (1/m²).
    pub weight_v: f64,
}

/// Options of [`solve`] for the horizontal model.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveOptions {
    /// Horizontal model: also fit a scale.
    pub horizontal_scale: bool,
    /// Horizontal model with no heights: the sensor's height above the frame origin, metres.
    pub sensor_up_m: Option<f64>,
    /// Horizontal model: the rotation that levels the sensor (from its ground,
    /// [`crate::level`]), applied before yaw; None takes the sensor as level.
    pub level: Option<Matrix3<f64>>,
}

/// A solved transform.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Transform {
    /// LiDAR → ENU, 4×4, column vectors, m.
    pub enu_from_lidar: Matrix4<f64>,
    /// 1 for rigid; the fitted scale for similarity and horizontal; det^(1/3) for affine.
    pub scale: f64,
    /// Ratio of the largest to the smallest principal spread of the LiDAR points among the
    /// directions the model needs (2 for rigid/similarity, 3 for affine, the 2-D ratio for
    /// horizontal). 1 is ideal; large means the fit is poorly determined in some direction.
    pub condition_number: f64,
}

impl Transform {
    /// A LiDAR point (m) in ENU (m).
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

/// Why [`solve`] refused the observations; each message says what to do.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer observations than [`Model::min_pairs`].
    #[error("the {model} model needs at least {needed} enabled fit pairs, there are {got}; add {} more", needed - got)]
    TooFewPairs {
        /// The model asked for.
        model: Model,
        /// The pairs the model needs.
        needed: usize,
        /// The pairs given.
        got: usize,
    },
    /// The LiDAR points lie on one line.
    #[error(
        "the pairs lie on one line (their LiDAR points spread {spread_m:.3} m across it), so the rotation about that line is unknown; add a pair away from the line"
    )]
    Collinear {
        /// The points' spread across the line, m.
        spread_m: f64,
    },
    /// The LiDAR points lie in one plane (affine only).
    #[error(
        "the pairs lie in one plane (their LiDAR points spread {spread_m:.3} m out of it), so the affine model cannot be solved; add a pair well above or below the others (a pole top, a roof corner) or use the rigid model"
    )]
    Coplanar {
        /// The points' spread out of the plane, m.
        spread_m: f64,
    },
    /// The LiDAR points are all at one place.
    #[error(
        "the pairs are all at one place (they spread {spread_m:.3} m), so no direction can be fitted; add pairs further apart"
    )]
    Coincident {
        /// The points' spread, m.
        spread_m: f64,
    },
    /// The horizontal model has neither heights nor a sensor height.
    #[error(
        "no pair has an ellipsoidal height and no sensor height was given, so the vertical is unknown; give the sensor height above the ground or add a surveyed pair"
    )]
    NoVertical,
    /// The solution came out NaN or infinite.
    #[error("the least-squares solution is not finite; the pairs are degenerate")]
    NotFinite,
    /// An iterative step did not converge.
    #[error(
        "the {what} did not converge in {MAX_SOLVER_ITERATIONS} iterations; the pairs are inconsistent (a mistyped coordinate?)"
    )]
    NoConvergence {
        /// Which step ("rotation", …).
        what: &'static str,
    },
    /// The fitted scale is outside [`SCALE_RANGE`]: some coordinate is wrong.
    #[error("{}", scale_sentence(*model, *scale))]
    ImplausibleScale {
        /// The model fitted.
        model: Model,
        /// The scale it found.
        scale: f64,
    },

    /// A coordinate is not finite or implausibly far (≥ 1e8 m) from the frame origin.
    #[error(
        "a pair's coordinates are not finite or are {MAX_COORDINATE_M:e} m or more from the frame origin; check the pairs"
    )]
    OutOfRange,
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
    let usable = |v: &Vector3<f64>| {
        v.iter()
            .all(|c| c.is_finite() && c.abs() < MAX_COORDINATE_M)
    };
    let weight_ok = |w: f64| w.is_finite() && w > 0.0;
    if !obs.iter().all(|o| {
        usable(&o.point_in_lidar)
            && usable(&o.point_in_enu)
            && weight_ok(o.weight_h)
            && weight_ok(o.weight_v)
    }) {
        return Err(FitError::OutOfRange);
    }
    let t = match model {
        Model::Rigid => rotation::solve(obs, false)?,
        Model::Similarity => rotation::solve(obs, true)?,
        Model::Affine => affine::solve(obs)?,
        Model::Horizontal => horizontal::solve(obs, options)?,
    };
    if !(t.enu_from_lidar.iter().all(|v| v.is_finite()) && t.scale.is_finite()) {
        return Err(FitError::NotFinite);
    }
    if let Some(scale) = implausible_scale(model, &t.enu_from_lidar.fixed_view::<3, 3>(0, 0).into())
    {
        return Err(FitError::ImplausibleScale { model, scale });
    }
    Ok(t)
}

/// [`FitError::ImplausibleScale`] in words; a scale that is no number (references all at
/// one place: 0/0) says so rather than "scales the LiDAR by NaN".
fn scale_sentence(model: Model, scale: f64) -> String {
    if !scale.is_finite() || scale <= 1e-9 {
        return format!(
            "the {model} fit finds no scale: the references (or the LiDAR points) lie at one place or on one line; check the pairs' coordinates (two LiDAR points given one reference?)"
        );
    }
    format!(
        "the {model} fit scales the LiDAR by {scale:.4}: a sensor measuring metres scales by close to 1, and a scale outside 0.5 to 2 is not one, so a pair's coordinates are wrong (or the LiDAR points are not in metres)"
    )
}

/// How far a linear part may be from its model's form (documents carry 17 digits).
const FORM_TOLERANCE: f64 = 1e-6;

/// The scale of a linear part of `model`'s form, or a sentence saying how it is not of that
/// form: rigid, a rotation (scale 1); similarity, a rotation times one scale; horizontal, a
/// rotation times a scale in one plane and 1 across it (its singular values are s, s, 1 —
/// also after an ICP refinement rotated it); affine, any invertible matrix (its scale: the
/// cube root of the determinant's size). Used by the fit and by the document reader.
pub fn linear_part_scale(model: Model, linear: &Matrix3<f64>) -> Result<f64, String> {
    let det = linear.determinant();
    if !det.is_finite() || det.abs() <= 1e-12 {
        return Err(format!(
            "has a singular linear part (determinant {det:e}): it is not a sensor's pose"
        ));
    }
    let off_rotation = |scale: f64| {
        (linear.transpose() * linear / (scale * scale) - Matrix3::identity())
            .abs()
            .max()
    };
    match model {
        Model::Rigid => {
            let off = off_rotation(1.0);
            if off > FORM_TOLERANCE || det < 0.0 {
                return Err(format!(
                    "is not a rotation (RᵀR differs from I by {off:.1e}, determinant {det:.6}) but the model is rigid"
                ));
            }
            Ok(1.0)
        }
        Model::Similarity => {
            let scale = det.cbrt();
            let off = off_rotation(scale);
            if off > FORM_TOLERANCE || det < 0.0 {
                return Err(format!(
                    "is not a rotation times one scale (off by {off:.1e}) but the model is similarity"
                ));
            }
            Ok(scale)
        }
        Model::Horizontal => {
            let not_horizontal = || {
                "is not a rotation times a horizontal scale (its singular values are not s, s, 1) but the model is horizontal".to_string()
            };
            if det < 0.0 {
                return Err(not_horizontal());
            }
            let (_, sv, _) = svd3(linear, "horizontal scale").map_err(|e| e.to_string())?;
            let close = |a: f64, b: f64| (a - b).abs() <= FORM_TOLERANCE * a.abs().max(b.abs());
            let (a, b, c) = (sv[0], sv[1], sv[2]);
            if close(a, b) && close(c, 1.0) {
                Ok(a)
            } else if close(b, c) && close(a, 1.0) {
                Ok(b)
            } else {
                Err(not_horizontal())
            }
        }
        Model::Affine => Ok(det.abs().cbrt()),
    }
}

/// The scale of a model's linear part when it is not one a LiDAR measuring metres can have
/// (outside [`SCALE_RANGE`]), else `None`. Similarity and horizontal: their one scale.
/// Affine: the singular values of its action on the LiDAR's horizontal axes, the directions
/// roadside pairs span (its vertical column, across their near-plane, is often wild — the
/// condition warning covers that). Rigid: always 1. A linear part not of the model's form
/// ([`linear_part_scale`]) gives NaN.
pub fn implausible_scale(model: Model, linear: &Matrix3<f64>) -> Option<f64> {
    match model {
        Model::Rigid => None,
        Model::Similarity | Model::Horizontal => match linear_part_scale(model, linear) {
            Ok(scale) => (!SCALE_RANGE.contains(&scale)).then_some(scale),
            Err(_) => Some(f64::NAN),
        },
        Model::Affine => {
            let horizontal = DMatrix::from_fn(3, 2, |r, c| linear[(r, c)]);
            if !horizontal.iter().all(|v| v.is_finite()) {
                return Some(f64::NAN);
            }
            let Some(svd) = horizontal.try_svd(false, false, f64::EPSILON, MAX_SOLVER_ITERATIONS)
            else {
                return Some(f64::NAN);
            };
            svd.singular_values
                .iter()
                .copied()
                .find(|s| !SCALE_RANGE.contains(s))
        }
    }
}

/// Principal RMS spreads (largest first) of the LiDAR points about their weighted centroid.
pub(crate) fn principal_spreads(
    obs: &[Observation],
    weight: impl Fn(&Observation) -> f64,
) -> Result<Vector3<f64>, FitError> {
    let (centroid, total) = weighted_centroid(obs.iter().map(|o| (o.point_in_lidar, weight(o))));
    let mut cov = Matrix3::zeros();
    for o in obs {
        let d = o.point_in_lidar - centroid;
        cov += weight(o) * d * d.transpose();
    }
    cov /= total;
    let eigen = cov
        .try_symmetric_eigen(f64::EPSILON, MAX_SOLVER_ITERATIONS)
        .ok_or(FitError::NoConvergence {
            what: "spread of the LiDAR points",
        })?;
    let mut s: Vec<f64> = eigen
        .eigenvalues
        .iter()
        .map(|v| v.max(0.0).sqrt())
        .collect();
    s.sort_by(|a, b| b.total_cmp(a));
    Ok(Vector3::new(s[0], s[1], s[2]))
}

/// U, the singular values (descending) and Vᵀ.
pub(crate) type Svd3 = (Matrix3<f64>, Vector3<f64>, Matrix3<f64>);

/// U, the singular values (descending) and Vᵀ of a 3×3 matrix, by the general bidiagonal
/// SVD with an iteration cap (nalgebra's 3×3 special case squares the matrix and iterates
/// without a bound). `what` names the solve in the error.
pub(crate) fn svd3(m: &Matrix3<f64>, what: &'static str) -> Result<Svd3, FitError> {
    if !m.iter().all(|v| v.is_finite()) {
        return Err(FitError::NotFinite);
    }
    let svd = DMatrix::from_column_slice(3, 3, m.as_slice())
        .try_svd(true, true, f64::EPSILON, MAX_SOLVER_ITERATIONS)
        .ok_or(FitError::NoConvergence { what })?;
    match (svd.u, svd.v_t) {
        (Some(u), Some(v_t)) => Ok((
            Matrix3::from_column_slice(u.as_slice()),
            Vector3::from_column_slice(svd.singular_values.as_slice()),
            Matrix3::from_column_slice(v_t.as_slice()),
        )),
        _ => Err(FitError::NoConvergence { what }),
    }
}

/// The least-squares solution of `a·x = b` by a bounded SVD; singular values below
/// `eps` × the largest are dropped.
pub(crate) fn least_squares(
    a: DMatrix<f64>,
    b: &DVector<f64>,
    eps: f64,
    what: &'static str,
) -> Result<DVector<f64>, FitError> {
    if !(a.iter().all(|v| v.is_finite()) && b.iter().all(|v| v.is_finite())) {
        return Err(FitError::NotFinite);
    }
    let svd = a
        .clone()
        .try_svd(true, true, f64::EPSILON, MAX_SOLVER_ITERATIONS)
        .ok_or(FitError::NoConvergence { what })?;
    let largest = svd.singular_values.max();
    let solve = |rhs: &DVector<f64>| {
        svd.solve(rhs, eps * largest)
            .map_err(|_| FitError::NoConvergence { what })
    };
    let mut x = solve(b)?;
    // nalgebra's SVD stops short of full precision when singular values lie close together
    // (seen: 4e-8 relative error at condition 30); two steps of iterative refinement on the
    // residual bring the solution to rounding, as a QR solve would.
    for _ in 0..2 {
        let residual = b - &a * &x;
        x += solve(&residual)?;
    }
    if x.iter().all(|v| v.is_finite()) {
        Ok(x)
    } else {
        Err(FitError::NotFinite)
    }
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
