//! Where tiles come from, as saved in a project: an XYZ URL template, a local folder or an
//! MBTiles file, with the zoom range and the attribution to show. Presets for the common
//! servers; the imagery preset is opt-in because its terms are the user's to accept.

use std::path::{Path, PathBuf};

use crate::coverage::{Bounds, Coverage};
use serde::{Deserialize, Serialize};
use tiepoint_core::geodesy::TileId;

/// Where a basemap's tiles come from (a project stores it as JSON, tagged by `kind`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum TileSource {
    /// `https://{s}.example.org/{z}/{x}/{y}.png`; `{s}` takes one of `subdomains`, `{-y}`
    /// (or `tms`) the row counted from the south.
    Xyz {
        /// Shown in the UI.
        name: String,
        /// The URL template.
        template: String,
        /// Values of `{s}`, taken in turn.
        #[serde(default)]
        subdomains: Vec<String>,
        /// Rows counted from the south (TMS) for `{y}`.
        #[serde(default)]
        tms: bool,
        /// Lowest zoom level served.
        #[serde(default)]
        min_zoom: u8,
        /// Highest zoom level served.
        max_zoom: u8,
        /// Attribution shown with the map (required by most servers).
        attribution: String,
        /// Terms of use the user should read before turning the source on.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        terms: Option<String>,
        /// The area served, `[west, south, east, north]` degrees (a site's own server):
        /// the map asks for nothing outside it and jumps to it when the source is chosen.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        bounds: Option<[f64; 4]>,
    },
    /// A folder of `{z}/{x}/{y}.png|jpg|jpeg|webp`; `template` may name the layout
    /// (relative paths resolve against the project's folder).
    Folder {
        /// Shown in the UI.
        name: String,
        /// The folder.
        path: PathBuf,
        /// Rows counted from the south (TMS).
        #[serde(default)]
        tms: bool,
        /// Lowest zoom level held.
        #[serde(default)]
        min_zoom: u8,
        /// Highest zoom level held.
        max_zoom: u8,
        /// Attribution shown with the map.
        attribution: String,
    },
    /// An MBTiles file (SQLite, TMS rows); zooms and attribution come from its metadata.
    Mbtiles {
        /// Shown in the UI.
        name: String,
        /// The file.
        path: PathBuf,
    },
}

/// The tile server's request path for `tile`, `{s}` taken from `subdomains` in turn.
pub fn expand_template(template: &str, subdomains: &[String], tms: bool, tile: TileId) -> String {
    let flipped = (1u32 << tile.z) - 1 - tile.y;
    let y = if tms { flipped } else { tile.y };
    let s = if subdomains.is_empty() {
        String::new()
    } else {
        subdomains[((tile.x + tile.y) as usize) % subdomains.len()].clone()
    };
    template
        .replace("{s}", &s)
        .replace("{z}", &tile.z.to_string())
        .replace("{x}", &tile.x.to_string())
        .replace("{-y}", &flipped.to_string())
        .replace("{y}", &y.to_string())
}

impl TileSource {
    /// OpenStreetMap's standard tiles. Their policy: a User-Agent naming the app, at most
    /// two connections, a local cache, and "© OpenStreetMap contributors" shown.
    pub fn openstreetmap() -> Self {
        Self::Xyz {
            name: "OpenStreetMap".into(),
            template: "https://tile.openstreetmap.org/{z}/{x}/{y}.png".into(),
            subdomains: Vec::new(),
            tms: false,
            min_zoom: 0,
            max_zoom: 19,
            attribution: "© OpenStreetMap contributors".into(),
            terms: Some("https://operations.osmfoundation.org/policies/tiles/".into()),
            bounds: None,
        }
    }

    /// Esri World Imagery: aerial photographs, the view pairs are usually clicked on. Off
    /// until the user turns it on: Esri's terms allow it only under their conditions.
    pub fn esri_world_imagery() -> Self {
        Self::Xyz {
            name: "Esri World Imagery".into(),
            template:
                "https://server.arcgisonline.com/ArcGIS/rest/services/World_Imagery/MapServer/tile/{z}/{y}/{x}"
                    .into(),
            subdomains: Vec::new(),
            tms: false,
            min_zoom: 0,
            max_zoom: 19,
            attribution: "Esri, Maxar, Earthstar Geographics, and the GIS User Community".into(),
            terms: Some(
                "Esri's terms of use apply (https://www.esri.com/en-us/legal/terms/full-master-agreement); \
                 check that your use is allowed before turning this on"
                    .into(),
            ),
            bounds: None,
        }
    }

    /// The name shown in the UI.
    pub fn name(&self) -> &str {
        match self {
            Self::Xyz { name, .. } | Self::Folder { name, .. } | Self::Mbtiles { name, .. } => name,
        }
    }

    /// What the source's own settings say it covers (a tile server's declared zooms and
    /// area; a folder's stated zooms). What the file or folder itself holds is the reader's
    /// [`crate::readers::own_coverage`], which comes first.
    pub fn declared_coverage(&self) -> Coverage {
        match self {
            Self::Xyz {
                min_zoom,
                max_zoom,
                bounds,
                ..
            } => Coverage {
                zooms: Some((*min_zoom, *max_zoom)),
                bounds: bounds.and_then(|[w, s, e, n]| Bounds::new(w, s, e, n)),
            },
            Self::Folder {
                min_zoom, max_zoom, ..
            } => Coverage {
                zooms: Some((*min_zoom, *max_zoom)),
                bounds: None,
            },
            Self::Mbtiles { .. } => Coverage::default(),
        }
    }

    /// Whether tiles come over the network (an XYZ server).
    pub fn is_remote(&self) -> bool {
        matches!(self, Self::Xyz { .. })
    }

    /// Relative paths against `base` (the project's folder).
    pub fn resolved(&self, base: &Path) -> Self {
        let mut s = self.clone();
        if let Self::Folder { path, .. } | Self::Mbtiles { path, .. } = &mut s
            && path.is_relative()
        {
            *path = base.join(&*path);
        }
        s
    }

    /// A short name safe as a folder name, for the disk cache.
    pub fn cache_key(&self) -> String {
        let raw = match self {
            Self::Xyz { template, .. } => template.clone(),
            _ => self.name().to_string(),
        };
        let mut key: String = raw
            .chars()
            .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
            .collect();
        key.truncate(96);
        // Two templates that sanitise alike must not share a cache.
        let hash = raw.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
            (h ^ u64::from(b)).wrapping_mul(0x100_0000_01b3)
        });
        format!("{key}_{:08x}", hash as u32)
    }
}

impl TileSource {
    /// Whether `text` is an http(s) URL (any case, as typed).
    pub fn is_url(text: &str) -> bool {
        let lower = text.get(..8).unwrap_or(text).to_ascii_lowercase();
        lower.starts_with("http://") || lower.starts_with("https://")
    }

    /// A source from what the user typed or dropped: a URL template, an .mbtiles file or a
    /// folder of tiles.
    pub fn custom(text: &str) -> TileSource {
        let name = text
            .rsplit(['/', '\\'])
            .find(|p| !p.is_empty())
            .unwrap_or(text)
            .to_string();
        if Self::is_url(text) {
            TileSource::Xyz {
                name: text.split('/').nth(2).unwrap_or("tile server").to_string(),
                template: text.to_string(),
                subdomains: if text.contains("{s}") {
                    vec!["a".into(), "b".into(), "c".into()]
                } else {
                    Vec::new()
                },
                tms: false,
                min_zoom: 0,
                max_zoom: 19,
                attribution: format!("Tiles: {}", text.split('/').nth(2).unwrap_or(text)),
                terms: None,
                bounds: None,
            }
        } else if text.to_ascii_lowercase().ends_with(".mbtiles") {
            TileSource::Mbtiles {
                name,
                path: text.into(),
            }
        } else {
            // gdal2tiles writes TMS rows and says so in a `tilemapresource.xml` beside them.
            let tms = std::path::Path::new(text)
                .join("tilemapresource.xml")
                .is_file();
            TileSource::Folder {
                name,
                path: text.into(),
                tms,
                min_zoom: 0,
                max_zoom: 22,
                attribution: String::new(),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_expand_with_subdomains_and_tms_rows() {
        let t = TileId { z: 3, x: 5, y: 2 };
        let subs = vec!["a".to_string(), "b".to_string(), "c".to_string()];
        assert_eq!(
            expand_template("https://{s}.t.org/{z}/{x}/{y}.png", &subs, false, t),
            "https://b.t.org/3/5/2.png"
        );
        assert_eq!(expand_template("/{z}/{x}/{y}", &[], true, t), "/3/5/5");
        assert_eq!(expand_template("/{z}/{x}/{-y}", &[], false, t), "/3/5/5");
    }

    #[test]
    fn sources_round_trip_through_json_and_resolve_relative_paths() {
        for s in [
            TileSource::openstreetmap(),
            TileSource::esri_world_imagery(),
            TileSource::Folder {
                name: "site".into(),
                path: "tiles".into(),
                tms: false,
                min_zoom: 17,
                max_zoom: 21,
                attribution: "sim".into(),
            },
        ] {
            let j = serde_json::to_string(&s).unwrap();
            assert_eq!(serde_json::from_str::<TileSource>(&j).unwrap(), s);
        }
        let f = TileSource::Mbtiles {
            name: "m".into(),
            path: "a.mbtiles".into(),
        };
        let TileSource::Mbtiles { path, .. } = f.resolved(Path::new("/p")) else {
            unreachable!()
        };
        assert_eq!(path, Path::new("/p/a.mbtiles"));
        assert_ne!(
            TileSource::openstreetmap().cache_key(),
            TileSource::esri_world_imagery().cache_key()
        );
    }
}
