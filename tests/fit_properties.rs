//! The fit models recover known poses: exactly without noise, consistently with the noise
//! when there is some; degenerate input gives a typed error, never a NaN.

use nalgebra::{DMatrix, Matrix3, Matrix4, Vector3};
use proptest::prelude::*;
use tiepoint_core::calibrate::{CalibrateError, CalibrateOptions, calibrate};
use tiepoint_core::fit::{self, FitError, Model, Observation, SolveOptions};
use tiepoint_core::geodesy::{Geodetic, LocalFrame};
use tiepoint_core::pairs::{Pair, Role, Source};
use tiepoint_core::pose::rotation_from_roll_pitch_yaw;

fn obs(lidar: Vector3<f64>, enu: Vector3<f64>) -> Observation {
    Observation {
        point_in_lidar: lidar,
        point_in_enu: enu,
        has_height: true,
        weight_h: 1.0,
        weight_v: 1.0,
    }
}

fn pose(roll_deg: f64, pitch_deg: f64, yaw_deg: f64, t: Vector3<f64>, scale: f64) -> Matrix4<f64> {
    let r = rotation_from_roll_pitch_yaw(
        roll_deg.to_radians(),
        pitch_deg.to_radians(),
        yaw_deg.to_radians(),
    );
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0).copy_from(&(scale * r));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&t);
    m
}

fn apply(m: &Matrix4<f64>, p: &Vector3<f64>) -> Vector3<f64> {
    m.transform_point(&(*p).into()).coords
}

/// Largest distance between where two transforms put a set of probe points (a 100 m box
/// around the sensor): a pose error in metres, independent of parametrisation.
fn max_disagreement_m(a: &Matrix4<f64>, b: &Matrix4<f64>) -> f64 {
    let mut worst: f64 = 0.0;
    for x in [-50.0, 0.0, 50.0] {
        for y in [-50.0, 0.0, 50.0] {
            for z in [-5.0, 0.0, 5.0] {
                let p = Vector3::new(x, y, z);
                worst = worst.max((apply(a, &p) - apply(b, &p)).norm());
            }
        }
    }
    worst
}

fn lidar_points() -> impl Strategy<Value = Vec<Vector3<f64>>> {
    prop::collection::vec(
        (5.0f64..70.0, -180.0f64..180.0, -4.0f64..6.0).prop_map(|(r, az, z)| {
            let a = az.to_radians();
            Vector3::new(r * a.cos(), r * a.sin(), z)
        }),
        6..30,
    )
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(128))]

    #[test]
    fn rigid_similarity_affine_recover_exact_poses(
        yaw in -180.0f64..180.0, roll in -10.0f64..10.0, pitch in -10.0f64..10.0,
        tx in -40.0f64..40.0, ty in -40.0f64..40.0, tz in -3.0f64..8.0,
        scale in 0.99f64..1.01,
        points in lidar_points(),
    ) {
        let t = Vector3::new(tx, ty, tz);
        for (model, s) in [(Model::Rigid, 1.0), (Model::Similarity, scale), (Model::Affine, scale)] {
            let truth = pose(roll, pitch, yaw, t, s);
            let o: Vec<Observation> = points.iter().map(|p| obs(*p, apply(&truth, p))).collect();
            let fitted = fit::solve(model, &o, &SolveOptions::default()).unwrap();
            let err = max_disagreement_m(&fitted.enu_from_lidar, &truth);
            // Exact to rounding for every model (20,000 cases: below 1e-10 m), the affine's
            // near-planar points included, since the solvers refine nalgebra's SVD.
            prop_assert!(err < 1e-9, "{model}: {err} m");
            prop_assert!((fitted.scale - s).abs() < 1e-12);
        }
    }

    #[test]
    fn horizontal_recovers_level_poses(
        yaw in -180.0f64..180.0, tx in -40.0f64..40.0, ty in -40.0f64..40.0, tz in 0.0f64..8.0,
        scale in 0.99f64..1.01, points in lidar_points(),
    ) {
        let truth = pose(0.0, 0.0, yaw, Vector3::new(tx, ty, tz), 1.0);
        let o: Vec<Observation> = points.iter().map(|p| obs(*p, apply(&truth, p))).collect();
        let fitted = fit::solve(Model::Horizontal, &o, &SolveOptions::default()).unwrap();
        prop_assert!(max_disagreement_m(&fitted.enu_from_lidar, &truth) < 1e-9);

        // With scale, on horizontal coordinates only: no heights, the sensor height given.
        let mut scaled = pose(0.0, 0.0, yaw, Vector3::new(tx, ty, tz), scale);
        scaled[(2, 2)] = 1.0;
        let o: Vec<Observation> = points
            .iter()
            .map(|p| Observation { has_height: false, ..obs(*p, apply(&scaled, p)) })
            .collect();
        let options = SolveOptions { horizontal_scale: true, sensor_up_m: Some(tz), level: None };
        let fitted = fit::solve(Model::Horizontal, &o, &options).unwrap();
        prop_assert!(max_disagreement_m(&fitted.enu_from_lidar, &scaled) < 1e-9);
        prop_assert!((fitted.scale - scale).abs() < 1e-12);
    }

    #[test]
    fn anisotropic_weights_still_recover_exact_poses(
        yaw in -180.0f64..180.0, roll in -10.0f64..10.0, pitch in -10.0f64..10.0,
        points in lidar_points(), wv in 0.01f64..100.0,
    ) {
        let truth = pose(roll, pitch, yaw, Vector3::new(3.0, -7.0, 2.8), 1.0);
        let o: Vec<Observation> = points
            .iter()
            .map(|p| Observation { weight_v: wv, ..obs(*p, apply(&truth, p)) })
            .collect();
        for model in [Model::Rigid, Model::Similarity] {
            let fitted = fit::solve(model, &o, &SolveOptions::default()).unwrap();
            prop_assert!(max_disagreement_m(&fitted.enu_from_lidar, &truth) < 1e-9);
        }
    }

    /// Whatever the input (duplicates, lines, a single place), the answer is an error or
    /// finite numbers.
    #[test]
    fn degenerate_input_never_gives_nan(
        base in prop::collection::vec((-3i32..3, -3i32..3, -1i32..1), 0..8),
        model_i in 0usize..4,
    ) {
        let model = Model::ALL[model_i];
        let o: Vec<Observation> = base
            .iter()
            .map(|&(x, y, z)| {
                let p = Vector3::new(f64::from(x), f64::from(y), f64::from(z));
                obs(p, p * 2.0)
            })
            .collect();
        if let Ok(t) = fit::solve(model, &o, &SolveOptions::default()) {
            prop_assert!(t.enu_from_lidar.iter().all(|v| v.is_finite()));
            prop_assert!(t.condition_number.is_finite() || model == Model::Horizontal);
        }
    }
}

#[test]
fn reflection_guard_keeps_a_proper_rotation() {
    // A left-handed LiDAR frame (y mirrored) cannot be fitted by a rotation: the guard keeps
    // det = +1 and the residuals show the mistake instead of a mirrored "pose".
    let truth = pose(0.0, 0.0, 30.0, Vector3::new(1.0, 2.0, 3.0), 1.0);
    let points: Vec<Vector3<f64>> = (0..10)
        .map(|i| {
            let a = f64::from(i) * 0.7;
            Vector3::new(20.0 * a.cos(), 15.0 * a.sin(), f64::from(i % 3))
        })
        .collect();
    let o: Vec<Observation> = points
        .iter()
        .map(|p| obs(Vector3::new(p.x, -p.y, p.z), apply(&truth, p)))
        .collect();
    let t = fit::solve(Model::Rigid, &o, &SolveOptions::default()).unwrap();
    let r: Matrix3<f64> = t.enu_from_lidar.fixed_view::<3, 3>(0, 0).into();
    assert!((r.determinant() - 1.0).abs() < 1e-12);
    assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
}

#[test]
fn degenerate_geometry_gives_typed_errors_with_sentences() {
    let line: Vec<Observation> = (0..6)
        .map(|i| {
            let p = Vector3::new(f64::from(i) * 5.0, f64::from(i) * 2.0, 0.0);
            obs(p, p)
        })
        .collect();
    let e = fit::solve(Model::Rigid, &line, &SolveOptions::default()).unwrap_err();
    assert!(matches!(e, FitError::Collinear { .. }), "{e}");
    assert!(e.to_string().contains("one line"));

    let plane: Vec<Observation> = (0..8)
        .map(|i| {
            let a = f64::from(i);
            let p = Vector3::new(10.0 * a.cos(), 10.0 * a.sin(), 0.0);
            obs(p, p)
        })
        .collect();
    let e = fit::solve(Model::Affine, &plane, &SolveOptions::default()).unwrap_err();
    assert!(matches!(e, FitError::Coplanar { .. }), "{e}");
    assert!(fit::solve(Model::Rigid, &plane, &SolveOptions::default()).is_ok());

    let e = fit::solve(Model::Rigid, &plane[..2], &SolveOptions::default()).unwrap_err();
    assert_eq!(
        e.to_string(),
        "the rigid model needs at least 3 enabled fit pairs, there are 2; add 1 more"
    );

    let no_height: Vec<Observation> = plane
        .iter()
        .map(|o| Observation {
            has_height: false,
            ..*o
        })
        .collect();
    let e = fit::solve(Model::Horizontal, &no_height, &SolveOptions::default()).unwrap_err();
    assert_eq!(e, FitError::NoVertical);

    let same_place: Vec<Observation> = (0..4)
        .map(|_| obs(Vector3::new(1.0, 1.0, 0.0), Vector3::zeros()))
        .collect();
    let e = fit::solve(Model::Horizontal, &same_place, &SolveOptions::default()).unwrap_err();
    assert!(matches!(e, FitError::Coincident { .. }), "{e}");
}

fn pair(id: &str, lidar: Vector3<f64>, at: Geodetic, h: Option<f64>) -> Pair {
    Pair {
        id: id.into(),
        label: String::new(),
        point_in_lidar: Some(lidar.into()),
        lat_deg: at.lat_deg,
        lon_deg: at.lon_deg,
        h_m: h,
        held_h_m: None,
        source: Source::Gnss,
        sigma_h_m: None,
        sigma_v_m: None,
        enabled: true,
        role: Role::Fit,
        confidence: None,
    }
}

#[test]
fn missing_heights_are_named() {
    let frame = LocalFrame::new(Geodetic::lat_lon_h(39.5, -119.8, 1370.0));
    let pairs: Vec<Pair> = (0..5)
        .map(|i| {
            let p = Vector3::new(10.0 * f64::from(i).cos(), 10.0 * f64::from(i).sin(), 0.0);
            let g = frame.reverse(&p);
            pair(&format!("P{i}"), p, g, (i != 2 && i != 4).then_some(g.h_m))
        })
        .collect();
    let e = calibrate(&pairs, &CalibrateOptions::new(Model::Rigid)).unwrap_err();
    assert!(matches!(e, CalibrateError::MissingHeights { .. }));
    assert!(e.to_string().contains("P2, P4"), "{e}");
    // The horizontal model takes them (in the data's own level frame, so the sensor is level).
    let options = CalibrateOptions {
        origin: Some(frame.origin()),
        ..CalibrateOptions::new(Model::Horizontal)
    };
    let cal = calibrate(&pairs, &options).unwrap();
    assert!(cal.rmse.horizontal < 1e-8 && cal.rmse.vertical.unwrap() < 1e-8);
}

/// Through lat/lon/h degrees and metres (as a file carries them) and back: the fitted
/// `ecef_from_lidar` equals the true one within f64 rounding of ECEF coordinates.
#[test]
fn calibrate_recovers_pose_end_to_end_through_geodetic_coordinates() {
    let site = Geodetic::lat_lon_h(39.544_56, -119.809, 1370.0);
    let frame = LocalFrame::new(site);
    let truth = pose(0.9, -1.6, 213.0, Vector3::new(11.6, 11.9, 2.74), 1.0);
    let pairs: Vec<Pair> = (0..13)
        .map(|i| {
            let a = f64::from(i) * 2.4;
            let p = Vector3::new(
                (8.0 + 4.0 * f64::from(i)) * a.cos(),
                (8.0 + 4.0 * f64::from(i)) * a.sin(),
                -2.7 + 0.1 * f64::from(i % 4),
            );
            let g = frame.reverse(&apply(&truth, &p));
            pair(&format!("P{i}"), p, g, Some(g.h_m))
        })
        .collect();
    for model in [Model::Rigid, Model::Similarity, Model::Affine] {
        let cal = calibrate(&pairs, &CalibrateOptions::new(model)).unwrap();
        let truth_ecef = frame.ecef_from_enu_matrix() * truth;
        let err = max_disagreement_m(&cal.ecef_from_lidar, &truth_ecef);
        assert!(err < 2e-8, "{model}: {err} m");
        assert!(
            (cal.sensor.yaw_deg - (213.0 - 360.0)).abs() < 1e-3,
            "{}",
            cal.sensor.yaw_deg
        );
    }
}

/// 13 pairs, 2 cm isotropic noise on the references: the rigid fit's error at the sensor
/// origin matches the first-order prediction σ²·G(JᵀJ)⁻¹Gᵀ (and is ~1 cm).
#[test]
fn noise_of_2_cm_gives_consistent_pose_error() {
    let sigma = 0.02;
    let truth = pose(0.9, -1.6, 213.0, Vector3::new(11.6, 11.9, 2.74), 1.0);
    let points: Vec<Vector3<f64>> = (0..13)
        .map(|i| {
            let a = f64::from(i) * 2.4;
            let r = 8.0 + 4.0 * f64::from(i);
            Vector3::new(r * a.cos(), r * a.sin(), -2.7 + 0.3 * f64::from(i % 4))
        })
        .collect();
    let mut rng = Lcg(0x5eed);
    let trials = 400;
    let mut sum_sq = 0.0;
    for _ in 0..trials {
        let o: Vec<Observation> = points
            .iter()
            .map(|p| {
                let noise = Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * sigma;
                obs(*p, apply(&truth, p) + noise)
            })
            .collect();
        let fitted = fit::solve(Model::Rigid, &o, &SolveOptions::default()).unwrap();
        let origin = Vector3::zeros();
        sum_sq += (apply(&fitted.enu_from_lidar, &origin) - apply(&truth, &origin)).norm_squared();
    }
    let empirical = (sum_sq / f64::from(trials)).sqrt();

    // First-order prediction: parameters (δθ, δt) about the LiDAR centroid.
    let r: Matrix3<f64> = truth.fixed_view::<3, 3>(0, 0).into();
    let mu = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let mut jac = DMatrix::zeros(3 * points.len(), 6);
    for (i, p) in points.iter().enumerate() {
        let skew = -(r * (p - mu)).cross_matrix();
        for k in 0..3 {
            for c in 0..3 {
                jac[(3 * i + k, c)] = skew[(k, c)];
            }
            jac[(3 * i + k, 3 + k)] = 1.0;
        }
    }
    let cov = (jac.transpose() * &jac).try_inverse().unwrap() * sigma * sigma;
    let g_skew = -(r * (-mu)).cross_matrix();
    let mut g = DMatrix::zeros(3, 6);
    for k in 0..3 {
        for c in 0..3 {
            g[(k, c)] = g_skew[(k, c)];
        }
        g[(k, 3 + k)] = 1.0;
    }
    let predicted = (&g * cov * g.transpose()).trace().sqrt();
    println!(
        "sensor position error over {trials} trials: empirical RMS {empirical:.4} m, predicted {predicted:.4} m"
    );
    assert!(
        (0.85..1.15).contains(&(empirical / predicted)),
        "empirical {empirical} m vs predicted {predicted} m"
    );
    assert!(
        empirical < sigma,
        "sensor error {empirical} m should be below the per-pair noise"
    );
}

/// The dissertation's affine model, its eq. 13 T = (AᵀA)⁻¹AᵀB with A the LiDAR rows and B
/// the ECEF rows, solved directly; our ENU-frame SVD solve maps every point to the same place.
#[test]
fn affine_reproduces_dissertation_equation_13() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/sample_data/ne_pairs.csv"
    ))
    .unwrap();
    let pairs: Vec<Pair> = tiepoint_core::pairs::read_pairs_csv_str(&text, "ne_pairs.csv")
        .unwrap()
        .into_iter()
        .filter(|p| p.h_m.is_some())
        .take(13)
        .map(|p| Pair {
            sigma_h_m: None,
            sigma_v_m: None,
            role: Role::Fit,
            ..p
        })
        .collect();
    assert_eq!(pairs.len(), 13);
    let m = pairs.len();
    let mut a = DMatrix::zeros(m, 4);
    let mut b = DMatrix::zeros(m, 4);
    for (i, p) in pairs.iter().enumerate() {
        let ecef = Geodetic::lat_lon_h(p.lat_deg, p.lon_deg, p.h_m.unwrap()).to_ecef();
        for c in 0..3 {
            a[(i, c)] = p.lidar().unwrap()[c];
            b[(i, c)] = ecef[c];
        }
        a[(i, 3)] = 1.0;
        b[(i, 3)] = 1.0;
    }
    // Eq. 13 as written (normal equations on ECEF rows ~6e6 m), and the same least-squares
    // problem in ECEF solved by SVD.
    let t = (a.transpose() * &a).try_inverse().unwrap() * a.transpose() * &b;
    let t_svd = a.clone().svd(true, true).solve(&b, 1e-15).unwrap();
    let cal = calibrate(&pairs, &CalibrateOptions::new(Model::Affine)).unwrap();
    let (mut worst_normal, mut worst_svd): (f64, f64) = (0.0, 0.0);
    for p in &pairs {
        let row = DMatrix::from_row_slice(
            1,
            4,
            &[
                p.lidar().unwrap()[0],
                p.lidar().unwrap()[1],
                p.lidar().unwrap()[2],
                1.0,
            ],
        );
        let ours = apply(&cal.ecef_from_lidar, &p.lidar().unwrap());
        let dist = |m: &DMatrix<f64>| {
            let theirs = &row * m;
            Vector3::new(theirs[0] - ours.x, theirs[1] - ours.y, theirs[2] - ours.z).norm()
        };
        worst_normal = worst_normal.max(dist(&t));
        worst_svd = worst_svd.max(dist(&t_svd));
    }
    println!(
        "eq. 13 vs ours: normal equations {worst_normal:.2e} m, SVD in ECEF {worst_svd:.2e} m"
    );
    // The normal equations square the condition number and lose digits on ECEF-sized numbers
    // (why we solve in ENU with SVD); the same problem solved stably agrees to far below 1 µm.
    assert!(worst_normal < 1e-4, "normal equations: {worst_normal} m");
    assert!(worst_svd < 1e-7, "SVD: {worst_svd} m");
    // The last column of T is (0, 0, 0, 1)ᵀ, as the dissertation writes it.
    assert!(t[(3, 3)] - 1.0 < 1e-9 && t[(0, 3)].abs() < 1e-9);
    // And on near-coplanar roadside points the affine fit warns about its conditioning.
    assert!(
        cal.warnings.iter().any(|w| matches!(
            w,
            tiepoint_core::calibrate::FitWarning::PoorGeometry {
                model: Model::Affine,
                ..
            }
        ) && w.to_string().contains("coplanar")),
        "{:?}",
        cal.warnings
    );
}

/// A small deterministic Gaussian generator (Box-Muller on an LCG) for the Monte Carlo.
struct Lcg(u64);
impl Lcg {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }
    fn gauss(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * std::f64::consts::PI * v).cos()
    }
}
