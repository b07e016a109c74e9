//! NMEA 0183 `RMC`, `GGA` and `GST` sentences (any talker: GP, GN, GL…), checksum verified.

use serde::Serialize;

/// A recommended-minimum fix (`RMC`): time, date, validity, position and motion.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RmcFix {
    /// µs since the Unix epoch (UTC) of the fix, when the date is present.
    pub time_utc_us: Option<i64>,
    /// Seconds into the UTC day.
    pub seconds_of_day: f64,
    /// `A` (valid) or `V` (warning).
    pub valid: bool,
    /// Latitude, degrees, positive north.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, positive east.
    pub lon_deg: Option<f64>,
    /// Speed over ground, knots.
    pub speed_knots: Option<f64>,
    /// Course over ground, degrees clockwise from true North.
    pub course_deg: Option<f64>,
}

/// A fix with quality (`GGA`): position, satellites and altitude.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GgaFix {
    /// Seconds into the UTC day.
    pub seconds_of_day: f64,
    /// Latitude, degrees, positive north.
    pub lat_deg: Option<f64>,
    /// Longitude, degrees, positive east.
    pub lon_deg: Option<f64>,
    /// 0 invalid, 1 GPS, 2 DGPS, 4 RTK fixed, 5 RTK float, …
    pub quality: u8,
    /// Satellites in use.
    pub satellites: Option<u8>,
    /// Horizontal dilution of precision.
    pub hdop: Option<f64>,
    /// Height above mean sea level (orthometric), metres.
    pub altitude_msl_m: Option<f64>,
    /// Geoid separation N: ellipsoidal height = altitude + N.
    pub geoid_separation_m: Option<f64>,
}

/// GNSS pseudorange error statistics: the receiver's own 1-σ estimate of its fix.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct GstFix {
    /// Seconds into the UTC day.
    pub seconds_of_day: f64,
    /// 1-σ latitude error, m.
    pub sigma_lat_m: Option<f64>,
    /// 1-σ longitude error, m.
    pub sigma_lon_m: Option<f64>,
    /// 1-σ altitude error, m.
    pub sigma_alt_m: Option<f64>,
}

/// A parsed NMEA sentence.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub enum NmeaSentence {
    /// `RMC`.
    Rmc(RmcFix),
    /// `GGA`.
    Gga(GgaFix),
    /// `GST`.
    Gst(GstFix),
}

/// Why a line is not a usable NMEA sentence.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NmeaError {
    /// The line does not start with `$`.
    #[error("not an NMEA sentence (no leading `$`)")]
    NoDollar,
    /// The `*hh` checksum does not match the sentence.
    #[error(
        "NMEA checksum mismatch: the sentence says {stated:02X}, its bytes give {computed:02X}"
    )]
    Checksum {
        /// The checksum the sentence gives.
        stated: u8,
        /// The XOR of its bytes.
        computed: u8,
    },
    /// A sentence type other than RMC, GGA, GST (its name).
    #[error("unsupported NMEA sentence `{0}`")]
    Unsupported(String),
    /// A field cannot be parsed.
    #[error("malformed NMEA field `{field}` in `{sentence}`")]
    Field {
        /// The sentence type.
        sentence: String,
        /// The field's text.
        field: String,
    },
}

/// Parses one sentence. A missing checksum is accepted; a wrong one is an error.
pub fn parse_nmea(line: &str) -> Result<NmeaSentence, NmeaError> {
    let line = line.trim();
    let body = line.strip_prefix('$').ok_or(NmeaError::NoDollar)?;
    let (body, stated) = match body.rsplit_once('*') {
        Some((b, cs)) => (b, u8::from_str_radix(cs.get(..2).unwrap_or(cs), 16).ok()),
        None => (body, None),
    };
    if let Some(stated) = stated {
        let computed = body.bytes().fold(0u8, |a, b| a ^ b);
        if computed != stated {
            return Err(NmeaError::Checksum { stated, computed });
        }
    }
    let f: Vec<&str> = body.split(',').collect();
    let kind = f[0].get(2..).unwrap_or("");
    let bad = |field: &str| NmeaError::Field {
        sentence: f[0].to_string(),
        field: field.to_string(),
    };
    let get = |i: usize| f.get(i).copied().unwrap_or("");
    let num = |i: usize| -> Option<f64> { get(i).parse().ok() };
    match kind {
        "RMC" => {
            let seconds_of_day = hms(get(1)).ok_or_else(|| bad(get(1)))?;
            let lat_deg = lat_lon(get(3), get(4), 2);
            let lon_deg = lat_lon(get(5), get(6), 3);
            let time_utc_us = date(get(9))
                .map(|days| days * 86_400_000_000 + (seconds_of_day * 1e6).round() as i64);
            Ok(NmeaSentence::Rmc(RmcFix {
                time_utc_us,
                seconds_of_day,
                valid: get(2) == "A",
                lat_deg,
                lon_deg,
                speed_knots: num(7),
                course_deg: num(8),
            }))
        }
        "GGA" => Ok(NmeaSentence::Gga(GgaFix {
            seconds_of_day: hms(get(1)).ok_or_else(|| bad(get(1)))?,
            lat_deg: lat_lon(get(2), get(3), 2),
            lon_deg: lat_lon(get(4), get(5), 3),
            quality: get(6).parse().unwrap_or(0),
            satellites: get(7).parse().ok(),
            hdop: num(8),
            altitude_msl_m: num(9),
            geoid_separation_m: num(11),
        })),
        "GST" => Ok(NmeaSentence::Gst(GstFix {
            seconds_of_day: hms(get(1)).ok_or_else(|| bad(get(1)))?,
            sigma_lat_m: num(6),
            sigma_lon_m: num(7),
            sigma_alt_m: num(8),
        })),
        _ => Err(NmeaError::Unsupported(f[0].to_string())),
    }
}

/// `hhmmss[.sss]` → seconds of the day.
fn hms(s: &str) -> Option<f64> {
    if s.len() < 6 || !s.is_char_boundary(6) {
        return None;
    }
    let h: f64 = s[0..2].parse().ok()?;
    let m: f64 = s[2..4].parse().ok()?;
    let sec: f64 = s[4..].parse().ok()?;
    (h < 24.0 && m < 60.0 && sec < 61.0).then_some(h * 3600.0 + m * 60.0 + sec)
}

/// `ddmmyy` → days since 1970-01-01 (years 00–79 → 2000–2079, 80–99 → 1980–1999).
fn date(s: &str) -> Option<i64> {
    if s.len() != 6 || !s.is_ascii() {
        return None;
    }
    let d: i64 = s[0..2].parse().ok()?;
    let m: i64 = s[2..4].parse().ok()?;
    let y: i64 = s[4..6].parse().ok()?;
    let y = if y < 80 { 2000 + y } else { 1900 + y };
    if !(1..=12).contains(&m) || !(1..=31).contains(&d) {
        return None;
    }
    Some(crate::time::days_from_civil(y, m, d))
}

/// `ddmm.mmmm`,`N` → signed degrees; `deg_digits` is 2 for latitude, 3 for longitude.
fn lat_lon(v: &str, hemi: &str, deg_digits: usize) -> Option<f64> {
    if v.len() < deg_digits + 2 || !v.is_char_boundary(deg_digits) {
        return None;
    }
    let deg: f64 = v[..deg_digits].parse().ok()?;
    let min: f64 = v[deg_digits..].parse().ok()?;
    if min >= 60.0 {
        return None;
    }
    let x = deg + min / 60.0;
    match hemi {
        "N" | "E" => Some(x),
        "S" | "W" => Some(-x),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hdl32e_rmc_from_the_real_capture() {
        let s = "$GPRMC,220632,A,3707.8324,N,12139.2864,W,000.0,144.7,111212,013.8,E,D*09";
        let NmeaSentence::Rmc(r) = parse_nmea(s).unwrap() else {
            panic!()
        };
        assert!(r.valid);
        assert!((r.lat_deg.unwrap() - (37.0 + 7.8324 / 60.0)).abs() < 1e-12);
        assert!((r.lon_deg.unwrap() + (121.0 + 39.2864 / 60.0)).abs() < 1e-12);
        // 2012-12-11 22:06:32 UTC = 1355263592 s.
        assert_eq!(r.time_utc_us, Some(1_355_263_592_000_000));
    }

    #[test]
    fn gga_and_bad_checksum() {
        let s = "$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*47";
        let NmeaSentence::Gga(g) = parse_nmea(s).unwrap() else {
            panic!()
        };
        assert_eq!(g.quality, 1);
        assert_eq!(g.satellites, Some(8));
        assert_eq!(g.geoid_separation_m, Some(46.9));
        let e = parse_nmea("$GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,*48")
            .unwrap_err();
        assert!(matches!(e, NmeaError::Checksum { .. }));
        assert!(parse_nmea("$GPRMC,2206").is_err());
    }
}
