//! Writing an export's files: one file, or a folder of files (Autoware's YAMLs, a file per
//! sensor), each written atomically (a temporary file beside it, renamed when complete).
//! Shared by `tiepoint export -o` and the app's export dialog, so both write the same way
//! and fail with the same sentences. Also the site's map origin: every sensor's calibration
//! re-expressed at one origin, so their `map` frames agree.

use std::fmt;
use std::path::{Path, PathBuf};

use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::export::{ExportFile, ExportFormat};
use tiepoint_core::geodesy::Geodetic;

use crate::project::Project;

/// The site's map origin: `chosen` (the project's), else the first calibration's origin.
pub fn map_origin<'a>(
    chosen: Option<Geodetic>,
    mut docs: impl Iterator<Item = &'a CalibrationDocument>,
) -> Option<Geodetic> {
    chosen.or_else(|| docs.next().map(|d| d.origin))
}

/// Every sensor's calibration at the map origin (`chosen`, else the first one's), named;
/// a sensor the origin is wrong for is named in the sentence.
pub fn at_map_origin(
    sensors: &[(String, CalibrationDocument)],
    chosen: Option<Geodetic>,
) -> Result<Vec<(String, CalibrationDocument)>, String> {
    let Some(origin) = map_origin(chosen, sensors.iter().map(|(_, d)| d)) else {
        return Ok(Vec::new());
    };
    sensors
        .iter()
        .map(|(name, d)| {
            d.at_origin(origin)
                .map(|d| (name.clone(), d))
                .map_err(|e| format!("{name}: {e}"))
        })
        .collect()
}

/// Each sensor of `project` fitted as the app fits it (its pairs, its model): its name and
/// calibration document, or why it has none.
pub fn fit_project(project: &Project) -> Vec<(String, Result<CalibrationDocument, String>)> {
    project
        .sensors
        .iter()
        .map(|s| {
            let doc =
                tiepoint_core::calibrate::calibrate(&s.pairs, &crate::fitting::app_options(s))
                    .map(|c| {
                        CalibrationDocument::with_frame(
                            &c,
                            &s.pairs,
                            crate::GENERATOR,
                            s.lidar_frame(),
                        )
                    })
                    .map_err(|e| e.to_string());
            (s.name.clone(), doc)
        })
        .collect()
}

/// What [`write_export`] wrote. Its `Display` is the sentence the app shows.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Written {
    /// The export's one file, at this path.
    File(PathBuf),
    /// Several files in this folder.
    Folder {
        /// The folder the files were written in.
        path: PathBuf,
        /// How many files were written there.
        files: usize,
    },
}

impl Written {
    /// Where the export was written (the file, or the folder of its files).
    pub fn path(&self) -> &Path {
        match self {
            Written::File(p) | Written::Folder { path: p, .. } => p,
        }
    }
}

impl fmt::Display for Written {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Written::File(p) => write!(f, "Saved {}.", p.display()),
            Written::Folder { path, files } => {
                write!(f, "Saved {files} files in {}.", path.display())
            }
        }
    }
}

/// Why [`write_export`] did not write everything; each says which path.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    /// A multi-file export was given an existing file rather than a folder.
    #[error(
        "{} is a file, but the {format} export writes {files} files: give a folder.",
        path.display()
    )]
    NotAFolder {
        /// The file that was given.
        path: PathBuf,
        /// The export format's name.
        format: &'static str,
        /// How many files the export writes.
        files: usize,
    },
    /// The folder for a multi-file export could not be created.
    #[error("Cannot create the folder {}: {source}.", path.display())]
    CreateFolder {
        /// The folder.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A file could not be written (the target is left as it was).
    #[error("Cannot write {}: {source}.", path.display())]
    Write {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

/// Writes the files of a `format` export at `target`: a single unnamed file is written at
/// `target` itself; several files (or named ones) go into the folder `target`, created if
/// needed, which must not be an existing file. Every file is written atomically.
pub fn write_export(
    format: ExportFormat,
    files: &[ExportFile],
    target: &Path,
) -> Result<Written, ExportError> {
    let save = |path: &Path, text: &str| {
        tiepoint_core::io::write_atomically(path, text.as_bytes()).map_err(|source| {
            ExportError::Write {
                path: path.to_path_buf(),
                source,
            }
        })
    };
    match files {
        [one] if one.name.is_empty() => {
            save(target, &one.text)?;
            Ok(Written::File(target.to_path_buf()))
        }
        many => {
            if target.is_file() {
                return Err(ExportError::NotAFolder {
                    path: target.to_path_buf(),
                    format: format.name(),
                    files: many.len(),
                });
            }
            std::fs::create_dir_all(target).map_err(|source| ExportError::CreateFolder {
                path: target.to_path_buf(),
                source,
            })?;
            for f in many {
                save(&target.join(&f.name), &f.text)?;
            }
            Ok(Written::Folder {
                path: target.to_path_buf(),
                files: many.len(),
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sample site with eight of SW's surveyed poles paired, placed in SW's frame by
    /// the site's truth (the bundled project has pairs for NE only).
    fn site_with_sw_pairs() -> Project {
        let site = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/site");
        let mut project = Project::open(&site.join("project.json")).unwrap();
        let truth: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(site.join("truth.json")).unwrap())
                .unwrap();
        let m: Vec<Vec<f64>> =
            serde_json::from_value(truth["sensors"][1]["ecef_from_lidar"].clone()).unwrap();
        let lidar_from_ecef = nalgebra::Matrix4::from_fn(|r, c| m[r][c])
            .try_inverse()
            .unwrap();
        project.sensors[1].pairs = project
            .survey
            .iter()
            .filter(|s| s.label.contains("pole"))
            .take(8)
            .map(|s| {
                let e = Geodetic::lat_lon_h(s.lat_deg, s.lon_deg, s.h_m.unwrap()).to_ecef();
                let mut q = s.clone();
                q.point_in_lidar = Some(lidar_from_ecef.transform_point(&e.into()).coords.into());
                q
            })
            .collect();
        project
    }

    #[test]
    fn the_sample_sites_sensors_share_the_first_ones_origin_or_the_projects() {
        let mut project = site_with_sw_pairs();
        let fitted: Vec<(String, CalibrationDocument)> = fit_project(&project)
            .into_iter()
            .map(|(n, d)| (n, d.unwrap()))
            .collect();
        assert_eq!(fitted.len(), 2);
        assert_ne!(
            fitted[0].1.origin, fitted[1].1.origin,
            "each fit at its own centroid"
        );
        let shared = at_map_origin(&fitted, project.origin).unwrap();
        assert!(shared.iter().all(|(_, d)| d.origin == fitted[0].1.origin));
        assert_eq!(shared[0].1, fitted[0].1, "the first sensor is unchanged");
        assert_eq!(shared[1].1.ecef_from_lidar, fitted[1].1.ecef_from_lidar);
        // A project origin moves them all; one too far away is named.
        let o = fitted[1].1.origin;
        project.origin = Some(o);
        let shared = at_map_origin(&fitted, project.origin).unwrap();
        assert!(shared.iter().all(|(_, d)| d.origin == o));
        let e = at_map_origin(&fitted, Some(Geodetic::lat_lon_h(0.0, 0.0, 0.0))).unwrap_err();
        assert!(e.starts_with(&fitted[0].0), "{e}");
    }

    fn file(name: &'static str, text: &str) -> ExportFile {
        ExportFile {
            name: name.into(),
            text: text.into(),
        }
    }

    #[test]
    fn one_file_is_written_at_the_target() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("calib.json");
        let w = write_export(ExportFormat::Pdal, &[file("", "{}")], &target).unwrap();
        assert_eq!(w, Written::File(target.clone()));
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "{}");
        assert_eq!(w.to_string(), format!("Saved {}.", target.display()));
    }

    #[test]
    fn several_files_go_into_a_folder_and_a_file_in_the_way_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let files = [file("a.yaml", "a"), file("b.yaml", "b")];
        let folder = dir.path().join("autoware");
        let w = write_export(ExportFormat::Autoware, &files, &folder).unwrap();
        assert_eq!(
            w.to_string(),
            format!("Saved 2 files in {}.", folder.display())
        );
        assert_eq!(std::fs::read_to_string(folder.join("b.yaml")).unwrap(), "b");

        let in_the_way = dir.path().join("file.yaml");
        std::fs::write(&in_the_way, "x").unwrap();
        let e = write_export(ExportFormat::Autoware, &files, &in_the_way)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&in_the_way.display().to_string())
                && e.contains("autoware export writes 2 files"),
            "{e}"
        );
    }

    #[test]
    fn a_file_that_cannot_be_written_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let target = dir.path().join("missing").join("calib.json");
        let e = write_export(ExportFormat::Pdal, &[file("", "{}")], &target)
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("Cannot write ") && e.contains(&target.display().to_string()),
            "{e}"
        );
    }
}
