//! Provides the check every file a scene reads passes before it is opened: it exists and is a
//! regular file (symlinks followed, so a link to a regular file is fine), and the read stops at
//! the size the file had when it was checked. A directory, a device such as `/dev/zero` or a
//! FIFO is refused in one line instead of being read forever or blocking the open.

use std::io::Read;
use std::path::Path;

/// Why `path` cannot be read as a scene input.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum NotReadable {
    /// Nothing is there (or a symlink points nowhere).
    Missing,
    /// A directory.
    Directory,
    /// Something that is neither a regular file nor a directory; names its kind.
    Special(&'static str),
}

impl std::fmt::Display for NotReadable {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NotReadable::Missing => f.write_str("does not exist"),
            NotReadable::Directory => f.write_str("is a directory"),
            NotReadable::Special(kind) => write!(f, "not a regular file ({kind})"),
        }
    }
}

/// What a file that is not regular is, for messages.
fn special_kind(t: std::fs::FileType) -> &'static str {
    #[cfg(unix)]
    {
        use std::os::unix::fs::FileTypeExt;
        if t.is_char_device() {
            return "a character device";
        }
        if t.is_block_device() {
            return "a block device";
        }
        if t.is_fifo() {
            return "a FIFO";
        }
        if t.is_socket() {
            return "a socket";
        }
    }
    let _ = t;
    "a special file"
}

/// The size in bytes of the regular file `path` (symlinks followed), or why it is not one.
/// Errors other than the kinds of [`NotReadable`] (permissions, I/O) come back as they are.
pub(crate) fn regular_file_size(path: &Path) -> Result<u64, std::io::Error> {
    let meta = std::fs::metadata(path).map_err(|e| match e.kind() {
        std::io::ErrorKind::NotFound => not_readable(NotReadable::Missing),
        _ => e,
    })?;
    match refusal_of(&meta) {
        None => Ok(meta.len()),
        Some(why) => Err(not_readable(why)),
    }
}

/// Whether `path` is something [`regular_file_size`] refuses, and why; `None` for a regular
/// file and for errors it passes through.
pub(crate) fn refusal(path: &Path) -> Option<NotReadable> {
    match std::fs::metadata(path) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Some(NotReadable::Missing),
        Err(_) => None,
        Ok(m) => refusal_of(&m),
    }
}

/// Why a file with metadata `meta` is refused, if it is.
fn refusal_of(meta: &std::fs::Metadata) -> Option<NotReadable> {
    if meta.is_file() {
        None
    } else if meta.is_dir() {
        Some(NotReadable::Directory)
    } else {
        Some(NotReadable::Special(special_kind(meta.file_type())))
    }
}

/// An I/O error whose message is `why` (its kind follows it, for callers that match on it).
fn not_readable(why: NotReadable) -> std::io::Error {
    let kind = match why {
        NotReadable::Missing => std::io::ErrorKind::NotFound,
        NotReadable::Directory | NotReadable::Special(_) => std::io::ErrorKind::InvalidInput,
    };
    std::io::Error::new(kind, why.to_string())
}

/// The bytes of the regular file `path`, at most as many as it held when checked (a file that
/// grows while it is read is cut there, so a read always ends).
pub(crate) fn read_regular(path: &Path) -> Result<Vec<u8>, std::io::Error> {
    let size = regular_file_size(path)?;
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::with_capacity(usize::try_from(size).unwrap_or(0));
    file.take(size).read_to_end(&mut bytes)?;
    Ok(bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A regular file, a symlink to it, a directory, a missing path, a dangling symlink and
    /// `/dev/null` (a character device) are each told apart; only the first two are read.
    #[test]
    fn regular_files_and_links_to_them_are_read_and_nothing_else() {
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("a.txt");
        std::fs::write(&file, b"abc").unwrap();
        assert_eq!(read_regular(&file).unwrap(), b"abc");
        assert_eq!(refusal(&file), None);
        #[cfg(unix)]
        {
            let link = dir.path().join("link.txt");
            std::os::unix::fs::symlink(&file, &link).unwrap();
            assert_eq!(read_regular(&link).unwrap(), b"abc");
            let dangling = dir.path().join("dangling.txt");
            std::os::unix::fs::symlink(dir.path().join("gone"), &dangling).unwrap();
            assert_eq!(refusal(&dangling), Some(NotReadable::Missing));
            let null = Path::new("/dev/null");
            if null.exists() {
                assert_eq!(
                    refusal(null),
                    Some(NotReadable::Special("a character device"))
                );
                let e = read_regular(null).unwrap_err().to_string();
                assert_eq!(e, "not a regular file (a character device)");
            }
        }
        assert_eq!(refusal(dir.path()), Some(NotReadable::Directory));
        assert_eq!(
            read_regular(dir.path()).unwrap_err().to_string(),
            "is a directory"
        );
        let missing = dir.path().join("missing");
        assert_eq!(
            read_regular(&missing).unwrap_err().kind(),
            std::io::ErrorKind::NotFound
        );
        assert_eq!(
            read_regular(&missing).unwrap_err().to_string(),
            "does not exist"
        );
    }
}
