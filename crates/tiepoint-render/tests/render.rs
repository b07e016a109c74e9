//! Offscreen renders on the CPU adapter (lavapipe), compared with the pixels the camera math
//! and the CPU colour maps predict.

mod common;

use nalgebra::Vector3;
use tiepoint_pick::PackedPoints;
use tiepoint_pick::points::pack_attributes;
use tiepoint_render::colour::{self, ColourMode};
use tiepoint_render::offscreen::Image;
use tiepoint_render::{Camera, GpuLines, Overlay, PointStyle, Viewport};

const W: u32 = 320;
const H: u32 = 200;

struct P {
    xyz: [f32; 3],
    intensity: f32,
    ring: Option<u16>,
    ret: u8,
    sensor: usize,
}

fn p(xyz: [f32; 3]) -> P {
    P {
        xyz,
        intensity: 0.0,
        ring: None,
        ret: 0,
        sensor: 0,
    }
}

fn packed(ps: &[P]) -> PackedPoints {
    let mut p = PackedPoints::from_points(
        ps.iter()
            .map(|q| {
                let a = pack_attributes(q.intensity, q.ring, q.ret, q.sensor, false);
                [q.xyz[0], q.xyz[1], q.xyz[2], f32::from_bits(a)]
            })
            .collect(),
    );
    p.sensors = vec![[0.0; 3]; 4];
    p
}

fn camera() -> Camera {
    Camera {
        target: Vector3::new(0.0, 0.0, 0.0),
        yaw_deg: -90.0,
        pitch_deg: 30.0,
        distance_m: 20.0,
        ..Camera::default()
    }
}

fn screen(c: &Camera, xyz: [f32; 3]) -> (u32, u32) {
    let s = c
        .project(
            &xyz.map(f64::from).into(),
            &Viewport::new(W as f64, H as f64),
        )
        .unwrap();
    (s.x.floor() as u32, s.y.floor() as u32)
}

fn close(a: [u8; 4], b: [u8; 3], tol: i32) -> bool {
    (0..3).all(|k| (a[k] as i32 - b[k] as i32).abs() <= tol)
}

fn background(style: &PointStyle) -> [u8; 3] {
    colour::to_bytes(style.background)
}

fn render(
    points: &PackedPoints,
    lines: &Overlay,
    cam: &Camera,
    style: &PointStyle,
) -> Option<Image> {
    let gpu = common::cpu()?;
    let gp = gpu.renderer.upload_points(&gpu.device, points);
    let gl = gpu.renderer.upload_lines(&gpu.device, &lines.lines);
    Some(gpu.render_image([W, H], Some(&gp), &gl, cam, style))
}

#[test]
fn a_point_lands_on_its_projected_pixel() {
    let cam = camera();
    let pos = [1.3, 2.1, 0.4];
    let style = PointStyle {
        mode: ColourMode::Solid,
        solid: [1.0, 0.5, 0.0],
        size: 1.0,
        ..PointStyle::default()
    };
    let Some(img) = render(&packed(&[p(pos)]), &Overlay::default(), &cam, &style) else {
        return;
    };
    let (x, y) = screen(&cam, pos);
    assert!(
        close(img.pixel(x, y), [255, 128, 0], 1),
        "{:?}",
        img.pixel(x, y)
    );
    // Nothing else lit.
    let lit = (0..H)
        .flat_map(|y| (0..W).map(move |x| (x, y)))
        .filter(|&(x, y)| !close(img.pixel(x, y), background(&style), 0))
        .count();
    assert_eq!(lit, 1);
}

#[test]
fn quads_cover_their_size_in_pixels() {
    let cam = camera();
    let pos = [-2.0, 1.0, 0.0];
    let style = PointStyle {
        mode: ColourMode::Solid,
        solid: [1.0, 1.0, 1.0],
        size: 6.0,
        ..PointStyle::default()
    };
    let Some(img) = render(&packed(&[p(pos)]), &Overlay::default(), &cam, &style) else {
        return;
    };
    let lit: Vec<(u32, u32)> = (0..H)
        .flat_map(|y| (0..W).map(move |x| (x, y)))
        .filter(|&(x, y)| close(img.pixel(x, y), [255, 255, 255], 0))
        .collect();
    assert_eq!(lit.len(), 36, "a 6 px square");
    let (x, y) = screen(&cam, pos);
    let (mx, my) = (
        lit.iter().map(|q| q.0).sum::<u32>() as f64 / 36.0,
        lit.iter().map(|q| q.1).sum::<u32>() as f64 / 36.0,
    );
    assert!((mx - x as f64).abs() <= 1.0 && (my - y as f64).abs() <= 1.0);
}

#[test]
fn small_points_grow_into_splats_of_their_size() {
    let cam = camera();
    let pos = [0.7, -1.2, 0.2];
    let Some(gpu) = common::cpu() else { return };
    let gp = gpu.renderer.upload_points(&gpu.device, &packed(&[p(pos)]));
    let (x, y) = screen(&cam, pos);
    // (size, round, pixels lit): squares n × n; a round 5 px splat is the 21-pixel disc.
    for (size, round, expected) in [
        (2.0, false, 4),
        (3.0, false, 9),
        (5.0, false, 25),
        (5.0, true, 21),
    ] {
        let style = PointStyle {
            mode: ColourMode::Solid,
            solid: [1.0, 1.0, 1.0],
            size,
            round,
            ..PointStyle::default()
        };
        let img = gpu.render_image([W, H], Some(&gp), &GpuLines::default(), &cam, &style);
        let lit: Vec<(u32, u32)> = (0..H)
            .flat_map(|y| (0..W).map(move |x| (x, y)))
            .filter(|&(x, y)| close(img.pixel(x, y), [255, 255, 255], 0))
            .collect();
        assert_eq!(lit.len(), expected, "size {size} px, round {round}");
        assert!(
            lit.contains(&(x, y)),
            "the splat covers the point's own pixel"
        );
        assert!(
            lit.iter()
                .all(|&(a, b)| a.abs_diff(x) <= 2 && b.abs_diff(y) <= 2)
        );
    }
    // Two points side by side at different depths: where their splats overlap the near one
    // wins, as it would with real quads.
    let eye = cam.eye();
    let near = (eye + (Vector3::new(0.7, -1.2, 0.2) - eye) * 0.5).map(|v| v as f32);
    let mut far = P {
        sensor: 1,
        ..p(pos)
    };
    far.xyz[0] += 0.1; // a pixel or two to the right at this range
    let far_xyz = far.xyz;
    let pts = [
        far,
        P {
            sensor: 0,
            ..p(near.into())
        },
    ];
    let gp = gpu.renderer.upload_points(&gpu.device, &packed(&pts));
    let style = PointStyle {
        mode: ColourMode::Sensor,
        size: 5.0,
        ..PointStyle::default()
    };
    let img = gpu.render_image([W, H], Some(&gp), &GpuLines::default(), &cam, &style);
    let (fx, fy) = screen(&cam, far_xyz);
    assert_ne!((fx, fy), screen(&cam, near.into()));
    assert!(close(
        img.pixel(fx, fy),
        colour::to_bytes(colour::category(0)),
        1
    ));
}

#[test]
fn colour_maps_match_the_legend() {
    let cam = camera();
    // Points spread across the view, large enough that the centre pixel is unambiguous.
    let at = |k: usize| [-6.0 + 3.0 * k as f32, 0.0, 0.0];
    let heights = [-2.0f32, -0.5, 1.0, 2.5, 4.0];
    let intensities = [0.0f32, 40.0, 100.0, 180.0, 255.0];
    let pts: Vec<P> = (0..5)
        .map(|k| P {
            xyz: [at(k)[0], at(k)[1], heights[k]],
            intensity: intensities[k],
            ring: Some(k as u16 * 7),
            ret: (k % 5) as u8,
            sensor: k % 4,
        })
        .collect();
    let packed = packed(&pts);
    let Some(gpu) = common::cpu() else { return };
    let gp = gpu.renderer.upload_points(&gpu.device, &packed);
    for mode in [
        ColourMode::Height,
        ColourMode::Intensity,
        ColourMode::Ring,
        ColourMode::Return,
        ColourMode::Sensor,
        ColourMode::Distance,
    ] {
        let range = match mode {
            ColourMode::Height => (-2.0, 4.0),
            ColourMode::Intensity => (0.0, 255.0),
            _ => (0.0, 8.0),
        };
        let style = PointStyle {
            mode,
            range,
            size: 9.0,
            ..PointStyle::default()
        };
        let img = gpu.render_image([W, H], Some(&gp), &GpuLines::default(), &cam, &style);
        for (k, q) in pts.iter().enumerate() {
            let want = colour::to_bytes(match mode {
                ColourMode::Height => colour::ramp(q.xyz[2], range.0, range.1),
                ColourMode::Intensity => colour::ramp(q.intensity, range.0, range.1),
                ColourMode::Ring => colour::category(u32::from(q.ring.unwrap())),
                ColourMode::Return => colour::category(u32::from(q.ret)),
                ColourMode::Sensor => colour::category(q.sensor as u32),
                _ => {
                    let d = q.xyz.iter().map(|v| v * v).sum::<f32>().sqrt();
                    colour::ramp(d, range.0, range.1)
                }
            });
            let (x, y) = screen(&cam, q.xyz);
            let got = img.pixel(x, y);
            assert!(
                close(got, want, 2),
                "{mode:?} point {k}: got {got:?}, legend says {want:?}"
            );
        }
    }
}

#[test]
fn near_points_hide_far_ones_and_hidden_sensors_vanish() {
    let cam = camera();
    let eye = cam.eye();
    // Two points on one line of sight: 10 m and 30 m from the eye.
    let dir = (Vector3::new(1.0, 2.0, 0.5) - eye).normalize();
    let near = (eye + dir * 10.0).map(|v| v as f32);
    let far = (eye + dir * 30.0).map(|v| v as f32);
    let mut pts = vec![
        P {
            sensor: 1,
            ..p(far.into())
        },
        P {
            sensor: 0,
            ..p(near.into())
        },
    ];
    pts[0].ring = Some(0);
    let style = PointStyle {
        mode: ColourMode::Sensor,
        size: 3.0,
        ..PointStyle::default()
    };
    let Some(gpu) = common::cpu() else { return };
    let gp = gpu.renderer.upload_points(&gpu.device, &packed(&pts));
    let (x, y) = screen(&cam, near.into());
    let img = gpu.render_image([W, H], Some(&gp), &GpuLines::default(), &cam, &style);
    assert!(close(
        img.pixel(x, y),
        colour::to_bytes(colour::category(0)),
        1
    ));
    let hide_near = PointStyle {
        hidden_sensors: 1,
        ..style.clone()
    };
    let img = gpu.render_image([W, H], Some(&gp), &GpuLines::default(), &cam, &hide_near);
    assert!(close(
        img.pixel(x, y),
        colour::to_bytes(colour::category(1)),
        1
    ));
    let hide_both = PointStyle {
        hidden_sensors: 0b11,
        ..style
    };
    let img = gpu.render_image([W, H], Some(&gp), &GpuLines::default(), &cam, &hide_both);
    assert!(close(img.pixel(x, y), background(&hide_both), 0));
}

#[test]
fn sizes_in_metres_shrink_with_distance() {
    let cam = camera();
    let eye = cam.eye();
    let style = PointStyle {
        mode: ColourMode::Solid,
        solid: [1.0; 3],
        size: 1.0,
        size_in_metres: true,
        max_px: 100.0,
        ..PointStyle::default()
    };
    let width = |d: f64| {
        let q = (eye + (cam.target - eye).normalize() * d).map(|v| v as f32);
        let img = render(&packed(&[p(q.into())]), &Overlay::default(), &cam, &style)?;
        let lit = img.rgba.chunks(4).filter(|c| c[0] == 255).count();
        Some((lit as f64).sqrt())
    };
    let (Some(w10), Some(w40)) = (width(10.0), width(40.0)) else {
        return;
    };
    // 1 m across at 10 m: (H / 2) / tan(25°) / 10 ≈ 21.4 px; a quarter of that at 40 m.
    let f = H as f64 / 2.0 / (25f64.to_radians().tan());
    assert!((w10 - f / 10.0).abs() <= 1.0, "{w10}");
    assert!((w10 / w40 - 4.0).abs() < 0.7, "{w10} {w40}");
}

#[test]
fn lines_are_drawn_in_the_same_space() {
    let cam = camera();
    let mut o = Overlay::default();
    o.segment([-3.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0, 255, 0, 255]);
    let style = PointStyle::default();
    let Some(img) = render(&PackedPoints::default(), &o, &cam, &style) else {
        return;
    };
    let (x, y) = screen(&cam, [0.0, 0.0, 0.0]);
    let hit = (y.saturating_sub(1)..=y + 1).any(|yy| close(img.pixel(x, yy), [0, 255, 0], 2));
    assert!(hit, "{:?}", img.pixel(x, y));
}

#[test]
fn eye_dome_lighting_outlines_and_keeps_flat_interiors() {
    let cam = camera();
    // A dense flat patch facing the camera.
    let mut pts = Vec::new();
    for i in 0..40 {
        for j in 0..40 {
            pts.push(p([-2.0 + i as f32 * 0.1, 0.0, -1.0 + j as f32 * 0.1]));
        }
    }
    let base = PointStyle {
        mode: ColourMode::Solid,
        solid: [1.0; 3],
        size: 6.0,
        ..PointStyle::default()
    };
    let edl = PointStyle {
        edl_strength: 1.0,
        ..base.clone()
    };
    let pk = packed(&pts);
    let (Some(a), Some(b)) = (
        render(&pk, &Overlay::default(), &cam, &base),
        render(&pk, &Overlay::default(), &cam, &edl),
    ) else {
        return;
    };
    let (x, y) = screen(&cam, [0.0, 0.0, 0.0]);
    assert_eq!(a.pixel(x, y)[0], 255);
    assert!(
        b.pixel(x, y)[0] > 200,
        "interior stays bright: {:?}",
        b.pixel(x, y)
    );
    let (ex, ey) = screen(&cam, [-2.0, 0.0, 0.0]);
    let darkest = (ex.saturating_sub(6)..ex + 6)
        .filter(|&xx| a.pixel(xx, ey)[0] == 255)
        .map(|xx| b.pixel(xx, ey)[0])
        .min();
    assert!(
        darkest.is_some_and(|v| v < 200),
        "edge darkened: {darkest:?}"
    );
}

#[test]
fn no_adapter_is_a_sentence() {
    let e = tiepoint_render::AdapterError::None { cpu_only: true };
    let text = e.to_string();
    assert!(text.contains("mesa-vulkan-drivers"), "{text}");
}

/// A view steps through frames: each one is written into the buffers of the last (no buffer
/// made and freed per frame), and what is drawn is the new frame's points, not the last's.
#[test]
fn frames_are_written_into_the_same_buffers_and_draw_as_their_own() {
    let Some(gpu) = common::cpu() else {
        return;
    };
    let cam = camera();
    let style = PointStyle {
        mode: ColourMode::Solid,
        solid: [1.0, 1.0, 1.0],
        size: 1.0,
        ..PointStyle::default()
    };
    let frame = |at: [f32; 3], n: usize| {
        // `n` points, all at `at`: one lit pixel.
        packed(&(0..n).map(|_| p(at)).collect::<Vec<_>>())
    };
    let (a, b) = ([1.3, 2.1, 0.4], [-2.0, 1.0, 0.0]);
    let mut gp = None;
    gpu.renderer
        .update_points(&gpu.device, &gpu.queue, &mut gp, &frame(a, 1000));
    let room = gp.as_ref().unwrap().allocated_bytes();
    assert!(room >= 1000 * 16, "{room}");
    let lit_at = |gp: &Option<tiepoint_render::GpuPoints>| {
        let img = gpu.render_image([W, H], gp.as_ref(), &Default::default(), &cam, &style);
        (0..H)
            .flat_map(|y| (0..W).map(move |x| (x, y)))
            .filter(|&(x, y)| close(img.pixel(x, y), [255, 255, 255], 0))
            .collect::<Vec<_>>()
    };
    assert_eq!(lit_at(&gp), vec![screen(&cam, a)]);
    // Frames a little smaller or larger fit the room made for the first.
    for (k, n) in [950, 1100, 1000, 1200].into_iter().enumerate() {
        let at = if k % 2 == 0 { b } else { a };
        gpu.renderer
            .update_points(&gpu.device, &gpu.queue, &mut gp, &frame(at, n));
        assert_eq!(gp.as_ref().unwrap().allocated_bytes(), room, "frame {k}");
        assert_eq!(gp.as_ref().unwrap().len(), n);
        assert_eq!(lit_at(&gp), vec![screen(&cam, at)], "frame {k}");
    }
    // One far larger gets buffers of its own; after it, a small one gives the room back.
    gpu.renderer
        .update_points(&gpu.device, &gpu.queue, &mut gp, &frame(b, 10_000));
    assert!(gp.as_ref().unwrap().allocated_bytes() >= 10_000 * 16);
    gpu.renderer
        .update_points(&gpu.device, &gpu.queue, &mut gp, &frame(a, 100));
    assert!(gp.as_ref().unwrap().allocated_bytes() < 1000 * 16);
    assert_eq!(lit_at(&gp), vec![screen(&cam, a)]);
}

/// A repaint of an unchanged view only copies its finished image (splats and EDL are made
/// once, when the view is drawn): the copy is the drawn image, pixel for pixel, and stays it
/// however often it is made.
#[test]
fn a_copy_of_the_finished_view_is_the_drawn_image() {
    let Some(gpu) = common::cpu() else {
        return;
    };
    let ps: Vec<P> = (0..400)
        .map(|i| {
            let a = i as f32 * 0.05;
            P {
                intensity: (i % 100) as f32,
                ..p([3.0 * a.cos(), 3.0 * a.sin(), 0.1 * (i % 7) as f32])
            }
        })
        .collect();
    let points = gpu.renderer.upload_points(&gpu.device, &packed(&ps));
    let lines = GpuLines::default();
    let style = PointStyle {
        size: 3.0,
        edl_strength: 1.0,
        ..PointStyle::default()
    };
    let targets = gpu.renderer.targets(&gpu.device, [W, H]);
    let drawn = gpu.image_target([W, H]);
    gpu.draw(&targets, &drawn, Some(&points), &lines, &camera(), &style);
    let drawn = gpu.read(&drawn);
    let lit = (0..H)
        .flat_map(|y| (0..W).map(move |x| (x, y)))
        .filter(|&(x, y)| !close(drawn.pixel(x, y), background(&style), 0))
        .count();
    assert!(lit > 400, "only {lit} pixels lit");
    let copied = gpu.image_target([W, H]);
    for _ in 0..3 {
        gpu.copy(&targets, &copied);
    }
    let copied = gpu.read(&copied);
    assert!(
        copied.rgba == drawn.rgba,
        "the copy differs from the drawn image"
    );
}
