//! Reference pairs: one feature (pole, sign post, building corner) seen in the LiDAR frame
//! and located on the Earth, by a GNSS survey or a click on a basemap.

mod csv_io;

pub use csv_io::{
    PairsCsvError, read_pairs_csv, read_pairs_csv_str, read_pairs_csv_str_with_lines,
    read_pairs_csv_with_lines, write_pairs_csv, write_pairs_csv_to,
};

use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::geodesy::Geodetic;

/// LiDAR coordinates beyond this are not metres from a roadside sensor (VLP-32C: 200 m):
/// what the pairs CSV and the project reader refuse.
pub const MAX_LIDAR_RANGE_M: f64 = 1_000.0;
/// Where the reference (Earth) half of a pair came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// A survey GNSS rover: centimetre positions and usable ellipsoidal heights.
    Gnss,
    /// Clicked on a basemap: good latitude/longitude, no usable height.
    Map,
    /// Typed in or taken from another tool.
    Manual,
    /// A surveyed point whose LiDAR half `tiepoint autopair` found (not clicked): the
    /// reference is the survey's, with its σ; [`Pair::confidence`] says how sure the find is.
    Auto,
    /// Made by aligning the cloud to aerial imagery (`tiepoint align`): a ground return of the
    /// cloud and where the alignment puts it on the photo, with the alignment's σ there. No
    /// height (a photo has none).
    Image,
}

impl Source {
    /// The source's name in CSV and JSON.
    pub fn as_str(&self) -> &'static str {
        match self {
            Source::Gnss => "gnss",
            Source::Map => "map",
            Source::Manual => "manual",
            Source::Auto => "auto",
            Source::Image => "image",
        }
    }

    /// A source by name, ignoring case (`gps`, `rtk`, `basemap` accepted; empty is manual).
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "gnss" | "gps" | "rtk" => Some(Source::Gnss),
            "map" | "basemap" => Some(Source::Map),
            "manual" | "" => Some(Source::Manual),
            "auto" => Some(Source::Auto),
            "image" => Some(Source::Image),
            _ => None,
        }
    }
}

/// Whether a pair takes part in the fit or only checks it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Role {
    /// Used by the fit.
    #[default]
    Fit,
    /// Kept out of the fit to check it.
    Check,
}

impl Role {
    /// The role's name in CSV and JSON.
    pub fn as_str(&self) -> &'static str {
        match self {
            Role::Fit => "fit",
            Role::Check => "check",
        }
    }

    /// A role by name, ignoring case (empty is fit).
    pub fn parse(s: &str) -> Option<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "fit" | "" => Some(Role::Fit),
            "check" => Some(Role::Check),
            _ => None,
        }
    }
}

/// One reference pair.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pair {
    /// Unique id (CSV `id`).
    pub id: String,
    /// Free text naming the feature (a pole base, a lane-marking corner).
    pub label: String,
    /// The feature in the sensor frame, metres; `None` until it is picked in the cloud (a
    /// surveyed point waiting for its LiDAR half).
    pub point_in_lidar: Option<[f64; 3]>,
    /// Reference latitude, WGS 84 degrees.
    pub lat_deg: f64,
    /// Reference longitude, WGS 84 degrees.
    pub lon_deg: f64,
    /// Ellipsoidal (WGS 84) height, metres; `None` for basemap clicks.
    pub h_m: Option<f64>,
    /// A height set aside: the operator unticked *h*, so the pair is horizontal-only, but
    /// the value stays (not fitted) to come back when *h* is ticked again.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub held_h_m: Option<f64>,
    /// Where the reference came from; sets the default σ.
    pub source: Source,
    /// 1-σ uncertainty of the reference position, horizontal and vertical, metres.
    pub sigma_h_m: Option<f64>,
    /// 1-σ vertical uncertainty of the reference, m.
    pub sigma_v_m: Option<f64>,
    /// Disabled pairs are kept but neither fitted nor checked.
    pub enabled: bool,
    /// Fit or check pair.
    pub role: Role,
    /// How sure the automatic find of the LiDAR half is, 0–1 (`tiepoint autopair`); None
    /// for a pair picked by hand.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub confidence: Option<f64>,
}

impl Pair {
    /// A GNSS-surveyed fit pair `id`: `point_in_lidar` (m, LiDAR frame) and its reference
    /// (WGS 84, ellipsoidal height), enabled, no label, no σ.
    pub fn surveyed(id: impl Into<String>, point_in_lidar: [f64; 3], reference: Geodetic) -> Self {
        Self {
            id: id.into(),
            label: String::new(),
            point_in_lidar: Some(point_in_lidar),
            lat_deg: reference.lat_deg,
            lon_deg: reference.lon_deg,
            h_m: Some(reference.h_m),
            held_h_m: None,
            source: Source::Gnss,
            sigma_h_m: None,
            sigma_v_m: None,
            enabled: true,
            role: Role::Fit,
            confidence: None,
        }
    }

    /// Uses the height or sets it aside ([`Self::held_h_m`]): unticking *h* keeps the value,
    /// ticking restores it, else takes `fallback` (e.g. the fit's prediction), never 0.
    pub fn use_height(&mut self, used: bool, fallback: Option<f64>) {
        if used {
            if self.h_m.is_none() {
                self.h_m = self.held_h_m.take().or(fallback);
            }
        } else if let Some(h) = self.h_m.take() {
            self.held_h_m = Some(h);
        }
    }

    /// The LiDAR half as a vector, m; `None` until picked.
    pub fn lidar(&self) -> Option<Vector3<f64>> {
        self.point_in_lidar.map(Vector3::from)
    }

    /// Both halves are known.
    pub fn is_paired(&self) -> bool {
        self.point_in_lidar.is_some()
    }

    /// Takes part in the fit: paired, enabled and role `fit`.
    pub fn is_fit(&self) -> bool {
        self.is_paired() && self.enabled && self.role == Role::Fit
    }

    /// Checks the fit: paired, enabled and role `check`.
    pub fn is_check(&self) -> bool {
        self.is_paired() && self.enabled && self.role == Role::Check
    }
}
