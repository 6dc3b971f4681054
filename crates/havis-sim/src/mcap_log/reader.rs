//! Reading a log back into columns, tolerant of a file cut short.
//!
//! # Design
//! Built on [`super::scan::scan`], which walks the records in file order without the summary
//! (so a file whose writer was killed reads too): every complete message is kept, those of
//! whole chunks and those of a chunk cut by the end of the file alike, in file order;
//! `complete` says whether the file ended with its footer. Only a file that is not MCAP at all
//! (bad magic) is an error.

use std::collections::BTreeMap;
use std::path::Path;

use mcap::records::Record;

use super::LogError;

/// A log as columns: topic -> field -> values, in message order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LogData {
    /// Numeric fields (integers such as `health` as f64).
    pub numbers: BTreeMap<String, BTreeMap<String, Vec<f64>>>,
    /// String fields (`/sweep`'s `mode` and `plant`).
    pub strings: BTreeMap<String, BTreeMap<String, Vec<String>>>,
    /// Log time of every message, ns, per topic (its length is the message count).
    pub log_time_ns: BTreeMap<String, Vec<u64>>,
    /// Metadata records by name (the scenario is `"scenario"` -> `"toml"`).
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
    /// `true` if the file ended with its footer; `false` if it was cut short (then the data
    /// is every complete message before the cut).
    pub complete: bool,
    /// Messages read from a chunk cut short by the end of the file (0 for a complete file).
    pub cut_chunk_messages: u64,
    /// Where and why reading stopped before a footer (`None` for a complete file).
    pub stopped: Option<String>,
}

impl LogData {
    /// Number of messages on `topic` (0 if absent).
    pub fn count(&self, topic: &str) -> usize {
        self.log_time_ns.get(topic).map_or(0, Vec::len)
    }

    /// The numeric column `topic`/`field`, empty if absent.
    pub fn column(&self, topic: &str, field: &str) -> &[f64] {
        self.numbers.get(topic).and_then(|t| t.get(field)).map_or(&[], Vec::as_slice)
    }

    /// The string column `topic`/`field`, empty if absent.
    pub fn text_column(&self, topic: &str, field: &str) -> &[String] {
        self.strings.get(topic).and_then(|t| t.get(field)).map_or(&[], Vec::as_slice)
    }

    /// How the run ended, from the [`super::RUN_METADATA`] record (`None`: the writer did not
    /// finish the log).
    pub fn run_status(&self) -> Option<crate::output::RunStatus> {
        let m = self.metadata.get(super::RUN_METADATA)?;
        Some(crate::output::RunStatus {
            complete: m.get("complete").is_some_and(|v| v == "true"),
            interrupted_by: m.get("interrupted_by").cloned(),
            interrupted_at: m.get("interrupted_at").cloned(),
        })
    }

    /// The scenario TOML stored in the log, if any.
    pub fn scenario_toml(&self) -> Option<&str> {
        self.metadata.get(super::SCENARIO_METADATA)?.get("toml").map(String::as_str)
    }
}

/// Channel id -> topic, learnt from channel records as they come.
type Topics = BTreeMap<u16, String>;

fn commit(out: &mut LogData, topic: &str, log_time: u64, fields: serde_json::Map<String, serde_json::Value>) {
    for (k, v) in fields {
        match v {
            serde_json::Value::Number(n) => out
                .numbers
                .entry(topic.to_owned())
                .or_default()
                .entry(k)
                .or_default()
                .push(n.as_f64().unwrap_or(f64::NAN)),
            serde_json::Value::String(s) => {
                out.strings.entry(topic.to_owned()).or_default().entry(k).or_default().push(s)
            }
            // serde_json writes a non-finite f64 as null.
            serde_json::Value::Null => {
                out.numbers.entry(topic.to_owned()).or_default().entry(k).or_default().push(f64::NAN)
            }
            _ => {}
        }
    }
    out.log_time_ns.entry(topic.to_owned()).or_default().push(log_time);
}

/// Read a log from bytes: every complete message, also of a file cut short.
pub fn read_log(bytes: &[u8]) -> Result<LogData, LogError> {
    let scan = super::scan::scan(bytes)?;
    let mut out = LogData {
        complete: scan.complete,
        cut_chunk_messages: scan.cut_chunk_messages,
        stopped: scan.stopped,
        ..LogData::default()
    };
    let mut topics = Topics::new();
    for rec in scan.records {
        match rec {
            Record::Channel(c) => {
                topics.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                // A message that does not decode ends the reading like damage does.
                let Some(topic) = topics.get(&header.channel_id) else {
                    out.complete = false;
                    out.stopped = Some(LogError::UnknownChannel(header.channel_id).to_string());
                    break;
                };
                let fields = match serde_json::from_slice(&data) {
                    Ok(serde_json::Value::Object(m)) => m,
                    Ok(other) => serde_json::Map::from_iter([("value".to_owned(), other)]),
                    Err(e) => {
                        out.complete = false;
                        out.stopped = Some(format!("message on {topic}: {}", LogError::Json(e)));
                        break;
                    }
                };
                commit(&mut out, topic, header.log_time, fields);
            }
            Record::Metadata(m) => {
                out.metadata.insert(m.name, m.metadata);
            }
            _ => {}
        }
    }
    Ok(out)
}

/// The bytes of the MCAP file `path`: only a regular file is opened, and its 8-byte magic is
/// checked before the rest is read (a large file that is not MCAP costs 8 bytes, not its
/// size in memory). The buffer is the file's size as its metadata says, never a size a
/// record declares.
pub fn read_file(path: &Path) -> Result<Vec<u8>, LogError> {
    use std::io::Read;
    let mut f = crate::input::open_regular(path)?;
    let size = f.metadata()?.len();
    let mut magic = [0u8; 8];
    let mut got = 0;
    while got < magic.len() {
        match f.read(&mut magic[got..]) {
            Ok(0) => break,
            Ok(n) => got += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    if magic[..got] != mcap::MAGIC[..] {
        return Err(LogError::Mcap(mcap::McapError::BadMagic));
    }
    let mut bytes = Vec::with_capacity(usize::try_from(size).unwrap_or(0));
    bytes.extend_from_slice(&magic);
    f.read_to_end(&mut bytes)?;
    Ok(bytes)
}

/// Read a log file (see [`read_log`] and [`read_file`]).
pub fn read_log_file(path: &Path) -> Result<LogData, LogError> {
    read_log(&read_file(path)?)
}
