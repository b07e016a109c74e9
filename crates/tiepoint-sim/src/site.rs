//! Putting the site together and writing it.

use std::fmt::Write as _;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix4, Vector3};
use serde::Serialize;
use tiepoint_core::geodesy::{Geodetic, LocalFrame};

use crate::lidar::{CaptureTiming, Sensor, write_capture};
use crate::ortho::{OrthoOptions, write_tiles};
use crate::rng::Rng;
use crate::scene::{KERB_HEIGHT, Scene};

/// The site centre: the middle of the junction, on the road surface.
pub const CENTRE: Geodetic = Geodetic::lat_lon_h(39.544_56, -119.809, 1370.0);
/// 2021-06-15 18:59:58.900 UTC: the captures cross the top of the hour after 1.1 s.
pub const START_UTC_US: i64 = 1_623_783_598_900_000;
/// Survey accuracy, 8 mm + 1 ppm at a 4 km baseline (Trimble R2 class), 1 σ: horizontal
/// per axis (12 mm 2-D RMS) and vertical.
pub const SURVEY_SIGMA_H_M: f64 = 0.0085;
pub const SURVEY_SIGMA_V_M: f64 = 0.012;
pub const CLICK_SIGMA_M: f64 = 0.02;

/// The site's ENU frame, at the intersection's centre.
pub fn site_frame() -> LocalFrame {
    LocalFrame::new(CENTRE)
}

/// What [`simulate`] writes and where.
#[derive(Clone, Debug)]
pub struct SimulateOptions {
    /// Output folder.
    pub out: PathBuf,
    /// Seed: the same seed and options write the same bytes.
    pub seed: u64,
    /// Complete rotations per capture (10 Hz); a partial one comes before and after them.
    pub frames: usize,
    /// Fewer tiles (z17–z19) and frames as given: for tests.
    pub small: bool,
}

impl SimulateOptions {
    /// The options the bundled sample site is written with (`tiepoint simulate`'s defaults):
    /// the same bytes as `sample_data/site`.
    pub fn sample_site(out: PathBuf) -> Self {
        Self {
            out,
            seed: 2021,
            frames: 20,
            small: false,
        }
    }
}

/// Why the simulation could not be written.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// What [`simulate`] wrote.
#[derive(Clone, Debug, Serialize)]
pub struct Summary {
    /// Every file written, relative to the output folder, sorted.
    pub files: Vec<String>,
    /// Velodyne data packets written, both sensors.
    pub data_packets: u64,
    /// Returns (points) in them.
    pub returns: u64,
    /// Orthophoto tiles written.
    pub tiles: usize,
    /// Surveyable features.
    pub features: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct SensorTruth {
    #[serde(flatten)]
    pub sensor: Sensor,
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub h_m: f64,
    pub capture: String,
    /// 4×4 row-major, column vectors; ENU of the site centre.
    pub enu_from_lidar: [[f64; 4]; 4],
    pub ecef_from_lidar: [[f64; 4]; 4],
}

#[derive(Clone, Debug, Serialize)]
pub struct FeatureTruth {
    pub id: String,
    pub label: String,
    pub kind: &'static str,
    pub enu_m: [f64; 3],
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub h_m: f64,
    pub radius_m: Option<f64>,
}

/// The ground truth (`truth.json`): what the simulated site really is, for tests and checks.
#[derive(Clone, Debug, Serialize)]
pub struct Truth {
    /// Always "tiepoint-sample-site-truth".
    pub format: &'static str,
    /// The seed used.
    pub seed: u64,
    /// The site centre (the ENU frame's origin).
    pub centre: Geodetic,
    /// Capture start, µs since the Unix epoch (UTC).
    pub start_utc_us: i64,
    /// Capture length, s.
    pub duration_s: f64,
    /// Sensor rotation rate, Hz.
    pub rotation_hz: f64,
    /// Imagery shows a point at p at p + this (ENU metres).
    pub misregistration_enu_m: [f64; 2],
    /// 1-σ horizontal survey error per axis, m.
    pub survey_sigma_h_m: f64,
    /// 1-σ vertical survey error, m.
    pub survey_sigma_v_m: f64,
    /// 1-σ error of a click in the cloud, m.
    pub click_sigma_m: f64,
    /// The sensors, with their true poses.
    pub sensors: Vec<SensorTruth>,
    /// The features, with their true positions.
    pub features: Vec<FeatureTruth>,
    /// The movers.
    pub movers: Vec<crate::scene::Mover>,
    /// The orthophoto tiles.
    pub tiles: TilesTruth,
}

#[derive(Clone, Debug, Serialize)]
pub struct TilesTruth {
    pub template: &'static str,
    pub min_zoom: u8,
    pub max_zoom: u8,
}

fn rows(m: &Matrix4<f64>) -> [[f64; 4]; 4] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

fn sensors() -> Vec<Sensor> {
    vec![
        Sensor {
            name: "NE".into(),
            position_enu_m: [13.8, 12.2, KERB_HEIGHT + 2.74],
            roll_deg: 0.9,
            pitch_deg: -1.6,
            yaw_deg: 213.0,
            clock_offset_us: 0,
            start_azimuth_deg: 123.4,
            ip: [192, 168, 1, 201],
            range_noise_m: 0.02,
            dropout: 0.02,
        },
        Sensor {
            name: "SW".into(),
            position_enu_m: [-13.6, -12.4, KERB_HEIGHT + 2.83],
            roll_deg: -0.7,
            pitch_deg: 1.2,
            yaw_deg: 38.5,
            // Free-running clock (no PPS), 37.25 ms ahead of GPS time.
            clock_offset_us: 37_250,
            start_azimuth_deg: 301.7,
            ip: [192, 168, 1, 202],
            range_noise_m: 0.02,
            dropout: 0.02,
        },
    ]
}

fn write_file(
    dir: &Path,
    name: &str,
    bytes: &[u8],
    files: &mut Vec<String>,
) -> Result<(), SimError> {
    let path = dir.join(name);
    std::fs::write(&path, bytes).map_err(|source| SimError::Write { path, source })?;
    files.push(name.to_string());
    Ok(())
}

/// Where `p` (site ENU) lies in a sensor's frame.
fn lidar_from_enu(s: &Sensor, p: &Vector3<f64>) -> Vector3<f64> {
    s.enu_from_lidar().transpose() * (p - Vector3::from(s.position_enu_m))
}

/// Whether a sensor sees a feature: the ray to a point `lift` metres above it arrives.
fn visible(scene: &Scene, s: &Sensor, f: &crate::scene::Feature) -> bool {
    let target = Vector3::from(f.enu_m) + Vector3::new(0.0, 0.0, 0.4);
    let origin = Vector3::from(s.position_enu_m);
    let d = target - origin;
    let dist = d.norm();
    let r = f.radius_m.unwrap_or(0.0);
    match scene.cast(&origin, &(d / dist), dist + 0.5, 0.0) {
        Some((t, _, _)) => t > dist - r - 0.15,
        None => true,
    }
}

/// Writes the sample site to `o.out`: captures, orthophoto tiles, GNSS survey, truth;
/// `progress` is told each step.
pub fn simulate(o: &SimulateOptions, progress: &mut dyn FnMut(&str)) -> Result<Summary, SimError> {
    let dir = &o.out;
    let mkdir = |p: &Path| {
        std::fs::create_dir_all(p).map_err(|source| SimError::Write {
            path: p.to_path_buf(),
            source,
        })
    };
    mkdir(dir)?;
    let frame = site_frame();
    let scene = Scene::build(o.seed);
    let mut rng = Rng::new(o.seed.wrapping_mul(31).wrapping_add(7));
    let mut files = Vec::new();
    let duration_s = (o.frames as f64 + 1.0) / crate::lidar::ROTATION_HZ;
    let timing = CaptureTiming {
        start_utc_us: START_UTC_US,
        duration_s,
        host_latency_us: 300.0,
    };

    let mut data_packets = 0;
    let mut returns = 0;
    let mut sensor_truth = Vec::new();
    for s in sensors() {
        let name = format!("{}.pcap", s.name.to_ascii_lowercase());
        progress(&format!("ray-casting sensor {} into {name}", s.name));
        let g = frame.reverse(&Vector3::from(s.position_enu_m));
        let path = dir.join(&name);
        let file = std::fs::File::create(&path).map_err(|source| SimError::Write {
            path: path.clone(),
            source,
        })?;
        let (p, r) = write_capture(
            BufWriter::new(file),
            &scene,
            &s,
            &timing,
            (g.lat_deg, g.lon_deg),
            &mut rng,
        )
        .map_err(|source| SimError::Write { path, source })?;
        files.push(name.clone());
        data_packets += p;
        returns += r;
        let mut enu_from_lidar = Matrix4::identity();
        enu_from_lidar
            .fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&s.enu_from_lidar());
        enu_from_lidar
            .fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&Vector3::from(s.position_enu_m));
        sensor_truth.push(SensorTruth {
            lat_deg: g.lat_deg,
            lon_deg: g.lon_deg,
            h_m: g.h_m,
            capture: name,
            enu_from_lidar: rows(&enu_from_lidar),
            ecef_from_lidar: rows(&(frame.ecef_from_enu_matrix() * enu_from_lidar)),
            sensor: s,
        });
    }

    let misregistration = [0.42, -0.31];
    let (min_zoom, max_zoom) = if o.small { (17, 19) } else { (17, 21) };
    progress(&format!(
        "rendering the orthophoto into tiles z{min_zoom}–z{max_zoom}"
    ));
    let sun_az = 200f64.to_radians();
    let sun_el = 55f64.to_radians();
    let ortho = OrthoOptions {
        min_zoom,
        max_zoom,
        half_extent_m: 70.0,
        misregistration_enu_m: misregistration,
        sun: Vector3::new(
            sun_az.sin() * sun_el.cos(),
            sun_az.cos() * sun_el.cos(),
            sun_el.sin(),
        ),
        jpeg_quality: 82,
    };
    let tiles_dir = dir.join("tiles");
    mkdir(&tiles_dir)?;
    let tiles =
        write_tiles(&scene, &frame, &ortho, &tiles_dir).map_err(|source| SimError::Write {
            path: tiles_dir.clone(),
            source,
        })?;
    let n_tiles = tiles.len();
    files.extend(tiles.into_iter().map(|t| format!("tiles/{t}")));
    // The bare ground's heights above sea level, as a terrain server gives them (issue 18).
    progress("writing the elevation layer (Terrarium tiles, z18)");
    let elevation_dir = dir.join("elevation");
    mkdir(&elevation_dir)?;
    let elevation = crate::ortho::write_elevation(&frame, ortho.half_extent_m, 18, &elevation_dir)
        .map_err(|source| SimError::Write {
            path: elevation_dir.clone(),
            source,
        })?;
    files.extend(elevation.into_iter().map(|t| format!("elevation/{t}")));

    // The GNSS survey: every feature, with survey noise; LiDAR columns empty (not clicked).
    progress("writing the survey, the starter pairs and the truth");
    let mut survey = String::from(
        "# GNSS survey of the simulated site (tiepoint simulate): WGS 84, ellipsoidal heights.\n\
         # x,y,z (the LiDAR half) are empty until the point is picked in a capture.\n\
         id,label,x,y,z,lat,lon,h,source,enabled,sigma_h,sigma_v,role\n",
    );
    let mut surveyed = Vec::new();
    let mut features = Vec::new();
    for f in &scene.features {
        let truth = frame.reverse(&Vector3::from(f.enu_m));
        let noisy = Vector3::from(f.enu_m)
            + Vector3::new(
                SURVEY_SIGMA_H_M * rng.gauss(),
                SURVEY_SIGMA_H_M * rng.gauss(),
                SURVEY_SIGMA_V_M * rng.gauss(),
            );
        let g = frame.reverse(&noisy);
        let _ = writeln!(
            survey,
            "{},{},,,,{:.10},{:.10},{:.4},gnss,true,{SURVEY_SIGMA_H_M},{SURVEY_SIGMA_V_M},fit",
            f.id, f.label, g.lat_deg, g.lon_deg, g.h_m
        );
        surveyed.push((f.clone(), g));
        features.push(FeatureTruth {
            id: f.id.clone(),
            label: f.label.clone(),
            kind: f.kind,
            enu_m: f.enu_m,
            lat_deg: truth.lat_deg,
            lon_deg: truth.lon_deg,
            h_m: truth.h_m,
            radius_m: f.radius_m,
        });
    }
    write_file(dir, "survey.csv", survey.as_bytes(), &mut files)?;

    // Starter pairs for the first sensor: five visible features spread around it, clicked
    // with 2 cm error, so the first screen already shows a fit.
    let first = &sensor_truth[0].sensor;
    let mut candidates: Vec<(f64, &crate::scene::Feature, &Geodetic)> = surveyed
        .iter()
        .filter(|(f, _)| matches!(f.kind, "pole" | "building_corner"))
        .filter(|(f, _)| visible(&scene, first, f))
        .map(|(f, g)| {
            (
                lidar_from_enu(first, &Vector3::from(f.enu_m)).xy().norm(),
                f,
                g,
            )
        })
        .filter(|(r, _, _)| (6.0..45.0).contains(r))
        .collect();
    candidates.sort_by(|a, b| a.1.id.cmp(&b.1.id));
    let mut chosen: Vec<(&crate::scene::Feature, &Geodetic)> = Vec::new();
    // Greedy: each next pick is the candidate farthest (in azimuth and range) from the chosen.
    while chosen.len() < 5 && !candidates.is_empty() {
        let score = |f: &crate::scene::Feature| {
            let p = Vector3::from(f.enu_m);
            chosen
                .iter()
                .map(|(c, _)| (Vector3::from(c.enu_m) - p).xy().norm())
                .fold(f64::INFINITY, f64::min)
        };
        let (k, _) = candidates
            .iter()
            .enumerate()
            .max_by(|a, b| score(a.1.1).total_cmp(&score(b.1.1)).then(b.0.cmp(&a.0)))
            .unwrap_or((0, &candidates[0]));
        let (_, f, g) = candidates.remove(k);
        chosen.push((f, g));
    }
    let mut starter = format!(
        "# Five starter pairs for sensor {}: survey points picked in its capture (2 cm click error).\n\
         id,label,x,y,z,lat,lon,h,source,enabled,sigma_h,sigma_v,role\n",
        first.name
    );
    for (f, g) in &chosen {
        let l = lidar_from_enu(first, &Vector3::from(f.enu_m))
            + Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * CLICK_SIGMA_M;
        let _ = writeln!(
            starter,
            "{},{},{:.4},{:.4},{:.4},{:.10},{:.10},{:.4},gnss,true,{SURVEY_SIGMA_H_M},{SURVEY_SIGMA_V_M},fit",
            f.id, f.label, l.x, l.y, l.z, g.lat_deg, g.lon_deg, g.h_m
        );
    }
    let starter_name = format!("{}_starter_pairs.csv", first.name.to_ascii_lowercase());
    write_file(dir, &starter_name, starter.as_bytes(), &mut files)?;

    // The whole survey picked in the first sensor's capture (every feature it sees within
    // 60 m, 2 cm click error): what the quality analysis and its sensitivity study run on.
    let mut all = format!(
        "# The survey points sensor {} sees within 60 m, picked in its capture (2 cm click error).\n\
         id,label,x,y,z,lat,lon,h,source,enabled,sigma_h,sigma_v,role\n",
        first.name
    );
    for (f, g) in &surveyed {
        let l = lidar_from_enu(first, &Vector3::from(f.enu_m));
        if l.xy().norm() > 60.0 || !visible(&scene, first, f) {
            continue;
        }
        let l = l + Vector3::new(rng.gauss(), rng.gauss(), rng.gauss()) * CLICK_SIGMA_M;
        let _ = writeln!(
            all,
            "{},{},{:.4},{:.4},{:.4},{:.10},{:.10},{:.4},gnss,true,{SURVEY_SIGMA_H_M},{SURVEY_SIGMA_V_M},fit",
            f.id, f.label, l.x, l.y, l.z, g.lat_deg, g.lon_deg, g.h_m
        );
    }
    write_file(
        dir,
        &format!("{}_survey_pairs.csv", first.name.to_ascii_lowercase()),
        all.as_bytes(),
        &mut files,
    )?;

    let truth = Truth {
        format: "tiepoint-sample-site-truth",
        seed: o.seed,
        centre: CENTRE,
        start_utc_us: START_UTC_US,
        duration_s,
        rotation_hz: crate::lidar::ROTATION_HZ,
        misregistration_enu_m: misregistration,
        survey_sigma_h_m: SURVEY_SIGMA_H_M,
        survey_sigma_v_m: SURVEY_SIGMA_V_M,
        click_sigma_m: CLICK_SIGMA_M,
        sensors: sensor_truth,
        features,
        movers: scene.movers.clone(),
        tiles: TilesTruth {
            template: "tiles/{z}/{x}/{y}.jpg",
            min_zoom,
            max_zoom,
        },
    };
    let json = serde_json::to_string_pretty(&truth).unwrap_or_default() + "\n";
    write_file(dir, "truth.json", json.as_bytes(), &mut files)?;

    let project = serde_json::json!({
        "format": "tiepoint-project",
        "version": 1,
        "name": "Sample site: N McCarran Blvd & Evans Ave, Reno NV (simulated)",
        "sensors": truth.sensors.iter().enumerate().map(|(k, s)| serde_json::json!({
            "name": s.sensor.name,
            "capture": s.capture,
            "pairs": if k == 0 { Some(starter_name.clone()) } else { None },
        })).collect::<Vec<_>>(),
        "survey": "survey.csv",
        "basemap": {
            "kind": "folder",
            "template": truth.tiles.template,
            "min_zoom": min_zoom,
            "max_zoom": max_zoom,
            "attribution": "Simulated orthophoto (tiepoint sample site)",
        },
    });
    let json = serde_json::to_string_pretty(&project).unwrap_or_default() + "\n";
    write_file(dir, "project.json", json.as_bytes(), &mut files)?;
    files.sort();
    Ok(Summary {
        files,
        data_packets,
        returns,
        tiles: n_tiles,
        features: scene.features.len(),
    })
}
