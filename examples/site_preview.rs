//! Draws a decoded frame of each sample-site capture from above, placed with the true poses,
//! beside the orthophoto tiles of the same area: a visual check that the captures, the
//! imagery and the truth agree (the imagery's 0.5 m misregistration included).
//!
//! cargo run --release --example site_preview -- sample_data/site preview.png [zoom]

use std::collections::HashMap;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use nalgebra::{Matrix4, Vector3};
use tiepoint_cloud::velodyne::DecodeOptions;
use tiepoint_cloud::{OpenOptions, open_path};
use tiepoint_core::geodesy::{Geodetic, LocalFrame, TILE_SIZE_PX, WorldPixel};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(args.get(1).map_or("sample_data/site", |s| s.as_str()));
    let out = PathBuf::from(args.get(2).map_or("site_preview.png", |s| s.as_str()));
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("truth.json"))?)?;
    let zoom: u8 = args
        .get(3)
        .and_then(|z| z.parse().ok())
        .unwrap_or(truth["tiles"]["max_zoom"].as_u64().unwrap_or(19) as u8 - 1);
    let c = &truth["centre"];
    let frame = LocalFrame::new(Geodetic::lat_lon_h(
        c["lat_deg"].as_f64().unwrap_or(0.0),
        c["lon_deg"].as_f64().unwrap_or(0.0),
        c["h_m"].as_f64().unwrap_or(0.0),
    ));
    let half = 60.0;
    let nw = frame.reverse(&Vector3::new(-half, half, 0.0));
    let se = frame.reverse(&Vector3::new(half, -half, 0.0));
    let a = WorldPixel::from_lat_lon(nw.lat_deg, nw.lon_deg, f64::from(zoom));
    let b = WorldPixel::from_lat_lon(se.lat_deg, se.lon_deg, f64::from(zoom));
    let (w, h) = ((b.x - a.x).ceil() as u32, (b.y - a.y).ceil() as u32);
    let mut tiles: HashMap<(u32, u32), Option<image::RgbImage>> = HashMap::new();
    let mut map = image::RgbImage::new(w, h);
    for py in 0..h {
        for px in 0..w {
            let (wx, wy) = (a.x + f64::from(px), a.y + f64::from(py));
            let key = ((wx / TILE_SIZE_PX) as u32, (wy / TILE_SIZE_PX) as u32);
            let tile = tiles.entry(key).or_insert_with(|| {
                let p = dir.join(format!("tiles/{zoom}/{}/{}.jpg", key.0, key.1));
                image::open(&p).ok().map(|i| i.to_rgb8())
            });
            if let Some(t) = tile {
                map.put_pixel(
                    px,
                    py,
                    *t.get_pixel((wx % TILE_SIZE_PX) as u32, (wy % TILE_SIZE_PX) as u32),
                );
            }
        }
    }
    let mut overlay = map.clone();
    for p in overlay.pixels_mut() {
        p.0 = p.0.map(|v| (f32::from(v) * 0.45) as u8);
    }
    let colours = [[255u8, 220, 40], [60, 220, 255]];
    for (k, s) in truth["sensors"]
        .as_array()
        .into_iter()
        .flatten()
        .enumerate()
    {
        let m = Matrix4::from_fn(|r, c| s["enu_from_lidar"][r][c].as_f64().unwrap_or(0.0));
        let capture = dir.join(s["capture"].as_str().unwrap_or(""));
        let mut source = open_path(&capture, &OpenOptions::default(), &mut |_| {
            ControlFlow::Continue(())
        })?;
        let cloud = source.frame(2.min(source.frame_count() - 1), &DecodeOptions::default())?;
        for i in 0..cloud.len() {
            let q = cloud.position_f64(i);
            let enu = m
                .transform_point(&nalgebra::Point3::new(q[0], q[1], q[2]))
                .coords;
            if enu.z < 0.05 {
                continue; // the road surface would hide the imagery
            }
            let g = frame.reverse(&enu);
            let wp = WorldPixel::from_lat_lon(g.lat_deg, g.lon_deg, f64::from(zoom));
            let (px, py) = ((wp.x - a.x) as i64, (wp.y - a.y) as i64);
            if px >= 0 && py >= 0 && (px as u32) < w && (py as u32) < h {
                let shade = (0.55 + 0.45 * (enu.z / 8.0).min(1.0)) as f32;
                overlay.put_pixel(
                    px as u32,
                    py as u32,
                    image::Rgb(colours[k % 2].map(|v| (f32::from(v) * shade) as u8)),
                );
            }
        }
    }
    let mut side = image::RgbImage::from_pixel(2 * w + 8, h, image::Rgb([20, 20, 20]));
    image::imageops::replace(&mut side, &map, 0, 0);
    image::imageops::replace(&mut side, &overlay, i64::from(w) + 8, 0);
    side.save(&out)?;
    println!(
        "{} ({}×{} px, zoom {zoom}, ±{half} m): orthophoto | both sensors' frame 2 above the road (NE yellow, SW cyan)",
        out.display(),
        side.width(),
        side.height()
    );
    let _ = Path::new("");
    Ok(())
}
