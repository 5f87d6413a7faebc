//! Provides writing a file without destroying what it replaces: every output and checkpoint of
//! the host is written here.
//!
//! What a path is decides how it is written (docs/architecture.md, "Outputs"):
//! - absent or a regular file: a temporary file beside it is filled and renamed over it, so a
//!   crash never leaves a truncated file. A replaced file keeps its permission bits.
//! - a symbolic link: its target is written as above (the temporary file beside the target),
//!   and the link stays a link.
//! - a character device or a FIFO (`/dev/null`, `/dev/stdout`, a named pipe): written in place,
//!   without a rename, and a failing write (such as `/dev/full`'s) is an error. The content is
//!   staged in a temporary file first, since the formats' writers seek.
//! - a directory, a socket or a block device: refused.
//!
//! [`check_writable`] answers "will this path be writable as what it is" before any work.
//!
//! The temporary files are named `.NAME.tmp-HOST-PID`. One left by a process killed mid-write
//! (`kill -9`) is removed by the next write to the same file from this host once that process is
//! gone.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

/// How deep a chain of symbolic links may go (Linux's own limit).
const MAX_LINKS: usize = 40;

/// What an output path is, with symbolic links followed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Target {
    /// A regular file, or nothing yet: written by rename. The path is the final one (a link's
    /// target).
    File(PathBuf),
    /// A character device or a FIFO: written in place.
    Stream(PathBuf),
}

impl Target {
    /// The path that is written.
    pub fn path(&self) -> &Path {
        match self {
            Target::File(p) | Target::Stream(p) => p,
        }
    }
}

/// The directory a file is written into (`.` for a bare file name).
pub fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// What `path` is (see the module docs), or why it cannot be written.
pub fn resolve(path: &Path) -> Result<Target, String> {
    let mut p = path.to_path_buf();
    for _ in 0..MAX_LINKS {
        let meta = match std::fs::symlink_metadata(&p) {
            // A missing file, or a missing or non-directory parent, which the directory
            // check names.
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
                ) =>
            {
                return Ok(Target::File(p))
            }
            Err(e) => return Err(e.to_string()),
            Ok(m) => m,
        };
        let kind = meta.file_type();
        if kind.is_symlink() {
            let link = std::fs::read_link(&p).map_err(|e| e.to_string())?;
            p = if link.is_absolute() {
                link
            } else {
                parent_dir(&p).join(link)
            };
            continue;
        }
        if kind.is_file() {
            return Ok(Target::File(p));
        }
        if kind.is_dir() {
            return Err(refusal(path, &p, "is a directory"));
        }
        return special(path, &p, kind);
    }
    Err("too many levels of symbolic links".into())
}

/// The special files: devices, FIFOs and sockets.
#[cfg(unix)]
fn special(asked: &Path, p: &Path, kind: std::fs::FileType) -> Result<Target, String> {
    use std::os::unix::fs::FileTypeExt;
    if kind.is_char_device() || kind.is_fifo() {
        return Ok(Target::Stream(p.to_path_buf()));
    }
    let what = if kind.is_socket() {
        "is a socket"
    } else if kind.is_block_device() {
        "is a block device (writing would overwrite the device)"
    } else {
        "is not a regular file"
    };
    Err(refusal(asked, p, what))
}

#[cfg(not(unix))]
fn special(asked: &Path, p: &Path, _: std::fs::FileType) -> Result<Target, String> {
    Err(refusal(asked, p, "is not a regular file"))
}

/// "is a directory", or "links to X, which is a directory" for a link.
fn refusal(asked: &Path, resolved: &Path, what: &str) -> String {
    if asked == resolved {
        what.to_string()
    } else {
        format!("links to {}, which {what}", resolved.display())
    }
}

/// Checks that `dir` exists, is a directory and accepts new files, by creating and removing a
/// probe file: permission bits say nothing about read-only mounts, ACLs or quotas.
pub fn check_dir_writable(dir: &Path) -> Result<(), String> {
    match std::fs::metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(format!("directory {} does not exist", dir.display()))
        }
        Err(e) => return Err(format!("directory {}: {e}", dir.display())),
        Ok(m) if !m.is_dir() => return Err(format!("{} is not a directory", dir.display())),
        Ok(_) => {}
    }
    let probe = dir.join(format!(".tessera-probe-{}", std::process::id()));
    OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .map_err(|e| format!("directory {} is not writable: {e}", dir.display()))?;
    let _ = std::fs::remove_file(&probe);
    Ok(())
}

/// Checks, before any work, that `path` will be writable as what it is: a file's directory
/// accepts new files; a device opens for writing; a FIFO may be written by this process (it
/// is not opened: the write will wait for a reader). Returns what the path is.
pub fn check_writable(path: &Path) -> Result<Target, String> {
    if path.file_name().is_none() {
        return Err("not a file name".into());
    }
    let target = resolve(path)?;
    match &target {
        Target::File(p) => check_dir_writable(&parent_dir(p))?,
        Target::Stream(p) if is_fifo(p) => {
            // Opening a FIFO would meet a waiting reader and hand it an empty stream: ask
            // for permission instead.
            may_write(p).map_err(|e| format!("not writable: {e}"))?
        }
        Target::Stream(p) => open_stream(p, true)
            .map(drop)
            .map_err(|e| format!("not writable: {e}"))?,
    }
    Ok(target)
}

#[cfg(unix)]
fn is_fifo(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::metadata(p).is_ok_and(|m| m.file_type().is_fifo())
}

#[cfg(not(unix))]
fn is_fifo(_: &Path) -> bool {
    false
}

/// Whether this process may write `p` (access(2) with W_OK), without opening it.
#[cfg(target_os = "linux")]
fn may_write(p: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(p.as_os_str().as_bytes())
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    // SAFETY: `c` is a valid NUL-terminated path for the duration of the call.
    if unsafe { libc::access(c.as_ptr(), libc::W_OK) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(not(target_os = "linux"))]
fn may_write(_: &Path) -> std::io::Result<()> {
    Ok(())
}

/// Opens a device or FIFO for writing, never creating or truncating it; `probe` opens without
/// blocking (used for devices only: see [`check_writable`]).
fn open_stream(p: &Path, probe: bool) -> std::io::Result<File> {
    let mut o = OpenOptions::new();
    o.write(true);
    #[cfg(target_os = "linux")]
    if probe {
        use std::os::unix::fs::OpenOptionsExt;
        o.custom_flags(libc::O_NONBLOCK);
    }
    #[cfg(not(target_os = "linux"))]
    let _ = probe;
    o.open(p)
}

/// This host's name, for temporary file names (a shared file system sees several hosts).
fn host_name() -> String {
    #[cfg(target_os = "linux")]
    {
        let mut buf = [0u8; 256];
        // SAFETY: the buffer is valid for its length; gethostname NUL-terminates within it or
        // truncates, and the last byte stays 0.
        let rc = unsafe { libc::gethostname(buf.as_mut_ptr().cast(), buf.len() - 1) };
        if rc == 0 {
            let end = buf.iter().position(|&b| b == 0).unwrap_or(buf.len());
            let name: String = String::from_utf8_lossy(&buf[..end])
                .chars()
                .filter(|c| c.is_ascii_alphanumeric() || *c == '-')
                .collect();
            if !name.is_empty() {
                return name;
            }
        }
    }
    "host".into()
}

/// The prefix of the temporary files of `target` (`.NAME.tmp-`).
fn temp_prefix(target: &Path) -> Result<String, String> {
    let name = target.file_name().ok_or("not a file name")?;
    Ok(format!(".{}.tmp-", name.to_string_lossy()))
}

/// The temporary file of this process for `target`, beside it.
pub fn temp_path(target: &Path) -> Result<PathBuf, String> {
    let prefix = temp_prefix(target)?;
    Ok(target.with_file_name(format!("{prefix}{}-{}", host_name(), std::process::id())))
}

/// Whether process `pid` of this host is gone.
fn process_gone(pid: u32) -> bool {
    #[cfg(target_os = "linux")]
    {
        Path::new("/proc/self").exists() && !Path::new(&format!("/proc/{pid}")).exists()
    }
    #[cfg(not(target_os = "linux"))]
    {
        let _ = pid;
        false
    }
}

/// Removes the temporary files of `target` left by processes of this host that are gone (a
/// `kill -9` during a write); returns how many were removed.
pub fn remove_stale_temps(target: &Path) -> usize {
    let (Ok(prefix), Ok(entries)) = (temp_prefix(target), std::fs::read_dir(parent_dir(target)))
    else {
        return 0;
    };
    let host = host_name();
    let mut removed = 0;
    for entry in entries.flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        let Some(rest) = name.strip_prefix(&prefix) else {
            continue;
        };
        // `HOST-PID`, or a bare `PID` (files of versions before the host was named).
        let (h, pid) = match rest.rsplit_once('-') {
            Some((h, pid)) => (h, pid),
            None => (host.as_str(), rest),
        };
        let Ok(pid) = pid.parse::<u32>() else {
            continue;
        };
        let stale = h == host && pid != std::process::id() && process_gone(pid);
        if stale && entry.file_type().is_ok_and(|t| t.is_file()) {
            removed += usize::from(std::fs::remove_file(entry.path()).is_ok());
        }
    }
    removed
}

/// How a write is made durable.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Durability {
    /// Renamed into place (outputs: a crash leaves the old file or the new one).
    Atomic,
    /// Also fsynced, and the directory after the rename (checkpoints: survives a power loss).
    Synced,
}

/// Writes `path` without destroying what it is (see the module docs): `write` fills the file
/// at the path it is given. Errors are the cause only; the caller names the file.
pub fn write_replacing(
    path: &Path,
    durability: Durability,
    write: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), String> {
    match resolve(path)? {
        Target::File(target) => write_by_rename(&target, durability, write),
        Target::Stream(target) => write_in_place(&target, write),
    }
}

/// Fills a temporary file beside `target` and renames it over `target`.
fn write_by_rename(
    target: &Path,
    durability: Durability,
    write: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), String> {
    let dir = parent_dir(target);
    if !dir.is_dir() {
        return Err("directory does not exist".into());
    }
    remove_stale_temps(target);
    let tmp = temp_path(target)?;
    let result = write(&tmp).and_then(|()| {
        // A replaced file keeps its permission bits (the temporary file has the umask's).
        if let Ok(old) = std::fs::metadata(target) {
            std::fs::set_permissions(&tmp, old.permissions()).map_err(|e| e.to_string())?;
        }
        if durability == Durability::Synced {
            File::open(&tmp)
                .and_then(|f| f.sync_all())
                .map_err(|e| e.to_string())?;
        }
        std::fs::rename(&tmp, target).map_err(|e| e.to_string())?;
        if durability == Durability::Synced {
            // The rename is durable only once the directory entry is.
            File::open(&dir)
                .and_then(|f| f.sync_all())
                .map_err(|e| e.to_string())?;
        }
        Ok(())
    });
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Stages the content in a temporary file, then copies it into the device or FIFO `target`.
fn write_in_place(
    target: &Path,
    write: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), String> {
    let stage = tempfile::Builder::new()
        .prefix(".tessera-stage-")
        .tempfile()
        .map_err(|e| format!("cannot stage the file: {e}"))?;
    write(stage.path())?;
    let mut source = File::open(stage.path()).map_err(|e| e.to_string())?;
    let mut sink = open_stream(target, false).map_err(|e| e.to_string())?;
    std::io::copy(&mut source, &mut sink).map_err(|e| e.to_string())?;
    sink.flush().map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write_text(path: &Path, text: &str) -> Result<(), String> {
        write_replacing(path, Durability::Atomic, |tmp| {
            std::fs::write(tmp, text).map_err(|e| e.to_string())
        })
    }

    fn mkfifo(path: &Path) {
        let ok = std::process::Command::new("mkfifo")
            .arg(path)
            .status()
            .unwrap()
            .success();
        assert!(ok, "mkfifo {}", path.display());
    }

    #[test]
    fn a_symlink_is_kept_and_its_target_written() {
        let dir = tempfile::tempdir().unwrap();
        let real = dir.path().join("sub/real.json");
        std::fs::create_dir(dir.path().join("sub")).unwrap();
        std::fs::write(&real, "old").unwrap();
        let link = dir.path().join("link.json");
        std::os::unix::fs::symlink("sub/real.json", &link).unwrap();
        write_text(&link, "new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "new");
        // No temporary file beside the link or the target.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
        assert_eq!(
            std::fs::read_dir(dir.path().join("sub")).unwrap().count(),
            1
        );
        // A dangling link is written through: its target is created.
        let dangling = dir.path().join("d.json");
        std::os::unix::fs::symlink("sub/new.json", &dangling).unwrap();
        write_text(&dangling, "x").unwrap();
        assert_eq!(
            std::fs::read_to_string(dir.path().join("sub/new.json")).unwrap(),
            "x"
        );
    }

    #[test]
    fn a_fifo_is_written_in_place_and_stays_a_fifo() {
        use std::os::unix::fs::FileTypeExt;
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("f.json");
        mkfifo(&fifo);
        // A reader already waits: the check must not hand it an empty stream.
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
        };
        std::thread::sleep(std::time::Duration::from_millis(50));
        assert!(matches!(check_writable(&fifo), Ok(Target::Stream(_))));
        write_text(&fifo, "through the pipe").unwrap();
        assert_eq!(reader.join().unwrap(), "through the pipe");
        assert!(std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo());
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    /// Device nodes made in a temporary directory (root only: `mknod`), never the system's:
    /// the null device (1, 3) and the full device (1, 7).
    #[test]
    fn a_device_is_written_in_place_and_its_write_error_reported() {
        use std::os::unix::fs::FileTypeExt;
        let dir = tempfile::tempdir().unwrap();
        let (null, full) = (dir.path().join("null.exr"), dir.path().join("full.exr"));
        let made = [(&null, "3"), (&full, "7")].iter().all(|(p, minor)| {
            std::process::Command::new("mknod")
                .arg(p)
                .args(["c", "1", minor])
                .status()
                .is_ok_and(|s| s.success())
        });
        if !made {
            eprintln!("SKIPPED: mknod needs root");
            return;
        }
        write_text(&null, "discarded").unwrap();
        let e = write_text(&full, "no room").unwrap_err();
        assert!(e.contains("No space left"), "{e}");
        for p in [&null, &full] {
            let kind = std::fs::symlink_metadata(p).unwrap().file_type();
            assert!(kind.is_char_device(), "{} was replaced", p.display());
        }
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 2);
    }

    #[test]
    fn a_fifo_whose_reader_goes_away_is_a_write_error() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("f.exr");
        mkfifo(&fifo);
        // The reader opens the FIFO and closes it at once: the writer gets EPIPE.
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || drop(File::open(fifo).unwrap()))
        };
        let big = "x".repeat(1 << 20);
        let e = write_text(&fifo, &big);
        reader.join().unwrap();
        assert!(e.is_err(), "a write into a closed pipe succeeded");
    }

    #[test]
    fn directories_sockets_and_link_loops_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let e = check_writable(dir.path()).unwrap_err();
        assert!(e.contains("is a directory"), "{e}");
        let link = dir.path().join("to-dir");
        std::os::unix::fs::symlink(dir.path(), &link).unwrap();
        let e = check_writable(&link).unwrap_err();
        assert!(e.contains("which is a directory"), "{e}");
        let sock = dir.path().join("s.sock");
        let _listener = std::os::unix::net::UnixListener::bind(&sock).unwrap();
        let e = write_text(&sock, "x").unwrap_err();
        assert!(e.contains("is a socket"), "{e}");
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        std::os::unix::fs::symlink(&b, &a).unwrap();
        std::os::unix::fs::symlink(&a, &b).unwrap();
        let e = check_writable(&a).unwrap_err();
        assert!(e.contains("symbolic links"), "{e}");
    }

    #[test]
    fn a_replaced_file_keeps_its_mode() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("x.json");
        std::fs::write(&p, "old").unwrap();
        std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o640)).unwrap();
        write_text(&p, "new").unwrap();
        let mode = std::fs::metadata(&p).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o640);
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "new");
    }

    #[test]
    fn temporary_files_of_dead_processes_are_removed_and_others_kept() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.ckpt");
        // A process that has exited: its PID is free (until reused, which this test's short
        // window makes unlikely).
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let dead = child.id();
        child.wait().unwrap();
        let host = host_name();
        let stale = [
            format!(".c.ckpt.tmp-{host}-{dead}"),
            format!(".c.ckpt.tmp-{dead}"),
        ];
        let kept = [
            // A live process (init), another host, another file's temporary file.
            format!(".c.ckpt.tmp-{host}-1"),
            format!(".c.ckpt.tmp-otherhost-{dead}"),
            format!(".d.ckpt.tmp-{host}-{dead}"),
        ];
        for n in stale.iter().chain(&kept) {
            std::fs::write(dir.path().join(n), "partial").unwrap();
        }
        write_text(&p, "done").unwrap();
        for n in &stale {
            assert!(!dir.path().join(n).exists(), "{n} was kept");
        }
        for n in &kept {
            assert!(dir.path().join(n).exists(), "{n} was removed");
        }
    }
}
