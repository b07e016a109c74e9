//! Line overlays in the 3-D view: the metre grid, axes at the sensor, the dissertation's zone
//! rings (12.5 m, 25 m) with quadrant lines, pair markers and residual vectors. Built on the
//! CPU as segments; labels are text, drawn by the UI at `Label::position`.

use crate::gpu::LineVertex;

/// An 8-bit RGBA colour (display space).
pub type Rgba = [u8; 4];

/// The metre grid.
pub const GRID: Rgba = [90, 96, 104, 150];
/// The zone rings.
pub const RINGS: Rgba = [240, 200, 80, 200];
/// The quadrant lines.
pub const QUADRANT: Rgba = [240, 200, 80, 120];

/// A text label at a 3-D position (about the render origin).
#[derive(Clone, Debug, PartialEq)]
pub struct Label {
    /// Where the label is, m about the render origin.
    pub position: [f32; 3],
    /// The label's text.
    pub text: String,
}

/// Lines and labels to draw over the points.
#[derive(Default, Clone, Debug)]
pub struct Overlay {
    /// Line segments, two vertices each.
    pub lines: Vec<LineVertex>,
    /// Text labels for the UI to draw.
    pub labels: Vec<Label>,
}

impl Overlay {
    /// Adds one segment from `a` to `b` (m about the render origin).
    pub fn segment(&mut self, a: [f32; 3], b: [f32; 3], colour: Rgba) {
        self.lines.push(LineVertex {
            position: a,
            colour,
        });
        self.lines.push(LineVertex {
            position: b,
            colour,
        });
    }

    /// A square grid of `step` metres, ±`half_extent` about `centre`, at height `z`; labels
    /// every other line with its distance in metres.
    pub fn grid(&mut self, centre: [f32; 3], half_extent: f32, step: f32, z: f32) {
        let step = step.max(0.1);
        let n = (half_extent / step).ceil() as i32;
        let e = n as f32 * step;
        for k in -n..=n {
            let o = k as f32 * step;
            self.segment(
                [centre[0] + o, centre[1] - e, z],
                [centre[0] + o, centre[1] + e, z],
                GRID,
            );
            self.segment(
                [centre[0] - e, centre[1] + o, z],
                [centre[0] + e, centre[1] + o, z],
                GRID,
            );
            if k > 0 && k % 2 == 0 {
                self.labels.push(Label {
                    position: [centre[0] + o, centre[1], z],
                    text: format!("{} m", fmt_metres(o)),
                });
            }
        }
    }

    /// x red, y green, z blue, `length` metres, from `at` (the sensor origin).
    pub fn axes(&mut self, at: [f32; 3], length: f32) {
        let [x, y, z] = at;
        self.segment(at, [x + length, y, z], [230, 70, 70, 255]);
        self.segment(at, [x, y + length, z], [70, 210, 90, 255]);
        self.segment(at, [x, y, z + length], [80, 130, 240, 255]);
    }

    /// Circles at `radii` about the sensor at height `z`, and quadrant lines along north and
    /// east: `north_deg` is the direction of north in the view's frame, degrees counter-
    /// clockwise from +x (90 when the frame's y is north).
    pub fn zone_rings(&mut self, sensor: [f32; 3], z: f32, radii: &[f32], north_deg: f32) {
        for &r in radii {
            self.circle([sensor[0], sensor[1], z], r, RINGS, 96);
            let a = (north_deg + 45.0).to_radians();
            self.labels.push(Label {
                position: [sensor[0] + r * a.cos(), sensor[1] + r * a.sin(), z],
                text: format!("{} m", fmt_metres(r)),
            });
        }
        let outer = radii.iter().copied().fold(0.0, f32::max) * 1.2;
        for (k, name) in ["N", "W", "S", "E"].iter().enumerate() {
            let a = (north_deg + 90.0 * k as f32).to_radians();
            let tip = [sensor[0] + outer * a.cos(), sensor[1] + outer * a.sin(), z];
            self.segment([sensor[0], sensor[1], z], tip, QUADRANT);
            self.labels.push(Label {
                position: tip,
                text: (*name).to_string(),
            });
        }
    }

    /// Adds a horizontal circle of radius `r` (m) about `c` as `segments` segments (at least 8).
    pub fn circle(&mut self, c: [f32; 3], r: f32, colour: Rgba, segments: usize) {
        let segments = segments.max(8);
        let at = |k: usize| {
            let a = k as f32 / segments as f32 * std::f32::consts::TAU;
            [c[0] + r * a.cos(), c[1] + r * a.sin(), c[2]]
        };
        for k in 0..segments {
            self.segment(at(k), at(k + 1), colour);
        }
    }

    /// A pair marker: a vertical tick and a ring of `size` metres, labelled.
    pub fn marker(&mut self, at: [f32; 3], size: f32, colour: Rgba, label: &str) {
        let [x, y, z] = at;
        self.segment([x, y, z - size], [x, y, z + size * 2.0], colour);
        self.circle(at, size, colour, 24);
        if !label.is_empty() {
            self.labels.push(Label {
                position: [x, y, z + size * 2.2],
                text: label.to_string(),
            });
        }
    }

    /// From `from` (a pair's LiDAR point) towards where its reference lands, the offset
    /// multiplied by `scale` so centimetres show.
    pub fn residual(&mut self, from: [f32; 3], to: [f32; 3], scale: f32, colour: Rgba) {
        let tip = [0, 1, 2].map(|k| from[k] + (to[k] - from[k]) * scale);
        self.segment(from, tip, colour);
    }
}

fn fmt_metres(v: f32) -> String {
    if (v - v.round()).abs() < 1e-3 {
        format!("{}", v.round() as i64)
    } else {
        format!("{v:.1}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rings_and_quadrants_lie_where_asked() {
        let mut o = Overlay::default();
        o.zone_rings([1.0, 2.0, 0.0], -2.5, &[12.5, 25.0], 90.0);
        // 2 circles × 96 segments + 4 quadrant lines.
        assert_eq!(o.lines.len(), 2 * (2 * 96) + 8);
        for v in &o.lines[..2 * 96] {
            let d = ((v.position[0] - 1.0).powi(2) + (v.position[1] - 2.0).powi(2)).sqrt();
            assert!((d - 12.5).abs() < 1e-4);
            assert_eq!(v.position[2], -2.5);
        }
        let n = o.labels.iter().find(|l| l.text == "N").unwrap();
        assert!((n.position[0] - 1.0).abs() < 1e-4 && n.position[1] > 2.0);
        assert!(o.labels.iter().any(|l| l.text == "12.5 m"));
    }

    #[test]
    fn residuals_scale_from_the_lidar_point() {
        let mut o = Overlay::default();
        o.residual([1.0, 1.0, 1.0], [1.01, 1.0, 0.98], 100.0, [255; 4]);
        let tip = o.lines[1].position;
        assert!((tip[0] - 2.0).abs() < 1e-4 && (tip[2] + 1.0).abs() < 1e-4);
        o.grid([0.0; 3], 20.0, 5.0, 0.0);
        assert!(o.labels.iter().any(|l| l.text == "10 m"));
    }
}
