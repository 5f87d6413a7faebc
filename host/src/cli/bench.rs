//! Provides `tessera bench`: primary-ray Mrays/s and full-path samples/s, through the loaded
//! stock plugin chain and by calling the engine directly with the same rays, for each thread
//! count. A benchmark, not a test: it prints figures and asserts nothing.

use std::time::Instant;

use rayon::prelude::*;
use tessera_sdk::abi::{
    FrameContext, FrameInfo, RayPack, ShadeQuery, Tile, LANES, PACKS_PER_TILE, TILE_SIZE,
};
use tessera_sdk::prelude::lane_pixel;

use super::{parse_resolution, CliError, PluginDirs};
use crate::chain::{self, services, ChainSpec, Registry};
use crate::engine::{Engine, EngineSettings};
use crate::film::Framebuffer;
use crate::scene;

/// Arguments of `tessera bench`.
#[derive(clap::Args, Debug)]
pub struct BenchArgs {
    /// Scene (built-in name or mesh file); the benchmark frames it automatically if it is a mesh.
    #[arg(
        value_name = "SCENE",
        default_value = "assets/meshes/dragon_vrip.ply.gz"
    )]
    pub scene: String,
    /// Image size.
    #[arg(long, value_name = "WxH", value_parser = parse_resolution, default_value = "512x512")]
    pub resolution: (u32, u32),
    /// Frames per measurement.
    #[arg(long, value_name = "N", default_value_t = 8)]
    pub frames: u32,
    /// Thread counts to measure, comma-separated.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "1,2"
    )]
    pub threads: Vec<usize>,
    /// Instead of throughput: compare the kernel specialised for the scene's effects with the
    /// kernel that has every effect on (same image, samples/s of each).
    #[arg(long)]
    pub kernels: bool,
    /// Instead of throughput: wall time of the stock and the adaptive chain to reach each of
    /// these frame counts (comma-separated), per thread count, plus the evaluation cost.
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub adaptive: Option<Vec<u32>>,
    /// `--set` values: host keys (`integrator=path`, `effects.*`) for the scene, the rest for
    /// the adaptive chain (e.g. `epsilon=0.001`).
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = super::parse_set)]
    pub set: Vec<(String, String)>,
    /// Where else to look for plugins.
    #[command(flatten)]
    pub dirs: PluginDirs,
}

/// Runs `f` on every tile of every frame on a pool of `threads` threads; returns seconds.
fn time_tiles(
    threads: usize,
    width: u32,
    height: u32,
    frames: u32,
    f: impl Fn(&mut Tile, u32) + Sync,
) -> Result<f64, CliError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(CliError::runtime)?;
    let tiles_x = width.div_ceil(TILE_SIZE);
    let count = tiles_x * height.div_ceil(TILE_SIZE);
    let start = Instant::now();
    for frame in 0..frames {
        pool.install(|| {
            (0..count).into_par_iter().with_max_len(1).for_each(|i| {
                crate::chain::with_scratch_tile(|tile| {
                    tile.index = i;
                    tile.x0 = (i % tiles_x) * TILE_SIZE;
                    tile.y0 = (i / tiles_x) * TILE_SIZE;
                    tile.width = (width - tile.x0).min(TILE_SIZE);
                    tile.height = (height - tile.y0).min(TILE_SIZE);
                    f(tile, frame);
                })
            })
        });
    }
    Ok(start.elapsed().as_secs_f64())
}

/// The stock raygen's rays, made by host code (the "direct" reference).
fn direct_rays(info: &FrameInfo, tile: &mut Tile) {
    for pack in 0..PACKS_PER_TILE {
        let inside = tile.inside_mask(pack);
        let rays = &mut tile.rays[pack];
        *rays = RayPack::NULL;
        for lane in 0..LANES {
            if inside & (1 << lane) == 0 {
                continue;
            }
            let (x, y) = lane_pixel(tile.x0, tile.y0, pack, lane);
            let (o, d) = info.jittered_primary_ray(x, y);
            rays.set(lane, o, d);
        }
    }
}

/// Direct engine path samples (no plugins) of `frames` frames; returns seconds.
fn direct_paths(
    engine: &Engine,
    threads: usize,
    width: u32,
    height: u32,
    frames: u32,
    camera: tessera_sdk::abi::CameraInfo,
) -> Result<f64, CliError> {
    time_tiles(threads, width, height, frames, |tile, frame| {
        let fi = chain::frame_info(engine, frame, 0, width, height, camera);
        direct_rays(&fi, tile);
        for p in 0..PACKS_PER_TILE {
            let mask = tile.inside_mask(p);
            engine.trace_pack(&tile.rays[p], &mut tile.hits[p], mask);
            let mut pixel = [0u32; 4];
            for (lane, px) in pixel.iter_mut().enumerate() {
                let (x, y) = tile.pixel(p, lane);
                *px = y.wrapping_mul(width).wrapping_add(x);
            }
            let q = ShadeQuery {
                frame,
                light: fi.light,
                pixel,
            };
            let (rays, hits) = (tile.rays[p], tile.hits[p]);
            engine.shade_pack(&q, &rays, &hits, &mut tile.samples[p], mask);
        }
    })
}

/// `--kernels`: the specialised kernel against the all-effects kernel.
fn bench_kernels(args: &BenchArgs) -> Result<(), CliError> {
    let scene = scene::load(&args.scene).map_err(CliError::input)?;
    let (width, height) = args.resolution;
    let camera = scene.camera.info(width, height).map_err(CliError::input)?;
    let settings = EngineSettings::for_scene(&scene, 0);
    let special = Engine::new(scene.clone(), settings);
    let mut reduced = scene;
    crate::engine::effects::reduce_scene(&mut reduced, &special.effects);
    let all = Engine::with_effects(
        reduced,
        special.settings,
        special.effects,
        // Every effect on, for the same integrator.
        Some(crate::engine::kernel::KernelFlags {
            whitted: special.flags.whitted,
            ..crate::engine::kernel::KernelFlags::ALL
        }),
    );
    println!(
        "scene {} {width}x{height}, {} frames; effects: {}; specialised kernel flags {:?}",
        args.scene,
        args.frames,
        special.effects.names().join(", "),
        special.flags
    );
    println!(
        "{:>7} | {:>18} {:>18} {:>8}",
        "threads", "specialised", "all effects on", "saving"
    );
    println!(
        "{:>7} | {:>18} {:>18} {:>8}",
        "", "Msamples/s", "Msamples/s", ""
    );
    let samples = f64::from(width) * f64::from(height) * f64::from(args.frames);
    for &threads in &args.threads {
        let a = direct_paths(&special, threads, width, height, args.frames, camera)?;
        let b = direct_paths(&all, threads, width, height, args.frames, camera)?;
        println!(
            "{threads:>7} | {:>18.3} {:>18.3} {:>7.1}%",
            samples / a / 1e6,
            samples / b / 1e6,
            100.0 * (1.0 - a / b)
        );
    }
    Ok(())
}

/// `--adaptive LIST`: stock vs adaptive chain, wall time to each frame count, and the cost of
/// the adaptive evaluation itself.
fn bench_adaptive(args: &BenchArgs, checkpoints: &[u32]) -> Result<(), CliError> {
    let scene = scene::load(&args.scene).map_err(CliError::input)?;
    let (width, height) = args.resolution;
    let mut scene = scene;
    let mut settings = EngineSettings::for_scene(&scene, 0);
    // Host keys (`integrator`, `effects.*`, `engine.*`) apply to the scene of both chains;
    // the rest are the adaptive chain's parameters.
    let mut overrides = scene.effect_overrides;
    let stage_sets = super::render::apply_host_keys(&args.set, &mut settings, &mut overrides)?;
    scene.effect_overrides = overrides;
    let engine = Engine::new(scene, settings);
    let registry = Registry::new(&args.dirs.plugin_dir);
    let last = checkpoints.iter().copied().max().unwrap_or(0);
    if last == 0 {
        return Err(CliError::input("--adaptive: give frame counts > 0"));
    }
    println!(
        "scene {} {width}x{height}, integrator {}; --set {:?}; times in seconds to reach each \
         frame count",
        args.scene,
        engine.settings.integrator.name(),
        args.set
    );
    for &threads in &args.threads {
        let mut times = Vec::new();
        for chain_name in ["stock", "adaptive"] {
            let sets = if chain_name == "adaptive" {
                stage_sets.clone()
            } else {
                Vec::new()
            };
            let mut chain = chain::build_chain(
                &registry,
                &ChainSpec::preset(chain_name).expect("preset"),
                &sets,
                &[],
            )
            .map_err(CliError::input)?;
            let mut fb = Framebuffer::new(width, height);
            let mut at = vec![f64::NAN; checkpoints.len()];
            let limits = chain::RenderLimits::frames(last);
            let outcome = chain::render(
                &engine,
                &mut chain,
                &mut fb,
                threads,
                limits,
                |done, secs, _fb| {
                    for (i, &c) in checkpoints.iter().enumerate() {
                        if done == c {
                            at[i] = secs;
                        }
                    }
                },
            )
            .map_err(CliError::runtime)?;
            let active_last = outcome.active_pixels.last().copied().unwrap_or(0);
            times.push((at, outcome.rays_primary, active_last));
        }
        println!("threads {threads}:");
        println!(
            "{:>8} | {:>10} {:>10} {:>8}",
            "frames", "stock", "adaptive", "speed-up"
        );
        for (i, c) in checkpoints.iter().enumerate() {
            let (s, a) = (times[0].0[i], times[1].0[i]);
            println!("{c:>8} | {s:>10.2} {a:>10.2} {:>7.2}x", s / a);
        }
        println!(
            "         primary rays: stock {}, adaptive {} ({:.1}%); active pixels at the end: {}",
            times[0].1,
            times[1].1,
            100.0 * times[1].1 as f64 / times[0].1.max(1) as f64,
            times[1].2
        );
    }

    // Evaluation cost: adaptive RayGeneration (every pixel active and evaluated, the worst
    // case) minus stock RayGeneration, per frame, relative to a stock frame.
    let mut stock = chain::build_chain(
        &registry,
        &ChainSpec::preset("stock").expect("preset"),
        &[],
        &[],
    )
    .map_err(CliError::input)?;
    let mut fb = Framebuffer::new(width, height);
    let frames = 8u32;
    let limits = chain::RenderLimits::frames(frames);
    let outcome = chain::render(&engine, &mut stock, &mut fb, 1, limits, |_, _, _| {})
        .map_err(CliError::runtime)?;
    let stock_frame = outcome.seconds / f64::from(frames);
    let mut adaptive = chain::build_chain(
        &registry,
        &ChainSpec::preset("adaptive").expect("preset"),
        &args.set,
        &[],
    )
    .map_err(CliError::input)?;
    let buffers = services::SharedBuffers::default();
    let host = services::HostServices::new(&engine, &buffers);
    let camera = engine
        .scene
        .camera
        .info(width, height)
        .map_err(CliError::input)?;
    let view = fb.shared().view();
    let raygen_time = |slot: &mut chain::StageSlot| -> Result<f64, CliError> {
        let reps = 16u32;
        let mut total = 0.0;
        for r in 0..reps {
            // Frames 2, 4, ...: evaluating frames for any light count up to 2.
            let frame = 2 + 2 * r;
            let ctx = FrameContext {
                info: chain::frame_info(&engine, frame, 0, width, height, camera),
                framebuffer: view,
                engine: host.handle(),
            };
            slot.stage
                .begin_frame(&ctx)
                .into_result()
                .map_err(CliError::runtime)?;
            let stage = &slot.stage;
            total += time_tiles(1, width, height, 1, |tile, _| {
                let _ = stage.process_tile(&ctx, tile);
            })?;
        }
        Ok(total / f64::from(reps))
    };
    let t_stock = raygen_time(&mut stock.raygen)?;
    let t_adaptive = raygen_time(&mut adaptive.raygen)?;
    println!(
        "evaluation cost (1 thread): stock raygen {:.2} ms, adaptive raygen {:.2} ms per frame; \
         difference {:.2} ms = {:.2}% of a stock frame ({:.1} ms)",
        t_stock * 1e3,
        t_adaptive * 1e3,
        (t_adaptive - t_stock) * 1e3,
        100.0 * (t_adaptive - t_stock) / stock_frame,
        stock_frame * 1e3
    );
    Ok(())
}

/// Runs `tessera bench`.
pub fn run(args: BenchArgs) -> Result<(), CliError> {
    if args.threads.contains(&0) {
        return Err(CliError::input("--threads: 0 is not a thread count"));
    }
    if args.kernels {
        return bench_kernels(&args);
    }
    if let Some(list) = &args.adaptive {
        return bench_adaptive(&args, list);
    }
    let t0 = Instant::now();
    let scene = scene::load(&args.scene).map_err(CliError::input)?;
    let (width, height) = args.resolution;
    let triangles = scene.triangles.len();
    let camera = scene.camera.info(width, height).map_err(CliError::input)?;
    let engine = Engine::new(scene, EngineSettings::default());
    println!(
        "scene {} ({triangles} triangles), {width}x{height}, {} frames per run, setup {:.2} s",
        args.scene,
        args.frames,
        t0.elapsed().as_secs_f64()
    );
    let registry = Registry::new(&args.dirs.plugin_dir);
    let mut chain = chain::build_chain(
        &registry,
        &ChainSpec::preset("stock").expect("stock preset"),
        &[],
        &[],
    )
    .map_err(CliError::input)?;
    let buffers = services::SharedBuffers::default();
    let host = services::HostServices::new(&engine, &buffers);
    let mut fb = Framebuffer::new(width, height);
    let info = |frame: u32| chain::frame_info(&engine, frame, 0, width, height, camera);
    let rays = f64::from(width) * f64::from(height) * f64::from(args.frames);
    println!(
        "{:>7} | {:>14} {:>14} {:>8} | {:>16} {:>16} {:>8}",
        "threads",
        "primary chain",
        "primary direct",
        "chain/",
        "paths chain",
        "paths direct",
        "chain/"
    );
    println!(
        "{:>7} | {:>14} {:>14} {:>8} | {:>16} {:>16} {:>8}",
        "", "Mrays/s", "Mrays/s", "direct", "Msamples/s", "Msamples/s", "direct"
    );
    let mut base: Option<(f64, f64)> = None;
    for &threads in &args.threads {
        if threads == 0 {
            return Err(CliError::input("--threads: 0 is not a thread count"));
        }
        let view = fb.shared().view();
        let ctx_for = |frame| FrameContext {
            info: info(frame),
            framebuffer: view,
            engine: host.handle(),
        };
        let (raygen, trace) = (&chain.raygen.stage, &chain.trace.stage);
        let plugin_primary = time_tiles(threads, width, height, args.frames, |tile, frame| {
            let ctx = ctx_for(frame);
            let _ = raygen.process_tile(&ctx, tile);
            let _ = trace.process_tile(&ctx, tile);
        })?;
        let direct_primary = time_tiles(threads, width, height, args.frames, |tile, frame| {
            direct_rays(&info(frame), tile);
            for p in 0..PACKS_PER_TILE {
                let mask = tile.inside_mask(p);
                engine.trace_pack(&tile.rays[p], &mut tile.hits[p], mask);
            }
        })?;
        let direct_paths = direct_paths(&engine, threads, width, height, args.frames, camera)?;
        fb.clear();
        let limits = chain::RenderLimits::frames(args.frames);
        let outcome = chain::render(&engine, &mut chain, &mut fb, threads, limits, |_, _, _| {})
            .map_err(CliError::runtime)?;
        let chain_paths = outcome.seconds;
        let mp = |s: f64| rays / s / 1e6;
        println!(
            "{threads:>7} | {:>14.2} {:>14.2} {:>7.1}% | {:>16.3} {:>16.3} {:>7.1}%",
            mp(plugin_primary),
            mp(direct_primary),
            100.0 * direct_primary / plugin_primary,
            mp(chain_paths),
            mp(direct_paths),
            100.0 * direct_paths / chain_paths,
        );
        match base {
            None => base = Some((plugin_primary, chain_paths)),
            Some((p1, c1)) => println!(
                "{:>7} | scaling vs first row: primary {:.2}x, paths {:.2}x",
                "",
                p1 / plugin_primary,
                c1 / chain_paths
            ),
        }
    }
    println!(
        "(chain/direct = direct time / chain time; 100% means the plugin chain costs nothing)"
    );
    Ok(())
}
