//! A uniform 3-D grid over the packed points: the point indices sorted by cell, and each
//! cell's bounding box. Picking tests cells before points (a click passes near a few
//! thousand of 1.2 M), snapping gathers the columns around a click from the cells it
//! overlaps instead of scanning the whole cloud.

/// Aim for about this many points in an occupied cell.
const CELL_M: f32 = 1.0;
/// Keeps cell keys in 32 bits, whatever the extent (a stray point 10 km away).
const MAX_CELLS: f64 = (1u64 << 31) as f64;

/// One occupied grid cell.
#[derive(Clone, Debug)]
pub struct Cell {
    /// Lower corner of its points' bounding box, m.
    pub min: [f32; 3],
    /// Upper corner of its points' bounding box, m.
    pub max: [f32; 3],
    /// Range into `Grid::order`.
    pub start: u32,
    /// End (exclusive) of the range into `Grid::order`.
    pub end: u32,
}

impl Cell {
    /// Centre of the bounding box.
    pub fn centre(&self) -> [f32; 3] {
        std::array::from_fn(|k| 0.5 * (self.min[k] + self.max[k]))
    }

    /// Half the diagonal: the radius of a sphere around `centre` holding the cell's points.
    pub fn radius(&self) -> f32 {
        let d: [f32; 3] = std::array::from_fn(|k| self.max[k] - self.min[k]);
        0.5 * (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
    }
}

/// A uniform grid over packed points (see the module docs).
#[derive(Clone, Debug, Default)]
pub struct Grid {
    /// The occupied cells.
    pub cells: Vec<Cell>,
    /// Point indices, cell by cell.
    pub order: Vec<u32>,
}

impl Grid {
    /// Builds the grid over `points` (x, y, z about the render origin; w ignored).
    pub fn build(points: &[[f32; 4]]) -> Self {
        if points.is_empty() {
            return Self::default();
        }
        let mut lo = [f32::INFINITY; 3];
        let mut hi = [f32::NEG_INFINITY; 3];
        for p in points {
            for k in 0..3 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        let extent: [f64; 3] = std::array::from_fn(|k| f64::from(hi[k] - lo[k]).max(1e-3));
        let volume = extent[0] * extent[1] * extent[2];
        let cell = f64::from(CELL_M).max((volume / MAX_CELLS).cbrt() * 1.01);
        let dims: [u64; 3] = std::array::from_fn(|k| (extent[k] / cell) as u64 + 1);
        let inv = (1.0 / cell) as f32;
        let key = |p: &[f32; 4]| -> u64 {
            let i: [u64; 3] =
                std::array::from_fn(|k| (((p[k] - lo[k]) * inv) as u64).min(dims[k] - 1));
            (i[0] * dims[1] + i[1]) * dims[2] + i[2]
        };
        let mut keyed: Vec<u64> = points
            .iter()
            .enumerate()
            .map(|(i, p)| (key(p) << 32) | i as u64)
            .collect();
        keyed.sort_unstable();
        let order: Vec<u32> = keyed.iter().map(|k| *k as u32).collect();
        let mut cells = Vec::new();
        let mut start = 0;
        while start < keyed.len() {
            let k = keyed[start] >> 32;
            let mut end = start;
            let (mut min, mut max) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
            while end < keyed.len() && keyed[end] >> 32 == k {
                let p = points[order[end] as usize];
                for a in 0..3 {
                    min[a] = min[a].min(p[a]);
                    max[a] = max[a].max(p[a]);
                }
                end += 1;
            }
            cells.push(Cell {
                min,
                max,
                start: start as u32,
                end: end as u32,
            });
            start = end;
        }
        Self { cells, order }
    }

    /// The indices of the points in `cell`.
    pub fn points_of<'a>(&'a self, cell: &Cell) -> &'a [u32] {
        &self.order[cell.start as usize..cell.end as usize]
    }

    /// Indices of the points within `radius` of (x, y) horizontally (any height).
    pub fn within_xy(&self, points: &[[f32; 4]], x: f32, y: f32, radius: f32) -> Vec<usize> {
        let r2 = radius * radius;
        let mut found = Vec::new();
        for c in &self.cells {
            // Distance from (x, y) to the cell's box, per axis.
            let dx = (c.min[0] - x).max(x - c.max[0]).max(0.0);
            let dy = (c.min[1] - y).max(y - c.max[1]).max(0.0);
            if dx * dx + dy * dy > r2 {
                continue;
            }
            for &i in self.points_of(c) {
                let p = points[i as usize];
                let (ex, ey) = (p[0] - x, p[1] - y);
                if ex * ex + ey * ey <= r2 {
                    found.push(i as usize);
                }
            }
        }
        found
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_point_is_in_exactly_one_cell_inside_its_box() {
        let mut rng = 7u64;
        let mut next = || {
            rng = rng
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((rng >> 33) as f32 / (1u64 << 31) as f32) * 40.0 - 20.0
        };
        let mut points: Vec<[f32; 4]> = (0..5000)
            .map(|_| [next(), next(), next() * 0.1, 0.0])
            .collect();
        points.push([9000.0, 0.0, 0.0, 0.0]); // far away: the grid coarsens, stays bounded
        let g = Grid::build(&points);
        let mut seen = vec![0u32; points.len()];
        for c in &g.cells {
            for &i in g.points_of(c) {
                seen[i as usize] += 1;
                let p = points[i as usize];
                assert!((0..3).all(|k| c.min[k] <= p[k] && p[k] <= c.max[k]));
            }
        }
        assert!(seen.iter().all(|&n| n == 1));
        let mut near = g.within_xy(&points, 1.0, -2.0, 3.0);
        near.sort_unstable();
        let brute: Vec<usize> = (0..points.len())
            .filter(|&i| {
                let p = points[i];
                (p[0] - 1.0).powi(2) + (p[1] + 2.0).powi(2) <= 9.0
            })
            .collect();
        assert_eq!(near, brute);
        assert!(!brute.is_empty());
    }
}
