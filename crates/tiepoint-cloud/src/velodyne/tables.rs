//! Per-laser calibration: vertical angle, azimuth offset, distance correction. Built in for
//! the three models (from ros-drivers/velodyne, BSD; see tables/) and loadable from the
//! ros-drivers YAML format (`lasers: [{laser_id, rot_correction, vert_correction, …}]`,
//! angles in radians).

use serde::Deserialize;

use super::SensorModel;

/// A laser table that does not fit the capture's sensor.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "the laser table has {table_lasers} lasers, but the capture is from a {}, which has {}: give this sensor's own table (or none, for the built-in one)",
    model.name(),
    model.lasers()
)]
pub struct TableMismatch {
    /// Lasers in the table given.
    pub table_lasers: usize,
    /// The capture's sensor.
    pub model: SensorModel,
}

const BUILT_IN: &str = include_str!("../../tables/laser_tables_degrees.txt");

#[derive(Clone, Debug, PartialEq)]
pub struct Laser {
    pub vertical_deg: f64,
    /// Subtracted from the firing azimuth (ros-drivers `rot_correction`).
    pub azimuth_offset_deg: f64,
    pub distance_offset_m: f64,
    pub vertical_offset_m: f64,
    pub horizontal_offset_m: f64,
    pub(crate) sin_vert: f64,
    pub(crate) cos_vert: f64,
}

impl Laser {
    fn new(vertical_deg: f64, azimuth_offset_deg: f64) -> Self {
        let (s, c) = vertical_deg.to_radians().sin_cos();
        Self {
            vertical_deg,
            azimuth_offset_deg,
            distance_offset_m: 0.0,
            vertical_offset_m: 0.0,
            horizontal_offset_m: 0.0,
            sin_vert: s,
            cos_vert: c,
        }
    }
}

/// Per-laser calibration of a sensor: angles and offsets, as ros-drivers' YAML holds them.
#[derive(Clone, Debug, PartialEq)]
pub struct LaserTable {
    /// One entry per laser, by laser id.
    pub lasers: Vec<Laser>,
    /// Distance unit of the raw returns, m.
    pub distance_resolution_m: f64,
    /// Ring number of each laser: its rank by vertical angle, 0 = lowest.
    pub rings: Vec<u16>,
}

/// Why a laser table could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TableError {
    /// Not YAML of a ros-drivers calibration.
    #[error("{origin}: not a ros-drivers calibration YAML: {message}")]
    Yaml {
        /// The file (or the name given).
        origin: String,
        /// The YAML error.
        message: String,
    },
    /// YAML, but a value is missing or out of range.
    #[error("{origin}: {message}")]
    Invalid {
        /// The file (or the name given).
        origin: String,
        /// What is wrong.
        message: String,
    },
}

#[derive(Deserialize)]
struct YamlFile {
    lasers: Vec<YamlLaser>,
    distance_resolution: Option<f64>,
    num_lasers: Option<usize>,
}

#[derive(Deserialize)]
struct YamlLaser {
    laser_id: usize,
    #[serde(default)]
    rot_correction: f64,
    #[serde(default)]
    vert_correction: f64,
    #[serde(default)]
    dist_correction: f64,
    #[serde(default)]
    vert_offset_correction: f64,
    #[serde(default)]
    horiz_offset_correction: f64,
}

impl LaserTable {
    /// The manufacturer's nominal table for `model`.
    pub fn built_in(model: SensorModel) -> Self {
        let header = format!("# {}", model.name());
        let mut lasers = Vec::new();
        let mut inside = false;
        for line in BUILT_IN.lines() {
            if line.starts_with('#') {
                if line.starts_with(&header) && line[header.len()..].starts_with(' ') {
                    inside = true;
                } else if inside && !line.starts_with("# channel") {
                    break;
                }
                continue;
            }
            if !inside || line.trim().is_empty() {
                continue;
            }
            let v: Vec<f64> = line
                .split_whitespace()
                .filter_map(|t| t.parse().ok())
                .collect();
            if v.len() >= 3 {
                lasers.push(Laser::new(v[1], v[2]));
            }
        }
        debug_assert_eq!(
            lasers.len(),
            model.lasers(),
            "built-in table for {}",
            model.name()
        );
        Self::from_lasers(lasers, model.distance_unit_m())
    }

    fn from_lasers(lasers: Vec<Laser>, distance_resolution_m: f64) -> Self {
        let mut order: Vec<usize> = (0..lasers.len()).collect();
        order.sort_by(|&a, &b| lasers[a].vertical_deg.total_cmp(&lasers[b].vertical_deg));
        let mut rings = vec![0u16; lasers.len()];
        for (rank, &i) in order.iter().enumerate() {
            rings[i] = rank as u16;
        }
        Self {
            lasers,
            distance_resolution_m,
            rings,
        }
    }

    /// Reads a ros-drivers calibration YAML; `origin` names the file in messages.
    pub fn from_ros_yaml(text: &str, origin: &str) -> Result<Self, TableError> {
        let file: YamlFile = serde_yaml::from_str(text).map_err(|e| TableError::Yaml {
            origin: origin.to_string(),
            message: e.to_string(),
        })?;
        let n = file.num_lasers.unwrap_or(file.lasers.len());
        let invalid = |message: String| TableError::Invalid {
            origin: origin.to_string(),
            message,
        };
        if !(n == 16 || n == 32) || file.lasers.len() != n {
            return Err(invalid(format!(
                "expected 16 or 32 lasers, the file lists {} (num_lasers: {n})",
                file.lasers.len()
            )));
        }
        let mut lasers: Vec<Option<Laser>> = vec![None; n];
        for l in &file.lasers {
            let slot = lasers.get_mut(l.laser_id).ok_or_else(|| {
                invalid(format!("laser_id {} is out of range 0..{n}", l.laser_id))
            })?;
            if slot.is_some() {
                return Err(invalid(format!("laser_id {} appears twice", l.laser_id)));
            }
            let values = [
                l.rot_correction,
                l.vert_correction,
                l.dist_correction,
                l.vert_offset_correction,
                l.horiz_offset_correction,
            ];
            if values.iter().any(|v| !v.is_finite())
                || l.vert_correction.abs() > 1.6
                || l.rot_correction.abs() > 0.5
            {
                return Err(invalid(format!(
                    "laser {} has implausible corrections (angles are radians)",
                    l.laser_id
                )));
            }
            let mut laser = Laser::new(
                l.vert_correction.to_degrees(),
                l.rot_correction.to_degrees(),
            );
            laser.distance_offset_m = l.dist_correction;
            laser.vertical_offset_m = l.vert_offset_correction;
            laser.horizontal_offset_m = l.horiz_offset_correction;
            *slot = Some(laser);
        }
        let lasers = lasers.into_iter().flatten().collect();
        let resolution = file.distance_resolution.unwrap_or(0.002);
        if !(resolution > 0.0 && resolution < 0.1) {
            return Err(invalid(format!(
                "distance_resolution {resolution} m is implausible"
            )));
        }
        Ok(Self::from_lasers(lasers, resolution))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_tables_have_the_documented_ranges() {
        let t = LaserTable::built_in(SensorModel::Vlp32c);
        assert_eq!(t.lasers.len(), 32);
        assert_eq!(t.lasers[0].vertical_deg, -25.0);
        assert_eq!(t.lasers[29].vertical_deg, 15.0);
        assert_eq!(t.lasers[1].azimuth_offset_deg, 4.2);
        assert_eq!(t.distance_resolution_m, 0.004);
        assert_eq!(t.rings[0], 0);
        assert_eq!(t.rings[29], 31);
        let v = LaserTable::built_in(SensorModel::Vlp16);
        assert_eq!(v.lasers.len(), 16);
        assert_eq!(v.lasers[1].vertical_deg, 1.0);
        let h = LaserTable::built_in(SensorModel::Hdl32e);
        assert_eq!(h.lasers.len(), 32);
        assert_eq!(h.lasers[31].vertical_deg, 10.67);
    }
}
