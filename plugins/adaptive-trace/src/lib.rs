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
    .example(
        "tessera render assets/scenes/cornell.toml --chain adaptive",
        "All three adaptive stages; the Trace skips NULL-ray lanes.",
    )
    .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<AdaptiveTrace, PluginError> {
    Ok(AdaptiveTrace)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::testing::{FakeEngine, FrameBuilder, TestFramebuffer};

    #[test]
    fn null_lanes_and_all_null_packs_get_no_hit_and_live_lanes_the_engines() {
        // Every ray hits a wall at distance 2 (in units of its direction).
        let engine = FakeEngine::new().hit(|_, _| Some(2.0));
        let fb = TestFramebuffer::new(32, 32);
        let ctx = FrameBuilder::new(32, 32).context(&engine, &fb);
        let mut tile = ctx.tile(0);
        ctx.primary_rays(&mut tile);
        // Pack 0: lanes 1 and 2 NULL; pack 1: all NULL, with stale hits that must be cleared.
        tile.rays[0].set_null(1);
        tile.rays[0].set_null(2);
        tile.rays[1] = RayPack::NULL;
        tile.hits[1].valid = ALL_LANES;
        ctx.process_tile(&AdaptiveTrace, &mut tile).unwrap();
        assert_eq!(tile.hits[0].valid, 0b1001);
        assert_eq!((tile.hits[0].t[0], tile.hits[0].t[3]), (2.0, 2.0));
        assert_eq!(tile.hits[1].valid, 0);
        assert!((2..PACKS_PER_TILE).all(|p| tile.hits[p].valid == ALL_LANES));
    }
}
