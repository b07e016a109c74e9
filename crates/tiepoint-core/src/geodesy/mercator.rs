//! Web Mercator (EPSG:3857) as XYZ tile servers use it, in f64 throughout: f32 puts a
//! marker metres off at street zoom.

use super::Geodetic;

/// Tiles are 256 × 256 pixels.
pub const TILE_SIZE_PX: f64 = 256.0;
/// Web Mercator's latitude limit, where the map becomes square: atan(sinh π).
pub const MAX_MERCATOR_LAT_DEG: f64 = 85.051_128_779_806_59;

/// A position in Web Mercator "world pixels" at a zoom level: x right from 180° W, y down
/// from 85.05° N, 256·2^zoom pixels across the world.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WorldPixel {
    /// World pixels right from 180° W.
    pub x: f64,
    /// World pixels down from 85.05° N.
    pub y: f64,
    /// The zoom level (fractional zooms allowed).
    pub zoom: f64,
}

impl WorldPixel {
    /// Latitude is clamped to ±85.0511° (Web Mercator's limit); longitude is taken as given.
    pub fn from_lat_lon(lat_deg: f64, lon_deg: f64, zoom: f64) -> Self {
        let lat = lat_deg
            .clamp(-MAX_MERCATOR_LAT_DEG, MAX_MERCATOR_LAT_DEG)
            .to_radians();
        let world = world_size_px(zoom);
        // ln(tan φ + sec φ) = asinh(tan φ): the stable form.
        let x = (lon_deg + 180.0) / 360.0 * world;
        let y = (1.0 - lat.tan().asinh() / std::f64::consts::PI) / 2.0 * world;
        Self { x, y, zoom }
    }

    /// Back to latitude and longitude (degrees); height is not part of the map.
    pub fn to_lat_lon(&self) -> (f64, f64) {
        let world = world_size_px(self.zoom);
        let lon_deg = self.x / world * 360.0 - 180.0;
        let n = std::f64::consts::PI * (1.0 - 2.0 * self.y / world);
        let lat_deg = n.sinh().atan().to_degrees();
        (lat_deg, lon_deg)
    }

    /// As [`Self::from_lat_lon`] (the height is ignored).
    pub fn from_geodetic(p: &Geodetic, zoom: f64) -> Self {
        Self::from_lat_lon(p.lat_deg, p.lon_deg, zoom)
    }

    /// The tile that holds this pixel (zoom rounded down to an integer level).
    pub fn tile(&self) -> TileId {
        let z = self.zoom.floor().max(0.0) as u8;
        let at_z = if (self.zoom - f64::from(z)).abs() > 0.0 {
            let scale = 2f64.powf(f64::from(z) - self.zoom);
            (self.x * scale, self.y * scale)
        } else {
            (self.x, self.y)
        };
        let n = 1u64 << z;
        let clamp = |v: f64| (v / TILE_SIZE_PX).floor().clamp(0.0, (n - 1) as f64) as u32;
        TileId {
            z,
            x: clamp(at_z.0),
            y: clamp(at_z.1),
        }
    }
}

fn world_size_px(zoom: f64) -> f64 {
    TILE_SIZE_PX * 2f64.powf(zoom)
}

/// One XYZ tile (Google/OSM scheme: y grows southwards).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct TileId {
    /// Zoom level.
    pub z: u8,
    /// Column, from 180° W.
    pub x: u32,
    /// Row, from 85.05° N (southwards).
    pub y: u32,
}

impl TileId {
    /// The tile at zoom `z` holding a position (degrees).
    pub fn containing(lat_deg: f64, lon_deg: f64, z: u8) -> Self {
        WorldPixel::from_lat_lon(lat_deg, lon_deg, f64::from(z)).tile()
    }

    /// North-west corner (lat, lon) in degrees.
    pub fn north_west_deg(&self) -> (f64, f64) {
        self.corner_deg(self.x, self.y)
    }

    /// South-east corner (lat, lon) in degrees.
    pub fn south_east_deg(&self) -> (f64, f64) {
        self.corner_deg(self.x + 1, self.y + 1)
    }

    /// The TMS row of this tile (y counted from the south), for `{-y}` style servers.
    pub fn tms_y(&self) -> u32 {
        ((1u64 << self.z) - 1 - u64::from(self.y)) as u32
    }

    fn corner_deg(&self, x: u32, y: u32) -> (f64, f64) {
        WorldPixel {
            x: f64::from(x) * TILE_SIZE_PX,
            y: f64::from(y) * TILE_SIZE_PX,
            zoom: f64::from(self.z),
        }
        .to_lat_lon()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wroclaw_tile_matches_bundled_osm_tile_names() {
        // The shared OSM sample holds 12/2241/1369 around Wrocław's centre (51.11 N, 17.03 E).
        assert_eq!(
            TileId::containing(51.11, 17.03, 12),
            TileId {
                z: 12,
                x: 2241,
                y: 1369
            }
        );
        let t = TileId { z: 0, x: 0, y: 0 };
        let (n, w) = t.north_west_deg();
        assert!((n - MAX_MERCATOR_LAT_DEG).abs() < 1e-9 && (w + 180.0).abs() < 1e-12);
        assert_eq!(t.tms_y(), 0);
    }

    #[test]
    fn pixel_round_trip_at_street_zoom() {
        let p = WorldPixel::from_lat_lon(39.529_612_345, -119.813_812_345, 21.0);
        let (lat, lon) = p.to_lat_lon();
        assert!((lat - 39.529_612_345).abs() < 1e-11);
        assert!((lon + 119.813_812_345).abs() < 1e-11);
    }
}
