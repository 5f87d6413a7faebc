//! Provides the adaptive Shade (thesis 7.7): shades only the lanes with a live ray and emits no
//! sample for NULL lanes, so a deactivated pixel keeps its value B_{n-1}(P) exactly (the host
//! leaves a pixel without a sample untouched, bit for bit).
//!
//! No parameters. Declares `HANDLES_NULL_RAYS`.
//!
//! ```text
//! tessera render --chain adaptive --until-converged
//! ```

use tessera_sdk::prelude::*;

/// The adaptive Shade.
pub struct AdaptiveShade;

impl TileStage for AdaptiveShade {
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        for pack in 0..PACKS_PER_TILE {
            let mask = tile.rays[pack].live_mask() & tile.inside_mask(pack);
            tile.samples[pack].has_sample = 0;
            if mask == 0 {
                continue;
            }
            let query = ctx.shade_query(tile, pack);
            ctx.engine.shade(
                &query,
                &tile.rays[pack],
                &tile.hits[pack],
                &mut tile.samples[pack],
                mask,
            );
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new(
        "adaptive-shade",
        env!("CARGO_PKG_VERSION"),
        StageKind::Shade,
    )
    .doc("Shades live lanes only; NULL lanes get no sample and keep their pixel (thesis 7.7).")
    .capabilities(Capabilities::HANDLES_NULL_RAYS)
    .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<AdaptiveShade, PluginError> {
    Ok(AdaptiveShade)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);
