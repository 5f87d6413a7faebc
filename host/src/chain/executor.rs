//! Provides the executor: runs frames of a chain over the tile thread pool until a limit is
//! reached, and reports what the render did.
//!
//! One frame: `begin_frame` of each stage on one thread; then, in parallel over tiles,
//! RayGeneration -> Trace -> Shade -> merge into the framebuffer; a barrier; `end_frame`.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use tessera_sdk::abi::{CameraInfo, FrameContext, FrameInfo, PluginError};

use super::services::{HostServices, SharedBuffers};
use super::tiles::{TileCosts, TileGrid, TileRun};
use super::watchdog::{StageTimeout, Watch, Watchdog};
use super::{Chain, ChainError};
use crate::engine::Engine;
use crate::film::Framebuffer;
use crate::scene::CameraDesc;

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
    pub stop: Option<&'static AtomicBool>,
    /// Stop with an error naming the Shade once more than this many non-finite samples were
    /// refused (`--max-nonfinite`); `None`: half a frame's pixels, so a stage whose every
    /// sample is NaN stops after its first frame while a rare NaN of a sound one does not.
    pub max_nonfinite: Option<u64>,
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
            max_nonfinite: None,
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
    /// Tiles of the frame that failed which merged into the framebuffer before it stopped: the
    /// image then holds `frames` complete frames plus these tiles of the next one.
    pub partial_tiles: u32,
    /// Tiles a frame renders (every tile, or those of `RenderStart::tiles`).
    pub frame_tiles: u32,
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
    /// Problems a user must see that did not stop the render, one line each naming the stage
    /// (a Shade that set no sample in a frame that shot rays).
    pub warnings: Vec<String>,
}

impl RenderOutcome {
    /// What the image of this outcome holds, for messages: "image of the 3 completed frames",
    /// or, after a failure inside a frame, "image of the 1 completed frame plus 14 of 16 tiles
    /// of frame 1". The EXR's `samples` channel has each pixel's count either way.
    pub fn image_contents(&self) -> String {
        image_contents(
            self.frames,
            self.partial_tiles,
            self.frame_tiles,
            self.epoch_frames,
        )
    }
}

/// [`RenderOutcome::image_contents`] of `frames` complete frames plus `partial` of `tiles`
/// tiles of the epoch's frame `frame` (the one that did not complete).
pub fn image_contents(frames: u32, partial: u32, tiles: u32, frame: u32) -> String {
    let plural = if frames == 1 { "" } else { "s" };
    let whole = format!("image of the {frames} completed frame{plural}");
    if partial == 0 {
        return whole;
    }
    format!("{whole} plus {partial} of {tiles} tiles of frame {frame}")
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
    pub aovs: Vec<super::aovs::AovRequest>,
    /// The camera of the current epoch, when not the scene's orbited once per epoch (the live
    /// viewer's user-driven camera).
    pub camera: Option<CameraDesc>,
    /// Render only these tiles (indices of the image's [`TileGrid`]; `render --region`); every
    /// tile when `None`. The others keep no samples and their stage state stays as it began.
    pub tiles: Option<Vec<u32>>,
    /// Stop after the current frame when this is set (a [`super::Renderer`]'s cancel flag),
    /// as [`RenderLimits::stop`] does.
    pub cancel: Option<&'a AtomicBool>,
}

/// The [`FrameInfo`] of frame `frame` (frames completed in epoch `epoch`) of an image of
/// `width` x `height` seen by `camera`.
pub fn frame_info(
    engine: &Engine,
    frame: u32,
    epoch: u32,
    width: u32,
    height: u32,
    camera: CameraInfo,
) -> FrameInfo {
    let grid = TileGrid::new(width, height);
    FrameInfo {
        frame,
        epoch,
        seed: engine.settings.seed,
        width,
        height,
        tiles_x: grid.tiles_x,
        tiles_y: grid.tiles_y,
        light_count: engine.light_count(),
        light: engine.light_for_frame(frame),
        camera,
    }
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

/// The camera of an epoch, aimed and with the headlight moved to it.
fn aim(
    engine: &Engine,
    desc: &CameraDesc,
    width: u32,
    height: u32,
) -> Result<CameraInfo, ChainError> {
    let camera = desc
        .info(width, height)
        .map_err(|e| ChainError::Invalid(e.to_string()))?;
    if desc.sensor.is_some() {
        desc.check_far_clip(engine.scene.bounds())
            .map_err(|e| ChainError::Invalid(e.to_string()))?;
    }
    engine.set_headlight_position(desc.position);
    Ok(camera)
}

/// Calls `begin_frame` or `end_frame` (`phase`) of each stage in chain order; the message of
/// the first failure names the stage and the frame.
fn each_stage(
    chain: &mut Chain,
    phase: &str,
    frame: u32,
    mut call: impl FnMut(&mut tessera_sdk::abi::StageBox) -> Result<(), PluginError>,
) -> Result<(), String> {
    for (slot, kind) in chain.slots_mut() {
        call(&mut slot.stage).map_err(|e| {
            format!(
                "{} ({}) {phase} of frame {frame}: {e}",
                slot.name(),
                kind.cli_name()
            )
        })?;
    }
    Ok(())
}

impl Progress {
    /// Counts a completed frame: `frames` over all epochs, `epoch_frames` in epoch `epoch`,
    /// with `primary` live primary rays (none: converged).
    fn frame_done(&mut self, frames: u32, epoch: u32, epoch_frames: u32, primary: u64) {
        self.frames = frames;
        self.epoch = epoch;
        self.epoch_frames = epoch_frames;
        self.active_pixels.push(primary);
        if primary == 0 {
            self.converged = true;
        }
    }
}

/// Whether a limit stops the render before its next frame, `seconds` into it: `Some(true)`
/// for the stop flag (an interruption), `Some(false)` for the time or ray limit.
fn limit_reached(limits: &RenderLimits, progress: &Progress, seconds: f64) -> Option<bool> {
    if limits.stop.is_some_and(|s| s.load(Ordering::Relaxed)) {
        return Some(true);
    }
    let out_of_time = limits.time_limit.is_some_and(|t| seconds >= t);
    let out_of_rays = limits.ray_limit.is_some_and(|r| progress.rays_primary >= r);
    (out_of_time || out_of_rays).then_some(false)
}

/// The stage watchdog of a render, if a timeout is set.
fn start_watchdog(
    timeout: Option<StageTimeout>,
    threads: usize,
    chain: &Chain,
) -> Result<Option<Watchdog>, ChainError> {
    let Some(t) = timeout else {
        return Ok(None);
    };
    let names = [chain.raygen.name(), chain.trace.name(), chain.shade.name()].map(str::to_string);
    Watchdog::start(t, threads, names)
        .map(Some)
        .map_err(ChainError::Invalid)
}

/// What one frame's tiles did.
struct FrameTiles {
    /// Live primary rays.
    primary: u64,
    /// Non-finite samples refused.
    nan: u64,
    /// Samples the stages set (merged or refused).
    samples: u64,
    /// Tiles merged.
    merged: u32,
    /// The message of what stopped the frame, if anything did.
    failure: Option<String>,
}

/// Runs the tiles of one frame on `pool`. If the watchdog fired, this thread parks for good:
/// the watchdog ends the process, and an incomplete frame must not be followed by another
/// frame or an output.
fn run_frame_tiles(
    pool: &rayon::ThreadPool,
    grid: TileGrid,
    costs: &TileCosts,
    only: Option<&[u32]>,
    services: &HostServices<'_>,
    run: TileRun<'_>,
) -> FrameTiles {
    services.in_tiles.store(true, Ordering::Release);
    let _ = grid.run_by_cost(pool, only, costs, |tile| run.run(tile));
    if run.watch.is_some_and(|w| w.aborted()) {
        loop {
            std::thread::park();
        }
    }
    services.in_tiles.store(false, Ordering::Release);
    // A stage failure first; else a fault inside an engine service called by a stage.
    let failure = run.failure.into_inner().or_else(|| {
        let fault = services.fault.lock().take();
        fault.map(|f| format!("frame {}: {f}", run.frame))
    });
    FrameTiles {
        primary: run.primary.load(Ordering::Relaxed),
        nan: run.nan.load(Ordering::Relaxed),
        samples: run.samples.load(Ordering::Relaxed),
        merged: run.merged.load(Ordering::Relaxed),
        failure,
    }
}

/// [`render`] from a checkpoint's state and with a stage watchdog; `on_frame` sees the whole
/// state at every frame boundary.
/// It builds a tile pool and forgets the tiles' costs when it returns; a caller that renders
/// in steps keeps both in a [`super::Renderer`].
pub fn render_resumable(
    engine: &Engine,
    chain: &mut Chain,
    fb: &mut Framebuffer,
    threads: usize,
    limits: RenderLimits,
    start_at: RenderStart<'_>,
    on_frame: impl FnMut(&FrameBoundary<'_>),
) -> Result<RenderOutcome, ChainError> {
    let pool = tile_pool(threads)?;
    let costs = TileCosts::new(&TileGrid::new(fb.width(), fb.height()));
    let pool = Pool {
        pool: &pool,
        costs: &costs,
    };
    run_frames(engine, chain, fb, pool, limits, start_at, on_frame)
}

/// The tile thread pool of `threads` workers.
pub fn tile_pool(threads: usize) -> Result<rayon::ThreadPool, ChainError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| ChainError::Invalid(format!("--threads {threads}: {e}")))
}

/// The workers a render runs on and what its tiles cost last time.
#[derive(Clone, Copy)]
pub struct Pool<'a> {
    /// The tile thread pool.
    pub pool: &'a rayon::ThreadPool,
    /// The tiles' costs of the last frame, for the costliest-first order.
    pub costs: &'a TileCosts,
}

/// The frame loop of [`render_resumable`] on a given pool and tile costs.
pub fn run_frames(
    engine: &Engine,
    chain: &mut Chain,
    fb: &mut Framebuffer,
    workers: Pool<'_>,
    limits: RenderLimits,
    start_at: RenderStart<'_>,
    mut on_frame: impl FnMut(&FrameBoundary<'_>),
) -> Result<RenderOutcome, ChainError> {
    let (width, height) = (fb.width(), fb.height());
    let grid = TileGrid::new(width, height);
    let (pool, costs) = (workers.pool, workers.costs);
    let threads = pool.current_num_threads();
    let own_buffers = SharedBuffers::default();
    let buffers = start_at.buffers.unwrap_or(&own_buffers);
    let mut progress = start_at.resume.cloned().unwrap_or_default();
    // The camera of the current epoch: the scene's, orbited once per camera change, exactly
    // as the uninterrupted render moved it.
    let mut camera_desc = start_at
        .camera
        .unwrap_or_else(|| (0..progress.epoch).fold(engine.scene.camera, |c, _| c.orbit(10.0)));
    let mut camera = aim(engine, &camera_desc, width, height)?;
    let services = HostServices::new(engine, buffers);
    let watchdog = start_watchdog(start_at.stage_timeout, threads, chain)?;
    let watch: Option<&Watch> = watchdog.as_ref().map(|w| &*w.watch);
    // The engine's counter is cumulative over the process; a frame adds its difference.
    let mut secondary_mark = engine.secondary_rays();
    let mut outcome = RenderOutcome {
        frame_tiles: start_at
            .tiles
            .as_ref()
            .map_or(grid.count(), |t| t.len() as u32),
        ..RenderOutcome::default()
    };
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
        let cancelled = start_at.cancel.is_some_and(|c| c.load(Ordering::Relaxed));
        if let Some(interrupted) =
            limit_reached(&limits, &progress, elapsed(paused)).or(cancelled.then_some(true))
        {
            outcome.interrupted = interrupted;
            break;
        }
        if limits.camera_change_at == Some(total) && total > 0 {
            // A new epoch: every piece of render state starts over (thesis 5).
            camera_desc = camera_desc.orbit(10.0);
            camera = aim(engine, &camera_desc, width, height)?;
            fb.clear();
            buffers.clear();
            epoch += 1;
            frame = 0;
            progress.resets += 1;
            progress.converged = false;
        }
        let shared = fb.shared();
        if let Some(w) = watch {
            w.set_frame(shared.raw(), outcome.frame_tiles);
        }
        let ctx = FrameContext {
            info: frame_info(engine, frame, epoch, width, height, camera),
            framebuffer: shared.view(),
            engine: services.handle(),
        };
        if let Err(e) = each_stage(chain, "begin_frame", frame, |s| {
            s.begin_frame(&ctx).into_result()
        }) {
            outcome.error = Some(e);
            break;
        }

        let run = TileRun::new(&ctx, chain, &shared, watch, frame);
        let tiles = run_frame_tiles(pool, grid, costs, start_at.tiles.as_deref(), &services, run);
        progress.rays_primary += tiles.primary;
        progress.nan_samples += tiles.nan;
        if tiles.failure.is_some() {
            outcome.error = tiles.failure;
            outcome.partial_tiles = tiles.merged;
            break;
        }
        if tiles.primary > 0 && tiles.samples == 0 && outcome.warnings.is_empty() {
            outcome.warnings.push(format!(
                "{} (shade) set no sample in frame {frame}, which shot {} primary rays: the \
                 image stays black (a Shade must call `sample.set` for every lane it shades)",
                chain.shade.name(),
                tiles.primary
            ));
        }
        let max_nonfinite = limits
            .max_nonfinite
            .unwrap_or(u64::from(width) * u64::from(height) / 2);
        if progress.nan_samples > max_nonfinite {
            outcome.error = Some(format!(
                "{} (shade) produced {} non-finite samples by frame {frame}, more than \
                 --max-nonfinite {max_nonfinite}: the stage's samples are NaN or infinite",
                chain.shade.name(),
                progress.nan_samples
            ));
        }
        if let Err(e) = each_stage(chain, "end_frame", frame, |s| {
            s.end_frame(&ctx).into_result()
        }) {
            outcome.error = Some(e);
        }
        frame += 1;
        let secondary_now = engine.secondary_rays();
        progress.frame_done(total + 1, epoch, frame, tiles.primary);
        progress.rays_secondary += secondary_now - secondary_mark;
        secondary_mark = secondary_now;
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
        if tiles.primary == 0 && limits.until_converged {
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
    Ok(finish(outcome, progress, buffers))
}

/// The outcome of a render that ended with `progress`, its counters copied out.
fn finish(
    mut outcome: RenderOutcome,
    progress: Progress,
    buffers: &SharedBuffers,
) -> RenderOutcome {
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
    outcome
}
