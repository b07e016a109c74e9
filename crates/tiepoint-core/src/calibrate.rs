//! A calibration from reference pairs: the fit, every pair's residual and leave-one-out
//! residual, outliers, check-point statistics and the sensor pose.

use std::ops::ControlFlow;

use nalgebra::{Matrix4, Vector3};

use crate::calibration::{
    CalibrationDocument, FORMAT, LidarFrame, PairRecord, VERSION, VerticalRecord, finite_or_max,
    rows,
};
use crate::fit::{self, FitError, Model, Observation, SolveOptions, Transform};
use crate::geodesy::GeoidModel;
use crate::geodesy::{Geodetic, LocalFrame};
use crate::level::Level;
use crate::pairs::{Pair, Role, Source};
use crate::pose::SensorPose;

pub use crate::accuracy::{CheckStats, Residual, Rmse, Vertical, VerticalSource};

/// The outlier rule: a pair is flagged when its leave-one-out offset exceeds
/// `OUTLIER_FACTOR` × the median leave-one-out offset of the fit pairs, `OUTLIER_FACTOR` ×
/// its own σ (√(2σ_h² + σ_v²), the source's default σ when none is given), and
/// `OUTLIER_FLOOR_M`, so that neither centimetre scatter nor a basemap click's metre-level
/// uncertainty is called a mis-click.
pub const OUTLIER_FACTOR: f64 = 3.0;
/// Smallest leave-one-out offset (m) ever flagged as an outlier; see [`OUTLIER_FACTOR`].
pub const OUTLIER_FLOOR_M: f64 = 0.05;

/// How to calibrate: the model and the frame it is fitted in.
#[derive(Clone, Debug, PartialEq)]
pub struct CalibrateOptions {
    /// The LiDAR → ENU transform model to fit.
    pub model: Model,
    /// Origin of the local ENU frame; default: the centroid of the fit pairs' references.
    pub origin: Option<Geodetic>,
    /// Height of the LiDAR origin above the ground (the origin's height), metres: the
    /// vertical for the horizontal model when no pair has a height.
    pub sensor_height_m: Option<f64>,
    /// The ground's height under the pairs, for pairs without heights (map clicks): the
    /// height of the frame's origin when no pair has one and no origin is given.
    pub ground: Option<GroundHeight>,
    /// Horizontal model: fit a scale too.
    pub horizontal_scale: bool,
    /// For a model that needs heights: fit pairs without one are checked horizontally
    /// instead of refusing the fit (the app, where unticking one height must not remove the
    /// fit); off, such pairs are an error ([`CalibrateError::MissingHeights`]).
    pub heightless_as_check: bool,
    /// Horizontal model: the sensor's level found from its ground ([`crate::level`]); None
    /// takes the sensor as level. The other models fit their own tilt and ignore it.
    pub level: Option<Level>,
}

impl CalibrateOptions {
    /// Defaults for `model`: origin at the pairs' centroid, no sensor height, no horizontal scale.
    pub fn new(model: Model) -> Self {
        Self {
            model,
            origin: None,
            sensor_height_m: None,
            ground: None,
            horizontal_scale: false,
            heightless_as_check: false,
            level: None,
        }
    }
}

/// A height of the ground, as the user knows it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum GroundHeight {
    /// Above the WGS 84 ellipsoid, m (a GNSS receiver's height).
    Ellipsoidal(f64),
    /// Above the geoid ("above sea level": a map, a benchmark, an elevation model), m.
    Orthometric {
        /// The height, m.
        h_m: f64,
        /// The geoid that relates it to the ellipsoid.
        geoid: GeoidModel,
    },
}

impl GroundHeight {
    /// The ellipsoidal height at a place; None where the geoid has no value.
    pub fn ellipsoidal_at(&self, lat_deg: f64, lon_deg: f64) -> Option<f64> {
        match *self {
            GroundHeight::Ellipsoidal(h) => Some(h),
            GroundHeight::Orthometric { h_m, geoid } => geoid.ellipsoidal_m(lat_deg, lon_deg, h_m),
        }
    }
}

/// The pairs as the fit uses them: with [`CalibrateOptions::heightless_as_check`] and a
/// model that needs heights, fit pairs without a height become check pairs (borrowed
/// unchanged otherwise). The document records these roles, so it says what was done.
pub fn effective_pairs<'a>(
    pairs: &'a [Pair],
    options: &CalibrateOptions,
) -> std::borrow::Cow<'a, [Pair]> {
    let demote = |p: &Pair| p.is_fit() && p.h_m.is_none();
    if !(options.heightless_as_check && options.model.needs_heights() && pairs.iter().any(demote)) {
        return std::borrow::Cow::Borrowed(pairs);
    }
    std::borrow::Cow::Owned(
        pairs
            .iter()
            .map(|p| {
                let mut q = p.clone();
                if demote(p) {
                    q.role = Role::Check;
                }
                q
            })
            .collect(),
    )
}

/// The fit's verdict on one pair with a LiDAR point.
#[derive(Clone, Debug, PartialEq)]
pub struct PairResult {
    /// The pair's index in the input (unpicked pairs have no result).
    pub index: usize,
    /// Transformed LiDAR point minus reference, ENU m.
    pub residual: Residual,
    /// Residual when the pair is predicted by a fit without it (for check and disabled pairs
    /// the plain residual, which already is out of sample). `None` when the remaining pairs
    /// cannot be fitted.
    pub loo_residual: Option<Residual>,
    /// Flagged by the outlier rule ([`OUTLIER_FACTOR`], [`OUTLIER_FLOOR_M`]): a likely mis-click.
    pub outlier: bool,
}

/// A fitted calibration: the transform, the sensor pose and how well the pairs agree.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// The model that was fitted.
    pub model: Model,
    /// The local ENU frame the transform maps into (its origin: see [`CalibrateOptions::origin`]).
    pub frame: LocalFrame,
    /// LiDAR → ENU in `frame`.
    pub transform: Transform,
    /// LiDAR → ECEF (EPSG:4978), 4×4, column vectors.
    pub ecef_from_lidar: Matrix4<f64>,
    /// The sensor's position (WGS 84) and attitude.
    pub sensor: SensorPose,
    /// True when the fit used σ-derived weights.
    pub weighted: bool,
    /// RMSE of the fit pairs' residuals, m.
    pub rmse: Rmse,
    /// Leave-one-out RMSE of the fit pairs, m; `None` when too few pairs remain to refit.
    pub loo_rmse: Option<Rmse>,
    /// Offsets of the check pairs; `None` without check pairs.
    pub check: Option<CheckStats>,
    /// One result per pair with a LiDAR point, in input order.
    pub pairs: Vec<PairResult>,
    /// Sentences about doubtful results (poor conditioning, outliers, scale), for the user.
    pub warnings: Vec<FitWarning>,
    /// Where the heights come from.
    pub vertical: Vertical,
    /// The level the horizontal model was given (roll and pitch from the ground); None when
    /// the sensor was taken as level or the model fits its own tilt.
    pub level: Option<Level>,
}

impl Calibration {
    /// Where the heights come from, as a phrase for the window and the terminal ("the fit
    /// pairs' ellipsoidal heights", "the ground at 120.000 m above sea level (EGM96) = …").
    pub fn heights_sentence(&self) -> String {
        let v = &self.vertical;
        let above = v
            .sensor_height_m
            .map_or(String::new(), |h| format!(", the sensor {h:.2} m above it"));
        let ground_h = v.ground_ellipsoidal_m.unwrap_or(self.frame.origin().h_m);
        match v.source {
            VerticalSource::Pairs => "the fit pairs' ellipsoidal heights".into(),
            VerticalSource::Origin => format!(
                "the origin's height as given ({:.3} m ellipsoidal){above}",
                self.frame.origin().h_m
            ),
            VerticalSource::Ground => match (v.ground_orthometric_m, v.geoid) {
                (Some(h), Some(g)) => format!(
                    "the ground at {h:.3} m above sea level ({}) = {ground_h:.3} m ellipsoidal{above}",
                    g.name().to_ascii_uppercase()
                ),
                _ => format!("the ground at {ground_h:.3} m ellipsoidal{above}"),
            },
            VerticalSource::Unknown => "NOTHING: heights are relative to h = 0 m and off by the site's height; give the ground's height above sea level".into(),
        }
    }
}

/// Why [`calibrate`] could not produce a calibration.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CalibrateError {
    /// The solver refused the pairs.
    #[error(transparent)]
    Fit(#[from] FitError),
    /// A model that needs heights ([`Model::needs_heights`]) got fit pairs without one.
    #[error("the {model} model needs an ellipsoidal height on every fit pair; {} have none ({}); give heights, set those pairs to role `check`, or use the horizontal model", ids.len(), ids.join(", "))]
    MissingHeights {
        /// The model asked for.
        model: Model,
        /// The ids of the fit pairs without a height.
        ids: Vec<String>,
    },
    /// A pair's coordinates are NaN or infinite.
    #[error("pair `{id}` has a non-finite coordinate")]
    NotFinite {
        /// The pair's id.
        id: String,
    },
    /// The fit fails with this pair and succeeds without it: the pair is almost surely wrong.
    #[error(
        "the {model} fit fails with pair `{id}` in it ({source}); without it the other pairs fit with an RMSE of {rmse_m:.3} m: check its coordinates (a mistyped digit?) or disable it"
    )]
    PairBreaksFit {
        /// The model asked for.
        model: Model,
        /// The id of the pair that breaks the fit.
        id: String,
        /// RMSE of the fit without the pair, m.
        rmse_m: f64,
        /// Why the fit with the pair failed.
        source: FitError,
    },
    /// The fit succeeded but its calibration is not one a sensor can have (the validating
    /// reader, [`crate::calibration::CalibrationDocument::validate`], would refuse it), and
    /// no single pair's removal makes it usable.
    #[error(
        "the {model} fit is not usable: `{field}` {message}; no single pair's removal makes it usable, so several pairs are wrong: check their coordinates"
    )]
    Unusable {
        /// The model asked for.
        model: Model,
        /// The calibration document's field at fault.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The fit with this pair is not usable (as [`Self::Unusable`]) and without it it is: the
    /// pair is almost surely wrong.
    #[error(
        "the {model} fit with pair `{id}` in it is not usable (`{field}` {message}); without it the other pairs fit with an RMSE of {rmse_m:.3} m: check its coordinates (a mistyped digit?) or disable it"
    )]
    PairMakesUnusable {
        /// The model asked for.
        model: Model,
        /// The id of the pair that makes the fit unusable.
        id: String,
        /// RMSE of the fit without the pair, m.
        rmse_m: f64,
        /// The calibration document's field at fault with the pair in.
        field: String,
        /// What is wrong with it.
        message: String,
    },
    /// The progress callback returned `Break`.
    #[error("the calibration was cancelled")]
    Cancelled,
}

impl CalibrateError {
    /// The pair the error singles out as wrong, if it names one.
    pub fn suspect_pair(&self) -> Option<&str> {
        match self {
            Self::PairBreaksFit { id, .. } | Self::PairMakesUnusable { id, .. } => Some(id),
            _ => None,
        }
    }
}

/// What a fit that succeeded is worth knowing about. `Display` gives the sentence a user
/// reads; callers add how to act in their own terms (the CLI names its flags).
#[derive(Clone, Debug, PartialEq)]
pub enum FitWarning {
    /// No reference has a height and no origin was given: heights are relative to the
    /// ellipsoid.
    NoHeightsNoOrigin,
    /// The pairs are nearly collinear (or, for affine, coplanar).
    PoorGeometry {
        /// The model fitted.
        model: Model,
        /// The condition number of the pairs' LiDAR spread.
        condition: f64,
    },
    /// The affine fit mirrors the vertical.
    AffineMirrors {
        /// The determinant of the linear part.
        determinant: f64,
    },
    /// The horizontal model fitted without any height: the sensor height placed it.
    HorizontalWithoutHeights {
        /// The sensor height above the origin used, m.
        sensor_height_m: f64,
        /// The origin's ellipsoidal height, m.
        origin_h_m: f64,
    },
    /// Some fit pairs have no leave-one-out residual (the rest cannot be fitted without them).
    LeaveOneOutFailed {
        /// Pairs without one.
        failed: usize,
        /// Fit pairs.
        of: usize,
    },
    /// Too few pairs to judge outliers.
    TooFewForOutliers {
        /// The model fitted.
        model: Model,
        /// Fit pairs with leave-one-out residuals it needs for that.
        needed: usize,
    },
    /// Pairs that lie far from where the others put them: likely mis-clicks.
    PossibleMisclick {
        /// Their ids.
        ids: Vec<String>,
        /// The offset beyond which a pair is flagged, m.
        threshold_m: f64,
    },
    /// Fit pairs without a height, checked horizontally instead of fitted
    /// ([`CalibrateOptions::heightless_as_check`]).
    HeightlessChecked {
        /// The model fitted.
        model: Model,
        /// Their ids.
        ids: Vec<String>,
    },
    /// Affine fit pairs without a height (basemap clicks): the vertical rests on the others.
    AffineHeightless {
        /// How many.
        pairs: usize,
    },
    /// The sensor's height given and the levelling's ground under it disagree.
    HeightDisagrees {
        /// The height given, m.
        given_m: f64,
        /// The height above the ground the levelling found, m.
        levelled_m: f64,
    },
    /// The levelling's tilt is uncertain beyond [`LEVEL_UNCERTAIN_DEG`]: the ground around
    /// the sensor is not one level plane (a slope, a bank), so heights away from it are not
    /// to be trusted.
    LevelUncertain {
        /// One-sigma of the tilt, degrees.
        sigma_deg: f64,
    },
}

/// A levelling less certain than this (one-sigma of the tilt, degrees) is said: 1° is
/// 0.9 m of height 50 m from the sensor.
pub const LEVEL_UNCERTAIN_DEG: f64 = 1.0;

/// A given sensor height and the levelling's disagree beyond this, m: one of them is not the
/// LiDAR's height above the ground it stands on.
pub const HEIGHT_DISAGREEMENT_M: f64 = 0.3;

impl std::fmt::Display for FitWarning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::NoHeightsNoOrigin => f.write_str(
                "no pair has a height and neither the ground's height nor an origin was given: heights are relative to the ellipsoid (h = 0 m), so every mapped and exported height is off by the site's height (tens to hundreds of metres); give the ground's height above sea level (EGM96) or its ellipsoidal height",
            ),
            Self::PoorGeometry {
                model: Model::Affine,
                condition,
            } => write!(
                f,
                "the pairs are nearly coplanar (condition number {condition:.0}): the affine model's vertical column is poorly determined; add pairs at other heights or use the rigid model"
            ),
            Self::PoorGeometry { condition, .. } => write!(
                f,
                "the pairs are nearly collinear (condition number {condition:.0}): the rotation about their line is poorly determined; add pairs away from the line"
            ),
            Self::AffineMirrors { determinant } => write!(
                f,
                "the affine fit mirrors the LiDAR's vertical (determinant {determinant:.3}): points off the pairs' near-plane map wrongly; use the rigid model or add pairs well above or below the others"
            ),
            Self::HorizontalWithoutHeights {
                sensor_height_m,
                origin_h_m,
            } => write!(
                f,
                "no fit pair has a height: the sensor is placed {sensor_height_m:.2} m above the frame origin's height ({origin_h_m:.2} m)"
            ),
            Self::LeaveOneOutFailed { failed, of } => write!(
                f,
                "{failed} of {of} fit pairs have no leave-one-out residual: without them the rest cannot be fitted; add pairs"
            ),
            Self::TooFewForOutliers { model, needed } => write!(
                f,
                "too few pairs to judge outliers: the {model} model needs {needed} fit pairs with leave-one-out residuals for that; with fewer, one mis-click cannot be seen: add pairs"
            ),
            Self::PossibleMisclick { ids, threshold_m } => {
                let many = ids.len() > 1;
                let (it, s) = if many { ("them", "") } else { ("it", "s") };
                write!(
                    f,
                    "possible mis-click: {} {} lie{s} more than {threshold_m:.2} m (3× the typical leave-one-out offset) from where the other pairs put {it}; check {it} or disable {it}",
                    if many { "pairs" } else { "pair" },
                    ids.join(", "),
                )
            }
            Self::HeightlessChecked { model, ids } => {
                let many = ids.len() > 1;
                write!(
                    f,
                    "{} {} {} no height: the {model} model needs one, so {} checked horizontally, not fitted; tick h and give {} height to fit {}",
                    if many { "pairs" } else { "pair" },
                    ids.join(", "),
                    if many { "have" } else { "has" },
                    if many { "they are" } else { "it is" },
                    if many { "their" } else { "its" },
                    if many { "them" } else { "it" },
                )
            }
            Self::HeightDisagrees {
                given_m,
                levelled_m,
            } => write!(
                f,
                "the sensor's height was given as {given_m:.2} m, but the levelling finds the ground {levelled_m:.2} m below it: one of them is not the LiDAR's height above the ground it stands on (a kerb, a verge, a slope); {given_m:.2} m is used — check the height typed, or leave it out to take the levelling's"
            ),
            Self::LevelUncertain { sigma_deg } => write!(
                f,
                "the levelling is uncertain (tilt ± {sigma_deg:.1}°, {:.1} m of height 50 m from the sensor): the ground around the sensor is not one level plane (a slope, a bank); heights away from the sensor follow that tilt — give pairs with heights (a survey) to fit the tilt instead",
                50.0 * sigma_deg.to_radians().tan()
            ),
            Self::AffineHeightless { pairs } => write!(
                f,
                "{pairs} fit pair{} no height (basemap clicks): the affine model's vertical part rests on the others only",
                if *pairs == 1 { " has" } else { "s have" }
            ),
        }
    }
}

/// Progress of long work: `(done, total)` steps; `Break` cancels it.
pub type ProgressFn<'a> = &'a mut dyn FnMut(usize, usize) -> ControlFlow<()>;

/// Default 1-σ (horizontal, vertical) by source, metres, for pairs without σ when some
/// pairs have one: survey GNSS (Trimble R2 class, with the click), a basemap click, other.
fn default_sigma(source: Source) -> (f64, f64) {
    match source {
        Source::Gnss | Source::Auto => (0.02, 0.03),
        Source::Map => (0.5, 1.0),
        Source::Image => (0.3, 1.0),
        Source::Manual => (0.05, 0.05),
    }
}

/// Fits `options.model` to the enabled fit pairs with a LiDAR point, with residuals,
/// leave-one-out residuals, outlier flags and the sensor pose.
pub fn calibrate(
    pairs: &[Pair],
    options: &CalibrateOptions,
) -> Result<Calibration, CalibrateError> {
    calibrate_with_progress(pairs, options, &mut |_, _| ControlFlow::Continue(()))
}

/// [`calibrate`], reporting the leave-one-out fits (one per fit pair) to `progress`, which
/// may cancel them.
pub fn calibrate_with_progress(
    pairs: &[Pair],
    options: &CalibrateOptions,
    progress: ProgressFn<'_>,
) -> Result<Calibration, CalibrateError> {
    run(pairs, options, Some(progress))
}

/// The fit and its residuals without the leave-one-out study (no leave-one-out residuals,
/// no outlier flags): for callers that only need the transform and plain residuals many
/// times over, such as the sensitivity study.
pub fn calibrate_without_loo(
    pairs: &[Pair],
    options: &CalibrateOptions,
) -> Result<Calibration, CalibrateError> {
    run(pairs, options, None)
}

/// The fit before its residuals: the frame, the observations and the transform (or why
/// the solver refused them).
struct Solved {
    frame: LocalFrame,
    fit_idx: Vec<usize>,
    obs: Vec<Option<Observation>>,
    fit_obs: Vec<Observation>,
    weighted: bool,
    solve_options: SolveOptions,
    transform: Result<Transform, FitError>,
    warnings: Vec<FitWarning>,
}

/// Frames, observes and solves the (effective) `pairs`; errors in the pairs themselves
/// (too few, missing heights, not finite) are returned, the solver's own in `transform`.
fn solve_pairs(pairs: &[Pair], options: &CalibrateOptions) -> Result<Solved, CalibrateError> {
    let model = options.model;
    let fit_idx = fit_pairs(pairs, model)?;
    let mut warnings = Vec::new();
    let frame = LocalFrame::new(options.origin.unwrap_or_else(|| {
        centroid_origin(
            fit_idx.iter().map(|&i| &pairs[i]),
            options.ground,
            &mut warnings,
        )
    }));
    let weighted = pairs
        .iter()
        .any(|p| p.sigma_h_m.is_some() || p.sigma_v_m.is_some());
    // Unpicked pairs (no LiDAR half) have no observation and no result.
    let obs: Vec<Option<Observation>> = pairs
        .iter()
        .map(|p| observation(p, &frame, weighted))
        .collect();
    let fit_obs: Vec<Observation> = fit_idx.iter().filter_map(|&i| obs[i]).collect();
    // The horizontal model's fallback vertical: the sensor height above the origin (ground).
    let solve_options = SolveOptions {
        horizontal_scale: options.horizontal_scale,
        sensor_up_m: options.sensor_height_m,
        level: options
            .level
            .as_ref()
            .filter(|_| model == Model::Horizontal)
            .map(|l| l.rotation()),
    };
    let transform = fit::solve(model, &fit_obs, &solve_options);
    Ok(Solved {
        frame,
        fit_idx,
        obs,
        fit_obs,
        weighted,
        solve_options,
        transform,
        warnings,
    })
}

/// A calibration of `transform` in `frame` with no residuals yet.
fn bare_calibration(model: Model, frame: LocalFrame, transform: Transform) -> Calibration {
    let ecef_from_lidar = frame.ecef_from_enu_matrix() * transform.enu_from_lidar;
    let sensor = SensorPose::from_enu_from_lidar(&frame, &transform.enu_from_lidar);
    Calibration {
        model,
        frame,
        transform,
        ecef_from_lidar,
        sensor,
        weighted: false,
        rmse: Rmse::default(),
        loo_rmse: None,
        check: None,
        pairs: Vec::new(),
        warnings: Vec::new(),
        vertical: Vertical::from_pairs(),
        level: None,
    }
}

/// Whether the calibration of `transform` is one the validating document reader accepts
/// (a sensor on the Earth, a plausible scale, …): the field at fault and a sentence if not.
fn usability(
    model: Model,
    frame: &LocalFrame,
    transform: &Transform,
) -> Result<(), (String, String)> {
    let cal = bare_calibration(model, *frame, *transform);
    crate::calibration::CalibrationDocument::new(&cal, &[], "").validate()
}

/// Why the fit of all the pairs could not be used.
enum Failure {
    /// The solver refused them.
    Fit(FitError),
    /// The solved calibration is not usable: the document field at fault and a sentence.
    Unusable(String, String),
}

fn run(
    pairs: &[Pair],
    options: &CalibrateOptions,
    mut loo: Option<ProgressFn<'_>>,
) -> Result<Calibration, CalibrateError> {
    let model = options.model;
    let given = pairs;
    let pairs = &*effective_pairs(given, options);
    let Solved {
        frame,
        fit_idx,
        obs,
        fit_obs,
        weighted,
        solve_options,
        transform,
        warnings: frame_warnings,
    } = solve_pairs(pairs, options)?;
    let vertical = vertical_of(options, &fit_obs, &frame);
    let failure = match transform {
        Ok(t) => match usability(model, &frame, &t) {
            Ok(()) => Ok(t),
            Err((field, message)) => Err(Failure::Unusable(field, message)),
        },
        Err(e) => Err(Failure::Fit(e)),
    };
    let transform = match failure {
        Ok(t) => t,
        // The full calibration names the pair that breaks it (one more fit per pair, as
        // the leave-one-out study); the bare one, fitted many times over, does not.
        Err(failure) => {
            return Err(match loo.as_mut() {
                Some(progress) => name_breaking_pair(pairs, options, failure, progress)?,
                None => failure.into_error(model),
            });
        }
    };
    let mut warnings = Vec::new();
    let checked: Vec<String> = (0..pairs.len())
        .filter(|&i| given[i].is_fit() && !pairs[i].is_fit())
        .map(|i| pairs[i].id.clone())
        .collect();
    if !checked.is_empty() {
        warnings.push(FitWarning::HeightlessChecked {
            model,
            ids: checked,
        });
    }
    warnings.extend(frame_warnings);
    warnings.extend(transform_warnings(&transform, options, &frame, &fit_obs));

    let mut results: Vec<PairResult> = obs
        .iter()
        .enumerate()
        .filter_map(|(i, o)| {
            o.map(|o| PairResult {
                index: i,
                residual: residual_of(&transform, &o),
                loo_residual: None,
                outlier: false,
            })
        })
        .collect();
    // Pair index → its result's position.
    let mut slot: Vec<Option<usize>> = vec![None; pairs.len()];
    for (k, r) in results.iter().enumerate() {
        slot[r.index] = Some(k);
    }
    let loo_failures = match loo.as_mut() {
        Some(progress) => leave_one_out(
            model,
            (&solve_options, &transform),
            (&fit_idx, &fit_obs),
            (&obs, &slot),
            &mut results,
            progress,
        )?,
        None => 0,
    };
    for r in results.iter_mut() {
        if !pairs[r.index].is_fit() {
            r.loo_residual = Some(r.residual);
        }
    }
    if loo_failures > 0 {
        warnings.push(FitWarning::LeaveOneOutFailed {
            failed: loo_failures,
            of: fit_idx.len(),
        });
    }

    if loo.is_some() {
        flag_outliers(pairs, &mut results, model, &mut warnings);
    }

    let fit_results = || fit_idx.iter().filter_map(|&i| slot[i]).map(|k| &results[k]);
    let rmse = Rmse::of(fit_results().map(|r| &r.residual)).unwrap_or_default();
    let loo_rmse = Rmse::of(fit_results().filter_map(|r| r.loo_residual.as_ref()));
    let check = check_stats(
        results
            .iter()
            .filter(|r| pairs[r.index].is_check())
            .map(|r| &r.residual),
    );

    let ecef_from_lidar = frame.ecef_from_enu_matrix() * transform.enu_from_lidar;
    let sensor = SensorPose::from_enu_from_lidar(&frame, &transform.enu_from_lidar);
    Ok(Calibration {
        model,
        frame,
        transform,
        ecef_from_lidar,
        sensor,
        weighted,
        rmse,
        loo_rmse,
        check,
        pairs: results,
        warnings,
        vertical,
        level: options.level.clone().filter(|_| model == Model::Horizontal),
    })
}

/// Transformed LiDAR point minus reference, ENU metres (no vertical without a height).
fn residual_of(t: &Transform, o: &Observation) -> Residual {
    let d: Vector3<f64> = t.apply(&o.point_in_lidar) - o.point_in_enu;
    Residual {
        e: d.x,
        n: d.y,
        u: o.has_height.then_some(d.z),
    }
}

/// The fit pairs' indices, after the checks every fit needs: finite numbers, enough fit
/// pairs for the model, heights where the model needs them.
fn fit_pairs(pairs: &[Pair], model: Model) -> Result<Vec<usize>, CalibrateError> {
    for p in pairs {
        if !(p.point_in_lidar.iter().flatten().all(|v| v.is_finite())
            && p.lat_deg.is_finite()
            && p.lon_deg.is_finite()
            && p.h_m.is_none_or(f64::is_finite))
        {
            return Err(CalibrateError::NotFinite { id: p.id.clone() });
        }
    }
    let fit_idx: Vec<usize> = (0..pairs.len()).filter(|&i| pairs[i].is_fit()).collect();
    if fit_idx.len() < model.min_pairs() {
        return Err(FitError::TooFewPairs {
            model,
            needed: model.min_pairs(),
            got: fit_idx.len(),
        }
        .into());
    }
    if model.needs_heights() {
        let ids: Vec<String> = fit_idx
            .iter()
            .filter(|&&i| pairs[i].h_m.is_none())
            .map(|&i| pairs[i].id.clone())
            .collect();
        if !ids.is_empty() {
            return Err(CalibrateError::MissingHeights { model, ids });
        }
    }
    Ok(fit_idx)
}

/// What the fitted transform itself warns about: poor geometry, a mirrored affine, a
/// horizontal fit placed by the sensor height alone.
fn transform_warnings(
    transform: &Transform,
    options: &CalibrateOptions,
    frame: &LocalFrame,
    fit_obs: &[Observation],
) -> Vec<FitWarning> {
    let model = options.model;
    let mut warnings = Vec::new();
    if transform.condition_number > model.condition_warning() {
        warnings.push(FitWarning::PoorGeometry {
            model,
            condition: transform.condition_number,
        });
    }
    let det = transform
        .enu_from_lidar
        .fixed_view::<3, 3>(0, 0)
        .determinant();
    if model == Model::Affine && det < 0.0 {
        warnings.push(FitWarning::AffineMirrors { determinant: det });
    }
    let heightless = fit_obs.iter().filter(|o| !o.has_height).count();
    if model == Model::Affine && heightless > 0 {
        warnings.push(FitWarning::AffineHeightless { pairs: heightless });
    }
    if model == Model::Horizontal
        && let (Some(given_m), Some(level)) = (options.sensor_height_m, &options.level)
        && (given_m - level.above_ground_m).abs() > HEIGHT_DISAGREEMENT_M
    {
        warnings.push(FitWarning::HeightDisagrees {
            given_m,
            levelled_m: level.above_ground_m,
        });
    }
    if model == Model::Horizontal
        && let Some(level) = &options.level
        && level.sigma_deg > LEVEL_UNCERTAIN_DEG
    {
        warnings.push(FitWarning::LevelUncertain {
            sigma_deg: level.sigma_deg,
        });
    }
    // With the ground's height given, where the sensor's comes from is no doubt: the
    // calibration's `vertical` says it.
    if model == Model::Horizontal
        && !fit_obs.iter().any(|o| o.has_height)
        && options.ground.is_none()
    {
        warnings.push(FitWarning::HorizontalWithoutHeights {
            sensor_height_m: options.sensor_height_m.unwrap_or_default(),
            origin_h_m: frame.origin().h_m,
        });
    }
    warnings
}

/// Each fit pair predicted by a fit without it: sets `loo_residual` in `results` (where the
/// pair's result is `slot[i]`), reporting one step per pair to `progress`. Returns how many
/// pairs the others could not be fitted without.
///
/// From [`FAST_LOO_MIN_PAIRS`] fit pairs on, the models with a closed form take each pair's
/// leave-one-out residual from the full fit (`fit::leave_one_out_residuals`: O(n), where n
/// refits are O(n²) — 1,000 pairs in milliseconds, not a second); a pair it cannot take is
/// refitted as before.
fn leave_one_out(
    model: Model,
    (solve_options, transform): (&SolveOptions, &Transform),
    (fit_idx, fit_obs): (&[usize], &[Observation]),
    (obs, slot): (&[Option<Observation>], &[Option<usize>]),
    results: &mut [PairResult],
    progress: ProgressFn<'_>,
) -> Result<usize, CalibrateError> {
    let closed_form = (fit_obs.len() >= FAST_LOO_MIN_PAIRS)
        .then(|| fit::leave_one_out_residuals(model, fit_obs, transform))
        .flatten();
    let mut failures = 0;
    for (k, &i) in fit_idx.iter().enumerate() {
        if progress(k, fit_idx.len()).is_break() {
            return Err(CalibrateError::Cancelled);
        }
        if let (Some(Some(d)), Some(at), Some(o)) =
            (closed_form.as_ref().map(|c| c[k]), slot[i], obs[i])
        {
            results[at].loo_residual = Some(Residual {
                e: d.x,
                n: d.y,
                u: o.has_height.then_some(d.z),
            });
            continue;
        }
        let others = all_but(fit_obs, k);
        match (fit::solve(model, &others, solve_options), slot[i], obs[i]) {
            (Ok(t), Some(k), Some(o)) => results[k].loo_residual = Some(residual_of(&t, &o)),
            _ => failures += 1,
        }
    }
    Ok(failures)
}

/// Fit pairs from which leave-one-out takes the closed form: with fewer, one pair moves the
/// fit too much for a single step, and n refits are cheap anyway.
const FAST_LOO_MIN_PAIRS: usize = 30;

/// Every observation but the `k`-th (leave-one-out, and naming the pair that breaks a fit).
fn all_but(obs: &[Observation], k: usize) -> Vec<Observation> {
    obs.iter()
        .enumerate()
        .filter(|&(j, _)| j != k)
        .map(|(_, o)| *o)
        .collect()
}

impl Failure {
    /// The error when no pair is to blame.
    fn into_error(self, model: Model) -> CalibrateError {
        match self {
            Failure::Fit(e) => e.into(),
            Failure::Unusable(field, message) => CalibrateError::Unusable {
                model,
                field,
                message,
            },
        }
    }
}

/// When the fit of all the (effective) `pairs` fails (no convergence, not finite, a wild
/// scale) or comes out unusable (a sensor 60 km under the ground), the pair whose removal
/// lets the others fit usably and best is named: a single mistyped coordinate is the usual
/// cause. Each trial refits in its own frame (the centroid moves with a blunder), one step
/// per fit pair to `progress`, which may cancel. Otherwise the failure stands.
fn name_breaking_pair(
    pairs: &[Pair],
    options: &CalibrateOptions,
    failure: Failure,
    progress: ProgressFn<'_>,
) -> Result<CalibrateError, CalibrateError> {
    let model = options.model;
    if let Failure::Fit(error) = &failure
        && !matches!(
            error,
            FitError::NoConvergence { .. }
                | FitError::NotFinite
                | FitError::OutOfRange
                | FitError::ImplausibleScale { .. }
        )
    {
        return Ok(failure.into_error(model));
    }
    let fit_idx: Vec<usize> = (0..pairs.len()).filter(|&i| pairs[i].is_fit()).collect();
    let mut best: Option<(usize, f64)> = None;
    let mut trial = pairs.to_vec();
    for (step, &i) in fit_idx.iter().enumerate() {
        if progress(step, fit_idx.len()).is_break() {
            return Err(CalibrateError::Cancelled);
        }
        trial[i].enabled = false;
        let solved = solve_pairs(&trial, options);
        trial[i].enabled = pairs[i].enabled;
        let Ok(Solved {
            frame,
            fit_obs,
            transform: Ok(t),
            ..
        }) = solved
        else {
            continue;
        };
        if usability(model, &frame, &t).is_err() {
            continue;
        }
        // 3-D where the reference has a height, horizontal otherwise (as the residuals).
        let sq: f64 = fit_obs
            .iter()
            .map(|o| {
                let d = t.apply(&o.point_in_lidar) - o.point_in_enu;
                if o.has_height {
                    d.norm_squared()
                } else {
                    d.xy().norm_squared()
                }
            })
            .sum();
        let rmse = (sq / fit_obs.len() as f64).sqrt();
        if rmse.is_finite() && best.is_none_or(|(_, b)| rmse < b) {
            best = Some((i, rmse));
        }
    }
    let Some((i, rmse_m)) = best else {
        return Ok(failure.into_error(model));
    };
    let id = pairs[i].id.clone();
    Ok(match failure {
        Failure::Fit(source) => CalibrateError::PairBreaksFit {
            model,
            id,
            rmse_m,
            source,
        },
        Failure::Unusable(field, message) => CalibrateError::PairMakesUnusable {
            model,
            id,
            rmse_m,
            field,
            message,
        },
    })
}

fn observation(p: &Pair, frame: &LocalFrame, weighted: bool) -> Option<Observation> {
    let point_in_lidar = p.lidar()?;
    let h = p.h_m.unwrap_or(frame.origin().h_m);
    let point_in_enu = frame.forward(&Geodetic::lat_lon_h(p.lat_deg, p.lon_deg, h));
    let (weight_h, weight_v) = if weighted {
        let (dh, dv) = default_sigma(p.source);
        let sh = p.sigma_h_m.unwrap_or(dh);
        let sv = p.sigma_v_m.unwrap_or(dv);
        (1.0 / (sh * sh), 1.0 / (sv * sv))
    } else {
        (1.0, 1.0)
    };
    Some(Observation {
        point_in_lidar,
        point_in_enu,
        has_height: p.h_m.is_some(),
        weight_h,
        weight_v,
    })
}

/// The ECEF centroid of the references, back on the ellipsoid. References without a height
/// take the mean height of those with one, else 0 m (the horizontal model then warns).
fn centroid_origin<'a>(
    pairs: impl Iterator<Item = &'a Pair> + Clone,
    ground: Option<GroundHeight>,
    warnings: &mut Vec<FitWarning>,
) -> Geodetic {
    let heights: Vec<f64> = pairs.clone().filter_map(|p| p.h_m).collect();
    let fallback_h = if heights.is_empty() {
        0.0
    } else {
        heights.iter().sum::<f64>() / heights.len() as f64
    };
    let (mut sum, mut n) = (Vector3::zeros(), 0.0);
    for p in pairs {
        sum += Geodetic::lat_lon_h(p.lat_deg, p.lon_deg, p.h_m.unwrap_or(fallback_h)).to_ecef();
        n += 1.0;
    }
    let mut origin = Geodetic::from_ecef(&(sum / n));
    // The chord centroid sits a few millimetres below the surface; keep the mean height.
    origin.h_m = fallback_h;
    if heights.is_empty() {
        // No pair has a height: the ground's, read at the origin itself (the geoid there).
        match ground.and_then(|g| g.ellipsoidal_at(origin.lat_deg, origin.lon_deg)) {
            Some(h) => origin.h_m = h,
            None => warnings.push(FitWarning::NoHeightsNoOrigin),
        }
    }
    origin
}

/// Where the fit's heights come from (see [`VerticalSource`]).
fn vertical_of(
    options: &CalibrateOptions,
    fit_obs: &[Observation],
    frame: &LocalFrame,
) -> Vertical {
    if fit_obs.iter().any(|o| o.has_height) {
        return Vertical::from_pairs();
    }
    let mut v = Vertical {
        source: VerticalSource::Unknown,
        sensor_height_m: options
            .sensor_height_m
            .filter(|_| options.model == Model::Horizontal),
        ..Vertical::from_pairs()
    };
    let origin = frame.origin();
    if options.origin.is_some() {
        v.source = VerticalSource::Origin;
    } else if let Some(g) = options.ground
        && let Some(h) = g.ellipsoidal_at(origin.lat_deg, origin.lon_deg)
    {
        v.source = VerticalSource::Ground;
        v.ground_ellipsoidal_m = Some(h);
        if let GroundHeight::Orthometric { h_m, geoid } = g {
            v.ground_orthometric_m = Some(h_m);
            v.geoid = Some(geoid);
        }
    }
    v
}

/// Flags pairs whose leave-one-out offset exceeds `OUTLIER_FACTOR` × the median
/// leave-one-out offset of the fit pairs and `OUTLIER_FLOOR_M`.
fn flag_outliers(
    pairs: &[Pair],
    results: &mut [PairResult],
    model: Model,
    warnings: &mut Vec<FitWarning>,
) {
    let mut fit_offsets: Vec<f64> = results
        .iter()
        .filter(|r| pairs[r.index].is_fit())
        .filter_map(|r| r.loo_residual.map(|l| l.offset_m()))
        .collect();
    if fit_offsets.len() < model.min_pairs() + 2 {
        warnings.push(FitWarning::TooFewForOutliers {
            model,
            needed: model.min_pairs() + 2,
        });
        return;
    }
    fit_offsets.sort_by(f64::total_cmp);
    let median = median_sorted(&fit_offsets);
    let common = (OUTLIER_FACTOR * median).max(OUTLIER_FLOOR_M);
    for r in results.iter_mut() {
        let p = &pairs[r.index];
        let (dh, dv) = default_sigma(p.source);
        let sh = p.sigma_h_m.unwrap_or(dh);
        let sv = if p.h_m.is_some() {
            p.sigma_v_m.unwrap_or(dv)
        } else {
            0.0
        };
        let threshold = common.max(OUTLIER_FACTOR * (2.0 * sh * sh + sv * sv).sqrt());
        r.outlier = r.loo_residual.is_some_and(|l| l.offset_m() > threshold);
    }
    let flagged: Vec<String> = results
        .iter()
        .filter(|r| r.outlier && pairs[r.index].enabled)
        .map(|r| pairs[r.index].id.clone())
        .collect();
    if !flagged.is_empty() {
        warnings.push(FitWarning::PossibleMisclick {
            ids: flagged,
            threshold_m: common,
        });
    }
}

pub(crate) fn median_sorted(v: &[f64]) -> f64 {
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn check_stats<'a>(residuals: impl Iterator<Item = &'a Residual> + Clone) -> Option<CheckStats> {
    let rmse_m = Rmse::of(residuals.clone())?;
    let horizontal: Vec<f64> = residuals.clone().map(Residual::horizontal_m).collect();
    let offsets: Vec<f64> = residuals.map(Residual::offset_m).collect();
    let n = horizontal.len() as f64;
    Some(CheckStats {
        count: horizontal.len(),
        rmse_m,
        mean_horizontal_m: horizontal.iter().sum::<f64>() / n,
        max_horizontal_m: horizontal.iter().copied().fold(0.0, f64::max),
        mean_offset_m: offsets.iter().sum::<f64>() / n,
        max_offset_m: offsets.iter().copied().fold(0.0, f64::max),
    })
}

impl Calibration {
    /// Maps a LiDAR point to WGS 84.
    pub fn geodetic_from_lidar(&self, point_in_lidar: &Vector3<f64>) -> Geodetic {
        self.frame.reverse(&self.transform.apply(point_in_lidar))
    }

    /// Where a reference lands in the LiDAR frame: the fit's prediction of a surveyed point
    /// (a degenerate transform has none).
    pub fn lidar_from_geodetic(&self, reference: &Geodetic) -> Option<Vector3<f64>> {
        let enu = self.frame.forward(reference);
        let inverse = self.transform.enu_from_lidar.try_inverse()?;
        Some(inverse.transform_point(&enu.into()).coords)
    }

    /// The sensor's position in the fit's ENU frame, m.
    pub fn sensor_in_enu(&self) -> Vector3<f64> {
        self.transform
            .enu_from_lidar
            .fixed_view::<3, 1>(0, 3)
            .into()
    }
}

/// The document of a fit: written here, beside the fit, so that the document module needs
/// nothing of this one.
impl CalibrationDocument {
    /// The document for `calibration` and its `pairs`; `generator` names the writing program
    /// (e.g. "tiepoint 0.1.0").
    pub fn new(calibration: &Calibration, pairs: &[Pair], generator: &str) -> Self {
        Self::with_frame(calibration, pairs, generator, LidarFrame::Velodyne)
    }

    /// As [`Self::new`], in the given LiDAR frame convention.
    pub fn with_frame(
        calibration: &Calibration,
        pairs: &[Pair],
        generator: &str,
        lidar_frame: LidarFrame,
    ) -> Self {
        // Fit pairs the fit checked instead (no height) are recorded as what they were.
        let checked: Vec<&String> = calibration
            .warnings
            .iter()
            .filter_map(|w| match w {
                FitWarning::HeightlessChecked { ids, .. } => Some(ids),
                _ => None,
            })
            .flatten()
            .collect();
        let pairs = pairs
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let r = calibration.pairs.iter().find(|r| r.index == i);
                PairRecord {
                    id: p.id.clone(),
                    label: p.label.clone(),
                    enabled: p.enabled,
                    role: if checked.contains(&&p.id) {
                        Role::Check
                    } else {
                        p.role
                    },
                    source: p.source,
                    lidar_m: p.point_in_lidar,
                    lat_deg: p.lat_deg,
                    lon_deg: p.lon_deg,
                    h_m: p.h_m,
                    sigma_h_m: p.sigma_h_m,
                    sigma_v_m: p.sigma_v_m,
                    residual_enu_m: r.map(|r| r.residual.to_array()),
                    loo_residual_enu_m: r.and_then(|r| r.loo_residual.map(|l| l.to_array())),
                    outlier: r.is_some_and(|r| r.outlier),
                }
            })
            .collect();
        Self {
            format: FORMAT.to_string(),
            version: VERSION,
            generator: generator.to_string(),
            sensor_name: None,
            model: calibration.model,
            lidar_frame,
            origin: calibration.frame.origin(),
            ecef_from_lidar: rows(&calibration.ecef_from_lidar),
            enu_from_lidar: rows(&calibration.transform.enu_from_lidar),
            sensor: calibration.sensor,
            scale: calibration.transform.scale,
            condition_number: finite_or_max(calibration.transform.condition_number),
            weighted: calibration.weighted,
            rmse_m: calibration.rmse,
            loo_rmse_m: calibration.loo_rmse,
            check_m: calibration.check,
            warnings: calibration
                .warnings
                .iter()
                .map(ToString::to_string)
                .collect(),
            pairs,
            refinement: None,
            fit_origin: None,
            vertical: Some(VerticalRecord::of(&calibration.vertical)),
            levelling: calibration.level.clone(),
        }
    }
}
