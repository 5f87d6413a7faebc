//! Provides `tessera bench`: primary-ray Mrays/s and full-path samples/s, through the loaded
//! stock plugin chain and by calling the engine directly with the same rays, for each thread
//! count. A benchmark, not a test: it prints figures and asserts nothing.

use std::time::Instant;

use tessera_sdk::abi::{
    CameraInfo, FrameContext, FrameInfo, FramebufferView, RayPack, Tile, LANES, PACKS_PER_TILE,
};
use tessera_sdk::prelude::lane_pixel;

use super::{parse_resolution, CliError, PluginDirs};
use crate::chain::services::{HostServices, SharedBuffers};
use crate::chain::{
    self, check_repeats, route_sets, Chain, ChainSpec, JobOptions, LoadedChain, Registry,
    RenderJob, RenderOutcome, TileGrid,
};
use crate::engine::Engine;
use crate::film::Framebuffer;

/// Arguments of `tessera bench`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct BenchArgs {
    /// `tessera bench rays`: traversal only, on fixed ray sets (see `bench_rays`).
    #[command(subcommand)]
    pub mode: Option<BenchMode>,
    /// Scene (built-in name or mesh file); the benchmark frames it automatically if it is a mesh.
    #[arg(
        value_name = "SCENE",
        default_value = "assets/meshes/dragon_vrip.ply.gz"
    )]
    pub scene: String,
    /// Define a parameter of a Mitsuba scene (.xml): `$NAME` in the file reads VALUE,
    /// overriding its `<default>` (Mitsuba's own `-D`; repeatable).
    #[arg(short = 'D', value_name = "NAME=VALUE", value_parser = crate::cli::parse_set)]
    pub define: Vec<(String, String)>,
    /// Image size.
    #[arg(long, value_name = "WxH", value_parser = parse_resolution, default_value = "512x512")]
    pub resolution: (u32, u32),
    /// Frames per measurement.
    #[arg(
        long,
        value_name = "N",
        default_value_t = 8,
        value_parser = super::parse_frames,
        allow_negative_numbers = true
    )]
    pub frames: u32,
    /// Throughput only: interleaved repeats of the four measurements per thread count; the
    /// fastest run of each is printed, the chain's overhead between the fastest runs, and the
    /// median and range of the per-repeat ratios.
    #[arg(long, value_name = "N", default_value_t = 7)]
    pub repeats: u32,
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
    /// `--set` values, with `--adaptive` only: host keys (`integrator=path`, `effects.*`) for
    /// the scene, the rest for the adaptive chain (e.g. `epsilon=0.001`).
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = super::parse_set)]
    pub set: Vec<(String, String)>,
    /// Where else to look for plugins.
    #[command(flatten)]
    pub dirs: PluginDirs,
}

/// Benchmarks other than the default throughput one.
#[derive(clap::Subcommand, Debug)]
pub enum BenchMode {
    /// Mrays/s of the engine's traversal alone (closest hit, occlusion) on fixed ray sets:
    /// primary, incoherent, bounce; with `--features embree`, Embree on the same rays.
    Rays(Box<super::bench_rays::RaysArgs>),
}

/// The bench's scene, settings and plugins ([`RenderJob::prepare`], no chain): the scene's
/// depth, integrator and `[render.set]` as `render` takes them, at `--resolution`.
fn prepare(args: &BenchArgs) -> Result<RenderJob, CliError> {
    let options = JobOptions {
        resolution: Some(args.resolution),
        plugin_dirs: args.dirs.plugin_dir.clone(),
        defines: args.define.clone(),
        ..JobOptions::default()
    };
    super::prepare_job(&args.scene, &args.set, None, &options, false)
}

/// Runs `f` on every tile of every frame on a pool of `threads` threads, over the executor's
/// tile grid and scratch tiles; returns seconds. The first error of a tile (a stage that
/// failed) stops the measurement and is the error: a failed tile's time means nothing.
fn time_tiles(
    threads: usize,
    width: u32,
    height: u32,
    frames: u32,
    f: impl Fn(&mut Tile, u32) -> Result<(), String> + Sync,
) -> Result<f64, CliError> {
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(CliError::runtime)?;
    let grid = TileGrid::new(width, height);
    let start = Instant::now();
    for frame in 0..frames {
        grid.run(&pool, |tile| f(tile, frame))
            .map_err(|e| CliError::runtime(format!("frame {frame}: {e}")))?;
    }
    Ok(start.elapsed().as_secs_f64())
}

/// A stage's `process_tile`, its failure named with the stage and the tile.
fn stage_call(
    slot: &chain::StageSlot,
    ctx: &tessera_sdk::abi::FrameContext,
    tile: &mut Tile,
) -> Result<(), String> {
    slot.stage
        .process_tile(ctx, tile)
        .into_result()
        .map_err(|e| {
            format!(
                "{} ({}) failed on tile {}: {e}",
                slot.name(),
                slot.plugin.manifest.stage.cli_name(),
                tile.index
            )
        })
}

/// What stages and the direct code see outside a render: frame contexts over the engine's
/// services and a framebuffer view, at one image size and camera.
struct Frames<'a> {
    engine: &'a Engine,
    host: HostServices<'a>,
    view: FramebufferView,
    width: u32,
    height: u32,
    camera: CameraInfo,
}

impl<'a> Frames<'a> {
    /// Contexts over `engine` and `buffers`, reading the framebuffer `view`, seen by `camera`.
    fn new(
        engine: &'a Engine,
        buffers: &'a SharedBuffers,
        view: FramebufferView,
        camera: CameraInfo,
    ) -> Self {
        Frames {
            engine,
            host: HostServices::new(engine, buffers),
            view,
            width: view.width,
            height: view.height,
            camera,
        }
    }

    /// The context of frame `frame` (epoch 0).
    fn ctx(&self, frame: u32) -> FrameContext {
        FrameContext {
            info: chain::frame_info(self.engine, frame, 0, self.width, self.height, self.camera),
            framebuffer: self.view,
            engine: self.host.handle(),
        }
    }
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
fn direct_paths(frames: &Frames<'_>, threads: usize, count: u32) -> Result<f64, CliError> {
    let engine = frames.engine;
    time_tiles(
        threads,
        frames.width,
        frames.height,
        count,
        |tile, frame| {
            let ctx = frames.ctx(frame);
            direct_rays(&ctx.info, tile);
            for p in 0..PACKS_PER_TILE {
                let mask = tile.inside_mask(p);
                engine.trace_pack(&tile.rays[p], &mut tile.hits[p], mask);
                let q = ctx.shade_query(tile, p);
                let (rays, hits) = (tile.rays[p], tile.hits[p]);
                engine.shade_pack(&q, &rays, &hits, &mut tile.samples[p], mask);
            }
            Ok(())
        },
    )
}

/// `--kernels`: the specialised kernel against the all-effects kernel.
fn bench_kernels(args: &BenchArgs) -> Result<(), CliError> {
    let job = prepare(args)?;
    let (width, height) = job.size;
    let camera = job
        .scene
        .camera
        .info(width, height)
        .map_err(CliError::input)?;
    let scene = job.scene;
    let special = Engine::new(scene.clone(), job.settings);
    let mut reduced = scene;
    crate::engine::effects::reduce_scene(&mut reduced, &special.effects);
    let all = Engine::with_effects(
        reduced,
        special.settings,
        special.effects,
        // Every effect on, for the same integrator.
        Some(crate::engine::path::KernelFlags {
            whitted: special.flags.whitted,
            ..crate::engine::path::KernelFlags::ALL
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
    let mut fb = Framebuffer::new(width, height);
    let view = fb.shared().view();
    let buffers = SharedBuffers::default();
    let special = Frames::new(&special, &buffers, view, camera);
    let all = Frames::new(&all, &buffers, view, camera);
    for &threads in &args.threads {
        let a = direct_paths(&special, threads, args.frames)?;
        let b = direct_paths(&all, threads, args.frames)?;
        println!(
            "{threads:>7} | {:>18.3} {:>18.3} {:>7.1}%",
            samples / a / 1e6,
            samples / b / 1e6,
            100.0 * (1.0 - a / b)
        );
    }
    Ok(())
}

/// The chain preset `name` (`stock` or `adaptive`), loaded and checked.
fn load_preset(registry: &Registry, name: &str) -> Result<LoadedChain, CliError> {
    let spec = ChainSpec::preset(name).ok_or_else(|| {
        CliError::input(format!(
            "{name}: unknown chain (known: {})",
            ChainSpec::PRESETS.join(", ")
        ))
    })?;
    Ok(LoadedChain::load(registry, &spec)
        .map_err(CliError::input)?
        .labelled(name))
}

/// Renders `frames` frames of `chain` on `threads` threads into a fresh framebuffer, calling
/// `on_frame(frames_done, render_seconds)` after each.
fn render_frames(
    engine: &Engine,
    chain: &mut Chain,
    (width, height): (u32, u32),
    threads: usize,
    frames: u32,
    mut on_frame: impl FnMut(u32, f64),
) -> Result<RenderOutcome, CliError> {
    let mut fb = Framebuffer::new(width, height);
    let limits = chain::RenderLimits::frames(frames);
    let outcome = chain::render(engine, chain, &mut fb, threads, limits, |done, secs, _| {
        on_frame(done, secs)
    })
    .map_err(CliError::runtime)?;
    // A stage that failed ends the render early: its time is no measurement.
    match outcome.error {
        Some(e) => Err(CliError::runtime(e)),
        None => Ok(outcome),
    }
}

/// `--adaptive LIST`: stock vs adaptive chain, wall time to each frame count, and the cost of
/// the adaptive evaluation itself.
fn bench_adaptive(args: &BenchArgs, checkpoints: &[u32]) -> Result<(), CliError> {
    let last = checkpoints.iter().copied().max().unwrap_or(0);
    if last == 0 {
        return Err(CliError::input("--adaptive: give frame counts > 0"));
    }
    // Host keys (`integrator`, `effects.*`, `engine.*`) apply to the scene of both chains, the
    // scene's [render.set] first; its stage keys go to each chain that declares them, the
    // command line's to the adaptive chain: all routed before any work.
    let job = prepare(args)?;
    let size = job.size;
    let stock = load_preset(&job.registry, "stock")?;
    let adaptive = load_preset(&job.registry, "adaptive")?;
    let names = crate::engine::keys::names();
    let both = [&stock, &adaptive];
    let mut scene_sets = route_sets(&both, &job.scene_sets, &names).map_err(CliError::input)?;
    let mut adaptive_sets = scene_sets.clone();
    adaptive_sets.retain(|a| a.chain == 1);
    scene_sets.retain(|a| a.chain == 0);
    let stock_sets = scene_sets;
    for mut a in route_sets(&[&adaptive], &job.sets, &names).map_err(CliError::input)? {
        a.chain = 1;
        adaptive_sets.push(a);
    }
    let engine = Engine::new(job.scene, job.settings);
    println!(
        "scene {} {}x{}, integrator {}; --set {:?}; times in seconds to reach each \
         frame count",
        args.scene,
        size.0,
        size.1,
        engine.settings.integrator.name(),
        args.set
    );
    for &threads in &args.threads {
        let mut times = Vec::new();
        for (index, loaded, sets) in [(0, &stock, &stock_sets), (1, &adaptive, &adaptive_sets)] {
            let mut chain = loaded.create(index, sets).map_err(CliError::input)?;
            let mut at = vec![f64::NAN; checkpoints.len()];
            let outcome = render_frames(&engine, &mut chain, size, threads, last, |done, secs| {
                for (i, &c) in checkpoints.iter().enumerate() {
                    if done == c {
                        at[i] = secs;
                    }
                }
            })?;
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
    let mut stock = stock.create(0, &stock_sets).map_err(CliError::input)?;
    let mut adaptive = adaptive
        .create(1, &adaptive_sets)
        .map_err(CliError::input)?;
    evaluation_cost(&engine, size, &mut stock, &mut adaptive)
}

/// The cost of the adaptive evaluation: adaptive RayGeneration (every pixel active and
/// evaluated, the worst case) minus stock RayGeneration, per frame, relative to a stock frame.
fn evaluation_cost(
    engine: &Engine,
    (width, height): (u32, u32),
    stock: &mut Chain,
    adaptive: &mut Chain,
) -> Result<(), CliError> {
    let frames = 8u32;
    let outcome = render_frames(engine, stock, (width, height), 1, frames, |_, _| {})?;
    let stock_frame = outcome.seconds / f64::from(frames);
    let buffers = SharedBuffers::default();
    let camera = engine
        .scene
        .camera
        .info(width, height)
        .map_err(CliError::input)?;
    let mut fb = Framebuffer::new(width, height);
    let env = Frames::new(engine, &buffers, fb.shared().view(), camera);
    let raygen_time = |slot: &mut chain::StageSlot| -> Result<f64, CliError> {
        let reps = 16u32;
        let mut total = 0.0;
        for r in 0..reps {
            // Frames 2, 4, ...: evaluating frames for any light count up to 2.
            let ctx = env.ctx(2 + 2 * r);
            slot.stage
                .begin_frame(&ctx)
                .into_result()
                .map_err(CliError::runtime)?;
            let slot = &*slot;
            total += time_tiles(1, width, height, 1, |tile, _| stage_call(slot, &ctx, tile))?;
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
    if let Some(BenchMode::Rays(rays)) = args.mode {
        return super::bench_rays::run(*rays);
    }
    if args.threads.contains(&0) {
        return Err(CliError::input("--threads: 0 is not a thread count"));
    }
    if args.repeats == 0 {
        return Err(CliError::input("--repeats: give at least 1"));
    }
    check_repeats(&args.set).map_err(CliError::input)?;
    if let Some(list) = &args.adaptive {
        return bench_adaptive(&args, list);
    }
    // Throughput and --kernels measure the scene as it is: no value to set.
    if let Some((key, _)) = args.set.first() {
        return Err(CliError::input(format!(
            "--set {key}: bench takes --set only with --adaptive"
        )));
    }
    if args.kernels {
        return bench_kernels(&args);
    }
    bench_throughput(&args)
}

/// The chain's overhead over direct code from paired timings: the median of the per-repeat
/// ratios chain/direct - 1 (pairs run back to back, so drift between repeats cancels), and the
/// smallest and largest of them.
fn overhead(chain: &[f64], direct: &[f64]) -> (f64, f64, f64) {
    let mut r: Vec<f64> = chain.iter().zip(direct).map(|(c, d)| c / d - 1.0).collect();
    let lo = r.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = r.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (super::bench_rays::median(&mut r), lo, hi)
}

/// Primary-ray and full-path throughput, through the stock chain and direct: every
/// measurement `--repeats` times, interleaved; the fastest runs and the paired ratios printed.
fn bench_throughput(args: &BenchArgs) -> Result<(), CliError> {
    let t0 = Instant::now();
    let job = prepare(args)?;
    let (width, height) = job.size;
    let triangles = job.scene.triangles.len();
    let camera = job
        .scene
        .camera
        .info(width, height)
        .map_err(CliError::input)?;
    // The scene's own settings (depth, integrator, [render.set]), as `render` uses them.
    let engine = Engine::new(job.scene, job.settings);
    println!(
        "scene {} ({triangles} triangles), {width}x{height}, integrator {}, max depth {}, {} \
         frames per run, {} interleaved repeats, setup {:.2} s",
        args.scene,
        engine.settings.integrator.name(),
        engine.settings.max_depth,
        args.frames,
        args.repeats,
        t0.elapsed().as_secs_f64()
    );
    let mut chain = load_preset(&job.registry, "stock")?
        .create(0, &[])
        .map_err(CliError::input)?;
    let buffers = SharedBuffers::default();
    let mut fb = Framebuffer::new(width, height);
    let env = Frames::new(&engine, &buffers, fb.shared().view(), camera);
    let rays = f64::from(width) * f64::from(height) * f64::from(args.frames);
    println!(
        "{:>7} | {:>13} {:>14} {:>9} {:>22} | {:>11} {:>12} {:>9} {:>22}",
        "threads",
        "primary chain",
        "primary direct",
        "overhead",
        "paired overhead",
        "paths chain",
        "paths direct",
        "overhead",
        "paired overhead"
    );
    println!(
        "{:>7} | {:>13} {:>14} {:>9} {:>22} | {:>11} {:>12} {:>9} {:>22}",
        "",
        "Mrays/s",
        "Mrays/s",
        "fastest",
        "median [min, max]",
        "Msamples/s",
        "Msamples/s",
        "fastest",
        "median [min, max]"
    );
    let mut base: Option<(f64, f64)> = None;
    for &threads in &args.threads {
        // [chain primary, direct primary, chain paths, direct paths] per repeat.
        let mut t: [Vec<f64>; 4] = Default::default();
        for repeat in 0..args.repeats {
            let (raygen, trace) = (&chain.raygen, &chain.trace);
            let chain_primary = || {
                time_tiles(threads, width, height, args.frames, |tile, frame| {
                    let ctx = env.ctx(frame);
                    stage_call(raygen, &ctx, tile)?;
                    stage_call(trace, &ctx, tile)
                })
            };
            let direct_primary = || {
                time_tiles(threads, width, height, args.frames, |tile, frame| {
                    direct_rays(&env.ctx(frame).info, tile);
                    for p in 0..PACKS_PER_TILE {
                        let mask = tile.inside_mask(p);
                        engine.trace_pack(&tile.rays[p], &mut tile.hits[p], mask);
                    }
                    Ok(())
                })
            };
            // Alternate which of a pair runs first, so a warm-up or a trend in the machine's
            // speed does not favour one side.
            let first = repeat % 2 == 0;
            if first {
                t[0].push(chain_primary()?);
                t[1].push(direct_primary()?);
            } else {
                t[1].push(direct_primary()?);
                t[0].push(chain_primary()?);
            }
            let mut chain_paths = || {
                render_frames(
                    &engine,
                    &mut chain,
                    (width, height),
                    threads,
                    args.frames,
                    |_, _| {},
                )
                .map(|o| o.seconds)
            };
            if first {
                t[2].push(chain_paths()?);
                t[3].push(direct_paths(&env, threads, args.frames)?);
            } else {
                t[3].push(direct_paths(&env, threads, args.frames)?);
                t[2].push(chain_paths()?);
            }
        }
        // The fastest run of each: interference from the rest of the machine only ever adds
        // time, so the minima are the most stable figures (the paired ratios show the spread).
        let fastest = |v: &[f64]| v.iter().copied().fold(f64::INFINITY, f64::min);
        let mp = |v: &[f64]| rays / fastest(v) / 1e6;
        let best =
            |c: &[f64], d: &[f64]| format!("{:+.1}%", 100.0 * (fastest(c) / fastest(d) - 1.0));
        let pct = |(m, lo, hi): (f64, f64, f64)| {
            format!(
                "{:+.1}% [{:+.1}, {:+.1}]",
                100.0 * m,
                100.0 * lo,
                100.0 * hi
            )
        };
        println!(
            "{threads:>7} | {:>13.2} {:>14.2} {:>9} {:>22} | {:>11.3} {:>12.3} {:>9} {:>22}",
            mp(&t[0]),
            mp(&t[1]),
            best(&t[0], &t[1]),
            pct(overhead(&t[0], &t[1])),
            mp(&t[2]),
            mp(&t[3]),
            best(&t[2], &t[3]),
            pct(overhead(&t[2], &t[3])),
        );
        let (p, c) = (fastest(&t[0]), fastest(&t[2]));
        match base {
            None => base = Some((p, c)),
            Some((p1, c1)) => println!(
                "{:>7} | scaling vs first row: primary {:.2}x, paths {:.2}x",
                "",
                p1 / p,
                c1 / c
            ),
        }
    }
    println!(
        "(overhead fastest = fastest chain run / fastest direct run - 1; paired = chain / direct - 1 \
         per repeat; rates are of the fastest runs; the chain's paths include accumulation into \
         the framebuffer)"
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A stage failure inside a timed loop is the measurement's error, not a faster time.
    #[test]
    fn a_failing_tile_fails_the_timing() {
        let e = time_tiles(2, 64, 64, 3, |tile, frame| {
            if frame == 1 && tile.index == 2 {
                Err("shade failed on purpose".into())
            } else {
                Ok(())
            }
        })
        .unwrap_err();
        assert_eq!(e.code, 1);
        assert!(
            e.message.contains("frame 1: shade failed on purpose"),
            "{}",
            e.message
        );
        assert!(time_tiles(2, 64, 64, 3, |_, _| Ok(())).is_ok());
    }

    #[test]
    fn overhead_is_the_median_of_paired_ratios() {
        // Pairs drift together; the ratios are 1.02, 1.10, 1.04 whatever the drift.
        let chain = [1.02, 2.2, 1.04];
        let direct = [1.0, 2.0, 1.0];
        let (m, lo, hi) = overhead(&chain, &direct);
        assert!((m - 0.04).abs() < 1e-12, "{m}");
        assert!(
            (lo - 0.02).abs() < 1e-12 && (hi - 0.10).abs() < 1e-12,
            "{lo} {hi}"
        );
        assert_eq!(
            super::super::bench_rays::median(&mut [3.0, 1.0, 2.0, 10.0]),
            2.5
        );
    }
}
