//! WGS 84 geodesy: geodetic ⇄ ECEF (exact, never the spherical shortcut), local
//! East-North-Up frames, Web Mercator for XYZ tiles, distances, and the geoid (EGM96) that
//! turns heights above sea level into ellipsoidal ones.
//!
//! Conventions: angles in degrees where the name says `_deg`, radians otherwise;
//! heights are ellipsoidal (WGS 84), in metres, unless the name says `orthometric`.

mod distance;
mod ecef;
mod enu;
mod geoid;
mod local_series;
mod mercator;
mod parse;
mod utm;

pub use distance::{
    GREAT_CIRCLE_RADIUS_DISSERTATION_M, MEAN_EARTH_RADIUS_M, enu_distance_3d_m,
    enu_distance_horizontal_m, geodesic_distance_m, great_circle_dissertation_m, haversine_m,
};
pub use ecef::{
    Geodetic, PLAUSIBLE_HEIGHT_M, check_lat_lon_h, ecef_from_geodetic, geodetic_from_ecef,
};
pub use enu::LocalFrame;
pub use geoid::GeoidModel;
pub use local_series::QuadraticSeries;
pub use mercator::{MAX_MERCATOR_LAT_DEG, TILE_SIZE_PX, TileId, WorldPixel};
pub use parse::parse_lat_lon;
pub use utm::UtmZone;

/// WGS 84 semi-major axis a, metres.
pub const WGS84_A: f64 = 6_378_137.0;
/// WGS 84 flattening f.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
/// WGS 84 semi-minor axis b = a(1 − f), metres.
pub const WGS84_B: f64 = WGS84_A * (1.0 - WGS84_F);
/// First eccentricity squared e² = f(2 − f) ≈ 0.00669437999014.
pub const WGS84_E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// The PROJJSON schema PROJ 9 writes (pyproj 3.7's `to_json`).
pub const PROJJSON_SCHEMA: &str = "https://proj.org/schemas/v0.7/projjson.schema.json";

/// PROJJSON of WGS 84 with ellipsoidal heights, EPSG:4979, as PROJ writes it (the datum
/// ensemble and its realizations, latitude-longitude-height axes). `top_level`: a document
/// of its own (with `$schema` and `type`) rather than the `base_crs` of another.
pub fn wgs84_3d_projjson(top_level: bool) -> serde_json::Value {
    let member = |name: &str, code: u32| {
        serde_json::json!({"name": format!("World Geodetic System 1984 ({name})"),
            "id": {"authority": "EPSG", "code": code}})
    };
    let axis = |name: &str, abbreviation: &str, direction: &str, unit: &str| {
        serde_json::json!({"name": name, "abbreviation": abbreviation,
            "direction": direction, "unit": unit})
    };
    let mut crs = serde_json::json!({
        "name": "WGS 84",
        "datum_ensemble": {
            "name": "World Geodetic System 1984 ensemble",
            "members": [
                member("Transit", 1166), member("G730", 1152), member("G873", 1153),
                member("G1150", 1154), member("G1674", 1155), member("G1762", 1156),
                member("G2139", 1309), member("G2296", 1383),
            ],
            "ellipsoid": {"name": "WGS 84", "semi_major_axis": WGS84_A,
                "inverse_flattening": 298.257_223_563},
            "accuracy": "2.0",
            "id": {"authority": "EPSG", "code": 6326}
        },
        "coordinate_system": {"subtype": "ellipsoidal", "axis": [
            axis("Geodetic latitude", "Lat", "north", "degree"),
            axis("Geodetic longitude", "Lon", "east", "degree"),
            axis("Ellipsoidal height", "h", "up", "metre"),
        ]},
        "id": {"authority": "EPSG", "code": 4979}
    });
    if top_level && let Some(map) = crs.as_object_mut() {
        map.insert("$schema".into(), PROJJSON_SCHEMA.into());
        map.insert("type".into(), "GeographicCRS".into());
    }
    crs
}
