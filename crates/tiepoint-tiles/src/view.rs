//! The map's camera: a centre and a fractional zoom over Web Mercator, in f64 from end to
//! end, so a marker at zoom 21 (7 cm pixels) lands on its pixel. Screen coordinates are
//! logical pixels from the view's top-left corner.

use tiepoint_core::geodesy::{TILE_SIZE_PX, TileId, WorldPixel};

/// WGS 84 equatorial radius: Web Mercator's sphere.
const A_M: f64 = 6_378_137.0;
/// Deepest zoom the map goes to.
pub const MAX_ZOOM: f64 = 24.0;

/// The map's view: centre and fractional zoom over Web Mercator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MapCamera {
    /// Centre in world pixels at zoom 0 (0..256 across the world).
    pub centre: [f64; 2],
    /// Fractional zoom level, 0..[`MAX_ZOOM`].
    pub zoom: f64,
    /// View size, logical pixels.
    pub size: [f64; 2],
}

impl MapCamera {
    /// A view of `size` logical pixels centred on a position (degrees) at `zoom`.
    pub fn looking_at(lat_deg: f64, lon_deg: f64, zoom: f64, size: [f64; 2]) -> Self {
        let w = WorldPixel::from_lat_lon(lat_deg, lon_deg, 0.0);
        Self {
            centre: [w.x, w.y],
            zoom: zoom.clamp(0.0, MAX_ZOOM),
            size,
        }
    }

    fn scale(&self) -> f64 {
        2f64.powf(self.zoom)
    }

    /// Screen position (logical pixels) of a latitude and longitude (degrees).
    pub fn to_screen(&self, lat_deg: f64, lon_deg: f64) -> [f64; 2] {
        let w = WorldPixel::from_lat_lon(lat_deg, lon_deg, 0.0);
        let s = self.scale();
        [
            (w.x - self.centre[0]) * s + self.size[0] / 2.0,
            (w.y - self.centre[1]) * s + self.size[1] / 2.0,
        ]
    }

    /// (lat, lon) in degrees under screen point (x, y).
    pub fn to_lat_lon(&self, x: f64, y: f64) -> (f64, f64) {
        let s = self.scale();
        WorldPixel {
            x: self.centre[0] + (x - self.size[0] / 2.0) / s,
            y: self.centre[1] + (y - self.size[1] / 2.0) / s,
            zoom: 0.0,
        }
        .to_lat_lon()
    }

    /// (lat, lon) in degrees of the view's centre.
    pub fn centre_lat_lon(&self) -> (f64, f64) {
        self.to_lat_lon(self.size[0] / 2.0, self.size[1] / 2.0)
    }

    /// Ground metres per screen pixel at the centre.
    pub fn metres_per_pixel(&self) -> f64 {
        let (lat, _) = self.centre_lat_lon();
        lat.to_radians().cos() * 2.0 * std::f64::consts::PI * A_M / (TILE_SIZE_PX * self.scale())
    }

    /// Moves the map by (dx, dy) logical pixels, as a drag does.
    pub fn pan(&mut self, dx: f64, dy: f64) {
        let s = self.scale();
        self.centre[0] = (self.centre[0] - dx / s).clamp(0.0, TILE_SIZE_PX);
        self.centre[1] = (self.centre[1] - dy / s).clamp(0.0, TILE_SIZE_PX);
    }

    /// Zooms by `delta` levels keeping the screen point `anchor` over the same place.
    pub fn zoom_by(&mut self, delta: f64, anchor: [f64; 2]) {
        let before = self.scale();
        self.zoom = (self.zoom + delta).clamp(0.0, MAX_ZOOM);
        let after = self.scale();
        let off = [
            anchor[0] - self.size[0] / 2.0,
            anchor[1] - self.size[1] / 2.0,
        ];
        for (c, o) in self.centre.iter_mut().zip(off) {
            *c += o / before - o / after;
        }
    }

    /// The tiles of zoom `z` that cover the view.
    pub fn visible_tiles(&self, z: u8) -> Vec<TileId> {
        let n = 1i64 << z;
        let per_world = f64::from(1u32 << z); // tiles across the world at z
        let s = self.scale();
        let tile = |x: f64, y: f64| {
            let wx = self.centre[0] + (x - self.size[0] / 2.0) / s;
            let wy = self.centre[1] + (y - self.size[1] / 2.0) / s;
            (
                (wx / TILE_SIZE_PX * per_world).floor() as i64,
                (wy / TILE_SIZE_PX * per_world).floor() as i64,
            )
        };
        let (x0, y0) = tile(0.0, 0.0);
        let (x1, y1) = tile(self.size[0], self.size[1]);
        let mut out = Vec::new();
        for y in y0.max(0)..=y1.min(n - 1) {
            for x in x0.max(0)..=x1.min(n - 1) {
                out.push(TileId {
                    z,
                    x: x as u32,
                    y: y as u32,
                });
            }
        }
        out
    }

    /// Screen rectangle of a tile: [left, top, right, bottom].
    pub fn tile_rect(&self, t: TileId) -> [f64; 4] {
        let s = self.scale();
        let size_z0 = TILE_SIZE_PX / f64::from(1u32 << t.z);
        let left = (f64::from(t.x) * size_z0 - self.centre[0]) * s + self.size[0] / 2.0;
        let top = (f64::from(t.y) * size_z0 - self.centre[1]) * s + self.size[1] / 2.0;
        [left, top, left + size_z0 * s, top + size_z0 * s]
    }
}

/// A round length for a scale bar at most `max_px` long: (metres, pixels).
pub fn scale_bar(metres_per_pixel: f64, max_px: f64) -> (f64, f64) {
    let max_m = metres_per_pixel * max_px;
    let p = 10f64.powf(max_m.log10().floor());
    let m = [5.0, 2.0, 1.0]
        .into_iter()
        .map(|k| k * p)
        .find(|&m| m <= max_m)
        .unwrap_or(p);
    (m, m / metres_per_pixel)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tiles_cover_the_view_and_sit_where_they_belong() {
        let cam = MapCamera::looking_at(39.5446, -119.8089, 19.4, [800.0, 600.0]);
        let z = 19;
        let tiles = cam.visible_tiles(z);
        assert!(!tiles.is_empty());
        let c = TileId::containing(39.5446, -119.8089, z);
        assert!(tiles.contains(&c));
        let r = cam.tile_rect(c);
        // The centre lies inside its tile's rectangle; the tile is 256·2^0.4 px wide.
        assert!(r[0] <= 400.0 && 400.0 <= r[2] && r[1] <= 300.0 && 300.0 <= r[3]);
        assert!((r[2] - r[0] - 256.0 * 2f64.powf(0.4)).abs() < 1e-6);
        let (nw_lat, nw_lon) = c.north_west_deg();
        let p = cam.to_screen(nw_lat, nw_lon);
        assert!((p[0] - r[0]).abs() < 1e-6 && (p[1] - r[1]).abs() < 1e-6);
    }

    #[test]
    fn zoom_keeps_the_anchor_and_the_scale_bar_is_round() {
        let mut cam = MapCamera::looking_at(51.1, 17.03, 12.0, [640.0, 480.0]);
        let before = cam.to_lat_lon(100.0, 50.0);
        cam.zoom_by(3.3, [100.0, 50.0]);
        let after = cam.to_lat_lon(100.0, 50.0);
        assert!((before.0 - after.0).abs() < 1e-12 && (before.1 - after.1).abs() < 1e-12);
        let (m, px) = scale_bar(0.37, 120.0);
        assert_eq!(m, 20.0);
        assert!((px - 20.0 / 0.37).abs() < 1e-9);
    }
}
