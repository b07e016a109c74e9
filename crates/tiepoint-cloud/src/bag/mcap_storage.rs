//! ROS 2 bags in the MCAP storage (rosbag2's default since Iron; also what Foxglove and
//! ros2 bag convert write): messages in file order, chunks decompressed as they come, so
//! memory stays at a chunk whatever the file's size.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufReader;
use std::path::PathBuf;

use super::sqlite::{BagError, BagMessage, BagTopic};

/// An open MCAP bag (one or more `.mcap` files).
pub struct McapBag {
    files: Vec<PathBuf>,
    /// Topics, in the order first seen.
    pub topics: Vec<BagTopic>,
}

fn mcap_error(path: &std::path::Path, e: impl std::fmt::Display) -> BagError {
    BagError::Sqlite {
        path: path.display().to_string(),
        reason: format!("the MCAP file is damaged or cut: {e}"),
    }
}

/// No record (a chunk, a message) is read that is longer than this: a damaged length cannot
/// ask for more memory than a real bag's chunk needs.
const MAX_RECORD_BYTES: u64 = 512 << 20;

fn reader(path: &std::path::Path) -> Result<mcap::io::MessageReader<BufReader<File>>, BagError> {
    let fail = |e: std::io::Error| BagError::Io {
        path: path.display().to_string(),
        reason: e.to_string(),
    };
    let f = File::open(path).map_err(fail)?;
    let len = f.metadata().map_err(fail)?.len();
    // A compressed chunk may hold more than the file: room for a ratio of 32.
    let limit = len.saturating_mul(32).clamp(64 << 20, MAX_RECORD_BYTES) as usize;
    let options = mcap::sans_io::LinearReaderOptions::default().with_record_length_limit(limit);
    Ok(mcap::io::MessageReader::new_with_options(
        BufReader::with_capacity(1 << 20, f),
        options,
    ))
}

impl McapBag {
    /// Opens the files of a bag and counts each topic's messages (one pass).
    pub fn open(files: &[PathBuf]) -> Result<Self, BagError> {
        let mut topics: Vec<BagTopic> = Vec::new();
        let mut at: BTreeMap<String, usize> = BTreeMap::new();
        for path in files {
            for m in reader(path)? {
                let m = m.map_err(|e| mcap_error(path, e))?;
                let c = &m.channel;
                match at.get(&c.topic) {
                    Some(&i) => topics[i].messages += 1,
                    None => {
                        at.insert(c.topic.clone(), topics.len());
                        topics.push(BagTopic {
                            name: c.topic.clone(),
                            type_name: c.schema.as_ref().map_or(String::new(), |s| s.name.clone()),
                            serialization: c.message_encoding.clone(),
                            messages: 1,
                        });
                    }
                }
            }
        }
        Ok(Self {
            files: files.to_vec(),
            topics,
        })
    }

    /// Calls `visit` for every message of `topic` in file order (its id: its place among
    /// the topic's messages of that file); `visit` returns `false` to stop.
    pub fn for_each(
        &self,
        topic: &str,
        visit: &mut dyn FnMut(BagMessage<'_>) -> Result<bool, BagError>,
    ) -> Result<(), BagError> {
        for (k, path) in self.files.iter().enumerate() {
            let mut id = 0i64;
            for m in reader(path)? {
                let m = m.map_err(|e| mcap_error(path, e))?;
                if m.channel.topic != topic {
                    continue;
                }
                let go = visit(BagMessage {
                    file: k,
                    id,
                    timestamp_ns: m.log_time.min(i64::MAX as u64) as i64,
                    data: &m.data,
                })?;
                id += 1;
                if !go {
                    return Ok(());
                }
            }
        }
        Ok(())
    }
}
