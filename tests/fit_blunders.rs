//! Gross blunders never hang a fit: a mistyped coordinate (1 m to 10,000 km off, in 1 to 3
//! pairs of a good set) gives every model a fit or a typed error, never a NaN, and a fit
//! that cannot be made names the pair that breaks it.
//!
//! Before the solves were bounded, NE03's longitude typed as −119.7 made the similarity fit
//! loop forever inside nalgebra's SVD (and `analyze`, which fits every model, with it).

use std::sync::mpsc;
use std::time::Duration;

use proptest::prelude::*;
use tiepoint_core::calibrate::{CalibrateError, CalibrateOptions, calibrate};
use tiepoint_core::fit::Model;
use tiepoint_core::pairs::{Pair, read_pairs_csv};

/// Generous: a fit of 20 pairs takes milliseconds; a hang takes forever.
const GUARD: Duration = Duration::from_secs(60);

fn good_pairs() -> Vec<Pair> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/ne_pairs.csv");
    read_pairs_csv(&path).expect("the bundled pairs read")
}

/// Runs `calibrate` for every model on a worker; panics (failing the test) if any does not
/// return within the guard, or returns non-finite numbers.
fn every_model_returns(pairs: Vec<Pair>, what: &str) -> Vec<Result<(), CalibrateError>> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let results: Vec<_> = Model::ALL
            .into_iter()
            .map(|model| {
                calibrate(&pairs, &CalibrateOptions::new(model)).map(|cal| {
                    let finite = cal.ecef_from_lidar.iter().all(|v| v.is_finite())
                        && cal.sensor.position().is_finite()
                        && cal.rmse.horizontal.is_finite()
                        && cal
                            .pairs
                            .iter()
                            .all(|r| r.residual.e.is_finite() && r.residual.n.is_finite());
                    (model, finite)
                })
            })
            .collect();
        let _ = tx.send(results);
    });
    let results = rx
        .recv_timeout(GUARD)
        .unwrap_or_else(|_| panic!("{what}: a fit did not return within {GUARD:?}"));
    results
        .into_iter()
        .map(|r| {
            r.map(|(model, finite)| {
                assert!(
                    finite,
                    "{what}: the {model} fit returned a non-finite number"
                );
            })
        })
        .collect()
}

/// Moves a pair's reference `metres` along `bearing_deg` on the sphere (good enough for a
/// blunder), keeping the latitude in range and the longitude in −180..180.
fn displaced(p: &Pair, metres: f64, bearing_deg: f64) -> Pair {
    let d = metres / 6_371_000.0;
    let (lat, lon, b) = (
        p.lat_deg.to_radians(),
        p.lon_deg.to_radians(),
        bearing_deg.to_radians(),
    );
    let lat2 = (lat.sin() * d.cos() + lat.cos() * d.sin() * b.cos()).asin();
    let lon2 = lon + (b.sin() * d.sin() * lat.cos()).atan2(d.cos() - lat.sin() * lat2.sin());
    Pair {
        lat_deg: lat2.to_degrees().clamp(-90.0, 90.0),
        lon_deg: (lon2.to_degrees() + 180.0).rem_euclid(360.0) - 180.0,
        ..p.clone()
    }
}

#[test]
fn the_reported_typo_in_ne03_returns_and_is_named() {
    let mut pairs = good_pairs();
    let ne03 = pairs.iter_mut().find(|p| p.id == "NE03").expect("NE03");
    ne03.lon_deg = -119.7;
    let results = every_model_returns(pairs.clone(), "NE03 lon −119.7");
    // Whatever each model makes of it, the pair must be singled out: as the one that breaks
    // the fit, or flagged as an outlier in a fit that succeeds.
    for (model, r) in Model::ALL.into_iter().zip(&results) {
        match r {
            Err(e) => assert!(e.to_string().contains("NE03"), "{model}: {e}"),
            Ok(()) => {
                let cal = calibrate(&pairs, &CalibrateOptions::new(model)).unwrap();
                let i = pairs.iter().position(|p| p.id == "NE03").unwrap();
                let r = cal.pairs.iter().find(|r| r.index == i).unwrap();
                assert!(r.outlier, "{model}: NE03 is 8 km off and not flagged");
            }
        }
    }
}

#[test]
fn a_pair_at_the_antimeridian_returns() {
    let mut pairs = good_pairs();
    pairs[2].lon_deg = 180.0;
    every_model_returns(pairs, "a pair at lon 180");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    /// 1–3 pairs moved 1 m – 10,000 km (log-uniform) in any direction; sometimes the LiDAR
    /// half is off by up to 1 km instead, or the height by up to 5 km.
    #[test]
    fn random_gross_blunders_never_hang_or_give_nan(
        blunders in prop::collection::vec(
            (0usize..64, 0.0f64..7.0, 0.0f64..360.0, 0u8..4, -1_000.0f64..1_000.0),
            1..=3,
        ),
    ) {
        let mut pairs = good_pairs();
        let n = pairs.len();
        let mut what = Vec::new();
        let mut ids = Vec::new();
        for (i, log_m, bearing, kind, lidar_off) in blunders {
            let i = i % n;
            let metres = 10f64.powf(log_m);
            pairs[i] = match kind {
                0 | 1 => displaced(&pairs[i], metres, bearing),
                2 => {
                    let mut p = pairs[i].clone();
                    if let Some(xyz) = p.point_in_lidar.as_mut() {
                        xyz[(bearing as usize) % 3] = lidar_off;
                    }
                    p
                }
                _ => {
                    let mut p = pairs[i].clone();
                    p.h_m = p.h_m.map(|h| h + (metres.min(5_000.0)).copysign(lidar_off));
                    p
                }
            };
            what.push(format!("{} kind {kind} {metres:.0} m", pairs[i].id));
            ids.push(pairs[i].id.clone());
        }
        let what = what.join(", ");
        let results = every_model_returns(pairs, &what);
        // One pair wrong: every model that refuses names it (by id, as the one to fix).
        ids.sort();
        ids.dedup();
        if let [id] = ids.as_slice() {
            for (model, r) in Model::ALL.into_iter().zip(&results) {
                if let Err(e) = r {
                    prop_assert_eq!(
                        e.suspect_pair(),
                        Some(id.as_str()),
                        "{}: {}: the {} fit's refusal does not name {}: {}",
                        what, model, model, id, e
                    );
                }
            }
        }
    }
}

/// The verification's case: NE16 ~5,000 km off (64.19° N, 171.01° W). The rigid and
/// horizontal fits came out with the sensor 61 km under the ground and were refused
/// ("`sensor` is wrong: ellipsoidal height −61676 m …") without naming NE16.
#[test]
fn a_single_gross_blunder_is_named_by_every_model_that_refuses() {
    let mut pairs = good_pairs();
    let ne16 = pairs.iter_mut().find(|p| p.id == "NE16").expect("NE16");
    ne16.lat_deg = 64.19;
    ne16.lon_deg = -171.01;
    let results = every_model_returns(pairs, "NE16 at 64.19, -171.01");
    for (model, r) in Model::ALL.into_iter().zip(results) {
        let e = r.expect_err("a pair 5,000 km off cannot give a usable calibration");
        assert_eq!(e.suspect_pair(), Some("NE16"), "{model}: {e}");
        let said = e.to_string();
        assert!(
            said.contains("NE16") && said.contains("without it"),
            "{model}: {said}"
        );
        if matches!(model, Model::Rigid | Model::Horizontal) {
            assert!(
                matches!(e, CalibrateError::PairMakesUnusable { .. }) && said.contains("`sensor`"),
                "{model}: {said}"
            );
        }
    }
}
