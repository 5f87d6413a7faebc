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
        .example(
            "tessera render assets/scenes/cornell.toml --shade stock-shade",
            "The default chain with its Shade named explicitly.",
        )
        .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<StockShade, PluginError> {
    Ok(StockShade)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};

    #[test]
    fn every_in_image_lane_gets_the_engines_path_contribution() {
        // The fake engine's shade: albedo for a hit, background for a miss.
        let engine = FakeEngine::new()
            .hit(|o, d| (o.y > 0.0 && d.y < 0.0).then(|| -o.y / d.y))
            .albedo(Vec3::new(0.2, 0.4, 0.6))
            .background(|_| Vec3::splat(0.9));
        let fb = TestFramebuffer::new(35, 30);
        let ctx = FrameBuilder::new(35, 30)
            .look_at(Vec3::Y, Vec3::new(0.0, 1.0, -1.0), 60.0)
            .context(&engine, &fb);
        let out = run_frame(&mut StockShade, StageKind::Shade, &ctx).unwrap();
        assert_eq!(out.count(), 35 * 30);
        for y in 0..30 {
            for x in 0..35 {
                let px = out.pixel(x, y);
                let want = if px.t.is_some() {
                    Vec3::new(0.2, 0.4, 0.6)
                } else {
                    Vec3::splat(0.9)
                };
                assert_eq!(px.sample, Some(want), "({x}, {y})");
            }
        }
    }
}
