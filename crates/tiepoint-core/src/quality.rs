//! How good is a calibration, and would more pairs help? Check-point statistics, the
//! dissertation's sensitivity study (offset against the number of fit pairs, its Fig. 16),
//! its zone scenarios (Fig. 17), and a comparison of the models.

use std::ops::ControlFlow;

use nalgebra::Vector3;
use serde::Serialize;

use crate::calibrate::{
    CalibrateError, CalibrateOptions, Calibration, ProgressFn, Residual, calibrate_with_progress,
    calibrate_without_loo,
};
use crate::fit::Model;
use crate::geodesy::{geodesic_distance_m, great_circle_dissertation_m};
use crate::pairs::{Pair, Role};

/// Summary of a set of offsets, metres.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct OffsetStats {
    /// Number of offsets.
    pub count: usize,
    /// Mean, m.
    pub mean: f64,
    /// Median, m.
    pub median: f64,
    /// 5th percentile, m.
    pub p05: f64,
    /// 95th percentile, m.
    pub p95: f64,
    /// Largest, m.
    pub max: f64,
    /// Root mean square, m.
    pub rms: f64,
}

impl OffsetStats {
    /// `None` for an empty set. Percentiles by linear interpolation between order statistics.
    pub fn of(values: &[f64]) -> Option<Self> {
        if values.is_empty() {
            return None;
        }
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let n = v.len() as f64;
        let pct = |q: f64| {
            let pos = q * (n - 1.0);
            let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
            v[lo] + (v[hi] - v[lo]) * (pos - lo as f64)
        };
        Some(Self {
            count: v.len(),
            mean: v.iter().sum::<f64>() / n,
            median: pct(0.5),
            p05: pct(0.05),
            p95: pct(0.95),
            max: v[v.len() - 1],
            rms: (v.iter().map(|x| x * x).sum::<f64>() / n).sqrt(),
        })
    }
}

/// Check points: offsets of pairs with role `check` (not used by the fit).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CheckReport {
    /// East/North offsets, m.
    pub horizontal_m: OffsetStats,
    /// Absolute Up offsets, m; `None` when no check pair has a height.
    pub vertical_m: Option<OffsetStats>,
    /// 3-D offsets, m; `None` when no check pair has a height.
    pub total_m: Option<OffsetStats>,
    /// The dissertation's figure: great-circle distance (eq. 19, R = 6 371 004 m) between
    /// the reference and the mapped LiDAR point, beside the ellipsoidal geodesic.
    pub great_circle_m: OffsetStats,
    /// Ellipsoidal geodesic distance (GeographicLib) between the reference and the mapped point, m.
    pub geodesic_m: OffsetStats,
}

/// Statistics of the check pairs' offsets; `None` without check pairs.
pub fn check_report(pairs: &[Pair], cal: &Calibration) -> Option<CheckReport> {
    let checks: Vec<(&Pair, &Residual)> = cal
        .pairs
        .iter()
        .filter(|r| pairs[r.index].is_check())
        .map(|r| (&pairs[r.index], &r.residual))
        .collect();
    if checks.is_empty() {
        return None;
    }
    let h: Vec<f64> = checks.iter().map(|(_, r)| r.horizontal_m()).collect();
    let v: Vec<f64> = checks
        .iter()
        .filter_map(|(_, r)| r.u.map(f64::abs))
        .collect();
    let t: Vec<f64> = checks.iter().filter_map(|(_, r)| r.total_m()).collect();
    let (mut gc, mut geo) = (Vec::new(), Vec::new());
    for (p, _) in &checks {
        let Some(l) = p.lidar() else { continue };
        let m = cal.geodetic_from_lidar(&l);
        gc.push(great_circle_dissertation_m(
            p.lat_deg, p.lon_deg, m.lat_deg, m.lon_deg,
        ));
        geo.push(geodesic_distance_m(
            p.lat_deg, p.lon_deg, m.lat_deg, m.lon_deg,
        ));
    }
    Some(CheckReport {
        horizontal_m: OffsetStats::of(&h)?,
        vertical_m: OffsetStats::of(&v),
        total_m: OffsetStats::of(&t),
        great_circle_m: OffsetStats::of(&gc)?,
        geodesic_m: OffsetStats::of(&geo)?,
    })
}

/// Horizontal range from the sensor (m) below which a point is in the near zone
/// (the dissertation's Table 5). A point at exactly this range is in the middle zone.
pub const NEAR_ZONE_M: f64 = 12.5;
/// Horizontal range from the sensor (m) beyond which a point is in the far zone
/// (the dissertation's Table 5). A point at exactly this range is in the middle zone.
pub const FAR_ZONE_M: f64 = 25.0;

/// The range rings of the dissertation's Table 5 around the sensor, by horizontal range.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Ring {
    /// Closer than [`NEAR_ZONE_M`] (12.5 m).
    Near,
    /// From [`NEAR_ZONE_M`] to [`FAR_ZONE_M`] (12.5–25 m), both included.
    Middle,
    /// Beyond [`FAR_ZONE_M`] (25 m).
    Far,
}

/// Compass quadrants around the sensor (ENU East/North of the sensor).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize)]
pub enum Quadrant {
    /// East ≥ 0, North ≥ 0.
    NE,
    /// East < 0, North ≥ 0.
    NW,
    /// East ≥ 0, North < 0.
    SE,
    /// East < 0, North < 0.
    SW,
}

/// The rings, near to far.
pub const RINGS: [Ring; 3] = [Ring::Near, Ring::Middle, Ring::Far];
/// The quadrants, in the order [`Coverage::counts`] uses.
pub const QUADRANTS: [Quadrant; 4] = [Quadrant::NE, Quadrant::NW, Quadrant::SE, Quadrant::SW];

impl Ring {
    /// The ring of a horizontal range from the sensor, m.
    pub fn of(range_m: f64) -> Self {
        if range_m < NEAR_ZONE_M {
            Ring::Near
        } else if range_m <= FAR_ZONE_M {
            Ring::Middle
        } else {
            Ring::Far
        }
    }

    /// A label with the ring's range, e.g. "near (< 12.5 m)".
    pub fn name(&self) -> &'static str {
        match self {
            Ring::Near => "near (< 12.5 m)",
            Ring::Middle => "middle (12.5–25 m)",
            Ring::Far => "far (> 25 m)",
        }
    }
}

impl Quadrant {
    /// The quadrant of an offset East and North of the sensor (any unit).
    pub fn of(east: f64, north: f64) -> Self {
        match (east >= 0.0, north >= 0.0) {
            (true, true) => Quadrant::NE,
            (false, true) => Quadrant::NW,
            (true, false) => Quadrant::SE,
            (false, false) => Quadrant::SW,
        }
    }

    /// "NE", "NW", "SE" or "SW".
    pub fn name(&self) -> &'static str {
        match self {
            Quadrant::NE => "NE",
            Quadrant::NW => "NW",
            Quadrant::SE => "SE",
            Quadrant::SW => "SW",
        }
    }
}

/// The zone of each pair with a LiDAR point, from where the fit puts it relative to the
/// sensor (horizontal range, compass quadrant).
pub fn zones(pairs: &[Pair], cal: &Calibration) -> Vec<Option<(Ring, Quadrant)>> {
    pairs
        .iter()
        .map(|p| Some(zone_of_enu(cal, &cal.transform.apply(&p.lidar()?))))
        .collect()
}

/// The zone of a point given in the fit's ENU frame, about the fitted sensor.
pub fn zone_of_enu(cal: &Calibration, point_in_enu: &Vector3<f64>) -> (Ring, Quadrant) {
    let d = point_in_enu - cal.sensor_in_enu();
    (Ring::of(d.x.hypot(d.y)), Quadrant::of(d.x, d.y))
}

/// What could still be paired in each zone (`[ring][quadrant]`, as [`Coverage::counts`]):
/// surveyed points not yet paired, and the cloud's returns (the app knows both; `None`
/// where unknown).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ZoneSupply {
    /// Surveyed points not yet paired, per zone.
    pub survey: [[usize; 4]; 3],
    /// The cloud's returns per zone, when a cloud is loaded.
    pub returns: Option<[[usize; 4]; 3]>,
}

/// Fewer returns than this in a zone: nothing there can be picked (blocked or out of range).
pub const MIN_PICKABLE_RETURNS: usize = 50;

/// Mean offset of one draw of the sensitivity study, with what it used.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CountPoint {
    /// Fit pairs drawn.
    pub fit_pairs: usize,
    /// Draws made with that many pairs.
    pub draws: usize,
    /// Statistics over the draws of each draw's mean check offset (3-D where heights exist).
    pub mean_offset_m: OffsetStats,
}

/// The dissertation's sensitivity study (Fig. 16) for one model: offset against fit pairs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Sensitivity {
    /// The model fitted in every draw.
    pub model: Model,
    /// One point per fit-pair count, ascending.
    pub curve: Vec<CountPoint>,
    /// The count with the lowest median offset, and that offset.
    pub best_count: usize,
    /// That count's median offset, m.
    pub best_offset_m: f64,
}

/// A small deterministic generator for the random draws (SplitMix64).
struct Draws(u64);
impl Draws {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// `k` distinct indices of 0..n (partial Fisher-Yates).
    fn subset(&mut self, n: usize, k: usize) -> Vec<usize> {
        let mut idx: Vec<usize> = (0..n).collect();
        for i in 0..k {
            let j = i + (self.next() % (n - i) as u64) as usize;
            idx.swap(i, j);
        }
        idx.truncate(k);
        idx.sort_unstable();
        idx
    }
}

/// Mean offset of the pairs `check` when the model is fitted to the pairs `fit` (indices into
/// `pool`), or `None` if that fit fails.
fn offset_with(pool: &[Pair], fit: &[usize], model: Model) -> Option<f64> {
    let trial: Vec<Pair> = pool
        .iter()
        .enumerate()
        .map(|(i, p)| Pair {
            role: if fit.contains(&i) {
                Role::Fit
            } else {
                Role::Check
            },
            enabled: true,
            ..p.clone()
        })
        .collect();
    // Check pairs' plain residuals are already out of sample: no leave-one-out needed.
    let cal = calibrate_without_loo(&trial, &CalibrateOptions::new(model)).ok()?;
    let offsets: Vec<f64> = cal
        .pairs
        .iter()
        .filter(|r| trial[r.index].role == Role::Check)
        .map(|r| r.residual.offset_m())
        .collect();
    (!offsets.is_empty()).then(|| offsets.iter().sum::<f64>() / offsets.len() as f64)
}

/// The sensitivity study: for every count k from the model's minimum to all but two of the
/// enabled pairs, `draws` random subsets of k pairs are fitted and the others checked.
pub fn sensitivity(pairs: &[Pair], model: Model, draws: usize, seed: u64) -> Option<Sensitivity> {
    sensitivity_with_progress(pairs, model, draws, seed, &mut |_, _| {
        ControlFlow::Continue(())
    })
    .ok()
    .flatten()
}

/// [`sensitivity`], reporting each pair count done to `progress`, which may cancel it.
pub fn sensitivity_with_progress(
    pairs: &[Pair],
    model: Model,
    draws: usize,
    seed: u64,
    progress: ProgressFn<'_>,
) -> Result<Option<Sensitivity>, CalibrateError> {
    let pool: Vec<Pair> = pairs
        .iter()
        .filter(|p| p.enabled && p.is_paired() && (!model.needs_heights() || p.h_m.is_some()))
        .cloned()
        .collect();
    let n = pool.len();
    let min = model.min_pairs();
    if n < min + 2 {
        return Ok(None);
    }
    let mut rng = Draws(seed ^ (model as u64) << 32);
    let mut curve = Vec::new();
    for k in min..=n - 2 {
        if progress(k - min, n - 1 - min).is_break() {
            return Err(CalibrateError::Cancelled);
        }
        let offsets: Vec<f64> = (0..draws)
            .filter_map(|_| offset_with(&pool, &rng.subset(n, k), model))
            .collect();
        if let Some(stats) = OffsetStats::of(&offsets) {
            curve.push(CountPoint {
                fit_pairs: k,
                draws: offsets.len(),
                mean_offset_m: stats,
            });
        }
    }
    let Some(best) = curve
        .iter()
        .min_by(|a, b| a.mean_offset_m.median.total_cmp(&b.mean_offset_m.median))
    else {
        return Ok(None);
    };
    Ok(Some(Sensitivity {
        model,
        best_count: best.fit_pairs,
        best_offset_m: best.mean_offset_m.median,
        curve,
    }))
}

/// One zone scenario of the dissertation's Fig. 17: fit only pairs of some zones, check the rest.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Scenario {
    /// What the scenario fits, e.g. "only near (< 12.5 m) pairs".
    pub name: String,
    /// Pairs fitted.
    pub fit_pairs: usize,
    /// Mean offset of the other pairs, m; `None` when too few (or all) pairs fall in the zones.
    pub mean_offset_m: Option<f64>,
}

/// The zone scenarios of the dissertation's Fig. 17: each ring alone, each quadrant alone,
/// and everything within [`FAR_ZONE_M`].
pub fn zone_scenarios(pairs: &[Pair], cal: &Calibration, model: Model) -> Vec<Scenario> {
    let z = zones(pairs, cal);
    let pool: Vec<(Pair, (Ring, Quadrant))> = pairs
        .iter()
        .zip(&z)
        .filter(|(p, _)| p.enabled && p.is_paired() && (!model.needs_heights() || p.h_m.is_some()))
        .filter_map(|(p, z)| Some((p.clone(), (*z)?)))
        .collect();
    let ps: Vec<Pair> = pool.iter().map(|(p, _)| p.clone()).collect();
    let mut out = Vec::new();
    let mut run = |name: String, pick: &dyn Fn(Ring, Quadrant) -> bool| {
        let fit: Vec<usize> = pool
            .iter()
            .enumerate()
            .filter(|(_, (_, (r, q)))| pick(*r, *q))
            .map(|(i, _)| i)
            .collect();
        let enough = fit.len() >= model.min_pairs() && fit.len() < pool.len();
        out.push(Scenario {
            name,
            fit_pairs: fit.len(),
            mean_offset_m: if enough {
                offset_with(&ps, &fit, model)
            } else {
                None
            },
        });
    };
    for ring in RINGS {
        run(format!("only {} pairs", ring.name()), &|r, _| r == ring);
    }
    for quad in QUADRANTS {
        run(format!("only pairs to the {}", quad.name()), &|_, q| {
            q == quad
        });
    }
    run("only pairs within 25 m".into(), &|r, _| r != Ring::Far);
    out
}

/// A model's quality on the same pairs.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelScore {
    /// The model scored.
    pub model: Model,
    /// Leave-one-out RMSE, m (3-D where heights exist); `None` when it failed.
    pub loo_rmse_m: Option<f64>,
    /// Check-pair RMSE, m (3-D where heights exist); `None` without check pairs.
    pub check_rmse_m: Option<f64>,
    /// Why the model could not be fitted, if it could not.
    pub error: Option<String>,
}

/// Every model compared on the same pairs, and the one to use.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelComparison {
    /// One score per model, in [`Model::ALL`] order.
    pub scores: Vec<ModelScore>,
    /// The model recommended.
    pub recommended: Model,
    /// Why, as a sentence.
    pub why: String,
}

/// Every model on the same pairs, judged by leave-one-out RMSE (3-D where heights exist) and
/// check-point RMSE. Rigid is preferred unless another model is clearly (> 10 %) better: it
/// has the fewest parameters and is what a LiDAR physically is.
pub fn compare_models(pairs: &[Pair], options: &CalibrateOptions) -> ModelComparison {
    compare_models_with_progress(pairs, options, &mut |_, _| ControlFlow::Continue(()))
        // The progress above never cancels; the arm keeps this total without a panic path.
        .unwrap_or_else(|_| ModelComparison {
            scores: Vec::new(),
            recommended: Model::Rigid,
            why: "the comparison was cancelled".into(),
        })
}

/// [`compare_models`], reporting each model's leave-one-out fits to `progress` (steps
/// across all models), which may cancel it.
pub fn compare_models_with_progress(
    pairs: &[Pair],
    options: &CalibrateOptions,
    progress: ProgressFn<'_>,
) -> Result<ModelComparison, CalibrateError> {
    let models = Model::ALL.len();
    let mut scores: Vec<ModelScore> = Vec::new();
    // Per model, the pairs its leave-one-out study flags (and the worst one's id).
    let mut suspects: Vec<Vec<String>> = Vec::new();
    for (m, model) in Model::ALL.into_iter().enumerate() {
        let mut step = |done: usize, total: usize| progress(m * total + done, models * total);
        let result = calibrate_with_progress(
            pairs,
            &CalibrateOptions {
                model,
                ..options.clone()
            },
            &mut step,
        );
        if matches!(result, Err(CalibrateError::Cancelled)) {
            return Err(CalibrateError::Cancelled);
        }
        suspects.push(match &result {
            Ok(c) => suspect_pairs(pairs, c),
            Err(e) => e.suspect_pair().map(str::to_string).into_iter().collect(),
        });
        scores.push(match result {
            Ok(c) => ModelScore {
                model,
                loo_rmse_m: c.loo_rmse.map(|r| r.total.unwrap_or(r.horizontal)),
                check_rmse_m: c
                    .check
                    .map(|k| k.rmse_m.total.unwrap_or(k.rmse_m.horizontal)),
                error: None,
            },
            Err(e) => ModelScore {
                model,
                loo_rmse_m: None,
                check_rmse_m: None,
                error: Some(e.to_string()),
            },
        });
    }
    let score = |s: &ModelScore| s.loo_rmse_m.or(s.check_rmse_m);
    let best = scores.iter().filter(|s| score(s).is_some()).min_by(|a, b| {
        score(a)
            .unwrap_or(f64::MAX)
            .total_cmp(&score(b).unwrap_or(f64::MAX))
    });
    let rigid = scores
        .iter()
        .find(|s| s.model == Model::Rigid)
        .and_then(score);
    let (recommended, why) = match (best, rigid) {
        (Some(b), Some(r)) if b.model != Model::Rigid && score(b).unwrap_or(r) < 0.9 * r => (
            b.model,
            format!(
                "the {} model predicts left-out pairs {:.0} % better than rigid ({:.3} m against {:.3} m); check for a scale error or a bad pair before trusting extra parameters",
                b.model,
                100.0 * (1.0 - score(b).unwrap_or(r) / r),
                score(b).unwrap_or(r),
                r
            ),
        ),
        (_, Some(r)) => (
            Model::Rigid,
            format!(
                "rigid predicts left-out pairs within 10 % of the best model ({r:.3} m) with the fewest parameters, and a LiDAR measures true distances"
            ),
        ),
        (Some(b), None) => (
            b.model,
            format!("only the {} model can be fitted to these pairs", b.model),
        ),
        (None, None) => (Model::Rigid, "no model can be fitted yet".into()),
    };
    // A leave-one-out error no calibration has: whatever is recommended, a pair is wrong.
    let why = match scores
        .iter()
        .position(|s| s.model == recommended)
        .and_then(|k| score(&scores[k]).map(|v| (v, &suspects[k])))
    {
        Some((v, ids)) if v > ABSURD_LOO_M => format!(
            "{why}; but a leave-one-out RMSE of {} is no calibration's: {}; fix {} before trusting any model",
            metres_or_km(v),
            match ids.as_slice() {
                [] => "some pair is wrong".to_string(),
                [id] => format!("pair {id} looks wrong"),
                ids => format!("pairs {} look wrong", ids.join(", ")),
            },
            if ids.len() == 1 { "it" } else { "them" }
        ),
        _ => why,
    };
    Ok(ModelComparison {
        scores,
        recommended,
        why,
    })
}

/// Above this leave-one-out RMSE (m) no model is a calibration: a pair is grossly wrong (a
/// basemap click is metres off, a survey centimetres).
pub const ABSURD_LOO_M: f64 = 100.0;

fn metres_or_km(v: f64) -> String {
    if v >= 10e3 {
        format!("{:.0} km", v / 1e3)
    } else {
        format!("{v:.1} m")
    }
}

/// The fit pairs a calibration's leave-one-out study flags as outliers, worst first; with
/// none flagged, the one with the largest leave-one-out offset when that offset is absurd.
fn suspect_pairs(pairs: &[Pair], cal: &Calibration) -> Vec<String> {
    let mut offsets: Vec<(f64, bool, &str)> = cal
        .pairs
        .iter()
        .filter(|r| pairs[r.index].is_fit())
        .filter_map(|r| {
            let off = r.loo_residual.map(|l| l.offset_m())?;
            Some((off, r.outlier, pairs[r.index].id.as_str()))
        })
        .collect();
    offsets.sort_by(|a, b| b.0.total_cmp(&a.0));
    let flagged: Vec<String> = offsets
        .iter()
        .filter(|o| o.1)
        .map(|o| o.2.to_string())
        .collect();
    if !flagged.is_empty() {
        return flagged;
    }
    offsets
        .first()
        .filter(|o| o.0 > ABSURD_LOO_M)
        .map(|o| o.2.to_string())
        .into_iter()
        .collect()
}

/// Counts of pairs per zone (rings × quadrants), and a sentence on what to collect next.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Coverage {
    /// `counts[ring][quadrant]`, in [`RINGS`] × [`QUADRANTS`] order.
    pub counts: [[usize; 4]; 3],
    /// What to collect next, as a sentence.
    pub advice: String,
    /// Fit pairs the advice aims at (13, or more where the sensitivity study levels off later).
    pub target: usize,
}

/// Pairs per zone and advice on where more would help (using the sensitivity study if given).
pub fn coverage(pairs: &[Pair], cal: &Calibration, sensitivity: Option<&Sensitivity>) -> Coverage {
    let mut counts = [[0usize; 4]; 3];
    for (p, z) in pairs.iter().zip(zones(pairs, cal)) {
        if let (true, Some((r, q))) = (p.is_fit(), z) {
            counts[r as usize][q as usize] += 1;
        }
    }
    let target = sensitivity.map_or(13, |s| s.best_count.max(13));
    let advice = advise(&counts, target, None);
    Coverage {
        counts,
        advice,
        target,
    }
}

/// What to collect next, as a sentence: how many more fit pairs (toward `target`) and where.
/// With `supply`, only zones where something can be paired are recommended, and a zone the
/// sensor cannot see into is said to be so rather than asked for.
pub fn advise(counts: &[[usize; 4]; 3], target: usize, supply: Option<&ZoneSupply>) -> String {
    let n: usize = counts.iter().flatten().sum();
    let mut advice = if n < target {
        format!(
            "{n} fit pairs: collect about {} more (the dissertation's study levels off at 13, scattered in all directions)",
            target - n
        )
    } else {
        format!(
            "{n} fit pairs: enough by the dissertation's study (13); more help only where zones are empty"
        )
    };
    let far = Ring::Far as usize;
    let empty_far = QUADRANTS.iter().filter(|q| counts[far][**q as usize] == 0);
    let Some(supply) = supply else {
        let names: Vec<&str> = empty_far.map(|q| q.name()).collect();
        return legacy_where(advice, counts, &names);
    };
    let seen = |r: usize, q: usize| {
        supply
            .returns
            .is_none_or(|c| c[r][q] >= MIN_PICKABLE_RETURNS)
    };
    let (mut surveyed, mut map_only, mut blind) = (Vec::new(), Vec::new(), Vec::new());
    for q in empty_far {
        let qi = *q as usize;
        if supply.survey[far][qi] > 0 {
            surveyed.push(format!(
                "{} ({} surveyed)",
                q.name(),
                supply.survey[far][qi]
            ));
        } else if !seen(far, qi) {
            blind.push(q.name());
        } else {
            map_only.push(q.name());
        }
    }
    if !surveyed.is_empty() {
        advice.push_str(&format!(
            "; the next pairs help most beyond 25 m to the {}, where surveyed points wait",
            surveyed.join(", ")
        ));
    } else {
        // No far zone can gain a surveyed pair: name other empty zones that can.
        let waiting: Vec<String> = RINGS
            .iter()
            .flat_map(|r| QUADRANTS.iter().map(move |q| (*r as usize, *q)))
            .filter(|&(r, q)| counts[r][q as usize] == 0 && supply.survey[r][q as usize] > 0)
            .map(|(r, q)| format!("{} {}", q.name(), RINGS[r].name()))
            .collect();
        if !waiting.is_empty() {
            advice.push_str(&format!(
                "; empty zones with surveyed points waiting: {}",
                waiting.join(", ")
            ));
        }
    }
    if !map_only.is_empty() {
        advice.push_str(&format!(
            "; beyond 25 m to the {} nothing is surveyed: only basemap clicks can pair there",
            map_only.join(", ")
        ));
    }
    if !blind.is_empty() {
        advice.push_str(&format!(
            "; beyond 25 m to the {} the sensor sees (almost) nothing to pick: leave {} out",
            blind.join(", "),
            if blind.len() == 1 { "it" } else { "them" }
        ));
    }
    advice.push('.');
    advice
}

/// Where to collect, knowing only the pairs (the CLI): empty far quadrants, else empty zones.
fn legacy_where(mut advice: String, counts: &[[usize; 4]; 3], empty_far: &[&str]) -> String {
    let empty: Vec<String> = RINGS
        .iter()
        .flat_map(|r| QUADRANTS.iter().map(move |q| (r, q)))
        .filter(|(r, q)| counts[**r as usize][**q as usize] == 0)
        .map(|(r, q)| format!("{} {}", q.name(), r.name()))
        .collect();
    if !empty_far.is_empty() {
        advice.push_str(&format!(
            "; the next pairs help most beyond 25 m to the {}",
            empty_far.join(", ")
        ));
    } else if !empty.is_empty() {
        advice.push_str(&format!("; empty zones: {}", empty.join(", ")));
    }
    advice.push('.');
    advice
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stats_match_a_direct_computation() {
        let v = [0.3, 0.1, 0.2, 0.4, 1.0];
        let s = OffsetStats::of(&v).unwrap();
        assert_eq!(s.count, 5);
        assert!((s.mean - 0.4).abs() < 1e-15);
        assert!((s.median - 0.3).abs() < 1e-15);
        // p95: position 0.95·4 = 3.8 between 0.4 and 1.0.
        assert!((s.p95 - (0.4 + 0.8 * 0.6)).abs() < 1e-12);
        assert_eq!(s.max, 1.0);
        assert!((s.rms - ((0.09 + 0.01 + 0.04 + 0.16 + 1.0) / 5.0f64).sqrt()).abs() < 1e-15);
        assert!(OffsetStats::of(&[]).is_none());
    }

    #[test]
    fn advice_names_only_zones_where_a_pair_can_be_made() {
        // Pairs everywhere but far NE, far NW and far SW.
        let mut counts = [[2usize; 4]; 3];
        let far = Ring::Far as usize;
        for q in [Quadrant::NE, Quadrant::NW, Quadrant::SW] {
            counts[far][q as usize] = 0;
        }
        let without = advise(&counts, 13, None);
        assert!(
            without.contains("beyond 25 m to the NE, NW, SW"),
            "{without}"
        );
        // Far NE: surveyed points wait; far NW: returns but nothing surveyed; far SW: the
        // sensor sees nothing there.
        let mut supply = ZoneSupply::default();
        supply.survey[far][Quadrant::NE as usize] = 3;
        let mut returns = [[5000usize; 4]; 3];
        returns[far][Quadrant::SW as usize] = 3;
        supply.returns = Some(returns);
        let with = advise(&counts, 13, Some(&supply));
        assert!(
            with.contains("beyond 25 m to the NE (3 surveyed), where surveyed points wait"),
            "{with}"
        );
        assert!(
            with.contains("to the NW nothing is surveyed: only basemap clicks"),
            "{with}"
        );
        assert!(
            with.contains("to the SW the sensor sees (almost) nothing to pick"),
            "{with}"
        );
        assert!(
            !with.contains("help most beyond 25 m to the NE, NW"),
            "{with}"
        );
        // Nothing far can be surveyed: an empty nearer zone with survey points is named.
        let mut supply = ZoneSupply::default();
        counts[Ring::Near as usize][Quadrant::SE as usize] = 0;
        supply.survey[Ring::Near as usize][Quadrant::SE as usize] = 1;
        let near = advise(&counts, 13, Some(&supply));
        assert!(
            near.contains("empty zones with surveyed points waiting: SE near"),
            "{near}"
        );
    }

    #[test]
    fn zones_follow_the_dissertation_table() {
        assert_eq!((NEAR_ZONE_M, FAR_ZONE_M), (12.5, 25.0));
        assert_eq!(Ring::of(12.4), Ring::Near);
        assert_eq!(Ring::of(12.5), Ring::Middle);
        assert_eq!(Ring::of(25.0), Ring::Middle);
        assert_eq!(Ring::of(25.1), Ring::Far);
        assert_eq!(Quadrant::of(1.0, -1.0), Quadrant::SE);
        assert_eq!(Quadrant::of(-1.0, 1.0), Quadrant::NW);
    }

    #[test]
    fn subsets_are_distinct_and_deterministic() {
        let mut a = Draws(5);
        let mut b = Draws(5);
        for k in 1..10 {
            let s = a.subset(10, k);
            assert_eq!(s, b.subset(10, k));
            let mut d = s.clone();
            d.dedup();
            assert_eq!(d.len(), k);
        }
    }
}
