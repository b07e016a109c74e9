//! PAIRS.csv: header `id,label,x,y,z,lat,lon,h,source,enabled`, optional
//! `sigma_h,sigma_v,role,height_ref,confidence` (`confidence`: 0–1, pairs `autopair` found); columns in any order, `#` starts a comment line. `x,y,z`
//! empty: a surveyed point whose LiDAR half is not picked yet (it is listed, not fitted).
//! `height_ref` says what `h` is above: `ellipsoidal` (WGS 84, the default) or `egm96` (above
//! sea level, as many surveys deliver it); egm96 heights are read as ellipsoidal ones through
//! the bundled geoid, and written back ellipsoidal.

use std::collections::HashMap;
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use super::{Pair, Role, Source};

const REQUIRED: [&str; 10] = [
    "id", "label", "x", "y", "z", "lat", "lon", "h", "source", "enabled",
];
use super::MAX_LIDAR_RANGE_M;

/// Why a pairs CSV could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum PairsCsvError {
    /// The file could not be opened or read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
    /// The file has no header line.
    #[error("{origin}: the file is empty; expected the header `{}`", REQUIRED.join(","))]
    Empty {
        /// The file (or the name the caller gave the text).
        origin: String,
    },
    /// A required column is missing from the header.
    #[error("{origin}, line 1: the header has no `{column}` column; expected at least `{}`", REQUIRED.join(","))]
    MissingColumn {
        /// The file (or the name the caller gave the text).
        origin: String,
        /// The missing column.
        column: String,
    },
    /// A row cannot be read.
    #[error("{origin}, line {line}: {message}")]
    Line {
        /// The file (or the name the caller gave the text).
        origin: String,
        /// The row's line, 1-based (the header is line 1).
        line: u64,
        /// What is wrong, as a sentence.
        message: String,
    },
    /// Two rows share an id.
    #[error(
        "{origin}, line {line}: id `{id}` is already used on line {first_line}; every pair needs its own id"
    )]
    DuplicateId {
        /// The file (or the name the caller gave the text).
        origin: String,
        /// The second row's line.
        line: u64,
        /// The id both use.
        id: String,
        /// The first row's line.
        first_line: u64,
    },
    /// The file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: std::io::Error,
    },
}

/// Reads a pairs CSV (header with at least the required columns; see docs/reference.md).
pub fn read_pairs_csv(path: &Path) -> Result<Vec<Pair>, PairsCsvError> {
    read_pairs_csv_with_lines(path).map(|(pairs, _)| pairs)
}

/// [`read_pairs_csv`], with each pair's line in the file (1-based; the header is line 1), so
/// that a message about a pair can say where to find it.
pub fn read_pairs_csv_with_lines(path: &Path) -> Result<(Vec<Pair>, Vec<u64>), PairsCsvError> {
    let mut text = String::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_string(&mut text))
        .map_err(|source| PairsCsvError::Io {
            path: path.to_path_buf(),
            source,
        })?;
    pairs_and_lines(&text, &path.display().to_string())
}

/// Parses PAIRS.csv text; `origin` names the file in messages.
pub fn read_pairs_csv_str(text: &str, origin: &str) -> Result<Vec<Pair>, PairsCsvError> {
    pairs_and_lines(text, origin).map(|(pairs, _)| pairs)
}

/// [`read_pairs_csv_str`], with each pair's line in the text (1-based; the header is line 1;
/// comments and blank lines count).
pub fn read_pairs_csv_str_with_lines(
    text: &str,
    origin: &str,
) -> Result<(Vec<Pair>, Vec<u64>), PairsCsvError> {
    pairs_and_lines(text, origin)
}

fn pairs_and_lines(text: &str, origin: &str) -> Result<(Vec<Pair>, Vec<u64>), PairsCsvError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .flexible(true)
        .from_reader(text.as_bytes());
    let line_err = |line: u64, message: String| PairsCsvError::Line {
        origin: origin.to_string(),
        line,
        message,
    };

    let headers = reader
        .headers()
        .map_err(|e| line_err(1, format!("unreadable header: {e}")))?
        .clone();
    if headers.is_empty() || (headers.len() == 1 && headers[0].is_empty()) {
        return Err(PairsCsvError::Empty {
            origin: origin.to_string(),
        });
    }
    let column: HashMap<String, usize> = headers
        .iter()
        .enumerate()
        .map(|(i, h)| (h.to_ascii_lowercase(), i))
        .collect();
    for name in REQUIRED {
        if !column.contains_key(name) {
            return Err(PairsCsvError::MissingColumn {
                origin: origin.to_string(),
                column: name.to_string(),
            });
        }
    }

    let mut pairs = Vec::new();
    let mut lines = Vec::new();
    let mut first_line_of_id: HashMap<String, u64> = HashMap::new();
    for record in reader.records() {
        let record = record.map_err(|e| {
            let line = e.position().map_or(0, |p| p.line());
            line_err(line, format!("unreadable row: {e}"))
        })?;
        let line = record.position().map_or(0, |p| p.line());
        if record.iter().all(str::is_empty) {
            continue;
        }
        let field = |name: &str| -> &str {
            column
                .get(name)
                .and_then(|&i| record.get(i))
                .unwrap_or_default()
        };
        let number = |name: &str| -> Result<f64, PairsCsvError> {
            let raw = field(name);
            let v: f64 = raw.parse().map_err(|_| {
                line_err(
                    line,
                    format!("column `{name}` must be a number, found `{raw}`"),
                )
            })?;
            if !v.is_finite() {
                return Err(line_err(
                    line,
                    format!("column `{name}` must be a finite number, found `{raw}`"),
                ));
            }
            Ok(v)
        };
        let optional_number = |name: &str| -> Result<Option<f64>, PairsCsvError> {
            if field(name).is_empty() {
                Ok(None)
            } else {
                number(name).map(Some)
            }
        };

        let id = field("id").to_string();
        if id.is_empty() {
            return Err(line_err(
                line,
                "column `id` is empty; every pair needs an id".into(),
            ));
        }
        if let Some(&first_line) = first_line_of_id.get(&id) {
            return Err(PairsCsvError::DuplicateId {
                origin: origin.to_string(),
                line,
                id,
                first_line,
            });
        }

        // x, y, z all empty: a surveyed point not yet picked in the cloud.
        let point_in_lidar = if ["x", "y", "z"].iter().all(|c| field(c).is_empty()) {
            None
        } else {
            Some([number("x")?, number("y")?, number("z")?])
        };
        if let Some((column, v)) = point_in_lidar
            .iter()
            .flat_map(|xyz| ["x", "y", "z"].into_iter().zip(xyz))
            .find(|(_, v)| v.abs() > MAX_LIDAR_RANGE_M)
        {
            return Err(line_err(
                line,
                format!(
                    "column `{column}`: LiDAR coordinate {} m is beyond any sensor's range; x, y, z must be metres in the sensor frame (millimetres?)",
                    compact(*v)
                ),
            ));
        }
        let lat_deg = number("lat")?;
        let lon_deg = number("lon")?;
        let h_m = optional_number("h")?;
        // Above sea level: as ellipsoidal, before the range checks (a latitude off the Earth
        // has no geoid and is refused below).
        let h_m = match field("height_ref").trim().to_ascii_lowercase().as_str() {
            "" | "ellipsoidal" | "wgs84" | "ellipsoid" => h_m,
            reference => {
                let geoid = crate::geodesy::GeoidModel::parse(reference).map_err(|message| {
                    line_err(
                        line,
                        format!(
                            "column `height_ref` must be ellipsoidal or egm96, found `{reference}` ({message})"
                        ),
                    )
                })?;
                h_m.map(|h| geoid.ellipsoidal_m(lat_deg, lon_deg, h).unwrap_or(h))
            }
        };
        crate::geodesy::check_lat_lon_h(lat_deg, lon_deg, h_m).map_err(|message| {
            let column = if !(-90.0..=90.0).contains(&lat_deg) {
                "lat"
            } else if !(-180.0..=180.0).contains(&lon_deg) {
                "lon"
            } else {
                "h"
            };
            line_err(line, format!("column `{column}`: {message}"))
        })?;
        let sigma = |name: &str| -> Result<Option<f64>, PairsCsvError> {
            match optional_number(name)? {
                Some(s) if s <= 0.0 => Err(line_err(
                    line,
                    format!("column `{name}` is a standard deviation and must be > 0 m, found {s}"),
                )),
                s => Ok(s),
            }
        };
        let source = Source::parse(field("source")).ok_or_else(|| {
            line_err(
                line,
                format!(
                    "column `source` must be gnss, map, manual or auto, found `{}`",
                    field("source")
                ),
            )
        })?;
        let enabled = parse_bool(field("enabled")).ok_or_else(|| {
            line_err(
                line,
                format!(
                    "column `enabled` must be true or false, found `{}`",
                    field("enabled")
                ),
            )
        })?;
        let role = Role::parse(field("role")).ok_or_else(|| {
            line_err(
                line,
                format!(
                    "column `role` must be fit or check, found `{}`",
                    field("role")
                ),
            )
        })?;

        first_line_of_id.insert(id.clone(), line);
        pairs.push(Pair {
            id,
            label: field("label").to_string(),
            point_in_lidar,
            lat_deg,
            lon_deg,
            h_m,
            held_h_m: None,
            source,
            sigma_h_m: sigma("sigma_h")?,
            sigma_v_m: sigma("sigma_v")?,
            enabled,
            role,
            confidence: match optional_number("confidence")? {
                Some(c) if !(0.0..=1.0).contains(&c) => {
                    return Err(line_err(
                        line,
                        format!("column `confidence` is between 0 and 1, found {c}"),
                    ));
                }
                c => c,
            },
        });
        lines.push(line);
    }
    Ok((pairs, lines))
}

/// A number as a person reads it: plain when short, else in `1.5e308` form (never 309 digits).
fn compact(v: f64) -> String {
    let plain = format!("{v}");
    if plain.len() <= 12 {
        plain
    } else {
        format!("{v:e}")
    }
}

fn parse_bool(s: &str) -> Option<bool> {
    match s.to_ascii_lowercase().as_str() {
        "true" | "1" | "yes" | "y" | "" => Some(true),
        "false" | "0" | "no" | "n" => Some(false),
        _ => None,
    }
}

/// Writes pairs in the same format `read_pairs_csv` reads (numbers in shortest exact form),
/// atomically: a temporary file beside `path`, then a rename.
pub fn write_pairs_csv(path: &Path, pairs: &[Pair]) -> Result<(), PairsCsvError> {
    let mut out = Vec::new();
    write_pairs_csv_to(&mut out, pairs).map_err(|source| PairsCsvError::Write {
        path: path.to_path_buf(),
        source,
    })?;
    crate::io::write_atomically(path, &out).map_err(|source| PairsCsvError::Write {
        path: path.to_path_buf(),
        source,
    })
}

/// Writes `pairs` as the pairs CSV (header and one row per pair) to `out`.
pub fn write_pairs_csv_to(out: &mut impl Write, pairs: &[Pair]) -> std::io::Result<()> {
    let mut w = csv::Writer::from_writer(out);
    let opt = |v: Option<f64>| v.map(|v| v.to_string()).unwrap_or_default();
    // Only a file with found pairs carries their confidence.
    let found = pairs.iter().any(|p| p.confidence.is_some());
    let mut header: Vec<&str> = REQUIRED.to_vec();
    header.extend(["sigma_h", "sigma_v", "role"]);
    if found {
        header.push("confidence");
    }
    w.write_record(&header)?;
    for p in pairs {
        let mut row = vec![
            p.id.clone(),
            p.label.clone(),
            opt(p.point_in_lidar.map(|l| l[0])),
            opt(p.point_in_lidar.map(|l| l[1])),
            opt(p.point_in_lidar.map(|l| l[2])),
            p.lat_deg.to_string(),
            p.lon_deg.to_string(),
            opt(p.h_m),
            p.source.as_str().to_string(),
            p.enabled.to_string(),
            opt(p.sigma_h_m),
            opt(p.sigma_v_m),
            p.role.as_str().to_string(),
        ];
        if found {
            row.push(p.confidence.map(|c| format!("{c:.3}")).unwrap_or_default());
        }
        w.write_record(&row)?;
    }
    w.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = "id,label,x,y,z,lat,lon,h,source,enabled\n\
        1,pole NE,10.5,2.25,-1.5,39.5296,-119.8138,1370.2,gnss,true\n\
        # a comment\n\
        2,corner,-3,4,0.5,39.5297,-119.8139,,map,false\n";

    #[test]
    fn reads_good_file_and_round_trips() {
        let pairs = read_pairs_csv_str(GOOD, "t.csv").unwrap();
        assert_eq!(pairs.len(), 2);
        assert_eq!(pairs[0].h_m, Some(1370.2));
        assert_eq!(pairs[1].h_m, None);
        assert_eq!(pairs[1].source, Source::Map);
        let survey = read_pairs_csv_str(
            "id,label,x,y,z,lat,lon,h,source,enabled\nS1,pole,,,,39.5,-119.8,1370,gnss,true\n",
            "s.csv",
        )
        .unwrap();
        assert_eq!(survey[0].point_in_lidar, None);
        assert!(!survey[0].is_fit());
        assert!(
            err("id,label,x,y,z,lat,lon,h,source,enabled\n1,a,1,,3,1,2,,gnss,true\n")
                .contains("`y` must be a number")
        );
        assert!(!pairs[1].enabled);
        let mut out = Vec::new();
        write_pairs_csv_to(&mut out, &pairs).unwrap();
        let back = read_pairs_csv_str(std::str::from_utf8(&out).unwrap(), "back").unwrap();
        assert_eq!(back, pairs);
    }

    fn err(text: &str) -> String {
        read_pairs_csv_str(text, "p.csv").unwrap_err().to_string()
    }

    #[test]
    fn heights_above_sea_level_are_read_through_the_geoid() {
        let text = "id,label,x,y,z,lat,lon,h,source,enabled,height_ref\n\
            A,pole,1,2,3,39.5296,-119.8138,1393.9,gnss,true,egm96\n\
            B,pole,1,2,3,39.5296,-119.8138,1370.2,gnss,true,ellipsoidal\n\
            C,pole,1,2,3,39.5296,-119.8138,1370.2,gnss,true,\n\
            D,corner,1,2,3,39.5296,-119.8138,,map,true,EGM96\n";
        let pairs = read_pairs_csv_str(text, "survey.csv").unwrap();
        let n = crate::geodesy::GeoidModel::Egm96
            .undulation_m(39.5296, -119.8138)
            .unwrap();
        assert!((pairs[0].h_m.unwrap() - (1393.9 + n)).abs() < 1e-9);
        assert_eq!(pairs[1].h_m, Some(1370.2));
        assert_eq!(pairs[2].h_m, Some(1370.2));
        assert_eq!(pairs[3].h_m, None);
        let bad = err("id,label,x,y,z,lat,lon,h,source,enabled,height_ref\n\
            A,pole,1,2,3,39.5,-119.8,1393.9,gnss,true,navd88\n");
        assert!(
            bad.contains("line 2") && bad.contains("height_ref"),
            "{bad}"
        );
    }

    #[test]
    fn bad_files_name_the_line() {
        assert!(err("id,label,x,y,z,lat,lon,source,enabled\n").contains("no `h` column"));
        let e = err("id,label,x,y,z,lat,lon,h,source,enabled\n1,a,1,2,zz,1,2,,gnss,true\n");
        assert!(
            e.contains("line 2") && e.contains("`z` must be a number"),
            "{e}"
        );
        let e = err("id,label,x,y,z,lat,lon,h,source,enabled\n1,a,1,2,3,-119.8,39.5,,gnss,true\n");
        assert!(e.contains("line 2") && e.contains("swapped"), "{e}");
        let e = err(
            "id,label,x,y,z,lat,lon,h,source,enabled\n7,a,1,2,3,1,2,,gnss,true\n7,b,1,2,3,1,2,,gnss,true\n",
        );
        assert!(
            e.contains("line 3") && e.contains("line 2") && e.contains("`7`"),
            "{e}"
        );
        assert!(err("").contains("empty"));
        let e = err("id,label,x,y,z,lat,lon,h,source,enabled\n1,a,1,2,3,1,2,,satellite,true\n");
        assert!(e.contains("gnss, map, manual or auto"), "{e}");
        let e = err("id,label,x,y,z,lat,lon,h,source,enabled\n1,a,1500,2,3,1,2,,gnss,true\n");
        assert!(e.contains("millimetres"), "{e}");
    }
}
