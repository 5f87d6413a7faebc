//! Provides [`Renderer`]: one chain rendering one image in steps, owning what lives across
//! steps — the framebuffer, the stages' shared buffers, the progress (frame counters and
//! epoch), the camera, the tile pool and the tiles' costs, so every step's frames start with
//! the tiles that cost most in the frame before (docs/architecture.md, "The frame").
//!
//! A step of n frames is exactly n more frames of one uninterrupted render: `step(a)` then
//! `step(b)` gives the image of a render of a + b frames, bit for bit. A camera change starts a
//! new epoch (framebuffer, shared buffers and frame count start over, thesis 5). Mitsuba 3's
//! integrator is the model (`render`, `cancel`, `should_stop`).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use std::path::Path;

use super::aovs::AovRequest;
use super::checkpoint::{self, Checkpoint, CheckpointError};
use super::executor::{run_frames, tile_pool, FrameBoundary, Pool, Progress};
use super::services::SharedBuffers;
use super::tiles::{TileCosts, TileGrid};
use super::watchdog::StageTimeout;
use super::{Chain, ChainError, RenderLimits, RenderOutcome, RenderStart};
use crate::engine::Engine;
use crate::film::aov::AovImage;
use crate::film::Framebuffer;
use crate::scene::CameraDesc;

/// What a [`Renderer::run`] watches and fills besides its limits.
#[derive(Default)]
pub struct RunOptions {
    /// Report a `process_tile` call that takes longer than this (`--stage-timeout`).
    pub stage_timeout: Option<StageTimeout>,
    /// Render only these tiles (`render --region`); every tile when `None`.
    pub tiles: Option<Vec<u32>>,
    /// AOVs to have the stages fill after the last frame.
    pub aovs: Vec<AovRequest>,
}

/// One chain rendering one image in steps (see the module docs).
pub struct Renderer {
    engine: Arc<Engine>,
    chain: Chain,
    fb: Framebuffer,
    buffers: SharedBuffers,
    progress: Progress,
    camera: CameraDesc,
    pool: Arc<rayon::ThreadPool>,
    costs: TileCosts,
    cancel: Arc<AtomicBool>,
    aovs: Vec<AovImage>,
}

impl Renderer {
    /// A renderer of `chain` over `engine` at `width` x `height`, at the scene's camera, on a
    /// pool of `threads` workers.
    pub fn new(
        engine: Arc<Engine>,
        chain: Chain,
        (width, height): (u32, u32),
        threads: usize,
    ) -> Result<Renderer, ChainError> {
        let pool = Arc::new(tile_pool(threads)?);
        Ok(Renderer::on_pool(engine, chain, (width, height), pool))
    }

    /// [`Renderer::new`] on a pool shared with other renderers (the viewer's A and B).
    pub fn on_pool(
        engine: Arc<Engine>,
        chain: Chain,
        (width, height): (u32, u32),
        pool: Arc<rayon::ThreadPool>,
    ) -> Renderer {
        let camera = engine.scene.camera;
        Renderer {
            engine,
            chain,
            fb: Framebuffer::new(width, height),
            buffers: SharedBuffers::default(),
            progress: Progress::default(),
            camera,
            pool,
            costs: TileCosts::new(&TileGrid::new(width, height)),
            cancel: Arc::new(AtomicBool::new(false)),
            aovs: Vec::new(),
        }
    }

    /// Renders `frames` more frames (0: none; the AOVs `aovs` are filled either way), calling
    /// `on_frame` at every frame boundary. Stops early, after the current frame, when
    /// [`Renderer::cancel_flag`] is set (the outcome says `interrupted`), or when a frame shot
    /// no pixel and `until_converged` is set.
    pub fn step(
        &mut self,
        frames: u32,
        until_converged: bool,
        aovs: &[AovRequest],
        on_frame: impl FnMut(&FrameBoundary<'_>),
    ) -> Result<RenderOutcome, ChainError> {
        let limits = RenderLimits {
            until_converged,
            ..RenderLimits::frames(self.progress.frames.saturating_add(frames))
        };
        let options = RunOptions {
            aovs: aovs.to_vec(),
            ..RunOptions::default()
        };
        self.run(limits, options, on_frame)
    }

    /// Renders until `limits` stop it (`limits.frames` counts over the whole render, the
    /// frames so far included), with a stage watchdog and a tile subset when `options` say,
    /// calling `on_frame` at every frame boundary; [`Renderer::step`] is this for n more
    /// frames. A camera change of `limits.camera_change_at` moves this renderer's camera.
    pub fn run(
        &mut self,
        limits: RenderLimits,
        options: RunOptions,
        on_frame: impl FnMut(&FrameBoundary<'_>),
    ) -> Result<RenderOutcome, ChainError> {
        self.cancel.store(false, Ordering::Relaxed);
        let start = RenderStart {
            resume: Some(&self.progress),
            buffers: Some(&self.buffers),
            stage_timeout: options.stage_timeout,
            aovs: options.aovs,
            camera: Some(self.camera),
            tiles: options.tiles,
            cancel: Some(&self.cancel),
        };
        let workers = Pool {
            pool: &self.pool,
            costs: &self.costs,
        };
        let epoch = self.progress.epoch;
        let outcome = run_frames(
            &self.engine,
            &mut self.chain,
            &mut self.fb,
            workers,
            limits,
            start,
            on_frame,
        )?;
        self.progress = outcome.progress.clone();
        // `--camera-change-at` orbits the camera once per new epoch, as the executor did.
        for _ in epoch..self.progress.epoch {
            self.camera = self.camera.orbit(10.0);
        }
        self.aovs.clone_from(&outcome.aovs);
        Ok(outcome)
    }

    /// Numbers the frames from `progress` on: a part of a split render that starts at frame A
    /// renders frames A.. with the random numbers of those frames. The framebuffer stays as it
    /// is (a part starts empty).
    pub fn start_at(&mut self, progress: Progress) {
        self.camera = (0..progress.epoch).fold(self.engine.scene.camera, |c, _| c.orbit(10.0));
        self.progress = progress;
    }

    /// Moves the camera: a new epoch, with a clear framebuffer and shared buffers (all pixels
    /// active, K = 0, state 0), as `render --camera-change-at` does.
    pub fn set_camera(&mut self, camera: CameraDesc) {
        self.fb.clear();
        self.buffers.clear();
        self.aovs.clear();
        self.progress = Progress {
            epoch: self.progress.epoch + 1,
            ..Progress::default()
        };
        self.camera = camera;
    }

    /// Replaces the chain (new parameters, another preset) and starts a new epoch at the same
    /// camera: the old chain's state does not describe the new one's image.
    pub fn set_chain(&mut self, chain: Chain) {
        self.chain = chain;
        let camera = self.camera;
        self.set_camera(camera);
    }

    /// A flag that, set from any thread, stops the render after the current frame.
    pub fn cancel_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.cancel)
    }

    /// The image so far.
    pub fn framebuffer(&self) -> &Framebuffer {
        &self.fb
    }

    /// The framebuffer, keeping nothing else (the A/B report keeps a run's image).
    pub fn into_framebuffer(self) -> Framebuffer {
        self.fb
    }

    /// The counters so far.
    pub fn progress(&self) -> &Progress {
        &self.progress
    }

    /// The camera of the current epoch.
    pub fn camera(&self) -> CameraDesc {
        self.camera
    }

    /// The chain.
    pub fn chain(&self) -> &Chain {
        &self.chain
    }

    /// The stages' shared buffers (what a checkpoint stores beside the framebuffer).
    pub fn buffers(&self) -> &SharedBuffers {
        &self.buffers
    }

    /// The AOVs the last step filled.
    pub fn aovs(&self) -> &[AovImage] {
        &self.aovs
    }

    /// The engine.
    pub fn engine(&self) -> &Engine {
        &self.engine
    }

    /// Writes a checkpoint of the render at this frame boundary to `path` (as film/write.rs
    /// writes every file), with `identity` (what names the render, so another render's
    /// checkpoint is refused) and `settings` (what recreates it): `cli/resume.rs` makes both.
    /// Returns its size in bytes.
    pub fn write_checkpoint(
        &self,
        path: &Path,
        identity: &[(String, String)],
        settings: &[(String, String)],
    ) -> Result<u64, CheckpointError> {
        self.buffers.with_all(|views| {
            checkpoint::write(
                path,
                identity,
                settings,
                &self.progress,
                checkpoint::Pixels::of(&self.fb),
                views,
            )
        })
    }

    /// Continues the render `saved` holds: its framebuffer, the stages' shared buffers and the
    /// progress, at the camera of its epoch (the scene's, orbited once per camera change, as
    /// `--camera-change-at` moved it). The caller has checked its identity against this
    /// render's. The next step is then bit-identical to the uninterrupted render's.
    pub fn resume(&mut self, saved: Checkpoint) -> Result<(), String> {
        let (width, height) = (self.fb.width(), self.fb.height());
        if (saved.width, saved.height) != (width, height) {
            return Err(format!(
                "the checkpoint is {}x{}, the render {width}x{height}",
                saved.width, saved.height
            ));
        }
        self.buffers.clear();
        for v in saved.buffer_views() {
            self.buffers.restore(&v)?;
        }
        self.fb = Framebuffer::from_sums(width, height, saved.sums, saved.counts)
            .ok_or_else(|| format!("the framebuffer is not {width}x{height} (corrupted)"))?;
        self.camera =
            (0..saved.progress.epoch).fold(self.engine.scene.camera, |c, _| c.orbit(10.0));
        self.progress = saved.progress;
        self.aovs.clear();
        Ok(())
    }

    /// The tiles' costs of the last frame.
    pub fn tile_costs(&self) -> &TileCosts {
        &self.costs
    }
}
