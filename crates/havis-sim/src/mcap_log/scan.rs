//! Reading the records of an MCAP file that may have been cut short.
//!
//! # Design
//! A log whose writer was killed (SIGKILL, power loss) ends inside a chunk: the `mcap` crate
//! writes a chunk as a placeholder header (record length and sizes `u64::MAX`) followed by the
//! compressed stream, and fills the header in only when the chunk is closed. [`scan`] walks
//! the records in file order by their opcode and length, as the MCAP spec lays them out:
//! - a whole record is parsed with `mcap::parse_record`; a whole chunk is decompressed and
//!   its records kept up to the first damaged one;
//! - a chunk that runs past the end of the file (the one being written when the writer died)
//!   is decompressed as a stream as far as its bytes go (zstd decodes any prefix of a frame),
//!   and every record inside it that is complete is kept: what `mcap recover` of the reference
//!   Go tool does;
//! - any other record cut by the end of the file, or a damaged one, ends the scan.
//!
//! Only a file that is not MCAP at all (bad magic) is an error. Summary-section records
//! (after `DataEnd`) are skipped: they repeat what the data section holds.

use std::io::Read;

use mcap::read::ChunkReader;
use mcap::records::{op, ChunkHeader, Record};

use super::LogError;

/// Why a chunk could not be read (kept in [`Scan::stopped`] as text).
#[derive(Debug, thiserror::Error)]
enum Damage {
    /// The chunk's header ends before its data.
    #[error("chunk header cut short")]
    HeaderCut,
    /// The zstd stream cannot be started.
    #[error("zstd: {0}")]
    Zstd(std::io::Error),
    /// A compression this reader does not salvage.
    #[error("cut chunk with compression {0:?}: not recoverable")]
    Compression(String),
    /// The `mcap` crate refused the chunk or a record in it.
    #[error("{0}")]
    Mcap(mcap::McapError),
}

/// What [`scan`] found.
#[derive(Debug, Default)]
pub struct Scan {
    /// Data-section records in file order, the contents of chunks in place of the chunks
    /// (schemas, channels, messages, metadata, attachments).
    pub records: Vec<Record<'static>>,
    /// The file ended with its footer.
    pub complete: bool,
    /// Whole chunks read.
    pub chunks: u64,
    /// Messages taken from a chunk that was cut short.
    pub cut_chunk_messages: u64,
    /// Why the scan stopped before a footer, if it did (`None` for a complete file).
    pub stopped: Option<String>,
}

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(b.get(at..at + 8)?.try_into().ok()?))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(b.get(at..at + 4)?.try_into().ok()?))
}

/// Records of an uncompressed chunk body, up to the first incomplete or damaged one.
fn inner_records(body: &[u8], out: &mut Vec<Record<'static>>) -> u64 {
    let mut pos = 0usize;
    let mut messages = 0;
    while let (Some(&opcode), Some(len)) = (body.get(pos), u64_at(body, pos + 1)) {
        let start = pos + 9;
        let Some(end) = usize::try_from(len).ok().and_then(|l| start.checked_add(l)).filter(|e| *e <= body.len())
        else {
            break;
        };
        let Ok(rec) = mcap::parse_record(opcode, &body[start..end]) else { break };
        messages += u64::from(matches!(rec, Record::Message { .. }));
        out.push(rec.into_owned());
        pos = end;
    }
    messages
}

/// Decompress as much of a cut chunk as its bytes allow and keep its complete records.
/// `rest` starts right after the opcode and (placeholder) length of the chunk record.
fn salvage_cut_chunk(rest: &[u8], out: &mut Vec<Record<'static>>) -> Result<u64, Damage> {
    // message_start_time, message_end_time, uncompressed_size, uncompressed_crc, then the
    // compression name (u32 length + bytes) and compressed_size, then the data.
    let name_len = u32_at(rest, 28).ok_or(Damage::HeaderCut)? as usize;
    let name = rest.get(32..32 + name_len).ok_or(Damage::HeaderCut)?;
    let data_at = 32 + name_len + 8;
    let data = rest.get(data_at..).ok_or(Damage::HeaderCut)?;
    let mut body = Vec::new();
    match name {
        b"" => body.extend_from_slice(data),
        b"zstd" => {
            let mut dec = zstd::stream::read::Decoder::new(data).map_err(Damage::Zstd)?;
            // Read until the stream runs out; the error at the cut is expected.
            let mut buf = [0u8; 1 << 16];
            loop {
                match dec.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => body.extend_from_slice(&buf[..n]),
                }
            }
        }
        other => return Err(Damage::Compression(String::from_utf8_lossy(other).into_owned())),
    }
    Ok(inner_records(&body, out))
}

/// Scan `bytes` (see the module doc).
pub fn scan(bytes: &[u8]) -> Result<Scan, LogError> {
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(LogError::Mcap(mcap::McapError::BadMagic));
    }
    let mut s = Scan::default();
    let mut pos = mcap::MAGIC.len();
    loop {
        let (Some(&opcode), Some(len)) = (bytes.get(pos), u64_at(bytes, pos + 1)) else {
            s.stopped = Some(format!("file ends inside a record header at byte {pos}"));
            break;
        };
        let start = pos + 9;
        let end = usize::try_from(len).ok().and_then(|l| start.checked_add(l)).filter(|e| *e <= bytes.len());
        let Some(end) = end else {
            if opcode == op::CHUNK {
                match salvage_cut_chunk(&bytes[start..], &mut s.records) {
                    Ok(n) => {
                        s.cut_chunk_messages = n;
                        s.stopped = Some(format!("file ends inside a chunk at byte {pos}: {n} messages kept from it"));
                    }
                    Err(e) => s.stopped = Some(format!("file ends inside a chunk at byte {pos}: {e}")),
                }
            } else {
                s.stopped = Some(format!("file ends inside a record (opcode {opcode:#04x}) at byte {pos}"));
            }
            break;
        };
        let rec = match mcap::parse_record(opcode, &bytes[start..end]) {
            Ok(r) => r,
            Err(e) => {
                s.stopped = Some(format!("damaged record (opcode {opcode:#04x}) at byte {pos}: {e}"));
                break;
            }
        };
        pos = end;
        match rec {
            Record::Chunk { header, data } => {
                if let Err(e) = read_chunk(header, &data, &mut s.records) {
                    s.stopped = Some(format!("damaged chunk at byte {}: {e}", start - 9));
                    break;
                }
                s.chunks += 1;
            }
            Record::Footer(_) => {
                s.complete = true;
                break;
            }
            Record::DataEnd(_) => {
                // The summary follows: skip to the footer (the last record before the magic).
                let footer_at = bytes.len().checked_sub(mcap::MAGIC.len() + 9 + 20);
                match footer_at.filter(|f| *f >= pos && bytes.get(*f) == Some(&op::FOOTER)) {
                    Some(f) => pos = f,
                    None => {
                        s.stopped = Some("file ends in its summary section".into());
                        break;
                    }
                }
            }
            Record::Schema { .. }
            | Record::Channel(_)
            | Record::Message { .. }
            | Record::Metadata(_)
            | Record::Attachment { .. } => s.records.push(rec.into_owned()),
            // Indexes and the header: rebuilt by a writer, not needed to read.
            _ => {}
        }
    }
    Ok(s)
}

/// Decompress a whole chunk; its records are kept up to the first damaged one.
fn read_chunk(header: ChunkHeader, data: &[u8], out: &mut Vec<Record<'static>>) -> Result<(), Damage> {
    let reader = ChunkReader::new(header, data).map_err(Damage::Mcap)?;
    for rec in reader {
        let rec = rec.map_err(Damage::Mcap)?;
        out.push(rec.into_owned());
    }
    Ok(())
}
