//! Picking on the CPU: the grid's cells whose bounding spheres come within a few pixels of
//! the cursor are opened, their points projected with the view's matrix, the front-most
//! surface preferred, the closest point to the cursor on it returned. No GPU read-back, so it
//! answers within the same UI frame (hover included).

use nalgebra::{Matrix4, Vector4};

use crate::camera::{Camera, Viewport};
use tiepoint_pick::points::PackedPoints;

/// The point under the cursor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pick {
    /// Its index in the packed points.
    pub index: usize,
    /// Distance from the cursor, logical pixels.
    pub pixels: f64,
    /// Distance from the eye along the view direction, metres.
    pub view_depth_m: f64,
}

/// Points behind the front-most one by more than this (or 2 % of its depth) are behind it.
const SURFACE_TOLERANCE_M: f64 = 0.5;

/// The point under (x, y) within `radius_px`, skipping points `visible` rejects (it gets the
/// attribute word). The first call on a cloud builds its grid.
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
    let k = camera.pixels_per_metre_at_unit_w(viewport) as f32;
    // The cursor's pixel offset from p, times clip w (so no division per point), and clip w.
    let offset = |p: &[f32]| -> (f32, f32, f32) {
        let cw = m[12] * p[0] + m[13] * p[1] + m[14] * p[2] + m[15];
        let ex = (m[0] * p[0] + m[1] * p[1] + m[2] * p[2] + m[3] + cw) * hw - cx * cw;
        let ey = (cw - (m[4] * p[0] + m[5] * p[1] + m[6] * p[2] + m[7])) * hh - cy * cw;
        (ex, ey, cw)
    };
    let grid = points.grid();
    let mut near: Vec<(usize, f32)> = Vec::new();
    for cell in &grid.cells {
        let (ex, ey, cw) = offset(&cell.centre());
        let r = cell.radius();
        // A sphere reaching behind the eye is always opened; otherwise its projected radius
        // (with a margin for perspective stretch off-axis) plus the pick radius must reach.
        if cw > r {
            let reach = radius_px as f32 * cw + 1.5 * r * k;
            if ex * ex + ey * ey > reach * reach {
                continue;
            }
        } else if cw + r <= 0.0 {
            continue;
        }
        for &i in grid.points_of(cell) {
            let p = &points.points[i as usize];
            let (ex, ey, cw) = offset(p);
            if cw <= 0.0 {
                continue;
            }
            let e2 = ex * ex + ey * ey;
            if e2 <= r2 * cw * cw {
                let z = (m[8] * p[0] + m[9] * p[1] + m[10] * p[2] + m[11]) / cw;
                if (0.0..=1.0).contains(&z) && visible(p[3].to_bits()) {
                    near.push((i as usize, e2 / (cw * cw)));
                }
            }
        }
    }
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
    use tiepoint_pick::points::pack_attributes;

    fn packed(ps: &[[f32; 3]]) -> PackedPoints {
        PackedPoints::from_points(
            ps.iter()
                .map(|p| {
                    [
                        p[0],
                        p[1],
                        p[2],
                        f32::from_bits(pack_attributes(0.0, None, 0, 0, false)),
                    ]
                })
                .collect(),
        )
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
