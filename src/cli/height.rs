//! `tiepoint height`: an orthometric (above sea level) height ⇄ an ellipsoidal (WGS 84) one at
//! a place, through the bundled geoid.

use anyhow::bail;
use clap::Args;
use tiepoint_core::geodesy::{GeoidModel, check_lat_lon_h};

#[derive(Args, Debug)]
#[command(allow_negative_numbers = true)]
#[command(group(clap::ArgGroup::new("given").required(true).args(["orthometric", "ellipsoidal", "elevation"])))]
pub struct HeightArgs {
    /// Latitude, decimal degrees (north positive).
    #[arg(value_parser = parse_number)]
    pub lat: f64,
    /// Longitude, decimal degrees (east positive).
    #[arg(value_parser = parse_number)]
    pub lon: f64,
    /// The height above the geoid ("above sea level", what maps and benchmarks give), m.
    #[arg(long, value_parser = parse_number, value_name = "H")]
    pub orthometric: Option<f64>,
    /// The height above the WGS 84 ellipsoid (what GNSS receivers compute), m.
    #[arg(long, value_parser = parse_number, value_name = "H")]
    pub ellipsoidal: Option<f64>,
    /// The ground's height from an elevation layer (a folder of z/x/y PNG tiles, an .mbtiles
    /// file or a URL template) instead of a typed one.
    #[arg(long, value_name = "TILES")]
    pub elevation: Option<String>,
    /// How the elevation tiles hold heights: terrarium or terrain-rgb.
    #[arg(long, default_value = "terrarium", value_parser = tiepoint_tiles::ElevationEncoding::parse)]
    pub elevation_encoding: tiepoint_tiles::ElevationEncoding,
    /// The geoid model: egm96 (bundled).
    #[arg(long, default_value = "egm96", value_parser = GeoidModel::parse)]
    pub geoid: GeoidModel,
    /// Print JSON.
    #[arg(long)]
    pub json: bool,
}

fn parse_number(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number (decimal degrees or metres)"))?;
    if !v.is_finite() {
        return Err(format!("`{s}` is not a finite number"));
    }
    Ok(v)
}

/// Both heights and the undulation at one place.
#[derive(serde::Serialize, Debug)]
struct Heights {
    lat_deg: f64,
    lon_deg: f64,
    ellipsoidal_m: f64,
    orthometric_m: f64,
    undulation_m: f64,
    geoid: &'static str,
}

pub fn run(args: &HeightArgs) -> anyhow::Result<()> {
    if let Some(h) = args.orthometric.or(args.ellipsoidal)
        && !(-1000.0..=10_000.0).contains(&h)
    {
        bail!("{h} m is not a height on the Earth (−1000 to 10000 m)");
    }
    if let Err(message) = check_lat_lon_h(args.lat, args.lon, None) {
        let order = if message.contains("swapped") {
            ""
        } else {
            " (the order is LAT LON)"
        };
        bail!("{message}{order}");
    }
    let from_layer = match &args.elevation {
        Some(text) => Some(ground_from_layer(text, args)?),
        None => None,
    };
    let Some(n) = args.geoid.undulation_m(args.lat, args.lon) else {
        bail!(
            "no geoid height at {}, {}: the latitude must be within ±90°",
            args.lat,
            args.lon
        );
    };
    let (ellipsoidal_m, orthometric_m) = match (args.orthometric.or(from_layer), args.ellipsoidal) {
        (Some(h), _) => (h + n, h),
        (None, Some(h)) => (h, h - n),
        (None, None) => bail!("give --orthometric H, --ellipsoidal H or --elevation TILES"),
    };
    let r = Heights {
        lat_deg: args.lat,
        lon_deg: args.lon,
        ellipsoidal_m,
        orthometric_m,
        undulation_m: n,
        geoid: args.geoid.name(),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&r)?);
        return Ok(());
    }
    let model = args.geoid.name().to_ascii_uppercase();
    println!("at {:.7}°, {:.7}°:", r.lat_deg, r.lon_deg);
    println!(
        "  ellipsoidal {:>10.3} m  (above the WGS 84 ellipsoid: GNSS, tiepoint's documents)",
        r.ellipsoidal_m
    );
    println!(
        "  orthometric {:>10.3} m  (above the {model} geoid: \"above sea level\")",
        r.orthometric_m
    );
    println!(
        "  undulation  {:>10.3} m  (the geoid above the ellipsoid; {model} is good to about 1 m)",
        r.undulation_m
    );
    Ok(())
}

/// The layer's height above sea level at the place (its most detailed zoom).
fn ground_from_layer(text: &str, args: &HeightArgs) -> anyhow::Result<f64> {
    let sampler = super::open_elevation(text, args.elevation_encoding)?;
    match sampler.height_at(args.lat, args.lon) {
        Ok(Some(h)) => {
            tiepoint_workflow::elevation::checked_ground(h, text).map_err(anyhow::Error::msg)
        }
        Ok(None) => bail!(
            "{text} has no height at {}, {} (zoom {}): the layer does not cover that place",
            args.lat,
            args.lon,
            sampler.zoom()
        ),
        Err(e) => bail!("{text}: {e}"),
    }
}
