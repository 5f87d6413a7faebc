//! Provides the stock RayGeneration stage: one jittered primary ray per pixel per frame, exactly
//! as thesis 7.1/7.2 build them (camera axes, step vectors, view-plane top-left corner).
//!
//! Its one parameter, `jitter`, is declared in [`manifest`]; `tessera plugins stock-raygen` and
//! `docs/plugins.md` print the table generated from that declaration.
//!
//! ```text
//! tessera render --raygen stock-raygen --set raygen.jitter=false
//! tessera render assets/scenes/cornell.toml --set jitter_sampler=sobol
//! ```
//!
//! Deviation from the thesis's printed formulas: they add `Rand() * 2 * v_X` (and
//! `(1 + Rand()) * 2 * v_X`) to the pack position, which would scatter a pixel's ray over two
//! pixels and into the neighbouring pack. The prose says a ray is jittered "inside the area of the
//! pixel", so lane `l` uses `(dx + Rand()) * v_X` with `dx = l & 1` (and likewise for y).

use tessera_sdk::prelude::*;

/// The stock RayGeneration.
pub struct StockRayGen {
    jitter: bool,
    sequence: SamplerKind,
}

impl TileStage for StockRayGen {
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        let info = &ctx.info;
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            let rays = &mut tile.rays[pack];
            for lane in 0..LANES {
                if inside & (1 << lane) == 0 {
                    rays.set_null(lane);
                    continue;
                }
                let (x, y) = lane_pixel(tile.x0, tile.y0, pack, lane);
                let (origin, direction) = if self.jitter {
                    info.jittered_primary_ray_with(self.sequence, x, y)
                } else {
                    info.camera.primary_ray(x as f32 + 0.5, y as f32 + 0.5)
                };
                rays.set(lane, origin, direction);
            }
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new(
        "stock-raygen",
        env!("CARGO_PKG_VERSION"),
        StageKind::RayGeneration,
    )
    .doc("One jittered primary ray per pixel and frame (thesis 7.1/7.2).")
    .param(
        "jitter",
        Value::Bool(true),
        "Jitter each ray uniformly inside its pixel; false shoots through pixel centres.",
    )
    .param(
        "jitter_sampler",
        Value::Text("independent".into()),
        "Sequence of the jitter: independent (the thesis's Rand()) or sobol (stratified: \
         a pixel's first 2^k frames cover it as a (0,k,2)-net).",
    )
    .build()
}

/// Builds the stage from its parameters.
pub fn create(params: &Params<'_>) -> Result<StockRayGen, PluginError> {
    Ok(StockRayGen {
        jitter: params.bool("jitter")?,
        sequence: params.sampler("jitter_sampler")?,
    })
}

tessera_sdk::export_stage!(manifest: manifest, create: create);
