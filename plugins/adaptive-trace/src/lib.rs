//! Provides the adaptive Trace (thesis 7.6): builds each pack's lane mask from the non-NULL ray
//! directions and skips packs whose four lanes are all NULL rays, so deactivated pixels cost no
//! intersection work.
//!
//! No parameters. Declares `HANDLES_NULL_RAYS`.
//!
//! ```text
//! tessera render --chain adaptive            # all three adaptive stages
//! tessera render --raygen adaptive-raygen --trace adaptive-trace --shade adaptive-shade
//! ```

use tessera_sdk::prelude::*;

/// The adaptive Trace.
pub struct AdaptiveTrace;

impl TileStage for AdaptiveTrace {
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        for pack in 0..PACKS_PER_TILE {
            let mask = tile.rays[pack].live_mask() & tile.inside_mask(pack);
            if mask == 0 {
                tile.hits[pack].valid = 0;
                continue;
            }
            ctx.engine
                .trace(&tile.rays[pack], &mut tile.hits[pack], mask);
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new(
        "adaptive-trace",
        env!("CARGO_PKG_VERSION"),
        StageKind::Trace,
    )
    .doc("Masked Trace: skips NULL-ray lanes and all-NULL packs (thesis 7.6).")
    .capabilities(Capabilities::HANDLES_NULL_RAYS)
    .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<AdaptiveTrace, PluginError> {
    Ok(AdaptiveTrace)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);
