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

use std::fs::File;
use std::io::{self, Read};
use std::path::Path;

/// What kind of file system object `meta` describes, for messages.
fn kind(meta: &std::fs::Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_dir() {
        return "a directory";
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
}
