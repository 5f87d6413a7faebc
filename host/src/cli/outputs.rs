//! Provides the render's output paths: checked before any work (an existing, writable
//! directory, not a directory itself, no two outputs on one file), and written with a rescue:
//! when the final write fails anyway (disk full, permissions changed), the result goes to a
//! rescue path in the working directory, else the temporary directory, and the error names both.
//!
//! Test hook: `TESSERA_TEST_FAIL_WRITE=FLAG[,FLAG...]` (flags without dashes: `out`, `png`,
//! `stats`, `mask`, `heatmap`, `diff`, `checkpoint` for the final checkpoint) makes the final write of those outputs fail as a full
//! disk would, after the check passed. It exists so the end-to-end tests can prove the rescue.

use std::path::{Path, PathBuf};

use super::CliError;
use crate::film::output::OutputError;

/// One output: the flag that named it and its path.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Output {
    /// The flag, e.g. `--out`.
    pub flag: &'static str,
    /// The path as given.
    pub path: PathBuf,
}

pub use crate::film::write::{check_dir_writable, parent_dir};

/// Checks that `path` will be writable as what it is (film/write.rs): a new or regular file in
/// a writable directory, a symbolic link's target, a device or FIFO that opens for writing. A
/// directory, socket or block device is refused. Stale temporary files of the path left by a
/// killed process are removed.
pub fn check_path(path: &Path) -> Result<(), String> {
    let target = crate::film::write::check_writable(path)?;
    crate::film::write::remove_stale_temps(target.path());
    Ok(())
}

/// Checks every output before the scene is built: a one-line error naming the flag, the path
/// and the cause (exit 2).
pub fn check_all(outputs: &[Output]) -> Result<(), CliError> {
    for (i, o) in outputs.iter().enumerate() {
        let bad =
            |cause: String| CliError::input(format!("{} {}: {cause}", o.flag, o.path.display()));
        check_path(&o.path).map_err(bad)?;
        if let Some(first) = outputs[..i].iter().find(|p| same_file(&p.path, &o.path)) {
            return Err(bad(format!("also given as {}", first.flag)));
        }
        check_extension(o).map_err(bad)?;
    }
    Ok(())
}

/// The format an output flag writes: its name and file extension.
fn format_of(flag: &str) -> Option<(&'static str, &'static str)> {
    match flag {
        "--out" => Some(("OpenEXR", "exr")),
        "--png" | "--mask" | "--heatmap" | "--diff" => Some(("PNG", "png")),
        "--stats" => Some(("JSON", "json")),
        _ => None,
    }
}

/// Extensions of file formats a reader would take a file's name for.
const KNOWN_EXTENSIONS: &[&str] = &[
    "exr", "png", "json", "jpg", "jpeg", "tif", "tiff", "bmp", "hdr", "ppm", "pfm", "webp",
];

/// Refuses a path whose extension names another format than its flag writes (`--out x.png`
/// would be OpenEXR under a PNG's name). Names without an extension or with another one
/// (`job`, `part.3`) pass: farm and split renders name their parts freely.
fn check_extension(o: &Output) -> Result<(), String> {
    let Some((format, ext)) = format_of(o.flag) else {
        return Ok(());
    };
    let Some(given) = o.path.extension().and_then(|e| e.to_str()) else {
        return Ok(());
    };
    let given = given.to_ascii_lowercase();
    if given == ext || !KNOWN_EXTENSIONS.contains(&given.as_str()) {
        return Ok(());
    }
    let hint = match given.as_str() {
        "png" => "; a PNG preview is --png FILE.png",
        "exr" => "; the OpenEXR image is --out FILE.exr",
        _ => "",
    };
    Err(format!(
        "writes {format}, not .{given} (name it .{ext}{hint})"
    ))
}

/// Checks a report directory: an existing writable directory, or a new one whose parent is an
/// existing writable directory (one level is created, not a mistyped tree). Exit 2 otherwise.
pub fn check_report_dir(flag: &str, dir: &Path) -> Result<(), CliError> {
    let bad = |cause: String| CliError::input(format!("{flag} {}: {cause}", dir.display()));
    if dir.exists() {
        return check_dir_writable(dir).map_err(bad);
    }
    check_dir_writable(&parent_dir(dir)).map_err(bad)
}

/// Whether two output paths name the same file (spelled alike, or the same file on disk once
/// symbolic links are followed).
pub fn same_file(a: &Path, b: &Path) -> bool {
    if a == b {
        return true;
    }
    let canon = |p: &Path| {
        let target = crate::film::write::resolve(p).ok()?;
        let t = target.path();
        let dir = std::fs::canonicalize(parent_dir(t)).ok()?;
        Some(dir.join(t.file_name()?))
    };
    matches!((canon(a), canon(b)), (Some(x), Some(y)) if x == y)
}

/// Whether the test hook makes the write of `flag` fail.
pub fn injected_failure(flag: &str) -> bool {
    std::env::var("TESSERA_TEST_FAIL_WRITE").is_ok_and(|v| {
        v.split(',')
            .any(|f| f.trim().trim_start_matches('-') == flag.trim_start_matches('-'))
    })
}

/// An output written somewhere other than asked.
#[derive(Debug, Clone)]
pub struct Rescued {
    /// The flag.
    pub flag: &'static str,
    /// Why the requested path failed.
    pub cause: String,
    /// Where the result went instead, if anywhere.
    pub rescue: Option<PathBuf>,
}

impl Rescued {
    /// One line for the error message.
    pub fn describe(&self) -> String {
        match &self.rescue {
            Some(p) => format!("{}; written to {} instead", self.cause, p.display()),
            None => format!("{}; no rescue path was writable either", self.cause),
        }
    }
}

/// Candidate rescue paths for `path`: the working directory, then the temporary directory.
pub fn rescue_paths(path: &Path) -> Vec<PathBuf> {
    let name = path
        .file_name()
        .map_or_else(|| "output".into(), |n| n.to_string_lossy().into_owned());
    let file = format!("tessera-rescue-{}-{name}", std::process::id());
    let mut v = Vec::new();
    if let Ok(cwd) = std::env::current_dir() {
        v.push(cwd.join(&file));
    }
    v.push(std::env::temp_dir().join(&file));
    v
}

/// Writes one output with `write`; if that fails, writes to a rescue path. Returns the path
/// written, or what went wrong and where the result went.
pub fn write_or_rescue(
    output: &Output,
    write: impl Fn(&Path) -> Result<(), OutputError>,
) -> Result<PathBuf, Rescued> {
    let first = if injected_failure(output.flag) {
        Err(format!(
            "{}: injected write failure (TESSERA_TEST_FAIL_WRITE)",
            output.path.display()
        ))
    } else {
        write(&output.path).map_err(|e| e.to_string())
    };
    let cause = match first {
        Ok(()) => return Ok(output.path.clone()),
        Err(e) => format!("{} {e}", output.flag),
    };
    let rescue = rescue_paths(&output.path)
        .into_iter()
        .find(|p| p.parent().is_some_and(|d| d.is_dir()) && write(p).is_ok());
    Err(Rescued {
        flag: output.flag,
        cause,
        rescue,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn out(flag: &'static str, path: &Path) -> Output {
        Output {
            flag,
            path: path.to_path_buf(),
        }
    }

    #[test]
    fn missing_directories_files_as_directories_and_duplicates_are_refused() {
        let dir = tempfile::tempdir().unwrap();
        let ok = dir.path().join("x.exr");
        assert!(check_all(&[out("--out", &ok)]).is_ok());
        let e = check_all(&[out("--png", &dir.path().join("nope/x.png"))]).unwrap_err();
        assert_eq!(e.code, 2);
        assert!(e.message.starts_with("--png "), "{}", e.message);
        assert!(e.message.contains("does not exist"), "{}", e.message);
        let e = check_all(&[out("--stats", dir.path())]).unwrap_err();
        assert!(e.message.contains("is a directory"), "{}", e.message);
        let e = check_all(&[out("--out", &ok), out("--png", &ok)]).unwrap_err();
        assert!(e.message.contains("also given as --out"), "{}", e.message);
        // A file where the directory should be.
        std::fs::write(dir.path().join("f"), "").unwrap();
        let e = check_all(&[out("--out", &dir.path().join("f/x.exr"))]).unwrap_err();
        assert!(e.message.contains("not a directory"), "{}", e.message);
        // A report directory may be new, but its parent must exist.
        assert!(check_report_dir("--report", &dir.path().join("new")).is_ok());
        let e = check_report_dir("--report", &dir.path().join("a/b")).unwrap_err();
        assert!(e.message.contains("does not exist"), "{}", e.message);
        // The probe file is gone.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    /// A known image or data extension other than the flag's format is refused (the file's
    /// content would not match its name); the flag's own, in any case, and names without a
    /// known extension pass.
    #[test]
    fn an_extension_naming_another_format_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let p = |name: &str| dir.path().join(name);
        for (flag, name, cause) in [
            ("--out", "x.png", "writes OpenEXR, not .png"),
            ("--out", "x.JPG", "writes OpenEXR, not .jpg"),
            ("--png", "x.exr", "writes PNG, not .exr"),
            ("--mask", "m.tiff", "writes PNG, not .tiff"),
            ("--stats", "s.png", "writes JSON, not .png"),
        ] {
            let e = check_all(&[out(flag, &p(name))]).unwrap_err();
            assert_eq!(e.code, 2);
            assert!(e.message.starts_with(flag), "{flag} {name}: {}", e.message);
            assert!(e.message.contains(cause), "{flag} {name}: {}", e.message);
        }
        for (flag, name) in [
            ("--out", "x.exr"),
            ("--out", "x.EXR"),
            ("--out", "job"),
            ("--out", "part.3"),
            ("--png", "p.png"),
            ("--heatmap", "h.PNG"),
            ("--stats", "s.json"),
            ("--checkpoint", "c.png"),
        ] {
            assert!(check_all(&[out(flag, &p(name))]).is_ok(), "{flag} {name}");
        }
    }
}
