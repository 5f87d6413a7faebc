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
    .example(
        "tessera render assets/scenes/cornell.toml --raygen adaptive-raygen --trace adaptive-trace --shade adaptive-shade",
        "The adaptive chain stage by stage; deactivated pixels keep their value.",
    )
    .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<AdaptiveShade, PluginError> {
    Ok(AdaptiveShade)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::testing::{FakeEngine, FrameBuilder, TestFramebuffer};

    #[test]
    fn null_lanes_get_no_sample_and_live_lanes_the_engines() {
        let engine = FakeEngine::new().background(|_| Vec3::splat(0.7));
        let fb = TestFramebuffer::new(40, 32);
        let ctx = FrameBuilder::new(40, 32).context(&engine, &fb);
        let mut tile = ctx.tile(1); // 8 x 32 pixels: packs with x >= 4 lie outside
        ctx.primary_rays(&mut tile);
        ctx.trace(&mut tile);
        tile.rays[0].set_null(3);
        tile.rays[16] = RayPack::NULL;
        // Stale samples from an earlier stage must not survive.
        tile.samples[16].has_sample = ALL_LANES;
        ctx.process_tile(&AdaptiveShade, &mut tile).unwrap();
        assert_eq!(tile.samples[0].has_sample, 0b0111);
        assert_eq!(tile.samples[0].get(0), Vec3::splat(0.7));
        assert_eq!(tile.samples[16].has_sample, 0);
        assert_eq!(tile.samples[1].has_sample, ALL_LANES);
        assert_eq!(tile.samples[4].has_sample, 0, "outside the image");
    }
}
