//! The orthophoto: the scene seen from above, in Web Mercator XYZ tiles, shifted by a known
//! misregistration as real imagery is.

use std::path::Path;

use nalgebra::Vector3;
use tiepoint_core::geodesy::{Geodetic, LocalFrame, TILE_SIZE_PX, TileId, WorldPixel};

use crate::scene::Scene;

pub struct OrthoOptions {
    pub min_zoom: u8,
    pub max_zoom: u8,
    /// Half-size of the square covered with tiles, metres around the centre.
    pub half_extent_m: f64,
    /// Imagery shows the point at p at p + misregistration (ENU metres).
    pub misregistration_enu_m: [f64; 2],
    /// Direction towards the sun (unit, ENU).
    pub sun: Vector3<f64>,
    pub jpeg_quality: u8,
}

/// The tiles of zoom `z` that cover the square.
pub fn tiles_for(frame: &LocalFrame, half: f64, z: u8) -> Vec<TileId> {
    let nw = frame.reverse(&Vector3::new(-half, half, 0.0));
    let se = frame.reverse(&Vector3::new(half, -half, 0.0));
    let a = TileId::containing(nw.lat_deg, nw.lon_deg, z);
    let b = TileId::containing(se.lat_deg, se.lon_deg, z);
    let mut v = Vec::new();
    for x in a.x..=b.x {
        for y in a.y..=b.y {
            v.push(TileId { z, x, y });
        }
    }
    v
}

/// Renders one tile: `samples`² samples per pixel.
fn render_tile(
    scene: &Scene,
    frame: &LocalFrame,
    t: TileId,
    o: &OrthoOptions,
    samples: u32,
) -> image::RgbImage {
    let mut img = image::RgbImage::new(TILE_SIZE_PX as u32, TILE_SIZE_PX as u32);
    let h = frame.origin().h_m;
    for py in 0..TILE_SIZE_PX as u32 {
        for px in 0..TILE_SIZE_PX as u32 {
            let mut acc = [0.0f64; 3];
            for sy in 0..samples {
                for sx in 0..samples {
                    let wx = f64::from(t.x) * TILE_SIZE_PX
                        + f64::from(px)
                        + (f64::from(sx) + 0.5) / f64::from(samples);
                    let wy = f64::from(t.y) * TILE_SIZE_PX
                        + f64::from(py)
                        + (f64::from(sy) + 0.5) / f64::from(samples);
                    let (lat, lon) = WorldPixel {
                        x: wx,
                        y: wy,
                        zoom: f64::from(t.z),
                    }
                    .to_lat_lon();
                    let enu = frame.forward(&Geodetic::lat_lon_h(lat, lon, h));
                    let c = scene.ortho_colour(
                        enu.x - o.misregistration_enu_m[0],
                        enu.y - o.misregistration_enu_m[1],
                        &o.sun,
                    );
                    for k in 0..3 {
                        acc[k] += c[k];
                    }
                }
            }
            let n = f64::from(samples * samples);
            img.put_pixel(
                px,
                py,
                image::Rgb(acc.map(|v| (v / n).round().clamp(0.0, 255.0) as u8)),
            );
        }
    }
    img
}

/// A tile's relative path and JPEG bytes.
type EncodedTile = (String, Vec<u8>);

/// Renders and writes `dir/{z}/{x}/{y}.jpg` for every zoom; returns the relative paths, in
/// order. Tiles are rendered on all cores; the bytes do not depend on the thread count.
pub fn write_tiles(
    scene: &Scene,
    frame: &LocalFrame,
    o: &OrthoOptions,
    dir: &Path,
) -> std::io::Result<Vec<String>> {
    let mut jobs = Vec::new();
    for z in o.min_zoom..=o.max_zoom {
        for t in tiles_for(frame, o.half_extent_m, z) {
            jobs.push(t);
        }
    }
    let threads = std::thread::available_parallelism()
        .map_or(1, |n| n.get())
        .min(8);
    let chunk = jobs.len().div_ceil(threads.max(1)).max(1);
    let results: Vec<std::io::Result<Vec<EncodedTile>>> = std::thread::scope(|s| {
        let handles: Vec<_> = jobs
            .chunks(chunk)
            .map(|part| {
                s.spawn(move || {
                    part.iter()
                        .map(|&t| {
                            // Street zooms show each pixel once; coarser ones average 2×2 samples.
                            let samples = if t.z >= o.max_zoom.saturating_sub(1) {
                                1
                            } else {
                                2
                            };
                            let img = render_tile(scene, frame, t, o, samples);
                            let mut bytes = Vec::new();
                            image::codecs::jpeg::JpegEncoder::new_with_quality(
                                &mut bytes,
                                o.jpeg_quality,
                            )
                            .encode_image(&img)
                            .map_err(std::io::Error::other)?;
                            Ok((format!("{}/{}/{}.jpg", t.z, t.x, t.y), bytes))
                        })
                        .collect()
                })
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(std::io::Error::other("a tile thread panicked")))
            })
            .collect()
    });
    let mut names = Vec::new();
    for part in results {
        for (name, bytes) in part? {
            let path = dir.join(&name);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent)?;
            }
            std::fs::write(&path, bytes)?;
            names.push(name);
        }
    }
    Ok(names)
}

/// The site's elevation layer: `dir/{z}/{x}/{y}.png`, Terrarium-encoded (R·256 + G + B/256 −
/// 32768 m) heights above sea level (EGM96) of the bare ground (roads, kerbs, sidewalks,
/// grass; no buildings or furniture), one zoom, each pixel the ground's height at its centre
/// — as a digital terrain model serves it. Returns the relative paths, in order.
pub fn write_elevation(
    frame: &LocalFrame,
    half_extent_m: f64,
    zoom: u8,
    dir: &Path,
) -> std::io::Result<Vec<String>> {
    let geoid = tiepoint_core::geodesy::GeoidModel::Egm96;
    let mut written = Vec::new();
    for t in tiles_for(frame, half_extent_m, zoom) {
        let mut img = image::RgbImage::new(TILE_SIZE_PX as u32, TILE_SIZE_PX as u32);
        for (px, py, pixel) in img.enumerate_pixels_mut() {
            let (lat, lon) = WorldPixel {
                x: f64::from(t.x) * TILE_SIZE_PX + f64::from(px) + 0.5,
                y: f64::from(t.y) * TILE_SIZE_PX + f64::from(py) + 0.5,
                zoom: f64::from(zoom),
            }
            .to_lat_lon();
            let enu = frame.forward(&Geodetic::lat_lon_h(lat, lon, frame.origin().h_m));
            let (_, up) = crate::scene::ground_at(enu.x, enu.y);
            let g = frame.reverse(&Vector3::new(enu.x, enu.y, up));
            let h = geoid
                .orthometric_m(g.lat_deg, g.lon_deg, g.h_m)
                .unwrap_or(g.h_m);
            let v = ((h + 32768.0) * 256.0).round().clamp(0.0, 16_777_215.0) as u32;
            *pixel = image::Rgb([(v >> 16) as u8, (v >> 8) as u8, v as u8]);
        }
        let rel = format!("{}/{}/{}.png", t.z, t.x, t.y);
        let path = dir.join(&rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        let mut bytes = Vec::new();
        image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new(&mut bytes),
            img.as_raw(),
            img.width(),
            img.height(),
            image::ExtendedColorType::Rgb8,
        )
        .map_err(std::io::Error::other)?;
        tiepoint_core::io::write_atomically(&path, &bytes)?;
        written.push(rel);
    }
    Ok(written)
}
