//! Provides the viewer's render side: one or two chains (A and B) rendering frame by frame
//! through the chain executor on a background thread, with their own framebuffers and shared
//! buffers, reset (a new epoch: framebuffer, shared buffers, frame count) by camera moves,
//! parameter changes and chain switches, and publishing what is to be shown after every frame.
//!
//! A frame is one call of `chain::render_resumable` resumed from the side's own progress, so the
//! viewer runs exactly `render`'s frame loop: a saved image after frame f equals `render
//! --frames f` for the same camera.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::json;
use tessera_sdk::abi::AovMeaning;

use crate::chain::services::SharedBuffers;
use crate::chain::{self, Chain, ChainSpec, Progress, Registry, RenderLimits, RenderStart};
use crate::engine::Engine;
use crate::film::aov::{self, AovImage};
use crate::film::output::{self, srgb8};
use crate::film::Framebuffer;
use crate::scene::CameraDesc;

/// What the image of a side shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Display {
    /// The running mean colour (sRGB).
    Image,
    /// Samples per pixel, blue few to red most.
    Heatmap,
    /// The active mask of a stage that declares one (white = still shot).
    Mask,
    /// A stage's difference AOV x 100 (thesis Abb. 34).
    Diff,
}

/// A request from the window to the render thread.
#[derive(Debug, Clone)]
pub enum Command {
    /// The user moved the camera: both sides restart from it.
    Camera(CameraDesc),
    /// `--set KEY=VALUE` on side A's chain: rebuild it and restart.
    Set(String, String),
    /// Switch side A to the next preset chain and restart.
    NextChain,
    /// Render only while a side has fewer frames than this in its epoch (None: no limit); the
    /// number is echoed in [`Published::acked`] once every earlier command was carried out.
    Until(Option<u32>, u64),
    /// What the images show.
    Display(Display),
    /// Write EXR, PNG and stats of both sides into this directory.
    Save(PathBuf),
    /// Stop the thread.
    Quit,
}

/// The counters of a side, for the HUD and the test hook.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Status {
    /// The chain's stages, `raygen/trace/shade`.
    pub chain: String,
    /// Its parameters, `name=value` pairs.
    pub params: String,
    /// Frames completed in the current epoch.
    pub frames: u32,
    /// Render restarts so far.
    pub epoch: u32,
    /// Mean samples per pixel.
    pub spp: f64,
    /// Fraction of pixels shot in the last frame.
    pub active: f64,
    /// Rays (primary and secondary) per second of the last frame.
    pub mrays: f64,
    /// Whether the last frame shot no pixel.
    pub converged: bool,
}

/// The latest image of a side, converted for the window (0RGB), and its status.
#[derive(Debug, Clone, Default)]
pub struct Shown {
    /// 0RGB pixels, row-major.
    pub pixels: Vec<u32>,
    /// The counters.
    pub status: Status,
}

/// What the render thread publishes: side A, and side B when there is one.
#[derive(Debug, Default)]
pub struct Published {
    /// Side A.
    pub a: Shown,
    /// Side B.
    pub b: Option<Shown>,
    /// The last error (a stage failed, a save failed), shown in the HUD.
    pub error: Option<String>,
    /// Increments with every publication.
    pub generation: u64,
    /// The number of the last `Until` command carried out.
    pub acked: u64,
}

/// One chain with its render state.
struct Side {
    spec: ChainSpec,
    sets: Vec<(String, String)>,
    chain: Chain,
    fb: Framebuffer,
    buffers: SharedBuffers,
    progress: Progress,
    camera: CameraDesc,
    aovs: Vec<AovImage>,
    mrays: f64,
}

/// Everything the render thread needs.
pub struct Session {
    /// The engine (scene and settings), shared by both sides.
    pub engine: Engine,
    /// Where plugins are found.
    pub registry: Registry,
    /// The scene's `[render.set]` stage keys, under the command line's.
    pub scene_sets: Vec<(String, String)>,
    /// Worker threads of the tile pool.
    pub threads: usize,
    /// Image size.
    pub size: (u32, u32),
    sides: Vec<Side>,
}

/// The preset chains `NextChain` cycles through.
const PRESETS: &[&str] = ChainSpec::PRESETS;

impl Session {
    /// A session with side A (and side B when `b` is given), both at the scene's camera.
    pub fn new(
        engine: Engine,
        registry: Registry,
        scene_sets: Vec<(String, String)>,
        threads: usize,
        size: (u32, u32),
        a: (ChainSpec, Vec<(String, String)>),
        b: Option<(ChainSpec, Vec<(String, String)>)>,
    ) -> Result<Session, String> {
        let mut s = Session {
            engine,
            registry,
            scene_sets,
            threads,
            size,
            sides: Vec::new(),
        };
        let camera = s.engine.scene.camera;
        for (spec, sets) in std::iter::once(a).chain(b) {
            let chain = s.build(&spec, &sets)?;
            s.sides.push(Side {
                spec,
                sets,
                chain,
                fb: Framebuffer::new(size.0, size.1),
                buffers: SharedBuffers::default(),
                progress: Progress::default(),
                camera,
                aovs: Vec::new(),
                mrays: 0.0,
            });
        }
        Ok(s)
    }

    fn build(&self, spec: &ChainSpec, sets: &[(String, String)]) -> Result<Chain, String> {
        chain::build_chain_layered(
            &self.registry,
            spec,
            &[&self.scene_sets, sets],
            &crate::engine::keys::names(),
        )
            .map_err(|e| e.to_string())
    }

    /// Runs until `Quit` (or the window's end of `commands`), publishing into `out`.
    pub fn run(mut self, commands: Receiver<Command>, out: Arc<Mutex<Published>>) {
        let mut until: Option<u32> = None;
        let mut acked = 0u64;
        let mut display = Display::Image;
        self.publish(&out, display, None, acked);
        loop {
            // Take every pending command before the next frame.
            let mut cmds = Vec::new();
            while let Ok(c) = commands.try_recv() {
                cmds.push(c);
            }
            let busy = self.sides.iter().any(|s| {
                !s.progress.converged && until.is_none_or(|u| s.progress.epoch_frames < u)
            });
            if cmds.is_empty() && !busy {
                match commands.recv_timeout(Duration::from_millis(20)) {
                    Ok(c) => cmds.push(c),
                    Err(RecvTimeoutError::Timeout) => continue,
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            }
            let mut error = None;
            for c in cmds {
                match c {
                    Command::Quit => return,
                    Command::Camera(cam) => self.sides.iter_mut().for_each(|s| reset(s, cam)),
                    Command::Until(u, n) => {
                        until = u;
                        acked = n;
                    }
                    Command::Display(d) => {
                        display = d;
                        // A paused or converged side shows the new AOV at once.
                        for i in 0..self.sides.len() {
                            if let Err(e) = self.step(i, display, 0) {
                                error = Some(e);
                            }
                        }
                    }
                    Command::Set(k, v) => error = self.set(k, v).err(),
                    Command::NextChain => error = self.next_chain().err(),
                    Command::Save(dir) => error = self.save(&dir).err(),
                }
            }
            let wants = |s: &Side| {
                !s.progress.converged && until.is_none_or(|u| s.progress.epoch_frames < u)
            };
            for i in 0..self.sides.len() {
                if wants(&self.sides[i]) {
                    if let Err(e) = self.step(i, display, 1) {
                        error = Some(e);
                    }
                }
            }
            self.publish(&out, display, error, acked);
        }
    }

    /// `frames` more frames of side `i` (0: none, only the AOVs `display` needs).
    fn step(&mut self, i: usize, display: Display, frames: u32) -> Result<(), String> {
        let (engine, threads) = (&self.engine, self.threads);
        let side = &mut self.sides[i];
        let meaning = match display {
            Display::Mask => Some(AovMeaning::ACTIVE_MASK),
            Display::Diff => Some(AovMeaning::DIFFERENCE),
            _ => None,
        };
        let start = RenderStart {
            resume: Some(&side.progress),
            buffers: Some(&side.buffers),
            stage_timeout: None,
            aovs: meaning
                .and_then(|m| side.chain.aov_with_meaning(m))
                .into_iter()
                .collect(),
            camera: Some(side.camera),
            tiles: None,
        };
        let limits = RenderLimits::frames(side.progress.frames + frames);
        let outcome = chain::render_resumable(
            engine,
            &mut side.chain,
            &mut side.fb,
            threads,
            limits,
            start,
            |_| {},
        )
        .map_err(|e| e.to_string())?;
        if frames > 0 {
            let rays =
                outcome.rays_total - side.progress.rays_primary - side.progress.rays_secondary;
            side.mrays = rays as f64 / outcome.seconds.max(1e-9) / 1e6;
        }
        side.progress = outcome.progress.clone();
        side.aovs = outcome.aovs;
        match outcome.error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn set(&mut self, key: String, value: String) -> Result<(), String> {
        let side = &mut self.sides[0];
        let mut sets = side.sets.clone();
        sets.retain(|(k, _)| *k != key);
        sets.push((key, value));
        let chain = self.build(&self.sides[0].spec, &sets)?;
        let side = &mut self.sides[0];
        side.sets = sets;
        side.chain = chain;
        let cam = side.camera;
        reset(side, cam);
        Ok(())
    }

    fn next_chain(&mut self) -> Result<(), String> {
        let current = PRESETS
            .iter()
            .position(|p| ChainSpec::preset(p).as_ref() == Some(&self.sides[0].spec));
        let next = PRESETS[current.map_or(0, |i| (i + 1) % PRESETS.len())];
        let spec = ChainSpec::preset(next).expect("preset");
        // Stage keys of the old chain may not exist in the new one.
        let chain = self.build(&spec, &[])?;
        let side = &mut self.sides[0];
        side.spec = spec;
        side.sets.clear();
        side.chain = chain;
        let cam = side.camera;
        reset(side, cam);
        Ok(())
    }

    /// Writes `view-a.exr`, `view-a.png`, `view-a.json` (and `-b`) into `dir`.
    fn save(&self, dir: &std::path::Path) -> Result<(), String> {
        for (side, tag) in self.sides.iter().zip(["a", "b"]) {
            let base = dir.join(format!("view-{tag}"));
            output::write_exr(&base.with_extension("exr"), &side.fb).map_err(|e| e.to_string())?;
            output::write_png(&base.with_extension("png"), &side.fb).map_err(|e| e.to_string())?;
            let s = status(side, self.size);
            let stats = json!({
                "frames": s.frames,
                "epoch": s.epoch,
                "spp": s.spp,
                "active_pixels": side.progress.active_pixels,
                "converged": s.converged,
                "chain": s.chain,
                "params": s.params,
                "seed": self.engine.settings.seed,
                "resolution": [self.size.0, self.size.1],
                "camera": {
                    "position": side.camera.position.to_array(),
                    "look_at": side.camera.look_at.to_array(),
                },
            });
            let text = serde_json::to_string_pretty(&stats).map_err(|e| e.to_string())?;
            output::write_text(&base.with_extension("json"), &text).map_err(|e| e.to_string())?;
        }
        Ok(())
    }

    fn publish(&self, out: &Mutex<Published>, display: Display, error: Option<String>, acked: u64) {
        let shown: Vec<Shown> = self
            .sides
            .iter()
            .map(|s| Shown {
                pixels: pixels(s, display),
                status: status(s, self.size),
            })
            .collect();
        let mut it = shown.into_iter();
        let mut p = out.lock().unwrap_or_else(|e| e.into_inner());
        p.a = it.next().unwrap_or_default();
        p.b = it.next();
        if error.is_some() {
            p.error = error;
        }
        p.generation += 1;
        p.acked = acked;
    }
}

/// Restarts a side at `camera`: a new epoch with a clear framebuffer and shared buffers (all
/// pixels active, K = 0, state 0).
fn reset(side: &mut Side, camera: CameraDesc) {
    side.fb.clear();
    side.buffers.clear();
    side.aovs.clear();
    side.progress = Progress {
        epoch: side.progress.epoch + 1,
        ..Progress::default()
    };
    side.camera = camera;
}

fn status(side: &Side, (w, h): (u32, u32)) -> Status {
    let pixels = f64::from(w) * f64::from(h);
    let samples: u64 = side.fb.sample_counts().iter().map(|&s| u64::from(s)).sum();
    let params = side
        .chain
        .slots()
        .iter()
        .flat_map(|(s, _)| s.params.iter().map(|p| format!("{}={}", p.name, p.value)))
        .collect::<Vec<_>>()
        .join(" ");
    Status {
        chain: format!(
            "{}/{}/{}",
            side.chain.raygen.name(),
            side.chain.trace.name(),
            side.chain.shade.name()
        ),
        params,
        frames: side.progress.epoch_frames,
        epoch: side.progress.epoch,
        spp: samples as f64 / pixels,
        active: side
            .progress
            .active_pixels
            .last()
            .map_or(1.0, |&a| a as f64 / pixels),
        mrays: side.mrays,
        converged: side.progress.converged,
    }
}

fn to_0rgb(rgb: [f32; 3]) -> u32 {
    u32::from(srgb8(rgb[0])) << 16 | u32::from(srgb8(rgb[1])) << 8 | u32::from(srgb8(rgb[2]))
}

/// The side's image in display mode `display`, as 0RGB (a mode whose AOV the chain does not
/// declare shows the image).
fn pixels(side: &Side, display: Display) -> Vec<u32> {
    let fb = &side.fb;
    let image = || {
        fb.colors()
            .iter()
            .map(|c| to_0rgb([c[0], c[1], c[2]]))
            .collect()
    };
    match display {
        Display::Image => image(),
        Display::Heatmap => {
            let max = fb.sample_counts().iter().copied().max().unwrap_or(0).max(1) as f32;
            fb.sample_counts()
                .iter()
                .map(|&s| to_0rgb(aov::heat(s as f32 / max)))
                .collect()
        }
        Display::Mask => match aov::active_mask(&side.aovs) {
            Some(m) => m.iter().map(|&a| if a { 0xffffff } else { 0 }).collect(),
            None => image(),
        },
        Display::Diff => match aov::find(&side.aovs, AovMeaning::DIFFERENCE) {
            Some(d) => (0..fb.colors().len())
                .map(|i| {
                    to_0rgb([0, 1, 2].map(|k| d.value(i, k.min(d.channels.len() - 1)) * 100.0))
                })
                .collect(),
            None => image(),
        },
    }
}
