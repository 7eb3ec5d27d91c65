//! Reading files a user named or dropped, without being led astray: regular files only (never a
//! device, FIFO, socket or folder — opened non-blocking, so a FIFO cannot stall the reader), at
//! most a given number of bytes, and — for files a scan names (a glTF buffer) — only inside the
//! scan's own folder, with no `..`, absolute path or symbolic link leading out of it.
//!
//! Written here on `std` and `libc`'s open flags: the checks are a few lines, and a capability
//! crate (cap-std) would still need the non-blocking open and the size bound on top.

use std::fs::File;
use std::io::{self, Read};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::{Component, Path, PathBuf};

/// Largest mesh file read (4 GiB): a scan is refused beyond it rather than filling the memory.
pub const MAX_MESH_BYTES: u64 = 4 << 30;
/// Largest sidecar, config or list file read (16 MiB).
pub const MAX_SMALL_BYTES: u64 = 16 << 20;

/// What kind of file system object `meta` describes, in words (for refusals).
pub fn kind_of(meta: &std::fs::Metadata) -> &'static str {
    let t = meta.file_type();
    if t.is_symlink() {
        "a symbolic link"
    } else if t.is_dir() {
        "a folder"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_block_device() || t.is_char_device() {
        "a device"
    } else if t.is_file() {
        "a regular file"
    } else {
        "not a regular file"
    }
}

fn refused(what: String) -> io::Error {
    io::Error::new(io::ErrorKind::InvalidInput, what)
}

/// Opens `path` for reading, non-blocking, and checks it is a regular file (following symbolic
/// links: the user named it). Returns the file and its size.
pub fn open_regular(path: &Path) -> io::Result<(File, u64)> {
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(path)?;
    let meta = f.metadata()?;
    if !meta.is_file() {
        return Err(refused(format!("it is {}, not a regular file", kind_of(&meta))));
    }
    Ok((f, meta.len()))
}

/// The whole content of the regular file `path`, refused when it holds more than `limit` bytes.
pub fn read_regular(path: &Path, limit: u64) -> io::Result<Vec<u8>> {
    let (f, len) = open_regular(path)?;
    if len > limit {
        return Err(refused(format!("it holds {len} bytes, more than the {limit} rigsynth reads")));
    }
    let mut out = Vec::with_capacity(len as usize);
    // The file may grow while it is read: never take more than the limit.
    f.take(limit + 1).read_to_end(&mut out)?;
    if out.len() as u64 > limit {
        return Err(refused(format!("it grew past the {limit} bytes rigsynth reads")));
    }
    Ok(out)
}

/// [`read_regular`] as UTF-8 text.
pub fn read_text(path: &Path, limit: u64) -> io::Result<String> {
    let bytes = read_regular(path, limit)?;
    String::from_utf8(bytes).map_err(|e| {
        io::Error::new(
            io::ErrorKind::InvalidData,
            format!("not UTF-8 text (invalid byte at {})", e.utf8_error().valid_up_to()),
        )
    })
}

/// `rel` (a path a file names, e.g. a glTF buffer URI) resolved inside `base`: refused when it is
/// absolute, has a `..` component, or resolves (through symbolic links) outside `base`.
/// Returns the resolved path.
pub fn resolve_inside(base: &Path, rel: &Path) -> io::Result<PathBuf> {
    let mut clean = PathBuf::new();
    for c in rel.components() {
        match c {
            Component::Normal(x) => clean.push(x),
            Component::CurDir => {}
            Component::ParentDir => return Err(refused("it leads out of the scan's folder ('..')".into())),
            Component::RootDir | Component::Prefix(_) => {
                return Err(refused(
                    "it is an absolute path; only files inside the scan's folder are read".into(),
                ))
            }
        }
    }
    if clean.as_os_str().is_empty() {
        return Err(refused("it names the scan's folder itself, not a file".into()));
    }
    let base_c = std::fs::canonicalize(base)?;
    let target = std::fs::canonicalize(base.join(&clean))?;
    if !target.starts_with(&base_c) || target == base_c {
        return Err(refused("it is a symbolic link leading out of the scan's folder".into()));
    }
    Ok(target)
}

/// At most `limit` bytes of the regular file `rel` inside `base` ([`resolve_inside`]); refused
/// when the file is not regular. A file longer than `limit` is read only up to it (the caller
/// bounds `limit` by what it needs, e.g. a buffer's declared `byteLength`).
pub fn read_inside(base: &Path, rel: &Path, limit: u64) -> io::Result<Vec<u8>> {
    let target = resolve_inside(base, rel)?;
    let f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY | libc::O_NOFOLLOW)
        .open(&target)?;
    let meta = f.metadata()?;
    if !meta.is_file() {
        return Err(refused(format!("it is {}, not a regular file", kind_of(&meta))));
    }
    let mut out = Vec::with_capacity(meta.len().min(limit) as usize);
    f.take(limit).read_to_end(&mut out)?;
    Ok(out)
}

/// `%XX`-decoded `s` (a path named in a URI: a glTF buffer's, a review page's request); `None`
/// for a malformed escape (not two hex digits) or a result that is not UTF-8.
pub fn percent_decode(s: &str) -> Option<String> {
    let bytes = s.as_bytes();
    let mut out = Vec::with_capacity(bytes.len());
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'%' {
            let hex = bytes.get(i + 1..i + 3).filter(|h| h.iter().all(u8::is_ascii_hexdigit))?;
            out.push(u8::from_str_radix(std::str::from_utf8(hex).ok()?, 16).ok()?);
            i += 3;
        } else {
            out.push(bytes[i]);
            i += 1;
        }
    }
    String::from_utf8(out).ok()
}

#[cfg(test)]
mod tests {
    #[test]
    fn percent_decoding() {
        assert_eq!(super::percent_decode("a%20b/c%25").as_deref(), Some("a b/c%"));
        assert_eq!(super::percent_decode("%2e%2E").as_deref(), Some(".."));
        for bad in ["%2", "%ff", "%+1", "%-1", "% 1"] {
            assert_eq!(super::percent_decode(bad), None, "{bad}");
        }
    }

    use super::*;

    #[test]
    fn only_regular_files_inside_the_folder_are_read() {
        let d = tempfile::tempdir().unwrap();
        let scans = d.path().join("scans");
        std::fs::create_dir_all(scans.join("sub")).unwrap();
        std::fs::write(scans.join("a.bin"), b"0123456789").unwrap();
        std::fs::write(scans.join("sub/b.bin"), b"xy").unwrap();
        std::fs::write(d.path().join("secret"), b"secret").unwrap();
        std::os::unix::fs::symlink(d.path().join("secret"), scans.join("out.bin")).unwrap();
        std::os::unix::fs::symlink(scans.join("a.bin"), scans.join("in.bin")).unwrap();
        assert_eq!(read_inside(&scans, Path::new("a.bin"), 4).unwrap(), b"0123", "bounded by the limit");
        assert_eq!(read_inside(&scans, Path::new("./sub/b.bin"), 100).unwrap(), b"xy");
        assert_eq!(
            read_inside(&scans, Path::new("in.bin"), 100).unwrap(),
            b"0123456789",
            "a link staying inside is fine"
        );
        for bad in ["../secret", "/etc/passwd", "out.bin", "sub", "", ".", "sub/../../secret"] {
            let e = read_inside(&scans, Path::new(bad), 100).unwrap_err();
            assert!(!e.to_string().contains("secret") || bad.contains("secret"), "{bad}: {e}");
            assert!(
                e.kind() == io::ErrorKind::InvalidInput || e.kind() == io::ErrorKind::NotFound,
                "{bad}: {e}"
            );
        }
        // A FIFO neither blocks nor is read.
        let fifo = scans.join("pipe.bin");
        assert!(std::process::Command::new("mkfifo").arg(&fifo).status().unwrap().success());
        assert!(read_inside(&scans, Path::new("pipe.bin"), 100)
            .unwrap_err()
            .to_string()
            .contains("FIFO"));
        assert!(read_regular(&fifo, 100).unwrap_err().to_string().contains("FIFO"));
        assert!(read_regular(Path::new("/dev/zero"), 100)
            .unwrap_err()
            .to_string()
            .contains("device"));
        assert!(read_regular(&scans, 100).unwrap_err().to_string().contains("folder"));
        assert!(read_regular(&scans.join("a.bin"), 5).unwrap_err().to_string().contains("more than"));
        assert_eq!(read_regular(&scans.join("a.bin"), 10).unwrap(), b"0123456789");
    }
}
