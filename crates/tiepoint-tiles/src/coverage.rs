//! What a tile source covers (its zoom levels and its area), and which of its tiles a view
//! may ask for. A site's orthophoto covers a few hundred metres from zoom 14 up: a view of
//! the world must neither ask for its zoom-14 tiles of the whole Earth (10⁸ of them) nor
//! leave the user searching the globe for it.

use tiepoint_core::geodesy::{TILE_SIZE_PX, TileId, WorldPixel};

use crate::view::{MAX_ZOOM, MapCamera};

/// An area in degrees (WGS 84 / Web Mercator), as MBTiles' `bounds` states it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bounds {
    /// Western edge, degrees east.
    pub west: f64,
    /// Southern edge, degrees north.
    pub south: f64,
    /// Eastern edge, degrees east.
    pub east: f64,
    /// Northern edge, degrees north.
    pub north: f64,
}

impl Bounds {
    /// Parses `"W,S,E,N"` (MBTiles' `bounds`); `None` unless it is four finite numbers that
    /// make a non-empty area on the Earth.
    pub fn parse(text: &str) -> Option<Self> {
        let v: Vec<f64> = text
            .split(',')
            .map(|p| p.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .ok()?;
        let [west, south, east, north] = v.as_slice() else {
            return None;
        };
        Self::new(*west, *south, *east, *north)
    }

    /// The area, if it is one: finite, west < east, south < north, on the Earth.
    pub fn new(west: f64, south: f64, east: f64, north: f64) -> Option<Self> {
        let ok = [west, south, east, north].iter().all(|v| v.is_finite())
            && (-180.0..=180.0).contains(&west)
            && (-180.0..=180.0).contains(&east)
            && (-90.0..=90.0).contains(&south)
            && (-90.0..=90.0).contains(&north)
            && west < east
            && south < north;
        ok.then_some(Self {
            west,
            south,
            east,
            north,
        })
    }

    /// The area of the tiles from `first` to `last` (corners, any order) at one zoom.
    pub fn of_tiles(first: TileId, last: TileId) -> Option<Self> {
        let (x0, x1) = (first.x.min(last.x), first.x.max(last.x));
        let (y0, y1) = (first.y.min(last.y), first.y.max(last.y));
        let z = first.z;
        let (north, west) = TileId { z, x: x0, y: y0 }.north_west_deg();
        let (south, east) = TileId { z, x: x1, y: y1 }.south_east_deg();
        Self::new(west, south, east, north)
    }

    /// The centre, (lat, lon) in degrees (Mercator's middle, where the view centres).
    pub fn centre(&self) -> (f64, f64) {
        let nw = WorldPixel::from_lat_lon(self.north, self.west, 0.0);
        let se = WorldPixel::from_lat_lon(self.south, self.east, 0.0);
        WorldPixel {
            x: (nw.x + se.x) / 2.0,
            y: (nw.y + se.y) / 2.0,
            zoom: 0.0,
        }
        .to_lat_lon()
    }

    /// Whether (lat, lon) lies inside.
    pub fn contains(&self, lat_deg: f64, lon_deg: f64) -> bool {
        (self.south..=self.north).contains(&lat_deg) && (self.west..=self.east).contains(&lon_deg)
    }

    /// The tile range that covers the area at zoom `z`: (x0, y0, x1, y1), inclusive.
    fn tile_range(&self, z: u8) -> (i64, i64, i64, i64) {
        // An edge on a tile boundary (a folder's bounds are its tiles' edges) belongs to the
        // tile inside: nudge the south-east corner in by a hair (~1 µm).
        let nw = TileId::containing(self.north, self.west, z);
        let se = TileId::containing(self.south + 1e-11, self.east - 1e-11, z);
        (
            i64::from(nw.x),
            i64::from(nw.y),
            i64::from(se.x),
            i64::from(se.y),
        )
    }
}

/// What a source holds, as far as it says: zoom levels and area.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Coverage {
    /// (lowest, highest) zoom level held.
    pub zooms: Option<(u8, u8)>,
    /// The area held.
    pub bounds: Option<Bounds>,
}

impl Coverage {
    /// `self`, with what it does not know taken from `other`.
    pub fn or(self, other: Coverage) -> Coverage {
        Coverage {
            zooms: self.zooms.or(other.zooms),
            bounds: self.bounds.or(other.bounds),
        }
    }

    /// (lowest, highest) zoom, 0..=22 when unknown.
    pub fn zoom_range(&self) -> (u8, u8) {
        self.zooms.unwrap_or((0, 22))
    }

    /// A camera of `size` that shows the whole area, at the deepest zoom that does (within
    /// the zooms held, so the tiles are drawn at once); `None` without bounds.
    pub fn camera(&self, size: [f64; 2]) -> Option<MapCamera> {
        let b = self.bounds?;
        let (lat, lon) = b.centre();
        let nw = WorldPixel::from_lat_lon(b.north, b.west, 0.0);
        let se = WorldPixel::from_lat_lon(b.south, b.east, 0.0);
        let (w, h) = ((se.x - nw.x).max(1e-9), (se.y - nw.y).max(1e-9));
        // A small margin around the area, so its edge is seen as an edge.
        let fit = (size[0] / w).min(size[1] / h) * 0.9;
        let (lo, hi) = self.zoom_range();
        let zoom = fit
            .log2()
            .clamp(f64::from(lo), f64::from(hi).max(f64::from(lo)) + 2.0)
            .clamp(0.0, MAX_ZOOM);
        Some(MapCamera::looking_at(lat, lon, zoom, size))
    }
}

/// Tiles a view asks for at most: those of a level one deeper than the view's own (the
/// nearest level is at most half a level deeper), plus a ring of one tile around.
pub fn request_budget(size: [f64; 2]) -> usize {
    let across = |px: f64| ((px.max(1.0) / (TILE_SIZE_PX / 2.0)).ceil() as usize) + 2;
    across(size[0]) * across(size[1])
}

/// Which tiles a view draws, and why it may draw none.
#[derive(Clone, Debug, PartialEq)]
pub enum TilePlan {
    /// Draw (and ask for) these tiles of level `z`.
    Draw {
        /// The level drawn.
        z: u8,
        /// The tiles, within the view and the source's area.
        tiles: Vec<TileId>,
    },
    /// The view lies outside the source's area.
    Outside,
    /// The source starts at `min_zoom`, and its tiles for this view would be more than
    /// [`request_budget`]: the user must zoom in.
    TooFarOut {
        /// The source's lowest level.
        min_zoom: u8,
    },
}

/// The tiles of `coverage` that `camera` shows: the nearest level to the view's zoom within
/// the zooms held (beyond the deepest, its tiles are scaled up), only those inside the view
/// and the source's area, and never more than [`request_budget`] of them — counted before
/// any is listed, so a world view of a deep source costs nothing.
pub fn plan(camera: &MapCamera, coverage: &Coverage) -> TilePlan {
    let (min_z, max_z) = coverage.zoom_range();
    let z = (camera.zoom.round() as i64).clamp(i64::from(min_z), i64::from(max_z.max(min_z)));
    let z = z.clamp(0, 30) as u8;
    let n = 1i64 << z;
    let per_world = n as f64;
    let s = 2f64.powf(camera.zoom);
    let tile = |x: f64, y: f64| {
        let wx = camera.centre[0] + (x - camera.size[0] / 2.0) / s;
        let wy = camera.centre[1] + (y - camera.size[1] / 2.0) / s;
        (
            (wx / TILE_SIZE_PX * per_world).floor() as i64,
            (wy / TILE_SIZE_PX * per_world).floor() as i64,
        )
    };
    let (mut x0, mut y0) = tile(0.0, 0.0);
    let (mut x1, mut y1) = tile(camera.size[0], camera.size[1]);
    (x0, y0, x1, y1) = (x0.max(0), y0.max(0), x1.min(n - 1), y1.min(n - 1));
    if let Some(b) = coverage.bounds {
        let (bx0, by0, bx1, by1) = b.tile_range(z);
        (x0, y0, x1, y1) = (x0.max(bx0), y0.max(by0), x1.min(bx1), y1.min(by1));
    }
    if x1 < x0 || y1 < y0 {
        return TilePlan::Outside;
    }
    let count = (x1 - x0 + 1).saturating_mul(y1 - y0 + 1);
    if count > request_budget(camera.size) as i64 {
        return TilePlan::TooFarOut { min_zoom: min_z };
    }
    let tiles = (y0..=y1)
        .flat_map(|y| {
            (x0..=x1).map(move |x| TileId {
                z,
                x: x as u32,
                y: y as u32,
            })
        })
        .collect();
    TilePlan::Draw { z, tiles }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn autzen() -> Coverage {
        Coverage {
            zooms: Some((14, 18)),
            bounds: Bounds::parse("-123.07539,44.04999,-123.06252,44.06229"),
        }
    }

    /// Whatever the zoom, the place, the window and the source, a view never asks for more
    /// tiles than its budget, and the budget is the screen's tiles plus a margin.
    #[test]
    fn a_view_never_asks_for_more_than_the_screen_holds() {
        let sources = [
            Coverage::default(),
            Coverage {
                zooms: Some((0, 19)),
                bounds: None,
            },
            autzen(),
            Coverage {
                zooms: Some((17, 18)),
                bounds: None,
            },
            Coverage {
                zooms: Some((22, 22)),
                bounds: None,
            },
        ];
        let places = [
            (44.055, -123.07),
            (0.0, 0.0),
            (85.0, 179.9),
            (-60.0, -170.0),
        ];
        let sizes = [
            [64.0, 64.0],
            [800.0, 600.0],
            [1920.0, 1080.0],
            [3840.0, 2160.0],
        ];
        let mut drawn = 0;
        for source in &sources {
            for &(lat, lon) in &places {
                for size in sizes {
                    for step in 0..=96 {
                        let zoom = f64::from(step) * 0.25;
                        let cam = MapCamera::looking_at(lat, lon, zoom, size);
                        let budget = request_budget(size);
                        // The screen at the view's own zoom, 256 px tiles, plus a ring.
                        let screen = ((size[0] / 256.0).ceil() as usize + 2)
                            * ((size[1] / 256.0).ceil() as usize + 2);
                        assert!(budget <= 4 * screen + 8, "{budget} vs {screen}");
                        if let TilePlan::Draw { tiles, z } = plan(&cam, source) {
                            assert!(tiles.len() <= budget, "{} > {budget}", tiles.len());
                            assert!(tiles.iter().all(|t| t.z == z));
                            drawn += 1;
                        }
                    }
                }
            }
        }
        assert!(drawn > 1000, "plans drawn: {drawn}");
    }

    #[test]
    fn a_deep_source_seen_from_the_world_asks_for_nothing_and_its_extent_frames_it() {
        let world = MapCamera::looking_at(0.0, 0.0, 2.0, [1280.0, 800.0]);
        assert_eq!(
            plan(
                &world,
                &Coverage {
                    zooms: Some((14, 18)),
                    bounds: None
                }
            ),
            TilePlan::TooFarOut { min_zoom: 14 }
        );
        // With its bounds known, only its own few zoom-14 tiles are asked for.
        match plan(&world, &autzen()) {
            TilePlan::Draw { z: 14, tiles } => assert!(tiles.len() <= 4, "{tiles:?}"),
            other => panic!("{other:?}"),
        }
        let cam = autzen().camera([1280.0, 800.0]).unwrap();
        let b = autzen().bounds.unwrap();
        for (x, y) in [(0.0, 0.0), (1280.0, 800.0)] {
            let (lat, lon) = cam.to_lat_lon(x, y);
            assert!(!b.contains(lat, lon), "the corner {lat},{lon} is inside");
        }
        let (lat, lon) = cam.centre_lat_lon();
        assert!(b.contains(lat, lon));
        assert!((15.0..=18.0).contains(&cam.zoom), "{}", cam.zoom);
        let far = MapCamera::looking_at(51.1, 17.0, 17.0, [1280.0, 800.0]);
        assert_eq!(plan(&far, &autzen()), TilePlan::Outside);
    }

    #[test]
    fn bounds_are_read_as_mbtiles_writes_them_and_nonsense_is_refused() {
        let b = Bounds::parse(" -123.07539, 44.04999,-123.06252 ,44.06229").unwrap();
        assert!(b.contains(44.055, -123.07));
        for bad in [
            "",
            "1,2,3",
            "1,2,3,4,5",
            "a,b,c,d",
            "10,0,5,1",
            "0,0,NaN,1",
            "0,0,200,1",
        ] {
            assert_eq!(Bounds::parse(bad), None, "{bad}");
        }
        let t = TileId::containing(44.055, -123.07, 17);
        let one = Bounds::of_tiles(t, t).unwrap();
        assert!(one.contains(44.055, -123.07));
    }
}
