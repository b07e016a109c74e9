//! Writing an export's files: one file, or a folder of files (Autoware's two YAMLs), each
//! written atomically (a temporary file beside it, renamed when complete). Shared by
//! `tiepoint export -o` and the app's export dialog, so both write the same way and fail
//! with the same sentences.

use std::fmt;
use std::path::{Path, PathBuf};

use tiepoint_core::export::{ExportFile, ExportFormat};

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
                save(&target.join(f.name), &f.text)?;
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

    fn file(name: &'static str, text: &str) -> ExportFile {
        ExportFile {
            name,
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
