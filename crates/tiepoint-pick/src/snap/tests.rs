use super::*;

/// What the test scans are made of.
enum Solid {
    /// Vertical cylinder: centre, radius, bottom and top z.
    Cylinder([f64; 2], f64, f64, f64),
    /// Axis-aligned box.
    Box([f64; 3], [f64; 3]),
}

/// A spinning sensor at the origin: 32 rings from -25° to +15°, 0.2° steps over
/// `sector` (degrees, from..to), 1 cm of range noise, the ground at `ground(x, y)` (a
/// kerb is a step in it) and the solids; the ring in the attribute word.
fn scan(solids: &[Solid], ground: &dyn Fn(f64, f64) -> f64, sector: (f64, f64)) -> PackedPoints {
    scan_with(solids, ground, sector, 0.2, 0.02)
}

/// `scan` with an azimuth step (degrees) and a range noise (uniform, this wide, m).
fn scan_with(
    solids: &[Solid],
    ground: &dyn Fn(f64, f64) -> f64,
    sector: (f64, f64),
    step_deg: f64,
    noise_m: f64,
) -> PackedPoints {
    let mut rng = 0x1234_5678_9abc_def1u64;
    let mut pts = Vec::new();
    let steps = ((sector.1 - sector.0) / step_deg) as usize;
    for k in 0..=steps {
        let az = (sector.0 + k as f64 * step_deg).to_radians();
        for ring in 0..32u16 {
            let el = (-25.0 + 40.0 * f64::from(ring) / 31.0).to_radians();
            let d = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let mut best = f64::INFINITY;
            // The ground: march to the first crossing below it (steps of 2 cm).
            if d.z < 0.0 {
                let mut t = 0.5;
                while t < 80.0 {
                    let q = d * t;
                    if q.z <= ground(q.x, q.y) {
                        best = t;
                        break;
                    }
                    t += 0.02;
                }
            }
            for solid in solids {
                let t = match *solid {
                    Solid::Cylinder(c, r, z0, z1) => {
                        let a = d.x * d.x + d.y * d.y;
                        let b = -2.0 * (d.x * c[0] + d.y * c[1]);
                        let cc = c[0] * c[0] + c[1] * c[1] - r * r;
                        let disc = b * b - 4.0 * a * cc;
                        let t = (-b - disc.max(0.0).sqrt()) / (2.0 * a);
                        (disc >= 0.0 && (z0..z1).contains(&(t * d.z))).then_some(t)
                    }
                    Solid::Box(lo, hi) => {
                        let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
                        for k in 0..3 {
                            let (a, b) = ((lo[k]) / d[k], (hi[k]) / d[k]);
                            t0 = t0.max(a.min(b));
                            t1 = t1.min(a.max(b));
                        }
                        (t0 <= t1 && t0 > 0.0).then_some(t0)
                    }
                };
                if let Some(t) = t.filter(|t| *t < best) {
                    best = t;
                }
            }
            if best.is_finite() {
                let u = (next(&mut rng) >> 11) as f64 / (1u64 << 53) as f64;
                let q = d * (best + noise_m * (u - 0.5));
                let a = crate::points::pack_attributes(10.0, Some(ring), 0, 0, false);
                pts.push([q.x as f32, q.y as f32, q.z as f32, f32::from_bits(a)]);
            }
        }
    }
    let mut p = PackedPoints::from_points(pts);
    p.sensors = vec![[0.0; 3]];
    p
}

/// The point nearest `at` (what a click picks there).
fn nearest(p: &PackedPoints, at: [f64; 3]) -> usize {
    (0..p.len())
        .min_by(|&a, &b| {
            let d = |i: usize| (pos(p, i) - Vector3::from(at)).norm();
            d(a).total_cmp(&d(b))
        })
        .unwrap()
}

fn flat(z: f64) -> impl Fn(f64, f64) -> f64 {
    move |_, _| z
}

#[test]
fn a_top_down_click_on_a_pole_top_snaps_to_its_foot_and_says_how_sure() {
    // A 0.15 m pole 12 m away with a mast arm at its top; the click lands on the top.
    let c = [12.0, 2.0];
    let s = scan(
        &[
            Solid::Cylinder(c, 0.15, -2.7, 3.5),
            Solid::Box([11.9, 2.0, 3.3], [12.1, 6.0, 3.5]),
        ],
        &flat(-2.7),
        (0.0, 20.0),
    );
    let top = (0..s.len())
        .filter(|&i| (pos(&s, i).xy() - Vector3::new(c[0], c[1], 0.0).xy()).norm() < 0.2)
        .max_by(|&a, &b| pos(&s, a).z.total_cmp(&pos(&s, b).z))
        .unwrap();
    let got = snap(&s, top, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
    let e = (got.position[0] - c[0]).hypot(got.position[1] - c[1]);
    assert!(e < 0.02, "{e:.3} m off: {}", got.how);
    assert!(
        e <= 2.0 * got.spread_m,
        "{e:.3} m off, spread {:.3}",
        got.spread_m
    );
    assert!((got.position[2] + 2.7).abs() < 0.03, "{got:?}");
    assert!((got.position[2] + 2.7).abs() <= 2.0 * got.sigma_v_m);
}

#[test]
fn a_thin_sign_post_snaps_to_its_axis_not_its_plate_or_the_ground_ring() {
    // A 5 cm post 15 m away with a 0.76 m plate from 2.1 to 2.85 m up; clicks on the
    // plate, on the post and on the ground ring beside it.
    let c = [15.0, 3.0];
    let g = -2.7;
    let s = scan(
        &[
            Solid::Cylinder(c, 0.05, g, g + 2.9),
            Solid::Box(
                [c[0] - 0.03, c[1] - 0.38, g + 2.1],
                [c[0] + 0.03, c[1] + 0.38, g + 2.85],
            ),
        ],
        &flat(g),
        (0.0, 25.0),
    );
    for at in [g + 2.5, g + 1.0, g + 0.05] {
        let picked = nearest(&s, [c[0] - 0.05, c[1], at]);
        let got = snap(&s, picked, SnapMode::Pole { at_ground: true }, &|_| true)
            .unwrap_or_else(|e| panic!("click at {at}: {e}"));
        let e = (got.position[0] - c[0]).hypot(got.position[1] - c[1]);
        assert!(e < 0.02, "click at {at}: {e:.3} m off: {}", got.how);
        assert!(
            e <= 2.0 * got.spread_m,
            "{e:.3} m off, spread {:.3}",
            got.spread_m
        );
    }
    // Only ground and its ring: too few points above it, never a 10 m "pole".
    let ground = scan(&[], &flat(g), (0.0, 25.0));
    let picked = nearest(&ground, [10.0, 2.0, g]);
    let e = snap(&ground, picked, SnapMode::Pole { at_ground: true }, &|_| {
        true
    })
    .unwrap_err();
    assert!(matches!(e, SnapError::TooFewPoints { .. }), "{e}");
}

#[test]
fn a_bollard_at_range_keeps_its_radius_and_its_foot_on_a_tilted_sensor() {
    // A 0.1 m bollard 14–20 m away: a few returns a ring with 2 cm of range noise, where
    // a circle through them shrank to 0.075–0.088 m and came nearer by as much. On a
    // sidewalk (a 0.15 m kerb just before it, the road seen nearest) its foot is
    // levelled with the ground's lean, which its own upright fit does not know: a 2°
    // tilt put it 1.1–1.3 cm off.
    let flat_ground = flat(-2.7);
    let kerb = |x: f64, _: f64| -2.7 + if x > 19.7 { 0.15 } else { 0.0 };
    // (distance, azimuth step, ground, the bollard's base, the tilt's axis)
    type Ground<'a> = &'a dyn Fn(f64, f64) -> f64;
    let cases: [(f64, f64, Ground<'_>, f64, _); 5] = [
        (14.0, 0.1, &flat_ground, -2.7, Vector3::x_axis()),
        (16.0, 0.1, &flat_ground, -2.7, Vector3::x_axis()),
        (20.0, 0.09, &flat_ground, -2.7, Vector3::x_axis()),
        (20.0, 0.09, &kerb, -2.55, Vector3::y_axis()),
        (20.0, 0.09, &kerb, -2.55, -Vector3::y_axis()),
    ];
    for (x, step_deg, ground, base, axis) in cases {
        let c = [x, 1.5];
        let level = scan_with(
            &[Solid::Cylinder(c, 0.1, base, -1.7)],
            ground,
            (-15.0, 25.0),
            step_deg,
            0.07,
        );
        let tilt = nalgebra::Rotation3::from_axis_angle(&axis, 2f64.to_radians());
        let tilted = |v: Vector3<f64>| tilt * v;
        let pts: Vec<[f32; 4]> = level
            .points
            .iter()
            .map(|p| {
                let q = tilted(Vector3::new(
                    f64::from(p[0]),
                    f64::from(p[1]),
                    f64::from(p[2]),
                ));
                [q.x as f32, q.y as f32, q.z as f32, p[3]]
            })
            .collect();
        let mut s = PackedPoints::from_points(pts);
        s.sensors = vec![[0.0; 3]];
        let foot = tilted(Vector3::new(c[0], c[1], base));
        let picked = nearest(&s, tilted(Vector3::new(c[0] - 0.1, c[1], -2.3)).into());
        let got = snap(&s, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
        let e = Vector3::from(got.position) - foot;
        let (eh, ev) = (e.xy().norm(), e.z.abs());
        let r = got.radius_m.unwrap();
        let case = format!("bollard at {x} m: {}", got.how);
        assert!((r - 0.1).abs() < 0.012, "radius {r:.3} m, {case}");
        assert!(eh < 0.02, "{eh:.3} m off across, {case}");
        assert!(ev < 0.008, "{:+.3} m off in height, {case}", e.z);
        assert!(
            eh <= 2.0 * got.spread_m,
            "{eh:.3} m off, spread {:.3}",
            got.spread_m
        );
        assert!(
            ev <= 2.0 * got.sigma_v_m,
            "{ev:.3} m off, σ {:.3}",
            got.sigma_v_m
        );
    }
}

#[test]
fn a_short_pole_on_tilted_ground_keeps_the_ground_ring_out_of_its_fit() {
    // A hydrant (0.14 m, 0.75 m tall) 12 m away on a sidewalk (a 0.15 m kerb at x = 11)
    // rising 3.5 cm per metre, as a 2° tilted sensor sees level ground: the sidewalk's
    // rings 2.5 m beyond it stand 0.24 m above the road before it.
    let c = [12.0, 1.0];
    let g = |x: f64, _: f64| -2.7 + 0.035 * (x - 12.0) + if x > 11.0 { 0.15 } else { 0.0 };
    let s = scan(
        &[Solid::Cylinder(c, 0.14, -3.0, -2.55 + 0.75)],
        &g,
        (-10.0, 20.0),
    );
    let picked = nearest(&s, [c[0] - 0.14, c[1], -2.2]);
    let got = snap(&s, picked, SnapMode::Pole { at_ground: false }, &|_| true).unwrap();
    let e = (got.position[0] - c[0]).hypot(got.position[1] - c[1]);
    assert!(e < 0.03, "{e:.3} m off: {}", got.how);
    assert!(
        e <= 2.0 * got.spread_m,
        "{e:.3} m off, spread {:.3}",
        got.spread_m
    );
    assert!((got.radius_m.unwrap() - 0.14).abs() < 0.03, "{}", got.how);
}

#[test]
fn a_pole_whose_foot_is_hidden_takes_the_ground_around_and_says_so() {
    // A pole 3 m from the sensor: the lowest ring meets it 1.3 m up; a 1.4 m cabinet
    // beside it, the ground beyond.
    let c = [3.0, 0.5];
    let g = -2.7;
    let s = scan(
        &[
            Solid::Cylinder(c, 0.15, g, 3.0),
            Solid::Box([3.3, 0.0, g], [3.9, 1.0, g + 1.4]),
        ],
        &flat(g),
        (-20.0, 40.0),
    );
    let picked = nearest(&s, [c[0] - 0.15, c[1], 0.0]);
    let got = snap(&s, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
    assert!(
        (got.position[2] - g).abs() < 0.05,
        "foot at {:.3}: {}",
        got.position[2],
        got.how
    );
    assert!(
        (got.position[2] - g).abs() <= 2.0 * got.sigma_v_m,
        "{got:?}"
    );
    assert!(got.how.contains("hidden"), "{}", got.how);
}

#[test]
fn a_corner_snaps_at_ground_clicked_or_wall_top_height() {
    // A building corner 14 m away, pointing at the sensor, walls 5 m high on ground -2.7.
    let g = -2.7;
    let s = scan(
        &[Solid::Box([14.0, 1.0, g], [20.0, 7.0, g + 5.0])],
        &flat(g),
        (-10.0, 40.0),
    );
    let picked = nearest(&s, [14.0, 1.0, g + 1.5]);
    let click_z = pos(&s, picked).z;
    let at = |height| {
        snap(&s, picked, SnapMode::Corner { height }, &|_| true).unwrap_or_else(|e| panic!("{e}"))
    };
    let ground = at(CornerHeight::Ground);
    let e = (ground.position[0] - 14.0).hypot(ground.position[1] - 1.0);
    assert!(
        e < 0.03 && e <= 2.0 * ground.spread_m,
        "{e:.3} m off: {ground:?}"
    );
    assert!((ground.position[2] - g).abs() < 0.03, "{ground:?}");
    assert!((ground.position[2] - g).abs() <= 2.0 * ground.sigma_v_m);
    assert!((at(CornerHeight::Clicked).position[2] - click_z).abs() < 1e-9);
    let top = at(CornerHeight::Top);
    assert!(
        top.position[2] > g + 3.0 && top.position[2] <= g + 5.01,
        "{top:?}"
    );
    assert_eq!(
        SnapMode::Corner {
            height: CornerHeight::Ground
        }
        .name(),
        "corner (at ground)"
    );
}

#[test]
fn a_pole_click_on_a_flat_wall_is_refused_not_taken_for_a_thin_post() {
    let g = -2.7;
    let s = scan(
        &[Solid::Box([10.0, -3.0, g], [12.0, 3.0, g + 4.0])],
        &flat(g),
        (-30.0, 30.0),
    );
    let picked = nearest(&s, [10.0, 0.0, g + 1.5]);
    for at_ground in [true, false] {
        let got = snap(&s, picked, SnapMode::Pole { at_ground }, &|_| true);
        assert!(got.is_err(), "a wall snapped as a pole: {got:?}");
    }
}

#[test]
fn one_wall_snaps_to_its_clear_end_or_says_what_to_do() {
    // Seen from the origin, the box's west face (x = 14) is seen and its north face
    // (y = 6, facing away) is not: the corner (14, 6) is the west wall's end.
    let g = -2.7;
    let s = scan(
        &[Solid::Box([14.0, 0.0, g], [20.0, 6.0, g + 4.0])],
        &flat(g),
        (-10.0, 45.0),
    );
    let picked = nearest(&s, [14.0, 5.8, g + 1.0]);
    let got = snap(
        &s,
        picked,
        SnapMode::Corner {
            height: CornerHeight::Ground,
        },
        &|_| true,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let e = (got.position[0] - 14.0).hypot(got.position[1] - 6.0);
    assert!(e < 0.05 && e <= 2.0 * got.spread_m, "{e:.3} m off: {got:?}");
    assert!(got.how.contains("one wall"), "{}", got.how);
    // The middle of the wall is no corner: the sentence says what to do.
    let picked = nearest(&s, [14.0, 3.0, g + 1.0]);
    let err = snap(
        &s,
        picked,
        SnapMode::Corner {
            height: CornerHeight::Ground,
        },
        &|_| true,
    )
    .unwrap_err();
    assert!(err.to_string().contains("click"), "{err}");
}

#[test]
fn a_kerb_corner_is_where_two_kerb_edges_meet() {
    // A 0.15 m kerb: the sidewalk is x > 8, y > 2 (the corner at (8, 2)), the road below.
    let g = -2.7;
    let ground = move |x: f64, y: f64| if x > 8.0 && y > 2.0 { g + 0.15 } else { g };
    let s = scan(&[], &ground, (-10.0, 50.0));
    let picked = nearest(&s, [8.2, 2.2, g + 0.15]);
    let got = snap(
        &s,
        picked,
        SnapMode::Corner {
            height: CornerHeight::Ground,
        },
        &|_| true,
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let e = (got.position[0] - 8.0).hypot(got.position[1] - 2.0);
    assert!(e < 0.05, "{e:.3} m off: {}", got.how);
    assert!(
        e <= 2.0 * got.spread_m,
        "{e:.3} m off, spread {:.3}",
        got.spread_m
    );
    assert!((got.position[2] - (g + 0.15)).abs() < 0.02, "{got:?}");
}

/// A 0.12 m pole at (5, 0) seen from the origin (the front half), from z -2 to +2, and
/// optionally the ground at z -3 around it.
fn pole_scene(ground: bool) -> PackedPoints {
    leaning_pole_scene(ground, 0.0)
}

/// The pole leaning by `lean` m/m along +x from its foot at (5, 0, -3), as a tilted
/// sensor sees an upright pole.
fn leaning_pole_scene(ground: bool, lean: f32) -> PackedPoints {
    let mut pts = Vec::new();
    let a = crate::points::pack_attributes(10.0, None, 0, 0, false);
    for k in 0..40 {
        let z = -2.0 + k as f32 * 0.1;
        let cx = 5.0 + lean * (z + 3.0);
        for j in 0..9 {
            let t = std::f32::consts::PI * (0.5 + j as f32 / 8.0);
            pts.push([cx + 0.12 * t.cos(), 0.12 * t.sin(), z, f32::from_bits(a)]);
        }
    }
    if ground {
        for i in 0..40 {
            for j in 0..40 {
                let (x, y) = (3.0 + i as f32 * 0.1, -2.0 + j as f32 * 0.1);
                if (x - 5.0).hypot(y) > 0.2 {
                    pts.push([x, y, -3.0, f32::from_bits(a)]);
                }
            }
        }
    }
    let mut p = PackedPoints::from_points(pts);
    p.sensors = vec![[0.0; 3]];
    p
}

#[test]
fn a_leaning_pole_snaps_to_its_foot_not_below_the_clicked_height() {
    // 2° of sensor tilt: 1.9 cm per metre; the click is 3 m above the foot.
    let s = leaning_pole_scene(true, 0.035);
    let picked = (0..s.len())
        .find(|&i| s.position(i)[2].abs() < 0.05)
        .unwrap();
    let got = snap(&s, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
    assert!(
        (got.position[0] - 5.0).abs() < 0.01 && got.position[1].abs() < 0.01,
        "foot at {:?}, want (5, 0)",
        got.position
    );
    let at_click = snap(&s, picked, SnapMode::Pole { at_ground: false }, &|_| true).unwrap();
    assert!(
        (at_click.position[0] - (5.0 + 0.035 * 3.0)).abs() < 0.01,
        "{at_click:?}"
    );
}

#[test]
fn a_pole_snaps_to_the_ground_it_stands_on_or_says_it_cannot_see_it() {
    let with = pole_scene(true);
    let picked = (0..with.len())
        .find(|&i| with.position(i)[2].abs() < 0.05)
        .unwrap();
    let s = snap(&with, picked, SnapMode::Pole { at_ground: true }, &|_| true).unwrap();
    assert!(
        (s.position[0] - 5.0).abs() < 0.02 && s.position[1].abs() < 0.02,
        "{s:?}"
    );
    assert!((s.position[2] + 3.0).abs() < 1e-6, "{s:?}");
    let without = pole_scene(false);
    let picked = (0..without.len())
        .find(|&i| without.position(i)[2].abs() < 0.05)
        .unwrap();
    let e = snap(
        &without,
        picked,
        SnapMode::Pole { at_ground: true },
        &|_| true,
    )
    .unwrap_err();
    assert!(matches!(e, SnapError::NoGround { .. }), "{e}");
    assert!(e.to_string().contains("clicked height"));
    let s = snap(
        &without,
        picked,
        SnapMode::Pole { at_ground: false },
        &|_| true,
    )
    .unwrap();
    assert!((s.position[2] - f64::from(without.position(picked)[2])).abs() < 1e-6);
}

#[test]
fn circle_fit_recovers_a_half_arc() {
    let xy: Vec<[f64; 2]> = (0..40)
        .map(|k| {
            let a = -1.4 + 2.8 * k as f64 / 39.0;
            [3.0 + 0.12 * a.cos(), -2.0 + 0.12 * a.sin()]
        })
        .collect();
    let c = fit_circle(&xy).unwrap();
    assert!((c.cx - 3.0).abs() < 1e-9 && (c.cy + 2.0).abs() < 1e-9 && (c.r - 0.12).abs() < 1e-9);
    assert!(c.rms < 1e-9);
}

#[test]
fn ransac_finds_the_wall() {
    let mut xy: Vec<[f64; 2]> = (0..50)
        .map(|k| [k as f64 * 0.02, 0.5 + k as f64 * 0.02])
        .collect();
    xy.extend((0..10).map(|k| [k as f64 * 0.1, -3.0]));
    let mut rng = 7u64;
    let l = ransac_line(&xy, &mut rng).unwrap();
    assert_eq!(l.inliers, 50);
    assert!((l.dir[0].abs() - l.dir[1].abs()).abs() < 1e-9);
}
