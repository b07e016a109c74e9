//! How well a click snaps to the surveyed point: `cargo bench --bench snapping`
//! (`DETAIL=1` adds a line per feature).
//!
//! For every survey feature each sample-site sensor sees (the simulator's own visibility rule:
//! a clear ray to 0.4 m above it, within 60 m) and that has returns on it in the capture, 50
//! clicks the way a user makes them: half in the 3-D view (an orbit camera on the sensor's
//! side of the feature, 8–25 m away, 10–35° down), half top-down (parallel projection, where a
//! click on a pole lands on its top); the cursor within ±0.3 m of the feature at the height of
//! one of its returns, picked with the app's `pick` (6 px) and snapped with the mode a user
//! would choose (pole at ground for poles, posts, hydrants, bollards; corner at ground height
//! for corners). The points are the app's: the first three frames of the capture, accumulated
//! and packed as the frame loader does.
//!
//! Error: distance to the truth (truth ENU taken into the sensor frame with the inverse of
//! `enu_from_lidar`, compared in the render frame). A pick that lands on nothing or over 1 m
//! from the feature is a miss the user sees and clicks again (up to 20 tries, counted as
//! `missed`). Coverage: a snap whose horizontal error is within 2 × its `spread_m` and whose
//! vertical error is within 2 × its `sigma_v_m`. Seeded: the same run prints the same table.

use std::collections::BTreeMap;
use std::ops::ControlFlow;
use std::path::Path;

use nalgebra::{Matrix4, Vector3, Vector4};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{OpenOptions, PointCloud, open_path};
use tiepoint_pick::{CornerHeight, PackedPoints, SnapMode, snap};
use tiepoint_render::{Camera, Viewport, pick};

const CLICKS: usize = 50;
const PICK_RADIUS_PX: f64 = 6.0;
const FRAMES: usize = 3;

struct Rng(u64);

impl Rng {
    fn uniform(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn range(&mut self, a: f64, b: f64) -> f64 {
        a + (b - a) * self.uniform()
    }
}

/// The kind a feature is reported under, and how tall the part a user clicks on is (m above
/// its surveyed point, from the simulator's scene).
fn kind_of(kind: &str, label: &str) -> Option<(&'static str, f64)> {
    Some(match kind {
        "pole" if label.starts_with("signal pole") => ("signal_light_pole", 6.85),
        "pole" if label.starts_with("light pole") => ("signal_light_pole", 8.85),
        "pole" if label.starts_with("sign post") => ("sign_post", 2.75),
        "pole" if label.starts_with("hydrant") => ("hydrant", 0.75),
        "pole" if label.starts_with("bollard") => ("bollard", 0.85),
        "building_corner" => ("building_corner", 6.0),
        "kerb_corner" => ("kerb_corner", 0.05),
        "cabinet_corner" => ("cabinet_corner", 1.35),
        _ => return None,
    })
}

fn mode_for(kind: &str) -> SnapMode {
    if kind.ends_with("corner") {
        SnapMode::Corner {
            height: CornerHeight::Ground,
        }
    } else {
        SnapMode::Pole { at_ground: true }
    }
}

/// The first frames of a capture packed as the app's frame loader packs them.
fn load(path: &Path) -> PackedPoints {
    let mut source = open_path(path, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })
    .expect("open the capture");
    let clouds: Vec<PointCloud> = (0..FRAMES.min(source.frame_count()))
        .map(|k| {
            source
                .frame_view(k, &DecodeOptions::default(), 20_000_000)
                .expect("decode a frame")
                .0
        })
        .collect();
    // Packed as the app's 3-D view packs them.
    PackedPoints::from_frames(&clouds).0
}

fn matrix(v: &serde_json::Value) -> Matrix4<f64> {
    Matrix4::from_fn(|r, c| v[r][c].as_f64().expect("a 4 × 4 matrix"))
}

/// One snap: horizontal error, vertical error (signed), spread_m, sigma_v_m, how.
type Detail = (f64, f64, f64, f64, String);

#[derive(Default)]
struct Tally {
    features: usize,
    clicks: usize,
    missed: usize,
    refused: usize,
    covered: usize,
    err_h: Vec<f64>,
    err_3d: Vec<f64>,
}

fn percentile(v: &[f64], q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[((v.len() - 1) as f64 * q).round() as usize]
}

fn main() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json")).expect("truth"))
            .expect("truth.json");
    let scene = tiepoint_sim::scene::Scene::build(truth["seed"].as_u64().expect("seed"));
    let viewport = Viewport::new(1280.0, 720.0);
    let mut tallies: BTreeMap<&'static str, Tally> = BTreeMap::new();
    let mut worst: Vec<(f64, String)> = Vec::new();
    let mut rng = Rng(2024);
    let everything = |_: u32| true;
    for sensor in truth["sensors"].as_array().expect("sensors") {
        let name = sensor["name"].as_str().expect("name");
        let points = load(&dir.join(sensor["capture"].as_str().expect("capture")));
        let enu_from_lidar = matrix(&sensor["enu_from_lidar"]);
        let lidar_from_enu = enu_from_lidar.try_inverse().expect("invertible");
        let o = Vector3::from(points.origin);
        // ENU → the render frame (the sensor's frame about the packed origin).
        let render = |e: Vector3<f64>| -> Vector3<f64> {
            (lidar_from_enu * Vector4::new(e.x, e.y, e.z, 1.0)).xyz() - o
        };
        let sensor_enu = Vector3::from_fn(|k, _| enu_from_lidar[(k, 3)]);
        let sensor_render = render(sensor_enu);
        for f in truth["features"].as_array().expect("features") {
            let (kind, label) = (f["kind"].as_str().unwrap(), f["label"].as_str().unwrap());
            let Some((group, tall)) = kind_of(kind, label) else {
                continue;
            };
            let enu = Vector3::from_fn(|k, _| f["enu_m"][k].as_f64().unwrap());
            // The simulator's visibility rule (site.rs): a clear ray to 0.4 m above it.
            let target = enu + Vector3::new(0.0, 0.0, 0.4);
            let d = target - sensor_enu;
            let dist = d.norm();
            let r = f["radius_m"].as_f64().unwrap_or(0.0);
            let seen = match scene.cast(&sensor_enu, &(d / dist), dist + 0.5, 0.0) {
                Some((t, _, _)) => t > dist - r - 0.15,
                None => true,
            };
            if !seen || d.xy().norm() > 60.0 {
                continue;
            }
            let truth_r = render(enu);
            // What the user sees of it: the points on the feature (within its radius and
            // 0.1 m of the axis, or 0.3 m of a corner), up to its top.
            let reach = if kind == "pole" { r + 0.1 } else { 0.3 };
            let on_it: Vec<f64> = (0..points.len())
                .map(|i| {
                    let p = Vector3::from(points.position(i)).map(f64::from) + o;
                    (enu_from_lidar * Vector4::new(p.x, p.y, p.z, 1.0)).xyz()
                })
                .filter(|q| (q - enu).xy().norm() <= reach)
                .map(|q| q.z - enu.z)
                .filter(|h| (-0.05..=tall).contains(h))
                .collect();
            if on_it.len() < 5 {
                println!(
                    "{name} {label}: not in the cloud ({} points on it), not clicked",
                    on_it.len()
                );
                continue;
            }
            let t = tallies.entry(group).or_default();
            t.features += 1;
            let mut detail: Vec<Detail> = Vec::new();
            let refused_before = t.refused;
            for k in 0..CLICKS {
                let top_down = k % 2 == 1;
                // A click that lands nowhere near it (empty space, the background) is seen and
                // made again: up to 20 tries.
                let mut landed = None;
                for _ in 0..20 {
                    // A height where the user sees points of it.
                    let h = on_it[(rng.uniform() * on_it.len() as f64) as usize];
                    let (u, v) = (rng.range(-0.3, 0.3), rng.range(-0.3, 0.3));
                    let on = render(enu + Vector3::new(0.0, 0.0, h));
                    let mut cam = Camera::default();
                    let cursor = if top_down {
                        cam.target = truth_r;
                        cam.distance_m = rng.range(12.0, 30.0);
                        cam.top_down();
                        cam.project(&(on + Vector3::new(u, v, 0.0)), &viewport)
                    } else {
                        let back = (sensor_render - truth_r).xy();
                        cam.target = on;
                        cam.yaw_deg = back.y.atan2(back.x).to_degrees() + rng.range(-30.0, 30.0);
                        cam.pitch_deg = rng.range(10.0, 35.0);
                        cam.distance_m = rng.range(8.0, 25.0);
                        cam.project(&(on + cam.right() * u), &viewport)
                    };
                    let hit = cursor.and_then(|c| {
                        pick(
                            &points,
                            &cam,
                            &viewport,
                            c.x,
                            c.y,
                            PICK_RADIUS_PX,
                            &everything,
                        )
                    });
                    if let Some(hit) = hit {
                        let p = Vector3::from(points.position(hit.index)).map(f64::from);
                        if (p - truth_r).xy().norm() <= 1.0 {
                            landed = Some(hit);
                            break;
                        }
                    }
                    t.missed += 1;
                }
                let Some(hit) = landed else {
                    continue;
                };
                t.clicks += 1;
                match snap(&points, hit.index, mode_for(group), &everything) {
                    Err(e) => {
                        t.refused += 1;
                        if t.refused - refused_before == 1 {
                            eprintln!("{name} {label}: refused: {e}");
                        }
                    }
                    Ok(s) => {
                        let e = Vector3::from(s.position) - truth_r;
                        let (eh, ev) = (e.xy().norm(), e.z.abs());
                        detail.push((eh, e.z, s.spread_m, s.sigma_v_m, s.how.clone()));
                        if std::env::var("UNCOVERED").is_ok_and(|w| label.contains(&w))
                            && (eh > 2.0 * s.spread_m || ev > 2.0 * s.sigma_v_m)
                        {
                            eprintln!(
                                "U {name} {label} {top_down}: h {eh:.3} v {:+.3} σ {:.3}/{:.3} {}",
                                e.z, s.spread_m, s.sigma_v_m, s.how
                            );
                        }
                        t.err_h.push(eh);
                        t.err_3d.push(e.norm());
                        if eh <= 2.0 * s.spread_m && ev <= 2.0 * s.sigma_v_m {
                            t.covered += 1;
                        }
                        worst.push((
                            e.norm(),
                            format!(
                                "{name} {label} ({}): off {:.3} m (h {eh:.3}, v {:+.3}), σ {:.3}/{:.3} — {}",
                                if top_down { "top-down" } else { "3-D" },
                                e.norm(),
                                e.z,
                                s.spread_m,
                                s.sigma_v_m,
                                s.how
                            ),
                        ));
                    }
                }
            }
            if std::env::var("DETAIL").is_ok() {
                let med = |f: &dyn Fn(&Detail) -> f64| {
                    percentile(&detail.iter().map(f).collect::<Vec<_>>(), 0.5)
                };
                println!(
                    "D {name} {label}: {} snapped, {} refused, {} outside 2σ; median h {:.3} v {:+.3} σ {:.3}/{:.3}; {}",
                    detail.len(),
                    t.refused - refused_before,
                    detail
                        .iter()
                        .filter(|d| d.0 > 2.0 * d.2 || d.1.abs() > 2.0 * d.3)
                        .count(),
                    med(&|d| d.0),
                    med(&|d| d.1),
                    med(&|d| d.2),
                    med(&|d| d.3),
                    detail.first().map_or("", |d| d.4.as_str())
                );
            }
        }
    }
    worst.sort_by(|a, b| b.0.total_cmp(&a.0));
    println!("Worst snaps:");
    for (_, w) in worst.iter().take(12) {
        println!("  {w}");
    }
    println!();
    println!(
        "{:<18} {:>4} {:>6} {:>6} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}",
        "kind",
        "feat",
        "clicks",
        "missed",
        "med_h_m",
        "p95_h_m",
        "med_3d_m",
        "p95_3d_m",
        "refused",
        "in_2σ"
    );
    let mut lines = Vec::new();
    for (kind, t) in &tallies {
        let refused = t.refused as f64 / t.clicks.max(1) as f64;
        // Over no snaps (every click refused) coverage is not 0 but undefined.
        let snapped = t.clicks - t.refused;
        let covered = if snapped == 0 {
            f64::NAN
        } else {
            t.covered as f64 / snapped as f64
        };
        println!(
            "{:<18} {:>4} {:>6} {:>6} {:>9.4} {:>9.4} {:>9.4} {:>9.4} {:>8.3} {:>8.3}",
            kind,
            t.features,
            t.clicks,
            t.missed,
            percentile(&t.err_h, 0.5),
            percentile(&t.err_h, 0.95),
            percentile(&t.err_3d, 0.5),
            percentile(&t.err_3d, 0.95),
            refused,
            covered
        );
        lines.push(format!(
            "SNAP {kind} median_m {:.4} p95_m {:.4} refused {refused:.3} covered_2sigma {covered:.3}",
            percentile(&t.err_3d, 0.5),
            percentile(&t.err_3d, 0.95),
        ));
    }
    println!(
        "(errors against the truth in the sensor frame; median/p95 in SNAP lines are 3-D; missed: \
         clicks made again (the pick landed on nothing or over 1 m from the feature); refused: share of clicks the snap refused; \
         in_2σ / covered_2sigma: share of snaps with horizontal error ≤ 2 spread_m and vertical \
         error ≤ 2 sigma_v_m)"
    );
    for l in lines {
        println!("{l}");
    }
}
