//! The simulated intersection, in the ENU frame of its centre (metres; U = 0 is the road
//! surface, about 1370 m above the WGS 84 ellipsoid): two crossing roads with lanes,
//! markings and crosswalks, raised sidewalks with kerbs, four corner buildings, signal poles
//! with mast arms, light poles, sign posts, trees, hydrants, cabinets, bollards, parked
//! vehicles, and vehicles and pedestrians that move.

use nalgebra::Vector3;
use serde::Serialize;

use crate::rng::{Rng, hash2};

/// Half-widths of the roads: McCarran runs north-south (|E| < 11 m), Evans east-west (|N| < 9 m).
pub const NS_HALF_WIDTH: f64 = 11.0;
/// Half-width of Evans Ave (east-west), m.
pub const EW_HALF_WIDTH: f64 = 9.0;
/// Sidewalk width beyond the road edge, m.
pub const SIDEWALK_WIDTH: f64 = 4.0;
/// Kerb height above the road, m.
pub const KERB_HEIGHT: f64 = 0.15;
/// The site's extent: ±SITE_HALF metres around the centre.
pub const SITE_HALF: f64 = 90.0;

/// What a surface is made of: sets its reflectivity and orthophoto colour.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Material {
    /// Road surface.
    Asphalt,
    /// Lane markings and crosswalks (retro-reflective).
    Paint,
    /// Sidewalks, kerbs.
    Concrete,
    /// Verges.
    Grass,
    /// Building roofs.
    Roof,
    /// Name, e.g. "NE"; also names its files (`ne.pcap`).
    Wall,
    /// Poles, mast arms, cabinets.
    Metal,
    /// Sign faces (retro-reflective).
    Sign,
    /// Tree trunks.
    Bark,
    /// Tree crowns.
    Foliage,
    /// Vehicle bodies.
    CarBody,
    /// Vehicle windows.
    Glass,
    /// Pedestrians.
    Person,
    /// Signal heads and bollards.
    Plastic,
}

impl Material {
    /// Typical Velodyne reflectivity (0–255; > 100 retro-reflective).
    pub fn reflectivity(&self) -> f64 {
        match self {
            Material::Asphalt => 9.0,
            Material::Paint => 70.0,
            Material::Concrete => 35.0,
            Material::Grass => 22.0,
            Material::Roof => 28.0,
            Material::Wall => 45.0,
            Material::Metal => 55.0,
            Material::Sign => 210.0,
            Material::Bark => 18.0,
            Material::Foliage => 26.0,
            Material::CarBody => 40.0,
            Material::Glass => 8.0,
            Material::Person => 20.0,
            Material::Plastic => 30.0,
        }
    }

    /// Colour seen from above in the orthophoto.
    pub fn colour(&self) -> [f64; 3] {
        match self {
            Material::Asphalt => [72.0, 74.0, 78.0],
            Material::Paint => [232.0, 230.0, 220.0],
            Material::Concrete => [188.0, 184.0, 176.0],
            Material::Grass => [92.0, 128.0, 64.0],
            Material::Roof => [140.0, 98.0, 82.0],
            Material::Wall => [170.0, 160.0, 150.0],
            Material::Metal => [120.0, 124.0, 130.0],
            Material::Sign => [40.0, 120.0, 60.0],
            Material::Bark => [90.0, 70.0, 50.0],
            Material::Foliage => [56.0, 96.0, 44.0],
            Material::CarBody => [150.0, 30.0, 36.0],
            Material::Glass => [50.0, 60.0, 70.0],
            Material::Person => [60.0, 60.0, 90.0],
            Material::Plastic => [200.0, 160.0, 40.0],
        }
    }
}

/// A primitive's geometry, ENU m.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Axis-aligned box, min and max corners.
    Box {
        /// Lower corner.
        min: Vector3<f64>,
        /// Upper corner.
        max: Vector3<f64>,
    },
    /// Vertical cylinder: axis through (cx, cy), z from z0 to z1.
    Cylinder {
        /// Axis East, m.
        cx: f64,
        /// Axis North, m.
        cy: f64,
        /// Radius, m.
        r: f64,
        /// Bottom height, m.
        z0: f64,
        /// Top height, m.
        z1: f64,
    },
    /// Sphere (tree crowns).
    Sphere {
        /// Centre.
        c: Vector3<f64>,
        /// Radius, m.
        r: f64,
    },
}

/// One solid of the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Primitive {
    /// Its geometry.
    pub shape: Shape,
    /// What it is made of.
    pub material: Material,
    /// Colour tint for the orthophoto (cars come in colours).
    pub tint: [f64; 3],
}

impl Primitive {
    fn new(shape: Shape, material: Material) -> Self {
        Self {
            shape,
            material,
            tint: material.colour(),
        }
    }

    /// Axis-aligned bounds (min, max).
    pub fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        match self.shape {
            Shape::Box { min, max } => (min, max),
            Shape::Cylinder { cx, cy, r, z0, z1 } => (
                Vector3::new(cx - r, cy - r, z0),
                Vector3::new(cx + r, cy + r, z1),
            ),
            Shape::Sphere { c, r } => (c - Vector3::repeat(r), c + Vector3::repeat(r)),
        }
    }

    /// Nearest ray parameter t in (t_min, t_max) where origin + t·dir hits, and the normal.
    pub fn intersect(
        &self,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t_min: f64,
        t_max: f64,
    ) -> Option<(f64, Vector3<f64>)> {
        match self.shape {
            Shape::Box { min, max } => {
                let (mut t0, mut t1) = (t_min, t_max);
                let mut axis = 0;
                let mut sign = 1.0;
                for k in 0..3 {
                    if d[k].abs() < 1e-15 {
                        if o[k] < min[k] || o[k] > max[k] {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / d[k];
                    let (mut a, mut b) = ((min[k] - o[k]) * inv, (max[k] - o[k]) * inv);
                    let mut s = -1.0;
                    if a > b {
                        std::mem::swap(&mut a, &mut b);
                        s = 1.0;
                    }
                    if a > t0 {
                        t0 = a;
                        axis = k;
                        sign = s;
                    }
                    t1 = t1.min(b);
                    if t0 > t1 {
                        return None;
                    }
                }
                if t0 <= t_min {
                    return None; // starts inside
                }
                let mut n = Vector3::zeros();
                n[axis] = sign;
                Some((t0, n))
            }
            Shape::Cylinder { cx, cy, r, z0, z1 } => {
                let (ox, oy) = (o.x - cx, o.y - cy);
                let a = d.x * d.x + d.y * d.y;
                if a < 1e-15 {
                    return None;
                }
                let b = ox * d.x + oy * d.y;
                let c = ox * ox + oy * oy - r * r;
                let disc = b * b - a * c;
                if disc < 0.0 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                if t <= t_min || t >= t_max {
                    return None;
                }
                let z = o.z + t * d.z;
                if z < z0 || z > z1 {
                    return None;
                }
                let n = Vector3::new(ox + t * d.x, oy + t * d.y, 0.0) / r;
                Some((t, n))
            }
            Shape::Sphere { c, r } => {
                let oc = o - c;
                let b = oc.dot(d);
                let disc = b * b - (oc.norm_squared() - r * r);
                if disc < 0.0 {
                    return None;
                }
                let t = -b - disc.sqrt();
                if t <= t_min || t >= t_max {
                    return None;
                }
                Some((t, (o + t * d - c) / r))
            }
        }
    }

    /// Top height over (e, n), if the primitive covers it from above.
    pub fn top_at(&self, e: f64, n: f64) -> Option<f64> {
        match self.shape {
            Shape::Box { min, max } => {
                (e >= min.x && e <= max.x && n >= min.y && n <= max.y).then_some(max.z)
            }
            Shape::Cylinder { cx, cy, r, z1, .. } => {
                ((e - cx).powi(2) + (n - cy).powi(2) <= r * r).then_some(z1)
            }
            Shape::Sphere { c, r } => {
                let q = r * r - (e - c.x).powi(2) - (n - c.y).powi(2);
                (q >= 0.0).then(|| c.z + q.sqrt())
            }
        }
    }
}

/// A surveyable feature: the point a GNSS rover is held on.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Feature {
    /// Unique id, as in the pairs CSV.
    pub id: String,
    /// Free text, e.g. "kerb corner NE".
    pub label: String,
    /// What kind of feature, e.g. "kerb_corner".
    pub kind: &'static str,
    /// ENU at the site centre, metres.
    pub enu_m: [f64; 3],
    /// For poles: the radius, so the axis can be found from a point cloud.
    pub radius_m: Option<f64>,
}

/// Something that moves in a straight line: a box (vehicle) or a cylinder (pedestrian).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Mover {
    /// "vehicle" or "pedestrian".
    pub kind: &'static str,
    /// Position of the centre at t = 0 (the capture start) and velocity, ENU metres, m/s.
    pub start_m: [f64; 3],
    /// Velocity, ENU m/s.
    pub velocity_mps: [f64; 3],
    /// Half extents (vehicles) or radius in x (pedestrians), metres.
    pub half_m: [f64; 3],
}

impl Mover {
    /// Where the mover is at `t_s` seconds after the capture start.
    pub fn primitive_at(&self, t_s: f64) -> Primitive {
        let c = Vector3::from(self.start_m) + Vector3::from(self.velocity_mps) * t_s;
        let h = Vector3::from(self.half_m);
        if self.kind == "pedestrian" {
            vertical(c.x, c.y, h.x, 0.0, 2.0 * h.z, Material::Person)
        } else {
            Primitive::new(
                Shape::Box {
                    min: Vector3::new(c.x - h.x, c.y - h.y, 0.25),
                    max: Vector3::new(c.x + h.x, c.y + h.y, 2.0 * h.z),
                },
                Material::CarBody,
            )
        }
    }
}

/// The whole site: fixed primitives, movers and the surveyable features.
pub struct Scene {
    /// Everything that does not move.
    pub statics: Vec<Primitive>,
    /// Vehicles and pedestrians.
    pub movers: Vec<Mover>,
    /// Points a rover can be held on.
    pub features: Vec<Feature>,
    grid: Grid,
}

/// Ground material and height at (e, n): roads, markings, crosswalks, sidewalks, grass.
pub fn ground_at(e: f64, n: f64) -> (Material, f64) {
    let in_ns = e.abs() <= NS_HALF_WIDTH;
    let in_ew = n.abs() <= EW_HALF_WIDTH;
    if in_ns || in_ew {
        return (road_marking(e, n).unwrap_or(Material::Asphalt), 0.0);
    }
    let sidewalk =
        e.abs() <= NS_HALF_WIDTH + SIDEWALK_WIDTH || n.abs() <= EW_HALF_WIDTH + SIDEWALK_WIDTH;
    if sidewalk {
        (Material::Concrete, KERB_HEIGHT)
    } else {
        (Material::Grass, 0.10)
    }
}

fn road_marking(e: f64, n: f64) -> Option<Material> {
    let stripe = |v: f64, centre: f64, half: f64| (v - centre).abs() <= half;
    let in_box = e.abs() <= NS_HALF_WIDTH && n.abs() <= EW_HALF_WIDTH;
    // Crosswalks: 3 m wide bands just outside the junction, 0.5 m stripes every 1 m.
    let cw_ns =
        e.abs() <= NS_HALF_WIDTH && (EW_HALF_WIDTH + 0.5..=EW_HALF_WIDTH + 3.5).contains(&n.abs());
    let cw_ew =
        n.abs() <= EW_HALF_WIDTH && (NS_HALF_WIDTH + 0.5..=NS_HALF_WIDTH + 3.5).contains(&e.abs());
    if cw_ns && (e + 100.0).rem_euclid(1.0) < 0.5 {
        return Some(Material::Paint);
    }
    if cw_ew && (n + 100.0).rem_euclid(1.0) < 0.5 {
        return Some(Material::Paint);
    }
    if in_box || cw_ns || cw_ew {
        return None;
    }
    // Stop bars, 0.4 m, beyond the crosswalks on the approach lanes.
    if n.abs() > EW_HALF_WIDTH
        && e.abs() <= NS_HALF_WIDTH
        && stripe(n.abs(), EW_HALF_WIDTH + 4.2, 0.2)
        && e * n.signum() < 0.0
    {
        return Some(Material::Paint);
    }
    if e.abs() > NS_HALF_WIDTH
        && n.abs() <= EW_HALF_WIDTH
        && stripe(e.abs(), NS_HALF_WIDTH + 4.2, 0.2)
        && n * e.signum() > 0.0
    {
        return Some(Material::Paint);
    }
    let dashed = |along: f64| (along + 1000.0).rem_euclid(12.0) < 3.0;
    if e.abs() <= NS_HALF_WIDTH {
        // McCarran: double centre line, dashed lane lines at ±3.7 and ±7.4 m.
        if stripe(e, 0.15, 0.05) || stripe(e, -0.15, 0.05) {
            return Some(Material::Paint);
        }
        if (stripe(e.abs(), 3.7, 0.06) || stripe(e.abs(), 7.4, 0.06)) && dashed(n) {
            return Some(Material::Paint);
        }
        if stripe(e.abs(), NS_HALF_WIDTH - 0.3, 0.06) {
            return Some(Material::Paint);
        }
    } else {
        if stripe(n, 0.15, 0.05) || stripe(n, -0.15, 0.05) {
            return Some(Material::Paint);
        }
        if stripe(n.abs(), 4.2, 0.06) && dashed(e) {
            return Some(Material::Paint);
        }
        if stripe(n.abs(), EW_HALF_WIDTH - 0.3, 0.06) {
            return Some(Material::Paint);
        }
    }
    None
}

impl Scene {
    /// Builds the site for a seed: the layout is fixed (so the features and the survey mean the
    /// same thing for every seed); the seed varies trees, parked and moving traffic.
    pub fn build(seed: u64) -> Self {
        let mut rng = Rng::new(seed);
        let mut s: Vec<Primitive> = Vec::new();
        let mut f: Vec<Feature> = Vec::new();
        let feature = |f: &mut Vec<Feature>,
                       label: String,
                       kind: &'static str,
                       enu: [f64; 3],
                       r: Option<f64>| {
            let id = format!("F{:02}", f.len() + 1);
            f.push(Feature {
                id,
                label,
                kind,
                enu_m: enu,
                radius_m: r,
            });
        };
        let kerb = KERB_HEIGHT;
        // Sidewalk slabs (raised by the kerb) at the four corners and along the legs, and grass
        // beyond them: boxes, so the kerb edge is a real step in the cloud.
        for (se, sn) in [(1.0, 1.0), (-1.0, 1.0), (1.0, -1.0), (-1.0, -1.0)] {
            let e0 = NS_HALF_WIDTH;
            let n0 = EW_HALF_WIDTH;
            let sw = SIDEWALK_WIDTH;
            // Along McCarran (north/south legs) and along Evans (east/west legs).
            let slabs = [
                ((e0, n0), (e0 + sw, SITE_HALF)),
                ((e0 + sw, n0), (SITE_HALF, n0 + sw)),
            ];
            for ((a0, b0), (a1, b1)) in slabs {
                let (x0, x1) = ordered(se * a0, se * a1);
                let (y0, y1) = ordered(sn * b0, sn * b1);
                s.push(Primitive::new(
                    Shape::Box {
                        min: Vector3::new(x0, y0, -0.5),
                        max: Vector3::new(x1, y1, kerb),
                    },
                    Material::Concrete,
                ));
            }
            let (x0, x1) = ordered(se * (e0 + sw), se * SITE_HALF);
            let (y0, y1) = ordered(sn * (n0 + sw), sn * SITE_HALF);
            s.push(Primitive::new(
                Shape::Box {
                    min: Vector3::new(x0, y0, -0.5),
                    max: Vector3::new(x1, y1, 0.10),
                },
                Material::Grass,
            ));
            // Kerb corners: the top edge where the two kerb lines meet.
            let quadrant = match (se > 0.0, sn > 0.0) {
                (true, true) => "NE",
                (false, true) => "NW",
                (true, false) => "SE",
                (false, false) => "SW",
            };
            feature(
                &mut f,
                format!("kerb corner {quadrant}"),
                "kerb_corner",
                [se * e0, sn * n0, kerb],
                None,
            );
        }

        // Corner buildings: footprints set back from the sidewalks; two corners each are
        // surveyed (the ones facing the intersection).
        let buildings = [
            ("NE", 26.0, 24.0, 20.0, 16.0, 7.5),
            ("NW", -48.0, 22.0, 22.0, 18.0, 9.0),
            ("SE", 24.0, -44.0, 18.0, 20.0, 6.0),
            ("SW", -46.0, -42.0, 20.0, 18.0, 8.0),
        ];
        for (q, e0, n0, w, d, h) in buildings {
            let min = Vector3::new(e0, n0, 0.0);
            let max = Vector3::new(e0 + w, n0 + d, h);
            s.push(Primitive::new(Shape::Box { min, max }, Material::Wall));
            // A parapet-less roof: the top face of the same box; give the ortho its colour.
            s.push(Primitive {
                shape: Shape::Box {
                    min: Vector3::new(e0 + 0.3, n0 + 0.3, h),
                    max: Vector3::new(e0 + w - 0.3, n0 + d - 0.3, h + 0.4),
                },
                material: Material::Roof,
                tint: Material::Roof.colour(),
            });
            let near_e = if e0 > 0.0 { e0 } else { e0 + w };
            let near_n = if n0 > 0.0 { n0 } else { n0 + d };
            let far_e = if e0 > 0.0 { e0 + w } else { e0 };
            let far_n = if n0 > 0.0 { n0 + d } else { n0 };
            feature(
                &mut f,
                format!("building {q} near corner"),
                "building_corner",
                [near_e, near_n, 0.10],
                None,
            );
            feature(
                &mut f,
                format!("building {q} east-west corner"),
                "building_corner",
                [far_e, near_n, 0.10],
                None,
            );
            feature(
                &mut f,
                format!("building {q} north-south corner"),
                "building_corner",
                [near_e, far_n, 0.10],
                None,
            );
        }

        // Signal poles with mast arms over the approaches and signal heads.
        for (q, se, sn) in [
            ("NE", 1.0, 1.0),
            ("NW", -1.0, 1.0),
            ("SE", 1.0, -1.0),
            ("SW", -1.0, -1.0),
        ] {
            let (cx, cy) = (se * (NS_HALF_WIDTH + 1.2), sn * (EW_HALF_WIDTH + 1.0));
            let r = 0.16;
            s.push(vertical(cx, cy, r, kerb, 7.0, Material::Metal));
            // Mast arm along E-W over Evans' approach lanes (pointing back across the road).
            let len = 9.0;
            let (x0, x1) = ordered(cx, cx - se * len);
            s.push(Primitive::new(
                Shape::Box {
                    min: Vector3::new(x0, cy - 0.1, 6.4),
                    max: Vector3::new(x1, cy + 0.1, 6.6),
                },
                Material::Metal,
            ));
            for k in [0.45, 0.8] {
                let hx = cx - se * len * k;
                s.push(Primitive::new(
                    Shape::Box {
                        min: Vector3::new(hx - 0.18, cy - 0.18, 5.3),
                        max: Vector3::new(hx + 0.18, cy + 0.18, 6.4),
                    },
                    Material::Plastic,
                ));
            }
            feature(
                &mut f,
                format!("signal pole {q}"),
                "pole",
                [cx, cy, kerb],
                Some(r),
            );
        }

        // Light poles along both roads, at the sidewalk's outer third.
        let mut lights = Vec::new();
        for n in [-64.0, -36.0, 30.0, 58.0] {
            lights.push((NS_HALF_WIDTH + 2.8, n));
            lights.push((-(NS_HALF_WIDTH + 2.8), n + 6.0));
        }
        for e in [-66.0, -40.0, 34.0, 62.0] {
            lights.push((e, EW_HALF_WIDTH + 2.8));
            lights.push((e + 5.0, -(EW_HALF_WIDTH + 2.8)));
        }
        for (k, (cx, cy)) in lights.into_iter().enumerate() {
            let r = 0.12;
            s.push(vertical(cx, cy, r, kerb, 9.0, Material::Metal));
            // Lamp arm towards the road.
            let toward = if cx.abs() > NS_HALF_WIDTH + 1.0 && cy.abs() > EW_HALF_WIDTH + 5.0 {
                Vector3::new(-cx.signum(), 0.0, 0.0)
            } else {
                Vector3::new(0.0, -cy.signum(), 0.0)
            };
            let a = Vector3::new(cx, cy, 8.8);
            let b = a + toward * 2.0;
            s.push(Primitive::new(
                Shape::Box {
                    min: a.inf(&b) - Vector3::new(0.08, 0.08, 0.0),
                    max: a.sup(&b) + Vector3::new(0.08, 0.08, 0.2),
                },
                Material::Metal,
            ));
            feature(
                &mut f,
                format!("light pole {}", k + 1),
                "pole",
                [cx, cy, kerb],
                Some(r),
            );
        }

        // Sign posts with retro-reflective plates.
        let signs = [
            (NS_HALF_WIDTH + 0.8, 22.0),
            (-(NS_HALF_WIDTH + 0.8), -20.0),
            (NS_HALF_WIDTH + 0.9, -26.0),
            (-(NS_HALF_WIDTH + 0.9), 27.0),
            (24.0, EW_HALF_WIDTH + 0.8),
            (-22.0, -(EW_HALF_WIDTH + 0.8)),
            (-28.0, EW_HALF_WIDTH + 0.9),
            (27.0, -(EW_HALF_WIDTH + 0.9)),
        ];
        for (k, (cx, cy)) in signs.into_iter().enumerate() {
            let r = 0.05;
            s.push(vertical(cx, cy, r, kerb, 2.9, Material::Metal));
            let facing_ns = cx.abs() > NS_HALF_WIDTH;
            let (hx, hy) = if facing_ns {
                (0.38, 0.03)
            } else {
                (0.03, 0.38)
            };
            s.push(Primitive::new(
                Shape::Box {
                    min: Vector3::new(cx - hx, cy - hy, 2.1),
                    max: Vector3::new(cx + hx, cy + hy, 2.85),
                },
                Material::Sign,
            ));
            feature(
                &mut f,
                format!("sign post {}", k + 1),
                "pole",
                [cx, cy, kerb],
                Some(r),
            );
        }

        // Hydrants, signal cabinets and bollards.
        for (k, (cx, cy)) in [
            (NS_HALF_WIDTH + 1.5, 40.0),
            (-(NS_HALF_WIDTH + 1.5), -44.0),
            (46.0, -(EW_HALF_WIDTH + 1.5)),
        ]
        .into_iter()
        .enumerate()
        {
            s.push(vertical(cx, cy, 0.14, kerb, 0.9, Material::Plastic));
            feature(
                &mut f,
                format!("hydrant {}", k + 1),
                "pole",
                [cx, cy, kerb],
                Some(0.14),
            );
        }
        for (q, cx, cy) in [
            ("NE", NS_HALF_WIDTH + 3.0, EW_HALF_WIDTH + 3.2),
            ("SW", -(NS_HALF_WIDTH + 3.0), -(EW_HALF_WIDTH + 3.2)),
        ] {
            let (hx, hy) = (0.5, 0.3);
            s.push(Primitive::new(
                Shape::Box {
                    min: Vector3::new(cx - hx, cy - hy, kerb),
                    max: Vector3::new(cx + hx, cy + hy, 1.5),
                },
                Material::Metal,
            ));
            // The cabinet's corner nearest the intersection centre.
            feature(
                &mut f,
                format!("cabinet {q} corner"),
                "cabinet_corner",
                [cx - cx.signum() * hx, cy - cy.signum() * hy, kerb],
                None,
            );
        }
        for (k, (cx, cy)) in [
            (NS_HALF_WIDTH + 0.4, EW_HALF_WIDTH + 4.5),
            (-(NS_HALF_WIDTH + 0.4), EW_HALF_WIDTH + 4.5),
            (NS_HALF_WIDTH + 0.4, -(EW_HALF_WIDTH + 4.5)),
            (-(NS_HALF_WIDTH + 0.4), -(EW_HALF_WIDTH + 4.5)),
        ]
        .into_iter()
        .enumerate()
        {
            s.push(vertical(cx, cy, 0.1, kerb, 1.0, Material::Metal));
            feature(
                &mut f,
                format!("bollard {}", k + 1),
                "pole",
                [cx, cy, kerb],
                Some(0.1),
            );
        }

        // Trees on the grass: trunk and crown, placed by the seed away from everything else.
        let mut placed = 0;
        while placed < 18 {
            let e = rng.range(-SITE_HALF + 5.0, SITE_HALF - 5.0);
            let n = rng.range(-SITE_HALF + 5.0, SITE_HALF - 5.0);
            let on_grass = e.abs() > NS_HALF_WIDTH + SIDEWALK_WIDTH + 2.0
                && n.abs() > EW_HALF_WIDTH + SIDEWALK_WIDTH + 2.0;
            let clear = s.iter().all(|p| {
                let (lo, hi) = p.bounds();
                hi.z < 0.2 || e < lo.x - 3.5 || e > hi.x + 3.5 || n < lo.y - 3.5 || n > hi.y + 3.5
            });
            if !(on_grass && clear) {
                continue;
            }
            let h = rng.range(2.2, 3.0);
            let r = rng.range(1.8, 3.0);
            s.push(vertical(e, n, 0.2, 0.1, h + 0.5, Material::Bark));
            s.push(Primitive::new(
                Shape::Sphere {
                    c: Vector3::new(e, n, h + r * 0.8),
                    r,
                },
                Material::Foliage,
            ));
            placed += 1;
        }

        // Parked vehicles in lots behind the sidewalks, colours by the seed.
        let lots = [
            (40.0, 6.0 + EW_HALF_WIDTH + 6.0),
            (-60.0, EW_HALF_WIDTH + 7.0),
            (-30.0, -(EW_HALF_WIDTH + 8.0)),
            (55.0, -(EW_HALF_WIDTH + 7.5)),
        ];
        for (e0, n0) in lots {
            for k in 0..4 {
                if rng.uniform() < 0.25 {
                    continue;
                }
                let cx = e0 + k as f64 * 2.8;
                let min = Vector3::new(cx - 0.9, n0 - 2.25, 0.35);
                let max = Vector3::new(cx + 0.9, n0 + 2.25, 1.45);
                let tint = [
                    rng.range(30.0, 220.0),
                    rng.range(30.0, 220.0),
                    rng.range(30.0, 220.0),
                ];
                s.push(Primitive {
                    shape: Shape::Box { min, max },
                    material: Material::CarBody,
                    tint,
                });
                s.push(Primitive {
                    shape: Shape::Box {
                        min: Vector3::new(cx - 0.8, n0 - 1.0, 1.45),
                        max: Vector3::new(cx + 0.8, n0 + 0.9, 1.9),
                    },
                    material: Material::Glass,
                    tint: Material::Glass.colour(),
                });
            }
        }

        // Moving traffic and pedestrians: they make frames differ.
        let mut movers = Vec::new();
        for k in 0..4 {
            let lane = [-9.2, -5.5, 5.5, 9.2][k];
            let dir = if lane > 0.0 { 1.0 } else { -1.0 };
            let speed = rng.range(9.0, 15.0);
            let start_n = -dir * rng.range(10.0, 50.0);
            movers.push(Mover {
                kind: "vehicle",
                start_m: [lane, start_n, 0.0],
                velocity_mps: [0.0, dir * speed, 0.0],
                half_m: [0.9, 2.3, 0.8],
            });
        }
        for k in 0..2 {
            let lane = [-2.0, 2.0][k];
            let dir = if lane > 0.0 { -1.0 } else { 1.0 };
            let speed = rng.range(8.0, 13.0);
            movers.push(Mover {
                kind: "vehicle",
                start_m: [-dir * rng.range(15.0, 45.0), lane, 0.0],
                velocity_mps: [dir * speed, 0.0, 0.0],
                half_m: [2.3, 0.9, 0.75],
            });
        }
        for k in 0..3 {
            let e = [-6.0, 3.0, 7.5][k];
            let n = EW_HALF_WIDTH + 2.0;
            let dir = if k % 2 == 0 { 1.0 } else { -1.0 };
            movers.push(Mover {
                kind: "pedestrian",
                start_m: [e, dir * n, 0.0],
                velocity_mps: [0.0, -dir * rng.range(1.1, 1.6), 0.0],
                half_m: [0.25, 0.25, 0.86],
            });
        }

        let grid = Grid::build(&s);
        Self {
            statics: s,
            movers,
            features: f,
            grid,
        }
    }

    /// Nearest hit of a ray (unit `dir`) within `max_range`, at `t_s` seconds after the
    /// capture start: distance, material, surface normal.
    pub fn cast(
        &self,
        origin: &Vector3<f64>,
        dir: &Vector3<f64>,
        max_range: f64,
        t_s: f64,
    ) -> Option<(f64, Material, Vector3<f64>)> {
        let mut best: Option<(f64, Material, Vector3<f64>)> = None;
        let mut t_max = max_range;
        // The road surface (z = 0) under everything else.
        if dir.z < -1e-9 {
            let t = -origin.z / dir.z;
            if t > 0.0 && t < t_max {
                let p = origin + dir * t;
                let (m, _) = ground_at(p.x, p.y);
                if p.x.abs() <= SITE_HALF && p.y.abs() <= SITE_HALF {
                    best = Some((
                        t,
                        if matches!(m, Material::Paint) {
                            m
                        } else {
                            Material::Asphalt
                        },
                        Vector3::z(),
                    ));
                    t_max = t;
                }
            }
        }
        self.grid.visit(origin, dir, t_max, |idx, t_limit| {
            let p = &self.statics[idx];
            if let Some((t, n)) =
                p.intersect(origin, dir, 1e-6, t_limit.min(best.map_or(t_max, |b| b.0)))
            {
                best = Some((t, p.material, n));
            }
            best.map(|b| b.0)
        });
        for m in &self.movers {
            let p = m.primitive_at(t_s);
            if let Some((t, n)) = p.intersect(origin, dir, 1e-6, best.map_or(t_max, |b| b.0)) {
                best = Some((t, p.material, n));
            }
        }
        best
    }

    /// Top-down colour at (e, n) for the orthophoto (parked things only: imagery is older
    /// than the capture), with a soft shadow from the sun.
    pub fn ortho_colour(&self, e: f64, n: f64, sun: &Vector3<f64>) -> [f64; 3] {
        let (ground, gz) = ground_at(e, n);
        let mut top = (gz, ground.colour());
        for &idx in self.grid.cell_items(e, n) {
            let p = &self.statics[idx];
            if let Some(z) = p.top_at(e, n)
                && z > top.0 + 1e-6
            {
                top = (z, p.tint);
            }
        }
        let mut c = top.1;
        // Texture: per-10 cm hash noise, stronger on grass and foliage.
        let grain = hash2((e * 10.0).floor() as i64, (n * 10.0).floor() as i64, 7) - 0.5;
        for v in c.iter_mut() {
            *v *= 1.0 + 0.12 * grain;
        }
        let origin = Vector3::new(e, n, top.0 + 0.02);
        let shadowed = self.grid.any_hit(origin, *sun, 40.0, |idx, t_limit| {
            self.statics[idx]
                .intersect(&origin, sun, 1e-6, t_limit)
                .is_some()
        });
        if shadowed {
            for v in c.iter_mut() {
                *v *= 0.55;
            }
        }
        c
    }
}

/// A vertical cylinder (pole, post, trunk) from z0 to z1.
fn vertical(cx: f64, cy: f64, r: f64, z0: f64, z1: f64, material: Material) -> Primitive {
    Primitive::new(Shape::Cylinder { cx, cy, r, z0, z1 }, material)
}

fn ordered(a: f64, b: f64) -> (f64, f64) {
    if a <= b { (a, b) } else { (b, a) }
}

/// A uniform 2-D grid over the site holding the primitives whose footprint overlaps each
/// cell; rays walk it cell by cell (Amanatides & Woo).
struct Grid {
    cell: f64,
    n: usize,
    cells: Vec<Vec<usize>>,
    /// Primitives that stick out of the site (none today, kept for safety): tested always.
    outside: Vec<usize>,
}

impl Grid {
    fn build(prims: &[Primitive]) -> Self {
        let cell = 2.0;
        let n = (2.0 * SITE_HALF / cell).ceil() as usize;
        let mut cells = vec![Vec::new(); n * n];
        let mut outside = Vec::new();
        let idx = |v: f64| ((v + SITE_HALF) / cell).floor();
        for (k, p) in prims.iter().enumerate() {
            let (lo, hi) = p.bounds();
            let (x0, x1, y0, y1) = (idx(lo.x), idx(hi.x), idx(lo.y), idx(hi.y));
            if x0 < 0.0 || y0 < 0.0 || x1 >= n as f64 || y1 >= n as f64 {
                outside.push(k);
            }
            for x in x0.max(0.0) as usize..=(x1.min(n as f64 - 1.0).max(0.0) as usize) {
                for y in y0.max(0.0) as usize..=(y1.min(n as f64 - 1.0).max(0.0) as usize) {
                    cells[y * n + x].push(k);
                }
            }
        }
        Self {
            cell,
            n,
            cells,
            outside,
        }
    }

    fn cell_items(&self, e: f64, n: f64) -> &[usize] {
        let x = ((e + SITE_HALF) / self.cell).floor();
        let y = ((n + SITE_HALF) / self.cell).floor();
        if x < 0.0 || y < 0.0 || x >= self.n as f64 || y >= self.n as f64 {
            return &[];
        }
        &self.cells[y as usize * self.n + x as usize]
    }

    /// Calls `f(primitive, t_limit)` for the primitives along the ray, cell by cell, until the
    /// ray leaves the grid, passes `t_max`, or `f` returns a hit nearer than the next cell.
    fn visit(
        &self,
        o: &Vector3<f64>,
        d: &Vector3<f64>,
        t_max: f64,
        mut f: impl FnMut(usize, f64) -> Option<f64>,
    ) {
        for &k in &self.outside {
            f(k, t_max);
        }
        let (dx, dy) = (d.x, d.y);
        let to_cell = |v: f64| (v + SITE_HALF) / self.cell;
        // Enter the grid.
        let mut t = 0.0f64;
        let (gx, gy) = (to_cell(o.x), to_cell(o.y));
        if !(0.0..self.n as f64).contains(&gx) || !(0.0..self.n as f64).contains(&gy) {
            let mut t_in: f64 = 0.0;
            let mut t_out = t_max;
            for (p, dv) in [(o.x, dx), (o.y, dy)] {
                if dv.abs() < 1e-15 {
                    if !(-SITE_HALF..=SITE_HALF).contains(&p) {
                        return;
                    }
                    continue;
                }
                let (a, b) = ((-SITE_HALF - p) / dv, (SITE_HALF - p) / dv);
                t_in = t_in.max(a.min(b));
                t_out = t_out.min(a.max(b));
            }
            if t_in > t_out {
                return;
            }
            t = t_in + 1e-9;
        }
        let p = o + d * t;
        let mut x = (to_cell(p.x).floor() as i64).clamp(0, self.n as i64 - 1);
        let mut y = (to_cell(p.y).floor() as i64).clamp(0, self.n as i64 - 1);
        let step_x = if dx > 0.0 { 1 } else { -1 };
        let step_y = if dy > 0.0 { 1 } else { -1 };
        let next_boundary =
            |c: i64, step: i64| -SITE_HALF + self.cell * (c + if step > 0 { 1 } else { 0 }) as f64;
        let mut t_next_x = if dx.abs() > 1e-15 {
            (next_boundary(x, step_x) - o.x) / dx
        } else {
            f64::INFINITY
        };
        let mut t_next_y = if dy.abs() > 1e-15 {
            (next_boundary(y, step_y) - o.y) / dy
        } else {
            f64::INFINITY
        };
        let dt_x = if dx.abs() > 1e-15 {
            self.cell / dx.abs()
        } else {
            f64::INFINITY
        };
        let dt_y = if dy.abs() > 1e-15 {
            self.cell / dy.abs()
        } else {
            f64::INFINITY
        };
        loop {
            let t_cell_end = t_next_x.min(t_next_y).min(t_max);
            let mut nearest: Option<f64> = None;
            for &k in &self.cells[y as usize * self.n + x as usize] {
                // A primitive spanning several cells is tested again: cheaper than remembering.
                if let Some(hit) = f(k, t_max) {
                    nearest = Some(nearest.map_or(hit, |n: f64| n.min(hit)));
                }
            }
            if nearest.is_some_and(|h| h <= t_cell_end) || t_cell_end >= t_max {
                return;
            }
            if t_next_x < t_next_y {
                x += step_x;
                t_next_x += dt_x;
            } else {
                y += step_y;
                t_next_y += dt_y;
            }
            if x < 0 || y < 0 || x >= self.n as i64 || y >= self.n as i64 {
                return;
            }
        }
    }

    fn any_hit(
        &self,
        o: Vector3<f64>,
        d: Vector3<f64>,
        t_max: f64,
        hit: impl Fn(usize, f64) -> bool,
    ) -> bool {
        let mut found = false;
        self.visit(&o, &d, t_max, |k, limit| {
            if !found && hit(k, limit) {
                found = true;
            }
            found.then_some(0.0)
        });
        found
    }
}
