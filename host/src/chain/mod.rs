//! Provides the execution chain: loading the three stages, checking that they fit together
//! before the first frame, and running frames over the tile thread pool.
//!
//! One frame: `begin_frame` of each stage on one thread; then, in parallel over tiles,
//! RayGeneration -> Trace -> Shade -> merge into the framebuffer; a barrier; `end_frame`.

pub mod aovs;
pub mod checkpoint;
pub mod hash;
pub mod loader;
pub mod services;
pub mod watchdog;

use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Instant;

use abi_stable::std_types::RSlice;
use parking_lot::Mutex;
use rayon::prelude::*;
use tessera_sdk::abi::{
    Capabilities, FrameContext, FrameInfo, ParamValue, StageBox, StageKind, Tile, Value,
    PACKS_PER_TILE, TILE_SIZE,
};

use crate::engine::Engine;
use crate::film::Framebuffer;
pub use loader::{LoadError, Plugin, Registry};
pub use services::BufferView;
use services::{HostServices, SharedBuffers};
use watchdog::{StageTimeout, Watch, Watchdog};

/// Why a chain could not be built. One line naming the plugin, stage or key.
#[derive(Debug, thiserror::Error)]
pub enum ChainError {
    /// A library could not be found or loaded.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// The stages do not fit together, or a parameter is wrong.
    #[error("{0}")]
    Invalid(String),
}

/// A loaded stage in its slot.
pub struct StageSlot {
    /// The library.
    pub plugin: Plugin,
    /// The stage object.
    pub stage: StageBox,
    /// The parameter values it was created with (schema order).
    pub params: Vec<ParamValue>,
}

impl StageSlot {
    /// The plugin's name.
    pub fn name(&self) -> &str {
        self.plugin.manifest.name.as_str()
    }
}

/// The three stages of a render.
pub struct Chain {
    /// RayGeneration.
    pub raygen: StageSlot,
    /// Trace.
    pub trace: StageSlot,
    /// Shade.
    pub shade: StageSlot,
}

/// Names or paths of the three stages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChainSpec {
    /// RayGeneration plugin name or path.
    pub raygen: String,
    /// Trace plugin name or path.
    pub trace: String,
    /// Shade plugin name or path.
    pub shade: String,
}

impl ChainSpec {
    /// A named preset: `stock` or `adaptive`.
    pub fn preset(name: &str) -> Option<ChainSpec> {
        match name {
            "stock" | "adaptive" => Some(ChainSpec {
                raygen: format!("{name}-raygen"),
                trace: format!("{name}-trace"),
                shade: format!("{name}-shade"),
            }),
            _ => None,
        }
    }
}

/// Parses `text` as a value of the type of `default`.
fn parse_value(key: &str, text: &str, default: &Value) -> Result<Value, ChainError> {
    let bad = |what: &str| ChainError::Invalid(format!("--set {key}={text}: expected {what}"));
    Ok(match default {
        Value::Float(_) => Value::Float(
            text.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| bad("a finite number"))?,
        ),
        Value::Int(_) => Value::Int(text.parse().map_err(|_| bad("an integer"))?),
        Value::Bool(_) => Value::Bool(match text {
            "true" | "1" | "yes" | "on" => true,
            "false" | "0" | "no" | "off" => false,
            _ => return Err(bad("true or false")),
        }),
        Value::Text(_) => Value::Text(text.into()),
    })
}

/// Every `--set` key the plugins accept, for error messages.
fn accepted_keys(plugins: &[(&Plugin, StageKind)], extra: &[&str]) -> String {
    let mut keys: Vec<String> = extra.iter().map(|s| s.to_string()).collect();
    for (p, slot) in plugins {
        for spec in p.manifest.params.iter() {
            keys.push(format!("{}.{}", slot.cli_name(), spec.name));
        }
    }
    keys.join(", ")
}

/// Loads and checks a chain, splitting `sets` (key, value) among the stages. Keys are
/// `stage.param` (`raygen.jitter`), `plugin-name.param`, or a bare `param` that exactly one stage
/// declares. `host_keys` are accepted keys the caller handles itself (listed in errors only).
pub fn build_chain(
    registry: &Registry,
    spec: &ChainSpec,
    sets: &[(String, String)],
    host_keys: &[&str],
) -> Result<Chain, ChainError> {
    let slots = [
        (StageKind::RayGeneration, &spec.raygen),
        (StageKind::Trace, &spec.trace),
        (StageKind::Shade, &spec.shade),
    ];
    let mut plugins = Vec::new();
    for (slot, name) in slots {
        let plugin = registry.resolve(name, slot)?;
        let stage = plugin.manifest.stage;
        if stage != slot {
            return Err(ChainError::Invalid(format!(
                "{}: plugin `{}` is a {:?} stage and cannot fill the {} slot",
                plugin.path.display(),
                plugin.manifest.name,
                stage,
                slot.cli_name()
            )));
        }
        plugins.push((plugin, slot));
    }
    check_capabilities(&plugins)?;

    // Split the --set values among the stages.
    let refs: Vec<(&Plugin, StageKind)> = plugins.iter().map(|(p, s)| (p, *s)).collect();
    let mut values: Vec<Vec<ParamValue>> = plugins
        .iter()
        .map(|(p, _)| {
            p.manifest
                .params
                .iter()
                .map(|s| ParamValue {
                    name: s.name.clone(),
                    value: s.default.clone(),
                })
                .collect()
        })
        .collect();
    for (key, text) in sets {
        let (prefix, param) = match key.split_once('.') {
            Some((a, b)) => (Some(a), b),
            None => (None, key.as_str()),
        };
        let targets: Vec<usize> = plugins
            .iter()
            .enumerate()
            .filter(|(_, (p, slot))| {
                prefix.is_none_or(|pre| pre == slot.cli_name() || pre == p.manifest.name.as_str())
                    && p.manifest.params.iter().any(|s| s.name.as_str() == param)
            })
            .map(|(i, _)| i)
            .collect();
        match targets.as_slice() {
            [i] => {
                let v = values[*i]
                    .iter_mut()
                    .find(|v| v.name.as_str() == param)
                    .expect("target declares the parameter");
                v.value = parse_value(key, text, &v.value)?;
            }
            [] => {
                return Err(ChainError::Invalid(format!(
                    "--set {key}: unknown key (accepted: {})",
                    accepted_keys(&refs, host_keys)
                )))
            }
            _ => {
                return Err(ChainError::Invalid(format!(
                    "--set {key}: ambiguous, several stages declare `{param}`; prefix it with \
                     raygen., trace. or shade."
                )))
            }
        }
    }

    for ((plugin, slot), params) in plugins.iter().zip(&values) {
        plugin
            .check_ranges(*slot, params)
            .map_err(ChainError::Invalid)?;
    }
    let mut built = Vec::new();
    for ((plugin, slot), params) in plugins.into_iter().zip(values) {
        let stage = (plugin.module.create())(RSlice::from_slice(&params))
            .into_result()
            .map_err(|e| {
                ChainError::Invalid(format!(
                    "{} ({}): could not be created: {e}",
                    plugin.manifest.name,
                    slot.cli_name()
                ))
            })?;
        built.push(StageSlot {
            plugin,
            stage,
            params,
        });
    }
    let mut it = built.into_iter();
    let (Some(raygen), Some(trace), Some(shade)) = (it.next(), it.next(), it.next()) else {
        unreachable!("three slots were built");
    };
    Ok(Chain {
        raygen,
        trace,
        shade,
    })
}

fn check_capabilities(plugins: &[(Plugin, StageKind)]) -> Result<(), ChainError> {
    let caps = |i: usize| plugins[i].0.manifest.capabilities;
    if caps(0).contains(Capabilities::EMITS_NULL_RAYS) {
        for i in [1, 2] {
            if !caps(i).contains(Capabilities::HANDLES_NULL_RAYS) {
                return Err(ChainError::Invalid(format!(
                    "chain: raygen `{}` emits NULL rays, but {} `{}` cannot handle NULL rays \
                     (it does not declare HANDLES_NULL_RAYS)",
                    plugins[0].0.manifest.name,
                    plugins[i].1.cli_name(),
                    plugins[i].0.manifest.name
                )));
            }
        }
    }
    Ok(())
}

/// How long a render runs.
#[derive(Debug, Clone, Copy)]
pub struct RenderLimits {
    /// Stop after this many frames.
    pub frames: u32,
    /// Stop once a frame has no active pixel.
    pub until_converged: bool,
    /// Stop once this much wall time has passed (checked between frames).
    pub time_limit: Option<f64>,
    /// After this many frames, move the camera (orbit 10 degrees about the look-at point) and
    /// restart the render: framebuffer, shared buffers and frame count reset (a new epoch).
    pub camera_change_at: Option<u32>,
    /// Stop once this many primary rays were traced (checked between frames).
    pub ray_limit: Option<u64>,
    /// Stop when this flag is set (Ctrl-C), after the current frame.
    pub stop: Option<&'static std::sync::atomic::AtomicBool>,
}

impl RenderLimits {
    /// Exactly `frames` frames.
    pub fn frames(frames: u32) -> Self {
        RenderLimits {
            frames,
            until_converged: false,
            time_limit: None,
            camera_change_at: None,
            ray_limit: None,
            stop: None,
        }
    }
}

/// What a render did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RenderOutcome {
    /// Frames completed.
    pub frames: u32,
    /// Wall time of the frames, seconds.
    pub seconds: f64,
    /// Primary rays traced (live lanes made by the RayGeneration).
    pub rays_primary: u64,
    /// Primary plus secondary rays.
    pub rays_total: u64,
    /// Whether a frame had no active pixel.
    pub converged: bool,
    /// Active pixels (live primary rays) per frame.
    pub active_pixels: Vec<u64>,
    /// Non-finite samples refused by the merge.
    pub nan_samples: u64,
    /// Bytes of shared buffers the stages allocated.
    pub shared_buffer_bytes: u64,
    /// The error that stopped the render, if any (the image so far is still valid).
    pub error: Option<String>,
    /// Render restarts (camera changes).
    pub resets: u32,
    /// Whether the stop flag ended the render.
    pub interrupted: bool,
    /// Frames of the last epoch (the frame count the stages saw last, plus one).
    pub epoch_frames: u32,
    /// The AOVs the caller asked for ([`RenderStart::aovs`]), filled after the last frame.
    pub aovs: Vec<crate::film::aov::AovImage>,
    /// The counters at the end (what a checkpoint stores).
    pub progress: Progress,
}

/// Progress of a render at a frame boundary: with the framebuffer and the shared buffers, all
/// a resume needs (the rest is a function of the frame counters).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Progress {
    /// Frames completed over all epochs.
    pub frames: u32,
    /// Camera changes so far (the current epoch's number).
    pub epoch: u32,
    /// Frames completed in the current epoch (the frame number the stages see next).
    pub epoch_frames: u32,
    /// Primary rays traced.
    pub rays_primary: u64,
    /// Secondary rays traced.
    pub rays_secondary: u64,
    /// Non-finite samples refused.
    pub nan_samples: u64,
    /// Render restarts (camera changes).
    pub resets: u32,
    /// Whether a frame had no active pixel.
    pub converged: bool,
    /// Active pixels per completed frame.
    pub active_pixels: Vec<u64>,
}

/// The render state after a completed frame, handed to the `on_frame` callback of
/// [`render_resumable`] (e.g. to write a checkpoint).
pub struct FrameBoundary<'a> {
    /// Counters.
    pub progress: &'a Progress,
    /// Render time so far, seconds (time spent in the callback excluded).
    pub seconds: f64,
    /// The framebuffer.
    pub framebuffer: &'a Framebuffer,
    /// The stages' shared buffers.
    pub buffers: &'a SharedBuffers,
    /// A stage's `end_frame` failed: the render stops here and this state is not one to
    /// resume from.
    pub failed: bool,
}

/// Where a render starts and what watches it.
#[derive(Default)]
pub struct RenderStart<'a> {
    /// Continue from this state: counters and epoch. The caller has put the checkpoint's
    /// pixels into the framebuffer and its shared buffers into `buffers`.
    pub resume: Option<&'a Progress>,
    /// The shared buffers to use (the caller's, so it can checkpoint them after the render);
    /// a fresh set when `None`.
    pub buffers: Option<&'a SharedBuffers>,
    /// Report a `process_tile` call that takes longer than this.
    pub stage_timeout: Option<StageTimeout>,
    /// AOVs to have the stages fill after the last frame (into [`RenderOutcome::aovs`]).
    pub aovs: Vec<aovs::AovRequest>,
}

/// The camera orbited by `degrees` about its look-at point around its up vector.
pub fn orbit(camera: &crate::scene::CameraDesc, degrees: f32) -> crate::scene::CameraDesc {
    let rot = glam::Mat3::from_axis_angle(
        camera.up.try_normalize().unwrap_or(glam::Vec3::Y),
        degrees.to_radians(),
    );
    crate::scene::CameraDesc {
        position: camera.look_at + rot * (camera.position - camera.look_at),
        ..*camera
    }
}

/// The [`FrameInfo`] of frame `frame` (frames completed in epoch `epoch`) of an image of
/// `width` x `height` seen by `camera`.
pub fn frame_info(
    engine: &Engine,
    frame: u32,
    epoch: u32,
    width: u32,
    height: u32,
    camera: tessera_sdk::abi::CameraInfo,
) -> FrameInfo {
    FrameInfo {
        frame,
        epoch,
        seed: engine.settings.seed,
        width,
        height,
        tiles_x: width.div_ceil(TILE_SIZE),
        tiles_y: height.div_ceil(TILE_SIZE),
        light_count: engine.light_count(),
        light: engine.light_for_frame(frame),
        camera,
    }
}

thread_local! {
    /// Each worker thread's reusable tile (55 KB): allocated once per thread, not per tile.
    static SCRATCH: std::cell::RefCell<Box<Tile>> = std::cell::RefCell::new(Tile::empty());
}

thread_local! {
    /// The tile this worker thread is processing (index, x0, y0), for fault reports of engine
    /// services, which are called from plugin code and do not know the tile.
    static CURRENT_TILE: std::cell::Cell<Option<(u32, u32, u32)>> =
        const { std::cell::Cell::new(None) };
}

/// The tile the calling worker thread is processing: (index, x0, y0).
pub fn current_tile() -> Option<(u32, u32, u32)> {
    CURRENT_TILE.with(|t| t.get())
}

/// Runs `f` with this thread's scratch tile.
pub fn with_scratch_tile<R>(f: impl FnOnce(&mut Tile) -> R) -> R {
    SCRATCH.with(|t| f(&mut t.borrow_mut()))
}

/// A failure inside a frame.
struct TileFailure {
    message: String,
}

/// Runs frames of `chain` over `engine` into `fb` on a pool of `threads` threads, and has the
/// stages fill every AOV they declare at the end (untimed).
/// `on_frame(frames_done, render_seconds, framebuffer)` is called after every frame; the time
/// spent inside it (e.g. measuring error) is excluded from the render time it and the outcome
/// report.
pub fn render(
    engine: &Engine,
    chain: &mut Chain,
    fb: &mut Framebuffer,
    threads: usize,
    limits: RenderLimits,
    mut on_frame: impl FnMut(u32, f64, &Framebuffer),
) -> Result<RenderOutcome, ChainError> {
    render_resumable(
        engine,
        chain,
        fb,
        threads,
        limits,
        RenderStart {
            aovs: chain.declared_aovs().into_iter().map(|(r, _)| r).collect(),
            ..RenderStart::default()
        },
        |b| on_frame(b.progress.frames, b.seconds, b.framebuffer),
    )
}

/// [`render`] from a checkpoint's state and with a stage watchdog; `on_frame` sees the whole
/// state at every frame boundary.
pub fn render_resumable(
    engine: &Engine,
    chain: &mut Chain,
    fb: &mut Framebuffer,
    threads: usize,
    limits: RenderLimits,
    start_at: RenderStart<'_>,
    mut on_frame: impl FnMut(&FrameBoundary<'_>),
) -> Result<RenderOutcome, ChainError> {
    let (width, height) = (fb.width(), fb.height());
    let own_buffers = SharedBuffers::default();
    let buffers = start_at.buffers.unwrap_or(&own_buffers);
    let mut progress = start_at.resume.cloned().unwrap_or_default();
    // The camera of the current epoch: the scene's, orbited once per camera change, exactly
    // as the uninterrupted render moved it.
    let mut camera_desc = engine.scene.camera;
    for _ in 0..progress.epoch {
        camera_desc = orbit(&camera_desc, 10.0);
    }
    let mut camera = camera_desc
        .info(width, height)
        .map_err(|e| ChainError::Invalid(e.to_string()))?;
    engine.set_headlight_position(camera_desc.position);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| ChainError::Invalid(format!("--threads {threads}: {e}")))?;
    let services = HostServices::new(engine, buffers);
    let watchdog = match start_at.stage_timeout {
        Some(t) => Some(
            Watchdog::start(
                t,
                threads,
                [chain.raygen.name(), chain.trace.name(), chain.shade.name()].map(str::to_string),
            )
            .map_err(ChainError::Invalid)?,
        ),
        None => None,
    };
    let watch: Option<&Watch> = watchdog.as_ref().map(|w| &*w.watch);
    let tiles_x = width.div_ceil(TILE_SIZE);
    let tiles_y = height.div_ceil(TILE_SIZE);
    let tile_count = tiles_x * tiles_y;
    // The engine's counter is cumulative over the process; a frame adds its difference.
    let mut secondary_mark = engine.secondary_rays();
    let mut outcome = RenderOutcome::default();
    let start = Instant::now();
    // Time spent in `on_frame`, excluded from the render time.
    let mut paused = 0.0f64;
    let elapsed = |paused: f64| start.elapsed().as_secs_f64() - paused;

    let mut epoch = progress.epoch;
    let mut frame = progress.epoch_frames;
    // A resumed --until-converged render that had converged is done.
    let done_already = limits.until_converged && progress.converged;
    for total in progress.frames..limits.frames {
        if done_already {
            break;
        }
        if limits.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
            outcome.interrupted = true;
            break;
        }
        if limits.time_limit.is_some_and(|t| elapsed(paused) >= t)
            || limits.ray_limit.is_some_and(|r| progress.rays_primary >= r)
        {
            break;
        }
        if limits.camera_change_at == Some(total) && total > 0 {
            // A new epoch: every piece of render state starts over (thesis 5).
            camera_desc = orbit(&camera_desc, 10.0);
            camera = camera_desc
                .info(width, height)
                .map_err(|e| ChainError::Invalid(e.to_string()))?;
            engine.set_headlight_position(camera_desc.position);
            fb.clear();
            buffers.clear();
            epoch += 1;
            frame = 0;
            progress.resets += 1;
            progress.converged = false;
        }
        let shared = fb.shared();
        if let Some(w) = watch {
            w.set_framebuffer(shared.raw());
        }
        let ctx = FrameContext {
            info: frame_info(engine, frame, epoch, width, height, camera),
            framebuffer: shared.view(),
            engine: services.handle(),
        };
        for (slot, kind) in [
            (&mut chain.raygen, StageKind::RayGeneration),
            (&mut chain.trace, StageKind::Trace),
            (&mut chain.shade, StageKind::Shade),
        ] {
            if let Err(e) = slot.stage.begin_frame(&ctx).into_result() {
                outcome.error = Some(format!(
                    "{} ({}) begin_frame of frame {frame}: {e}",
                    slot.name(),
                    kind.cli_name()
                ));
                break;
            }
        }
        if outcome.error.is_some() {
            break;
        }

        services
            .in_tiles
            .store(true, std::sync::atomic::Ordering::Release);
        let primary = AtomicU64::new(0);
        let nan = AtomicU64::new(0);
        let failure: Mutex<Option<TileFailure>> = Mutex::new(None);
        let chain_ref = &*chain;
        let run_tile = |tile: &mut Tile, index: u32| -> Result<(), ()> {
            let tx = index % tiles_x;
            let ty = index / tiles_x;
            tile.index = index;
            tile.x0 = tx * TILE_SIZE;
            tile.y0 = ty * TILE_SIZE;
            tile.width = (width - tile.x0).min(TILE_SIZE);
            tile.height = (height - tile.y0).min(TILE_SIZE);
            for p in 0..PACKS_PER_TILE {
                tile.rays[p] = tessera_sdk::abi::RayPack::NULL;
                tile.hits[p].valid = 0;
                tile.samples[p].has_sample = 0;
            }
            let worker = rayon::current_thread_index().unwrap_or(0);
            if watch.is_some_and(|w| w.aborted()) {
                return Err(());
            }
            CURRENT_TILE.with(|t| t.set(Some((index, tile.x0, tile.y0))));
            for (slot, kind) in [
                (&chain_ref.raygen, StageKind::RayGeneration),
                (&chain_ref.trace, StageKind::Trace),
                (&chain_ref.shade, StageKind::Shade),
            ] {
                if let Some(w) = watch {
                    w.enter(worker, index, (tile.x0, tile.y0), frame, Some(kind));
                }
                let result = slot.stage.process_tile(&ctx, tile).into_result();
                if let Err(e) = result {
                    let mut f = failure.lock();
                    if f.is_none() {
                        *f = Some(TileFailure {
                            message: format!(
                                "{} ({}) failed on tile {index} (pixels {},{}) in frame {frame}: {e}",
                                slot.name(),
                                kind.cli_name(),
                                tile.x0,
                                tile.y0
                            ),
                        });
                    }
                    if let Some(w) = watch {
                        w.leave(worker);
                    }
                    CURRENT_TILE.with(|t| t.set(None));
                    return Err(());
                }
                if kind == StageKind::RayGeneration {
                    let live: u32 = (0..PACKS_PER_TILE)
                        .map(|p| (tile.rays[p].live_mask() & tile.inside_mask(p)).count_ones())
                        .sum();
                    primary.fetch_add(u64::from(live), Ordering::Relaxed);
                }
            }
            CURRENT_TILE.with(|t| t.set(None));
            if let Some(w) = watch {
                // Declared a merge before looking at the abort flag, so the watchdog waits
                // for it or the merge is skipped (see the watchdog's docs).
                w.enter(worker, index, (tile.x0, tile.y0), frame, None);
                if w.aborted() {
                    w.leave(worker);
                    return Err(());
                }
            }
            // SAFETY: each tile index is processed by exactly one thread in this frame.
            let counts = unsafe { shared.merge_tile(tile) };
            nan.fetch_add(counts.non_finite, Ordering::Relaxed);
            if let Some(w) = watch {
                w.leave(worker);
            }
            Ok(())
        };
        let _ = pool.install(|| {
            (0..tile_count)
                .into_par_iter()
                // One job per tile: rayon's default splitting makes about two chunks per
                // thread, and a chunk holding the expensive middle of the image leaves the
                // other thread idle at the frame's barrier.
                .with_max_len(1)
                .try_for_each(|index| with_scratch_tile(|tile| run_tile(tile, index)))
        });
        if watch.is_some_and(|w| w.aborted()) {
            // The watchdog fired and ends the process; this frame is incomplete, so no
            // further frame may start and no output may be written from here.
            loop {
                std::thread::park();
            }
        }
        services
            .in_tiles
            .store(false, std::sync::atomic::Ordering::Release);

        let frame_primary = primary.load(Ordering::Relaxed);
        progress.rays_primary += frame_primary;
        progress.nan_samples += nan.load(Ordering::Relaxed);
        if let Some(f) = failure.into_inner() {
            outcome.error = Some(f.message);
            break;
        }
        if let Some(fault) = services.fault.lock().take() {
            outcome.error = Some(format!("frame {frame}: {fault}"));
            break;
        }
        for (slot, kind) in [
            (&mut chain.raygen, StageKind::RayGeneration),
            (&mut chain.trace, StageKind::Trace),
            (&mut chain.shade, StageKind::Shade),
        ] {
            if let Err(e) = slot.stage.end_frame(&ctx).into_result() {
                outcome.error = Some(format!(
                    "{} ({}) end_frame of frame {frame}: {e}",
                    slot.name(),
                    kind.cli_name()
                ));
                break;
            }
        }
        frame += 1;
        progress.frames = total + 1;
        progress.epoch = epoch;
        progress.epoch_frames = frame;
        progress.active_pixels.push(frame_primary);
        let secondary_now = engine.secondary_rays();
        progress.rays_secondary += secondary_now - secondary_mark;
        secondary_mark = secondary_now;
        if frame_primary == 0 {
            progress.converged = true;
        }
        if let Some(w) = watch {
            w.frame_done(progress.frames);
        }
        let before = Instant::now();
        on_frame(&FrameBoundary {
            progress: &progress,
            seconds: elapsed(paused),
            framebuffer: fb,
            buffers,
            failed: outcome.error.is_some(),
        });
        paused += before.elapsed().as_secs_f64();
        if outcome.error.is_some() {
            break;
        }
        if frame_primary == 0 && limits.until_converged {
            break;
        }
    }
    if let Some(w) = watchdog {
        w.stop();
    }
    outcome.seconds = elapsed(paused);
    // The AOVs describe the state after the last completed frame of the current epoch.
    if !start_at.aovs.is_empty() && outcome.error.is_none() && progress.epoch_frames > 0 {
        let shared = fb.shared();
        let ctx = FrameContext {
            info: frame_info(
                engine,
                progress.epoch_frames - 1,
                epoch,
                width,
                height,
                camera,
            ),
            framebuffer: shared.view(),
            engine: services.handle(),
        };
        match chain.collect_aovs(&ctx, &start_at.aovs) {
            Ok(images) => outcome.aovs = images,
            Err(e) => outcome.error = Some(e),
        }
    }
    outcome.frames = progress.frames;
    outcome.epoch_frames = progress.epoch_frames;
    outcome.rays_primary = progress.rays_primary;
    outcome.rays_total = progress.rays_primary + progress.rays_secondary;
    outcome.nan_samples = progress.nan_samples;
    outcome.resets = progress.resets;
    outcome.converged = progress.converged;
    outcome.active_pixels = progress.active_pixels.clone();
    outcome.shared_buffer_bytes = buffers.total_bytes();
    outcome.progress = progress;
    Ok(outcome)
}
