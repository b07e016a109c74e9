//! The validating reader of calibration documents: every way a hand-edited or hostile
//! document can mean something other than one sensor pose is refused with a sentence that
//! names the field; a document tiepoint wrote reads back.

use nalgebra::Vector3;
use tiepoint_core::calibrate::{CalibrateOptions, calibrate};
use tiepoint_core::calibration::{CalibrationDocument, DocumentError};
use tiepoint_core::fit::Model;
use tiepoint_core::geodesy::{Geodetic, LocalFrame};
use tiepoint_core::pairs::{Pair, read_pairs_csv_str};

fn pairs() -> Vec<Pair> {
    let frame = LocalFrame::new(Geodetic::lat_lon_h(39.5446, -119.8089, 1370.0));
    (0..8)
        .map(|i| {
            let a = f64::from(i) * 0.8;
            let p = Vector3::new(
                (10.0 + 5.0 * f64::from(i)) * a.cos(),
                (10.0 + 5.0 * f64::from(i)) * a.sin(),
                -3.0 + 0.7 * f64::from(i % 3),
            );
            // A sensor turned 30° and 4 m up.
            let (s, c) = 30f64.to_radians().sin_cos();
            let enu = Vector3::new(c * p.x - s * p.y, s * p.x + c * p.y, p.z + 4.0);
            let g = frame.reverse(&enu);
            Pair::surveyed(format!("P{i}"), p.into(), g)
        })
        .collect()
}

fn document(model: Model) -> serde_json::Value {
    let pairs = pairs();
    let cal = calibrate(&pairs, &CalibrateOptions::new(model)).unwrap();
    let doc = CalibrationDocument::new(&cal, &pairs, "test");
    serde_json::from_str(&doc.to_json()).unwrap()
}

/// The error for `value`, which must be refused, as a sentence.
fn refused(value: &serde_json::Value) -> String {
    match CalibrationDocument::from_json(&value.to_string(), "cal.json") {
        Ok(_) => panic!("accepted: {value}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn documents_tiepoint_writes_read_back() {
    for model in [
        Model::Rigid,
        Model::Similarity,
        Model::Affine,
        Model::Horizontal,
    ] {
        let v = document(model);
        CalibrationDocument::from_json(&v.to_string(), "cal.json")
            .unwrap_or_else(|e| panic!("{model}: {e}"));
    }
}

#[test]
fn a_horizontal_fit_with_a_scale_reads_back_and_a_wild_one_is_refused() {
    let pairs = pairs();
    let options = CalibrateOptions {
        horizontal_scale: true,
        ..CalibrateOptions::new(Model::Horizontal)
    };
    let cal = calibrate(&pairs, &options).unwrap();
    let mut v: serde_json::Value =
        serde_json::from_str(&CalibrationDocument::new(&cal, &pairs, "test").to_json()).unwrap();
    CalibrationDocument::from_json(&v.to_string(), "h.json").unwrap();
    // The same document with its horizontal scale made 3 (both matrices, kept consistent).
    let frame = LocalFrame::new(cal.frame.origin());
    let mut enu = cal.transform.enu_from_lidar;
    for r in 0..2 {
        for c in 0..2 {
            enu[(r, c)] *= 3.0;
        }
    }
    let ecef = frame.ecef_from_enu_matrix() * enu;
    for r in 0..4 {
        for c in 0..4 {
            v["enu_from_lidar"][r][c] = enu[(r, c)].into();
            v["ecef_from_lidar"][r][c] = ecef[(r, c)].into();
        }
    }
    let e = refused(&v);
    assert!(e.contains("scales the LiDAR by 3"), "{e}");
    // A horizontal matrix that scales one axis only is not of the model's form.
    v["enu_from_lidar"][0][0] = (enu[(0, 0)] / 2.0).into();
    let e = refused(&v);
    assert!(e.contains("`enu_from_lidar`"), "{e}");
}

#[test]
fn nonsense_documents_are_refused_naming_the_field() {
    let base = document(Model::Rigid);
    let set = |path: &[&str], to: serde_json::Value| {
        let mut v = base.clone();
        let mut at = &mut v;
        for key in path {
            at = match key.parse::<usize>() {
                Ok(i) => &mut at[i],
                Err(_) => &mut at[*key],
            };
        }
        *at = to;
        v
    };
    let zeros = serde_json::to_value([[0.0f64; 4]; 4]).unwrap();
    let cases: Vec<(&str, serde_json::Value, &str)> = vec![
        ("version 0", set(&["version"], 0.into()), "`version`"),
        (
            "zero matrix",
            set(&["enu_from_lidar"], zeros.clone()),
            "`enu_from_lidar`",
        ),
        (
            "zero ECEF matrix",
            set(&["ecef_from_lidar"], zeros),
            "`ecef_from_lidar`",
        ),
        (
            "singular",
            set(
                &["enu_from_lidar"],
                serde_json::json!([
                    [1.0, 0.0, 0.0, 0.0],
                    [0.0, 1.0, 0.0, 0.0],
                    [0.0, 0.0, 0.0, 0.0],
                    [0.0, 0.0, 0.0, 1.0]
                ]),
            ),
            "`enu_from_lidar`",
        ),
        (
            "1e308",
            set(&["enu_from_lidar", "0", "0"], 1e308.into()),
            "`enu_from_lidar`",
        ),
        (
            "not a rotation for rigid",
            set(&["enu_from_lidar", "0", "1"], 0.3.into()),
            "`enu_from_lidar`",
        ),
        (
            "origin lat 91",
            set(&["origin", "lat_deg"], 91.0.into()),
            "`origin`",
        ),
        (
            "origin lon 200",
            set(&["origin", "lon_deg"], 200.0.into()),
            "`origin`",
        ),
        (
            "origin h 1e9",
            set(&["origin", "h_m"], 1e9.into()),
            "`origin`",
        ),
        (
            "ECEF edited by 1 km",
            set(
                &["ecef_from_lidar", "0", "3"],
                (base["ecef_from_lidar"][0][3].as_f64().unwrap() + 1000.0).into(),
            ),
            "`ecef_from_lidar`",
        ),
        (
            "ENU translation edited by 1 km",
            set(
                &["enu_from_lidar", "0", "3"],
                (base["enu_from_lidar"][0][3].as_f64().unwrap() + 1000.0).into(),
            ),
            "`ecef_from_lidar`",
        ),
        (
            "sensor moved",
            set(&["sensor", "h_m"], 0.0.into()),
            "`sensor`",
        ),
        (
            "sensor yaw edited",
            set(&["sensor", "yaw_deg"], 12.0.into()),
            "`sensor.yaw_deg`",
        ),
        ("scale 0", set(&["scale"], 0.0.into()), "`scale`"),
        (
            "last row",
            set(&["enu_from_lidar", "3", "0"], 0.5.into()),
            "`enu_from_lidar`",
        ),
    ];
    for (what, value, field) in cases {
        let e = refused(&value);
        assert!(e.starts_with("cal.json: "), "{what}: {e}");
        assert!(e.contains(field), "{what}: expected {field} in: {e}");
    }
    // A newer version says to update.
    let e = refused(&set(&["version"], 99.into()));
    assert!(e.contains("update tiepoint"), "{e}");
}

#[test]
fn a_similarity_document_with_a_wild_scale_is_refused() {
    let mut v = document(Model::Similarity);
    for row in 0..3 {
        for col in 0..3 {
            let x = v["enu_from_lidar"][row][col].as_f64().unwrap();
            v["enu_from_lidar"][row][col] = (x * 1000.0).into();
        }
    }
    let e = refused(&v);
    assert!(
        e.contains("`enu_from_lidar`") && e.contains("scales"),
        "{e}"
    );
}

#[test]
fn load_names_the_file_it_cannot_read() {
    let e = CalibrationDocument::load(std::path::Path::new("/nonexistent/cal.json")).unwrap_err();
    assert!(matches!(e, DocumentError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/cal.json"), "{e}");
}

#[test]
fn pairs_outside_the_earth_are_refused_with_line_and_column() {
    let header = "id,label,x,y,z,lat,lon,h,source,enabled\n";
    for (row, column) in [
        ("A,,1,2,3,39.5,200,1370,gnss,true", "`lon`"),
        ("A,,1,2,3,39.5,360,1370,gnss,true", "`lon`"),
        ("A,,1,2,3,39.5,-181,1370,gnss,true", "`lon`"),
        ("A,,1,2,3,91,-119.8,1370,gnss,true", "`lat`"),
        ("A,,1,2,3,39.5,-119.8,20000,gnss,true", "`h`"),
        ("A,,1,2,3,39.5,-119.8,-1500,gnss,true", "`h`"),
        ("A,,1,2,3,NaN,-119.8,1370,gnss,true", "`lat`"),
        ("A,,1,2,3,39.5,inf,1370,gnss,true", "`lon`"),
        ("A,,1,2,NaN,39.5,-119.8,1370,gnss,true", "`z`"),
    ] {
        let e = read_pairs_csv_str(&format!("{header}{row}\n"), "p.csv").unwrap_err();
        let e = e.to_string();
        assert!(e.starts_with("p.csv, line 2: "), "{row}: {e}");
        assert!(e.contains(column), "{row}: expected {column} in: {e}");
    }
    // The edges of the Earth are places.
    let ok = format!("{header}A,,1,2,3,-90,180,-999,gnss,true\nB,,1,2,3,90,-180,9999,gnss,true\n");
    assert_eq!(read_pairs_csv_str(&ok, "p.csv").unwrap().len(), 2);
}

/// A fit pair without a height: an error for the CLI's options, a horizontal check pair
/// (said in a warning, recorded as `check`) for the app's; a held height is never fitted.
#[test]
fn heightless_fit_pairs_are_refused_or_checked_as_the_options_say() {
    let mut pairs = pairs();
    let exact = calibrate(&pairs, &CalibrateOptions::new(Model::Rigid)).unwrap();
    pairs[2].use_height(false, None);
    assert!(pairs[2].h_m.is_none() && pairs[2].held_h_m.is_some());
    let refused = calibrate(&pairs, &CalibrateOptions::new(Model::Rigid)).unwrap_err();
    assert!(refused.to_string().contains("P2"), "{refused}");
    let options = CalibrateOptions {
        heightless_as_check: true,
        ..CalibrateOptions::new(Model::Rigid)
    };
    let cal = calibrate(&pairs, &options).unwrap();
    let said: Vec<String> = cal.warnings.iter().map(ToString::to_string).collect();
    assert!(
        said.iter()
            .any(|w| w.contains("P2") && w.contains("checked horizontally")),
        "{said:?}"
    );
    assert_eq!(cal.check.unwrap().count, 1);
    // Exact pairs: the fit without P2 is the fit with it.
    assert!((cal.ecef_from_lidar - exact.ecef_from_lidar).abs().max() < 1e-6);
    let doc = CalibrationDocument::new(&cal, &pairs, "test");
    assert_eq!(doc.pairs[2].role, tiepoint_core::pairs::Role::Check);
    assert_eq!(doc.warnings, said);
    // Ticked again, the held value comes back, not the fallback.
    let held = pairs[2].held_h_m;
    pairs[2].use_height(true, Some(0.0));
    assert_eq!(pairs[2].h_m, held);
    assert_eq!(pairs[2].held_h_m, None);
}

/// The document for `model` as the typed struct (to re-express its matrices).
fn typed(model: Model) -> CalibrationDocument {
    CalibrationDocument::from_json(&document(model).to_string(), "cal.json").unwrap()
}

fn value_of(doc: &CalibrationDocument) -> serde_json::Value {
    serde_json::from_str(&doc.to_json()).unwrap()
}

/// `scale` says what the matrices do: 1 for rigid, their one scale for similarity. Before,
/// a rigid document with `"scale": 5` and a similarity one whose matrices scale by 1.5
/// while `scale` said 1 were read without a word.
#[test]
fn the_scale_field_must_agree_with_the_model_and_the_matrices() {
    // Rigid: 1 within 1e-6.
    let mut rigid = document(Model::Rigid);
    rigid["scale"] = 5.0.into();
    let e = refused(&rigid);
    assert!(
        e.starts_with("cal.json: `scale` is 5") && e.contains("rigid") && e.contains("is 1"),
        "{e}"
    );
    rigid["scale"] = (1.0 + 1e-5).into();
    assert!(refused(&rigid).contains("`scale`"));
    rigid["scale"] = (1.0 + 1e-9).into();
    CalibrationDocument::from_json(&rigid.to_string(), "cal.json").unwrap();

    // Similarity: matrices scaled by 1.5 (kept consistent with each other and the pose).
    let sim = typed(Model::Similarity);
    let frame = LocalFrame::new(sim.origin);
    let mut enu = sim.enu_from_lidar_matrix();
    let s0 = sim.scale;
    for r in 0..3 {
        for c in 0..3 {
            enu[(r, c)] *= 1.5;
        }
    }
    let scaled = sim.with_ecef_from_lidar(&(frame.ecef_from_enu_matrix() * enu));
    assert_eq!(scaled.scale, s0, "the edit keeps the old scale field");
    let e = refused(&value_of(&scaled));
    assert!(
        e.starts_with("cal.json: `scale` is") && e.contains("scales the LiDAR by 1.5"),
        "{e}"
    );
    // With `scale` saying 1.5× (to 1e-6 relative) it reads.
    let mut v = value_of(&scaled);
    v["scale"] = (s0 * 1.5 * (1.0 + 1e-8)).into();
    CalibrationDocument::from_json(&v.to_string(), "cal.json").unwrap();
    v["scale"] = (s0 * 1.5 * (1.0 + 1e-5)).into();
    assert!(refused(&v).contains("`scale`"));

    // The other models' documents still read (their `scale` is their matrices').
    for model in [Model::Affine, Model::Horizontal] {
        let d = typed(model);
        let mut v = value_of(&d);
        v["scale"] = (d.scale * 1.01).into();
        let e = refused(&v);
        assert!(e.contains("`scale`"), "{model}: {e}");
    }
}

/// The refusal of a wild scale says the range it applies (it said "within a few per cent
/// of 1" while accepting 0.5 to 2).
#[test]
fn a_wild_scale_is_refused_with_the_range_that_is_accepted() {
    assert_eq!(tiepoint_core::fit::SCALE_RANGE, 0.5..=2.0);
    for (factor, refused_too) in [(2.1, true), (0.45, true), (1.9, false), (0.55, false)] {
        let sim = typed(Model::Similarity);
        let frame = LocalFrame::new(sim.origin);
        let mut enu = sim.enu_from_lidar_matrix();
        for r in 0..3 {
            for c in 0..3 {
                enu[(r, c)] *= factor;
            }
        }
        let mut d = sim.with_ecef_from_lidar(&(frame.ecef_from_enu_matrix() * enu));
        d.scale *= factor;
        let v = value_of(&d);
        if refused_too {
            let e = refused(&v);
            assert!(
                e.contains("`enu_from_lidar` scales the LiDAR by")
                    && e.contains("outside 0.5 to 2")
                    && !e.contains("few per cent"),
                "{factor}: {e}"
            );
        } else {
            CalibrationDocument::from_json(&v.to_string(), "cal.json")
                .unwrap_or_else(|e| panic!("{factor}: {e}"));
        }
    }
}

/// 1e308 in `ecef_from_lidar` is said plainly (it was "disagrees … by up to inf m").
#[test]
fn huge_matrix_numbers_are_said_plainly() {
    for (field, row, col) in [
        ("ecef_from_lidar", 0, 0),
        ("ecef_from_lidar", 1, 3),
        ("enu_from_lidar", 2, 1),
    ] {
        let mut v = document(Model::Rigid);
        v[field][row][col] = 1e308.into();
        let e = refused(&v);
        assert!(
            e.contains(&format!(
                "`{field}` has 1e308 at row {}, column {}",
                row + 1,
                col + 1
            )) && e.contains("too large to be a calibration")
                && !e.contains("inf"),
            "{field}[{row}][{col}]: {e}"
        );
    }
}

/// A LiDAR coordinate of 1e308 names its column and prints compactly (not 309 digits).
#[test]
fn a_huge_lidar_coordinate_names_its_column_compactly() {
    let header = "id,label,x,y,z,lat,lon,h,source,enabled\n";
    for (row, column) in [
        ("A,,1,2,1e308,39.5,-119.8,1370,gnss,true", "`z`"),
        ("A,,-3e5,2,3,39.5,-119.8,1370,gnss,true", "`x`"),
    ] {
        let e = read_pairs_csv_str(&format!("{header}{row}\n"), "p.csv")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("p.csv, line 2: column ") && e.contains(column) && e.len() < 200,
            "{row}: {e}"
        );
    }
    let e = read_pairs_csv_str(
        &format!("{header}A,,1,2,1e308,39.5,-119.8,1370,gnss,true\n"),
        "p.csv",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("1e308 m"), "{e}");
}

#[test]
fn the_vertical_record_says_where_heights_come_from_and_is_checked() {
    let v = document(Model::Rigid);
    assert_eq!(v["vertical"]["source"], "pairs");
    // A document of an older tiepoint has none and still reads.
    let mut old = v.clone();
    old.as_object_mut().unwrap().remove("vertical");
    let doc = CalibrationDocument::from_json(&old.to_string(), "old.json").unwrap();
    assert!(doc.vertical.is_none());
    let mut bad = v.clone();
    bad["vertical"]["source"] = "navd88".into();
    let said = refused(&bad);
    assert!(said.contains("vertical.source"), "{said}");
    let mut bad = v.clone();
    bad["vertical"]["geoid"] = "egm2008".into();
    assert!(refused(&bad).contains("vertical.geoid"));
    let mut bad = v;
    bad["vertical"]["ground_orthometric_m"] = 1e9.into();
    assert!(refused(&bad).contains("vertical.ground_orthometric_m"));
}
