//! Provides `tessera render`: load a scene and a chain, run frames, write EXR/PNG/stats.

mod checks;
mod report;

use std::io::IsTerminal;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use tessera_sdk::abi::{AovMeaning, Capabilities};

use super::outputs::{self, on_hang, output_plan, write_outputs, Rescued, StatsContext};
use super::resume::{self, Checkpointer};
use super::{parse_resolution, parse_set, split, CliError, PluginDirs};
use crate::chain::aovs::AovRequest;
use crate::chain::services::SharedBuffers;
use crate::chain::watchdog::StageTimeout;
use crate::chain::{self, ChainSpec, FrameBoundary, RenderLimits};
use crate::chain::{JobOptions, RenderJob, Renderer, RunOptions};
use crate::engine::{Engine, EngineSettings};
use crate::film::Framebuffer;
use checks::{check_outputs, check_stopping, resolve, restore};
use report::{final_result, print_header, print_summary, progress_bar, stats_context};

/// Set by the SIGINT/SIGTERM handler.
static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Arguments of `tessera render`.
#[derive(clap::Args, Debug, Clone)]
pub struct RenderArgs {
    /// Built-in scene name or scene file (.obj). Defaults to the built-in `default` scene.
    #[arg(value_name = "SCENE", default_value = "default")]
    pub scene: String,
    /// Define a parameter of a Mitsuba scene (.xml): `$NAME` in the file reads VALUE,
    /// overriding its `<default>` (Mitsuba's own `-D`; repeatable).
    #[arg(short = 'D', value_name = "NAME=VALUE", value_parser = crate::cli::parse_set)]
    pub define: Vec<(String, String)>,
    /// The chain: a preset (stock, adaptive, variance), RAYGEN/TRACE/SHADE plugin names,
    /// raygen=LIB,trace=LIB,shade=LIB, or a chain file FILE.toml ([chain] raygen = ..).
    #[arg(long, value_name = "CHAIN", default_value = "stock")]
    pub chain: String,
    /// Replace the RayGeneration stage (library path or plugin name).
    #[arg(long, value_name = "LIB")]
    pub raygen: Option<String>,
    /// Replace the Trace stage (library path or plugin name).
    #[arg(long, value_name = "LIB")]
    pub trace: Option<String>,
    /// Replace the Shade stage (library path or plugin name).
    #[arg(long, value_name = "LIB")]
    pub shade: Option<String>,
    /// Number of frames (one sample per active pixel each). Defaults to the scene's.
    #[arg(
        long,
        value_name = "N",
        conflicts_with = "until_converged",
        value_parser = super::parse_frame_count,
        allow_negative_numbers = true
    )]
    pub frames: Option<u32>,
    /// Run until no pixel is active (adaptive chains); --frames-cap bounds it.
    #[arg(long)]
    pub until_converged: bool,
    /// Render until this noise level: the variance chain's `threshold` (a pixel stops once its
    /// estimated relative error is below N; `--set threshold=N`), with --until-converged
    /// unless --frames is given.
    #[arg(long, value_name = "N", allow_negative_numbers = true)]
    pub noise: Option<f64>,
    /// Upper bound on frames with --until-converged.
    #[arg(
        long,
        value_name = "N",
        default_value_t = 100_000,
        value_parser = super::parse_frames,
        allow_negative_numbers = true
    )]
    pub frames_cap: u32,
    /// Stop after this many seconds of rendering (checked between frames).
    #[arg(long, value_name = "SECS")]
    pub time_limit: Option<f64>,
    /// Worker threads (default: number of cores).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub threads: Option<u32>,
    /// Image size, e.g. 640x480. Defaults to the scene's.
    #[arg(long, value_name = "WxH", value_parser = parse_resolution)]
    pub resolution: Option<(u32, u32)>,
    /// Seed of every random number.
    #[arg(long, value_name = "N", default_value_t = 0)]
    pub seed: u64,
    /// Set a parameter: `stage.param=value`, `plugin-name.param=value`, `engine.max_depth=N`.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
    pub set: Vec<(String, String)>,
    /// EXR output (R, G, B, samples).
    #[arg(long, value_name = "FILE.exr")]
    pub out: Option<PathBuf>,
    /// PNG preview output (sRGB).
    #[arg(long, value_name = "FILE.png")]
    pub png: Option<PathBuf>,
    /// Stats JSON output.
    #[arg(long, value_name = "FILE.json")]
    pub stats: Option<PathBuf>,
    /// After this many frames move the camera (orbit 10 degrees) and restart the render; every
    /// adaptive buffer resets (all pixels active, K = 0, state 0).
    #[arg(long, value_name = "FRAME")]
    pub camera_change_at: Option<u32>,
    /// PNG of the adaptive active mask (white = still shot, black = converged).
    #[arg(long, value_name = "FILE.png")]
    pub mask: Option<PathBuf>,
    /// PNG heatmap of the per-pixel sample count S(P) (blue = few, red = most).
    #[arg(long, value_name = "FILE.png")]
    pub heatmap: Option<PathBuf>,
    /// PNG of the difference between the image and the adaptive old image, scaled by 100
    /// (thesis Abb. 34).
    #[arg(long, value_name = "FILE.png")]
    pub diff: Option<PathBuf>,
    /// Write these AOVs of the chain's stages as layers of the EXR output (`--aov
    /// adaptive.mask,adaptive.diff`, or `all`); `tessera plugins` lists what each stage
    /// declares.
    #[arg(long, value_name = "NAME[,NAME...]", value_delimiter = ',')]
    pub aov: Vec<String>,
    /// Where else to look for plugins.
    #[command(flatten)]
    pub dirs: PluginDirs,
    /// No progress bar and no summary line.
    #[arg(long)]
    pub quiet: bool,
    /// Checkpoint file: written atomically on SIGINT/SIGTERM, at the end and every
    /// --checkpoint-every; everything `--resume` needs for an exact continuation.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
    /// Interval of periodic checkpoints: wall time (`90`, `90s`, `15m`, `2h`) or frames
    /// (`100f`).
    #[arg(long, value_name = "SECS|Nf", default_value = "60s", value_parser = resume::parse_every)]
    pub checkpoint_every: resume::Every,
    /// Continue the render saved in a checkpoint, bit-identical to an uninterrupted render.
    /// Settings not given on the command line come from the checkpoint; checkpoints keep going
    /// to this file unless --checkpoint names another.
    #[arg(long, value_name = "FILE")]
    pub resume: Option<PathBuf>,
    /// Report a stage whose process_tile call does not return within SECS (plugin, stage,
    /// tile), write the image so far and exit 1. Default: no limit.
    #[arg(long, value_name = "SECS")]
    pub stage_timeout: Option<f64>,
    /// Stop with an error naming the Shade once more than N non-finite samples were dropped
    /// (default: half the image's pixels, so a stage whose samples are all NaN stops after its
    /// first frame).
    #[arg(long, value_name = "N")]
    pub max_nonfinite: Option<u64>,
    /// Render only frames FIRST to END-1 of the render: one part of a split render, merged by
    /// `tessera merge` (docs/farm.md). Not for chains whose raygen deactivates pixels.
    #[arg(long, value_name = "FIRST..END", value_parser = split::parse_frame_range)]
    pub frame_range: Option<(u32, u32)>,
    /// Render only this tile-aligned rectangle (pixels, X1 and Y1 exclusive) at the full
    /// image's camera: one part of a split render (docs/farm.md).
    #[arg(long, value_name = "X0,Y0,X1,Y1", value_parser = split::parse_region)]
    pub region: Option<[u32; 4]>,
    /// Tiles rendered and discarded around --region (default: 1 for chains whose raygen
    /// deactivates pixels, whose neighbour guard reads the next tile, else 0).
    #[arg(long, value_name = "TILES")]
    pub region_halo: Option<u32>,
    /// The argument ids given on the command line (filled by `cli::run`, for `--resume`).
    #[arg(skip)]
    pub explicit: Vec<String>,
}

/// Splits the host's own keys (engine/keys.rs) off `sets` and applies them to `settings` and
/// the effect overrides; returns the stage keys.
pub fn apply_host_keys(
    sets: &[(String, String)],
    settings: &mut EngineSettings,
    overrides: &mut crate::scene::EffectOverrides,
) -> Result<Vec<(String, String)>, CliError> {
    crate::engine::keys::apply_host_keys(sets, settings, overrides).map_err(CliError::input)
}

/// The job options of a render's flags.
pub fn job_options(args: &RenderArgs) -> JobOptions {
    JobOptions {
        resolution: args.resolution,
        seed: args.seed,
        threads: args.threads.map(|t| t as usize),
        plugin_dirs: args.dirs.plugin_dir.clone(),
        defines: args.define.clone(),
    }
}

/// Prepares the render of `args` with the chain `spec` ([`RenderJob::prepare`]), printing
/// the loader's warnings unless `--quiet`.
pub fn prepare(args: &RenderArgs, spec: &ChainSpec) -> Result<RenderJob, CliError> {
    super::prepare_job(
        &args.scene,
        &args.set,
        Some(spec),
        &job_options(args),
        args.quiet,
    )
}

/// The chain spec from `--chain` and the per-stage overrides.
pub fn chain_spec(args: &RenderArgs) -> Result<ChainSpec, CliError> {
    preset_with(&args.chain, [&args.raygen, &args.trace, &args.shade])
}

/// The chain `name` (any syntax of [`ChainSpec::parse`]: a preset, `R/T/S`, stage keys or a
/// chain file) with its RayGeneration, Trace and Shade replaced where `swaps` names a library
/// (`--raygen/--trace/--shade`); `render` and `view` share it.
pub fn preset_with(name: &str, swaps: [&Option<String>; 3]) -> Result<ChainSpec, CliError> {
    let mut spec =
        ChainSpec::parse(name).map_err(|e| CliError::input(format!("--chain {name}: {e}")))?;
    let [r, t, s] = swaps;
    for (slot, lib) in [
        (&mut spec.raygen, r),
        (&mut spec.trace, t),
        (&mut spec.shade, s),
    ] {
        if let Some(l) = lib {
            slot.clone_from(l);
        }
    }
    Ok(spec)
}

/// The AOVs a render must collect: the `--aov` layers, and the active mask and difference
/// AOVs that `--mask` and `--diff` draw. Refused before any work when no stage of the chain
/// declares what is asked for, or when `--aov` has no EXR output to go into.
pub fn plan_aovs(
    args: &RenderArgs,
    chain: &chain::Chain,
    plan: &[super::outputs::Output],
) -> Result<Vec<AovRequest>, CliError> {
    let mut requests = chain.resolve_aovs(&args.aov).map_err(CliError::input)?;
    if !args.aov.is_empty() && !plan.iter().any(|o| o.flag == "--out") {
        return Err(CliError::input(
            "--aov: AOVs are written as layers of the EXR output; add --out FILE.exr",
        ));
    }
    for (flag, path, meaning, what) in [
        (
            "--mask",
            &args.mask,
            AovMeaning::ACTIVE_MASK,
            "an active-mask",
        ),
        ("--diff", &args.diff, AovMeaning::DIFFERENCE, "a difference"),
    ] {
        if path.is_none() {
            continue;
        }
        let r = chain.aov_with_meaning(meaning).ok_or_else(|| {
            CliError::input(format!(
                "{flag}: no stage of the chain {}/{}/{} declares {what} AOV (use --chain \
                 adaptive)",
                chain.raygen.name(),
                chain.trace.name(),
                chain.shade.name()
            ))
        })?;
        if !requests.contains(&r) {
            requests.push(r);
        }
    }
    // An error estimate goes into the stats whenever a stage declares one.
    if let Some(r) = chain.aov_with_meaning(AovMeaning::ERROR_ESTIMATE) {
        if !requests.contains(&r) {
            requests.push(r);
        }
    }
    Ok(requests)
}

/// Runs `tessera render`.
pub fn run(mut args: RenderArgs) -> Result<(), CliError> {
    let t_load = Instant::now();
    let (resumed, checkpoint_path) = resolve(&mut args)?;

    // Every output is checked before the scene is built: a typo must not cost a render.
    let plan = output_plan(&args);
    let stage_timeout = check_outputs(&args, &plan, checkpoint_path.as_deref())?;

    let spec = chain_spec(&args)?;
    let job = prepare(&args, &spec)?;
    let (width, height) = job.size;
    let threads = job.threads;
    let chain = job
        .chain
        .ok_or_else(|| CliError::runtime("the job has no chain"))?;
    let (scene, settings) = (job.scene, job.settings);
    let aov_requests = plan_aovs(&args, &chain, &plan)?;
    let emits_null = chain
        .raygen
        .plugin
        .manifest
        .capabilities
        .contains(Capabilities::EMITS_NULL_RAYS);
    check_stopping(&args, &chain, emits_null)?;
    let (frames, split) = frame_plan(&args, (width, height), scene.frames, &chain, emits_null)?;
    let scene_name = scene.name.clone();
    let triangles = scene.triangles.len();
    let engine = Arc::new(Engine::new(scene, settings));
    let (identity, part_identity) = identities(
        &args,
        checkpoint_path.is_some(),
        split.as_ref(),
        &scene_name,
        (width, height),
        &engine,
        &chain,
    )?;

    // The render: fresh, a part's first frame, or the checkpoint's state after its identity
    // was checked against this render.
    let mut renderer = Renderer::new(Arc::clone(&engine), chain, (width, height), threads)
        .map_err(CliError::input)?;
    let resumed_at = restore(resumed, &args, &identity, frames, &mut renderer)?;
    if resumed_at.is_none() {
        if let Some(p) = split.as_ref().and_then(split::Split::start) {
            renderer.start_at(p);
        }
    }
    let setup_seconds = t_load.elapsed().as_secs_f64();
    if !args.quiet {
        print_header(&engine, &scene_name, triangles, resumed_at.as_ref());
    }

    let stats_ctx = stats_context(
        renderer.chain(),
        &engine,
        (&scene_name, triangles, setup_seconds),
        (width, height),
        threads,
        args.seed,
        emits_null,
    );

    let show_progress = !args.quiet && std::io::stderr().is_terminal();
    let bar = progress_bar(frames);
    let limits = RenderLimits {
        frames,
        until_converged: args.until_converged,
        time_limit: args.time_limit,
        camera_change_at: args.camera_change_at,
        ray_limit: None,
        stop: Some(&INTERRUPTED),
        max_nonfinite: args.max_nonfinite,
    };
    let mut checkpointer = checkpoint_path.clone().map(|p| {
        Checkpointer::new(
            p,
            args.checkpoint_every,
            identity.clone(),
            resume::settings(&args, &args.scene),
            args.quiet,
        )
    });
    // SIGINT and SIGTERM (what Slurm sends before preemption and at its time limit) finish the
    // current frame, write the image so far and the checkpoint, and exit with 130. A second
    // signal is not caught differently: the frame in progress is short.
    let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, std::sync::atomic::Ordering::Relaxed));
    let options = RunOptions {
        stage_timeout: stage_timeout.map(|limit| StageTimeout {
            limit,
            on_hang: on_hang(
                plan.clone(),
                stats_ctx.clone(),
                checkpointer.as_ref().map(Checkpointer::pending),
            ),
        }),
        aovs: aov_requests,
        tiles: split.as_ref().and_then(split::Split::tiles),
    };
    let outcome = renderer
        .run(limits, options, |b: &FrameBoundary<'_>| {
            if show_progress && b.seconds > 1.0 && bar.is_hidden() {
                bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            }
            bar.set_position(u64::from(b.progress.frames));
            if let Some(c) = &mut checkpointer {
                c.on_frame(b);
            }
        })
        .map_err(CliError::input)?;
    bar.finish_and_clear();
    for w in &outcome.warnings {
        eprintln!("warning: {w}");
    }

    let (fb, buffers) = (renderer.framebuffer(), renderer.buffers());
    let checkpoint_note = final_checkpoint(checkpointer.as_mut(), &outcome, fb, buffers);
    let checkpoint_failure = checkpointer.as_ref().and_then(Checkpointer::failure_note);

    let done = Finished {
        outcome: &outcome,
        fb,
        chain: renderer.chain(),
        checkpointer: checkpointer.as_ref(),
        checkpoint_note: &checkpoint_note,
        checkpoint_failure: checkpoint_failure.as_ref(),
    };
    write_results(
        &args,
        &plan,
        &stats_ctx,
        split.as_ref(),
        &part_identity,
        &done,
    )
}

/// A render that ran, and what became of its checkpoint.
struct Finished<'a> {
    outcome: &'a chain::RenderOutcome,
    fb: &'a Framebuffer,
    chain: &'a chain::Chain,
    checkpointer: Option<&'a Checkpointer>,
    checkpoint_note: &'a str,
    checkpoint_failure: Option<&'a String>,
}

/// Writes the outputs of a render that ran (the image so far, even after an error; the stats
/// last, recording every output or checkpoint that failed), prints the summary and returns
/// the exit.
fn write_results(
    args: &RenderArgs,
    plan: &[outputs::Output],
    stats_ctx: &StatsContext,
    split: Option<&split::Split>,
    part_identity: &[(String, String)],
    done: &Finished<'_>,
) -> Result<(), CliError> {
    let Finished {
        outcome,
        fb,
        chain,
        checkpointer,
        checkpoint_note,
        checkpoint_failure,
    } = *done;
    // Outputs: the image so far is written even when the render stopped on an error. The
    // stats go last and record every output or checkpoint that failed.
    let part = split.map(|s| s.meta(part_identity, outcome));
    let stats = |rescued: &[Rescued]| {
        let failures: Vec<String> = checkpoint_failure
            .into_iter()
            .cloned()
            .chain(rescued.iter().map(Rescued::describe))
            .collect();
        let mut stats = stats_ctx.json(outcome, &failures);
        if let (Some(s), Some(meta)) = (split, &part) {
            s.stats(meta, &mut stats);
        }
        stats
    };
    let (written, rescued) = write_outputs(plan, fb, outcome, &stats, &args.aov, part.as_ref())?;
    // After a stage failure the error line says what was written; a throughput line of the
    // failed render would mislead.
    if !args.quiet && outcome.error.is_none() {
        print_summary(outcome, stats_ctx, chain, &written, checkpointer);
    }
    final_result(
        outcome,
        &rescued,
        checkpointer,
        checkpoint_note,
        checkpoint_failure,
    )
}

/// The frames to render (the whole render's, or a part's end) and the part of a split
/// render, if this is one.
fn frame_plan(
    args: &RenderArgs,
    size: (u32, u32),
    scene_frames: u32,
    chain: &chain::Chain,
    emits_null: bool,
) -> Result<(u32, Option<split::Split>), CliError> {
    let frames = if args.until_converged {
        args.frames_cap
    } else {
        args.frames.unwrap_or(scene_frames)
    };
    let split = split::plan(args, size, frames, chain.raygen.name(), emits_null)?;
    let frames = split.as_ref().map_or(frames, |s| s.end_frame(frames));
    Ok((frames, split))
}

/// (key, value) pairs naming a render.
type Identity = Vec<(String, String)>;

/// The identity of the render (what a checkpoint must match) and of the render a part is a
/// part of (what its EXR names); the scene's files are hashed only when either is written.
fn identities(
    args: &RenderArgs,
    checkpointed: bool,
    split: Option<&split::Split>,
    scene_name: &str,
    size: (u32, u32),
    engine: &Engine,
    chain: &chain::Chain,
) -> Result<(Identity, Identity), CliError> {
    let scene_hash = if checkpointed || split.is_some() {
        resume::scene_hash(&args.scene)?
    } else {
        0
    };
    let part_identity = resume::identity(args, scene_hash, scene_name, size, engine, chain);
    // A part's checkpoint also names the part.
    let mut identity = part_identity.clone();
    if let Some(s) = split {
        identity.extend(s.identity_keys());
    }
    Ok((identity, part_identity))
}

/// Writes the final checkpoint at the last frame boundary; returns what the error line says
/// of the checkpoint. After a failure inside a frame the state is not a frame boundary: the
/// last periodic checkpoint stays.
fn final_checkpoint(
    checkpointer: Option<&mut Checkpointer>,
    outcome: &chain::RenderOutcome,
    fb: &Framebuffer,
    buffers: &SharedBuffers,
) -> String {
    let Some(c) = checkpointer else {
        return String::new();
    };
    if outcome.error.is_none() {
        c.write(&FrameBoundary {
            progress: &outcome.progress,
            seconds: outcome.seconds,
            framebuffer: fb,
            buffers,
            failed: false,
        });
    } else {
        c.finish();
    }
    match (c.failure_note(), c.written) {
        (Some(e), _) => format!(", {e}"),
        (None, 0) => ", no checkpoint written".to_string(),
        (None, _) => format!(", checkpoint {}", c.path.display()),
    }
}
