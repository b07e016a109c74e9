//! Refining one sensor's calibration against another's: the static background of several
//! frames of each capture, in the target's ENU frame, registered by point-to-plane ICP.
//! Shared by `tiepoint refine` and the app (ICP from the window).

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::path::Path;

use crate::project;
use anyhow::{Context, bail};
use nalgebra::{Matrix3, Matrix4, Vector3};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{OpenOptions, open_path};
use tiepoint_core::calibration::{CalibrationDocument, Refinement};
use tiepoint_core::geodesy::LocalFrame;
use tiepoint_core::icp::{IcpOptions, IcpReport, KdTree, TargetNormals, point_to_plane};

/// Voxel size of the static background, metres.
pub const VOXEL_M: f64 = 0.2;
/// A voxel is static when this share of the frames hit it (moving things do not).
pub const STATIC_SHARE: f64 = 0.6;
/// [`refine`]'s method, as the calibration's `refinement` records it.
pub const ICP_METHOD: &str =
    "point-to-plane ICP (Huber kernel) on the static background of accumulated frames";
/// [`refine_key_points`]'s method, as the calibration's `refinement` records it.
pub const KEY_POINT_METHOD: &str =
    "simplified ICP on key points (dissertation 3.5): nearest neighbours, one rigid fit";

/// The static background of `frames` full rotations of a capture, in the ENU frame `frame`,
/// one point (the mean) per voxel. Returns the points and the frames used.
pub fn static_background(
    capture: &Path,
    doc: &CalibrationDocument,
    frame: &LocalFrame,
    frames: usize,
    max_range_m: f64,
) -> anyhow::Result<(Vec<Vector3<f64>>, usize)> {
    let mut source = open_path(capture, &OpenOptions::default(), &mut |_| {
        ControlFlow::Continue(())
    })?;
    let n = source.frame_count();
    let Some(metas) = source.frame_points() else {
        bail!(
            "{}: not a capture; refinement accumulates frames",
            capture.display()
        );
    };
    let mut sorted = metas.clone();
    sorted.sort_unstable();
    let full = sorted.get(sorted.len() / 2).copied().unwrap_or(0) as f64 * 0.8;
    let chosen: Vec<usize> = (0..n)
        .filter(|&k| f64::from(metas[k]) >= full)
        .take(frames)
        .collect();
    if chosen.is_empty() {
        bail!("{}: no complete frames", capture.display());
    }
    let to_enu = frame.enu_from_ecef_matrix() * doc.ecef_from_lidar_matrix();
    // voxel → (frames that hit it, last frame seen, sum of points, number of points)
    let mut voxels: HashMap<[i32; 3], (u32, usize, Vector3<f64>, u32)> = HashMap::new();
    for (seen, &k) in chosen.iter().enumerate() {
        let cloud = source.frame(k, &DecodeOptions::default())?;
        for i in 0..cloud.len() {
            let p = Vector3::from(cloud.position_f64(i));
            if p.norm() > max_range_m || p.norm() < 1.0 {
                continue;
            }
            let q = to_enu.transform_point(&p.into()).coords;
            let key = [
                (q.x / VOXEL_M).floor() as i32,
                (q.y / VOXEL_M).floor() as i32,
                (q.z / VOXEL_M).floor() as i32,
            ];
            let e = voxels
                .entry(key)
                .or_insert((0, usize::MAX, Vector3::zeros(), 0));
            if e.1 != seen {
                e.0 += 1;
                e.1 = seen;
            }
            e.2 += q;
            e.3 += 1;
        }
    }
    let min_hits = (STATIC_SHARE * chosen.len() as f64).ceil() as u32;
    let mut keys: Vec<&[i32; 3]> = voxels
        .iter()
        .filter(|(_, v)| v.0 >= min_hits)
        .map(|(k, _)| k)
        .collect();
    keys.sort_unstable(); // deterministic order
    let pts = keys
        .into_iter()
        .map(|k| voxels[k].2 / f64::from(voxels[k].3.max(1)))
        .collect();
    Ok((pts, chosen.len()))
}

/// How `source` was refined against `target` by `method`; the method's own figures are set
/// by the caller, the original transform and pose here.
fn provenance(
    method: &str,
    target: &CalibrationDocument,
    source: &CalibrationDocument,
) -> Refinement {
    Refinement {
        method: method.into(),
        target_generator: target.generator.clone(),
        target_origin: target.origin,
        frames: None,
        voxel_m: None,
        icp: None,
        matched_key_points: None,
        rms_before_m: None,
        rms_after_m: None,
        original_ecef_from_lidar: source.ecef_from_lidar,
        original_sensor: source.sensor,
    }
}

/// `source` with the correction p_enu ← R·p_enu + t (in `frame`) applied, and `provenance`
/// recorded as its `refinement`.
fn corrected(
    frame: &LocalFrame,
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    source: &CalibrationDocument,
    provenance: Refinement,
    target_vertical: &Option<tiepoint_core::calibration::VerticalRecord>,
) -> CalibrationDocument {
    let mut corr = Matrix4::identity();
    corr.fixed_view_mut::<3, 3>(0, 0).copy_from(r);
    corr.fixed_view_mut::<3, 1>(0, 3).copy_from(t);
    let ecef_from_enu = frame.ecef_from_enu_matrix();
    let enu_from_ecef = frame.enu_from_ecef_matrix();
    let mut document = source.with_ecef_from_lidar(
        &(ecef_from_enu * corr * enu_from_ecef * source.ecef_from_lidar_matrix()),
    );
    document.refinement = Some(provenance);
    // ICP puts the sensor where the target's cloud is: its heights are now the target's.
    document.vertical = target_vertical.clone();
    document
}

/// A refined calibration and how the registration went.
pub struct Refined {
    /// The source's calibration with the correction and its `refinement` record.
    pub document: CalibrationDocument,
    /// The ICP's figures (RMS before and after, inliers, iterations, convergence).
    pub report: IcpReport,
    /// Static background points of the target used.
    pub target_points: usize,
    /// Static background points of the source used.
    pub source_points: usize,
}

/// Refines `source` (with its capture) against `target` (with its capture).
pub fn refine(
    target: &CalibrationDocument,
    target_capture: &Path,
    source: &CalibrationDocument,
    source_capture: &Path,
    frames: usize,
) -> anyhow::Result<Refined> {
    let frame = LocalFrame::new(target.origin);
    let (tp, _) = static_background(target_capture, target, &frame, frames, 80.0)
        .with_context(|| format!("target {}", target_capture.display()))?;
    let (sp, _) = static_background(source_capture, source, &frame, frames, 80.0)
        .with_context(|| format!("source {}", source_capture.display()))?;
    if tp.len() < 100 || sp.len() < 100 {
        bail!(
            "too few static points to register ({} target, {} source): use more frames",
            tp.len(),
            sp.len()
        );
    }
    let tree = KdTree::new(&tp);
    let tn = TargetNormals::on_demand(&tree, 12, 1.0);
    let report = point_to_plane(&sp, &tp, &tn, &tree, &IcpOptions::default())?;
    let r = Matrix3::from_fn(|i, j| report.rotation[i][j]);
    let mut document = corrected(
        &frame,
        &r,
        &Vector3::from(report.translation_m),
        source,
        Refinement {
            frames: Some(frames),
            voxel_m: Some(VOXEL_M),
            icp: Some(report.clone()),
            ..provenance(ICP_METHOD, target, source)
        },
        &target.vertical,
    );
    document.warnings.push(format!(
        "refined by ICP against another sensor ({:.3} m → {:.3} m RMS, {:.0} % inliers); the pair residuals are those of the pair fit",
        report.rms_before_m,
        report.rms_after_m,
        100.0 * report.inlier_fraction
    ));
    Ok(Refined {
        document,
        report,
        target_points: tp.len(),
        source_points: sp.len(),
    })
}

/// The app's ICP: refines `source` (its capture `source_capture`) against `target` (its
/// capture `target_capture`) on `frames` frames of each, as [`refine`] does, and gives the
/// result as the project stores it, registered against the sensor named `against`.
pub fn refine_sensor(
    target: &CalibrationDocument,
    target_capture: &Path,
    source: &CalibrationDocument,
    source_capture: &Path,
    frames: usize,
    against: &str,
) -> anyhow::Result<project::Refinement> {
    let r = refine(target, target_capture, source, source_capture, frames)?;
    Ok(project::Refinement {
        ecef_from_lidar: r.document.ecef_from_lidar,
        against: against.to_string(),
        method: format!(
            "point-to-plane ICP (Huber kernel) on the static background of {frames} frames"
        ),
        rms_before_m: r.report.rms_before_m,
        rms_after_m: r.report.rms_after_m,
        inlier_fraction: r.report.inlier_fraction,
        iterations: r.report.iterations,
        converged: r.report.converged,
    })
}

/// Reads key points (x, y, z in the sensor's frame) from a CSV with those columns.
pub fn read_key_points(path: &Path) -> anyhow::Result<Vec<Vector3<f64>>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    let cloud = tiepoint_cloud::formats::csv::read_csv(&text)
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    Ok((0..cloud.len())
        .map(|i| Vector3::from(cloud.position_f64(i)))
        .collect())
}

/// The dissertation's simplified ICP: key points of both sensors (poles, corners picked in
/// each cloud), matched by nearest neighbour in the target's ENU frame, one rigid fit.
pub fn refine_key_points(
    target: &CalibrationDocument,
    target_points: &[Vector3<f64>],
    source: &CalibrationDocument,
    source_points: &[Vector3<f64>],
) -> anyhow::Result<(CalibrationDocument, usize, f64, f64)> {
    let frame = LocalFrame::new(target.origin);
    let enu_from_ecef = frame.enu_from_ecef_matrix();
    let to_enu = |doc: &CalibrationDocument, pts: &[Vector3<f64>]| -> Vec<Vector3<f64>> {
        let m = enu_from_ecef * doc.ecef_from_lidar_matrix();
        pts.iter()
            .map(|p| m.transform_point(&(*p).into()).coords)
            .collect()
    };
    let (t, s) = (to_enu(target, target_points), to_enu(source, source_points));
    let a = tiepoint_core::icp::key_point_alignment(&t, &s, 1.0)
        .map_err(|e| anyhow::anyhow!("key-point alignment: {e}"))?;
    let (r, tr, matched, before, after) = (
        a.rotation,
        a.translation,
        a.matched,
        a.rms_before_m,
        a.rms_after_m,
    );
    let mut document = corrected(
        &frame,
        &r,
        &tr,
        source,
        Refinement {
            matched_key_points: Some(matched),
            rms_before_m: Some(before),
            rms_after_m: Some(after),
            ..provenance(KEY_POINT_METHOD, target, source)
        },
        &target.vertical,
    );
    document.warnings.push(format!("refined on {matched} key points against another sensor ({before:.3} m → {after:.3} m RMS); the pair residuals are those of the pair fit"));
    Ok((document, matched, before, after))
}
