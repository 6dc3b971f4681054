//! Reading input files (scenarios, records, MCAP logs) without blocking or unbounded memory.
//!
//! # Design
//! Every input of havis is a file given by path. Before opening one, [`open_regular`] looks at
//! what the path names: a directory, a FIFO, a socket or a device is refused with the path and
//! its kind (opening a FIFO for reading would block until some writer appears, and reading
//! `/dev/zero` never ends), so the message is never "no such file" for a path that exists.
//! Having opened it, the file's own metadata is checked again (the path may have changed in
//! between) and its size is compared with the caller's cap *before* anything is read: a 2 GB
//! scenario is refused at once, not after 6 GB of parsing. [`read_capped`] then reads at most
//! `cap` bytes (a file that grows while it is read is cut at the cap and refused).
//!
//! Line-oriented inputs (CSV records, which are streamed and may be any number of lines long)
//! are read by [`CappedLines`], which holds at most [`MAX_LINE_BYTES`] of one line: a file of
//! one 2 GB line is refused at its first 64 KiB, naming the line, instead of being buffered
//! whole (a `BufRead::lines` iterator grows its `String` to the line's length).

use std::fs::File;
use std::io::{self, BufRead, Read};
use std::path::Path;

/// What kind of file system object `meta` describes, for messages.
fn kind(meta: &std::fs::Metadata) -> &'static str {
    kind_of(&meta.file_type())
}

/// What kind of file system object `t` is, for messages (`a directory`, `a regular file`,
/// `a FIFO (named pipe)`, ...).
pub fn kind_of(t: &std::fs::FileType) -> &'static str {
    if t.is_dir() {
        return "a directory";
    }
    if t.is_file() {
        return "a regular file";
    }
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_fifo() {
            return "a FIFO (named pipe)";
        }
        if t.is_socket() {
            return "a socket";
        }
        if t.is_char_device() || t.is_block_device() {
            return "a device";
        }
    }
    "not a regular file"
}

/// Open `path` for reading if it is a regular file (symlinks followed). The error's kind is
/// the OS's for a missing or unreadable file, `InvalidInput` for a directory, FIFO, socket or
/// device; its text says which, without the path (callers add it).
pub fn open_regular(path: &Path) -> io::Result<File> {
    let not_regular = |m: &std::fs::Metadata| {
        io::Error::new(io::ErrorKind::InvalidInput, format!("is {}, not a regular file", kind(m)))
    };
    let meta = std::fs::metadata(path)?;
    if !meta.is_file() {
        return Err(not_regular(&meta));
    }
    let f = File::open(path)?;
    let meta = f.metadata()?;
    if !meta.is_file() {
        return Err(not_regular(&meta));
    }
    Ok(f)
}

/// The error of a file larger than a reader accepts.
pub fn too_large(size: u64, cap: u64) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidData, format!("is {size} bytes, more than the {cap} bytes accepted"))
}

/// Read all of the regular file `path` if it holds at most `cap` bytes (see the module doc).
pub fn read_capped(path: &Path, cap: u64) -> io::Result<Vec<u8>> {
    let f = open_regular(path)?;
    let size = f.metadata()?.len();
    if size > cap {
        return Err(too_large(size, cap));
    }
    let mut bytes = Vec::with_capacity(size as usize);
    f.take(cap + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > cap {
        return Err(too_large(bytes.len() as u64, cap));
    }
    Ok(bytes)
}

/// [`read_capped`] as UTF-8 text; a leading UTF-8 byte-order mark is dropped (editors on
/// Windows write one).
pub fn read_text_capped(path: &Path, cap: u64) -> io::Result<String> {
    let mut bytes = read_capped(path, cap)?;
    if bytes.starts_with(b"\xEF\xBB\xBF") {
        bytes.drain(..3);
    }
    String::from_utf8(bytes).map_err(|e| {
        io::Error::new(io::ErrorKind::InvalidData, format!("is not UTF-8 text (byte {})", e.utf8_error().valid_up_to()))
    })
}

/// Largest scenario (TOML) file read: 16 MiB, 1 000 times the default scenario's size; a
/// scenario is a few kB of keys, anything near this is not one.
pub const MAX_SCENARIO_BYTES: u64 = 16 << 20;

/// Longest line of a line-oriented input (CSV records) read: 64 KiB. A record line holds a
/// handful of numbers, each at most 24 characters in shortest round-trip form
/// (`-2.2250738585072014e-308`), so 64 KiB is room for about 2 700 columns, a generous
/// multiple of any data logger's export (a header of long column names included), while a
/// line beyond it costs at most 64 KiB plus the reader's buffer before it is refused.
pub const MAX_LINE_BYTES: usize = 64 << 10;

/// `s` for a message: at most `max` characters, the rest replaced by `... (N bytes)`, so a
/// cell of a damaged file (up to [`MAX_LINE_BYTES`]) is not echoed whole.
pub fn excerpt(s: &str, max: usize) -> String {
    match s.char_indices().nth(max) {
        None => s.to_owned(),
        Some((cut, _)) => format!("{}... ({} bytes)", &s[..cut], s.len()),
    }
}

/// Characters of a cell or a header quoted in a message (a number is at most 24).
pub const EXCERPT_CHARS: usize = 40;

/// Why [`CappedLines`] stopped.
#[derive(Debug)]
pub enum LineError {
    /// The OS's read error, at the 1-based line being read.
    Io {
        /// 1-based line.
        line: usize,
        /// The cause.
        source: io::Error,
    },
    /// A line longer than the cap (its terminator not counted).
    TooLong {
        /// 1-based line.
        line: usize,
        /// The cap, bytes.
        cap: usize,
    },
    /// A line that is not UTF-8 text.
    NotUtf8 {
        /// 1-based line.
        line: usize,
        /// Byte offset within the line of the first invalid byte.
        byte: usize,
    },
}

impl LineError {
    /// The 1-based line the error is at.
    pub fn line(&self) -> usize {
        match self {
            Self::Io { line, .. } | Self::TooLong { line, .. } | Self::NotUtf8 { line, .. } => *line,
        }
    }
}

impl std::fmt::Display for LineError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Io { source, .. } => write!(f, "cannot read: {source}"),
            Self::TooLong { cap, .. } => {
                write!(f, "line longer than the {cap} bytes accepted (a record line holds a few numbers)")
            }
            Self::NotUtf8 { byte, .. } => write!(f, "not UTF-8 text (byte {byte} of the line)"),
        }
    }
}

/// The lines of a text stream, `(1-based line number, text)`, each at most `cap` bytes (see
/// the module doc). A line ends at `\n`; a `\r` before it is dropped, as `BufRead::lines`
/// does. The first error ends the iteration.
pub struct CappedLines<R> {
    reader: R,
    cap: usize,
    line: usize,
    done: bool,
}

impl<R: BufRead> CappedLines<R> {
    /// Lines of `reader`, each at most `cap` bytes.
    pub fn new(reader: R, cap: usize) -> Self {
        Self { reader, cap, line: 0, done: false }
    }

    fn read_line(&mut self) -> Result<Option<Vec<u8>>, LineError> {
        let line = self.line;
        let mut buf = Vec::new();
        loop {
            let avail = match self.reader.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(source) => return Err(LineError::Io { line, source }),
            };
            if avail.is_empty() {
                return Ok((!buf.is_empty()).then_some(buf));
            }
            let (take, end) = match avail.iter().position(|&b| b == b'\n') {
                Some(i) => (i, true),
                None => (avail.len(), false),
            };
            // `\r` of a `\r\n` may be the last byte kept; allow it beyond the cap by one.
            if buf.len() + take > self.cap + 1 {
                return Err(LineError::TooLong { line, cap: self.cap });
            }
            buf.extend_from_slice(&avail[..take]);
            self.reader.consume(take + usize::from(end));
            if end {
                return Ok(Some(buf));
            }
        }
    }
}

impl<R: BufRead> Iterator for CappedLines<R> {
    type Item = Result<(usize, String), LineError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        self.line += 1;
        let line = self.line;
        let r = self.read_line().and_then(|b| match b {
            None => Ok(None),
            Some(mut b) => {
                if b.last() == Some(&b'\r') {
                    b.pop();
                }
                if b.len() > self.cap {
                    return Err(LineError::TooLong { line, cap: self.cap });
                }
                String::from_utf8(b)
                    .map(Some)
                    .map_err(|e| LineError::NotUtf8 { line, byte: e.utf8_error().valid_up_to() })
            }
        });
        match r {
            Ok(Some(s)) => Some(Ok((line, s))),
            Ok(None) => {
                self.done = true;
                None
            }
            Err(e) => {
                self.done = true;
                Some(Err(e))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_directories_and_fifos_by_kind() {
        let d = std::env::temp_dir().join(format!("havis-input-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let e = open_regular(&d).unwrap_err();
        assert_eq!(e.kind(), io::ErrorKind::InvalidInput);
        assert!(e.to_string().contains("a directory"), "{e}");
        #[cfg(target_os = "linux")]
        {
            let fifo = d.join("f.toml");
            assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
            let e = read_capped(&fifo, 10).unwrap_err();
            assert!(e.to_string().contains("FIFO"), "{e}");
        }
        let missing = open_regular(&d.join("missing")).unwrap_err();
        assert_eq!(missing.kind(), io::ErrorKind::NotFound);
        let big = d.join("big");
        std::fs::write(&big, [b'x'; 11]).unwrap();
        assert!(read_capped(&big, 10).unwrap_err().to_string().contains("11 bytes, more than the 10"));
        assert_eq!(read_capped(&big, 11).unwrap().len(), 11);
        std::fs::write(&big, b"\xEF\xBB\xBFa = 1").unwrap();
        assert_eq!(read_text_capped(&big, 100).unwrap(), "a = 1");
        std::fs::remove_dir_all(&d).ok();
    }

    fn lines(text: &[u8], cap: usize) -> Vec<Result<(usize, String), String>> {
        // A 7-byte buffer, so lines span several fills of the reader.
        let r = io::BufReader::with_capacity(7, text);
        CappedLines::new(r, cap).map(|l| l.map_err(|e| format!("{}: {e}", e.line()))).collect()
    }

    #[test]
    fn capped_lines_split_like_bufread_lines_and_refuse_a_long_line_by_number() {
        let text = b"a,b\r\n\n0.5,1e-3\nlast";
        let want: Vec<_> = text.lines().map(Result::unwrap).enumerate().map(|(i, l)| Ok((i + 1, l))).collect();
        assert_eq!(lines(text, 8), want);
        // Exactly at the cap (with and without `\r\n`) is accepted; one byte more is refused at
        // its own line, and nothing after it is read.
        assert_eq!(lines(b"12345678\r\nx", 8), [Ok((1, "12345678".into())), Ok((2, "x".into()))]);
        let got = lines(b"ok\n123456789\nnever", 8);
        assert_eq!(got.len(), 2, "{got:?}");
        let e = got[1].as_ref().unwrap_err();
        assert!(e.starts_with("2: line longer than the 8 bytes"), "{e}");
        let got = lines(b"ok\n123456789", 8);
        assert!(got[1].as_ref().unwrap_err().starts_with("2: "), "{got:?}");
        let got = lines(b"ok\n\xff\n", 8);
        assert_eq!(got[1].as_ref().unwrap_err(), "2: not UTF-8 text (byte 0 of the line)");
    }

    #[test]
    fn excerpts_cut_long_text_at_a_character() {
        assert_eq!(excerpt("1.5e3", 40), "1.5e3");
        assert_eq!(excerpt("abcdef", 3), "abc... (6 bytes)");
        assert_eq!(excerpt("ééé", 2), "éé... (6 bytes)");
    }
}
