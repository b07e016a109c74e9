//! Universal Transverse Mercator on WGS 84, forward only (Krüger's series to n⁶ as Karney
//! 2011 gives it: sub-millimetre within the zone and far beyond).

use super::{WGS84_A, WGS84_F};

const K0: f64 = 0.9996;

/// A UTM zone (1–60) and hemisphere.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UtmZone {
    /// Zone number, 1–60.
    pub zone: u8,
    /// Northern hemisphere (false northing 0) or southern (10 000 000 m).
    pub north: bool,
}

impl UtmZone {
    /// The standard zone of a position (the Norway/Svalbard exceptions are not applied).
    pub fn of(lat_deg: f64, lon_deg: f64) -> Self {
        let lon = (lon_deg + 180.0).rem_euclid(360.0);
        Self {
            zone: ((lon / 6.0).floor() as u8 % 60) + 1,
            north: lat_deg >= 0.0,
        }
    }

    /// The zone's central meridian, degrees.
    pub fn central_meridian_deg(&self) -> f64 {
        f64::from(self.zone) * 6.0 - 183.0
    }

    /// The EPSG code of the zone's projected CRS (326zz north, 327zz south).
    pub fn epsg(&self) -> u32 {
        (if self.north { 32600 } else { 32700 }) + u32::from(self.zone)
    }

    /// OGC WKT (version 1, as GDAL writes it) of the zone's projected CRS.
    pub fn wkt(&self) -> String {
        format!(
            "PROJCS[\"WGS 84 / UTM zone {z}{h}\",GEOGCS[\"WGS 84\",DATUM[\"WGS_1984\",SPHEROID[\"WGS 84\",6378137,298.257223563,AUTHORITY[\"EPSG\",\"7030\"]],AUTHORITY[\"EPSG\",\"6326\"]],PRIMEM[\"Greenwich\",0,AUTHORITY[\"EPSG\",\"8901\"]],UNIT[\"degree\",0.0174532925199433,AUTHORITY[\"EPSG\",\"9122\"]],AUTHORITY[\"EPSG\",\"4326\"]],PROJECTION[\"Transverse_Mercator\"],PARAMETER[\"latitude_of_origin\",0],PARAMETER[\"central_meridian\",{cm}],PARAMETER[\"scale_factor\",0.9996],PARAMETER[\"false_easting\",500000],PARAMETER[\"false_northing\",{fn}],UNIT[\"metre\",1,AUTHORITY[\"EPSG\",\"9001\"]],AXIS[\"Easting\",EAST],AXIS[\"Northing\",NORTH],AUTHORITY[\"EPSG\",\"{epsg}\"]]",
            z = self.zone,
            h = if self.north { "N" } else { "S" },
            cm = self.central_meridian_deg(),
            fn = if self.north { 0 } else { 10_000_000 },
            epsg = self.epsg()
        )
    }

    /// PROJJSON of the zone's projected CRS made 3-D with ellipsoidal heights (what PROJ
    /// writes for `EPSG:326zz` promoted to 3-D: easting, northing, ellipsoidal height on a
    /// WGS 84 3-D base, EPSG:4979), for GeoParquet's `crs`.
    pub fn projjson_3d(&self) -> serde_json::Value {
        let param = |name: &str, value: f64, unit: &str, code: u32| {
            serde_json::json!({"name": name, "value": value, "unit": unit,
                "id": {"authority": "EPSG", "code": code}})
        };
        let h = if self.north { "N" } else { "S" };
        serde_json::json!({
            "$schema": super::PROJJSON_SCHEMA,
            "type": "ProjectedCRS",
            "name": format!("WGS 84 / UTM zone {}{h}", self.zone),
            "base_crs": super::wgs84_3d_projjson(false),
            "conversion": {
                "name": format!("UTM zone {}{h}", self.zone),
                "method": {"name": "Transverse Mercator",
                    "id": {"authority": "EPSG", "code": 9807}},
                "parameters": [
                    param("Latitude of natural origin", 0.0, "degree", 8801),
                    param("Longitude of natural origin", self.central_meridian_deg(), "degree", 8802),
                    param("Scale factor at natural origin", K0, "unity", 8805),
                    param("False easting", 500_000.0, "metre", 8806),
                    param("False northing", if self.north { 0.0 } else { 10_000_000.0 }, "metre", 8807),
                ]
            },
            "coordinate_system": {"subtype": "Cartesian", "axis": [
                {"name": "Easting", "abbreviation": "E", "direction": "east", "unit": "metre"},
                {"name": "Northing", "abbreviation": "N", "direction": "north", "unit": "metre"},
                {"name": "Ellipsoidal height", "abbreviation": "h", "direction": "up", "unit": "metre"}
            ]}
        })
    }

    /// (easting, northing) in metres of a position, in this zone (also outside it).
    pub fn forward(&self, lat_deg: f64, lon_deg: f64) -> (f64, f64) {
        let n = WGS84_F / (2.0 - WGS84_F);
        let (n2, n3) = (n * n, n * n * n);
        let (n4, n5, n6) = (n2 * n2, n2 * n3, n3 * n3);
        let a_rect = WGS84_A / (1.0 + n) * (1.0 + n2 / 4.0 + n4 / 64.0 + n6 / 256.0);
        let alpha = [
            n / 2.0 - 2.0 * n2 / 3.0 + 5.0 * n3 / 16.0 + 41.0 * n4 / 180.0 - 127.0 * n5 / 288.0
                + 7891.0 * n6 / 37800.0,
            13.0 * n2 / 48.0 - 3.0 * n3 / 5.0 + 557.0 * n4 / 1440.0 + 281.0 * n5 / 630.0
                - 1_983_433.0 * n6 / 1_935_360.0,
            61.0 * n3 / 240.0 - 103.0 * n4 / 140.0
                + 15061.0 * n5 / 26880.0
                + 167_603.0 * n6 / 181_440.0,
            49561.0 * n4 / 161_280.0 - 179.0 * n5 / 168.0 + 6_601_661.0 * n6 / 7_257_600.0,
            34729.0 * n5 / 80640.0 - 3_418_889.0 * n6 / 1_995_840.0,
            212_378_941.0 * n6 / 319_334_400.0,
        ];
        let e = 2.0 * n.sqrt() / (1.0 + n);
        let phi = lat_deg.to_radians();
        let lam = ((lon_deg - self.central_meridian_deg() + 540.0).rem_euclid(360.0) - 180.0)
            .to_radians();
        let s = phi.sin();
        let t = (s.atanh() - e * (e * s).atanh()).sinh();
        let xi_p = t.atan2(lam.cos());
        let eta_p = (lam.sin() / (1.0 + t * t).sqrt()).atanh();
        let (mut xi, mut eta) = (xi_p, eta_p);
        for (j, a) in alpha.iter().enumerate() {
            let k = 2.0 * (j + 1) as f64;
            xi += a * (k * xi_p).sin() * (k * eta_p).cosh();
            eta += a * (k * xi_p).cos() * (k * eta_p).sinh();
        }
        let easting = 500_000.0 + K0 * a_rect * eta;
        let northing = (if self.north { 0.0 } else { 10_000_000.0 }) + K0 * a_rect * xi;
        (easting, northing)
    }
}
