//! A VLP-32C: ray-casts the scene with the real laser table and firing timing and writes
//! real 1206-byte data packets (strongest return) and 512-byte position packets with
//! `$GPRMC`, as a pcap the decoder reads like any capture.
//!
//! The sensor reports its block azimuth in 0.01° and the decoder interpolates inside the
//! block; each ray is cast along exactly the direction the decoder will reconstruct from the
//! reported numbers, so a decoded point lies where the ray hit, within range noise and the
//! 4 mm distance unit.

use std::io::Write;

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;
use tiepoint_cloud::pcap::PcapWriter;
use tiepoint_cloud::velodyne::{DATA_PACKET_BYTES, LaserTable, POSITION_PACKET_BYTES, SensorModel};

use crate::rng::Rng;
use crate::scene::Scene;

pub const ROTATION_HZ: f64 = 10.0;
const MAX_RANGE_M: f64 = 200.0;
const MIN_RANGE_M: f64 = 0.5;
const HOUR_US: i64 = 3_600_000_000;

/// One simulated sensor.
#[derive(Clone, Debug, Serialize)]
pub struct Sensor {
    /// Name, e.g. "NE"; also names its files (`ne.pcap`).
    pub name: String,
    /// LiDAR origin in the site's ENU frame, metres.
    pub position_enu_m: [f64; 3],
    /// Rotation about the LiDAR x axis, degrees (conventions of `tiepoint_core::pose`).
    pub roll_deg: f64,
    /// Rotation about the rotated y axis, degrees.
    pub pitch_deg: f64,
    /// Angle of the LiDAR +x axis from East, counter-clockwise, degrees.
    pub yaw_deg: f64,
    /// The sensor's clock minus true (GPS) time, µs: its "µs past the hour" are offset.
    pub clock_offset_us: i64,
    /// Rotation angle (azimuth) at the capture start, degrees.
    pub start_azimuth_deg: f64,
    /// IPv4 source address of its packets.
    pub ip: [u8; 4],
    /// 1-σ range noise, m.
    pub range_noise_m: f64,
    /// Share of returns dropped at short range (0–1); more are dropped with distance.
    pub dropout: f64,
}

impl Sensor {
    /// LiDAR axes → site ENU axes.
    pub fn enu_from_lidar(&self) -> Matrix3<f64> {
        tiepoint_core::pose::rotation_from_roll_pitch_yaw(
            self.roll_deg.to_radians(),
            self.pitch_deg.to_radians(),
            self.yaw_deg.to_radians(),
        )
    }
}

/// Packet timing of one capture.
#[derive(Clone, Copy, Debug)]
pub struct CaptureTiming {
    /// True (GPS) time of the capture start, µs since the Unix epoch.
    pub start_utc_us: i64,
    pub duration_s: f64,
    /// Mean host-clock (pcap) latency after the true time, µs.
    pub host_latency_us: f64,
}

fn nmea_checksum(body: &str) -> u8 {
    body.bytes().fold(0, |a, b| a ^ b)
}

/// `$GPRMC` for a true time and position.
pub fn gprmc(utc_us: i64, lat_deg: f64, lon_deg: f64) -> String {
    let secs = utc_us.div_euclid(1_000_000);
    let sod = secs.rem_euclid(86_400);
    let days = secs.div_euclid(86_400);
    let (y, m, d) = tiepoint_cloud::time::civil_from_days(days);
    let ll = |v: f64, digits: usize| {
        let a = v.abs();
        let deg = a.floor();
        format!("{:0w$}{:08.5}", deg as i64, (a - deg) * 60.0, w = digits)
    };
    let body = format!(
        "GPRMC,{:02}{:02}{:02}.00,A,{},{},{},{},000.0,000.0,{:02}{:02}{:02},013.8,E,D",
        sod / 3600,
        sod / 60 % 60,
        sod % 60,
        ll(lat_deg, 2),
        if lat_deg >= 0.0 { "N" } else { "S" },
        ll(lon_deg, 3),
        if lon_deg >= 0.0 { "E" } else { "W" },
        d,
        m,
        y % 100
    );
    format!("${body}*{:02X}\r\n", nmea_checksum(&body))
}

/// Writes a capture; returns (data packets, points with a return).
pub fn write_capture<W: Write>(
    out: W,
    scene: &Scene,
    sensor: &Sensor,
    timing: &CaptureTiming,
    lat_lon: (f64, f64),
    rng: &mut Rng,
) -> std::io::Result<(u64, u64)> {
    let model = SensorModel::Vlp32c;
    let table = LaserTable::built_in(model);
    let unit = table.distance_resolution_m;
    let period = model.block_period_us();
    let rot = sensor.enu_from_lidar();
    let origin = Vector3::from(sensor.position_enu_m);
    let deg_per_us = 360.0 * ROTATION_HZ / 1e6;
    let mut w = PcapWriter::new(out, false)?;
    let packet_us = 12.0 * period;
    let packets = (timing.duration_s * 1e6 / packet_us).ceil() as u64;
    let mut returns = 0u64;
    let mut payload = vec![0u8; DATA_PACKET_BYTES];
    // Laser directions in the sensor frame need the per-slot vertical angle only once.
    let (sin_v, cos_v): (Vec<f64>, Vec<f64>) = table
        .lasers
        .iter()
        .map(|l| l.vertical_deg.to_radians().sin_cos())
        .unzip();
    for k in 0..packets {
        let t0_us = k as f64 * packet_us; // true time since the capture start
        // Reported block azimuths (0.01°), then the decoder's interpolation step per block.
        let az: Vec<f64> = (0..12)
            .map(|i| {
                ((sensor.start_azimuth_deg + (t0_us + i as f64 * period) * deg_per_us) * 100.0)
                    .round()
                    .rem_euclid(36000.0)
            })
            .collect();
        let mut delta = [0.0f64; 12];
        for i in 0..12 {
            delta[i] = if i < 11 {
                (az[i + 1] - az[i]).rem_euclid(36000.0)
            } else {
                delta[10]
            };
        }
        for i in 0..12 {
            let b = i * 100;
            payload[b] = 0xff;
            payload[b + 1] = 0xee;
            payload[b + 2..b + 4].copy_from_slice(&(az[i] as u16).to_le_bytes());
            let t_block_s = (t0_us + i as f64 * period) / 1e6;
            for j in 0..32 {
                let offset = model.slot_offset_us(j);
                let alpha_deg = (az[i] + delta[i] * offset / period) * 0.01
                    - table.lasers[j].azimuth_offset_deg;
                let (sa, ca) = alpha_deg.to_radians().sin_cos();
                let dir_lidar = Vector3::new(cos_v[j] * sa, cos_v[j] * ca, sin_v[j]);
                let dir = rot * dir_lidar;
                let mut raw: u16 = 0;
                let mut refl: u8 = 0;
                if let Some((t, material, normal)) =
                    scene.cast(&origin, &dir, MAX_RANGE_M, t_block_s)
                {
                    let p_drop = sensor.dropout + 0.08 * (t / 100.0).powi(2);
                    let range = t + sensor.range_noise_m * rng.gauss();
                    if rng.uniform() >= p_drop && (MIN_RANGE_M..MAX_RANGE_M).contains(&range) {
                        raw = (range / unit).round().clamp(1.0, 65535.0) as u16;
                        let incidence = normal.dot(&-dir).abs();
                        let r =
                            material.reflectivity() * (0.35 + 0.65 * incidence) + 3.0 * rng.gauss();
                        refl = r.round().clamp(1.0, 255.0) as u8;
                        returns += 1;
                    }
                }
                let c = b + 4 + j * 3;
                payload[c..c + 2].copy_from_slice(&raw.to_le_bytes());
                payload[c + 2] = refl;
            }
        }
        let true_us = timing.start_utc_us + t0_us.round() as i64;
        let device_us = (true_us + sensor.clock_offset_us).rem_euclid(HOUR_US) as u32;
        payload[1200..1204].copy_from_slice(&device_us.to_le_bytes());
        payload[1204] = 0x37; // strongest
        payload[1205] = 0x28; // VLP-32C
        let host_ns = (true_us as f64 + timing.host_latency_us + 40.0 * rng.uniform()) as i64
            * 1000
            + (rng.uniform() * 1000.0) as i64;
        w.write_udp(host_ns, sensor.ip, 2368, &payload)?;
        // A position packet every 10 data packets (~150 per second), GPRMC of the current second.
        if k % 10 == 5 {
            let mut pos = vec![0u8; POSITION_PACKET_BYTES];
            pos[198..202].copy_from_slice(&device_us.to_le_bytes());
            // PPS locked when the clock is GPS-disciplined, absent for a free-running one.
            pos[202] = if sensor.clock_offset_us == 0 { 2 } else { 0 };
            let second_us = true_us.div_euclid(1_000_000) * 1_000_000;
            let s = gprmc(second_us, lat_lon.0, lat_lon.1);
            pos[206..206 + s.len()].copy_from_slice(s.as_bytes());
            w.write_udp(host_ns + 20_000, sensor.ip, 8308, &pos)?;
        }
    }
    w.into_inner().flush()?;
    Ok((packets, returns))
}

#[cfg(test)]
mod tests {
    use super::*;
    use tiepoint_cloud::velodyne::{NmeaSentence, parse_nmea};

    #[test]
    fn gprmc_parses_back() {
        let t = 1_623_783_598_000_000; // 2021-06-15 18:59:58 UTC
        let s = gprmc(t, 39.54456, -119.809);
        let NmeaSentence::Rmc(r) = parse_nmea(&s).unwrap() else {
            panic!("{s}")
        };
        assert_eq!(r.time_utc_us, Some(t));
        assert!(
            (r.lat_deg.unwrap() - 39.54456).abs() < 1e-7
                && (r.lon_deg.unwrap() + 119.809).abs() < 1e-7
        );
    }
}
