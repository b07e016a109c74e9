//! The bundled EGM96 geoid against PROJ 9.5 (pyproj 3.7.2, vgridshift with Debian's
//! `egm96_15.gtx`) at 1,063 points: 1,000 random ones worldwide, the grid's rows next to the
//! poles and columns next to the antimeridian, and named places. Made by
//! `scripts/make_geoid_data.py`.

use tiepoint_core::geodesy::GeoidModel;

#[test]
fn egm96_undulations_match_proj() {
    let path = format!(
        "{}/tests/fixtures/geoid_egm96_proj.csv",
        env!("CARGO_MANIFEST_DIR")
    );
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut worst: f64 = 0.0;
    let mut count = 0;
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().expect(x)).collect();
        let ours = GeoidModel::Egm96
            .undulation_m(v[0], v[1])
            .unwrap_or_else(|| panic!("no undulation at {line}"));
        let err = (ours - v[2]).abs();
        assert!(err < 1e-3, "{line}: ours {ours} m, PROJ {} m", v[2]);
        worst = worst.max(err);
        count += 1;
    }
    assert!(count > 1000, "{count} reference points");
    println!("EGM96 against PROJ: {count} points, worst difference {worst:.2e} m");
    // Same grid, same bilinear interpolation: the only difference left is rounding.
    assert!(worst < 1e-6, "worst {worst} m");
}
