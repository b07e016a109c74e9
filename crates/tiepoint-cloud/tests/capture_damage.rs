//! Damaged captures: a record header damaged in the middle of a capture costs that record,
//! not the rest of the file, and says where and how much was skipped; only a record cut off
//! by the end of the file is a truncation.

use std::io::Cursor;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use tiepoint_cloud::PointCloud;
use tiepoint_cloud::Progress;
use tiepoint_cloud::pcap::{PcapReader, PcapWriter};
use tiepoint_cloud::velodyne::{
    DecodeOptions, FrameIndex, IndexOptions, build_index, decode_frame,
};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/velodyne")
        .join(rel)
}

fn go(_: Progress) -> ControlFlow<()> {
    ControlFlow::Continue(())
}

/// (host ns, link-layer frame) of every record of a capture.
fn records(bytes: &[u8]) -> Vec<(i64, Vec<u8>)> {
    let mut r = PcapReader::new(Cursor::new(bytes.to_vec())).unwrap();
    let mut out = Vec::new();
    while let Some(rec) = r.next_record().unwrap() {
        out.push((rec.timestamp_ns, rec.data.to_vec()));
    }
    out
}

/// A classic pcap written by the crate's writer, and the byte offset of every record.
fn classic(recs: &[(i64, Vec<u8>)]) -> (Vec<u8>, Vec<usize>) {
    let mut w = PcapWriter::new(Vec::new(), false).unwrap();
    let mut offsets = Vec::new();
    let mut at = 24;
    for (t, f) in recs {
        w.write_frame(*t, f).unwrap();
        offsets.push(at);
        at += 16 + f.len();
    }
    (w.into_inner(), offsets)
}

/// A little-endian pcapng (one interface, µs) and the byte offset of every packet block.
fn pcapng(recs: &[(i64, Vec<u8>)]) -> (Vec<u8>, Vec<usize>) {
    let mut o = Vec::new();
    let block = |o: &mut Vec<u8>, kind: u32, body: &[u8]| {
        let pad = (4 - body.len() % 4) % 4;
        let total = (12 + body.len() + pad) as u32;
        o.extend_from_slice(&kind.to_le_bytes());
        o.extend_from_slice(&total.to_le_bytes());
        o.extend_from_slice(body);
        o.extend_from_slice(&vec![0; pad]);
        o.extend_from_slice(&total.to_le_bytes());
    };
    let mut shb = 0x1a2b_3c4du32.to_le_bytes().to_vec();
    shb.extend_from_slice(&[1, 0, 0, 0]);
    shb.extend_from_slice(&[0xff; 8]);
    block(&mut o, 0x0a0d_0d0a, &shb);
    let mut idb = vec![1, 0, 0, 0];
    idb.extend_from_slice(&65535u32.to_le_bytes());
    block(&mut o, 1, &idb);
    let mut offsets = Vec::new();
    for (t, f) in recs {
        let us = (*t / 1000) as u64;
        let mut epb = 0u32.to_le_bytes().to_vec();
        epb.extend_from_slice(&((us >> 32) as u32).to_le_bytes());
        epb.extend_from_slice(&(us as u32).to_le_bytes());
        epb.extend_from_slice(&(f.len() as u32).to_le_bytes());
        epb.extend_from_slice(&(f.len() as u32).to_le_bytes());
        epb.extend_from_slice(f);
        offsets.push(o.len());
        block(&mut o, 6, &epb);
    }
    (o, offsets)
}

fn index(bytes: &[u8]) -> (PcapReader<Cursor<Vec<u8>>>, FrameIndex) {
    let mut r = PcapReader::new(Cursor::new(bytes.to_vec())).unwrap();
    let index = build_index(&mut r, &IndexOptions::default(), &mut go)
        .unwrap_or_else(|e| panic!("the damaged capture does not index: {e}"));
    (r, index)
}

fn frames(r: &mut PcapReader<Cursor<Vec<u8>>>, index: &FrameIndex) -> Vec<PointCloud> {
    (0..index.frames.len())
        .map(|k| {
            decode_frame(r, index, k, &DecodeOptions::default())
                .unwrap_or_else(|e| panic!("frame {k}: {e}"))
        })
        .collect()
}

/// The byte offset the first "byte N: … skipped M bytes …" warning names, and M.
fn skip_warning(index: &FrameIndex) -> (u64, u64) {
    let w = index
        .warnings
        .iter()
        .find(|w| w.contains("skipped"))
        .unwrap_or_else(|| panic!("no warning says what was skipped: {:?}", index.warnings));
    let number_after = |key: &str| -> u64 {
        let rest = &w[w.find(key).unwrap_or_else(|| panic!("{w}")) + key.len()..];
        rest.split(|c: char| !c.is_ascii_digit())
            .next()
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no number after {key:?} in {w}"))
    };
    (number_after("byte "), number_after("skipped "))
}

/// Frames of `damaged` that start after `after` are the frames of `sound` starting at the
/// same place shifted by `shift` bytes, point for point.
fn later_frames_are_kept(
    sound: (&FrameIndex, &[PointCloud]),
    damaged: (&FrameIndex, &[PointCloud]),
    after: u64,
    shift: i64,
    what: &str,
) {
    let (si, sf) = sound;
    let (di, df) = damaged;
    let later: Vec<usize> = (0..si.frames.len())
        .filter(|&k| si.frames[k].start_offset > after)
        .collect();
    assert!(
        !later.is_empty(),
        "{what}: no frame after the damage to check"
    );
    for k in later {
        let want = si.frames[k].start_offset as i64 + shift;
        let j = di
            .frames
            .iter()
            .position(|f| f.start_offset as i64 == want)
            .unwrap_or_else(|| panic!("{what}: frame {k} (byte {want}) is gone"));
        assert_eq!(df[j].positions, sf[k].positions, "{what}: frame {k}");
    }
}

#[test]
fn a_damaged_record_length_mid_capture_costs_one_record_not_the_rest() {
    let recs = records(&std::fs::read(fixture("vlp32c_5_half_scans.pcap")).unwrap());
    let (bytes, offsets) = classic(&recs);
    let (mut r, sound) = index(&bytes);
    let sound_frames = frames(&mut r, &sound);
    assert!(sound.warnings.is_empty(), "{:?}", sound.warnings);
    let k = recs.len() / 2;
    let at = offsets[k];
    let incl = recs[k].1.len() as u32;
    let past_end = (bytes.len() - at) as u32 + 100;
    for (what, value) in [
        ("one byte too long", incl + 1),
        ("100 bytes short", incl - 100),
        ("zero", 0),
        ("past the end of the file", past_end),
        ("4 GB", u32::MAX),
    ] {
        let mut damaged = bytes.clone();
        damaged[at + 8..at + 12].copy_from_slice(&value.to_le_bytes());
        let (mut r, index) = index(&damaged);
        assert!(
            !index.warnings.iter().any(|w| w.contains("cut off")),
            "{what}: {:?}",
            index.warnings
        );
        let (offset, skipped) = skip_warning(&index);
        // The damage is found at the record or inside it, and what is skipped ends at the
        // next record.
        let next = offsets[k + 1] as u64;
        assert!(
            (at as u64..next).contains(&offset) && offset + skipped == next,
            "{what}: {:?}",
            index.warnings
        );
        assert_eq!(
            index.data_packets,
            sound.data_packets - 1,
            "{what}: only the damaged record is lost"
        );
        let damaged_frames = frames(&mut r, &index);
        later_frames_are_kept(
            (&sound, &sound_frames),
            (&index, &damaged_frames),
            next,
            0,
            what,
        );
    }
}

#[test]
fn damage_at_the_first_and_the_last_record_is_said_with_its_offset() {
    let recs = records(&std::fs::read(fixture("vlp16_dual_4scans.pcap")).unwrap());
    let (bytes, offsets) = classic(&recs);
    let (mut r, sound) = index(&bytes);
    let sound_frames = frames(&mut r, &sound);

    // The first record: no earlier record vouches for the time; the ones after it do.
    let mut first = bytes.clone();
    first[24 + 8..24 + 12].copy_from_slice(&0xdead_beefu32.to_le_bytes());
    let (mut r, index1) = index(&first);
    let (offset, skipped) = skip_warning(&index1);
    assert_eq!((offset, offset + skipped), (24, offsets[1] as u64));
    let f = frames(&mut r, &index1);
    later_frames_are_kept((&sound, &sound_frames), (&index1, &f), 24, 0, "first");

    // The last record, with nothing readable after it: the frames before stay, and the
    // warning names the byte where the unreadable end starts.
    let last = *offsets.last().unwrap();
    let mut end = bytes.clone();
    end[last + 8..last + 12].copy_from_slice(&u32::MAX.to_le_bytes());
    let (mut r, index2) = index(&end);
    assert!(
        index2
            .warnings
            .iter()
            .any(|w| w.contains(&format!("byte {last}:")) && w.contains("nothing readable")),
        "{:?}",
        index2.warnings
    );
    assert!(index2.data_packets + 1 >= sound.data_packets);
    // The last packet was all of the last frame (the sensor stopped just past the cut).
    assert!(frames(&mut r, &index2).len() + 1 >= sound.frames.len());
}

#[test]
fn a_capture_cut_off_at_the_end_is_still_a_truncation_and_its_last_frame_decodes() {
    let recs = records(&std::fs::read(fixture("vlp32c_5_half_scans.pcap")).unwrap());
    let (bytes, offsets) = classic(&recs);
    let last = *offsets.last().unwrap();
    let cut = &bytes[..bytes.len() - 500];
    let (mut r, index) = index(cut);
    assert!(
        index
            .warnings
            .iter()
            .any(|w| w.contains(&format!("ends mid-record at byte {last}"))),
        "{:?}",
        index.warnings
    );
    assert!(
        !index.warnings.iter().any(|w| w.contains("skipped")),
        "{:?}",
        index.warnings
    );
    // Every frame decodes, the last one (which reaches the cut) too.
    let f = frames(&mut r, &index);
    assert!(f.last().is_some_and(|f| !f.is_empty()));
}

#[test]
fn a_pcapng_block_with_a_bad_length_mid_capture_is_skipped() {
    let recs = records(&std::fs::read(fixture("vlp32c_5_half_scans.pcap")).unwrap());
    let (bytes, offsets) = pcapng(&recs);
    let (mut r, sound) = index(&bytes);
    let sound_frames = frames(&mut r, &sound);
    let k = recs.len() / 2;
    let at = offsets[k];
    let total = u32::from_le_bytes(bytes[at + 4..at + 8].try_into().unwrap());
    for (what, value) in [
        ("four bytes too long", total + 4),
        ("not a multiple of four", total + 1),
        ("past the end", (bytes.len() - at) as u32 + 400),
    ] {
        let mut damaged = bytes.clone();
        damaged[at + 4..at + 8].copy_from_slice(&value.to_le_bytes());
        let (mut r, index) = index(&damaged);
        let (offset, skipped) = skip_warning(&index);
        assert_eq!(
            (offset, offset + skipped),
            (at as u64, offsets[k + 1] as u64),
            "{what}: {:?}",
            index.warnings
        );
        assert_eq!(index.data_packets, sound.data_packets - 1, "{what}");
        let f = frames(&mut r, &index);
        later_frames_are_kept(
            (&sound, &sound_frames),
            (&index, &f),
            offsets[k + 1] as u64,
            0,
            what,
        );
    }
    // A pcapng cut off at the end is a truncation, as a classic pcap.
    let (_, cut) = index(&bytes[..bytes.len() - 300]);
    assert!(
        cut.warnings.iter().any(|w| w.contains("ends mid-record")),
        "{:?}",
        cut.warnings
    );
}

#[test]
fn garbage_spliced_into_a_capture_is_skipped_with_its_length() {
    // 3 000 bytes of noise between two records (a bad copy): the records either side stay.
    let recs = records(&std::fs::read(fixture("vlp16_dual_4scans.pcap")).unwrap());
    let (bytes, offsets) = classic(&recs);
    let (mut r, sound) = index(&bytes);
    let sound_frames = frames(&mut r, &sound);
    let k = recs.len() / 3;
    let at = offsets[k];
    let mut x = 0x9e37_79b9_7f4a_7c15u64;
    let noise: Vec<u8> = (0..3000)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x as u8
        })
        .collect();
    let mut damaged = bytes[..at].to_vec();
    damaged.extend_from_slice(&noise);
    damaged.extend_from_slice(&bytes[at..]);
    let (mut r, index) = index(&damaged);
    assert_eq!(skip_warning(&index), (at as u64, 3000));
    assert_eq!(index.data_packets, sound.data_packets);
    let f = frames(&mut r, &index);
    later_frames_are_kept(
        (&sound, &sound_frames),
        (&index, &f),
        at as u64,
        3000,
        "spliced",
    );
}

/// A record whose original length is below its captured length (a writer that filled the
/// header wrongly) is read as captured, and said: before, it was read without a word.
#[test]
fn a_record_shorter_originally_than_captured_is_read_and_said() {
    let recs = records(&std::fs::read(fixture("vlp32c_5_half_scans.pcap")).unwrap());
    let (bytes, offsets) = classic(&recs);
    let (_, sound) = index(&bytes);
    assert!(sound.warnings.is_empty(), "{:?}", sound.warnings);
    let k = recs.len() / 2;
    let incl = recs[k].1.len();
    for damaged_records in [vec![k], vec![k, k + 3]] {
        let mut damaged = bytes.clone();
        for &j in &damaged_records {
            let at = offsets[j];
            damaged[at + 12..at + 16].copy_from_slice(&5u32.to_le_bytes());
        }
        let (_, index) = index(&damaged);
        assert_eq!(index.data_packets, sound.data_packets, "nothing is lost");
        let said = index.warnings.join(" | ");
        let first = format!("byte {}:", offsets[k]);
        assert!(
            index.warnings.len() == 1
                && said.starts_with(&first)
                && said.contains(&format!("{incl} captured of a 5-byte packet"))
                && said.contains("read as captured"),
            "{damaged_records:?}: {said}"
        );
        if damaged_records.len() == 2 {
            assert!(said.contains("2 records"), "{said}");
        }
    }
}
