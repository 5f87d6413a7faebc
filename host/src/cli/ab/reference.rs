//! Provides the reference image errors are measured against: a user EXR, or a stock render
//! with many samples cached by a hash of everything that changes its pixels (scene file,
//! resolution, samples, seed, depths, integrator, effects). Never an adaptive render.

use std::fmt::Write as _;
use std::path::PathBuf;

use super::experiment::preset;
use super::AbArgs;
use crate::chain::{self, Registry, RenderLimits};
use crate::cli::CliError;
use crate::engine::Engine;
use crate::film::{output, Framebuffer};

/// FNV-1a of `bytes`, continuing from `h`.
fn hash(bytes: &[u8], mut h: u64) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

/// The reference image: a user EXR or a cached stock render.
pub(super) fn reference(
    args: &AbArgs,
    engine: &Engine,
    registry: &Registry,
    width: u32,
    height: u32,
    spp: u32,
    log: &mut String,
) -> Result<Vec<[f32; 3]>, CliError> {
    if let Some(p) = &args.reference {
        let img = crate::film::exr::read_exr(p).map_err(CliError::input)?;
        if (img.width, img.height) != (width as usize, height as usize) {
            return Err(CliError::input(format!(
                "{}: reference is {}x{}, the render is {width}x{height}",
                p.display(),
                img.width,
                img.height
            )));
        }
        let _ = writeln!(log, "reference: {} (user supplied)", p.display());
        return Ok(img.rgb);
    }
    let scene_bytes =
        std::fs::read(&args.scene).unwrap_or_else(|_| args.scene.clone().into_bytes());
    let mut h = hash(&scene_bytes, 0xcbf2_9ce4_8422_2325);
    h = hash(
        format!(
            "{width}x{height}:{spp}:{}:{}:{}:{}:{}",
            args.seed,
            engine.settings.max_depth,
            engine.settings.rr_depth,
            engine.settings.integrator.name(),
            engine.effects.names().join("+")
        )
        .as_bytes(),
        h,
    );
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir)
        .join("tessera/references");
    let file = cache.join(format!("{h:016x}.exr"));
    if let Ok(img) = crate::film::exr::read_exr(&file) {
        if (img.width, img.height) == (width as usize, height as usize) {
            let _ = writeln!(
                log,
                "reference: cached {} ({spp} spp stock)",
                file.display()
            );
            return Ok(img.rgb);
        }
    }
    let mut chain =
        chain::build_chain(registry, &preset("stock")?, &[], &[]).map_err(CliError::input)?;
    let mut fb = Framebuffer::new(width, height);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let outcome = chain::render(
        engine,
        &mut chain,
        &mut fb,
        threads,
        RenderLimits::frames(spp),
        |_, _, _| {},
    )
    .map_err(CliError::runtime)?;
    std::fs::create_dir_all(&cache)
        .map_err(|e| CliError::runtime(format!("{}: {e}", cache.display())))?;
    output::write_exr(&file, &fb).map_err(CliError::runtime)?;
    let _ = writeln!(
        log,
        "reference: rendered {spp} spp stock in {:.1} s, cached as {}",
        outcome.seconds,
        file.display()
    );
    Ok(fb.colors().iter().map(|c| [c[0], c[1], c[2]]).collect())
}
