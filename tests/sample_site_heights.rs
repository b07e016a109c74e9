//! Issue 18 on the sample site: map clicks only (no heights, positions as the misregistered
//! orthophoto shows them), the sensor's mounting height as taped on site, and the site's
//! elevation layer (`sample_data/site/elevation`, written by the simulator from its ground):
//! the sensor's height, and the vertical error at the survey's check points.

use std::path::Path;

use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::{Geodetic, LocalFrame};
use tiepoint_core::pairs::{Pair, Role, Source, read_pairs_csv};
use tiepoint_tiles::{ElevationEncoding, ElevationSampler, ElevationSource, TileSource};
use tiepoint_workflow::elevation::ground_under_sensor;

#[test]
fn map_clicks_and_the_elevation_layer_put_the_sensor_at_its_height() {
    let site = Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site");
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(site.join("truth.json")).unwrap()).unwrap();
    let ne = &truth["sensors"][0];
    let centre = &truth["centre"];
    let frame = LocalFrame::new(Geodetic::lat_lon_h(
        centre["lat_deg"].as_f64().unwrap(),
        centre["lon_deg"].as_f64().unwrap(),
        centre["h_m"].as_f64().unwrap(),
    ));
    let shift = &truth["misregistration_enu_m"];
    let (se, sn) = (shift[0].as_f64().unwrap(), shift[1].as_f64().unwrap());
    // Every other surveyed point clicked on the orthophoto (where the imagery shows it: the
    // truth shifted by the misregistration), the rest kept as GNSS check points.
    let pairs: Vec<Pair> = read_pairs_csv(&site.join("ne_survey_pairs.csv"))
        .unwrap()
        .into_iter()
        .enumerate()
        .map(|(k, p)| {
            if k % 2 == 1 {
                return Pair {
                    role: Role::Check,
                    ..p
                };
            }
            let g = Geodetic::lat_lon_h(p.lat_deg, p.lon_deg, p.h_m.unwrap_or(0.0));
            let e = frame.forward(&g);
            let clicked = frame.reverse(&(e + nalgebra::Vector3::new(se, sn, 0.0)));
            Pair {
                lat_deg: clicked.lat_deg,
                lon_deg: clicked.lon_deg,
                h_m: None,
                sigma_h_m: None,
                sigma_v_m: None,
                source: Source::Map,
                ..p
            }
        })
        .collect();
    let layer = ElevationSampler::open(&ElevationSource {
        source: TileSource::custom(&site.join("elevation").display().to_string()),
        encoding: ElevationEncoding::Terrarium,
    })
    .unwrap();
    // NE stands on the sidewalk, 2.74 m up its pole.
    let mut options = CalibrateOptions {
        sensor_height_m: Some(2.74),
        ..CalibrateOptions::new(Model::Horizontal)
    };
    let ground = ground_under_sensor(&pairs, &options, &layer, "the site's layer").unwrap();
    options.ground = Some(ground.ground());
    let cal = calibrate(&pairs, &options).unwrap();
    let truth_h = ne["h_m"].as_f64().unwrap();
    let checks: Vec<_> = cal
        .pairs
        .iter()
        .filter(|r| pairs[r.index].role == Role::Check)
        .filter_map(|r| r.residual.u.map(|u| (u, r.residual.e.hypot(r.residual.n))))
        .collect();
    let rms = |v: &mut dyn Iterator<Item = f64>| {
        let (s, n) = v.fold((0.0, 0), |(s, n), x| (s + x * x, n + 1));
        (s / f64::from(n)).sqrt()
    };
    let v_rms = rms(&mut checks.iter().map(|c| c.0));
    let v_max = checks.iter().map(|c| c.0.abs()).fold(0.0, f64::max);
    let h_rms = rms(&mut checks.iter().map(|c| c.1));
    println!(
        "sample site, map clicks only ({} fit, {} check): ground under NE {:.3} m above sea level; sensor h {:.3} m (truth {truth_h:.3} m); check points vertical RMS {v_rms:.3} m, worst {v_max:.3} m; horizontal RMS {h_rms:.3} m",
        pairs.iter().filter(|p| p.role == Role::Fit).count(),
        checks.len(),
        ground.orthometric_m,
        cal.sensor.h_m,
    );
    // The layer is the site's own ground: the sensor's height is right to centimetres.
    assert!(
        (cal.sensor.h_m - truth_h).abs() < 0.05,
        "sensor h {} m",
        cal.sensor.h_m
    );
    // The horizontal model takes the sensor as level (NE is tilted 1.8°; issue 22 levels it):
    // at the check points, up to 60 m away, that costs up to ~1.9 m vertically.
    assert!(
        checks.len() >= 15 && v_max < 2.0,
        "vertical worst {v_max} m"
    );
}
