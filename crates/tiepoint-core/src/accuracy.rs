//! How well a calibration fits and where its heights come from: the vocabulary the fit
//! ([`crate::calibrate`]) computes and its document ([`crate::calibration`]) records, kept
//! apart so that neither module needs the other's.

use serde::{Deserialize, Serialize};

use crate::geodesy::GeoidModel;

/// Where a calibration's heights come from: the document's `vertical`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VerticalSource {
    /// Fit pairs with ellipsoidal heights.
    Pairs,
    /// The frame origin's height, given by the user.
    Origin,
    /// The ground's height, given by the user, plus the sensor's height above it.
    Ground,
    /// Nothing: heights are relative to h = 0 m and wrong by the site's height.
    Unknown,
}

impl VerticalSource {
    /// The name in documents.
    pub fn name(self) -> &'static str {
        match self {
            VerticalSource::Pairs => "pairs",
            VerticalSource::Origin => "origin",
            VerticalSource::Ground => "ground",
            VerticalSource::Unknown => "unknown",
        }
    }

    /// Reads [`Self::name`].
    pub fn parse(text: &str) -> Option<Self> {
        [Self::Pairs, Self::Origin, Self::Ground, Self::Unknown]
            .into_iter()
            .find(|v| v.name() == text)
    }
}

/// How a calibration got its heights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Vertical {
    /// Where they come from.
    pub source: VerticalSource,
    /// The ground's ellipsoidal height used, m ([`VerticalSource::Ground`]).
    pub ground_ellipsoidal_m: Option<f64>,
    /// The ground's orthometric height as given, m, and its geoid.
    pub ground_orthometric_m: Option<f64>,
    /// The geoid that related the two.
    pub geoid: Option<GeoidModel>,
    /// The sensor's height above the ground, m (the horizontal model without heights).
    pub sensor_height_m: Option<f64>,
}

impl Vertical {
    /// Heights from the fit pairs.
    pub fn from_pairs() -> Self {
        Self {
            source: VerticalSource::Pairs,
            ground_ellipsoidal_m: None,
            ground_orthometric_m: None,
            geoid: None,
            sensor_height_m: None,
        }
    }
}

/// An offset transformed-LiDAR minus reference, in ENU metres; `u` is `None` when the
/// reference has no height.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Residual {
    /// East offset, m.
    pub e: f64,
    /// North offset, m.
    pub n: f64,
    /// Up offset, m; `None` when the reference has no height.
    pub u: Option<f64>,
}

impl Residual {
    /// Length of the East/North offset, m.
    pub fn horizontal_m(&self) -> f64 {
        self.e.hypot(self.n)
    }

    /// 3-D length, m; `None` without a height.
    pub fn total_m(&self) -> Option<f64> {
        self.u.map(|u| self.e.hypot(self.n).hypot(u))
    }

    /// The 3-D length where a height exists, else the horizontal length.
    pub fn offset_m(&self) -> f64 {
        self.total_m().unwrap_or_else(|| self.horizontal_m())
    }

    /// [e, n, u] in metres, `u` possibly `None` (the document's `residual_enu_m`).
    pub fn to_array(&self) -> [Option<f64>; 3] {
        [Some(self.e), Some(self.n), self.u]
    }
}

/// Root-mean-square offsets in metres. `vertical` and `total` are `None` with no heights.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Rmse {
    /// RMS of the East/North offsets, m.
    pub horizontal: f64,
    /// RMS of the Up offsets, m (pairs with a height only).
    pub vertical: Option<f64>,
    /// √(horizontal² + vertical²), m.
    pub total: Option<f64>,
}

impl Rmse {
    /// RMSE over `residuals`; `None` when there are none.
    pub fn of<'a>(residuals: impl Iterator<Item = &'a Residual>) -> Option<Self> {
        let (mut h2, mut nh, mut v2, mut nv) = (0.0, 0usize, 0.0, 0usize);
        for r in residuals {
            h2 += r.e * r.e + r.n * r.n;
            nh += 1;
            if let Some(u) = r.u {
                v2 += u * u;
                nv += 1;
            }
        }
        if nh == 0 {
            return None;
        }
        let horizontal = (h2 / nh as f64).sqrt();
        let vertical = (nv > 0).then(|| (v2 / nv as f64).sqrt());
        Some(Self {
            horizontal,
            vertical,
            total: vertical.map(|v| horizontal.hypot(v)),
        })
    }
}

/// Offsets of the check points (role `check`, not used by the fit).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct CheckStats {
    /// Number of check pairs.
    pub count: usize,
    /// RMSE over the check pairs, m.
    pub rmse_m: Rmse,
    /// Mean East/North offset, m.
    pub mean_horizontal_m: f64,
    /// Largest East/North offset, m.
    pub max_horizontal_m: f64,
    /// Mean offset, m (3-D where heights exist).
    pub mean_offset_m: f64,
    /// Largest offset, m (3-D where heights exist).
    pub max_offset_m: f64,
}
