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
