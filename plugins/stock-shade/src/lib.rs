//! Provides the stock Shade stage: asks the engine for the full path contribution of every
//! in-image lane (bounces, a shadow ray to the frame's light, background), like RenderGin's Shade
//! state (thesis Abb. 38), and emits one sample per lane.
//!
//! It has no parameters and does not declare `HANDLES_NULL_RAYS`: a NULL lane inside the image
//! would get the background as its sample, which is why the host refuses it after a RayGeneration
//! that emits NULL rays.
//!
//! ```text
//! tessera render --shade stock-shade
//! ```

use tessera_sdk::prelude::*;

/// The stock Shade.
pub struct StockShade;

impl TileStage for StockShade {
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        for pack in 0..PACKS_PER_TILE {
            let mask = tile.inside_mask(pack);
            let query = ctx.shade_query(tile, pack);
            let out = &mut tile.samples[pack];
            out.has_sample = 0;
            ctx.engine
                .shade(&query, &tile.rays[pack], &tile.hits[pack], out, mask);
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new("stock-shade", env!("CARGO_PKG_VERSION"), StageKind::Shade)
        .doc("Full path contribution of every in-image lane through the engine.")
        .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<StockShade, PluginError> {
    Ok(StockShade)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);
