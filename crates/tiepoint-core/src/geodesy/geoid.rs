//! Geoid undulation N: the height of the geoid above the WGS 84 ellipsoid, so that an
//! ellipsoidal height h and an orthometric ("above sea level") height H are related by
//! h = H + N. A basemap, a map's spot height or a surveyor's benchmark gives H; everything in
//! tiepoint computes with h.
//!
//! EGM96 is bundled as the 15-arc-minute grid PROJ uses (`egm96_15.gtx`, from Debian's
//! `proj-data`; EGM96 is public domain), read the way PROJ reads it: bilinear between the
//! four nodes around the point, the grid wrapping at the antimeridian. Against PROJ
//! (`tests/geoid_reference.rs`) it agrees to well under a millimetre. EGM96 itself is good to
//! about ±1 m against the real geoid (worse in the mountains); EGM2008 is better but its
//! 2.5′ grid is 75 MB, too big to bundle.

use std::sync::OnceLock;

/// Undulations, little-endian f32: 721 rows from 90°S to 90°N, 1440 columns from 180°W, 0.25°
/// apart (made by `scripts/make_geoid_data.py`).
const EGM96_15: &[u8] = include_bytes!("../../data/egm96_15.f32");
const ROWS: usize = 721;
const COLS: usize = 1440;
const STEP_DEG: f64 = 0.25;

/// A geoid model.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GeoidModel {
    /// EGM96 (15′ grid).
    Egm96,
}

impl GeoidModel {
    /// The name written in documents and accepted on the command line.
    pub fn name(self) -> &'static str {
        match self {
            GeoidModel::Egm96 => "egm96",
        }
    }

    /// Reads a model's name (any case); the error is a sentence that lists the models.
    pub fn parse(text: &str) -> Result<Self, String> {
        match text.trim().to_ascii_lowercase().as_str() {
            "egm96" | "egm96_15" | "egm-96" => Ok(GeoidModel::Egm96),
            "egm2008" | "egm08" => Err(
                "EGM2008 is not bundled (its grid is 75 MB); use egm96, good to about 1 m".into(),
            ),
            other => Err(format!(
                "'{other}' is not a geoid model tiepoint knows; use egm96"
            )),
        }
    }

    /// Undulation N at a point, metres (h = H + N). None for a latitude outside ±90° or a
    /// non-finite coordinate; longitudes wrap.
    pub fn undulation_m(self, lat_deg: f64, lon_deg: f64) -> Option<f64> {
        match self {
            GeoidModel::Egm96 => egm96(lat_deg, lon_deg),
        }
    }

    /// The ellipsoidal height of an orthometric height H at a point.
    pub fn ellipsoidal_m(self, lat_deg: f64, lon_deg: f64, orthometric_m: f64) -> Option<f64> {
        Some(orthometric_m + self.undulation_m(lat_deg, lon_deg)?)
    }

    /// The orthometric height of an ellipsoidal height h at a point.
    pub fn orthometric_m(self, lat_deg: f64, lon_deg: f64, ellipsoidal_m: f64) -> Option<f64> {
        Some(ellipsoidal_m - self.undulation_m(lat_deg, lon_deg)?)
    }
}

fn egm96_grid() -> &'static [f32] {
    static GRID: OnceLock<Vec<f32>> = OnceLock::new();
    GRID.get_or_init(|| {
        EGM96_15
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect()
    })
}

fn egm96(lat_deg: f64, lon_deg: f64) -> Option<f64> {
    if !(lat_deg.is_finite() && lon_deg.is_finite()) || lat_deg.abs() > 90.0 {
        return None;
    }
    let grid = egm96_grid();
    if grid.len() != ROWS * COLS {
        return None;
    }
    let y = (lat_deg + 90.0) / STEP_DEG;
    let x = (lon_deg + 180.0).rem_euclid(360.0) / STEP_DEG;
    let row = (y.floor() as usize).min(ROWS - 2);
    let col = (x.floor() as usize).min(COLS - 1);
    let (fy, fx) = (y - row as f64, x - col as f64);
    let at = |r: usize, c: usize| f64::from(grid[r * COLS + c % COLS]);
    let south = at(row, col) * (1.0 - fx) + at(row, col + 1) * fx;
    let north = at(row + 1, col) * (1.0 - fx) + at(row + 1, col + 1) * fx;
    Some(south * (1.0 - fy) + north * fy)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_grid_is_whole_and_its_extremes_are_egm96s() {
        let grid = egm96_grid();
        assert_eq!(grid.len(), ROWS * COLS);
        let (lo, hi) = grid
            .iter()
            .fold((f32::MAX, f32::MIN), |(l, h), &v| (l.min(v), h.max(v)));
        // EGM96's well-known low south of India and high over New Guinea.
        assert!((-107.5..-106.5).contains(&lo), "{lo}");
        assert!((85.0..86.0).contains(&hi), "{hi}");
    }

    #[test]
    fn heights_convert_both_ways_and_bad_input_is_none() {
        let m = GeoidModel::Egm96;
        let h = m.ellipsoidal_m(44.0565, -123.0691, 120.0).unwrap();
        assert!((m.orthometric_m(44.0565, -123.0691, h).unwrap() - 120.0).abs() < 1e-12);
        assert_eq!(m.undulation_m(90.5, 0.0), None);
        assert_eq!(m.undulation_m(f64::NAN, 0.0), None);
        // Longitudes wrap.
        let a = m.undulation_m(10.0, -170.0).unwrap();
        assert!((m.undulation_m(10.0, 190.0).unwrap() - a).abs() < 1e-9);
        assert_eq!(GeoidModel::parse("EGM96"), Ok(GeoidModel::Egm96));
        assert!(
            GeoidModel::parse("egm2008")
                .unwrap_err()
                .contains("not bundled")
        );
        assert!(GeoidModel::parse("wgs84").unwrap_err().contains("egm96"));
    }
}
