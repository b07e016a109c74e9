//! The KML export's altitudes: absolute at EGM96 heights where a height is known, clamped to
//! the ground where it is not (a pair without a height, a document whose heights rest on
//! nothing, an older document without `vertical` and without heights).

use nalgebra::Vector3;
use tiepoint_core::calibrate::{CalibrateOptions, GroundHeight, calibrate};
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::export::{ExportFormat, export};
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::{Geodetic, GeoidModel, LocalFrame};
use tiepoint_core::pairs::{Pair, Source};

/// Eight pairs around a sensor 4 m up at the sample site; `heights` false: map clicks.
fn pairs(heights: bool) -> Vec<Pair> {
    let frame = LocalFrame::new(Geodetic::lat_lon_h(39.5446, -119.8089, 1370.0));
    (0..8)
        .map(|i| {
            let a = f64::from(i) * 0.8;
            let r = 10.0 + 5.0 * f64::from(i);
            let p = Vector3::new(r * a.cos(), r * a.sin(), -4.0);
            let g = frame.reverse(&Vector3::new(p.x, p.y, 0.0));
            let mut pair = Pair::surveyed(format!("P{i}"), p.into(), g);
            if !heights {
                pair.h_m = None;
                pair.source = Source::Map;
            }
            pair
        })
        .collect()
}

/// (altitude mode, altitude) of every `<Point>` and line end, by placemark name.
fn placemarks(kml: &str) -> Vec<(String, String, f64)> {
    kml.split("<Placemark><name>")
        .skip(1)
        .map(|p| {
            let name = p.split('<').next().unwrap().to_string();
            let mode = p
                .split("<altitudeMode>")
                .nth(1)
                .and_then(|m| m.split('<').next())
                .unwrap()
                .to_string();
            let coords = p
                .split("<coordinates>")
                .nth(1)
                .unwrap()
                .split('<')
                .next()
                .unwrap();
            let alt: f64 = coords
                .split_whitespace()
                .next()
                .unwrap()
                .split(',')
                .nth(2)
                .unwrap()
                .parse()
                .unwrap();
            (name, mode, alt)
        })
        .collect()
}

fn kml(doc: &CalibrationDocument) -> String {
    export(doc, ExportFormat::Kml).remove(0).text
}

#[test]
fn known_heights_are_absolute_above_sea_level_and_unknown_ones_clamped() {
    // Surveyed pairs: every placemark absolute; the LiDAR at h − N.
    let with = pairs(true);
    let cal = calibrate(&with, &CalibrateOptions::new(Model::Rigid)).unwrap();
    let doc = CalibrationDocument::new(&cal, &with, "test");
    let marks = placemarks(&kml(&doc));
    assert!(
        marks.iter().all(|(_, mode, _)| mode == "absolute"),
        "{marks:?}"
    );
    let s = &doc.sensor;
    let n = GeoidModel::Egm96
        .undulation_m(s.lat_deg, s.lon_deg)
        .unwrap();
    let (_, _, alt) = marks.iter().find(|(name, ..)| name == "LiDAR").unwrap();
    assert!((alt - (s.h_m - n)).abs() < 1e-3, "{alt} vs {} − {n}", s.h_m);

    // One pair without a height (a check pair): that one is clamped, the rest stay absolute.
    let mut mixed = pairs(true);
    mixed[7].h_m = None;
    mixed[7].role = tiepoint_core::pairs::Role::Check;
    let cal = calibrate(&mixed, &CalibrateOptions::new(Model::Rigid)).unwrap();
    let marks = placemarks(&kml(&CalibrationDocument::new(&cal, &mixed, "test")));
    for (name, mode, alt) in &marks {
        let clamped = name.starts_with("P7");
        assert_eq!(mode == "clampToGround", clamped, "{name}: {mode}");
        assert!(!clamped || *alt == 0.0);
    }

    // Map clicks with no height anywhere: the heights are unknown, everything is clamped.
    let map = pairs(false);
    let options = CalibrateOptions {
        sensor_height_m: Some(4.0),
        ..CalibrateOptions::new(Model::Horizontal)
    };
    let cal = calibrate(&map, &options).unwrap();
    let doc = CalibrationDocument::new(&cal, &map, "test");
    assert!(!doc.heights_known());
    let text = kml(&doc);
    assert!(
        placemarks(&text)
            .iter()
            .all(|(_, mode, _)| mode == "clampToGround")
    );
    assert!(text.contains("rest on nothing"));
    // An older document (no `vertical`) without any height: clamped too.
    let mut old = doc.clone();
    old.vertical = None;
    assert!(
        placemarks(&kml(&old))
            .iter()
            .all(|(_, mode, _)| mode == "clampToGround")
    );

    // The same clicks with the ground's height: the LiDAR hangs 4 m above it.
    let options = CalibrateOptions {
        ground: Some(GroundHeight::Orthometric {
            h_m: 1393.5,
            geoid: GeoidModel::Egm96,
        }),
        ..options
    };
    let cal = calibrate(&map, &options).unwrap();
    let doc = CalibrationDocument::new(&cal, &map, "test");
    let marks = placemarks(&kml(&doc));
    let (_, mode, alt) = marks.iter().find(|(name, ..)| name == "LiDAR").unwrap();
    assert_eq!(mode, "absolute");
    assert!((alt - 1397.5).abs() < 0.01, "{alt}");
    // The map clicks themselves have no height: clamped.
    assert!(
        marks
            .iter()
            .filter(|(n, ..)| n.starts_with('P'))
            .all(|(_, m, _)| m == "clampToGround")
    );
}
