//! The first real job on someone else's data (issue 17), as a newcomer does it: a real
//! aerial cloud moved into a made-up sensor frame (no position, no survey) and the real
//! Autzen orthophoto as an MBTiles file, from `tests/fixtures/autzen*` (PDAL's test data;
//! the scenario and its truth come from `scripts/make_autzen_scenario.py`).

use eframe::egui;
use egui_kittest::kittest::Queryable;
use tiepoint_core::calibration::CalibrationDocument;
use tiepoint_core::geodesy::{Geodetic, geodesic_distance_m};
use tiepoint_pick::SnapMode;
use tiepoint_tiles::request_budget;

use super::*;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

/// (lidar xyz, lat, lon) of the scenario's points of `kind` ("pairing_features",
/// "check_points").
fn scenario_points(truth: &serde_json::Value, kind: &str) -> Vec<([f64; 3], f64, f64)> {
    truth[kind]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            let l = &p["lidar"];
            (
                [0, 1, 2].map(|k| l[k].as_f64().unwrap()),
                p["lat_deg"].as_f64().unwrap(),
                p["lon_deg"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// Selects all of the focused text field and types `text` over it.
fn retype(h: &mut Harness<'static, App>, label: &str, text: &str) {
    h.get_by_label(label).focus();
    h.step();
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::A);
    h.step();
    h.get_by_label(label).type_text(text);
    h.step();
}

/// With `TIEPOINT_DOC_SCREENSHOTS=DIR`, saves what the window shows as `DIR/NAME.png`: the
/// README's walk-through pictures come from this test.
fn shot(h: &mut Harness<'static, App>, name: &str) {
    let Some(dir) = std::env::var_os("TIEPOINT_DOC_SCREENSHOTS") else {
        return;
    };
    h.run_steps(2);
    let image = h.render().expect("a rendered frame");
    let path = Path::new(&dir).join(format!("{name}.png"));
    image
        .save(&path)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
}

/// The Autzen scenario copied into a folder of its own, as a newcomer has it: the cloud, the
/// orthophoto's MBTiles file, and the scenario's truth.
fn autzen_job() -> (tempfile::TempDir, PathBuf, PathBuf, serde_json::Value) {
    let work = tempfile::tempdir().unwrap();
    let cloud = work.path().join("autzen_sensor.las");
    std::fs::copy(fixtures().join("autzen_sensor/cloud.las"), &cloud).unwrap();
    let mbtiles = work.path().join("autzen.mbtiles");
    std::fs::copy(
        fixtures().join("autzen/autzen_ortho_z14-18.mbtiles"),
        &mbtiles,
    )
    .unwrap();
    let truth: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(fixtures().join("autzen_sensor/truth.json")).unwrap(),
    )
    .unwrap();
    (work, cloud, mbtiles, truth)
}

#[test]
fn a_newcomer_calibrates_a_cloud_with_no_position_on_a_real_orthophoto() {
    crate::gui::file_chooser::use_builtin_only();
    let (work, cloud, mbtiles, truth) = autzen_job();
    let Some(mut h) = harness(Start::Capture(cloud)) else {
        return;
    };
    // A cloud without a position: the map shows the world, and the cloud opens in its own
    // colours (it has RGB and no intensity).
    assert!(h.state().map_view.camera.zoom < 4.0);
    assert_eq!(h.state().view.style.mode, tiepoint_render::ColourMode::Rgb);
    shot(&mut h, "1_cloud_opened");

    // The orthophoto as the basemap, typed into the Other source dialog while the map shows
    // the world: the view lands on the file's area, and asks for no more tiles than the
    // screen holds (it used to ask for every zoom-14 tile of the Earth).
    click_label(&mut h, "Other source…");
    // A file that is no basemap (the cloud itself) is refused in the dialog, which stays
    // open, and the map keeps its source.
    let before = h.state().map_view.source().cloned();
    let cloud_path = work.path().join("autzen_sensor.las").display().to_string();
    retype(&mut h, "basemap source", &cloud_path);
    click_label(&mut h, "Use");
    assert_eq!(h.state().map_view.source().cloned(), before);
    assert!(h.state().map_view.source_dialog.open);
    assert!(
        h.query_by_label_contains("is a file, but not an .mbtiles file")
            .is_some(),
        "no sentence for a file that is not a basemap"
    );
    retype(&mut h, "basemap source", &mbtiles.display().to_string());
    click_label(&mut h, "Use");
    assert!(!h.state().map_view.source_dialog.open);
    let budget = request_budget(h.state().map_view.camera.size);
    for _ in 0..20 {
        h.step();
        let (_, bytes, tracked) = h.state().map_view.tile_counts();
        assert!(
            tracked <= budget,
            "{tracked} tiles asked for, budget {budget}"
        );
        assert!(bytes <= crate::gui::map_view::MAX_TILE_BYTES);
        std::thread::sleep(Duration::from_millis(5));
    }
    let extent = h.state().map_view.extent().expect("the file's bounds");
    let (lat, lon) = h.state().map_view.camera.centre_lat_lon();
    assert!(extent.contains(lat, lon), "the map looks at {lat}, {lon}");
    assert!(h.state().map_view.camera.zoom >= 15.0);
    wait(&mut h, "the orthophoto's tiles", |app| {
        app.map_view.tile_counts().0 > 0 && app.map_view.tiles_loading() == 0
    });
    shot(&mut h, "2_basemap_chosen");

    // Go to the sensor's crossing, typed as a surveyor writes it (Ctrl+G).
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::G);
    h.step();
    retype(&mut h, "place to go to", "44°03'23.4\"N 123°04'09.0\"W");
    h.key_press(egui::Key::Enter);
    h.step_settled();
    let (lat, lon) = h.state().map_view.camera.centre_lat_lon();
    assert!(
        (lat - 44.0565).abs() < 1e-4 && (lon + 123.069_17).abs() < 1e-4,
        "went to {lat}, {lon}"
    );

    // Map clicks carry no heights: the horizontal model. Picks snap to the clicked point
    // (the features are roof tops and tree crowns, not poles).
    click_first(&mut h, "horizontal");
    // Without heights the fit asks for the sensor's height above the ground: 6 m on its pole.
    retype(&mut h, "sensor height above ground", "6");
    h.key_press(egui::Key::Enter);
    h.step_settled();
    assert_eq!(h.state().project().sensors[0].sensor_height_m, Some(6.0));
    // And the ground's height above sea level, first as a rough spot height off a map (the
    // elevation layer replaces it once the pairs place the sensor).
    retype(&mut h, "ground height above sea level", "150");
    h.key_press(egui::Key::Enter);
    h.step_settled();
    assert_eq!(
        h.state().project().sensors[0].ground_orthometric_m,
        Some(150.0)
    );
    h.state_mut().view.snap_mode = SnapMode::Nearest;
    let features = scenario_points(&truth, "pairing_features");
    for (k, (lidar, lat, lon)) in features.iter().enumerate() {
        // In the 3-D view: bring the feature into view and click it.
        h.state_mut().session.pairing.clear();
        h.state_mut().view.focus_lidar(*lidar);
        h.step_settled();
        let at = h.state().view.screen_of_lidar(*lidar).expect("on screen");
        click_at(&mut h, at);
        let picked = h
            .state()
            .session
            .pairing
            .cloud()
            .unwrap_or_else(|| panic!("feature {k}: no pick ({:?})", h.state().status));
        let off = (0..3)
            .map(|i| (picked[i] - lidar[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        assert!(off < 0.01, "feature {k}: picked {off:.3} m from it");
        // On the map: pan to it (as a drag would) and click it.
        h.state_mut().map_view.centre_on(*lat, *lon);
        h.step();
        let at = h.state().map_view.screen_of(*lat, *lon).unwrap();
        click_at(&mut h, at);
        assert!(h.state().session.pairing.is_complete(), "feature {k}");
        let zoom = h.state().map_view.camera.zoom;
        click_label(&mut h, "Add pair from the two clicks");
        assert_eq!(h.state().pairs().len(), k + 1);
        // Adding a pair does not move the map the user looks at.
        assert_eq!(
            h.state().map_view.camera.zoom,
            zoom,
            "pair {k} moved the map"
        );
    }
    let cal = h.state().session.fit().clone().expect("a fit");
    h.state_mut().session.select(Some(0));
    shot(&mut h, "3_eight_pairs");
    eprintln!(
        "newcomer: {} pairs, RMSE horizontal {:.3} m, sensor {:.7}, {:.7}, heading {:.2}°",
        cal.pairs.len(),
        cal.rmse.horizontal,
        cal.sensor.lat_deg,
        cal.sensor.lon_deg,
        cal.sensor.heading_deg
    );

    // Selecting a pair moves the 3-D view's target to it, at the same distance (it used to
    // jump to a close-up).
    let distance = h.state().view.camera.distance_m;
    click_first(&mut h, "M3");
    let target = h.state().view.camera.target;
    let o = h.state().view.packed().unwrap().origin;
    let m3 = features[2].0;
    let off = ((target.x + o[0] - m3[0]).powi(2) + (target.y + o[1] - m3[1]).powi(2)).sqrt();
    assert!(off < 0.01, "the view's target is {off:.2} m from M3");
    assert_eq!(h.state().view.camera.distance_m, distance);

    // Zoom to the pairs: all of them in view.
    click_label(&mut h, "Map");
    click_label(&mut h, "Zoom to the pairs");
    for (_, lat, lon) in &features {
        let p = h.state().map_view.screen_of(*lat, *lon).unwrap();
        assert!(
            h.state().map_view.rect().unwrap().contains(p),
            "{lat}, {lon} out of view"
        );
    }
    shot(&mut h, "3_eight_pairs");

    // The ground under the sensor from an elevation layer made from the cloud's real LiDAR
    // ground (Terrarium tiles): Map > Elevation layer…, then Ground: from layer (a worker).
    click_label(&mut h, "Map");
    click_label(&mut h, "Elevation layer…");
    assert!(h.state().map_view.elevation_dialog.open);
    let layer = fixtures().join("autzen_elevation");
    // Opened by a menu command at the end of a frame: its first frame is egui's sizing pass.
    h.step_settled();
    retype(&mut h, "elevation source", &layer.display().to_string());
    click_label(&mut h, "Use");
    assert!(!h.state().map_view.elevation_dialog.open);
    assert!(
        h.state().project().elevation.is_some(),
        "{:?}",
        h.state().status
    );
    click_label(&mut h, "from layer");
    wait(&mut h, "the ground from the layer", |app| {
        app.ground_job.is_none()
    });
    h.step_settled();
    let base = &truth["pole_base"];
    let ground_asl = tiepoint_core::geodesy::GeoidModel::Egm96
        .orthometric_m(
            base["lat_deg"].as_f64().unwrap(),
            base["lon_deg"].as_f64().unwrap(),
            base["h_m"].as_f64().unwrap(),
        )
        .unwrap();
    let ground = h.state().project().sensors[0].ground_orthometric_m.unwrap();
    eprintln!(
        "newcomer: ground from the elevation layer {ground:.2} m (pole base {ground_asl:.2} m above sea level)"
    );
    assert!(
        (ground - ground_asl).abs() < 0.5,
        "{ground} m, status {:?}",
        h.state().status
    );

    // Export the calibration (Ctrl+E, Save as…) through the built-in file dialog: no
    // desktop portal, no zenity, a project never saved.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::E);
    h.step_settled();
    wait(&mut h, "the export's preview", |app| app.export.open);
    click_label(&mut h, "Save as…");
    assert!(
        h.state().export.choosing(),
        "no file dialog: {:?}",
        h.state().export.status_line()
    );
    // The built-in dialog shows once its first folder is listed (a frame or two).
    for _ in 0..100 {
        if h.query_by_label("folder").is_some() {
            break;
        }
        h.step();
        std::thread::sleep(Duration::from_millis(5));
    }
    let out_dir = work.path().join("calibrations");
    std::fs::create_dir(&out_dir).unwrap();
    retype(&mut h, "folder", &out_dir.display().to_string());
    h.key_press(egui::Key::Enter);
    h.run_steps(3);
    shot(&mut h, "4_export_dialog");
    let name = h
        .get_by_label("file name")
        .accesskit_node()
        .value()
        .unwrap_or_default()
        .to_string();
    // Named after its sensor (the cloud), so another sensor's export never replaces it.
    assert_eq!(name, "autzen_sensor_calibration.json");
    click_label(&mut h, "Save");
    let written = out_dir.join("autzen_sensor_calibration.json");
    let doc = CalibrationDocument::load(&written)
        .unwrap_or_else(|e| panic!("{}: {e}", written.display()));
    assert_eq!(doc.sensor_name.as_deref(), Some("autzen_sensor"));

    // The sensor's height from the typed ground and mounting height: within 1 m of the truth
    // (the typed ground is rounded to 1 cm; the rest is the level sensor's assumption).
    let truth_h = truth["sensor"]["h_m"].as_f64().unwrap();
    eprintln!(
        "newcomer: sensor h {:.3} m (truth {truth_h:.3} m), heights from {:?}",
        doc.sensor.h_m,
        doc.vertical.as_ref().map(|v| v.source.as_str())
    );
    assert!(
        (doc.sensor.h_m - truth_h).abs() < 1.0,
        "sensor h {} m",
        doc.sensor.h_m
    );
    assert_eq!(doc.vertical.as_ref().unwrap().source, "ground");
    assert!(
        doc.warnings.iter().all(|w| !w.contains("h = 0 m")),
        "{:?}",
        doc.warnings
    );

    // A LAS file's points are in the file's own axes, not a Velodyne's.
    assert_eq!(
        doc.lidar_frame,
        tiepoint_core::calibration::LidarFrame::Cloud
    );

    // The exported calibration maps the scenario's check points to within 1.5 m of where
    // they are (the horizontal model takes the sensor as level; it is tilted 1.7°).
    let m = nalgebra::Matrix4::from_fn(|r, c| doc.ecef_from_lidar[r][c]);
    let mut worst: f64 = 0.0;
    for (lidar, lat, lon) in scenario_points(&truth, "check_points") {
        let e = m.transform_point(&nalgebra::Point3::from(lidar));
        let g = Geodetic::from_ecef(&e.coords);
        let d = geodesic_distance_m(g.lat_deg, g.lon_deg, lat, lon);
        worst = worst.max(d);
    }
    eprintln!("newcomer: check points within {worst:.3} m horizontally");
    assert!(
        worst < 1.5,
        "a check point lands {worst:.2} m from its truth"
    );
}

/// Issue 36: the map-only job done for the user — the cloud and the orthophoto, the place
/// known to ~35 m (Go to), the ground's height and the mounting height typed, *Align to the
/// map*, accept, export: the check points (the cloud's real returns within 250 m) within the
/// issue's figures, with no clicked pair at all.
#[test]
fn the_map_only_job_is_aligned_for_the_user_with_go_to_align_and_accept() {
    #[path = "../../benches/common/align_cases.rs"]
    #[allow(dead_code)]
    mod align_cases;
    crate::gui::file_chooser::use_builtin_only();
    let (work, cloud, mbtiles, truth) = autzen_job();
    let Some(mut h) = harness(Start::Capture(cloud)) else {
        return;
    };
    click_label(&mut h, "Other source…");
    retype(&mut h, "basemap source", &mbtiles.display().to_string());
    click_label(&mut h, "Use");
    wait(&mut h, "the orthophoto's tiles", |app| {
        app.map_view.tile_counts().0 > 0 && app.map_view.tiles_loading() == 0
    });
    // Go to where the user thinks the sensor is: 35 m from it.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::G);
    h.step();
    retype(&mut h, "place to go to", "44.0567, -123.0688");
    h.key_press(egui::Key::Enter);
    h.step_settled();
    click_first(&mut h, "horizontal");
    retype(&mut h, "sensor height above ground", "6");
    h.key_press(egui::Key::Enter);
    h.step_settled();
    let base = &truth["pole_base"];
    let ground_asl = tiepoint_core::geodesy::GeoidModel::Egm96
        .orthometric_m(
            base["lat_deg"].as_f64().unwrap(),
            base["lon_deg"].as_f64().unwrap(),
            base["h_m"].as_f64().unwrap(),
        )
        .unwrap();
    retype(
        &mut h,
        "ground height above sea level",
        &format!("{ground_asl:.2}"),
    );
    h.key_press(egui::Key::Enter);
    h.step_settled();

    click_label(&mut h, "align to the map");
    wait(&mut h, "the alignment", |app| {
        app.map_align.proposal.is_some() || !app.map_align.busy()
    });
    assert!(
        h.state().map_align.proposal.is_some(),
        "{:?}",
        h.state().status
    );
    // Offered, not imposed: the image pairs show in both views (amber, "I1?") before
    // Accept, and are not pairs yet.
    let proposed = |app: &App| {
        app.map_markers()
            .iter()
            .filter(|m| matches!(m.id, crate::gui::map_view::MarkerId::Proposed(_)))
            .count()
    };
    assert_eq!(proposed(h.state()), 12);
    assert!(h.state().markers().iter().any(|m| m.label == "I1?"));
    assert!(h.state().pairs().is_empty());
    shot(&mut h, "5_aligned_to_the_map");
    click_label(&mut h, "accept the alignment");
    h.step_settled();
    assert_eq!(proposed(h.state()), 0);
    assert_eq!(h.state().pairs().len(), 12);
    assert!(
        h.state()
            .pairs()
            .iter()
            .all(|p| p.source == tiepoint_core::pairs::Source::Image)
    );
    // One undo step takes them all back.
    assert!(h.state_mut().session.undo().is_some());
    h.step_settled();
    assert_eq!(h.state().pairs().len(), 0);
    assert!(h.state_mut().session.redo().is_some());
    h.step_settled();
    let doc = h
        .state()
        .session
        .document()
        .expect("a fit of the image pairs");
    let case = align_cases::autzen_cases().remove(0);
    let s = case.score(&doc);
    eprintln!(
        "map-only job in the window: check points {:.3} m median, {:.3} m p95 horizontally, {:.3} m vertically, yaw {:.3}°, tilt {:.3}°",
        s.horizontal_median_m,
        s.horizontal_p95_m,
        s.vertical_median_m,
        s.yaw_err_deg,
        s.tilt_err_deg
    );
    assert!(s.horizontal_median_m <= 1.0 && s.horizontal_p95_m <= 2.0);
    assert!(s.vertical_median_m <= 0.5);
    assert!(s.tilt_err_deg <= 0.3);

    // Export the calibration (Ctrl+E, Save as…, the built-in dialog).
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::E);
    h.step_settled();
    wait(&mut h, "the export's preview", |app| app.export.open);
    click_label(&mut h, "Save as…");
    for _ in 0..100 {
        if h.query_by_label("folder").is_some() {
            break;
        }
        h.step();
        std::thread::sleep(Duration::from_millis(5));
    }
    let out_dir = work.path().join("calibrations");
    std::fs::create_dir(&out_dir).unwrap();
    retype(&mut h, "folder", &out_dir.display().to_string());
    h.key_press(egui::Key::Enter);
    h.run_steps(3);
    click_label(&mut h, "Save");
    let written = out_dir.join("autzen_sensor_calibration.json");
    let exported = CalibrationDocument::load(&written)
        .unwrap_or_else(|e| panic!("{}: {e}", written.display()));
    assert_eq!(exported.sensor_name.as_deref(), Some("autzen_sensor"));
    assert!(
        exported
            .pairs
            .iter()
            .all(|p| p.source == tiepoint_core::pairs::Source::Image)
    );
}

/// Issue 37, item 9: Go to… kept the last text with the cursor after it, so the next place
/// typed was appended ("44.0505, -123.071544.0583, -123.0686": too many commas).
#[test]
fn go_to_a_second_place_replaces_the_first_one_typed() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    for (text, lat, lon) in [
        ("44.0505, -123.0715", 44.0505, -123.0715),
        ("44.0583, -123.0686", 44.0583, -123.0686),
    ] {
        h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::G);
        h.step();
        h.step();
        h.get_by_label("place to go to").type_text(text);
        h.step();
        h.key_press(egui::Key::Enter);
        h.step_settled();
        assert!(!h.state().go_to.open, "Go to refused {text}");
        let (at_lat, at_lon) = h.state().map_view.camera.centre_lat_lon();
        assert!(
            (at_lat - lat).abs() < 1e-6 && (at_lon - lon).abs() < 1e-6,
            "typed {text}, went to {at_lat}, {at_lon}"
        );
    }
}

/// Issue 37, item 13: a basemap server that cannot be reached (a machine without internet
/// at start-up on OpenStreetMap) filled the map with a long error per tile; it is one line
/// that says so and how to choose another.
#[test]
fn an_unreachable_basemap_is_one_line_that_says_what_to_do() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    // A port nobody listens on: every tile request is refused at once.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    click_label(&mut h, "Other source…");
    retype(
        &mut h,
        "basemap source",
        &format!("http://127.0.0.1:{port}/{{z}}/{{x}}/{{y}}.png"),
    );
    click_label(&mut h, "Use");
    wait(&mut h, "the tiles to fail", |app| {
        app.map_view.offline.is_some()
    });
    let line = h.state().map_view.offline.clone().unwrap();
    assert!(
        line.contains("cannot be reached") && line.contains("Other source"),
        "{line}"
    );
}

/// Issue 37, item 11: the first Ctrl+S on the bundled sample site offered its own folder
/// (`sample_data/site/project.json`), and *Save as* always proposed `project.json`.
#[test]
fn the_first_save_of_the_sample_site_offers_a_folder_of_the_users_and_a_real_name() {
    crate::gui::file_chooser::use_builtin_only();
    let bundled = crate::sample_site::find().expect("the sample site");
    let Some(mut h) = harness(Start::Sample(bundled.clone())) else {
        return;
    };
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::S);
    h.step();
    assert!(h.state().asking.is_some(), "Ctrl+S asks where to save");
    for _ in 0..100 {
        if h.query_by_label("folder").is_some() {
            break;
        }
        h.step();
        std::thread::sleep(Duration::from_millis(5));
    }
    let value = |h: &Harness<'static, App>, label: &str| {
        h.get_by_label(label)
            .accesskit_node()
            .value()
            .unwrap_or_default()
            .to_string()
    };
    let folder = std::path::PathBuf::from(value(&h, "folder"));
    assert_ne!(
        folder.canonicalize().ok(),
        bundled.canonicalize().ok(),
        "the sample site's own folder was offered"
    );
    let name = value(&h, "file name");
    assert!(name.ends_with(".json") && name != "project.json", "{name}");
}
