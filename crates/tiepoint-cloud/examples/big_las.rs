//! Writes a big synthetic LAS 1.4 file for measuring memory and time of the commands that
//! read clouds (issue 15, item 13):
//!
//! ```text
//! cargo run --release -p tiepoint-cloud --example big_las -- /tmp/big.las 30000000
//! /usr/bin/time -v target/release/tiepoint info /tmp/big.las
//! ```
//!
//! The points spiral around a sensor at the origin (a few hundred metres across).

use tiepoint_cloud::formats::las_writer::{LasPoint, LasWriter};

fn main() -> std::io::Result<()> {
    let mut args = std::env::args().skip(1);
    let path = args.next().unwrap_or_else(|| "big.las".into());
    let n: u64 = args
        .next()
        .and_then(|a| a.parse().ok())
        .unwrap_or(30_000_000);
    let mut w = LasWriter::create(
        std::path::Path::new(&path),
        [1e-3; 3],
        [0.0; 3],
        Vec::new(),
        false,
        "tiepoint big_las example",
    )?;
    for i in 0..n {
        let t = i as f64 * 1e-4;
        let r = 5.0 + (i % 10_000) as f64 * 0.02;
        w.write(&LasPoint {
            xyz: [r * t.cos(), r * t.sin(), -2.0 + (i % 97) as f64 * 0.05],
            intensity: (i % 256) as u16,
            user_data: (i % 32) as u8,
            point_source_id: 0,
            gps_time: t,
        })?;
    }
    w.finish()?;
    eprintln!("{n} points written to {path}");
    Ok(())
}
