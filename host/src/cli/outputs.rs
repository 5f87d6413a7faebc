//! Provides what `tessera render` (and `merge`) write: the plan of output files with the flags
//! that named them, each checked before any work (writable as what it is, no two outputs on
//! one file, an extension of the flag's format), the stats JSON, and writing every output
//! with a rescue, also from the `--stage-timeout` reaction on the watchdog thread:
//! when the final write fails anyway (disk full, permissions changed), the result goes to a
//! rescue path in the working directory, else the temporary directory, and the error names both.
//!
//! Test hook: `TESSERA_TEST_FAIL_WRITE=FLAG[,FLAG...]` (flags without dashes: `out`, `png`,
//! `stats`, `mask`, `heatmap`, `diff`, `checkpoint` for the final checkpoint) makes the final write of those outputs fail as a full
//! disk would, after the check passed. It exists so the end-to-end tests can prove the rescue.

use std::path::{Path, PathBuf};

use serde_json::json;

use super::render::RenderArgs;
use super::CliError;
use crate::chain::{self, watchdog::Hang};
use crate::film::output::{self, OutputError};
use crate::film::Framebuffer;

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

/// The output files of a render, with the flags that named them: EXR, PNG, stats, AOVs.
/// Without any of `--out`, `--png`, `--stats`, `render.exr` and `render.png` are written.
pub fn output_plan(args: &RenderArgs) -> Vec<Output> {
    let mut plan = Vec::new();
    let mut add = |flag, path: &Option<PathBuf>| {
        if let Some(p) = path {
            plan.push(Output {
                flag,
                path: p.clone(),
            });
        }
    };
    if args.out.is_none() && args.png.is_none() && args.stats.is_none() {
        add("--out", &Some(PathBuf::from("render.exr")));
        add("--png", &Some(PathBuf::from("render.png")));
    } else {
        add("--out", &args.out);
        add("--png", &args.png);
        add("--stats", &args.stats);
    }
    add("--mask", &args.mask);
    add("--heatmap", &args.heatmap);
    add("--diff", &args.diff);
    plan
}

/// What the output writers need to know about the render besides the framebuffer.
#[derive(Clone)]
pub struct StatsContext {
    /// Scene name.
    pub scene_name: String,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Triangles in the scene.
    pub triangles: usize,
    /// Seconds to load the scene and the chain.
    pub setup_seconds: f64,
    /// The stages: stage, name, version, path.
    pub chain: Vec<serde_json::Value>,
    /// Every stage parameter and engine setting.
    pub params: serde_json::Map<String, serde_json::Value>,
    /// The integrator's name.
    pub integrator: String,
    /// Active effects.
    pub effects: Vec<String>,
    /// Worker threads.
    pub threads: usize,
    /// The seed.
    pub seed: u64,
    /// Whether the raygen deactivates pixels (adaptive bytes per pixel are reported).
    pub emits_null: bool,
}

impl StatsContext {
    /// The stats JSON of `outcome`; `failures` are the outputs and checkpoint that could not
    /// be written where asked (the render is then not complete either).
    pub fn json(&self, outcome: &chain::RenderOutcome, failures: &[String]) -> serde_json::Value {
        let pixels = f64::from(self.width) * f64::from(self.height);
        json!({
            "scene": self.scene_name,
            "resolution": [self.width, self.height],
            "triangles": self.triangles,
            "frames": outcome.frames,
            "seconds": outcome.seconds,
            "setup_seconds": self.setup_seconds,
            "rays_primary": outcome.rays_primary,
            "rays_total": outcome.rays_total,
            "converged": outcome.converged,
            "error_estimate": crate::film::aov::find(
                &outcome.aovs,
                tessera_sdk::abi::AovMeaning::ERROR_ESTIMATE
            )
            .map(|a| {
                let e = crate::film::aov::error_summary(a);
                json!({ "mean": e.mean, "p99": e.p99, "pixels_without": e.without })
            }),
            "active_pixels": outcome.active_pixels,
            "nan_samples": outcome.nan_samples,
            "chain": self.chain,
            "params": self.params,
            "integrator": self.integrator,
            "effects": self.effects,
            "threads": self.threads,
            "seed": self.seed,
            "adaptive_bytes_per_pixel": if self.emits_null {
                json!(outcome.shared_buffer_bytes as f64 / pixels)
            } else {
                serde_json::Value::Null
            },
            "resets": outcome.resets,
            "interrupted": outcome.interrupted,
            "partial_frame": (outcome.partial_tiles > 0).then(|| json!({
                "frame": outcome.epoch_frames,
                "tiles_merged": outcome.partial_tiles,
                "tiles": outcome.frame_tiles,
            })),
            "complete": outcome.error.is_none() && !outcome.interrupted && failures.is_empty(),
            "error": outcome.error.clone().or_else(|| {
                (!failures.is_empty()).then(|| failures.join("; "))
            }),
            "write_failures": failures,
        })
    }
}

/// Writes every output of `plan` (rescuing failed writes), returning the paths written and the
/// rescued failures. The stats JSON is written last, as `stats` makes it from the failures of
/// the others, so it records them. `layers` names the AOVs that go into the EXR (`all` for
/// every collected one). The AOVs were checked against the chain before the render; a PNG
/// view whose AOV the render could not collect (it stopped on an error, or ran no frame) is
/// skipped. A `part` of a split render writes its EXR as a part (film/part.rs) and its PNG
/// cropped to its region.
pub fn write_outputs(
    plan: &[Output],
    fb: &Framebuffer,
    outcome: &chain::RenderOutcome,
    stats: &dyn Fn(&[Rescued]) -> serde_json::Value,
    layers: &[String],
    part: Option<&crate::film::part::PartMeta>,
) -> Result<(Vec<PathBuf>, Vec<Rescued>), CliError> {
    use crate::film::aov;
    let (mut written, mut rescued) = (Vec::new(), Vec::new());
    let all = layers.iter().any(|l| l == "all");
    let exr_layers: Vec<aov::AovImage> = outcome
        .aovs
        .iter()
        .filter(|a| all || layers.contains(&a.name))
        .cloned()
        .collect();
    let aovs = &outcome.aovs;
    let (images, stats_outputs): (Vec<&Output>, Vec<&Output>) =
        plan.iter().partition(|o| o.flag != "--stats");
    for o in images {
        let missing = match o.flag {
            "--mask" => aov::find(aovs, tessera_sdk::abi::AovMeaning::ACTIVE_MASK).is_none(),
            "--diff" => aov::find(aovs, tessera_sdk::abi::AovMeaning::DIFFERENCE).is_none(),
            _ => false,
        };
        if missing {
            continue;
        }
        let result = write_or_rescue(o, |p| match o.flag {
            "--out" => match part {
                Some(meta) => crate::film::part::write_part_exr(p, fb, &exr_layers, meta),
                None => output::write_exr_with_aovs(p, fb, &exr_layers),
            },
            "--png" => match part {
                Some(meta) => {
                    let [x0, y0, x1, y1] = meta.region;
                    let w = fb.width();
                    let px = (y0..y1).flat_map(|y| {
                        (x0..x1).map(move |x| {
                            let c = fb.colors()[(y * w + x) as usize];
                            [c[0], c[1], c[2]]
                        })
                    });
                    output::write_png_rgb(p, x1 - x0, y1 - y0, px)
                }
                None => output::write_png(p, fb),
            },
            "--mask" => aov::write_mask(p, fb, aovs).map(|_| ()),
            "--heatmap" => aov::write_heatmap(p, fb),
            _ => aov::write_diff(p, fb, aovs).map(|_| ()),
        });
        record(result, &mut written, &mut rescued);
    }
    for o in stats_outputs {
        let text = serde_json::to_string_pretty(&stats(&rescued)).map_err(CliError::runtime)?;
        let result = write_or_rescue(o, |p| output::write_text(p, &text));
        record(result, &mut written, &mut rescued);
    }
    Ok((written, rescued))
}

/// Files one output's result: the path written (the asked one or the rescue), the failure.
fn record(
    result: Result<PathBuf, Rescued>,
    written: &mut Vec<PathBuf>,
    rescued: &mut Vec<Rescued>,
) {
    match result {
        Ok(p) => written.push(p),
        Err(r) => {
            if let Some(p) = &r.rescue {
                written.push(p.clone());
            }
            rescued.push(r);
        }
    }
}

/// The `--stage-timeout` reaction: write the image so far (EXR, PNG, stats; with rescue), wait
/// for a checkpoint being written, print the one-line report and exit 1. Runs on the watchdog
/// thread while the render is blocked.
pub fn on_hang(
    plan: Vec<Output>,
    ctx: StatsContext,
    checkpoint: Option<super::resume::PendingCheckpoint>,
) -> chain::watchdog::OnHang {
    Box::new(move |hang: Hang| {
        // The checkpoint of the last frame boundary may still be on its way to disk.
        let checkpoint_note = checkpoint
            .as_ref()
            .map(super::resume::PendingCheckpoint::wait);
        let outcome = chain::RenderOutcome {
            frames: hang.frames,
            epoch_frames: hang.frame,
            partial_tiles: hang.partial_tiles,
            frame_tiles: hang.frame_tiles,
            error: Some(hang.message.clone()),
            ..Default::default()
        };
        let images: Vec<Output> = plan
            .iter()
            .filter(|o| matches!(o.flag, "--out" | "--png" | "--stats"))
            .cloned()
            .collect();
        let checkpoint_failure = checkpoint_note.clone().and_then(Result::err);
        let stats = |rescued: &[Rescued]| {
            let failures: Vec<String> = checkpoint_failure
                .iter()
                .cloned()
                .chain(rescued.iter().map(Rescued::describe))
                .collect();
            ctx.json(&outcome, &failures)
        };
        // No AOVs: asking a stage to fill them could block behind the hung call.
        let mut note = match write_outputs(&images, &hang.framebuffer, &outcome, &stats, &[], None)
        {
            Ok((written, rescued)) if rescued.is_empty() => format!(
                "{} written to {}",
                outcome.image_contents(),
                written
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Ok((_, rescued)) => rescued
                .iter()
                .map(Rescued::describe)
                .collect::<Vec<_>>()
                .join("; "),
            Err(e) => e.message,
        };
        if let Some(n) = checkpoint_note {
            note.push_str("; ");
            note.push_str(&n.unwrap_or_else(|e| e));
        }
        eprintln!("error: {} ({note})", hang.message);
        std::process::exit(1);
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
