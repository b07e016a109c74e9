//! What a person chooses about a capture — the CLI's flags, the Python package's keywords —
//! turned into [`OpenOptions`] in one place, with a sentence for each choice the file did
//! not use.

use std::path::PathBuf;

use crate::open::{CloudSource, OpenOptions};
use crate::velodyne::{
    Convention, DataSource, DecodeOptions, IndexOptions, LaserTable, SensorModel, TableError,
};

/// A capture's options as a person gives them.
#[derive(Clone, Debug, Default)]
pub struct OpenChoices {
    /// The Velodyne model, when the capture cannot tell.
    pub model: Option<SensorModel>,
    /// A laser table instead of the built-in one: a Velodyne ros-drivers YAML, or (by its
    /// `.csv` extension) a Hesai angle-correction CSV.
    pub calibration: Option<PathBuf>,
    /// Only packets sent to this UDP port.
    pub port: Option<u16>,
    /// Points in the ROS frame (+x forward) instead of the Velodyne manual's (+y forward).
    pub ros: bool,
    /// An Ouster capture's sensor metadata JSON.
    pub metadata: Option<PathBuf>,
    /// The topic to read from a ROS 2 bag.
    pub topic: Option<String>,
}

/// Why the choices could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ChoiceError {
    /// The laser table could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Read {
        /// The table.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The laser table is not one.
    #[error("{0}")]
    Table(#[from] TableError),
}

impl OpenChoices {
    /// Whether anything was chosen (a table, which is not a capture, takes nothing).
    pub fn any(&self) -> bool {
        self.model.is_some()
            || self.calibration.is_some()
            || self.port.is_some()
            || self.ros
            || self.metadata.is_some()
            || self.topic.is_some()
    }

    /// The calibration when it is a Hesai angle table (a `.csv`).
    fn hesai_table(&self) -> Option<&PathBuf> {
        self.calibration
            .as_ref()
            .filter(|p| p.extension().is_some_and(|e| e.eq_ignore_ascii_case("csv")))
    }

    /// The options; a Velodyne laser table is read here.
    pub fn to_options(&self) -> Result<OpenOptions, ChoiceError> {
        let hesai = self.hesai_table();
        let table = match self.calibration.as_ref().filter(|_| hesai.is_none()) {
            Some(p) => {
                let text = std::fs::read_to_string(p).map_err(|source| ChoiceError::Read {
                    path: p.clone(),
                    source,
                })?;
                Some(LaserTable::from_ros_yaml(&text, &p.display().to_string())?)
            }
            None => None,
        };
        Ok(OpenOptions {
            index: IndexOptions {
                model: self.model,
                source: DataSource {
                    src_ip: None,
                    port: self.port,
                },
            },
            decode: DecodeOptions {
                convention: if self.ros {
                    Convention::Ros
                } else {
                    Convention::Velodyne
                },
                table,
                min_range_m: 0.0,
            },
            ouster_metadata: self.metadata.clone(),
            topic: self.topic.clone(),
            hesai_calibration: hesai.cloned(),
        })
    }

    /// A sentence when a choice is not for this file's sensor (a Hesai table for a Velodyne
    /// capture, Ouster metadata for a cloud file), so that it is not silently ignored.
    /// `spell` writes a choice's name as the caller's user types it (`--metadata`,
    /// `metadata=`).
    pub fn unused(&self, source: &CloudSource, spell: impl Fn(&str) -> String) -> Option<String> {
        let velodyne = matches!(source, CloudSource::Velodyne { .. });
        let hesai = matches!(source, CloudSource::Hesai { .. });
        let ouster = matches!(source, CloudSource::Ouster { .. });
        let what = if velodyne {
            "a Velodyne capture"
        } else if hesai {
            "a Hesai capture"
        } else if ouster {
            "an Ouster capture"
        } else {
            "not a sensor capture"
        };
        let mut unused = Vec::new();
        if let Some(c) = &self.calibration {
            let csv = self.hesai_table().is_some();
            if (csv && !hesai) || (!csv && !velodyne) {
                unused.push(format!(
                    "{} {} ({}) was not used",
                    spell("calibration"),
                    c.display(),
                    if csv {
                        "a Hesai angle table"
                    } else {
                        "a Velodyne laser table"
                    }
                ));
            }
        }
        if let Some(m) = &self.metadata
            && !ouster
        {
            unused.push(format!(
                "{} {} was not used",
                spell("metadata"),
                m.display()
            ));
        }
        if self.model.is_some() && !velodyne {
            unused.push(format!(
                "{} (a Velodyne model) was not used",
                spell("model")
            ));
        }
        (!unused.is_empty()).then(|| format!("it is {what}: {}", unused.join("; ")))
    }
}
