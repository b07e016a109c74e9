//! ROS 2 bags in the SQLite 3 storage (`.db3`, rosbag2's default before Iron): the topics
//! table and the messages, in recording order, read-only.

use std::path::{Path, PathBuf};

use rusqlite::{Connection, OpenFlags};
use serde::Serialize;

/// Why a bag could not be read.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    /// A file of the bag could not be read.
    #[error("cannot read {path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        reason: String,
    },
    /// The SQLite file is not a rosbag2 database (or is damaged).
    #[error("{path} is not a readable ROS 2 bag database: {reason}")]
    Sqlite {
        /// The file.
        path: String,
        /// SQLite's words.
        reason: String,
    },
    /// The bag's `metadata.yaml` cannot be used.
    #[error("{path}: {reason}")]
    Metadata {
        /// The file.
        path: String,
        /// What is wrong.
        reason: String,
    },
    /// No topic of a type tiepoint reads, or the one asked for is not there.
    #[error("{0}")]
    Topic(String),
    /// A message could not be deserialised.
    #[error("message {id} of {topic}: {source}")]
    Message {
        /// The topic.
        topic: String,
        /// The message's row id.
        id: i64,
        /// What is wrong with it.
        source: super::cdr::CdrError,
    },
    /// The progress callback returned `Break`.
    #[error("reading the bag was cancelled")]
    Cancelled,
}

/// A topic of a bag.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct BagTopic {
    /// e.g. "/pandar_packets".
    pub name: String,
    /// e.g. "pandar_msgs/msg/PandarScan".
    pub type_name: String,
    /// "cdr".
    pub serialization: String,
    /// Messages of the topic, over every file of the bag.
    pub messages: u64,
}

/// A message, borrowed for the time of a callback.
pub struct BagMessage<'a> {
    /// Which file of the bag.
    pub file: usize,
    /// Its row id in that file.
    pub id: i64,
    /// Receive time, ns since the Unix epoch.
    pub timestamp_ns: i64,
    /// The serialised message.
    pub data: &'a [u8],
}

/// An open SQLite ROS 2 bag (one or more `.db3` files).
pub struct SqliteBag {
    files: Vec<(PathBuf, Connection)>,
    /// Topics, in id order of the first file.
    pub topics: Vec<BagTopic>,
}

fn sqlite_error(path: &Path, e: rusqlite::Error) -> BagError {
    BagError::Sqlite {
        path: path.display().to_string(),
        reason: e.to_string(),
    }
}

impl SqliteBag {
    /// Opens the database files of a bag, in order.
    pub fn open(files: &[PathBuf]) -> Result<Self, BagError> {
        let mut opened = Vec::new();
        let mut topics: Vec<BagTopic> = Vec::new();
        for path in files {
            let c = Connection::open_with_flags(
                path,
                OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
            )
            .map_err(|e| sqlite_error(path, e))?;
            let mut q = c
                .prepare(
                    "SELECT t.name, t.type, t.serialization_format, \
                     (SELECT COUNT(*) FROM messages m WHERE m.topic_id = t.id) \
                     FROM topics t ORDER BY t.id",
                )
                .map_err(|e| sqlite_error(path, e))?;
            let rows = q
                .query_map([], |r| {
                    Ok(BagTopic {
                        name: r.get(0)?,
                        type_name: r.get(1)?,
                        serialization: r.get(2)?,
                        messages: r.get::<_, i64>(3)?.max(0) as u64,
                    })
                })
                .map_err(|e| sqlite_error(path, e))?;
            for t in rows {
                let t = t.map_err(|e| sqlite_error(path, e))?;
                match topics.iter_mut().find(|k| k.name == t.name) {
                    Some(k) => k.messages += t.messages,
                    None => topics.push(t),
                }
            }
            drop(q);
            opened.push((path.clone(), c));
        }
        Ok(Self {
            files: opened,
            topics,
        })
    }

    /// Calls `visit` for every message of `topic`, file by file, in receive-time order
    /// (ties by row id); `visit` returns `false` to stop.
    pub fn for_each(
        &self,
        topic: &str,
        visit: &mut dyn FnMut(BagMessage<'_>) -> Result<bool, BagError>,
    ) -> Result<(), BagError> {
        for (k, (path, c)) in self.files.iter().enumerate() {
            let mut q = c
                .prepare(
                    "SELECT m.id, m.timestamp, m.data FROM messages m JOIN topics t \
                     ON m.topic_id = t.id WHERE t.name = ?1 ORDER BY m.timestamp, m.id",
                )
                .map_err(|e| sqlite_error(path, e))?;
            let mut rows = q.query([topic]).map_err(|e| sqlite_error(path, e))?;
            while let Some(r) = rows.next().map_err(|e| sqlite_error(path, e))? {
                let id: i64 = r.get(0).map_err(|e| sqlite_error(path, e))?;
                let timestamp_ns: i64 = r.get(1).map_err(|e| sqlite_error(path, e))?;
                let data = r
                    .get_ref(2)
                    .and_then(|v| v.as_blob().map_err(Into::into))
                    .map_err(|e| sqlite_error(path, e))?;
                if !visit(BagMessage {
                    file: k,
                    id,
                    timestamp_ns,
                    data,
                })? {
                    return Ok(());
                }
            }
        }
        Ok(())
    }

    /// One message by file and row id.
    pub fn message(&self, file: usize, id: i64) -> Result<Vec<u8>, BagError> {
        let (path, c) = &self.files[file];
        c.query_row("SELECT data FROM messages WHERE id = ?1", [id], |r| {
            r.get::<_, Vec<u8>>(0)
        })
        .map_err(|e| sqlite_error(path, e))
    }
}
