//! Hesai angle-correction tables: per channel, its elevation and azimuth offset (degrees),
//! in the CSV format Hesai's tools and nebula use (`Laser id,Elevation,Azimuth`, ids from
//! 1). Tables for each model ship with tiepoint (nebula's, Apache-2.0); a unit's own table
//! (downloaded from the sensor) is more exact and can be given instead.

use super::model::HesaiModel;

/// An angle-correction table.
#[derive(Clone, Debug, PartialEq)]
pub struct HesaiCalibration {
    /// Elevation of each channel, degrees.
    pub elevation_deg: Vec<f64>,
    /// Azimuth offset of each channel, degrees.
    pub azimuth_deg: Vec<f64>,
}

/// A table that cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the Hesai angle table {name} {what}")]
pub struct CalibrationError {
    /// The file.
    pub name: String,
    /// What is wrong.
    pub what: String,
}

impl HesaiCalibration {
    /// Parses a table. Lines that are not three numbers (the header, blank lines) are
    /// skipped, as nebula does; ids must then run 1..=n without gaps.
    pub fn parse(text: &str, name: &str) -> Result<Self, CalibrationError> {
        let bad = |what: String| CalibrationError {
            name: name.to_string(),
            what,
        };
        let mut rows: Vec<(usize, f64, f64)> = Vec::new();
        for line in text.lines() {
            let cols: Vec<&str> = line
                .split(',')
                .map(str::trim)
                .filter(|c| !c.is_empty())
                .collect();
            if cols.len() != 3 {
                continue;
            }
            let (Ok(id), Ok(e), Ok(a)) = (
                cols[0].parse::<usize>(),
                cols[1].parse::<f64>(),
                cols[2].parse::<f64>(),
            ) else {
                continue;
            };
            if !(e.is_finite() && a.is_finite() && e.abs() <= 90.0 && a.abs() <= 180.0) {
                return Err(bad(format!("gives channel {id} the angles {e}°, {a}°")));
            }
            rows.push((id, e, a));
        }
        if rows.is_empty() {
            return Err(bad("has no rows of `id,elevation,azimuth`".into()));
        }
        rows.sort_by_key(|r| r.0);
        for (k, r) in rows.iter().enumerate() {
            if r.0 != k + 1 {
                return Err(bad(format!(
                    "does not list channels 1 to {} once each (found {} where {} was due)",
                    rows.len(),
                    r.0,
                    k + 1
                )));
            }
        }
        Ok(Self {
            elevation_deg: rows.iter().map(|r| r.1).collect(),
            azimuth_deg: rows.iter().map(|r| r.2).collect(),
        })
    }

    /// The table shipped for a model.
    pub fn builtin(model: HesaiModel) -> Self {
        let (text, name) = match model {
            HesaiModel::Pandar40P => (include_str!("calibration/Pandar40P.csv"), "Pandar40P.csv"),
            HesaiModel::Pandar64 => (include_str!("calibration/Pandar64.csv"), "Pandar64.csv"),
            HesaiModel::PandarXT32 => {
                (include_str!("calibration/PandarXT32.csv"), "PandarXT32.csv")
            }
            HesaiModel::PandarXT16 => {
                (include_str!("calibration/PandarXT16.csv"), "PandarXT16.csv")
            }
            HesaiModel::PandarQT64 => {
                (include_str!("calibration/PandarQT64.csv"), "PandarQT64.csv")
            }
            HesaiModel::PandarQT128 => (
                include_str!("calibration/PandarQT128.csv"),
                "PandarQT128.csv",
            ),
        };
        // The shipped tables are tested below; a failure here is a build mistake.
        Self::parse(text, name).unwrap_or_else(|e| panic!("built-in table: {e}"))
    }

    /// Channels in the table.
    pub fn channels(&self) -> usize {
        self.elevation_deg.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shipped_table_has_its_models_channels() {
        for m in HesaiModel::ALL {
            assert_eq!(
                HesaiCalibration::builtin(m).channels(),
                m.layout().channels,
                "{m:?}"
            );
        }
    }

    #[test]
    fn a_broken_table_says_what_is_wrong() {
        let e = HesaiCalibration::parse("Laser id,Elevation,Azimuth\n1,2,3\n3,4,5\n", "t.csv")
            .unwrap_err();
        assert!(e.to_string().contains("found 3 where 2 was due"), "{e}");
        let e = HesaiCalibration::parse("nothing here", "t.csv").unwrap_err();
        assert!(e.to_string().contains("t.csv has no rows"), "{e}");
        let e = HesaiCalibration::parse("1,95,0\n", "t.csv").unwrap_err();
        assert!(e.to_string().contains("95"), "{e}");
    }
}
