//! Provides `tessera bench rays`: Mrays/s of the engine's own traversal (closest hit and
//! occlusion) on fixed ray sets, with no ray generation or shading in the timing; with the
//! `embree` cargo feature, the same rays through Embree 3 in the same run, side by side.
//!
//! Ray sets: `primary` (the scene camera's pixel-centre rays in tile and 2x2-pack order, as the
//! renderer traces them), `incoherent` (uniform origins in the scene's bounding box, uniform
//! directions) and `bounce` (one recorded cosine-distributed bounce from each primary hit).
//! Measurements are interleaved (every variant once per repeat) and the median of the repeats
//! is printed, so drift on a shared machine hits every variant alike. A benchmark, not a test:
//! it prints figures and asserts nothing about speed.

use std::io::{Read, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::Vec3;
use rayon::prelude::*;
use tessera_sdk::abi::{PACKS_PER_TILE, TILE_SIZE};
use tessera_sdk::prelude::lane_pixel;

use super::{parse_resolution, CliError};
use crate::engine::{offset_ray_origin, Accel, Hit};
use crate::scene;

#[cfg(feature = "embree")]
mod embree;

/// Arguments of `tessera bench rays`.
#[derive(clap::Args, Debug)]
pub struct RaysArgs {
    /// Scene (built-in name or mesh file); a mesh is framed automatically.
    #[arg(
        value_name = "SCENE",
        default_value = "assets/meshes/dragon_vrip.ply.gz"
    )]
    pub scene: String,
    /// Image size of the primary set (and so the size of the others).
    #[arg(long, value_name = "WxH", value_parser = parse_resolution, default_value = "512x512")]
    pub resolution: (u32, u32),
    /// Thread counts to measure, comma-separated.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "1,2"
    )]
    pub threads: Vec<usize>,
    /// Ray sets to measure, comma-separated: primary, incoherent, bounce.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "primary,incoherent,bounce"
    )]
    pub sets: Vec<String>,
    /// Interleaved repeats per measurement; the median is printed.
    #[arg(long, value_name = "N", default_value_t = 5)]
    pub repeats: u32,
    /// Also write each ray set to DIR/<set>.rays (format: see `write_rays`).
    // The doc is also the `--help` text, where `<set>` is meant literally.
    #[allow(rustdoc::invalid_html_tags)]
    #[arg(long, value_name = "DIR")]
    pub dump: Option<PathBuf>,
    /// Measure the rays of this file (written by `--dump`) instead of the generated sets.
    #[arg(long, value_name = "FILE", conflicts_with = "sets")]
    pub load: Option<PathBuf>,
}

/// One ray of a set: origin and direction, t in (0, inf).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BenchRay {
    /// Origin.
    pub origin: Vec3,
    /// Direction (not necessarily unit length).
    pub direction: Vec3,
}

/// A named ray set; in `coherent` sets consecutive groups of four rays are 2x2 pixel packs,
/// which the benchmark also traces as packs traversing the BVH together.
pub struct RaySet {
    /// Name (primary, incoherent, bounce or the loaded file's stem).
    pub name: String,
    /// The rays.
    pub rays: Vec<BenchRay>,
    /// Whether consecutive groups of four rays are 2x2 pixel packs.
    pub coherent: bool,
}

/// A small deterministic generator (SplitMix64) for the random sets.
struct SplitMix(u64);

impl SplitMix {
    fn next_f32(&mut self) -> f32 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 40) as f32 / (1u64 << 24) as f32
    }

    fn unit_vector(&mut self) -> Vec3 {
        let z = 1.0 - 2.0 * self.next_f32();
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = std::f32::consts::TAU * self.next_f32();
        Vec3::new(r * phi.cos(), r * phi.sin(), z)
    }
}

/// The camera's pixel-centre rays, tile by tile and 2x2 pack by pack (the renderer's order).
fn primary_set(scene: &scene::Scene, (width, height): (u32, u32)) -> Result<RaySet, CliError> {
    let camera = scene.camera.info(width, height).map_err(CliError::input)?;
    let mut rays = Vec::with_capacity(width as usize * height as usize);
    for ty in (0..height).step_by(TILE_SIZE as usize) {
        for tx in (0..width).step_by(TILE_SIZE as usize) {
            for pack in 0..PACKS_PER_TILE {
                for lane in 0..4 {
                    let (x, y) = lane_pixel(tx, ty, pack, lane);
                    if x < width && y < height {
                        let (origin, direction) =
                            camera.primary_ray(x as f32 + 0.5, y as f32 + 0.5);
                        rays.push(BenchRay { origin, direction });
                    }
                }
            }
        }
    }
    Ok(RaySet {
        name: "primary".into(),
        rays,
        coherent: true,
    })
}

/// `count` rays with uniform origins in the scene's bounding box and uniform directions.
fn incoherent_set(scene: &scene::Scene, count: usize) -> RaySet {
    let (lo, hi) = scene.triangles.iter().flatten().fold(
        (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
        |(lo, hi), v| (lo.min(*v), hi.max(*v)),
    );
    let mut rng = SplitMix(12);
    let rays = (0..count)
        .map(|_| {
            let u = Vec3::new(rng.next_f32(), rng.next_f32(), rng.next_f32());
            BenchRay {
                origin: lo + (hi - lo) * u,
                direction: rng.unit_vector(),
            }
        })
        .collect();
    RaySet {
        name: "incoherent".into(),
        rays,
        coherent: false,
    }
}

/// One cosine-distributed bounce from every primary hit, leaving the surface as the kernel's
/// bounces do (offset origin on the side of the new direction).
fn bounce_set(accel: &Accel, scene: &scene::Scene, primary: &RaySet) -> RaySet {
    let mut rng = SplitMix(34);
    let mut rays = Vec::new();
    for r in &primary.rays {
        let Some(h) = accel.closest(r.origin, r.direction, f32::INFINITY) else {
            continue;
        };
        let tri = &scene.triangles[h.prim as usize];
        let mut n = scene::face_normal(tri);
        if n.dot(r.direction) > 0.0 {
            n = -n;
        }
        let p = tri[0] * (1.0 - h.u - h.v) + tri[1] * h.u + tri[2] * h.v;
        // Cosine-weighted: a uniform point on the unit sphere around the normal's tip.
        let d = (n + rng.unit_vector()).normalize_or(n);
        rays.push(BenchRay {
            origin: offset_ray_origin(p, n),
            direction: d,
        });
    }
    RaySet {
        name: "bounce".into(),
        rays,
        coherent: false,
    }
}

const MAGIC: &[u8; 8] = b"TSRAYS01";

/// Writes `set` to `path`: the 8 bytes `TSRAYS01`, a flag byte (1 = coherent 2x2 packs), the
/// ray count as u64, then per ray origin xyz and direction xyz as f32, all little-endian.
pub fn write_rays(path: &Path, set: &RaySet) -> std::io::Result<()> {
    let mut out = Vec::with_capacity(17 + set.rays.len() * 24);
    out.extend_from_slice(MAGIC);
    out.push(u8::from(set.coherent));
    out.extend_from_slice(&(set.rays.len() as u64).to_le_bytes());
    for r in &set.rays {
        for c in r
            .origin
            .to_array()
            .into_iter()
            .chain(r.direction.to_array())
        {
            out.extend_from_slice(&c.to_le_bytes());
        }
    }
    let tmp = path.with_extension("rays.part");
    std::fs::File::create(&tmp)?.write_all(&out)?;
    std::fs::rename(&tmp, path)
}

/// Reads a file written by [`write_rays`]; the error names the cause.
pub fn read_rays(path: &Path) -> Result<RaySet, String> {
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|mut f| f.read_to_end(&mut bytes))
        .map_err(|e| e.to_string())?;
    if bytes.len() < 17 || &bytes[..8] != MAGIC {
        return Err("not a tessera ray file (no TSRAYS01 header)".into());
    }
    let count = u64::from_le_bytes(bytes[9..17].try_into().expect("8 bytes"));
    let body = &bytes[17..];
    if count == 0 || body.len() as u64 != count.saturating_mul(24) {
        return Err(format!(
            "header says {count} rays but the file holds {} bytes of rays",
            body.len()
        ));
    }
    let f = |i: usize| f32::from_le_bytes(body[i * 4..i * 4 + 4].try_into().expect("4 bytes"));
    let rays: Vec<BenchRay> = (0..count as usize)
        .map(|r| BenchRay {
            origin: Vec3::new(f(r * 6), f(r * 6 + 1), f(r * 6 + 2)),
            direction: Vec3::new(f(r * 6 + 3), f(r * 6 + 4), f(r * 6 + 5)),
        })
        .collect();
    if rays
        .iter()
        .any(|r| !r.origin.is_finite() || !r.direction.is_finite())
    {
        return Err("a ray has a non-finite coordinate".into());
    }
    let name = path
        .file_stem()
        .map_or("loaded".into(), |s| s.to_string_lossy().into_owned());
    Ok(RaySet {
        name,
        rays,
        coherent: bytes[8] == 1,
    })
}

/// Rays per work item of the thread pool (a multiple of 16 so packets never straddle).
const CHUNK: usize = 1024;

/// What one traversal variant writes per ray: t of the closest hit (inf = miss), or
/// [`occlusion_value`].
pub type Results = Vec<f32>;

/// Traces `rays` with `f(chunk, out)` on `pool`; returns seconds.
fn timed(
    pool: &rayon::ThreadPool,
    rays: &[BenchRay],
    out: &mut Results,
    f: &(dyn Fn(&[BenchRay], &mut [f32]) + Sync),
) -> f64 {
    out.resize(rays.len(), 0.0);
    let start = Instant::now();
    pool.install(|| {
        rays.par_chunks(CHUNK)
            .zip(out.par_chunks_mut(CHUNK))
            .for_each(|(r, o)| f(r, o));
    });
    start.elapsed().as_secs_f64()
}

/// How the engine traces a set's closest hits.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Closest {
    /// One ray at a time, as the kernel traces bounces ([`Accel::closest`]).
    Single,
    /// One ray at a time without prefetching ([`Accel::closest_coherent`]).
    Coherent,
    /// 2x2 packs of consecutive rays traversing the BVH together ([`Accel::closest_pack`]), as
    /// `Engine::trace_pack` traces primary rays.
    Packs,
}

/// The engine's closest hits, traced the way `how` says.
fn tessera_closest(accel: &Accel, how: Closest, rays: &[BenchRay], out: &mut [f32]) {
    let t = |h: Option<Hit>| h.map_or(f32::INFINITY, |h| h.t);
    if how == Closest::Packs {
        for (r, o) in rays.chunks(4).zip(out.chunks_mut(4)) {
            let mut origins = [Vec3::ZERO; 4];
            let mut directions = [Vec3::ZERO; 4];
            for (i, ray) in r.iter().enumerate() {
                origins[i] = ray.origin;
                directions[i] = ray.direction;
            }
            let mask = (1u32 << r.len()) - 1;
            let hits = accel.closest_pack(&origins, &directions, mask);
            for (o, h) in o.iter_mut().zip(hits) {
                *o = t(h);
            }
        }
    } else if how == Closest::Coherent {
        for (r, o) in rays.iter().zip(out) {
            *o = t(accel.closest_coherent(r.origin, r.direction, f32::INFINITY));
        }
    } else {
        for (r, o) in rays.iter().zip(out) {
            *o = t(accel.closest(r.origin, r.direction, f32::INFINITY));
        }
    }
}

/// How an occlusion result is stored: 1 blocked, inf free (so [`agreement`] counts hit/miss).
pub fn occlusion_value(blocked: bool) -> f32 {
    if blocked {
        1.0
    } else {
        f32::INFINITY
    }
}

/// The engine's occlusion test (t_max = inf), one ray at a time as the kernel calls it.
fn tessera_occluded(accel: &Accel, rays: &[BenchRay], out: &mut [f32]) {
    for (r, o) in rays.iter().zip(out) {
        *o = occlusion_value(accel.occluded(r.origin, r.direction, f32::INFINITY));
    }
}

/// The median of `v` (not empty).
pub(super) fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// A traversal variant: label and tracing function.
type Variant<'a> = (
    &'static str,
    Box<dyn Fn(&[BenchRay], &mut [f32]) + Sync + 'a>,
);

/// Runs every variant `repeats` times, interleaved in alternating order, on `pool`; returns the
/// median seconds of each and the results of its last run.
fn measure(
    pool: &rayon::ThreadPool,
    rays: &[BenchRay],
    variants: &[Variant<'_>],
    repeats: u32,
) -> Vec<(f64, Results)> {
    let mut times = vec![Vec::new(); variants.len()];
    let mut results = vec![Results::new(); variants.len()];
    for repeat in 0..repeats {
        // Forwards in even repeats, backwards in odd ones. In a fixed order, the variant that
        // ran first in each repeat measured up to 1.3x slower on this VM, whichever variant it
        // was: 2x2 packs against single rays on the Cornell box came out 0.8x in one order and
        // 1.45x in the other.
        for k in 0..variants.len() {
            let i = if repeat % 2 == 0 {
                k
            } else {
                variants.len() - 1 - k
            };
            times[i].push(timed(pool, rays, &mut results[i], variants[i].1.as_ref()));
        }
    }
    times
        .iter_mut()
        .zip(results)
        .map(|(t, r)| (median(t), r))
        .collect()
}

/// Agreement of two closest-hit result lists: (hit/miss disagreements, hits whose t differ
/// by more than 1e-4 relative).
pub fn agreement(a: &[f32], b: &[f32]) -> (usize, usize) {
    let mut hit_miss = 0;
    let mut t_off = 0;
    for (&x, &y) in a.iter().zip(b) {
        match (x.is_finite(), y.is_finite()) {
            (true, true) => {
                if (x - y).abs() > 1e-4 * x.abs().max(y.abs()).max(1e-3) {
                    t_off += 1;
                }
            }
            (false, false) => {}
            _ => hit_miss += 1,
        }
    }
    (hit_miss, t_off)
}

/// The ray sets named in `args` (or loaded), checked before any is traced.
fn ray_sets(args: &RaysArgs, scene: &scene::Scene, accel: &Accel) -> Result<Vec<RaySet>, CliError> {
    if let Some(path) = &args.load {
        let set =
            read_rays(path).map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        return Ok(vec![set]);
    }
    for s in &args.sets {
        if !["primary", "incoherent", "bounce"].contains(&s.as_str()) {
            return Err(CliError::input(format!(
                "--sets {s}: unknown ray set (known: primary, incoherent, bounce)"
            )));
        }
    }
    let primary = primary_set(scene, args.resolution)?;
    let count = primary.rays.len();
    let mut sets = Vec::new();
    for s in &args.sets {
        sets.push(match s.as_str() {
            "incoherent" => incoherent_set(scene, count),
            "bounce" => bounce_set(accel, scene, &primary),
            _ => RaySet {
                name: primary.name.clone(),
                rays: primary.rays.clone(),
                coherent: true,
            },
        });
    }
    Ok(sets)
}

/// Runs `tessera bench rays`.
pub fn run(args: RaysArgs) -> Result<(), CliError> {
    if args.threads.is_empty() || args.threads.contains(&0) {
        return Err(CliError::input("--threads: 0 is not a thread count"));
    }
    if args.repeats == 0 {
        return Err(CliError::input("--repeats: give at least 1"));
    }
    if let Some(dir) = &args.dump {
        std::fs::create_dir_all(dir)
            .map_err(|e| CliError::input(format!("--dump {}: {e}", dir.display())))?;
    }
    let t0 = Instant::now();
    let scene = scene::load(&args.scene).map_err(CliError::input)?;
    if scene.triangles.is_empty() {
        return Err(CliError::input(format!("{}: no triangles", args.scene)));
    }
    let accel = Accel::build(&scene.triangles);
    let build = t0.elapsed().as_secs_f64();
    let sets = ray_sets(&args, &scene, &accel)?;
    #[cfg(feature = "embree")]
    let embree = embree::Embree::new(&scene.triangles).map_err(CliError::runtime)?;
    println!(
        "scene {} ({} triangles), load + build {build:.2} s; {} interleaved repeats, median; \
         traversal only (no ray generation, no shading)",
        args.scene,
        scene.triangles.len(),
        args.repeats,
    );
    #[cfg(not(feature = "embree"))]
    println!("(built without the `embree` feature: tessera only)");
    for set in &sets {
        if let Some(dir) = &args.dump {
            let path = dir.join(format!("{}.rays", set.name));
            write_rays(&path, set)
                .map_err(|e| CliError::runtime(format!("{}: {e}", path.display())))?;
            println!("wrote {} ({} rays)", path.display(), set.rays.len());
        }
        let coherent = set.coherent;
        let accel = &accel;
        // Primary rays as `Engine::trace_pack` traces them, the others as the kernel does.
        let how = if coherent {
            Closest::Packs
        } else {
            Closest::Single
        };
        let mut closest: Vec<Variant<'_>> = vec![
            (
                "tessera",
                Box::new(move |r: &[BenchRay], o: &mut [f32]| tessera_closest(accel, how, r, o)),
            ),
            #[cfg(feature = "embree")]
            (
                "embree",
                Box::new(|r: &[BenchRay], o: &mut [f32]| embree.closest1(r, o)),
            ),
            #[cfg(feature = "embree")]
            (
                "embree16",
                Box::new(|r: &[BenchRay], o: &mut [f32]| embree.closest16(r, o)),
            ),
        ];
        if coherent {
            // What the packs gain over single rays.
            closest.push((
                "tessera one ray at a time",
                Box::new(move |r: &[BenchRay], o: &mut [f32]| {
                    tessera_closest(accel, Closest::Coherent, r, o)
                }),
            ));
        }
        let occluded: Vec<Variant<'_>> = vec![
            (
                "tessera",
                Box::new(move |r: &[BenchRay], o: &mut [f32]| tessera_occluded(accel, r, o)),
            ),
            #[cfg(feature = "embree")]
            (
                "embree",
                Box::new(|r: &[BenchRay], o: &mut [f32]| embree.occluded1(r, o)),
            ),
            #[cfg(feature = "embree")]
            (
                "embree16",
                Box::new(|r: &[BenchRay], o: &mut [f32]| embree.occluded16(r, o)),
            ),
        ];
        println!(
            "{} set: {} rays ({})",
            set.name,
            set.rays.len(),
            if coherent {
                "2x2 packs of pixels, traversed together as renders trace them"
            } else {
                "incoherent"
            }
        );
        for &threads in &args.threads {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(CliError::runtime)?;
            for (query, variants) in [("closest", &closest), ("occlusion", &occluded)] {
                let m = measure(&pool, &set.rays, variants, args.repeats);
                report(&set.name, query, threads, &set.rays, variants, &m);
            }
        }
    }
    Ok(())
}

/// Prints one measurement: the script-readable line(s) and the agreement checks.
fn report(
    set: &str,
    query: &str,
    threads: usize,
    rays: &[BenchRay],
    variants: &[Variant<'_>],
    m: &[(f64, Results)],
) {
    let mrays = |s: f64| rays.len() as f64 / s / 1e6;
    let tessera = mrays(m[0].0);
    if !variants.iter().any(|(name, _)| name.starts_with("embree")) {
        println!("{set} {query} {threads}T: tessera {tessera:.2} Mrays/s");
    }
    for (i, (name, _)) in variants.iter().enumerate().skip(1) {
        let peer = mrays(m[i].0);
        if name.starts_with("tessera") {
            let (hit_miss, t_off) = agreement(&m[0].1, &m[i].1);
            println!(
                "    {name}: {peer:.2} Mrays/s ({:.2}x tessera's rate above); {hit_miss} differ in \
                 hit/miss, {t_off} in t",
                peer / tessera
            );
            continue;
        }
        let label = if *name == "embree" {
            String::new()
        } else {
            format!(" ({name})")
        };
        println!(
            "{set} {query}{label} {threads}T: tessera {tessera:.2} Mrays/s, embree {peer:.2} \
             Mrays/s, ratio {:.2}x",
            tessera / peer
        );
        let (hit_miss, t_off) = agreement(&m[0].1, &m[i].1);
        let hits = m[0].1.iter().filter(|t| t.is_finite()).count();
        println!(
            "    agreement with {name}: {hit_miss} of {} rays differ in hit/miss{}; {hits} hits",
            rays.len(),
            if query == "closest" {
                format!(", {t_off} hits differ in t by more than 1e-4 relative")
            } else {
                String::new()
            }
        );
    }
}
