//! Fitting a table of pairs in one go, as `tiepoint fit` and the Python package do: the
//! heights a person typed checked with the sentences they read, the fit run, its failure
//! said with the pair and line it singles out, and the calibration document made and
//! checked by the validating reader.

use anyhow::bail;
use tiepoint_core::calibrate::{
    CalibrateError, CalibrateOptions, Calibration, GroundHeight, ProgressFn,
    calibrate_with_progress,
};
use tiepoint_core::calibration::{CalibrationDocument, LidarFrame};
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::Geodetic;
use tiepoint_core::pairs::Pair;

/// How to fit a table, as a person chooses it.
#[derive(Clone, Debug)]
pub struct TableFit {
    /// The transform model.
    pub model: Model,
    /// The ENU frame's origin; `None`: the pairs' centroid.
    pub origin: Option<Geodetic>,
    /// Horizontal model: the LiDAR origin's height above the ground, m.
    pub sensor_height_m: Option<f64>,
    /// The ground's height when no fit pair has one.
    pub ground: Option<GroundHeight>,
    /// Horizontal model: also fit a scale.
    pub horizontal_scale: bool,
    /// The convention of the pairs' LiDAR coordinates.
    pub lidar_frame: LidarFrame,
    /// Horizontal model: the sensor's level from its ground (`--level-from`).
    pub level: Option<tiepoint_core::level::Level>,
}

impl TableFit {
    /// A fit of `model` with nothing else chosen.
    pub fn new(model: Model) -> Self {
        Self {
            model,
            origin: None,
            sensor_height_m: None,
            ground: None,
            horizontal_scale: false,
            lidar_frame: LidarFrame::Velodyne,
            level: None,
        }
    }

    /// The calibration options, once the heights given are plausible; `spell` writes an
    /// option's name as the caller's user types it (`--sensor-height`, `sensor_height=`).
    pub fn options(&self, spell: impl Fn(&str) -> String) -> anyhow::Result<CalibrateOptions> {
        if let Some(h) = self.sensor_height_m
            && !(h.is_finite() && (-10.0..=500.0).contains(&h))
        {
            bail!(
                "{} {h} m is not a sensor's height above the ground",
                spell("sensor-height")
            );
        }
        let ground = match self.ground {
            Some(GroundHeight::Orthometric { h_m, .. }) => Some(("ground-orthometric", h_m)),
            Some(GroundHeight::Ellipsoidal(h)) => Some(("ground-ellipsoidal", h)),
            None => None,
        };
        if let Some((name, h)) = ground
            && !(h.is_finite() && (-500.0..=9000.0).contains(&h))
        {
            bail!(
                "{} {h} m is not a height of the ground (−500 to 9000 m)",
                spell(name)
            );
        }
        if let Some(o) = &self.origin
            && let Err(why) =
                tiepoint_core::geodesy::check_lat_lon_h(o.lat_deg, o.lon_deg, Some(o.h_m))
        {
            bail!(
                "{} {}, {}, {}: {why}",
                spell("origin"),
                o.lat_deg,
                o.lon_deg,
                o.h_m
            );
        }
        if self.level.is_some() && self.model != Model::Horizontal {
            bail!(
                "{} levels the horizontal model only; the {} model fits the sensor's tilt itself from the pairs' heights",
                spell("level-from"),
                self.model
            );
        }
        Ok(CalibrateOptions {
            model: self.model,
            origin: self.origin,
            ground: self.ground,
            sensor_height_m: self.sensor_height_m,
            horizontal_scale: self.horizontal_scale,
            // A pipeline must not demote fit pairs silently: missing heights stay an error.
            heightless_as_check: false,
            level: self.level.clone(),
        })
    }
}

/// A calibration's failure as a sentence: a pair the fit singles out is named first with
/// its line in `file` ("pair `NE03` (line 8) looks wrong: …").
pub fn calibrate_error_sentence(
    file: &str,
    pairs: &[Pair],
    lines: &[u64],
    e: &CalibrateError,
) -> String {
    match e.suspect_pair() {
        Some(id) => {
            let line = pairs
                .iter()
                .position(|p| p.id == id)
                .and_then(|i| lines.get(i))
                .map_or(String::new(), |l| format!(" (line {l})"));
            format!("{file}: pair `{id}`{line} looks wrong: {e}")
        }
        None => format!("{file}: {e}"),
    }
}

/// What [`fit_table`] made.
pub struct TableFitted {
    /// The fit, with every pair's residuals.
    pub calibration: Calibration,
    /// The document `tiepoint fit -o` writes.
    pub document: CalibrationDocument,
}

/// Fits `pairs` (read from `file`, their `lines` in it) with `options` (from
/// [`TableFit::options`], maybe with the ground found since) into a checked document.
pub fn fit_table(
    file: &str,
    pairs: &[Pair],
    lines: &[u64],
    options: &CalibrateOptions,
    lidar_frame: LidarFrame,
    progress: ProgressFn<'_>,
) -> Result<TableFitted, TableFitError> {
    let calibration =
        calibrate_with_progress(pairs, options, progress).map_err(|e| TableFitError {
            sentence: calibrate_error_sentence(file, pairs, lines, &e),
            cancelled: matches!(e, CalibrateError::Cancelled),
        })?;
    let document =
        CalibrationDocument::with_frame(&calibration, pairs, crate::GENERATOR, lidar_frame);
    // Never hand on a document the validating reader would refuse.
    if let Err((field, message)) = document.validate() {
        return Err(TableFitError {
            sentence: format!("{file}: the fitted calibration is not usable: `{field}` {message}"),
            cancelled: false,
        });
    }
    Ok(TableFitted {
        calibration,
        document,
    })
}

/// Why [`fit_table`] made nothing.
#[derive(Debug, thiserror::Error)]
#[error("{sentence}")]
pub struct TableFitError {
    /// What to tell the person.
    pub sentence: String,
    /// The progress callback stopped the fit.
    pub cancelled: bool,
}
