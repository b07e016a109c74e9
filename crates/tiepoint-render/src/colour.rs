//! Colour modes and maps. The shader (`shaders/points.wgsl`) and these functions compute the
//! same colours, so the legend drawn by the UI matches the points (a render test checks it).

/// What colours a point. The numbers are the shader's mode codes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ColourMode {
    /// One colour for every point (`PointStyle::solid`).
    Solid = 0,
    /// Intensity ramp.
    Intensity = 1,
    /// Height (z) ramp, m.
    Height = 2,
    /// A colour per laser ring.
    Ring = 3,
    /// A colour per return type.
    Return = 4,
    /// The file's own colours (white where none).
    Rgb = 5,
    /// Distance from the sensor ramp, m.
    Distance = 6,
    /// A colour per sensor.
    Sensor = 7,
}

impl ColourMode {
    /// Every mode, in the order the UI lists them.
    pub const ALL: [ColourMode; 8] = [
        Self::Intensity,
        Self::Height,
        Self::Distance,
        Self::Ring,
        Self::Return,
        Self::Rgb,
        Self::Sensor,
        Self::Solid,
    ];

    /// Lower-case name, e.g. "intensity".
    pub fn name(self) -> &'static str {
        match self {
            Self::Solid => "solid",
            Self::Intensity => "intensity",
            Self::Height => "height",
            Self::Ring => "ring",
            Self::Return => "return",
            Self::Rgb => "RGB",
            Self::Distance => "distance",
            Self::Sensor => "sensor",
        }
    }

    /// A continuous scalar shown on a colour ramp (else categories or stored colours).
    pub fn is_ramp(self) -> bool {
        matches!(self, Self::Intensity | Self::Height | Self::Distance)
    }

    /// Unit of the ramp's values, for the legend.
    pub fn unit(self) -> &'static str {
        match self {
            Self::Height | Self::Distance => "m",
            _ => "",
        }
    }
}

fn clamp01(x: f32) -> f32 {
    if x.is_nan() { 0.0 } else { x.clamp(0.0, 1.0) }
}

/// The "turbo" rainbow (a 6th-order polynomial fit of Google's published map), 0..1 → RGB.
pub fn turbo(x: f32) -> [f32; 3] {
    let x = clamp01(x);
    let (x2, x3) = (x * x, x * x * x);
    let (x4, x5) = (x2 * x2, x2 * x3);
    let poly =
        |c: [f32; 6]| clamp01(c[0] + c[1] * x + c[2] * x2 + c[3] * x3 + c[4] * x4 + c[5] * x5);
    [
        poly([
            0.135_721_38,
            4.615_392_6,
            -42.660_32,
            132.131_08,
            -152.942_39,
            59.286_38,
        ]),
        poly([
            0.091_402_61,
            2.194_188_4,
            4.842_966_6,
            -14.185_033,
            4.277_298_6,
            2.829_566,
        ]),
        poly([
            0.106_673_3,
            12.641_946,
            -60.582_05,
            110.362_77,
            -89.903_11,
            27.348_25,
        ]),
    ]
}

/// Category `k` → a distinct colour: hues spaced by the golden angle, fixed saturation.
pub fn category(k: u32) -> [f32; 3] {
    let h = (k as f32 * 0.618_034).fract() * 6.0;
    let (s, v) = (0.65f32, 0.95f32);
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let m = v - c;
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    [r + m, g + m, b + m]
}

/// The ramp colour of `value` on [min, max].
pub fn ramp(value: f32, min: f32, max: f32) -> [f32; 3] {
    let span = max - min;
    turbo(if span.abs() < 1e-12 {
        0.5
    } else {
        (value - min) / span
    })
}

/// A point's colour on the CPU, as the point shader gives it (the map's overlay of the
/// cloud): `value` on the ramp over `range` for the ramp modes (intensity, height, distance),
/// the attribute word's ring, return or sensor as categories, the file's own colour.
pub fn of_point(
    mode: ColourMode,
    attributes: u32,
    value: f32,
    range: (f32, f32),
    rgb: [u8; 3],
    solid: [f32; 3],
) -> [f32; 3] {
    match mode {
        ColourMode::Intensity | ColourMode::Height | ColourMode::Distance => {
            ramp(value, range.0, range.1)
        }
        ColourMode::Ring => category((attributes >> 16) & 255),
        ColourMode::Return => category((attributes >> 24) & 7),
        ColourMode::Sensor => category((attributes >> 27) & 15),
        ColourMode::Rgb => rgb.map(|c| f32::from(c) / 255.0),
        ColourMode::Solid => solid,
    }
}

/// 0..1 RGB → bytes, rounding as the GPU's unorm8 conversion does.
pub fn to_bytes(c: [f32; 3]) -> [u8; 3] {
    c.map(|v| (clamp01(v) * 255.0).round() as u8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn turbo_runs_blue_to_red_inside_the_unit_cube() {
        let lo = turbo(0.15);
        let hi = turbo(1.0);
        assert!(lo[2] > lo[0], "low end is blue-ish: {lo:?}");
        assert!(hi[0] > hi[2], "high end is red-ish: {hi:?}");
        for i in 0..=100 {
            for c in turbo(i as f32 / 100.0) {
                assert!((0.0..=1.0).contains(&c));
            }
        }
        assert_eq!(turbo(f32::NAN), turbo(0.0));
        assert_eq!(ramp(3.0, 3.0, 3.0), turbo(0.5));
    }

    /// The CPU colouring (the map's overlay) reads the attribute word as the point shader
    /// does: ring, return and sensor as categories, ramps over their range, RGB as stored.
    #[test]
    fn a_point_is_coloured_on_the_cpu_as_the_shader_colours_it() {
        let a = tiepoint_pick::points::pack_attributes(40.0, Some(7), 2, 3, false);
        let solid = [0.1, 0.2, 0.3];
        let rgb = [10, 128, 255];
        let of = |m| of_point(m, a, 5.0, (0.0, 10.0), rgb, solid);
        assert_eq!(of(ColourMode::Ring), category(7));
        assert_eq!(of(ColourMode::Return), category(2));
        assert_eq!(of(ColourMode::Sensor), category(3));
        assert_eq!(of(ColourMode::Height), turbo(0.5));
        assert_eq!(of(ColourMode::Solid), solid);
        assert_eq!(to_bytes(of(ColourMode::Rgb)), rgb);
    }

    #[test]
    fn categories_differ() {
        let cs: Vec<[u8; 3]> = (0..16).map(|k| to_bytes(category(k))).collect();
        for i in 0..cs.len() {
            for j in 0..i {
                let d: i32 = (0..3)
                    .map(|c| (cs[i][c] as i32 - cs[j][c] as i32).abs())
                    .sum();
                assert!(d > 20, "{i} and {j} look alike: {:?} {:?}", cs[i], cs[j]);
            }
        }
    }
}
