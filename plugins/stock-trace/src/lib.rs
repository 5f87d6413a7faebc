//! Provides the stock Trace stage: asks the engine for the closest hit of every in-image lane of
//! every pack, like RenderGin's Trace state (thesis Abb. 37).
//!
//! It has no parameters and does not declare `HANDLES_NULL_RAYS`: it traces every lane inside
//! the image, so a chain whose RayGeneration emits NULL rays must use a masked Trace instead.
//!
//! ```text
//! tessera render --trace stock-trace
//! ```

use tessera_sdk::prelude::*;

/// The stock Trace.
pub struct StockTrace;

impl TileStage for StockTrace {
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        for pack in 0..PACKS_PER_TILE {
            let mask = tile.inside_mask(pack);
            ctx.engine
                .trace(&tile.rays[pack], &mut tile.hits[pack], mask);
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new("stock-trace", env!("CARGO_PKG_VERSION"), StageKind::Trace)
        .doc("Closest hit of every in-image lane through the engine's BVH.")
        .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<StockTrace, PluginError> {
    Ok(StockTrace)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);
