//! Data mapping: LiDAR coordinates to WGS 84 (EPSG:4979), the local ENU frame or UTM,
//! through a calibration document.

use nalgebra::{Matrix4, Vector3};

use crate::calibration::CalibrationDocument;
use crate::geodesy::{LocalFrame, QuadraticSeries, UtmZone};

/// The coordinates [`Mapper`] writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputCrs {
    /// Longitude, latitude (degrees) and ellipsoidal height (m): EPSG:4979.
    Wgs84,
    /// East, North, Up metres in the calibration's local frame (its origin).
    Enu,
    /// UTM easting/northing (zone of the calibration origin) and ellipsoidal height.
    Utm,
}

/// OGC WKT 2 of EPSG:4979 (as PROJ writes it), for the LAS CRS record.
const EPSG_4979_WKT: &str = r#"GEOGCRS["WGS 84",DATUM["World Geodetic System 1984",ELLIPSOID["WGS 84",6378137,298.257223563,LENGTHUNIT["metre",1]]],PRIMEM["Greenwich",0,ANGLEUNIT["degree",0.0174532925199433]],CS[ellipsoidal,3],AXIS["geodetic latitude (Lat)",north,ORDER[1],ANGLEUNIT["degree",0.0174532925199433]],AXIS["geodetic longitude (Lon)",east,ORDER[2],ANGLEUNIT["degree",0.0174532925199433]],AXIS["ellipsoidal height (h)",up,ORDER[3],LENGTHUNIT["metre",1]],ID["EPSG",4979]]"#;

/// The top three rows of an affine 4×4 matrix.
fn affine_rows(m: &Matrix4<f64>) -> [[f64; 4]; 3] {
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Maps LiDAR coordinates to the chosen output coordinates: LiDAR → ENU by the calibration,
/// then ENU → output by a second-order series near the origin (sub-micrometre, see
/// `QuadraticSeries`) or the exact conversion farther out.
pub struct Mapper {
    /// What [`Mapper::map`] returns.
    pub crs: OutputCrs,
    /// LiDAR → ENU: the calibration's rigid (or similarity) transform, rows of [R | t]
    /// (its last row is 0 0 0 1: no projective division per point).
    enu_from_lidar: [[f64; 4]; 3],
    frame: LocalFrame,
    utm: UtmZone,
    series: Option<QuadraticSeries>,
}

impl Mapper {
    /// A mapper for `doc`'s transform into `crs` (UTM: the zone of the calibration origin).
    pub fn new(doc: &CalibrationDocument, crs: OutputCrs) -> Self {
        let frame = LocalFrame::new(doc.origin);
        let utm = UtmZone::of(doc.origin.lat_deg, doc.origin.lon_deg);
        let geo = QuadraticSeries::geodetic_about(&frame);
        let series = match crs {
            OutputCrs::Enu => None,
            OutputCrs::Wgs84 => Some(geo),
            OutputCrs::Utm => Some(QuadraticSeries::fit(
                |p| Self::exact_utm(&frame, &utm, p),
                geo.radius_m(),
            )),
        };
        Self {
            crs,
            enu_from_lidar: affine_rows(&doc.enu_from_lidar_matrix()),
            frame,
            utm,
            series,
        }
    }

    fn exact_utm(frame: &LocalFrame, utm: &UtmZone, enu: &Vector3<f64>) -> [f64; 3] {
        let g = frame.reverse(enu);
        let (e, n) = utm.forward(g.lat_deg, g.lon_deg);
        [e, n, g.h_m]
    }

    /// Column names of the three outputs, in order (e.g. `lon_deg`, `lat_deg`, `h_m`).
    pub fn columns(&self) -> [&'static str; 3] {
        match self.crs {
            OutputCrs::Wgs84 => ["lon_deg", "lat_deg", "h_m"],
            OutputCrs::Enu => ["e_m", "n_m", "u_m"],
            OutputCrs::Utm => ["easting_m", "northing_m", "h_m"],
        }
    }

    /// A LiDAR point (m) in the output coordinates, in [`Self::columns`] order.
    #[inline(always)]
    pub fn map(&self, p: [f64; 3]) -> [f64; 3] {
        let m = &self.enu_from_lidar;
        let row = |r: &[f64; 4]| r[0] * p[0] + r[1] * p[1] + r[2] * p[2] + r[3];
        let enu = Vector3::new(row(&m[0]), row(&m[1]), row(&m[2]));
        match self.crs {
            OutputCrs::Enu => enu.into(),
            OutputCrs::Wgs84 => match self.series.as_ref().and_then(|s| s.eval(&enu)) {
                Some([lat, lon, h]) => [lon, lat, h],
                None => {
                    let g = self.frame.reverse(&enu);
                    [g.lon_deg, g.lat_deg, g.h_m]
                }
            },
            OutputCrs::Utm => self
                .series
                .as_ref()
                .and_then(|s| s.eval(&enu))
                .unwrap_or_else(|| Self::exact_utm(&self.frame, &self.utm, &enu)),
        }
    }

    /// PROJJSON of the output CRS (for GeoParquet): EPSG:4979; the UTM zone with ellipsoidal
    /// heights; or the local ENU frame as an engineering CRS whose name and datum give its
    /// origin (no registry describes a calibration's own frame).
    pub fn projjson(&self) -> serde_json::Value {
        match self.crs {
            OutputCrs::Wgs84 => crate::geodesy::wgs84_3d_projjson(true),
            OutputCrs::Utm => self.utm.projjson_3d(),
            OutputCrs::Enu => {
                let o = self.frame.origin();
                let at = format!(
                    "lat {:.9}°, lon {:.9}°, h {:.4} m (WGS 84 ellipsoidal)",
                    o.lat_deg, o.lon_deg, o.h_m
                );
                let axis = |name: &str, abbreviation: &str, direction: &str| {
                    serde_json::json!({"name": name, "abbreviation": abbreviation,
                        "direction": direction, "unit": "metre"})
                };
                serde_json::json!({
                    "$schema": crate::geodesy::PROJJSON_SCHEMA,
                    "type": "EngineeringCRS",
                    "name": format!("tiepoint local ENU at {at}"),
                    "datum": {"type": "EngineeringDatum",
                        "name": format!("Local tangent plane (East, North, Up) at {at}")},
                    "coordinate_system": {"subtype": "Cartesian", "axis": [
                        axis("Easting", "E", "east"),
                        axis("Northing", "N", "north"),
                        axis("Up", "U", "up"),
                    ]}
                })
            }
        }
    }

    /// OGC WKT of the output CRS (for LAS), `None` for the local ENU frame.
    pub fn wkt(&self) -> Option<String> {
        match self.crs {
            OutputCrs::Wgs84 => Some(EPSG_4979_WKT.to_string()),
            OutputCrs::Utm => Some(self.utm.wkt()),
            OutputCrs::Enu => None,
        }
    }
}
