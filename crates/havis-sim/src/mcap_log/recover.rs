//! `havis mcap recover`: rewrite a damaged or cut-short MCAP file as a valid one.
//!
//! # Design
//! What `mcap recover` of the reference Go tool does: every schema, channel, message,
//! metadata record and attachment that [`super::scan::scan`] can read (whole chunks, and the
//! complete messages of a chunk cut by the end of the file) is written, in file order, to a
//! new file with the `mcap` crate's writer, which rebuilds the chunks, indexes, summary and
//! footer. Schema and channel ids are re-assigned by the writer and messages follow their
//! channel. The new file also gets the metadata record [`RECOVERED_METADATA`] (source file and
//! counts) and, if the source had no [`super::RUN_METADATA`] (its writer never finished it),
//! one saying the run is incomplete, so that a recovered log is never taken for a complete
//! run.

use std::cell::RefCell;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::{Path, PathBuf};
use std::rc::Rc;

use mcap::records::{MessageHeader, Metadata, Record};
use mcap::{Compression, WriteOptions};

use super::writer::{CHUNK_SIZE_BYTES, COMPRESSION_LEVEL};
use super::{LogError, RUN_METADATA};

/// Name of the metadata record a recovered file carries (keys `source`, `messages`,
/// `cut_chunk_messages`, `footer_found`, `stopped`).
pub const RECOVERED_METADATA: &str = "havis.recovered";

/// What a recovery kept.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RecoverReport {
    /// Messages written.
    pub messages: u64,
    /// Of which from a chunk cut short.
    pub cut_chunk_messages: u64,
    /// Schemas written.
    pub schemas: usize,
    /// Channels written.
    pub channels: usize,
    /// Metadata records written (the source's).
    pub metadata: usize,
    /// Attachments written.
    pub attachments: usize,
    /// Messages dropped because their channel was never declared.
    pub orphan_messages: u64,
    /// The source ended with its footer (nothing was missing).
    pub footer_found: bool,
    /// Where and why the source's readable part ended.
    pub stopped: Option<String>,
}

impl core::fmt::Display for RecoverReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{} messages ({} from a chunk cut short), {} schemas, {} channels, {} metadata records, {} attachments",
            self.messages, self.cut_chunk_messages, self.schemas, self.channels, self.metadata, self.attachments
        )?;
        if self.orphan_messages > 0 {
            write!(f, "; {} messages on undeclared channels dropped", self.orphan_messages)?;
        }
        match &self.stopped {
            Some(s) => write!(f, "; source: {s}"),
            None => write!(f, "; source was complete (footer found)"),
        }
    }
}

/// Recover `bytes` (the source, named `source` in the new file's metadata) into `w`.
pub fn recover_to<W: Write + Seek>(bytes: &[u8], source: &str, w: W) -> Result<(W, RecoverReport), LogError> {
    let scan = super::scan::scan(bytes)?;
    let opts = WriteOptions::new()
        .compression(Some(Compression::Zstd))
        .chunk_size(Some(CHUNK_SIZE_BYTES))
        .compression_level(COMPRESSION_LEVEL)
        .compression_threads(0)
        .profile("")
        .library(concat!("havis-sim/", env!("CARGO_PKG_VERSION"), " (recovered)"));
    let mut out = opts.create(w)?;
    let mut r = RecoverReport {
        footer_found: scan.complete,
        stopped: scan.stopped.clone(),
        cut_chunk_messages: scan.cut_chunk_messages,
        ..RecoverReport::default()
    };
    let mut schemas: BTreeMap<u16, u16> = BTreeMap::new();
    let mut channels: BTreeMap<u16, u16> = BTreeMap::new();
    let mut has_run = false;
    for rec in scan.records {
        match rec {
            Record::Schema { header, data } => {
                if let std::collections::btree_map::Entry::Vacant(e) = schemas.entry(header.id) {
                    e.insert(out.add_schema(&header.name, &header.encoding, &data)?);
                    r.schemas += 1;
                }
            }
            Record::Channel(c) => {
                if channels.contains_key(&c.id) {
                    continue;
                }
                // Schema 0 means "no schema"; an undeclared one is treated the same.
                let schema = schemas.get(&c.schema_id).copied().unwrap_or(0);
                let id = out.add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)?;
                channels.insert(c.id, id);
                r.channels += 1;
            }
            Record::Message { header, data } => match channels.get(&header.channel_id) {
                Some(&id) => {
                    out.write_to_known_channel(&MessageHeader { channel_id: id, ..header }, &data)?;
                    r.messages += 1;
                }
                None => r.orphan_messages += 1,
            },
            Record::Metadata(m) => {
                has_run |= m.name == RUN_METADATA;
                out.write_metadata(&m)?;
                r.metadata += 1;
            }
            Record::Attachment { header, data, .. } => {
                out.attach(&mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                })?;
                r.attachments += 1;
            }
            _ => {}
        }
    }
    // Messages from the cut chunk that were dropped as orphans do not count as kept.
    r.cut_chunk_messages = r.cut_chunk_messages.min(r.messages);
    if !has_run {
        let mut m = BTreeMap::new();
        m.insert("complete".to_owned(), "false".to_owned());
        m.insert("interrupted_at".to_owned(), "cut short; recovered by havis mcap recover".to_owned());
        out.write_metadata(&Metadata { name: RUN_METADATA.to_owned(), metadata: m })?;
    }
    let mut m = BTreeMap::new();
    m.insert("source".to_owned(), source.to_owned());
    m.insert("messages".to_owned(), r.messages.to_string());
    m.insert("cut_chunk_messages".to_owned(), r.cut_chunk_messages.to_string());
    m.insert("footer_found".to_owned(), r.footer_found.to_string());
    m.insert("stopped".to_owned(), r.stopped.clone().unwrap_or_default());
    out.write_metadata(&Metadata { name: RECOVERED_METADATA.to_owned(), metadata: m })?;
    out.finish()?;
    let mut w = out.into_inner();
    w.flush()?;
    Ok((w, r))
}

/// Why [`recover_file`] failed: the input could not be read, or the output not written.
#[derive(Debug)]
pub enum RecoverError {
    /// Reading the input (or the input is not MCAP).
    Input(PathBuf, LogError),
    /// Creating, writing or renaming the output (the OS error of the first failed write).
    Output(PathBuf, LogError),
}

impl core::fmt::Display for RecoverError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Input(p, e) => write!(f, "input {}: {e}", p.display()),
            Self::Output(p, e) => write!(f, "output {}: {e}", p.display()),
        }
    }
}

impl std::error::Error for RecoverError {}

/// A writer that keeps the first I/O error it saw: the `mcap` writer answers every call after
/// a failed one with "attempted another write after a write method failed", and that first
/// error (ENOSPC, EIO) is what a user needs.
struct FirstError<W> {
    inner: W,
    first: Rc<RefCell<Option<std::io::Error>>>,
}

impl<W> FirstError<W> {
    fn keep<T>(&self, r: std::io::Result<T>) -> std::io::Result<T> {
        if let Err(e) = &r {
            let mut f = self.first.borrow_mut();
            if f.is_none() {
                *f = Some(match e.raw_os_error() {
                    Some(code) => std::io::Error::from_raw_os_error(code),
                    None => std::io::Error::new(e.kind(), e.to_string()),
                });
            }
        }
        r
    }
}

impl<W: Write> Write for FirstError<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let r = self.inner.write(buf);
        self.keep(r)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        let r = self.inner.flush();
        self.keep(r)
    }
}

impl<W: Seek> Seek for FirstError<W> {
    fn seek(&mut self, pos: std::io::SeekFrom) -> std::io::Result<u64> {
        let r = self.inner.seek(pos);
        self.keep(r)
    }
}

/// Recover the file `input` into a new file `output` (written as `output` only once
/// complete: first to a temporary name beside it, then renamed). Only a regular file is
/// read, its magic checked first ([`super::read_file`]).
pub fn recover_file(input: &Path, output: &Path) -> Result<RecoverReport, RecoverError> {
    let bytes = super::read_file(input).map_err(|e| RecoverError::Input(input.to_path_buf(), e))?;
    let out_err = |e: LogError| RecoverError::Output(output.to_path_buf(), e);
    let tmp = crate::output::partial_path(output);
    let file = File::create(&tmp).map_err(|e| out_err(e.into()))?;
    let first = Rc::new(RefCell::new(None));
    let w = BufWriter::new(FirstError { inner: file, first: first.clone() });
    let res = recover_to(&bytes, &input.display().to_string(), w).and_then(|(w, r)| {
        let f = w.into_inner().map_err(|e| LogError::Io(e.into_error()))?;
        f.inner.sync_all()?;
        Ok(r)
    });
    let res = res.and_then(|r| {
        std::fs::rename(&tmp, output)?;
        Ok(r)
    });
    res.map_err(|e| {
        let _ = std::fs::remove_file(&tmp);
        match first.borrow_mut().take() {
            Some(io) => out_err(LogError::Io(io)),
            None => out_err(e),
        }
    })
}
