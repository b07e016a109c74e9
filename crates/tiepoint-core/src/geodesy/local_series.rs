//! Fast mapping of many points near one place: a smooth function of ENU coordinates
//! (geodetic latitude/longitude/height, UTM easting/northing) replaced by its second-order
//! Taylor expansion at the frame origin. The third-order remainder is about d³/R²: 0.7 µm at
//! 300 m, which is where the series is used; farther points take the exact path.
//! Coefficients come from central differences of the exact function (steps of 50 m, whose
//! own error is far below the remainder).

use nalgebra::Vector3;

/// f(p) ≈ c + g·p + ½ pᵀ H p for each of three outputs.
#[derive(Clone, Debug)]
pub struct QuadraticSeries {
    c: [f64; 3],
    g: [[f64; 3]; 3],
    h: [[[f64; 3]; 3]; 3],
    radius_m: f64,
}

impl QuadraticSeries {
    /// Expands `f` about the origin; valid (sub-micrometre) within `radius_m` ≤ 300 m.
    pub fn fit(f: impl Fn(&Vector3<f64>) -> [f64; 3], radius_m: f64) -> Self {
        let s = 50.0;
        let e = |k: usize| {
            let mut v = Vector3::zeros();
            v[k] = s;
            v
        };
        let c = f(&Vector3::zeros());
        let mut g = [[0.0; 3]; 3];
        let mut h = [[[0.0; 3]; 3]; 3];
        #[allow(clippy::needless_range_loop)] // a and b index three arrays at once
        for a in 0..3 {
            let (fp, fm) = (f(&e(a)), f(&-e(a)));
            for o in 0..3 {
                g[o][a] = (fp[o] - fm[o]) / (2.0 * s);
                h[o][a][a] = (fp[o] - 2.0 * c[o] + fm[o]) / (s * s);
            }
            for b in a + 1..3 {
                let (pp, pm, mp, mm) = (
                    f(&(e(a) + e(b))),
                    f(&(e(a) - e(b))),
                    f(&(-e(a) + e(b))),
                    f(&(-e(a) - e(b))),
                );
                for o in 0..3 {
                    let v = (pp[o] - pm[o] - mp[o] + mm[o]) / (4.0 * s * s);
                    h[o][a][b] = v;
                    h[o][b][a] = v;
                }
            }
        }
        Self { c, g, h, radius_m }
    }

    /// Geodetic (lat °, lon °, h m) of ENU points of `frame`. The radius shrinks towards the
    /// poles, where the longitude's third derivatives grow with tan²φ: 300 m·cos^(2/3)φ keeps
    /// the remainder under a micrometre (250 m at Reno, 60 m at 85°).
    pub fn geodetic_about(frame: &super::LocalFrame) -> Self {
        let radius = 300.0
            * frame
                .origin()
                .lat_deg
                .to_radians()
                .cos()
                .abs()
                .powf(2.0 / 3.0);
        Self::fit(
            |p| {
                let g = frame.reverse(p);
                [g.lat_deg, g.lon_deg, g.h_m]
            },
            radius,
        )
    }

    /// Horizontal distance from the origin (m) within which the series is used.
    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }

    /// The series value, or `None` beyond its radius (use the exact function there).
    /// Always inlined: it runs per point of every mapped cloud, and a call through memory
    /// stalls on the point just computed.
    #[inline(always)]
    pub fn eval(&self, p: &Vector3<f64>) -> Option<[f64; 3]> {
        if p.norm_squared() > self.radius_m * self.radius_m {
            return None;
        }
        let mut out = [0.0; 3];
        for (o, v) in out.iter_mut().enumerate() {
            let g = &self.g[o];
            let h = &self.h[o];
            let lin = g[0] * p.x + g[1] * p.y + g[2] * p.z;
            let quad = h[0][0] * p.x * p.x
                + h[1][1] * p.y * p.y
                + h[2][2] * p.z * p.z
                + 2.0 * (h[0][1] * p.x * p.y + h[0][2] * p.x * p.z + h[1][2] * p.y * p.z);
            *v = self.c[o] + lin + 0.5 * quad;
        }
        Some(out)
    }
}
