//! Live decoding headroom: data packets per second one core turns into frames with the
//! live splitter, against what a VLP-32C sends (≈ 1,507 packets/s; dual return twice that).
//! `cargo bench -p tiepoint-cloud --bench live`

use std::path::Path;
use std::time::Instant;

use tiepoint_cloud::live::FrameSplitter;
use tiepoint_cloud::pcap::{PcapReader, udp_datagram};
use tiepoint_cloud::velodyne::DecodeOptions;

fn main() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../sample_data/site/ne.pcap");
    let mut r =
        PcapReader::new(std::io::BufReader::new(std::fs::File::open(&path).unwrap())).unwrap();
    let mut packets = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        if let Some(u) = udp_datagram(rec.link, rec.data)
            && u.payload.len() == 1206
        {
            packets.push(u.payload.to_vec());
        }
    }
    let mut best = f64::INFINITY;
    let mut frames = 0;
    for _ in 0..5 {
        let mut s = FrameSplitter::new(DecodeOptions::default(), 0);
        let t = Instant::now();
        frames = packets.iter().map(|p| s.push(p).len()).sum::<usize>();
        best = best.min(t.elapsed().as_secs_f64());
    }
    let rate = packets.len() as f64 / best;
    println!(
        "live decode (VLP-32C, sample site): {} packets → {frames} frames in {:.1} ms = {:.0} packets/s on one core; headroom {:.1}× a VLP-32C's 1,507 packets/s, {:.1}× in dual return (3,014/s)",
        packets.len(),
        best * 1e3,
        rate,
        rate / 1507.0,
        rate / 3014.0
    );
}
