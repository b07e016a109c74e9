//! Pairs found for the user. Once a few pairs give a rough fit, every surveyed point not yet
//! paired has a place in the cloud where it must be: search there, snap as a click would
//! (a pole's axis at its foot, a corner where two walls or kerb edges meet), and propose the
//! pair with a confidence. Accepted proposals refit, and the next round searches again with
//! the better fit, so points the first round could not reach are found by the second.
//!
//! The search radius and the confidence come from the fit's own uncertainty where the point
//! is: the spread of the point's predicted position over the leave-one-out fits (a jackknife,
//! which grows with the lever arm beyond the pairs), never below the fit's leave-one-out RMSE.

use nalgebra::Vector3;
use tiepoint_core::calibrate::{CalibrateOptions, Calibration, calibrate, calibrate_without_loo};
use tiepoint_core::geodesy::Geodetic;
use tiepoint_core::pairs::{Pair, Source};

use crate::points::{PackedPoints, is_moving};
use crate::snap::{CornerHeight, SnapMode, Snapped, snap};

/// Frames searched by default: a second of a 10 Hz sensor, enough to tell what moved from
/// what stands and for thin posts to collect returns.
pub const SEARCH_FRAMES: usize = 10;
/// Points read from a cloud file to search (it is thinned to this).
const CLOUD_BUDGET: usize = 4_000_000;

/// Frames `range` of `source`, packed as the 3-D view packs them (what moved flagged, the
/// grid built), to search in. The error names the frame.
pub fn search_points(
    source: &mut tiepoint_cloud::CloudSource,
    range: std::ops::Range<usize>,
    decode: &tiepoint_cloud::velodyne::DecodeOptions,
) -> Result<PackedPoints, String> {
    let mut clouds = Vec::with_capacity(range.len());
    for k in range {
        let (cloud, _) = source
            .frame_view(k, decode, CLOUD_BUDGET)
            .map_err(|e| format!("frame {k}: {e}"))?;
        clouds.push(cloud);
    }
    Ok(PackedPoints::from_frames(&clouds).0)
}

/// Proposals at or above this confidence are accepted by default.
pub const DEFAULT_MIN_CONFIDENCE: f64 = 0.5;
/// Rounds of find, accept, refit.
pub const MAX_ROUNDS: usize = 4;
/// The search reaches this far beyond three times the point's predicted uncertainty, m: a
/// click's own error and the snap's reach.
const SEARCH_MARGIN_M: f64 = 0.3;
/// No search wider than this, m: a fit that uncertain should get another pair by hand first.
const MAX_SEARCH_M: f64 = 3.0;
/// Two snaps closer than this are the same feature, m.
const SAME_FEATURE_M: f64 = 0.3;
/// Distinct features tried per surveyed point.
const MAX_CANDIDATES: usize = 3;

/// A pair proposed for a surveyed point.
#[derive(Clone, Debug, PartialEq)]
pub struct Proposal {
    /// The surveyed point with its LiDAR half found: source `auto`, its confidence set.
    pub pair: Pair,
    /// How sure the find is, 0–1: the offset from the prediction against its uncertainty,
    /// the snap's own spread, and how clearly it beats the next candidate.
    pub confidence: f64,
    /// Distance of the find from the fit's prediction, m (3-D where the survey has a height
    /// and the model fits heights, else horizontal).
    pub offset_m: f64,
    /// One-sigma of the prediction there, m.
    pub predicted_sigma_m: f64,
    /// How far around the prediction was searched, m.
    pub search_radius_m: f64,
    /// The snap that found it ("pole axis …", "corner of two walls …").
    pub how: String,
    /// The snap mode used.
    pub mode: SnapMode,
    /// The offset of the next-best distinct candidate, m, when there is one in reach.
    pub rival_offset_m: Option<f64>,
    /// How much the fit's leave-one-out RMSE drops with this pair added, m (positive:
    /// better); proposals are listed most useful first.
    pub loo_gain_m: Option<f64>,
}

/// A surveyed point no pair was proposed for, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct Miss {
    /// The surveyed point's id.
    pub id: String,
    /// Why, as a sentence.
    pub why: String,
}

/// One round of proposals from one fit.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Round {
    /// Proposals, most useful first.
    pub proposals: Vec<Proposal>,
    /// Surveyed points with nothing to propose.
    pub misses: Vec<Miss>,
    /// The fit's leave-one-out RMSE the round searched with, m.
    pub loo_rmse_m: f64,
}

/// What [`autopair`] did over its rounds.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outcome {
    /// The pairs given plus those accepted, in that order.
    pub pairs: Vec<Pair>,
    /// The proposals accepted, in the order they were.
    pub accepted: Vec<Proposal>,
    /// The last round's proposals below the confidence asked for.
    pub below: Vec<Proposal>,
    /// The last round's surveyed points with nothing to propose.
    pub misses: Vec<Miss>,
    /// Rounds run.
    pub rounds: usize,
}

/// The snap modes worth trying for a surveyed point, from its label: a pole's foot for
/// poles, posts, hydrants and bollards; a corner at the ground for corners; both (the nearer
/// find wins) when the label says neither.
pub fn modes_for(label: &str) -> Vec<SnapMode> {
    let l = label.to_ascii_lowercase();
    let pole = SnapMode::Pole { at_ground: true };
    let corner = |height| SnapMode::Corner { height };
    if l.contains("corner") {
        // A kerb corner is surveyed on the kerb's top edge; a wall's at its foot.
        if l.contains("kerb") || l.contains("curb") {
            vec![corner(CornerHeight::Top)]
        } else {
            vec![corner(CornerHeight::Ground)]
        }
    } else if [
        "pole", "post", "hydrant", "bollard", "sign", "light", "signal", "mast", "pillar", "tree",
        "trunk",
    ]
    .iter()
    .any(|w| l.contains(w))
    {
        vec![pole]
    } else {
        vec![pole, corner(CornerHeight::Ground)]
    }
}

/// Finds a pair for every surveyed point of `survey` whose id is not among `pairs`, in
/// `points` (the LiDAR frame about `points.origin`; moving points are left out), from the
/// fit of `pairs` with `options`.
pub fn find(
    points: &PackedPoints,
    pairs: &[Pair],
    survey: &[Pair],
    options: &CalibrateOptions,
) -> Result<Round, String> {
    let cal = calibrate(pairs, options).map_err(|e| e.to_string())?;
    let loo = cal
        .loo_rmse
        .map(|r| r.total.unwrap_or(r.horizontal))
        .unwrap_or(3.0 * cal.rmse.total.unwrap_or(cal.rmse.horizontal))
        .max(0.02);
    let jackknife = Jackknife::new(pairs, options);
    let origin = Vector3::from(points.origin);
    let heights = options.model.needs_heights();
    let visible = |a: u32| !is_moving(a);
    let mut round = Round {
        loo_rmse_m: loo,
        ..Round::default()
    };
    for s in survey
        .iter()
        .filter(|s| !pairs.iter().any(|p| p.id == s.id))
    {
        let miss = |why: String| Miss {
            id: s.id.clone(),
            why,
        };
        let h = s.h_m.unwrap_or(cal.frame.origin().h_m);
        let at = Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, h);
        let Some(predicted) = cal.lidar_from_geodetic(&at) else {
            round.misses.push(miss("the fit is degenerate".into()));
            continue;
        };
        // The prediction's uncertainty there (horizontal, vertical), never below the fit's
        // leave-one-out RMSE: five pairs' jackknife is itself uncertain.
        let (jh, jv) = jackknife.sigma_at(&at, &predicted);
        let (sigma_h, sigma_v) = (jh.max(loo).max(0.03), jv.max(loo).max(0.03));
        let sigma = sigma_h.hypot(sigma_v);
        let radius = (3.0 * sigma_h + SEARCH_MARGIN_M).min(MAX_SEARCH_M);
        let local = predicted - origin;
        let found = candidates(points, &local, radius, &modes_for(&s.label), &visible);
        let with_height = heights && s.h_m.is_some();
        let survey_h = s.sigma_h_m.unwrap_or(0.02);
        let survey_v = s.sigma_v_m.unwrap_or(0.03);
        // How far a find is from the prediction, in its own sigmas (χ², horizontal and, where
        // both sides have heights, vertical), and in metres.
        let offset = |sn: &Snapped| {
            let d = Vector3::from(sn.position) - local;
            let sh = sigma_h.hypot(sn.spread_m).hypot(survey_h);
            let sv = sigma_v.hypot(sn.sigma_v_m).hypot(survey_v);
            let mut chi2 = (d.xy().norm() / sh).powi(2);
            if with_height {
                chi2 += (d.z / sv).powi(2);
            }
            let metres = if with_height { d.norm() } else { d.xy().norm() };
            (chi2, metres, d.xy().norm())
        };
        let mut scored: Vec<((f64, f64, f64), Snapped, SnapMode)> = found
            .into_iter()
            .map(|(sn, mode)| (offset(&sn), sn, mode))
            .filter(|(d, _, _)| d.2 <= radius)
            .collect();
        scored.sort_by(|a, b| a.0.0.total_cmp(&b.0.0));
        let Some(((chi2, best, _), snapped, mode)) = scored.first().cloned() else {
            round.misses.push(miss(format!(
                "nothing to snap to within {radius:.2} m of where the fit puts it (hidden, out of view, or not a {})",
                modes_for(&s.label)
                    .iter()
                    .map(|m| m.name())
                    .collect::<Vec<_>>()
                    .join(" or ")
            )));
            continue;
        };
        let rival = scored.get(1).map(|r| r.0);
        // How often a right pair lies at least this far off (the χ² tail), the snap's own
        // spread, and how much better it fits than the next distinct feature in reach.
        let c_offset = chi2_tail(chi2, if with_height { 3 } else { 2 });
        let c_snap = (-0.5 * (snapped.spread_m / 0.10).powi(2)).exp();
        let c_rival = rival.map_or(1.0, |r| 1.0 - (-0.5 * (r.0 - chi2)).exp());
        let confidence = (c_offset * c_snap * c_rival).clamp(0.0, 1.0);
        // A tenth of a millimetre: what a CSV should carry of a find good to centimetres.
        let position = (Vector3::from(snapped.position) + origin).map(|v| (v * 1e4).round() / 1e4);
        let mut pair = s.clone();
        pair.point_in_lidar = Some(position.into());
        pair.source = Source::Auto;
        pair.enabled = true;
        // The pair's σ: the survey's and the snap's together (a pole whose foot is hidden
        // has its height from the ground around, to a decimetre).
        let tenth_mm = |v: f64| (v * 1e4).round() / 1e4;
        pair.sigma_h_m = Some(tenth_mm(survey_h.hypot(snapped.spread_m)));
        pair.sigma_v_m = Some(tenth_mm(survey_v.hypot(snapped.sigma_v_m)));
        pair.confidence = Some((confidence * 1e3).round() / 1e3);
        round.proposals.push(Proposal {
            pair,
            confidence,
            offset_m: best,
            predicted_sigma_m: sigma,
            search_radius_m: radius,
            how: snapped.how.clone(),
            mode,
            rival_offset_m: rival.map(|r| r.1),
            loo_gain_m: None,
        });
    }
    drop_shared_features(&mut round);
    rank_by_gain(&mut round, pairs, options);
    Ok(round)
}

/// P(χ²ₖ ≥ x) for k = 2 or 3 degrees of freedom.
fn chi2_tail(x: f64, k: u32) -> f64 {
    let x = x.max(0.0);
    if k == 2 {
        return (-0.5 * x).exp();
    }
    let r = (0.5 * x).sqrt();
    erfc(r) + (2.0 * x / std::f64::consts::PI).sqrt() * (-0.5 * x).exp()
}

/// The complementary error function (Numerical Recipes' erfcc, |error| < 1.2e-7).
fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98
                                + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 { r } else { 2.0 - r }
}

/// Rounds of [`find`]: the proposals at or above `min_confidence` are accepted, refit, and
/// searched from again, until a round accepts none or `max_rounds` ran.
pub fn autopair(
    points: &PackedPoints,
    pairs: &[Pair],
    survey: &[Pair],
    options: &CalibrateOptions,
    min_confidence: f64,
    max_rounds: usize,
) -> Result<Outcome, String> {
    let mut out = Outcome {
        pairs: pairs.to_vec(),
        ..Outcome::default()
    };
    for _ in 0..max_rounds.max(1) {
        let round = find(points, &out.pairs, survey, options)?;
        out.rounds += 1;
        let (take, below): (Vec<Proposal>, Vec<Proposal>) = round
            .proposals
            .into_iter()
            .partition(|p| p.confidence >= min_confidence);
        out.below = below;
        out.misses = round.misses;
        if take.is_empty() {
            break;
        }
        out.pairs.extend(take.iter().map(|p| p.pair.clone()));
        out.accepted.extend(take);
    }
    Ok(out)
}

/// Distinct features near `at` (about the points' origin): seeds nearest the predicted spot
/// first (returns above the predicted foot, where an upright is, before the ground), each
/// snapped by the first of `modes` that succeeds.
fn candidates(
    points: &PackedPoints,
    at: &Vector3<f64>,
    radius: f64,
    modes: &[SnapMode],
    visible: &dyn Fn(u32) -> bool,
) -> Vec<(Snapped, SnapMode)> {
    if !(at.iter().all(|v| v.is_finite())) {
        return Vec::new();
    }
    let near = points
        .grid()
        .within_xy(&points.points, at.x as f32, at.y as f32, radius as f32);
    let mut near: Vec<(usize, f64, f64)> = near
        .into_iter()
        .filter(|&i| visible(points.attributes(i)))
        .map(|i| {
            let p = points.position(i);
            let d = (f64::from(p[0]) - at.x).hypot(f64::from(p[1]) - at.y);
            (i, d, f64::from(p[2]) - at.z)
        })
        .collect();
    // Index order first, so that ties in distance do not depend on the grid.
    near.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    let upright = |dz: f64| (0.3..3.0).contains(&dz);
    let mut seeds: Vec<usize> = near.iter().filter(|n| upright(n.2)).map(|n| n.0).collect();
    seeds.extend(near.iter().filter(|n| !upright(n.2)).map(|n| n.0));
    let mut found: Vec<(Snapped, SnapMode)> = Vec::new();
    let mut tried = 0;
    for seed in seeds {
        if found.len() >= MAX_CANDIDATES || tried >= 4 * MAX_CANDIDATES {
            break;
        }
        let p = points.position(seed);
        // A seed on a feature already found adds nothing.
        if found.iter().any(|(s, _)| {
            (s.position[0] - f64::from(p[0])).hypot(s.position[1] - f64::from(p[1])) < 0.5
        }) {
            continue;
        }
        tried += 1;
        for &mode in modes {
            if let Ok(s) = snap(points, seed, mode, visible) {
                let same = found.iter().any(|(f, _)| {
                    (f.position[0] - s.position[0]).hypot(f.position[1] - s.position[1])
                        < SAME_FEATURE_M
                });
                if !same && s.position.iter().all(|v| v.is_finite()) {
                    found.push((s, mode));
                }
                break;
            }
        }
    }
    found
}

/// Two surveyed points snapped to the same feature: the one that fits it better keeps it;
/// the other is a miss.
fn drop_shared_features(round: &mut Round) {
    let at: Vec<Option<[f64; 3]>> = round
        .proposals
        .iter()
        .map(|p| p.pair.point_in_lidar)
        .collect();
    let keep: Vec<bool> = (0..at.len())
        .map(|i| {
            !(0..at.len()).any(|j| {
                let (Some(pa), Some(pb)) = (at[i], at[j]) else {
                    return false;
                };
                let close = (pa[0] - pb[0]).hypot(pa[1] - pb[1]) < SAME_FEATURE_M;
                let worse = (round.proposals[i].offset_m, i) > (round.proposals[j].offset_m, j);
                i != j && close && worse
            })
        })
        .collect();
    let mut k = 0;
    let mut misses = Vec::new();
    round.proposals.retain(|p| {
        let kept = keep[k];
        k += 1;
        if !kept {
            misses.push(Miss {
                id: p.pair.id.clone(),
                why: "the feature found is another surveyed point's, which fits it better".into(),
            });
        }
        kept
    });
    round.misses.extend(misses);
}

/// Each proposal's drop in leave-one-out RMSE when added alone; most useful first (the
/// most confident where the gains tie).
fn rank_by_gain(round: &mut Round, pairs: &[Pair], options: &CalibrateOptions) {
    let now = round.loo_rmse_m;
    for p in &mut round.proposals {
        let mut with: Vec<Pair> = pairs.to_vec();
        with.push(p.pair.clone());
        p.loo_gain_m = calibrate(&with, options)
            .ok()
            .and_then(|c| c.loo_rmse)
            .map(|r| now - r.total.unwrap_or(r.horizontal));
    }
    round.proposals.sort_by(|a, b| {
        let g = |p: &Proposal| p.loo_gain_m.unwrap_or(f64::NEG_INFINITY);
        g(b).total_cmp(&g(a))
            .then(b.confidence.total_cmp(&a.confidence))
    });
}

/// The fits leaving one fit pair out, for the spread of a prediction.
struct Jackknife {
    fits: Vec<Calibration>,
}

impl Jackknife {
    fn new(pairs: &[Pair], options: &CalibrateOptions) -> Self {
        let fit: Vec<usize> = (0..pairs.len()).filter(|&i| pairs[i].is_fit()).collect();
        let fits = fit
            .iter()
            .filter_map(|&k| {
                let mut rest = pairs.to_vec();
                rest[k].enabled = false;
                calibrate_without_loo(&rest, options).ok()
            })
            .collect();
        Self { fits }
    }

    /// One-sigma of the prediction of `at` (whose full-fit prediction is `predicted`),
    /// horizontal and vertical, m: (n − 1)/n × the sum of the squared deviations, as the
    /// jackknife has it.
    fn sigma_at(&self, at: &Geodetic, predicted: &Vector3<f64>) -> (f64, f64) {
        let preds: Vec<Vector3<f64>> = self
            .fits
            .iter()
            .filter_map(|c| c.lidar_from_geodetic(at))
            .collect();
        let n = preds.len() as f64;
        if n < 2.0 {
            return (0.0, 0.0);
        }
        let mean = preds.iter().sum::<Vector3<f64>>() / n;
        let k = (n - 1.0) / n;
        let var_h = preds
            .iter()
            .map(|p| (p - mean).xy().norm_squared())
            .sum::<f64>()
            * k;
        let var_v = preds.iter().map(|p| (p.z - mean.z).powi(2)).sum::<f64>() * k;
        // The full fit's own prediction is the centre; a biased mean shows as spread too.
        let bias = mean - predicted;
        (
            var_h.sqrt().max(bias.xy().norm()),
            var_v.sqrt().max(bias.z.abs()),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_chi2_tail_is_right() {
        // scipy.stats.chi2.sf
        assert!((chi2_tail(1.0, 2) - 0.606_530_66).abs() < 1e-6);
        assert!((chi2_tail(1.0, 3) - 0.801_251_91).abs() < 1e-6);
        assert!((chi2_tail(7.814_727_9, 3) - 0.05).abs() < 1e-6);
        assert!((chi2_tail(0.0, 3) - 1.0).abs() < 1e-6);
    }

    #[test]
    fn labels_choose_the_snap() {
        assert_eq!(
            modes_for("light pole 3"),
            vec![SnapMode::Pole { at_ground: true }]
        );
        assert_eq!(
            modes_for("Hydrant"),
            vec![SnapMode::Pole { at_ground: true }]
        );
        assert_eq!(
            modes_for("building NE near corner"),
            vec![SnapMode::Corner {
                height: CornerHeight::Ground
            }]
        );
        assert_eq!(
            modes_for("kerb corner NE"),
            vec![SnapMode::Corner {
                height: CornerHeight::Top
            }]
        );
        assert_eq!(modes_for("feature 7").len(), 2);
    }
}
