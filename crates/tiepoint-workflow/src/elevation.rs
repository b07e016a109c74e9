//! The ground under the sensor from an elevation layer: a map-click (horizontal) fit places
//! the sensor in plan; the layer's height there, plus the sensor's mounting height, gives its
//! height. One place for the CLI (`fit --elevation`) and the app.

use tiepoint_core::calibrate::{CalibrateOptions, GroundHeight, calibrate};
use tiepoint_core::geodesy::GeoidModel;
use tiepoint_core::pairs::Pair;
use tiepoint_tiles::ElevationSampler;

/// The ground's height under the sensor, as the layer gives it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GroundUnderSensor {
    /// Where it was read (the sensor in plan, from a fit without it), degrees.
    pub lat_deg: f64,
    /// Longitude, degrees.
    pub lon_deg: f64,
    /// The layer's height there, m above sea level (EGM96).
    pub orthometric_m: f64,
}

impl GroundUnderSensor {
    /// As a fit option.
    pub fn ground(&self) -> GroundHeight {
        GroundHeight::Orthometric {
            h_m: self.orthometric_m,
            geoid: GeoidModel::Egm96,
        }
    }
}

/// Fits `pairs` once to find where the sensor stands, and reads the layer there. The error
/// is a sentence: the fit's, the layer's, or that the layer has no height there.
pub fn ground_under_sensor(
    pairs: &[Pair],
    options: &CalibrateOptions,
    layer: &ElevationSampler,
    layer_name: &str,
) -> Result<GroundUnderSensor, String> {
    // Where the sensor stands in plan needs no height: any mounting height will do.
    let plan = CalibrateOptions {
        ground: None,
        sensor_height_m: options.sensor_height_m.or(Some(0.0)),
        ..options.clone()
    };
    let cal = calibrate(pairs, &plan).map_err(|e| e.to_string())?;
    let (lat, lon) = (cal.sensor.lat_deg, cal.sensor.lon_deg);
    match layer.height_at(lat, lon) {
        Ok(Some(h)) => checked_ground(h, layer_name).map(|h| GroundUnderSensor {
            lat_deg: lat,
            lon_deg: lon,
            orthometric_m: h,
        }),
        Ok(None) => Err(format!(
            "the elevation layer {layer_name} has no height under the sensor ({lat:.6}°, {lon:.6}°): it does not cover the site at zoom {}",
            layer.zoom()
        )),
        Err(e) => Err(format!("the elevation layer {layer_name}: {e}")),
    }
}

/// A height read from a layer, if it can be the ground's: a wrong encoding reads as tens of
/// kilometres (Terrain-RGB read as Terrarium, Terrarium's no-data pixel at −32768 m).
pub fn checked_ground(h_m: f64, layer_name: &str) -> Result<f64, String> {
    crate::project::check_ground_height(h_m).map_err(|_| {
        format!(
            "the elevation layer {layer_name} gives {h_m:.1} m here, which is no ground's height: is its encoding the other one (terrarium / terrain-rgb), or is it no data there?"
        )
    })
}
