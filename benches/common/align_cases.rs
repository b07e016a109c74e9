//! Map-only cases for `tiepoint align`, made from real data: the Autzen aerial LiDAR (the
//! fixture `tests/fixtures/autzen_sensor`, whose truth gives every point's WGS 84 position)
//! seen by made-up pole-mounted sensors at other places and poses, and the sample site's two
//! simulated captures. Each case has its truth, so a calibration can be scored on check
//! points: real LAS returns within the sensor's reach.

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use tiepoint_cloud::PointCloud;
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::geodesy::{Geodetic, LocalFrame, geodetic_from_ecef};
use tiepoint_core::pose::rotation_from_roll_pitch_yaw;

/// Check points are the cloud's returns within this range of the sensor, m.
pub const CHECK_RANGE_M: f64 = 250.0;

pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).to_path_buf()
}

/// One case: the frames, where the user says the sensor is, the ground's height they know,
/// the typed mounting height, the basemap, and the truth.
pub struct Case {
    pub name: String,
    pub clouds: Vec<PointCloud>,
    pub near: (f64, f64),
    pub ground_ellipsoidal_m: f64,
    pub sensor_height_m: f64,
    pub basemap: String,
    /// LiDAR → ECEF, the truth (imagery misregistration included for the sample site: what
    /// the photo shows is where an alignment can put the sensor).
    pub ecef_from_lidar: Matrix4<f64>,
    /// The truth's yaw (LiDAR +x from east, counter-clockwise), degrees.
    pub yaw_deg: f64,
    /// Check points in the LiDAR frame.
    pub checks: Vec<[f64; 3]>,
}

/// How a calibration did on a case's check points.
pub struct Score {
    pub horizontal_median_m: f64,
    pub horizontal_p95_m: f64,
    pub vertical_median_m: f64,
    pub yaw_err_deg: f64,
    pub tilt_err_deg: f64,
}

fn rows(v: &serde_json::Value) -> Matrix4<f64> {
    let mut m = Matrix4::zeros();
    for i in 0..4 {
        for j in 0..4 {
            m[(i, j)] = v[i][j].as_f64().unwrap();
        }
    }
    m
}

fn quantile(v: &mut [f64], q: f64) -> f64 {
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

/// ENU at `g` of a vector given in ECEF.
fn up_at(g: &Geodetic) -> Vector3<f64> {
    LocalFrame::new(*g).enu_from_ecef_rotation().transpose() * Vector3::z()
}

impl Case {
    /// The local up (the ellipsoidal normal at the sensor) in the LiDAR frame: what a level
    /// ground's normal would be.
    pub fn lidar_up(&self) -> Vector3<f64> {
        let r = self.ecef_from_lidar.fixed_view::<3, 3>(0, 0).into_owned();
        let t = self.ecef_from_lidar.fixed_view::<3, 1>(0, 3).into_owned();
        (r.transpose() * up_at(&geodetic_from_ecef(&t))).normalize()
    }

    /// Scores `doc` on the check points and the pose.
    pub fn score(&self, doc: &CalibrationDocument) -> Score {
        let est = doc.ecef_from_lidar_matrix();
        let (mut h, mut v) = (Vec::new(), Vec::new());
        for p in &self.checks {
            let x = Vector4::new(p[0], p[1], p[2], 1.0);
            let t = (self.ecef_from_lidar * x).xyz();
            let e = (est * x).xyz();
            let g = geodetic_from_ecef(&t);
            let d = LocalFrame::new(g).enu_from_ecef_rotation() * (e - t);
            h.push(d.x.hypot(d.y));
            v.push(d.z.abs());
        }
        let yaw_err = ((doc.sensor.yaw_deg - self.yaw_deg + 180.0).rem_euclid(360.0) - 180.0).abs();
        // Tilt error: the angle between the true and the found LiDAR z axes in ECEF.
        let z_true = self.ecef_from_lidar.fixed_view::<3, 3>(0, 0) * Vector3::z();
        let z_est = est.fixed_view::<3, 3>(0, 0) * Vector3::z();
        let tilt = z_true
            .normalize()
            .dot(&z_est.normalize())
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees();
        Score {
            horizontal_median_m: quantile(&mut h, 0.5),
            horizontal_p95_m: quantile(&mut h, 0.95),
            vertical_median_m: quantile(&mut v, 0.5),
            yaw_err_deg: yaw_err,
            tilt_err_deg: tilt,
        }
    }
}

/// A real cloud with its truth: every point's ECEF position, its colours and intensities.
struct Real {
    ecef: Vec<Vector3<f64>>,
    rgb: Option<Vec<[u8; 3]>>,
    intensity: Option<Vec<f32>>,
    truth: serde_json::Value,
}

/// A fixture made from real data (`dir` under tests/fixtures: `file` and `truth.json` with
/// its `lidar_to_ecef` and `pole_base`).
fn real(dir: &str, file: &str) -> Real {
    let dir = root().join("tests/fixtures").join(dir);
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).unwrap()).unwrap();
    let m = rows(&truth["lidar_to_ecef"]);
    let cloud = tiepoint_cloud::open_path(&dir.join(file), &Default::default(), &mut |_| {
        std::ops::ControlFlow::Continue(())
    })
    .unwrap()
    .frame(0, &Default::default())
    .unwrap();
    let ecef = (0..cloud.len())
        .map(|i| {
            let p = cloud.position_f64(i);
            (m * Vector4::new(p[0], p[1], p[2], 1.0)).xyz()
        })
        .collect();
    // A cloud whose intensities are all 0 has none.
    let intensity = cloud
        .intensity
        .clone()
        .filter(|v| v.iter().any(|&x| x != 0.0));
    Real {
        ecef,
        rgb: cloud.rgb.clone(),
        intensity,
        truth,
    }
}

/// What a case's cloud carries for the photo to be compared with.
#[derive(Clone, Copy, PartialEq)]
enum Values {
    Colour,
    IntensityOnly,
}

/// A made-up pose: (name, cloud, values, place (m E, N of its pole base), mount m, yaw,
/// pitch, roll °, where --near is from the truth, m E, N).
type Pose<'a> = (
    &'a str,
    &'a Real,
    Values,
    [f64; 2],
    f64,
    f64,
    f64,
    f64,
    [f64; 2],
);

/// A sensor `mount_m` up from the lowest return within 3 m of `at` (ENU metres from the
/// fixture's pole base), yaw/pitch/roll in degrees; `near` is given `near_off` m (E, N) from
/// the truth.
#[allow(clippy::too_many_arguments)]
fn autzen_case(
    name: &str,
    points: &Real,
    values: Values,
    at: [f64; 2],
    mount_m: f64,
    yaw: f64,
    pitch: f64,
    roll: f64,
    near_off: [f64; 2],
) -> Case {
    let (ecef, truth) = (&points.ecef, &points.truth);
    let base0 = &truth["pole_base"];
    let frame0 = LocalFrame::new(Geodetic::lat_lon_h(
        base0["lat_deg"].as_f64().unwrap(),
        base0["lon_deg"].as_f64().unwrap(),
        base0["h_m"].as_f64().unwrap(),
    ));
    // The pole's base: the return nearest the place asked for (the cloud is sparse: one
    // return per ~100 m²), then the lowest within 6 m of it (the ground, not a roof).
    let enu: Vec<Vector3<f64>> = ecef.iter().map(|p| frame0.enu_from_ecef(p)).collect();
    let d = |e: &Vector3<f64>, c: [f64; 2]| (e.x - c[0]).hypot(e.y - c[1]);
    let nearest = enu
        .iter()
        .min_by(|a, b| d(a, at).total_cmp(&d(b, at)))
        .unwrap();
    let k = (0..enu.len())
        .filter(|&i| d(&enu[i], [nearest.x, nearest.y]) < 6.0)
        .min_by(|&a, &b| enu[a].z.total_cmp(&enu[b].z))
        .unwrap();
    let base = ecef[k];
    let g_base = geodetic_from_ecef(&base);
    let sensor_ecef = base + up_at(&g_base) * mount_m;
    let g_sensor = geodetic_from_ecef(&sensor_ecef);
    let frame = LocalFrame::new(g_sensor);
    let r: Matrix3<f64> =
        rotation_from_roll_pitch_yaw(roll.to_radians(), pitch.to_radians(), yaw.to_radians());
    let lidar: Vec<[f64; 3]> = ecef
        .iter()
        .map(|p| {
            let q = r.transpose() * frame.enu_from_ecef(p);
            [q.x, q.y, q.z]
        })
        .collect();
    let mut cloud = PointCloud::from_f64_positions(&lidar);
    match values {
        Values::Colour => cloud.rgb = points.rgb.clone(),
        Values::IntensityOnly => cloud.intensity = points.intensity.clone(),
    }
    let mut m = Matrix4::identity();
    m.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(frame.enu_from_ecef_rotation().transpose() * r));
    m.fixed_view_mut::<3, 1>(0, 3).copy_from(&sensor_ecef);
    let near = frame.reverse(&Vector3::new(near_off[0], near_off[1], 0.0));
    let checks = lidar
        .iter()
        .filter(|p| p[0].hypot(p[1]) <= CHECK_RANGE_M && p[0].hypot(p[1]) > 2.0)
        .step_by(3)
        .copied()
        .collect();
    Case {
        name: name.to_string(),
        clouds: vec![cloud],
        near: (near.lat_deg, near.lon_deg),
        ground_ellipsoidal_m: g_base.h_m,
        sensor_height_m: mount_m,
        basemap: root()
            .join("tests/fixtures/autzen/autzen_ortho_z14-18.mbtiles")
            .display()
            .to_string(),
        ecef_from_lidar: m,
        yaw_deg: yaw,
        checks,
    }
}

/// The Autzen cases: the fixture's own pose and two more at other places of the same real
/// thin cloud, and the denser `autzen_trim` (another part of the area) in a car park — level
/// within 40 m, the terrain falling 3° within 120 m — by colour and by intensity alone, and
/// on the trim script's own pole on a creek bank (18° within 10 m, 2.6° out to 300 m), where
/// no ground plane is level. All on the real Autzen orthophoto.
pub fn autzen_cases() -> Vec<Case> {
    let thin = real("autzen_sensor", "cloud.las");
    let trim = real("autzen_trim_sensor", "cloud.laz");
    #[rustfmt::skip]
    let cases: [Pose<'_>; 6] = [
        ("autzen-fixture", &thin, Values::Colour, [0.0, 0.0], 6.0, 37.0, 1.5, -0.8, [28.0, 21.0]),
        ("autzen-south-east", &thin, Values::Colour, [150.0, -300.0], 1.96, 150.0, -1.2, 0.8, [-30.0, 25.0]),
        ("autzen-west", &thin, Values::Colour, [-300.0, -600.0], 4.5, 265.0, 0.6, 1.8, [20.0, -35.0]),
        ("autzen-trim", &trim, Values::Colour, [130.0, 35.0], 1.96, 118.0, -1.2, 0.8, [-25.0, 30.0]),
        ("autzen-trim-intensity", &trim, Values::IntensityOnly, [130.0, 35.0], 3.2, 305.0, 0.9, -1.5, [30.0, 20.0]),
        ("autzen-trim-bank", &trim, Values::Colour, [0.0, 0.0], 1.96, 118.0, -1.2, 0.8, [-25.0, 30.0]),
    ];
    cases
        .into_iter()
        .map(|(name, cloud, values, at, mount, yaw, pitch, roll, near)| {
            autzen_case(name, cloud, values, at, mount, yaw, pitch, roll, near)
        })
        .collect()
}

/// The sample site's sensor `name` ("NE"): ten frames of its capture, the truth moved by the
/// imagery's misregistration, check points on a ring of ground around it.
pub fn sample_case(name: &str) -> Case {
    let site = root().join("sample_data/site");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(site.join("truth.json")).unwrap()).unwrap();
    let s = truth["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .find(|s| s["name"] == name)
        .unwrap();
    let c = &truth["centre"];
    let centre = Geodetic::lat_lon_h(
        c["lat_deg"].as_f64().unwrap(),
        c["lon_deg"].as_f64().unwrap(),
        c["h_m"].as_f64().unwrap(),
    );
    let frame = LocalFrame::new(centre);
    let mis = &truth["misregistration_enu_m"];
    let mut enu = rows(&s["enu_from_lidar"]);
    enu[(0, 3)] += mis[0].as_f64().unwrap();
    enu[(1, 3)] += mis[1].as_f64().unwrap();
    let ecef = frame.ecef_from_enu_matrix() * enu;
    let mut source = tiepoint_cloud::open_path(
        &site.join(s["capture"].as_str().unwrap()),
        &Default::default(),
        &mut |_| std::ops::ControlFlow::Continue(()),
    )
    .unwrap();
    let clouds = tiepoint_workflow::levelling::spread_frames(0..source.frame_count(), 10)
        .into_iter()
        .map(|k| source.frame(k, &Default::default()).unwrap())
        .collect();
    let h = s["position_enu_m"][2].as_f64().unwrap();
    let checks = (0..72)
        .map(|k| {
            let a = f64::from(k) * 5f64.to_radians() * 7.0;
            let d = 5.0 + 55.0 * f64::from(k % 12) / 11.0;
            [d * a.cos(), d * a.sin(), -h]
        })
        .collect();
    Case {
        name: format!("sample-{}", name.to_lowercase()),
        clouds,
        near: (centre.lat_deg, centre.lon_deg),
        ground_ellipsoidal_m: centre.h_m,
        sensor_height_m: h,
        basemap: site.join("tiles").display().to_string(),
        ecef_from_lidar: ecef,
        yaw_deg: s["yaw_deg"].as_f64().unwrap(),
        checks,
    }
}
