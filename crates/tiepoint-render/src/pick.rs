//! Picking on the CPU: every point projected with the view's matrix, the ones within a few
//! pixels of the cursor kept, the front-most surface preferred, the closest to the cursor on
//! it returned. Split over the cores; no GPU read-back, so it answers within the same UI frame.

use nalgebra::{Matrix4, Vector4};

use crate::camera::{Camera, Viewport};
use crate::points::PackedPoints;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pick {
    pub index: usize,
    /// Distance from the cursor, logical pixels.
    pub pixels: f64,
    /// Distance from the eye along the view direction, metres.
    pub view_depth_m: f64,
}

/// Points behind the front-most one by more than this (or 2 % of its depth) are behind it.
const SURFACE_TOLERANCE_M: f64 = 0.5;

/// The point under (x, y) within `radius_px`, skipping points `visible` rejects (it gets the
/// attribute word).
pub fn pick(
    points: &PackedPoints,
    camera: &Camera,
    viewport: &Viewport,
    x: f64,
    y: f64,
    radius_px: f64,
    visible: &(dyn Fn(u32) -> bool + Sync),
) -> Option<Pick> {
    let vp = camera.view_projection(viewport);
    let view = camera.view();
    let m: [f32; 16] = std::array::from_fn(|k| vp[(k / 4, k % 4)] as f32);
    let (hw, hh) = (viewport.width as f32 * 0.5, viewport.height as f32 * 0.5);
    let (cx, cy, r2) = (x as f32, y as f32, (radius_px * radius_px) as f32);
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(8);
    let chunk = points.len().div_ceil(threads).max(1);
    // (index, squared pixel distance) of every point near the cursor.
    let near: Vec<(usize, f32)> = std::thread::scope(|s| {
        let handles: Vec<_> = points
            .points
            .chunks(chunk)
            .enumerate()
            .map(|(c, part)| {
                s.spawn(move || {
                    let mut found = Vec::new();
                    for (j, p) in part.iter().enumerate() {
                        let cw = m[12] * p[0] + m[13] * p[1] + m[14] * p[2] + m[15];
                        if cw <= 0.0 {
                            continue;
                        }
                        // The pixel offset times cw, so no division per point.
                        let ex =
                            (m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3] + cw) * hw - cx * cw;
                        let ey =
                            (cw - (m[4] * p[0] + m[5] * p[1] + m[6] * p[2] + m[7])) * hh - cy * cw;
                        let e2 = ex * ex + ey * ey;
                        if e2 <= r2 * cw * cw {
                            let z = (m[8] * p[0] + m[9] * p[1] + m[10] * p[2] + m[11]) / cw;
                            if (0.0..=1.0).contains(&z) && visible(p[3].to_bits()) {
                                found.push((c * chunk + j, e2 / (cw * cw)));
                            }
                        }
                    }
                    found
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().unwrap_or_default())
            .collect()
    });
    choose(points, &view, &near)
}

fn choose(points: &PackedPoints, view: &Matrix4<f64>, near: &[(usize, f32)]) -> Option<Pick> {
    let depth = |i: usize| {
        let p = points.position(i);
        let v = view * Vector4::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]), 1.0);
        -v.z
    };
    let front = near
        .iter()
        .map(|&(i, _)| depth(i))
        .fold(f64::INFINITY, f64::min);
    if !front.is_finite() {
        return None;
    }
    let limit = front + SURFACE_TOLERANCE_M.max(0.02 * front);
    near.iter()
        .map(|&(i, d2)| (i, d2, depth(i)))
        .filter(|&(_, _, d)| d <= limit)
        .min_by(|a, b| a.1.total_cmp(&b.1).then(a.2.total_cmp(&b.2)))
        .map(|(index, d2, view_depth_m)| Pick {
            index,
            pixels: f64::from(d2).sqrt(),
            view_depth_m,
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::points::pack_attributes;

    fn packed(ps: &[[f32; 3]]) -> PackedPoints {
        PackedPoints {
            points: ps
                .iter()
                .map(|p| {
                    [
                        p[0],
                        p[1],
                        p[2],
                        f32::from_bits(pack_attributes(0.0, None, 0, 0, false)),
                    ]
                })
                .collect(),
            ..PackedPoints::default()
        }
    }

    #[test]
    fn picks_the_point_under_the_cursor_on_the_front_surface() {
        let cam = Camera::default();
        let v = Viewport::new(800.0, 600.0);
        let front = cam.target + cam.back() * 10.0;
        let behind = cam.target - cam.back() * 10.0;
        let off = front + cam.right() * 0.02;
        let ps = packed(&[
            behind.map(|c| c as f32).into(),
            off.map(|c| c as f32).into(),
            front.map(|c| c as f32).into(),
            [500.0, 500.0, 500.0],
        ]);
        let s = cam.project(&front, &v).unwrap();
        let hit = pick(&ps, &cam, &v, s.x, s.y, 5.0, &|_| true).unwrap();
        assert_eq!(hit.index, 2);
        assert!(hit.pixels < 0.01);
        // The point behind is exactly under the cursor but hidden by the front surface.
        let s2 = cam.project(&behind, &v).unwrap();
        let hit = pick(&ps, &cam, &v, s2.x, s2.y, 5.0, &|_| true).unwrap();
        assert_eq!(hit.index, 2);
        // Hidden points are skipped.
        assert!(pick(&ps, &cam, &v, s.x, s.y, 5.0, &|_| false).is_none());
        // Nothing near the cursor.
        assert!(pick(&ps, &cam, &v, 5.0, 5.0, 3.0, &|_| true).is_none());
    }
}
