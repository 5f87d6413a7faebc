//! Provides `tessera render`: load a scene and a chain, run frames, write EXR/PNG/stats.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use serde_json::json;
use tessera_sdk::abi::Capabilities;

use super::{parse_resolution, parse_set, CliError, PluginDirs};
use crate::chain::{self, ChainSpec, Registry, RenderLimits};
use crate::engine::{Engine, EngineSettings};
use crate::film::{output, Framebuffer};
use crate::scene;

/// Set by the Ctrl-C handler.
static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// `--set` keys the host handles itself.
pub const HOST_KEYS: &[&str] = &[
    "integrator",
    "engine.max_depth",
    "engine.rr_depth",
    "effects.shadows",
    "effects.glossy",
    "effects.mirror",
    "effects.refraction",
    "effects.environment",
    "effects.area_lights",
    "effects.indirect",
];

/// Arguments of `tessera render`.
#[derive(clap::Args, Debug, Clone)]
pub struct RenderArgs {
    /// Built-in scene name or scene file (.obj). Defaults to the built-in `default` scene.
    #[arg(value_name = "SCENE", default_value = "default")]
    pub scene: String,
    /// Stage chain preset.
    #[arg(long, value_name = "stock|adaptive", default_value = "stock")]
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
    #[arg(long, value_name = "N", conflicts_with = "until_converged")]
    pub frames: Option<u32>,
    /// Run until no pixel is active (adaptive chains); --frames-cap bounds it.
    #[arg(long)]
    pub until_converged: bool,
    /// Upper bound on frames with --until-converged.
    #[arg(long, value_name = "N", default_value_t = 100_000)]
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
    /// Where else to look for plugins.
    #[command(flatten)]
    pub dirs: PluginDirs,
    /// No progress bar and no summary line.
    #[arg(long)]
    pub quiet: bool,
}

/// Splits the host's own keys off `sets` and applies them to `settings` and the effect
/// overrides.
pub fn apply_host_keys(
    sets: &[(String, String)],
    settings: &mut EngineSettings,
    overrides: &mut crate::scene::EffectOverrides,
) -> Result<Vec<(String, String)>, CliError> {
    let mut rest = Vec::new();
    for (k, v) in sets {
        if crate::engine::effects::parse_override(k, v, overrides).map_err(CliError::input)? {
            continue;
        }
        if k == "integrator" {
            settings.integrator = crate::scene::Integrator::parse(v).ok_or_else(|| {
                CliError::input(format!(
                    "--set integrator={v}: unknown integrator (known: {})",
                    crate::scene::Integrator::NAMES.join(", ")
                ))
            })?;
            continue;
        }
        let target = match k.as_str() {
            "engine.max_depth" => &mut settings.max_depth,
            "engine.rr_depth" => &mut settings.rr_depth,
            _ => {
                rest.push((k.clone(), v.clone()));
                continue;
            }
        };
        *target = v
            .parse::<u32>()
            .ok()
            .filter(|&n| n <= 1000)
            .ok_or_else(|| {
                CliError::input(format!("--set {k}={v}: expected an integer 0..=1000"))
            })?;
    }
    Ok(rest)
}

/// The chain spec from `--chain` and the per-stage overrides.
pub fn chain_spec(args: &RenderArgs) -> Result<ChainSpec, CliError> {
    let mut spec = ChainSpec::preset(&args.chain).ok_or_else(|| {
        CliError::input(format!(
            "--chain {}: unknown chain (known: stock, adaptive)",
            args.chain
        ))
    })?;
    if let Some(r) = &args.raygen {
        spec.raygen = r.clone();
    }
    if let Some(t) = &args.trace {
        spec.trace = t.clone();
    }
    if let Some(s) = &args.shade {
        spec.shade = s.clone();
    }
    Ok(spec)
}

/// The AOV view of a render's buffers.
pub fn snapshot(outcome: &chain::RenderOutcome) -> crate::film::aov::Snapshot<'_> {
    crate::film::aov::Snapshot {
        buffers: &outcome.buffers,
        epoch_frames: outcome.epoch_frames,
    }
}

/// Writes the requested adaptive AOV PNGs (mask, sample heatmap, difference x100).
fn write_aovs(
    args: &RenderArgs,
    fb: &Framebuffer,
    outcome: &chain::RenderOutcome,
) -> Result<(), CliError> {
    use crate::film::aov;
    if let Some(p) = &args.heatmap {
        aov::write_heatmap(p, fb).map_err(CliError::runtime)?;
    }
    if let Some(p) = &args.mask {
        if !aov::write_mask(p, fb, snapshot(outcome)).map_err(CliError::runtime)? {
            return Err(CliError::input(
                "--mask: the chain keeps no adaptive mask (use --chain adaptive)",
            ));
        }
    }
    if let Some(p) = &args.diff {
        if !aov::write_diff(p, fb, snapshot(outcome)).map_err(CliError::runtime)? {
            return Err(CliError::input(
                "--diff: the chain keeps no old image (use --chain adaptive)",
            ));
        }
    }
    Ok(())
}

/// Runs `tessera render`.
pub fn run(args: RenderArgs) -> Result<(), CliError> {
    let t_load = Instant::now();
    let mut scene = scene::load(&args.scene).map_err(CliError::input)?;
    if scene.dropped_triangles > 0 && !args.quiet {
        eprintln!(
            "warning: {}: dropped {} degenerate or non-finite triangles",
            args.scene, scene.dropped_triangles
        );
    }
    let (width, height) = args.resolution.unwrap_or(scene.resolution);
    scene
        .camera
        .info(width, height)
        .map_err(|e| CliError::input(format!("{}: {e}", args.scene)))?;
    let mut settings = EngineSettings::for_scene(&scene, args.seed);
    // The scene's [render.set] defaults first, then the command line's.
    let sets: Vec<(String, String)> = scene
        .render_set
        .iter()
        .chain(args.set.iter())
        .cloned()
        .collect();
    let mut overrides = scene.effect_overrides;
    let plugin_sets = apply_host_keys(&sets, &mut settings, &mut overrides)?;
    scene.effect_overrides = overrides;
    let threads = args.threads.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |t| t as usize,
    );

    let registry = Registry::new(&args.dirs.plugin_dir);
    let spec = chain_spec(&args)?;
    let mut chain =
        chain::build_chain(&registry, &spec, &plugin_sets, HOST_KEYS).map_err(CliError::input)?;
    let emits_null = chain
        .raygen
        .plugin
        .manifest
        .capabilities
        .contains(Capabilities::EMITS_NULL_RAYS);
    if args.until_converged && !emits_null && args.time_limit.is_none() {
        return Err(CliError::input(format!(
            "--until-converged: raygen `{}` never deactivates pixels, so the render would not \
             end; add --time-limit or use --frames",
            chain.raygen.name()
        )));
    }
    if let Some(t) = args.time_limit {
        if !(t > 0.0 && t.is_finite()) {
            return Err(CliError::input(format!(
                "--time-limit {t}: expected seconds > 0"
            )));
        }
    }
    let frames = if args.until_converged {
        args.frames_cap
    } else {
        args.frames.unwrap_or(scene.frames)
    };
    let scene_name = scene.name.clone();
    let triangles = scene.triangles.len();
    let engine = Engine::new(scene, settings);
    let setup_seconds = t_load.elapsed().as_secs_f64();
    if !args.quiet {
        let names = engine.effects.names();
        eprintln!(
            "tessera: {scene_name}: {triangles} triangles, {} lights, integrator {}, effects: {} \
             (max depth {})",
            engine.light_count(),
            engine.settings.integrator.name(),
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            },
            engine.settings.max_depth
        );
    }

    let mut fb = Framebuffer::new(width, height);
    let show_progress = !args.quiet && std::io::stderr().is_terminal();
    let bar = indicatif::ProgressBar::hidden();
    bar.set_length(u64::from(frames));
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} frame {pos}/{len} [{bar:30}] {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    let limits = RenderLimits {
        frames,
        until_converged: args.until_converged,
        time_limit: args.time_limit,
        camera_change_at: args.camera_change_at,
        ray_limit: None,
        stop: Some(&INTERRUPTED),
    };
    // Ctrl-C finishes the current frame, writes the image so far and exits with 130. A second
    // Ctrl-C is not caught differently: the frame in progress is short.
    let _ = ctrlc::set_handler(|| INTERRUPTED.store(true, std::sync::atomic::Ordering::Relaxed));
    let outcome = chain::render(
        &engine,
        &mut chain,
        &mut fb,
        threads,
        limits,
        |done, secs, _fb| {
            if show_progress && secs > 1.0 && bar.is_hidden() {
                bar.set_draw_target(indicatif::ProgressDrawTarget::stderr());
            }
            bar.set_position(u64::from(done));
        },
    )
    .map_err(CliError::input)?;
    bar.finish_and_clear();

    // Outputs: the image so far is written even when the render stopped on an error.
    let (out, png) = match (&args.out, &args.png, &args.stats) {
        (None, None, None) => (
            Some(PathBuf::from("render.exr")),
            Some(PathBuf::from("render.png")),
        ),
        _ => (args.out.clone(), args.png.clone()),
    };
    if let Some(p) = &out {
        output::write_exr(p, &fb).map_err(CliError::runtime)?;
    }
    if let Some(p) = &png {
        output::write_png(p, &fb).map_err(CliError::runtime)?;
    }
    write_aovs(&args, &fb, &outcome)?;
    let chain_json: Vec<_> = [&chain.raygen, &chain.trace, &chain.shade]
        .iter()
        .map(|s| {
            json!({
                "stage": s.plugin.manifest.stage.cli_name(),
                "name": s.name(),
                "version": s.plugin.manifest.version.as_str(),
                "path": s.plugin.path.display().to_string(),
            })
        })
        .collect();
    let mut params = serde_json::Map::new();
    for s in [&chain.raygen, &chain.trace, &chain.shade] {
        for p in &s.params {
            let key = format!("{}.{}", s.plugin.manifest.stage.cli_name(), p.name);
            let v = match &p.value {
                tessera_sdk::abi::Value::Float(f) => json!(f),
                tessera_sdk::abi::Value::Int(i) => json!(i),
                tessera_sdk::abi::Value::Bool(b) => json!(b),
                tessera_sdk::abi::Value::Text(t) => json!(t.as_str()),
            };
            params.insert(key, v);
        }
    }
    params.insert(
        "integrator".into(),
        json!(engine.settings.integrator.name()),
    );
    params.insert("engine.max_depth".into(), json!(engine.settings.max_depth));
    params.insert("engine.rr_depth".into(), json!(engine.settings.rr_depth));
    let pixels = f64::from(width) * f64::from(height);
    let stats = json!({
        "scene": scene_name,
        "resolution": [width, height],
        "triangles": triangles,
        "frames": outcome.frames,
        "seconds": outcome.seconds,
        "setup_seconds": setup_seconds,
        "rays_primary": outcome.rays_primary,
        "rays_total": outcome.rays_total,
        "converged": outcome.converged,
        "active_pixels": outcome.active_pixels,
        "nan_samples": outcome.nan_samples,
        "chain": chain_json,
        "params": params,
        "integrator": engine.settings.integrator.name(),
        "effects": engine.effects.names(),
        "threads": threads,
        "seed": args.seed,
        "adaptive_bytes_per_pixel": if emits_null {
            json!(outcome.shared_buffer_bytes as f64 / pixels)
        } else {
            serde_json::Value::Null
        },
        "resets": outcome.resets,
        "interrupted": outcome.interrupted,
        "complete": outcome.error.is_none() && !outcome.interrupted,
        "error": outcome.error,
    });
    if let Some(p) = &args.stats {
        let text = serde_json::to_string_pretty(&stats).map_err(CliError::runtime)?;
        output::write_text(p, &text).map_err(CliError::runtime)?;
    }
    if !args.quiet {
        let written: Vec<String> = [&out, &png, &args.stats]
            .iter()
            .filter_map(|p| p.as_ref().map(|p| p.display().to_string()))
            .collect();
        let secs = outcome.seconds.max(1e-9);
        eprintln!(
            "tessera: {scene_name} {width}x{height}, {} frames in {:.2} s ({:.2} Mrays/s primary, \
             {:.2} Mrays/s total), chain {}/{}/{}, {threads} threads{}{} -> {}",
            outcome.frames,
            outcome.seconds,
            outcome.rays_primary as f64 / secs / 1e6,
            outcome.rays_total as f64 / secs / 1e6,
            chain.raygen.name(),
            chain.trace.name(),
            chain.shade.name(),
            if outcome.converged { ", converged" } else { "" },
            if outcome.nan_samples > 0 {
                format!(", {} non-finite samples dropped", outcome.nan_samples)
            } else {
                String::new()
            },
            written.join(", ")
        );
    }
    if outcome.interrupted {
        return Err(CliError {
            code: 130,
            message: format!(
                "interrupted: image of the {} completed frames written, stats marked incomplete",
                outcome.frames
            ),
        });
    }
    if let Some(e) = outcome.error {
        return Err(CliError::runtime(format!(
            "{e} (image of the {} completed frames written, stats marked incomplete)",
            outcome.frames
        )));
    }
    Ok(())
}
