//! Provides the viewer's render side: one or two chains (A and B) rendering frame by frame
//! through the chain executor on a background thread, with their own framebuffers and shared
//! buffers, reset (a new epoch: framebuffer, shared buffers, frame count) by camera moves,
//! parameter changes and chain switches, and publishing what is to be shown after every frame.
//!
//! Each side is a [`Renderer`] stepped one frame at a time, so the viewer runs exactly
//! `render`'s frame loop (a saved image after frame f equals `render --frames f` for the same
//! camera), on one tile pool shared by both sides, each with its own tiles' costs: a frame
//! starts with the tiles that cost most in the side's last frame.

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use serde_json::json;
use tessera_sdk::abi::AovMeaning;

use crate::chain::{self, Chain, ChainSpec, Registry, Renderer};
use crate::engine::Engine;
use crate::film::aov;
use crate::film::output::{self, srgb8};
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
    renderer: Renderer,
    mrays: f64,
}

/// Everything the render thread needs.
pub struct Session {
    /// The engine (scene and settings), shared by both sides.
    pub engine: Arc<Engine>,
    /// Where plugins are found.
    pub registry: Registry,
    /// The scene's `[render.set]` stage keys, under the command line's.
    pub scene_sets: Vec<(String, String)>,
    /// The tile pool both sides render on.
    pool: Arc<rayon::ThreadPool>,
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
        let pool = Arc::new(chain::executor::tile_pool(threads).map_err(|e| e.to_string())?);
        let mut s = Session {
            engine: Arc::new(engine),
            registry,
            scene_sets,
            pool,
            size,
            sides: Vec::new(),
        };
        for (spec, sets) in std::iter::once(a).chain(b) {
            let chain = s.build(&spec, &sets)?;
            let renderer =
                Renderer::on_pool(Arc::clone(&s.engine), chain, size, Arc::clone(&s.pool));
            s.sides.push(Side {
                spec,
                sets,
                renderer,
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
            let busy = self.sides.iter().any(|s| wants(s, until));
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
                    Command::Camera(cam) => {
                        for s in &mut self.sides {
                            s.renderer.set_camera(cam);
                        }
                    }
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
            for i in 0..self.sides.len() {
                if wants(&self.sides[i], until) {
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
        let side = &mut self.sides[i];
        let meaning = match display {
            Display::Mask => Some(AovMeaning::ACTIVE_MASK),
            Display::Diff => Some(AovMeaning::DIFFERENCE),
            _ => None,
        };
        let aovs: Vec<_> = meaning
            .and_then(|m| side.renderer.chain().aov_with_meaning(m))
            .into_iter()
            .collect();
        let before = side.renderer.progress().clone();
        let outcome = side
            .renderer
            .step(frames, false, &aovs, |_| {})
            .map_err(|e| e.to_string())?;
        if frames > 0 {
            let rays = outcome.rays_total - before.rays_primary - before.rays_secondary;
            side.mrays = rays as f64 / outcome.seconds.max(1e-9) / 1e6;
        }
        match outcome.error {
            Some(e) => Err(e),
            None => Ok(()),
        }
    }

    fn set(&mut self, key: String, value: String) -> Result<(), String> {
        let mut sets = self.sides[0].sets.clone();
        sets.retain(|(k, _)| *k != key);
        sets.push((key, value));
        let chain = self.build(&self.sides[0].spec, &sets)?;
        let side = &mut self.sides[0];
        side.sets = sets;
        side.renderer.set_chain(chain);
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
        side.renderer.set_chain(chain);
        Ok(())
    }

    /// Writes `view-a.exr`, `view-a.png`, `view-a.json` (and `-b`) into `dir`.
    fn save(&self, dir: &std::path::Path) -> Result<(), String> {
        for (side, tag) in self.sides.iter().zip(["a", "b"]) {
            let base = dir.join(format!("view-{tag}"));
            let (fb, camera) = (side.renderer.framebuffer(), side.renderer.camera());
            output::write_exr(&base.with_extension("exr"), fb).map_err(|e| e.to_string())?;
            output::write_png(&base.with_extension("png"), fb).map_err(|e| e.to_string())?;
            let s = status(side, self.size);
            let stats = json!({
                "frames": s.frames,
                "epoch": s.epoch,
                "spp": s.spp,
                "active_pixels": side.renderer.progress().active_pixels,
                "converged": s.converged,
                "chain": s.chain,
                "params": s.params,
                "seed": self.engine.settings.seed,
                "resolution": [self.size.0, self.size.1],
                "camera": {
                    "position": camera.position.to_array(),
                    "look_at": camera.look_at.to_array(),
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

/// Whether a side renders another frame: not converged, and below the `until` limit.
fn wants(side: &Side, until: Option<u32>) -> bool {
    let p = side.renderer.progress();
    !p.converged && until.is_none_or(|u| p.epoch_frames < u)
}

fn status(side: &Side, (w, h): (u32, u32)) -> Status {
    let pixels = f64::from(w) * f64::from(h);
    let (fb, progress, chain) = (
        side.renderer.framebuffer(),
        side.renderer.progress(),
        side.renderer.chain(),
    );
    let samples: u64 = fb.sample_counts().iter().map(|&s| u64::from(s)).sum();
    let params = chain
        .slots()
        .iter()
        .flat_map(|(s, _)| s.params.iter().map(|p| format!("{}={}", p.name, p.value)))
        .collect::<Vec<_>>()
        .join(" ");
    Status {
        chain: format!(
            "{}/{}/{}",
            chain.raygen.name(),
            chain.trace.name(),
            chain.shade.name()
        ),
        params,
        frames: progress.epoch_frames,
        epoch: progress.epoch,
        spp: samples as f64 / pixels,
        active: progress
            .active_pixels
            .last()
            .map_or(1.0, |&a| a as f64 / pixels),
        mrays: side.mrays,
        converged: progress.converged,
    }
}

fn to_0rgb(rgb: [f32; 3]) -> u32 {
    u32::from(srgb8(rgb[0])) << 16 | u32::from(srgb8(rgb[1])) << 8 | u32::from(srgb8(rgb[2]))
}

/// The side's image in display mode `display`, as 0RGB (a mode whose AOV the chain does not
/// declare shows the image).
fn pixels(side: &Side, display: Display) -> Vec<u32> {
    let fb = side.renderer.framebuffer();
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
        Display::Mask => match aov::active_mask(side.renderer.aovs()) {
            Some(m) => m.iter().map(|&a| if a { 0xffffff } else { 0 }).collect(),
            None => image(),
        },
        Display::Diff => match aov::find(side.renderer.aovs(), AovMeaning::DIFFERENCE) {
            Some(d) => (0..fb.colors().len())
                .map(|i| {
                    to_0rgb([0, 1, 2].map(|k| d.value(i, k.min(d.channels.len() - 1)) * 100.0))
                })
                .collect(),
            None => image(),
        },
    }
}
