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
//!
//! Damaged files never abort the process: every length a record declares (its own, a
//! string's, a map's, a schema's or attachment's data, a chunk's compressed and uncompressed
//! sizes) is checked against the bytes actually present before anything is allocated or
//! parsed ([`fields_fit`]); a chunk is decompressed as a stream into a buffer that grows only
//! with the bytes decoded, at most its declared size and [`MAX_CHUNK_BYTES`]; a whole chunk
//! with a CRC is kept only if the CRC matches. Records the reader does not use (indexes,
//! statistics, the header) are skipped by their length without being parsed.

use std::io::Read;

use mcap::records::{op, Record};

use super::LogError;

/// Largest uncompressed chunk read: 256 MiB, 256 times the chunks havis writes
/// (`CHUNK_SIZE_BYTES`, 1 MiB) and 32 times the largest chunk size the
/// reference writers default to; a declared size beyond it is damage, not a buffer size.
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// Why a chunk could not be read (kept in [`Scan::stopped`] as text).
#[derive(Debug, thiserror::Error)]
enum Damage {
    /// The chunk's header ends before its data.
    #[error("chunk header cut short")]
    HeaderCut,
    /// The zstd stream is damaged.
    #[error("zstd: {0}")]
    Zstd(std::io::Error),
    /// A compression this reader does not decode.
    #[error("chunk with compression {0:?}: not readable")]
    Compression(String),
    /// The declared uncompressed size is beyond what a chunk may hold.
    #[error("chunk declares {0} uncompressed bytes, more than the {MAX_CHUNK_BYTES} accepted")]
    TooLarge(u64),
    /// The chunk decompressed to another size than its header says.
    #[error("chunk decompressed to {got} bytes, its header says {declared}")]
    Size { got: u64, declared: u64 },
    /// The CRC of the uncompressed records does not match.
    #[error("chunk CRC mismatch (stored {stored:#010x}, computed {computed:#010x})")]
    Crc { stored: u32, computed: u32 },
    /// A record inside the chunk is damaged.
    #[error("damaged record (opcode {opcode:#04x}) at byte {at} of the chunk: {why}")]
    Record { opcode: u8, at: usize, why: String },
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
    Some(u64::from_le_bytes(b.get(at..at.checked_add(8)?)?.try_into().ok()?))
}

/// A cursor over a record body that only ever hands out bytes that are there.
struct Cur<'a> {
    b: &'a [u8],
}

impl<'a> Cur<'a> {
    fn take(&mut self, n: u64) -> Option<&'a [u8]> {
        let n = usize::try_from(n).ok().filter(|n| *n <= self.b.len())?;
        let (head, rest) = self.b.split_at(n);
        self.b = rest;
        Some(head)
    }
    fn u32(&mut self) -> Option<u32> {
        Some(u32::from_le_bytes(self.take(4)?.try_into().ok()?))
    }
    fn u64(&mut self) -> Option<u64> {
        Some(u64::from_le_bytes(self.take(8)?.try_into().ok()?))
    }
    /// A length-prefixed (u32) string or byte array.
    fn prefixed(&mut self) -> Option<&'a [u8]> {
        let n = self.u32()?;
        self.take(u64::from(n))
    }
    /// A string map: a u32 byte length, then key/value strings filling exactly that length.
    fn map(&mut self) -> Option<()> {
        let n = self.u32()?;
        let mut inner = Cur { b: self.take(u64::from(n))? };
        while !inner.b.is_empty() {
            inner.prefixed()?;
            inner.prefixed()?;
        }
        Some(())
    }
}

/// Whether every length `body` (a record of `opcode`) declares fits in the bytes it has:
/// checked before `mcap::parse_record`, which reserves a declared length before reading it
/// and slices by it.
fn fields_fit(opcode: u8, body: &[u8]) -> bool {
    let mut c = Cur { b: body };
    let ok = match opcode {
        op::SCHEMA => c.take(2).and_then(|_| c.prefixed()).and_then(|_| c.prefixed()).and_then(|_| c.prefixed()),
        op::CHANNEL => {
            c.take(4).and_then(|_| c.prefixed()).and_then(|_| c.prefixed()).and_then(|_| c.map()).map(|_| &[][..])
        }
        op::MESSAGE => c.take(22),
        op::METADATA => c.prefixed().and_then(|_| c.map()).map(|_| &[][..]),
        op::ATTACHMENT => c
            .take(16)
            .and_then(|_| c.prefixed())
            .and_then(|_| c.prefixed())
            .and_then(|_| c.u64())
            .and_then(|n| c.take(n))
            .and_then(|_| c.take(4)),
        op::CHUNK => c.take(28).and_then(|_| c.prefixed()).and_then(|_| c.u64()).and_then(|n| c.take(n)),
        op::FOOTER => c.take(20),
        op::DATA_END => c.take(4),
        _ => Some(&[][..]),
    };
    ok.is_some()
}

/// Parse a record whose lengths were checked; `Err` holds why it is damaged.
fn parse(opcode: u8, body: &[u8]) -> Result<Record<'_>, String> {
    if !fields_fit(opcode, body) {
        return Err("a length it declares runs past its end".into());
    }
    // A last guard: a parser panic on a damaged record is damage, not a crash.
    match std::panic::catch_unwind(|| mcap::parse_record(opcode, body)) {
        Ok(Ok(r)) => Ok(r),
        Ok(Err(e)) => Err(e.to_string()),
        Err(_) => Err("the record parser failed on it".into()),
    }
}

/// Whether the reader keeps records of this opcode (the rest is skipped unparsed).
fn wanted(opcode: u8) -> bool {
    matches!(
        opcode,
        op::SCHEMA | op::CHANNEL | op::MESSAGE | op::METADATA | op::ATTACHMENT | op::CHUNK | op::FOOTER | op::DATA_END
    )
}

/// Records of an uncompressed chunk body, up to the first incomplete or damaged one (then
/// `Err` says which).
fn inner_records(body: &[u8], out: &mut Vec<Record<'static>>, messages: &mut u64) -> Result<(), Damage> {
    let mut pos = 0usize;
    while pos < body.len() {
        let (Some(&opcode), Some(len)) = (body.get(pos), u64_at(body, pos + 1)) else {
            return Err(Damage::Record { opcode: body[pos], at: pos, why: "header cut short".into() });
        };
        let start = pos + 9;
        let Some(end) = usize::try_from(len).ok().and_then(|l| start.checked_add(l)).filter(|e| *e <= body.len())
        else {
            return Err(Damage::Record { opcode, at: pos, why: format!("declares {len} bytes past the chunk's end") });
        };
        if wanted(opcode) && !matches!(opcode, op::CHUNK | op::FOOTER | op::DATA_END) {
            let rec = parse(opcode, &body[start..end]).map_err(|why| Damage::Record { opcode, at: pos, why })?;
            *messages += u64::from(matches!(rec, Record::Message { .. }));
            out.push(rec.into_owned());
        }
        pos = end;
    }
    Ok(())
}

/// Decompress `data` (compression `name`) into at most `limit` bytes; the bytes decoded
/// before a damaged or cut stream are returned with the damage.
fn decompress(name: &[u8], data: &[u8], limit: u64) -> (Vec<u8>, Option<Damage>) {
    match name {
        b"" => (data[..data.len().min(limit as usize)].to_vec(), None),
        b"zstd" => {
            let mut body = Vec::new();
            let mut dec = match zstd::stream::read::Decoder::with_buffer(data) {
                Ok(d) => d.take(limit),
                Err(e) => return (body, Some(Damage::Zstd(e))),
            };
            let mut buf = [0u8; 1 << 16];
            loop {
                match dec.read(&mut buf) {
                    Ok(0) => return (body, None),
                    Ok(n) => body.extend_from_slice(&buf[..n]),
                    Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                    Err(e) => return (body, Some(Damage::Zstd(e))),
                }
            }
        }
        other => (Vec::new(), Some(Damage::Compression(String::from_utf8_lossy(other).into_owned()))),
    }
}

/// Decompress as much of a cut chunk as its bytes allow and keep its complete records.
/// `rest` starts right after the opcode and (placeholder) length of the chunk record.
fn salvage_cut_chunk(rest: &[u8], out: &mut Vec<Record<'static>>) -> Result<u64, Damage> {
    // message_start_time, message_end_time, uncompressed_size, uncompressed_crc, then the
    // compression name (u32 length + bytes) and compressed_size, then the data.
    let mut c = Cur { b: rest };
    c.take(28).ok_or(Damage::HeaderCut)?;
    let name = c.prefixed().ok_or(Damage::HeaderCut)?;
    c.take(8).ok_or(Damage::HeaderCut)?;
    // The error at the cut is expected: keep what decoded.
    let (body, _) = decompress(name, c.b, MAX_CHUNK_BYTES);
    let mut n = 0;
    // A record cut by the end of the decoded bytes is where the salvage ends.
    let _ = inner_records(&body, out, &mut n);
    Ok(n)
}

/// Decompress a whole chunk and keep its records: all of them, or for a damaged chunk
/// without CRC those before the damage (none for a damaged chunk with a CRC).
fn read_chunk(body: &[u8], out: &mut Vec<Record<'static>>) -> Result<(), Damage> {
    let mut c = Cur { b: body };
    let (_start, _end) = (c.u64().ok_or(Damage::HeaderCut)?, c.u64().ok_or(Damage::HeaderCut)?);
    let declared = c.u64().ok_or(Damage::HeaderCut)?;
    let stored = c.u32().ok_or(Damage::HeaderCut)?;
    let name = c.prefixed().ok_or(Damage::HeaderCut)?;
    let size = c.u64().ok_or(Damage::HeaderCut)?;
    let data = c.take(size).ok_or(Damage::HeaderCut)?;
    if declared > MAX_CHUNK_BYTES {
        return Err(Damage::TooLarge(declared));
    }
    // One byte more than declared, to see a stream longer than its header says.
    let (plain, damage) = decompress(name, data, declared + 1);
    let got = plain.len() as u64;
    let mut n = 0;
    // A damaged stream may have decoded wrong bytes before the damage showed: with a CRC to
    // check them against, none is kept; without, the records up to the damage are.
    if let Some(d) = damage {
        if stored == 0 {
            let _ = inner_records(&plain, out, &mut n);
        }
        return Err(d);
    }
    if got != declared {
        if stored == 0 {
            let _ = inner_records(&plain[..plain.len().min(declared as usize)], out, &mut n);
        }
        return Err(Damage::Size { got, declared });
    }
    if stored != 0 {
        let computed = crc32fast::hash(&plain);
        if computed != stored {
            return Err(Damage::Crc { stored, computed });
        }
    }
    inner_records(&plain, out, &mut n)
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
                match salvage_cut_chunk(&bytes[start.min(bytes.len())..], &mut s.records) {
                    Ok(n) => {
                        s.cut_chunk_messages = n;
                        s.stopped = Some(format!("file ends inside a chunk at byte {pos}: {n} messages kept from it"));
                    }
                    Err(e) => s.stopped = Some(format!("file ends inside a chunk at byte {pos}: {e}")),
                }
            } else {
                s.stopped = Some(format!(
                    "file ends inside a record (opcode {opcode:#04x}) at byte {pos}: it declares {len} bytes, {} remain",
                    bytes.len().saturating_sub(start)
                ));
            }
            break;
        };
        let body = &bytes[start..end];
        pos = end;
        if !wanted(opcode) {
            // Indexes, statistics, the header: rebuilt by a writer, not needed to read.
            continue;
        }
        if opcode == op::CHUNK {
            if let Err(e) = read_chunk(body, &mut s.records) {
                s.stopped = Some(format!("damaged chunk at byte {}: {e}", start - 9));
                break;
            }
            s.chunks += 1;
            continue;
        }
        let rec = match parse(opcode, body) {
            Ok(r) => r,
            Err(e) => {
                s.stopped = Some(format!("damaged record (opcode {opcode:#04x}) at byte {}: {e}", start - 9));
                break;
            }
        };
        match rec {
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
            _ => {}
        }
    }
    Ok(s)
}
