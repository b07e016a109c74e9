//! The sensor metadata JSON an Ouster sensor serves (`get_metadata`) and ouster-sdk saves
//! beside a recording: beam angles, the lidar-to-sensor transform, the packet layout.
//! Two layouts exist: the older flat one (firmware ≤ 2.3, `beam_altitude_angles` at the top)
//! and the newer nested one (`beam_intrinsics`, `lidar_data_format`, `config_params`,
//! `sensor_info`, `lidar_intrinsics`); both are read.

use std::path::Path;

use serde::Serialize;
use serde_json::Value;

use super::packet::Profile;

/// Why a metadata file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum MetadataError {
    /// The file could not be read.
    #[error("cannot read the Ouster metadata {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// Not JSON at all.
    #[error("the Ouster metadata {path} is not JSON: {source}")]
    Json {
        /// The file.
        path: String,
        /// Where and why.
        source: serde_json::Error,
    },
    /// JSON, but a field is missing or wrong.
    #[error("the Ouster metadata {path} is not usable: {what}")]
    Field {
        /// The file.
        path: String,
        /// Which field and what is wrong with it.
        what: String,
    },
}

/// What decoding an Ouster sensor's packets needs, and what `info` reports about it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct OusterMetadata {
    /// Product line, e.g. "OS-1-32-G".
    pub prod_line: String,
    /// Serial number.
    pub prod_sn: String,
    /// Firmware, e.g. "v2.3.0".
    pub firmware: String,
    /// Lidar mode, e.g. "1024x10".
    pub lidar_mode: String,
    /// The lidar packets' profile.
    pub profile: Profile,
    /// Pixels per column: the sensor's beams (16, 32, 64 or 128).
    pub pixels_per_column: usize,
    /// Columns in a full frame (512, 1024, 2048).
    pub columns_per_frame: usize,
    /// Columns in one lidar packet (16 on current firmware).
    pub columns_per_packet: usize,
    /// First and last column the sensor sends (inclusive; it may wrap).
    pub column_window: [usize; 2],
    /// Beam altitude angles, degrees, row 0 first (the highest beam).
    pub beam_altitude_deg: Vec<f64>,
    /// Beam azimuth offsets, degrees.
    pub beam_azimuth_deg: Vec<f64>,
    /// Beam-to-lidar transform, row-major 4 × 4, translation in mm.
    pub beam_to_lidar: [f64; 16],
    /// Lidar-to-sensor transform, row-major 4 × 4, translation in mm.
    pub lidar_to_sensor: [f64; 16],
    /// The UDP port lidar packets go to, when the metadata says.
    pub udp_port_lidar: Option<u16>,
    /// The sensor's initialisation id, which non-legacy packets repeat.
    pub initialization_id: Option<u32>,
}

impl OusterMetadata {
    /// Reads and checks a metadata file.
    pub fn load(path: &Path) -> Result<Self, MetadataError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| MetadataError::Io {
            path: name.clone(),
            source,
        })?;
        Self::parse(&text, &name)
    }

    /// Whether a JSON text looks like Ouster metadata (so that a capture's sibling `.json`
    /// that is something else is not taken for it).
    pub fn looks_like(text: &str) -> bool {
        text.contains("beam_altitude_angles") && text.contains("beam_azimuth_angles")
    }

    /// Parses metadata text; `name` names the file in errors.
    pub fn parse(text: &str, name: &str) -> Result<Self, MetadataError> {
        let root: Value = serde_json::from_str(text).map_err(|source| MetadataError::Json {
            path: name.to_string(),
            source,
        })?;
        let bad = |what: String| MetadataError::Field {
            path: name.to_string(),
            what,
        };
        if !root.is_object() {
            return Err(bad("the top level is not an object".into()));
        }
        // Nested layout: sections; flat layout: everything at the top, `data_format` apart.
        let nested = root.get("beam_intrinsics").is_some();
        let section = |nested_name: &str| -> &Value {
            if nested {
                root.get(nested_name).unwrap_or(&Value::Null)
            } else {
                &root
            }
        };
        let beams = section("beam_intrinsics");
        let format = if nested {
            root.get("lidar_data_format").unwrap_or(&Value::Null)
        } else {
            root.get("data_format").unwrap_or(&Value::Null)
        };
        let info = section("sensor_info");
        let config = section("config_params");
        let lidar = section("lidar_intrinsics");

        let text_of = |v: &Value, key: &str| -> String {
            match v.get(key) {
                Some(Value::String(s)) => s.clone(),
                Some(Value::Number(n)) => n.to_string(),
                _ => String::new(),
            }
        };
        let angles = |key: &str| -> Result<Vec<f64>, MetadataError> {
            let list = beams
                .get(key)
                .and_then(Value::as_array)
                .ok_or_else(|| bad(format!("`{key}` is missing or not a list")))?;
            list.iter()
                .enumerate()
                .map(|(i, v)| {
                    v.as_f64()
                        .filter(|a| a.is_finite() && a.abs() <= 180.0)
                        .ok_or_else(|| bad(format!("`{key}`[{i}] is not an angle in degrees")))
                })
                .collect()
        };
        let beam_altitude_deg = angles("beam_altitude_angles")?;
        let beam_azimuth_deg = angles("beam_azimuth_angles")?;
        let count = |v: &Value, key: &str| -> Option<usize> {
            v.get(key)?.as_u64().and_then(|n| usize::try_from(n).ok())
        };

        let lidar_mode = {
            let m = text_of(config, "lidar_mode");
            if m.is_empty() {
                text_of(&root, "lidar_mode")
            } else {
                m
            }
        };
        let mode_columns = lidar_mode
            .split('x')
            .next()
            .and_then(|c| c.parse::<usize>().ok());
        // A count given must be a count: `-1` or `"x"` is not left to fall back on the mode.
        for key in [
            "columns_per_frame",
            "pixels_per_column",
            "columns_per_packet",
        ] {
            if format.get(key).is_some() && count(format, key).is_none() {
                return Err(bad(format!(
                    "`{key}` is {}, not a count",
                    format.get(key).map_or(String::new(), Value::to_string)
                )));
            }
        }
        if let (Some(given), Some(mode)) = (count(format, "columns_per_frame"), mode_columns)
            && given != mode
        {
            return Err(bad(format!(
                "`columns_per_frame` is {given}, but the lidar mode {lidar_mode} has {mode} columns"
            )));
        }
        let columns_per_frame = count(format, "columns_per_frame")
            .or(mode_columns)
            .ok_or_else(|| {
                bad(
                    "neither `columns_per_frame` nor `lidar_mode` says the columns per frame"
                        .into(),
                )
            })?;
        if !(16..=4096).contains(&columns_per_frame) {
            return Err(bad(format!(
                "`columns_per_frame` is {columns_per_frame}; Ouster sensors have 512, 1024, 2048 or 4096"
            )));
        }
        let pixels_per_column =
            count(format, "pixels_per_column").unwrap_or(beam_altitude_deg.len());
        if pixels_per_column == 0 || pixels_per_column > 256 {
            return Err(bad(format!(
                "`pixels_per_column` is {pixels_per_column}; Ouster sensors have 16 to 128 beams"
            )));
        }
        if beam_altitude_deg.len() != pixels_per_column
            || beam_azimuth_deg.len() != pixels_per_column
        {
            return Err(bad(format!(
                "{} altitude and {} azimuth angles for {pixels_per_column} beams",
                beam_altitude_deg.len(),
                beam_azimuth_deg.len()
            )));
        }
        let columns_per_packet = count(format, "columns_per_packet").unwrap_or(16);
        if columns_per_packet == 0 || columns_per_packet > columns_per_frame {
            return Err(bad(format!("`columns_per_packet` is {columns_per_packet}")));
        }
        let column_window = match format.get("column_window").and_then(Value::as_array) {
            Some(w) if w.len() == 2 => {
                let a = w[0].as_u64().map(|n| n as usize);
                let b = w[1].as_u64().map(|n| n as usize);
                match (a, b) {
                    // At least one packet's columns (a window wraps past the last column).
                    (Some(a), Some(b))
                        if a < columns_per_frame
                            && b < columns_per_frame
                            && (b + columns_per_frame - a) % columns_per_frame + 1
                                >= columns_per_packet =>
                    {
                        [a, b]
                    }
                    _ => {
                        return Err(bad(format!(
                            "`column_window` is not two column numbers within the frame at least one packet ({columns_per_packet} columns) apart"
                        )));
                    }
                }
            }
            _ => [0, columns_per_frame - 1],
        };
        let profile_name = {
            let p = text_of(format, "udp_profile_lidar");
            if p.is_empty() {
                text_of(config, "udp_profile_lidar")
            } else {
                p
            }
        };
        // Firmware before 2.2 has no profiles: its packets are the legacy layout.
        let profile = if profile_name.is_empty() {
            Profile::Legacy
        } else {
            Profile::parse(&profile_name).ok_or_else(|| {
                bad(format!(
                    "the lidar profile `{profile_name}` is not one tiepoint decodes (LEGACY, RNG19_RFL8_SIG16_NIR16, RNG19_RFL8_SIG16_NIR16_DUAL, RNG15_RFL8_NIR8)"
                ))
            })?
        };

        let matrix = |v: &Value, key: &str| -> Result<Option<[f64; 16]>, MetadataError> {
            let Some(list) = v.get(key) else {
                return Ok(None);
            };
            let flat: Vec<f64> = match list {
                Value::Array(rows) if rows.iter().all(Value::is_array) => rows
                    .iter()
                    .flat_map(|r| r.as_array().into_iter().flatten())
                    .filter_map(Value::as_f64)
                    .collect(),
                Value::Array(items) => items.iter().filter_map(Value::as_f64).collect(),
                _ => Vec::new(),
            };
            if flat.len() != 16 || flat.iter().any(|x| !x.is_finite()) {
                return Err(bad(format!("`{key}` is not 16 numbers (a 4 × 4 matrix)")));
            }
            Ok(Some(std::array::from_fn(|i| flat[i])))
        };
        let identity: [f64; 16] = std::array::from_fn(|i| if i % 5 == 0 { 1.0 } else { 0.0 });
        let beam_to_lidar = match matrix(beams, "beam_to_lidar_transform")? {
            Some(m) => m,
            None => {
                // The flat layout gives only the distance from the lidar origin to the beam
                // origin, along x.
                let mut m = identity;
                m[3] = match beams.get("lidar_origin_to_beam_origin_mm") {
                    None => 0.0,
                    Some(v) => v
                        .as_f64()
                        .filter(|mm| mm.is_finite() && mm.abs() <= MAX_OFFSET_MM)
                        .ok_or_else(|| {
                            bad(format!(
                                "`lidar_origin_to_beam_origin_mm` is {v}; a beam origin lies within {MAX_OFFSET_MM} mm of the lidar's"
                            ))
                        })?,
                };
                m
            }
        };
        let lidar_to_sensor = matrix(lidar, "lidar_to_sensor_transform")?.unwrap_or(identity);
        check_transform("beam_to_lidar_transform", &beam_to_lidar).map_err(bad)?;
        check_transform("lidar_to_sensor_transform", &lidar_to_sensor).map_err(bad)?;
        let port = |v: &Value| {
            v.get("udp_port_lidar")
                .and_then(Value::as_u64)
                .and_then(|p| u16::try_from(p).ok())
                .filter(|p| *p != 0)
        };
        let init_id = |v: &Value| {
            v.get("initialization_id")
                .and_then(Value::as_u64)
                .and_then(|p| u32::try_from(p).ok())
        };
        Ok(Self {
            prod_line: text_of(info, "prod_line"),
            prod_sn: text_of(info, "prod_sn"),
            firmware: {
                let f = text_of(info, "build_rev");
                if f.is_empty() {
                    text_of(info, "image_rev")
                } else {
                    f
                }
            },
            lidar_mode,
            profile,
            pixels_per_column,
            columns_per_frame,
            columns_per_packet,
            column_window,
            beam_altitude_deg,
            beam_azimuth_deg,
            beam_to_lidar,
            lidar_to_sensor,
            udp_port_lidar: port(config).or_else(|| port(&root)),
            initialization_id: init_id(info).or_else(|| init_id(&root)),
        })
    }

    /// Bytes of one lidar packet of this sensor and profile.
    pub fn lidar_packet_bytes(&self) -> usize {
        self.profile
            .packet_bytes(self.pixels_per_column, self.columns_per_packet)
    }

    /// The model as the product line names it, e.g. "OS-1-32-G" (or "Ouster" if unnamed).
    pub fn model_name(&self) -> &str {
        if self.prod_line.is_empty() {
            "Ouster"
        } else {
            &self.prod_line
        }
    }
}

/// An offset inside one sensor (beam origin to lidar, lidar to sensor housing) is within
/// this, mm: the real ones are 12–40 mm.
const MAX_OFFSET_MM: f64 = 1_000.0;

/// A row-major 4 × 4 (translation in mm) that is a sensor's internal rigid transform: a
/// rotation (orthonormal to 1e-3, not a mirror), last row 0 0 0 1, a translation within
/// [`MAX_OFFSET_MM`]. Anything else would put every point somewhere absurd.
fn check_transform(key: &str, m: &[f64; 16]) -> Result<(), String> {
    let r = |i: usize, j: usize| m[4 * i + j];
    for i in 0..3 {
        for j in 0..3 {
            let dot: f64 = (0..3).map(|k| r(k, i) * r(k, j)).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            if !dot.is_finite() || (dot - want).abs() > 1e-3 {
                return Err(format!(
                    "`{key}` does not hold a rotation (its columns {} and {} have a dot product of {dot:.4}, not {want})",
                    i + 1,
                    j + 1
                ));
            }
        }
    }
    let det = r(0, 0) * (r(1, 1) * r(2, 2) - r(1, 2) * r(2, 1))
        - r(0, 1) * (r(1, 0) * r(2, 2) - r(1, 2) * r(2, 0))
        + r(0, 2) * (r(1, 0) * r(2, 1) - r(1, 1) * r(2, 0));
    if det < 0.0 {
        return Err(format!(
            "`{key}` mirrors the points (its rotation's determinant is {det:.3})"
        ));
    }
    if [m[12], m[13], m[14], m[15]] != [0.0, 0.0, 0.0, 1.0] {
        return Err(format!("`{key}` does not end in the row 0 0 0 1"));
    }
    let t = (m[3] * m[3] + m[7] * m[7] + m[11] * m[11]).sqrt();
    if !t.is_finite() || t > MAX_OFFSET_MM {
        return Err(format!(
            "`{key}` moves the points by {t:.3e} mm; a sensor's parts lie within {MAX_OFFSET_MM} mm of each other"
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn flat() -> String {
        r#"{"beam_altitude_angles": [10.0, 0.0, -10.0], "beam_azimuth_angles": [1.0, 0.0, -1.0],
            "lidar_mode": "512x20", "prod_line": "OS-1-16-test", "build_rev": "v2.1.1",
            "lidar_origin_to_beam_origin_mm": 12.5,
            "lidar_to_sensor_transform": [-1,0,0,0, 0,-1,0,0, 0,0,1,36.18, 0,0,0,1],
            "data_format": {"pixels_per_column": 3, "columns_per_packet": 16, "columns_per_frame": 512,
                            "column_window": [0, 511]}}"#
            .into()
    }

    #[test]
    fn the_flat_layout_is_read_as_legacy_without_a_profile() {
        let m = OusterMetadata::parse(&flat(), "m.json").unwrap();
        assert_eq!(m.profile, Profile::Legacy);
        assert_eq!((m.pixels_per_column, m.columns_per_frame), (3, 512));
        assert_eq!(m.beam_to_lidar[3], 12.5);
        assert_eq!(m.lidar_to_sensor[11], 36.18);
        assert_eq!(m.firmware, "v2.1.1");
        assert_eq!(m.lidar_packet_bytes(), 16 * (16 + 3 * 12 + 4));
    }

    #[test]
    fn the_nested_layout_is_read_from_its_sections() {
        let text = r#"{
          "beam_intrinsics": {"beam_altitude_angles": [5.0, -5.0], "beam_azimuth_angles": [0.5, -0.5],
             "beam_to_lidar_transform": [1,0,0,15.8, 0,1,0,0, 0,0,1,2.0, 0,0,0,1]},
          "config_params": {"lidar_mode": "2048x10", "udp_port_lidar": 7502,
             "udp_profile_lidar": "RNG19_RFL8_SIG16_NIR16_DUAL"},
          "lidar_data_format": {"pixels_per_column": 2, "columns_per_packet": 16,
             "columns_per_frame": 2048, "column_window": [0, 2047]},
          "lidar_intrinsics": {"lidar_to_sensor_transform": [-1,0,0,0, 0,-1,0,0, 0,0,1,38.2, 0,0,0,1]},
          "sensor_info": {"prod_line": "OS-2-128", "prod_sn": "992210000957", "build_rev": "v3.0.1",
             "initialization_id": 7109750}
        }"#;
        let m = OusterMetadata::parse(text, "n.json").unwrap();
        assert_eq!(m.profile, Profile::DualReturn);
        assert_eq!(m.beam_to_lidar[3], 15.8);
        assert_eq!(m.beam_to_lidar[11], 2.0);
        assert_eq!(m.udp_port_lidar, Some(7502));
        assert_eq!(m.initialization_id, Some(7109750));
        assert_eq!(m.prod_sn, "992210000957");
        assert_eq!(m.lidar_packet_bytes(), 32 + 16 * (12 + 2 * 16) + 32);
    }

    #[test]
    fn bad_metadata_gets_a_sentence_naming_the_field() {
        let e = OusterMetadata::parse("[1, 2]", "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.json") && e.contains("top level"), "{e}");
        let text = flat().replace("[1.0, 0.0, -1.0]", "[1.0, 0.0]");
        let e = OusterMetadata::parse(&text, "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("3 altitude and 2 azimuth"), "{e}");
        let text = flat().replace(
            "\"lidar_mode\"",
            "\"udp_profile_lidar\": \"FUSA\", \"lidar_mode\"",
        );
        let e = OusterMetadata::parse(&text, "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("FUSA"), "{e}");
        let e = OusterMetadata::parse("{\"beam_altitude_angles\": 3", "x.json")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not JSON"), "{e}");
    }

    /// Numbers JSON allows but no sensor has (issue 39: 1e308 wrote NaN and infinite points,
    /// a 1e12 mm translation was taken) are refused, each naming the file and the field.
    #[test]
    fn hostile_numbers_in_the_metadata_are_refused_in_words() {
        let cases = [
            ("0,0,1,36.18", "0,0,1,1e308", "lidar_to_sensor_transform"),
            ("0,0,1,36.18", "0,0,1,1e12", "lidar_to_sensor_transform"),
            ("[-1,0,0,0,", "[-3,0,0,0,", "does not hold a rotation"),
            ("[-1,0,0,0, 0,-1,0,0,", "[-1,0,0,0, 0,1,0,0,", "mirrors"),
            ("0,0,0,1]", "0,0,1,1]", "0 0 0 1"),
            ("12.5,", "1e15,", "lidar_origin_to_beam_origin_mm"),
            ("12.5,", "\"x\",", "lidar_origin_to_beam_origin_mm"),
            (
                "\"columns_per_frame\": 512",
                "\"columns_per_frame\": -1",
                "not a count",
            ),
            (
                "\"columns_per_frame\": 512",
                "\"columns_per_frame\": 2048",
                "lidar mode 512x20 has 512",
            ),
            ("[0, 511]", "[7, 7]", "at least one packet"),
        ];
        for (from, to, said) in cases {
            let text = flat().replace(from, to);
            assert_ne!(text, flat(), "{from}");
            let e = OusterMetadata::parse(&text, "x.json")
                .unwrap_err()
                .to_string();
            assert!(e.contains("x.json") && e.contains(said), "{to}: {e}");
        }
        // A window that wraps past the last column is one.
        let text = flat().replace("[0, 511]", "[500, 20]");
        assert_eq!(
            OusterMetadata::parse(&text, "x.json")
                .unwrap()
                .column_window,
            [500, 20]
        );
    }
}
