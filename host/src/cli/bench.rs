//! Provides `tessera bench`: primary-ray Mrays/s and full-path samples/s, through the loaded
//! stock plugin chain and by calling the engine directly with the same rays, for each thread
//! count. A benchmark, not a test: it prints figures and asserts nothing.

use std::time::Instant;

use rayon::prelude::*;
use tessera_sdk::abi::{
    FrameContext, FrameInfo, RayPack, ShadeQuery, Tile, LANES, PACKS_PER_TILE, TILE_SIZE,
};
use tessera_sdk::prelude::lane_pixel;
use tessera_sdk::sampler::{sample_1d, DIM_JITTER_X, DIM_JITTER_Y};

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
            (0..count)
                .into_par_iter()
                .for_each_init(Tile::empty, |tile, i| {
                    tile.index = i;
                    tile.x0 = (i % tiles_x) * TILE_SIZE;
                    tile.y0 = (i / tiles_x) * TILE_SIZE;
                    tile.width = (width - tile.x0).min(TILE_SIZE);
                    tile.height = (height - tile.y0).min(TILE_SIZE);
                    f(tile, frame);
                })
        });
    }
    Ok(start.elapsed().as_secs_f64())
}

/// The stock raygen's rays, made by host code (the "direct" reference).
fn direct_rays(info: &FrameInfo, tile: &mut Tile, frame: u32) {
    for pack in 0..PACKS_PER_TILE {
        let inside = tile.inside_mask(pack);
        let rays = &mut tile.rays[pack];
        *rays = RayPack::NULL;
        for lane in 0..LANES {
            if inside & (1 << lane) == 0 {
                continue;
            }
            let (x, y) = lane_pixel(tile.x0, tile.y0, pack, lane);
            let pixel = y * info.width + x;
            let jx = sample_1d(info.seed, pixel, frame, DIM_JITTER_X);
            let jy = sample_1d(info.seed, pixel, frame, DIM_JITTER_Y);
            let (o, d) = info.camera.primary_ray(x as f32 + jx, y as f32 + jy);
            rays.set(lane, o, d);
        }
    }
}

/// Runs `tessera bench`.
pub fn run(args: BenchArgs) -> Result<(), CliError> {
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
    let info = |frame: u32| FrameInfo {
        frame,
        epoch: 0,
        seed: 0,
        width,
        height,
        tiles_x: width.div_ceil(TILE_SIZE),
        tiles_y: height.div_ceil(TILE_SIZE),
        light_count: engine.light_count(),
        light: engine.light_for_frame(frame),
        camera,
    };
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
            direct_rays(&info(frame), tile, frame);
            for p in 0..PACKS_PER_TILE {
                let mask = tile.inside_mask(p);
                engine.trace_pack(&tile.rays[p], &mut tile.hits[p], mask);
            }
        })?;
        let direct_paths = time_tiles(threads, width, height, args.frames, |tile, frame| {
            let fi = info(frame);
            direct_rays(&fi, tile, frame);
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
        })?;
        fb.clear();
        let limits = chain::RenderLimits {
            frames: args.frames,
            until_converged: false,
            time_limit: None,
            camera_change_at: None,
        };
        let outcome = chain::render(&engine, &mut chain, &mut fb, threads, limits, |_, _| {})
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
