//! Trust in every pick and every number: a surveyed height survives unticking, the panel
//! speaks in sentences, the window and the exported document carry one list of warnings,
//! and what people click stays where it is.

use eframe::egui;
use egui_kittest::kittest::Queryable;
use tiepoint_core::calibrate::FitWarning;
use tiepoint_core::pairs::Role;

use super::*;

/// Every warning the exported document carries is on the panel, word for word, and the
/// panel shows no warning the document lacks.
fn panel_and_document_agree(h: &Harness<'static, App>) {
    let doc = h.state().session.document().expect("a document");
    for w in &doc.warnings {
        assert!(
            h.query_by_label(&format!("Warning: {w}.")).is_some(),
            "the document warns '{w}' but the panel does not"
        );
    }
    let shown = h.query_all_by_label_contains("Warning: ").count();
    assert_eq!(shown, doc.warnings.len(), "{:?}", doc.warnings);
}

#[test]
fn unticking_a_surveyed_height_keeps_it_and_the_fit() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let i = 0;
    let (id, height) = {
        let p = &h.state().session.pairs()[i];
        (p.id.clone(), p.h_m.expect("a surveyed height"))
    };
    let before = h.state().session.fit().clone().expect("a fit");
    h.state_mut().session.select(Some(i));
    h.step_settled();
    // The editor's grid sizes itself over its first frames.
    h.run_steps_settled(3);
    let tick = format!("use the height of {id}");
    h.get_by_label(&tick).click();
    h.step_settled();
    h.step_settled();
    let p = h.state().session.pairs()[i].clone();
    assert_eq!(
        (p.h_m, p.held_h_m),
        (None, Some(height)),
        "the value is kept"
    );
    assert_eq!(p.role, Role::Fit, "the user's role is not rewritten");
    let fit = h.state().session.fit().clone().expect("the fit stays");
    assert!(
        fit.warnings.iter().any(
            |w| matches!(w, FitWarning::HeightlessChecked { ids, .. } if ids == std::slice::from_ref(&id))
        ),
        "{:?}",
        fit.warnings
    );
    assert!(
        h.query_by_label_contains(&format!("{height:.4} m (not used)"))
            .is_some(),
        "the kept height shows, greyed"
    );
    let doc = h.state().session.document().unwrap();
    assert_eq!(
        doc.pairs[i].role,
        Role::Check,
        "the document says what the fit did"
    );
    panel_and_document_agree(&h);

    // Ticked again: the surveyed value, not 0 m, and the fit as it was.
    h.get_by_label(&tick).click();
    h.step_settled();
    h.step_settled();
    let p = &h.state().session.pairs()[i];
    assert_eq!((p.h_m, p.held_h_m), (Some(height), None));
    let after = h.state().session.fit().clone().unwrap();
    assert_eq!(after.ecef_from_lidar, before.ecef_from_lidar);
    assert_eq!(after.warnings, before.warnings);
    // Undo walks back through both steps.
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Z);
    h.step_settled();
    assert_eq!(h.state().session.pairs()[i].held_h_m, Some(height));
}

#[test]
fn a_map_pair_given_a_height_starts_at_the_fits_prediction() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let i = 1;
    let (id, height) = {
        let p = &h.state().session.pairs()[i];
        (p.id.clone(), p.h_m.unwrap())
    };
    // A pair without any height (as a basemap click has).
    h.state_mut().session.edit("drop height", |p| {
        p.sensors[0].pairs[i].h_m = None;
    });
    h.state_mut().session.select(Some(i));
    h.run_steps_settled(3);
    h.get_by_label(&format!("use the height of {id}")).click();
    h.step_settled();
    h.step_settled();
    let got = h.state().session.pairs()[i].h_m.expect("a height");
    // The fit of the other pairs predicts the surveyed height to centimetres; 0 m would be
    // 1,370 m off.
    assert!((got - height).abs() < 0.2, "{got} vs {height}");
}

#[test]
fn check_pairs_and_a_misclick_read_as_sentences_in_the_panel_and_the_document() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    // Pairs enough to judge outliers, one of them a check pair and one mis-clicked by 3 m.
    let survey = tiepoint_core::pairs::read_pairs_csv(
        &Path::new(env!("CARGO_MANIFEST_DIR")).join("sample_data/site/ne_survey_pairs.csv"),
    )
    .unwrap();
    h.state_mut().session.edit("more pairs", |p| {
        let have: Vec<String> = p.sensors[0].pairs.iter().map(|q| q.id.clone()).collect();
        p.sensors[0].pairs.extend(
            survey
                .iter()
                .filter(|q| !have.contains(&q.id))
                .take(8)
                .cloned(),
        );
        p.sensors[0].pairs[1].role = Role::Check;
        let l = p.sensors[0].pairs[3].point_in_lidar.as_mut().unwrap();
        l[0] += 3.0;
    });
    h.step_settled();
    h.step_settled();
    let fit = h.state().session.fit().clone().unwrap();
    assert!(fit.check.is_some());
    assert!(
        h.query_by_label_contains("CheckStats").is_none()
            && h.query_by_label_contains("Rmse {").is_none(),
        "no debug text"
    );
    let c = fit.check.unwrap();
    let line = crate::gui::panels::fit_summary::check_line(&c);
    assert!(
        line.starts_with("Check pairs (1): RMSE horizontal "),
        "{line}"
    );
    assert!(h.query_by_label(&line).is_some(), "{line}");
    let doc = h.state().session.document().unwrap();
    assert!(
        doc.warnings
            .iter()
            .any(|w| w.contains("possible mis-click")),
        "{:?}",
        doc.warnings
    );
    panel_and_document_agree(&h);
}

/// What people click stays where it is: a message coming and going, a fit arriving with a
/// warning more, another snap mode or colouring move neither the survey list nor the 3-D
/// view.
#[test]
fn what_people_click_stays_in_place() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    open_tab(&mut h, "Survey");
    let places = |h: &Harness<'static, App>| {
        (
            h.get_by_label("pair F23").rect(),
            h.get_by_label("filter the survey").rect(),
            h.state().view.last_rect().expect("the 3-D view was drawn"),
        )
    };
    let before = places(&h);
    let long = "A long message that wraps over many lines of the panel. ".repeat(12);
    for status in [Some(Ok("Short.".to_string())), Some(Err(long)), None] {
        h.state_mut().status = status.clone();
        h.run_steps_settled(2);
        assert_eq!(places(&h), before, "moved with the message {status:?}");
    }
    // A fit arriving with a mis-click warning (and the fitting note while it is pending).
    h.state_mut().session.edit("misclick", |p| {
        p.sensors[0].pairs[3].point_in_lidar.as_mut().unwrap()[0] += 3.0;
    });
    h.run_steps_settled(3);
    assert_eq!(places(&h), before, "moved with the new fit");
    for mode in super::super::point_view::SNAP_MODES {
        h.state_mut().view.snap_mode = mode;
        h.run_steps_settled(2);
        assert_eq!(places(&h), before, "moved with the snap mode {mode:?}");
    }
    for mode in tiepoint_render::colour::ColourMode::ALL {
        h.state_mut().view.style.mode = mode;
        h.run_steps_settled(2);
        assert_eq!(
            places(&h).2,
            before.2,
            "the view moved with colour {mode:?}"
        );
    }
}

/// The survey tab: a filter by id or label, sorting by distance from the sensor, and an
/// id that shows the point in both views (where the fit predicts it in the cloud).
#[test]
fn the_survey_list_filters_sorts_and_shows_a_point() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    open_tab(&mut h, "Survey");
    let listed = |h: &Harness<'static, App>| -> Vec<String> {
        h.query_all_by_label_contains("show F")
            .filter_map(|n| n.accesskit_node().label())
            .map(|l| l.trim_start_matches("show ").to_string())
            .collect()
    };
    let all = listed(&h);
    assert_eq!(all.len(), h.state().session.project().survey.len());
    h.get_by_label("filter the survey").focus();
    h.step();
    h.get_by_label("filter the survey").type_text("sign post");
    h.run_steps_settled(2);
    let signs = listed(&h);
    assert_eq!(signs.len(), 8, "{signs:?}");
    h.state_mut().survey_list.filter = "F2".into();
    h.run_steps_settled(2);
    assert!(listed(&h).iter().all(|id| id.starts_with("F2")));
    h.state_mut().survey_list.filter.clear();
    h.state_mut().survey_list.sort = super::super::panels::survey_list::SurveySort::Distance;
    h.run_steps_settled(2);
    let by_distance = listed(&h);
    // F48 (cabinet NE corner) stands under the NE sensor's pole.
    assert_eq!(
        by_distance.first().map(String::as_str),
        Some("F48"),
        "{by_distance:?}"
    );
    // An unpaired point: the map centres on it, the 3-D view on its predicted position.
    h.get_by_label("show F23").click_accesskit();
    h.run_steps_settled(2);
    let predicted = lidar_of(h.state(), "F23");
    let target = h.state().view.camera.target;
    let o = h.state().view.lidar_origin();
    let off = ((target.x + o[0] - predicted[0]).powi(2) + (target.y + o[1] - predicted[1]).powi(2))
        .sqrt();
    assert!(off < 0.01, "view centred {off:.3} m from F23's prediction");
    let (lat, lon) = h.state().map_view.camera.centre_lat_lon();
    let s = h
        .state()
        .session
        .project()
        .survey
        .iter()
        .find(|s| s.id == "F23")
        .unwrap()
        .clone();
    assert!((lat - s.lat_deg).abs() < 1e-7 && (lon - s.lon_deg).abs() < 1e-7);
    assert!(
        h.state().markers().iter().any(|m| m.label == "F23?"),
        "its predicted position is marked in the 3-D view"
    );
}

/// Esc closes the F1 list and About as it closes the other dialogs; Ctrl+R writes the
/// quality report (also the Guidance tab's button), which names the pairs by their hash.
#[test]
fn esc_closes_the_help_and_ctrl_r_writes_the_report() {
    let (dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    h.key_press(egui::Key::F1);
    h.run_steps_settled(2);
    assert!(h.state().help.shortcuts_open);
    h.key_press(egui::Key::Escape);
    h.run_steps_settled(2);
    assert!(!h.state().help.shortcuts_open, "Esc closes the F1 list");
    assert!(
        h.query_by_label("focus on the point under the cursor")
            .is_none()
    );
    h.state_mut().help.about_open = true;
    h.run_steps_settled(1);
    h.key_press(egui::Key::Escape);
    h.run_steps_settled(2);
    assert!(!h.state().help.about_open, "Esc closes About");

    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::R);
    h.step();
    wait(&mut h, "the report", |app| app.report.is_none());
    let html = std::fs::read_to_string(dir.path().join("exports/ne_report.html")).unwrap();
    // Its input is written beside it, named by its SHA-256, and reads back as the pairs.
    let csv = dir.path().join("exports/ne_report_pairs.csv");
    let hash = tiepoint_core::report::sha256_hex(&std::fs::read(&csv).unwrap());
    assert!(
        html.contains(&hash),
        "the report names its pairs file by its SHA-256"
    );
    assert!(html.contains("exports/ne_report_pairs.csv"));
    assert_eq!(
        tiepoint_core::pairs::read_pairs_csv(&csv).unwrap(),
        h.state().session.pairs()
    );
    assert!(
        !html.contains("<td class=\"l\"><code>—</code>"),
        "no placeholder hash"
    );
    // The same from the Guidance tab.
    std::fs::remove_file(dir.path().join("exports/ne_report.html")).unwrap();
    open_tab(&mut h, "Guidance");
    click_label(&mut h, "Write the quality report (Ctrl+R)");
    wait(&mut h, "the report", |app| app.report.is_none());
    assert!(dir.path().join("exports/ne_report.html").is_file());
}

/// Ctrl shortcuts and Esc work whatever has the keyboard (issue 17, item 7): with a number
/// field of the pair editor being typed into, Ctrl+3 changes the layout, Ctrl+E opens the
/// export dialog, and Esc closes it.
#[test]
fn window_shortcuts_work_while_a_number_field_is_typed_into() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let id = h.state().session.pairs()[0].id.clone();
    h.state_mut().session.select(Some(0));
    h.run_steps_settled(3);
    // A click (no drag) on a number puts it into text editing.
    h.get_by_label(&format!("height of {id}")).click();
    h.run_steps_settled(2);
    assert!(
        h.ctx.egui_wants_keyboard_input(),
        "the height field takes the keys"
    );
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Num3);
    h.run_steps_settled(2);
    assert_eq!(
        h.state().layout,
        crate::gui::Layout::Map,
        "Ctrl+3 while typing"
    );
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::Num1);
    h.run_steps_settled(2);
    assert_eq!(
        h.state().layout,
        crate::gui::Layout::Both,
        "Ctrl+1 while typing"
    );
    h.get_by_label(&format!("height of {id}")).click();
    h.run_steps_settled(2);
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::E);
    h.run_steps_settled(3);
    assert!(h.state().export.open, "Ctrl+E while typing");
    h.key_press(egui::Key::Escape);
    h.run_steps_settled(2);
    assert!(!h.state().export.open, "Esc closes the export dialog");
}

/// Typing a point size in metres gives the size typed, not the range's minimum (it gave
/// 0.005 on the first try: the first "0" was clamped while typing).
#[test]
fn a_point_size_typed_in_metres_is_the_size_typed() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    h.get_by_label("in metres").click();
    h.run_steps_settled(2);
    assert!(h.state().view.style.size_in_metres);
    // A click (no drag) puts the number into text editing, all of it selected.
    h.get_by_label("point size").click();
    h.run_steps_settled(2);
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::A);
    // One key a frame, as a person types.
    for c in ["0", ".", "1", "2"] {
        h.get_by_label("point size").type_text(c);
        h.run_steps_settled(1);
    }
    h.key_press(egui::Key::Enter);
    h.run_steps_settled(2);
    let size = h.state().view.style.size;
    assert!((size - 0.12).abs() < 1e-6, "size {size}");
}

/// Choosing imagery whose terms are not accepted keeps the map's source and says why,
/// above the map (the sentence was lost when the map's error line moved into the map).
#[test]
fn imagery_with_terms_not_accepted_says_so_and_keeps_the_map() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let before = h.state().map_view.source().cloned();
    h.get_by_label("map source").click();
    h.run_steps_settled(2);
    h.get_by_label("Esri World Imagery (online)").click();
    h.run_steps_settled(2);
    assert_eq!(h.state().map_view.source().cloned(), before);
    assert!(
        h.query_by_label_contains("Tick \u{201c}accept imagery terms\u{201d}")
            .is_some(),
        "no sentence about the terms"
    );
}

/// A height typed above sea level in the pair editor (issue 18): *a.s.l.* shows the pair's
/// height above the EGM96 geoid, and a height typed there is kept as the ellipsoidal one it
/// is (typed + N).
#[test]
fn a_pair_height_is_shown_and_typed_above_sea_level() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let p = h.state().session.pairs()[0].clone();
    let n = tiepoint_core::geodesy::GeoidModel::Egm96
        .undulation_m(p.lat_deg, p.lon_deg)
        .unwrap();
    h.state_mut().session.select(Some(0));
    h.run_steps_settled(3);
    h.get_by_label("a.s.l.").click();
    h.run_steps_settled(2);
    let field = format!("height of {}", p.id);
    let shown = h
        .get_by_label(&field)
        .accesskit_node()
        .value()
        .unwrap_or_default()
        .to_string();
    let shown: f64 = shown
        .trim_end_matches(" m a.s.l.")
        .trim()
        .parse()
        .unwrap_or(f64::NAN);
    assert!(
        (shown - (p.h_m.unwrap() - n)).abs() < 1e-3,
        "shown {shown}, h {:?}, N {n}",
        p.h_m
    );
    // Type 1400 m above sea level.
    h.get_by_label(&field).click();
    h.run_steps_settled(2);
    h.key_press_modifiers(egui::Modifiers::COMMAND, egui::Key::A);
    for c in ["1", "4", "0", "0"] {
        h.get_by_label(&field).type_text(c);
        h.run_steps_settled(1);
    }
    h.key_press(egui::Key::Enter);
    h.run_steps_settled(3);
    let now = h.state().session.pairs()[0].h_m.unwrap();
    assert!(
        (now - (1400.0 + n)).abs() < 1e-9,
        "kept {now} m, want {} m",
        1400.0 + n
    );
}

/// A pair's height from the site's elevation layer (issue 18): the ground at its reference,
/// ellipsoidal through EGM96, weighted by the layer's σ. On the sample site the layer is the
/// simulator's own ground, so a sign post's foot gets its surveyed height back.
#[test]
fn a_pair_takes_the_grounds_height_from_the_elevation_layer() {
    let (dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    let layer = tiepoint_tiles::ElevationSource {
        source: tiepoint_tiles::TileSource::custom(
            &dir.path().join("elevation").display().to_string(),
        ),
        encoding: tiepoint_tiles::ElevationEncoding::Terrarium,
    };
    h.state_mut()
        .commands
        .push(crate::gui::commands::Command::SetElevation(Some(layer)));
    h.run_steps_settled(2);
    let i = h
        .state()
        .session
        .pairs()
        .iter()
        .position(|p| p.label.starts_with("sign post"))
        .expect("a sign post among the starter pairs");
    let surveyed = h.state().session.pairs()[i].h_m.unwrap();
    h.state_mut().session.select(Some(i));
    h.run_steps_settled(3);
    h.get_by_label("height from the elevation layer").click();
    h.run_steps_settled(1);
    wait(&mut h, "the height from the layer", |app| {
        app.pair_height_job.is_none()
    });
    h.run_steps_settled(2);
    let p = &h.state().session.pairs()[i];
    let got = p.h_m.unwrap();
    assert!(
        (got - surveyed).abs() < 0.05,
        "layer {got} m, surveyed {surveyed} m: {:?}",
        h.state().status
    );
    assert_eq!(p.sigma_v_m, Some(3.0));
}

/// Issue 37, item 9: ticking *in metres* turned 4 px into 0.05 m, and a sparse cloud seen
/// from afar vanished; the size keeps what it is on screen at the camera's target, both ways.
#[test]
fn ticking_in_metres_keeps_the_points_size_on_screen() {
    let (_dir, project) = site_copy();
    let Some(mut h) = harness(Start::Project(project)) else {
        return;
    };
    h.state_mut().view.style.size = 4.0;
    h.state_mut().view.camera.distance_m = 400.0;
    h.run_steps_settled(2);
    let rect = h.state().view.last_rect().unwrap();
    let per_px = h
        .state()
        .view
        .camera
        .metres_per_pixel(&tiepoint_render::Viewport::new(
            f64::from(rect.width()),
            f64::from(rect.height()),
        ));
    h.get_by_label("in metres").click();
    h.run_steps_settled(2);
    let metres = f64::from(h.state().view.style.size);
    assert!(
        (metres - 4.0 * per_px).abs() < 1e-3 * metres,
        "4 px became {metres} m (a pixel is {per_px} m there)"
    );
    h.get_by_label("in metres").click();
    h.run_steps_settled(2);
    let px = h.state().view.style.size;
    assert!((px - 4.0).abs() < 0.01, "back to {px} px");
}
