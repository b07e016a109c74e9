//! Elevation tiles: XYZ PNG tiles whose pixels are ground heights above sea level, in the
//! two encodings terrain servers use — Terrarium (Mapzen, AWS Terrain Tiles: h = R·256 + G +
//! B/256 − 32768 m) and Mapbox Terrain-RGB (h = −10000 + (R·65536 + G·256 + B)·0.1 m). From a
//! folder, an MBTiles file or a URL, through the same readers as the basemap.
//!
//! [`ElevationSampler::height_at`] reads the source's most detailed zoom and interpolates
//! bilinearly between pixel centres (a pixel's value is the height at its centre), across
//! tile edges. Blocking (it reads tiles): call it on a worker.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};
use tiepoint_core::geodesy::{MAX_MERCATOR_LAT_DEG, TileId, WorldPixel};

use crate::readers::{TileError, TileReader, open_reader, own_coverage};
use crate::source::TileSource;

/// How an elevation tile's RGB holds a height.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ElevationEncoding {
    /// Mapzen / AWS Terrain Tiles: R·256 + G + B/256 − 32768 m.
    Terrarium,
    /// Mapbox Terrain-RGB: −10000 + (R·65536 + G·256 + B)·0.1 m.
    TerrainRgb,
}

impl ElevationEncoding {
    /// The name in projects and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Self::Terrarium => "terrarium",
            Self::TerrainRgb => "terrain-rgb",
        }
    }

    /// Reads [`Self::name`] (any case); the error is a sentence.
    pub fn parse(text: &str) -> Result<Self, String> {
        match text.trim().to_ascii_lowercase().as_str() {
            "terrarium" => Ok(Self::Terrarium),
            "terrain-rgb" | "terrainrgb" | "mapbox" => Ok(Self::TerrainRgb),
            other => Err(format!(
                "'{other}' is not an elevation encoding; use terrarium or terrain-rgb"
            )),
        }
    }

    /// The height of one pixel, m above sea level.
    pub fn decode(self, [r, g, b]: [u8; 3]) -> f64 {
        let (r, g, b) = (f64::from(r), f64::from(g), f64::from(b));
        match self {
            Self::Terrarium => r * 256.0 + g + b / 256.0 - 32768.0,
            Self::TerrainRgb => -10000.0 + (r * 65536.0 + g * 256.0 + b) * 0.1,
        }
    }

    /// The pixel that holds `h` (the nearest the encoding can; heights outside its range
    /// clamp): what a tile writer puts there.
    pub fn encode(self, h: f64) -> [u8; 3] {
        let v = match self {
            Self::Terrarium => ((h + 32768.0) * 256.0).round().clamp(0.0, 16_777_215.0),
            Self::TerrainRgb => ((h + 10000.0) * 10.0).round().clamp(0.0, 16_777_215.0),
        } as u32;
        [(v >> 16) as u8, (v >> 8) as u8, v as u8]
    }
}

/// An elevation layer as a project saves it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ElevationSource {
    /// Where the tiles come from.
    pub source: TileSource,
    /// How their pixels hold heights.
    pub encoding: ElevationEncoding,
}

/// A decoded elevation tile: its size in pixels and its heights, row-major from the
/// north-west, m above sea level.
type Heights = Arc<(usize, Vec<f32>)>;

/// Decoded tiles kept by a sampler (a 256 px tile is 256 KiB of f32).
const MAX_SAMPLER_TILES: usize = 64;

/// Reads heights from an elevation layer.
pub struct ElevationSampler {
    reader: Box<dyn TileReader>,
    encoding: ElevationEncoding,
    zoom: u8,
    /// The coarsest zoom tried where the most detailed one has no tile (a server that stops
    /// before the zoom it was given, a pyramid whose deepest level covers less).
    lowest: u8,
    /// Decoded tiles (None: the source has no such tile), with their size in pixels.
    tiles: Mutex<HashMap<TileId, Option<Heights>>>,
}

impl ElevationSampler {
    /// Opens the layer and finds its most detailed zoom (blocking: the source is listed or
    /// queried).
    pub fn open(layer: &ElevationSource) -> Result<Self, TileError> {
        let own = own_coverage(&layer.source);
        if own.zooms.is_none() && !layer.source.is_remote() {
            return Err(TileError::Permanent(format!(
                "{} holds no tiles: an elevation layer is a folder of {{z}}/{{x}}/{{y}}.png terrain tiles or an .mbtiles file of them",
                layer.source.name()
            )));
        }
        let (lowest, zoom) = own.or(layer.source.declared_coverage()).zoom_range();
        Ok(Self {
            reader: open_reader(&layer.source)?,
            encoding: layer.encoding,
            zoom: zoom.min(22),
            lowest: lowest.min(zoom),
            tiles: Mutex::new(HashMap::new()),
        })
    }

    /// The most detailed zoom heights are read at.
    pub fn zoom(&self) -> u8 {
        self.zoom
    }

    /// The ground's height above sea level at a place, m, from the most detailed zoom that
    /// has it (at most 6 levels coarser); `Ok(None)` where the layer has no tile. Errors: a
    /// tile that cannot be read or decoded.
    pub fn height_at(&self, lat_deg: f64, lon_deg: f64) -> Result<Option<f64>, TileError> {
        if !(lat_deg.is_finite() && lon_deg.is_finite()) || lat_deg.abs() > MAX_MERCATOR_LAT_DEG {
            return Ok(None);
        }
        let lowest = self.lowest.max(self.zoom.saturating_sub(6));
        for z in (lowest..=self.zoom).rev() {
            if let Some(h) = self.height_at_zoom(lat_deg, lon_deg, z)? {
                return Ok(Some(h));
            }
        }
        Ok(None)
    }

    fn height_at_zoom(&self, lat_deg: f64, lon_deg: f64, z: u8) -> Result<Option<f64>, TileError> {
        let n = 1u64 << z;
        // Tile size: from the tile under the point (256 or 512 px).
        let p = WorldPixel::from_lat_lon(lat_deg, lon_deg, f64::from(z));
        let first = TileId {
            z,
            x: ((p.x / 256.0).floor() as i64).clamp(0, n as i64 - 1) as u32,
            y: ((p.y / 256.0).floor() as i64).clamp(0, n as i64 - 1) as u32,
        };
        let Some(t) = self.tile(first)? else {
            return Ok(None);
        };
        let size = t.0 as f64;
        // Pixel coordinates in a world of `size`-px tiles, about pixel centres.
        let (gx, gy) = (p.x / 256.0 * size - 0.5, p.y / 256.0 * size - 0.5);
        let (x0, y0) = (gx.floor(), gy.floor());
        let (fx, fy) = (gx - x0, gy - y0);
        let world = (n as f64 * size) as i64;
        let mut v = [[0.0; 2]; 2];
        for (j, row) in v.iter_mut().enumerate() {
            for (i, cell) in row.iter_mut().enumerate() {
                // Wrap east-west, clamp north-south.
                let px = (x0 as i64 + i as i64).rem_euclid(world);
                let py = (y0 as i64 + j as i64).clamp(0, world - 1);
                let Some(h) = self.pixel(z, px, py, t.0)? else {
                    return Ok(None);
                };
                *cell = h;
            }
        }
        let top = v[0][0] * (1.0 - fx) + v[0][1] * fx;
        let bottom = v[1][0] * (1.0 - fx) + v[1][1] * fx;
        Ok(Some(top * (1.0 - fy) + bottom * fy))
    }

    fn pixel(&self, z: u8, px: i64, py: i64, size: usize) -> Result<Option<f64>, TileError> {
        let s = size as i64;
        let tile = TileId {
            z,
            x: (px / s) as u32,
            y: (py / s) as u32,
        };
        let Some(t) = self.tile(tile)? else {
            return Ok(None);
        };
        if t.0 != size {
            return Err(TileError::Permanent(format!(
                "elevation tiles of different sizes ({size} and {} px) at zoom {z}",
                t.0
            )));
        }
        let (i, j) = ((px % s) as usize, (py % s) as usize);
        Ok(t.1.get(j * size + i).map(|&h| f64::from(h)))
    }

    fn tile(&self, id: TileId) -> Result<Option<Heights>, TileError> {
        if let Some(t) = self
            .tiles
            .lock()
            .map_err(|_| TileError::Permanent("the elevation reader failed earlier".into()))?
            .get(&id)
        {
            return Ok(t.clone());
        }
        let decoded = match self.reader.read(id)? {
            None => None,
            Some(bytes) => Some(Arc::new(decode_tile(&bytes, self.encoding, id)?)),
        };
        let mut tiles = self
            .tiles
            .lock()
            .map_err(|_| TileError::Permanent("the elevation reader failed earlier".into()))?;
        if tiles.len() >= MAX_SAMPLER_TILES {
            tiles.clear();
        }
        tiles.insert(id, decoded.clone());
        Ok(decoded)
    }
}

/// A tile's heights, row-major from the north-west, and its size; square tiles only.
fn decode_tile(
    bytes: &[u8],
    encoding: ElevationEncoding,
    id: TileId,
) -> Result<(usize, Vec<f32>), TileError> {
    let what =
        |e: String| TileError::Permanent(format!("elevation tile {}/{}/{}: {e}", id.z, id.x, id.y));
    // Heights are in the exact bytes: a lossy JPEG or WebP (a basemap's tiles, chosen by
    // mistake) would read as nonsense, 256 m for one step of red.
    match image::guess_format(bytes) {
        Ok(image::ImageFormat::Png) => {}
        Ok(other) => {
            return Err(what(format!(
                "is a {other:?} image; elevation tiles are PNG (lossless): is this a basemap's tiles?"
            )));
        }
        Err(_) => return Err(what("is not an image (an elevation tile is a PNG)".into())),
    }
    let image = image::load_from_memory(bytes)
        .map_err(|e| what(format!("{e} (an elevation tile is a PNG)")))?;
    // Terrarium and Terrain-RGB spread a height over red, green and blue: a grey or indexed
    // PNG (a hillshade, a greyscale DEM) would read as nonsense (619 m for 1370 m).
    use image::ColorType::{Rgb8, Rgb16, Rgba8, Rgba16};
    if !matches!(image.color(), Rgb8 | Rgba8 | Rgb16 | Rgba16) {
        return Err(what(format!(
            "is a {:?} PNG; {} tiles are RGB (the height spread over red, green and blue): is this a hillshade or a greyscale DEM?",
            image.color(),
            encoding.name()
        )));
    }
    let image = image.to_rgb8();
    let (w, h) = image.dimensions();
    if w != h || w == 0 {
        return Err(what(format!("is {w} × {h} px; elevation tiles are square")));
    }
    let heights = image
        .pixels()
        .map(|p| encoding.decode([p[0], p[1], p[2]]) as f32)
        .collect();
    Ok((w as usize, heights))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_encodings_round_trip_and_match_their_specifications() {
        // Terrarium: 0 m is (128, 0, 0); Terrain-RGB: 0 m is 100000 (1, 134, 160).
        assert_eq!(ElevationEncoding::Terrarium.decode([128, 0, 0]), 0.0);
        assert_eq!(ElevationEncoding::TerrainRgb.decode([1, 134, 160]), 0.0);
        assert!((ElevationEncoding::Terrarium.decode([128, 120, 128]) - 120.5).abs() < 1e-12);
        for e in [ElevationEncoding::Terrarium, ElevationEncoding::TerrainRgb] {
            for h in [-430.5, 0.0, 120.37, 1393.9, 8848.8] {
                let back = e.decode(e.encode(h));
                let step = if e == ElevationEncoding::Terrarium {
                    1.0 / 256.0
                } else {
                    0.1
                };
                assert!((back - h).abs() <= step / 2.0 + 1e-9, "{e:?} {h} -> {back}");
            }
            assert_eq!(ElevationEncoding::parse(e.name()), Ok(e));
        }
        assert!(
            ElevationEncoding::parse("srtm")
                .unwrap_err()
                .contains("terrarium")
        );
    }

    /// Writes 2 × 2 tiles at zoom 16 around the sample site whose pixels hold a height linear
    /// in world pixels, and reads it back anywhere, across tile edges.
    #[test]
    fn a_grey_png_is_no_elevation_tile() {
        // Issue 39, item 5: a greyscale PNG read as Terrarium gave 618.8 m for 1370.2 m.
        let grey = image::GrayImage::from_pixel(256, 256, image::Luma([128]));
        let mut bytes = Vec::new();
        image::DynamicImage::ImageLuma8(grey)
            .write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Png,
            )
            .unwrap();
        let id = TileId { z: 17, x: 1, y: 2 };
        let err = decode_tile(&bytes, ElevationEncoding::Terrarium, id).unwrap_err();
        assert!(err.to_string().contains("RGB"), "{err}");
        assert!(err.to_string().contains("17/1/2"), "{err}");
    }

    #[test]
    fn heights_are_read_bilinearly_across_tile_edges() {
        let dir = tempfile::tempdir().unwrap();
        let z = 16u8;
        let centre = WorldPixel::from_lat_lon(39.5446, -119.8089, f64::from(z));
        let (tx, ty) = ((centre.x / 256.0) as u32, (centre.y / 256.0) as u32);
        // Height at a pixel centre (gx, gy) in world pixels (pixel k's centre is k + 0.5).
        let field = |gx: f64, gy: f64| 1390.0 + 0.01 * (gx - centre.x) - 0.02 * (gy - centre.y);
        for e in [ElevationEncoding::Terrarium, ElevationEncoding::TerrainRgb] {
            let root = dir.path().join(e.name());
            for (x, y) in [(tx, ty), (tx + 1, ty), (tx, ty + 1), (tx + 1, ty + 1)] {
                let mut img = image::RgbImage::new(256, 256);
                for (i, j, p) in img.enumerate_pixels_mut() {
                    let (gx, gy) = (f64::from(x * 256 + i) + 0.5, f64::from(y * 256 + j) + 0.5);
                    *p = image::Rgb(e.encode(field(gx, gy)));
                }
                let folder = root.join(format!("{z}/{x}"));
                std::fs::create_dir_all(&folder).unwrap();
                img.save(folder.join(format!("{y}.png"))).unwrap();
            }
            let layer = ElevationSource {
                source: TileSource::custom(&root.display().to_string()),
                encoding: e,
            };
            let sampler = ElevationSampler::open(&layer).unwrap();
            assert_eq!(sampler.zoom(), z);
            let step = if e == ElevationEncoding::Terrarium {
                1.0 / 256.0
            } else {
                0.1
            };
            let mut worst: f64 = 0.0;
            for k in 0..200 {
                // Inside the 2 × 2 block, at least one pixel from its outer edge.
                let gx = f64::from(tx * 256) + 1.0 + f64::from(k * 37 % 509);
                let gy = f64::from(ty * 256) + 1.0 + f64::from(k * 53 % 509);
                let (lat, lon) = WorldPixel {
                    x: gx,
                    y: gy,
                    zoom: f64::from(z),
                }
                .to_lat_lon();
                let h = sampler
                    .height_at(lat, lon)
                    .unwrap()
                    .expect("inside the tiles");
                worst = worst.max((h - field(gx, gy)).abs());
            }
            assert!(worst <= step, "{e:?}: worst {worst} m");
            // Outside the tiles: nothing, not a guess.
            let (lat, lon) = WorldPixel {
                x: f64::from(tx * 256) - 300.0,
                y: centre.y,
                zoom: f64::from(z),
            }
            .to_lat_lon();
            assert_eq!(sampler.height_at(lat, lon).unwrap(), None);
        }
        // Where the deepest zoom has no tile, a coarser one answers: z16 everywhere, z17 only
        // under the centre.
        let pyramid = dir.path().join("pyramid");
        let write = |z: u8, x: u32, y: u32| {
            let mut img = image::RgbImage::new(256, 256);
            for p in img.pixels_mut() {
                *p = image::Rgb(ElevationEncoding::Terrarium.encode(f64::from(z) * 100.0));
            }
            let folder = pyramid.join(format!("{z}/{x}"));
            std::fs::create_dir_all(&folder).unwrap();
            img.save(folder.join(format!("{y}.png"))).unwrap();
        };
        for (x, y) in [(tx, ty), (tx + 1, ty), (tx, ty + 1), (tx + 1, ty + 1)] {
            write(16, x, y);
        }
        for (x, y) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            write(17, 2 * tx + x, 2 * ty + y);
        }
        let sampler = ElevationSampler::open(&ElevationSource {
            source: TileSource::custom(&pyramid.display().to_string()),
            encoding: ElevationEncoding::Terrarium,
        })
        .unwrap();
        assert_eq!(sampler.zoom(), 17);
        let middle_of = |x: u32, y: u32, zoom: f64| {
            WorldPixel {
                x: f64::from(x * 256) + 128.0,
                y: f64::from(y * 256) + 128.0,
                zoom,
            }
            .to_lat_lon()
        };
        let at = |(lat, lon): (f64, f64)| sampler.height_at(lat, lon).unwrap();
        assert_eq!(at(middle_of(2 * tx, 2 * ty, 17.0)), Some(1700.0));
        assert_eq!(at(middle_of(tx + 1, ty + 1, 16.0)), Some(1600.0));

        // A basemap's JPEG tiles are no elevation layer; nor is an empty folder.
        let jpeg = dir.path().join("jpeg");
        std::fs::create_dir_all(jpeg.join(format!("{z}/{tx}"))).unwrap();
        image::RgbImage::new(256, 256)
            .save(jpeg.join(format!("{z}/{tx}/{ty}.jpg")))
            .unwrap();
        let sampler = ElevationSampler::open(&ElevationSource {
            source: TileSource::custom(&jpeg.display().to_string()),
            encoding: ElevationEncoding::Terrarium,
        })
        .unwrap();
        let (lat, lon) = centre.to_lat_lon();
        let err = sampler.height_at(lat, lon).unwrap_err().to_string();
        assert!(err.contains("PNG") && err.contains("basemap"), "{err}");
        let empty = dir.path().join("empty");
        std::fs::create_dir_all(&empty).unwrap();
        let Err(err) = ElevationSampler::open(&ElevationSource {
            source: TileSource::custom(&empty.display().to_string()),
            encoding: ElevationEncoding::Terrarium,
        }) else {
            panic!("an empty folder opened as an elevation layer");
        };
        assert!(err.to_string().contains("holds no tiles"), "{err}");

        // A tile that is not an image is an error that names it.
        let bad = dir.path().join("bad");
        std::fs::create_dir_all(bad.join(format!("{z}/{tx}"))).unwrap();
        std::fs::write(bad.join(format!("{z}/{tx}/{ty}.png")), b"not a png").unwrap();
        let sampler = ElevationSampler::open(&ElevationSource {
            source: TileSource::custom(&bad.display().to_string()),
            encoding: ElevationEncoding::Terrarium,
        })
        .unwrap();
        let (lat, lon) = centre.to_lat_lon();
        let err = sampler.height_at(lat, lon).unwrap_err().to_string();
        assert!(err.contains(&format!("{z}/{tx}/{ty}")), "{err}");
    }
}
