//! Provides checkpoint and resume at the command line: what identifies a render (so a
//! checkpoint of another render is refused), the settings a `--resume` restores, the
//! `--checkpoint-every` syntax, and the policy of when a checkpoint is written.
//!
//! Identity (compared key by key; the first difference is the error): the tessera version, the
//! scene (its name and a hash of the scene file and every file it references: meshes, MTL
//! libraries, environment maps), the resolution, the seed, each stage's plugin name and version,
//! every stage parameter, the engine settings, the active effects and `--camera-change-at`.
//! Thread count, frame target, time limit and outputs are not part of it: they do not change
//! the pixels.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use super::render::RenderArgs;
use super::CliError;
use crate::chain::hash::Hasher64;
use crate::chain::{checkpoint, Chain, FrameBoundary};
use crate::engine::Engine;

/// When periodic checkpoints are written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Every {
    /// After the first frame that ends this long after the last checkpoint.
    Seconds(f64),
    /// After every this many frames (counted over the whole render).
    Frames(u32),
}

impl std::fmt::Display for Every {
    /// The `--checkpoint-every` text that parses back to this interval.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Every::Seconds(s) => write!(f, "{s:?}s"),
            Every::Frames(n) => write!(f, "{n}f"),
        }
    }
}

/// Parses `--checkpoint-every`: `90`, `90s`, `15m`, `2h` (wall time) or `100f` (frames).
pub fn parse_every(s: &str) -> Result<Every, String> {
    let t = s.trim();
    let bad = || format!("`{s}`: expected seconds (`90`, `90s`, `15m`, `2h`) or frames (`100f`)");
    if let Some(n) = t.strip_suffix('f') {
        return match n.parse::<u32>() {
            Ok(n) if n > 0 => Ok(Every::Frames(n)),
            _ => Err(bad()),
        };
    }
    let (num, scale) = match t.char_indices().last() {
        Some((i, 's')) => (&t[..i], 1.0),
        Some((i, 'm')) => (&t[..i], 60.0),
        Some((i, 'h')) => (&t[..i], 3600.0),
        _ => (t, 1.0),
    };
    match num.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(Every::Seconds(v * scale)),
        _ => Err(bad()),
    }
}

/// The files a scene is read from: the scene file, and for a TOML scene every `file = "..."`
/// it names; for OBJ files also their `mtllib`s. Built-in scenes have none.
fn scene_files(spec: &str) -> Vec<PathBuf> {
    let path = Path::new(spec);
    if !path.is_file() {
        return Vec::new();
    }
    let mut files = vec![path.to_path_buf()];
    let base = super::outputs::parent_dir(path);
    if spec.to_ascii_lowercase().ends_with(".toml") {
        if let Ok(value) = std::fs::read_to_string(path)
            .map_err(|e| e.to_string())
            .and_then(|t| t.parse::<toml::Table>().map_err(|e| e.to_string()))
        {
            collect_file_keys(&toml::Value::Table(value), &base, &mut files);
        }
    }
    let objs: Vec<PathBuf> = files
        .iter()
        .filter(|f| f.to_string_lossy().to_ascii_lowercase().ends_with(".obj"))
        .cloned()
        .collect();
    for obj in objs {
        let dir = super::outputs::parent_dir(&obj);
        if let Ok(text) = std::fs::read_to_string(&obj) {
            for line in text.lines() {
                if let Some(rest) = line.trim_start().strip_prefix("mtllib") {
                    for name in rest.split_whitespace() {
                        files.push(dir.join(name));
                    }
                }
            }
        }
    }
    files
}

fn collect_file_keys(v: &toml::Value, base: &Path, out: &mut Vec<PathBuf>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                match (k.as_str(), v) {
                    ("file", toml::Value::String(f)) => {
                        let p = Path::new(f);
                        out.push(if p.is_absolute() {
                            p.to_path_buf()
                        } else {
                            base.join(p)
                        });
                    }
                    _ => collect_file_keys(v, base, out),
                }
            }
        }
        toml::Value::Array(a) => {
            for v in a {
                collect_file_keys(v, base, out);
            }
        }
        _ => {}
    }
}

/// A hash of the contents of every file the scene is read from (names excluded, so a moved
/// copy of the same files is the same scene).
pub fn scene_hash(spec: &str) -> Result<u64, CliError> {
    let mut h = Hasher64::default();
    h.update(b"tessera scene");
    let files = scene_files(spec);
    if files.is_empty() {
        h.update(spec.as_bytes());
    }
    for f in files {
        let bytes = std::fs::read(&f)
            .map_err(|e| CliError::input(format!("{}: {e} (hashing the scene)", f.display())))?;
        h.update(&(bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    Ok(h.finish())
}

/// A parameter value as text, exact for floats (`{:?}` round-trips).
fn value_text(v: &tessera_sdk::abi::Value) -> String {
    use tessera_sdk::abi::Value;
    match v {
        Value::Float(f) => format!("{f:?}"),
        Value::Int(i) => i.to_string(),
        Value::Bool(b) => b.to_string(),
        Value::Text(t) => format!("{:?}", t.as_str()),
    }
}

/// The identity of a render (see the module docs).
pub fn identity(
    args: &RenderArgs,
    scene_hash: u64,
    scene_name: &str,
    (width, height): (u32, u32),
    engine: &Engine,
    chain: &Chain,
) -> Vec<(String, String)> {
    let mut id = vec![
        ("tessera".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        (
            "scene".to_string(),
            format!("{scene_name} (files hash {scene_hash:016x})"),
        ),
        ("resolution".to_string(), format!("{width}x{height}")),
        ("seed".to_string(), engine.settings.seed.to_string()),
    ];
    for s in [&chain.raygen, &chain.trace, &chain.shade] {
        let stage = s.plugin.manifest.stage.cli_name();
        id.push((
            stage.to_string(),
            format!("{} {}", s.name(), s.plugin.manifest.version.as_str()),
        ));
        for p in &s.params {
            id.push((format!("{stage}.{}", p.name), value_text(&p.value)));
        }
    }
    for (k, v) in crate::engine::keys::values(&engine.settings) {
        let text = v.as_str().map_or_else(|| v.to_string(), str::to_string);
        id.push((k.to_string(), text));
    }
    id.push(("effects".into(), engine.effects.names().join(",")));
    id.push((
        "camera-change-at".into(),
        args.camera_change_at
            .map_or_else(|| "none".to_string(), |f| f.to_string()),
    ));
    id
}

/// The refusal of a checkpoint whose identity differs from this render's: one line naming the
/// differing key.
pub fn check_identity(
    path: &Path,
    saved: &[(String, String)],
    now: &[(String, String)],
) -> Result<(), CliError> {
    match checkpoint::first_mismatch(saved, now) {
        None => Ok(()),
        Some((key, was, is)) => Err(CliError::input(format!(
            "--resume {}: the checkpoint is of another render: {key} was `{was}`, is `{is}` now",
            path.display()
        ))),
    }
}

/// `spec` made absolute when it names an existing file, else as given.
fn absolute_file(spec: &str) -> String {
    match std::fs::canonicalize(spec) {
        Ok(p) if Path::new(spec).is_file() => p.display().to_string(),
        _ => spec.to_string(),
    }
}

/// The command-line settings a checkpoint records so `--resume FILE` alone recreates the
/// render. The scene path is made absolute, so the resume may run from another directory.
pub fn settings(args: &RenderArgs, scene_spec: &str) -> Vec<(String, String)> {
    let scene = match std::fs::canonicalize(scene_spec) {
        Ok(p) if Path::new(scene_spec).is_file() => p.display().to_string(),
        _ => scene_spec.to_string(),
    };
    let mut s = vec![
        ("scene".to_string(), scene),
        // A chain file is named absolutely, as the scene is, so the resume may run elsewhere.
        ("chain".to_string(), absolute_file(&args.chain)),
        ("seed".to_string(), args.seed.to_string()),
    ];
    for (k, v) in [
        ("raygen", &args.raygen),
        ("trace", &args.trace),
        ("shade", &args.shade),
    ] {
        if let Some(v) = v {
            s.push((k.to_string(), v.clone()));
        }
    }
    if let Some((w, h)) = args.resolution {
        s.push(("resolution".into(), format!("{w}x{h}")));
    }
    if let Some(f) = args.camera_change_at {
        s.push(("camera-change-at".into(), f.to_string()));
    }
    for (k, v) in &args.set {
        s.push(("set".into(), format!("{k}={v}")));
    }
    if let Some((a, b)) = args.frame_range {
        s.push(("frame-range".into(), format!("{a}..{b}")));
    }
    if let Some(r) = args.region {
        s.push(("region".into(), super::split::region_text(r)));
    }
    if let Some(h) = args.region_halo {
        s.push(("region-halo".into(), h.to_string()));
    }
    s.push(("checkpoint-every".into(), args.checkpoint_every.to_string()));
    if args.until_converged {
        s.push(("until-converged".into(), args.frames_cap.to_string()));
    } else if let Some(f) = args.frames {
        s.push(("frames".into(), f.to_string()));
    }
    s
}

/// Fills the settings the command line did not give from a checkpoint's. Settings given on
/// the command line win (and the identity check refuses them if they change the render).
pub fn apply_settings(args: &mut RenderArgs, saved: &[(String, String)]) -> Result<(), CliError> {
    let given = |id: &str| args.explicit.iter().any(|e| e == id);
    let bad = |k: &str, v: &str| CliError::input(format!("--resume: bad setting {k} = `{v}`"));
    let (g_scene, g_chain, g_seed, g_res) = (
        given("scene"),
        given("chain"),
        given("seed"),
        given("resolution"),
    );
    let (g_cam, g_set) = (given("camera_change_at"), given("set"));
    let g_frames = given("frames") || given("until_converged");
    let mut sets = Vec::new();
    for (k, v) in saved {
        match k.as_str() {
            "scene" if !g_scene => args.scene = v.clone(),
            "chain" if !g_chain => args.chain = v.clone(),
            "seed" if !g_seed => args.seed = v.parse().map_err(|_| bad(k, v))?,
            "raygen" if !given("raygen") => args.raygen = Some(v.clone()),
            "trace" if !given("trace") => args.trace = Some(v.clone()),
            "shade" if !given("shade") => args.shade = Some(v.clone()),
            "resolution" if !g_res => {
                args.resolution = Some(super::parse_resolution(v).map_err(|_| bad(k, v))?)
            }
            "camera-change-at" if !g_cam => {
                args.camera_change_at = Some(v.parse().map_err(|_| bad(k, v))?)
            }
            "set" if !g_set => sets.push(super::parse_set(v).map_err(|_| bad(k, v))?),
            "frame-range" if !given("frame_range") => {
                args.frame_range = Some(super::split::parse_frame_range(v).map_err(|_| bad(k, v))?)
            }
            "region" if !given("region") => {
                args.region = Some(super::split::parse_region(v).map_err(|_| bad(k, v))?)
            }
            "region-halo" if !given("region_halo") => {
                args.region_halo = Some(v.parse().map_err(|_| bad(k, v))?)
            }
            "checkpoint-every" if !given("checkpoint_every") => {
                args.checkpoint_every = parse_every(v).map_err(|_| bad(k, v))?
            }
            "frames" if !g_frames => args.frames = Some(v.parse().map_err(|_| bad(k, v))?),
            "until-converged" if !g_frames => {
                args.until_converged = true;
                args.frames_cap = v.parse().map_err(|_| bad(k, v))?;
            }
            _ => {}
        }
    }
    if !g_set {
        args.set = sets;
    }
    Ok(())
}

/// A checkpoint's state copied out of the render, so it can be written while rendering goes on.
struct Snapshot {
    progress: crate::chain::Progress,
    width: u32,
    height: u32,
    sums: Vec<[f64; 3]>,
    counts: Vec<u32>,
    buffers: Vec<(String, u32, u64, Vec<u8>)>,
}

/// A background write: its thread returns (bytes, seconds) or the error.
type Pending = std::thread::JoinHandle<Result<(u64, f64), String>>;

/// The background write in flight, shared with the `--stage-timeout` reaction, which must
/// wait for it before the process ends.
#[derive(Default)]
struct Background {
    /// The write and the frames its snapshot holds.
    pending: Option<(Pending, u32)>,
    /// Frames of the last checkpoint written.
    last_frames: Option<u32>,
}

/// A handle on a [`Checkpointer`]'s background write, for a thread that ends the process
/// (the `--stage-timeout` reaction): [`PendingCheckpoint::wait`] lets the write finish.
#[derive(Clone)]
pub struct PendingCheckpoint {
    path: PathBuf,
    background: Arc<parking_lot::Mutex<Background>>,
}

impl PendingCheckpoint {
    /// Waits for the write in flight, if any; says what the checkpoint file holds (`Ok`) or
    /// why the last write failed (`Err`).
    pub fn wait(&self) -> Result<String, String> {
        let mut b = self.background.lock();
        if let Some((handle, frames)) = b.pending.take() {
            match handle.join() {
                Ok(Ok(_)) => b.last_frames = Some(frames),
                Ok(Err(e)) => return Err(format!("checkpoint failed: {e}")),
                Err(_) => return Err("checkpoint failed: the writer thread panicked".into()),
            }
        }
        Ok(match b.last_frames {
            Some(n) => format!(
                "checkpoint {} holds {n} frame{}",
                self.path.display(),
                if n == 1 { "" } else { "s" }
            ),
            None => "no checkpoint written".into(),
        })
    }
}

/// Writes checkpoints at the requested interval and at the end, and remembers what it wrote.
///
/// Periodic checkpoints are written on a background thread from a copy of the state, so the
/// render pays only for the copy (memory bandwidth), not for the write and fsync (disk): at
/// 1920x1080 with the adaptive chain the copy is 88 MB. While a write is still running, a due
/// checkpoint waits for the next frame. The final checkpoint (end of render, SIGINT, SIGTERM)
/// is written directly, after any background write has finished.
pub struct Checkpointer {
    /// The checkpoint file.
    pub path: PathBuf,
    every: Every,
    identity: Arc<Vec<(String, String)>>,
    settings: Arc<Vec<(String, String)>>,
    last: Instant,
    background: Arc<parking_lot::Mutex<Background>>,
    /// Checkpoints written.
    pub written: u32,
    /// Bytes of the last checkpoint.
    pub bytes: u64,
    /// Seconds spent writing checkpoints (background writes included).
    pub seconds: f64,
    /// Seconds the render waited for periodic checkpoints (copying the state): what
    /// `--checkpoint-every` costs the render.
    pub blocked_seconds: f64,
    /// The last write failure, if any (a periodic failure does not stop the render).
    pub failure: Option<String>,
    /// Where the final checkpoint went when its own path failed.
    pub rescue: Option<PathBuf>,
    quiet: bool,
}

impl Checkpointer {
    /// A checkpointer for `path`.
    pub fn new(
        path: PathBuf,
        every: Every,
        identity: Vec<(String, String)>,
        settings: Vec<(String, String)>,
        quiet: bool,
    ) -> Self {
        Checkpointer {
            path,
            every,
            identity: Arc::new(identity),
            settings: Arc::new(settings),
            last: Instant::now(),
            background: Arc::default(),
            written: 0,
            bytes: 0,
            seconds: 0.0,
            blocked_seconds: 0.0,
            failure: None,
            rescue: None,
            quiet,
        }
    }

    /// A handle that lets another thread wait for the background write.
    pub fn pending(&self) -> PendingCheckpoint {
        PendingCheckpoint {
            path: self.path.clone(),
            background: Arc::clone(&self.background),
        }
    }

    /// The failure of the checkpoint, for the error line and the stats, if it failed: the
    /// cause, and where it went instead.
    pub fn failure_note(&self) -> Option<String> {
        let e = self.failure.as_ref()?;
        Some(match &self.rescue {
            Some(r) => format!(
                "--checkpoint {e}; written to {} instead (continue with --resume {})",
                r.display(),
                r.display()
            ),
            None => format!("--checkpoint {e}"),
        })
    }

    /// Records a write's result; a failed periodic write is a warning (`warn`), a failed final
    /// one is reported by the caller in the error line.
    fn record(&mut self, result: Result<(u64, f64), String>, warn: bool) {
        match result {
            Ok((bytes, seconds)) => {
                self.written += 1;
                self.bytes = bytes;
                self.seconds += seconds;
                self.failure = None;
            }
            Err(e) => {
                if warn && !self.quiet {
                    eprintln!("warning: --checkpoint {e} (the render goes on)");
                }
                self.failure = Some(e);
            }
        }
    }

    /// Waits for the background write, if any, and records its result.
    fn finish_pending(&mut self) {
        let taken = self.background.lock().pending.take();
        if let Some((handle, frames)) = taken {
            let result = handle.join().unwrap_or_else(|_| {
                Err(format!(
                    "{}: the writer thread panicked",
                    self.path.display()
                ))
            });
            if result.is_ok() {
                self.background.lock().last_frames = Some(frames);
            }
            self.record(result, true);
        }
    }

    /// Called at every frame boundary: starts a background checkpoint when one is due.
    pub fn on_frame(&mut self, b: &FrameBoundary<'_>) {
        if b.failed {
            return;
        }
        let due = match self.every {
            Every::Seconds(s) => self.last.elapsed() >= Duration::from_secs_f64(s),
            Every::Frames(n) => b.progress.frames.is_multiple_of(n),
        };
        if !due {
            return;
        }
        let busy = (self.background.lock().pending.as_ref()).is_some_and(|(p, _)| !p.is_finished());
        // A due time-based checkpoint waits for the next frame while a write is running; a
        // frame-based one waits for that write: the user asked for this very frame.
        if busy && matches!(self.every, Every::Seconds(_)) {
            return;
        }
        self.finish_pending();
        let t = Instant::now();
        let fb = b.framebuffer;
        let snapshot = Snapshot {
            progress: b.progress.clone(),
            width: fb.width(),
            height: fb.height(),
            sums: fb.sums().to_vec(),
            counts: fb.sample_counts().to_vec(),
            buffers: b.buffers.with_all(|views| {
                views
                    .iter()
                    .map(|v| (v.name.to_string(), v.elem_size, v.count, v.bytes.to_vec()))
                    .collect()
            }),
        };
        let (path, identity, settings) = (
            self.path.clone(),
            Arc::clone(&self.identity),
            Arc::clone(&self.settings),
        );
        let spawned = std::thread::Builder::new()
            .name("tessera-checkpoint".into())
            .spawn(move || {
                let t = Instant::now();
                let views = checkpoint::buffer_views(&snapshot.buffers);
                let pixels = checkpoint::Pixels {
                    width: snapshot.width,
                    height: snapshot.height,
                    sums: &snapshot.sums,
                    counts: &snapshot.counts,
                };
                checkpoint::write(
                    &path,
                    &identity,
                    &settings,
                    &snapshot.progress,
                    pixels,
                    &views,
                )
                .map(|bytes| (bytes, t.elapsed().as_secs_f64()))
                .map_err(|e| e.to_string())
            });
        match spawned {
            Ok(handle) => self.background.lock().pending = Some((handle, b.progress.frames)),
            Err(e) => self.record(
                Err(format!(
                    "{}: cannot start a writer: {e}",
                    self.path.display()
                )),
                true,
            ),
        }
        self.blocked_seconds += t.elapsed().as_secs_f64();
        self.last = Instant::now();
    }

    /// Writes a checkpoint of `b` now, after any background write. If its path fails, it goes
    /// to a rescue path (the working directory, else the temporary directory), as the image
    /// outputs do.
    pub fn write(&mut self, b: &FrameBoundary<'_>) {
        self.finish_pending();
        let t = Instant::now();
        let first = if super::outputs::injected_failure("checkpoint") {
            Err(format!(
                "{}: injected write failure (TESSERA_TEST_FAIL_WRITE)",
                self.path.display()
            ))
        } else {
            self.write_to(&self.path, b)
        };
        let result = first.map(|bytes| (bytes, t.elapsed().as_secs_f64()));
        if result.is_err() {
            self.rescue = super::outputs::rescue_paths(&self.path)
                .into_iter()
                .find(|p| p.parent().is_some_and(Path::is_dir) && self.write_to(p, b).is_ok());
        } else {
            self.background.lock().last_frames = Some(b.progress.frames);
        }
        self.record(result, false);
        self.last = Instant::now();
    }

    /// Writes a checkpoint of `b` to `path`; returns its size.
    fn write_to(&self, path: &Path, b: &FrameBoundary<'_>) -> Result<u64, String> {
        b.buffers
            .with_all(|views| {
                checkpoint::write(
                    path,
                    &self.identity,
                    &self.settings,
                    b.progress,
                    checkpoint::Pixels::of(b.framebuffer),
                    views,
                )
            })
            .map_err(|e| e.to_string())
    }

    /// Waits for a background write (the render ended on an error: no final checkpoint).
    pub fn finish(&mut self) {
        self.finish_pending();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn checkpoint_interval_syntax() {
        assert_eq!(parse_every("90"), Ok(Every::Seconds(90.0)));
        assert_eq!(parse_every("90s"), Ok(Every::Seconds(90.0)));
        assert_eq!(parse_every("1.5m"), Ok(Every::Seconds(90.0)));
        assert_eq!(parse_every("2h"), Ok(Every::Seconds(7200.0)));
        assert_eq!(parse_every("100f"), Ok(Every::Frames(100)));
        for bad in ["", "0", "-5s", "0f", "10x", "f", "nan", "inf"] {
            assert!(parse_every(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn a_toml_scene_hashes_the_files_it_references() {
        let dir = tempfile::tempdir().unwrap();
        let scene = dir.path().join("s.toml");
        std::fs::write(
            &scene,
            "[[mesh]]\nfile = \"m.obj\"\n[environment]\nfile = \"/abs/env.exr\"\n",
        )
        .unwrap();
        std::fs::write(dir.path().join("m.obj"), "mtllib m.mtl\nv 0 0 0\n").unwrap();
        let mut files = scene_files(scene.to_str().unwrap());
        files.sort();
        let mut expected = vec![
            scene.clone(),
            dir.path().join("m.obj"),
            PathBuf::from("/abs/env.exr"),
            dir.path().join("m.mtl"),
        ];
        expected.sort();
        assert_eq!(files, expected);
        std::fs::write(dir.path().join("m.mtl"), "newmtl a\n").unwrap();
        std::fs::write(dir.path().join("m2.obj"), "").unwrap();
        let before = {
            // The environment file does not exist: hashing reports it.
            assert!(scene_hash(scene.to_str().unwrap()).is_err());
            std::fs::write(&scene, "[[mesh]]\nfile = \"m.obj\"\n").unwrap();
            scene_hash(scene.to_str().unwrap()).unwrap()
        };
        std::fs::write(dir.path().join("m.mtl"), "newmtl b\n").unwrap();
        assert_ne!(scene_hash(scene.to_str().unwrap()).unwrap(), before);
        assert_ne!(
            scene_hash("default").unwrap(),
            scene_hash("cornell-builtin").unwrap()
        );
    }
}
