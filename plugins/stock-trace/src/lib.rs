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
        .example(
            "tessera render assets/scenes/cornell.toml --trace stock-trace",
            "The default chain with its Trace named explicitly.",
        )
        .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<StockTrace, PluginError> {
    Ok(StockTrace)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};

    #[test]
    fn in_image_lanes_get_the_closest_hit_of_a_floor() {
        // A floor at y = 0 seen from height 1, looking at the horizon: the lower half hits it
        // at t = 1 / -d.y (relative error below 1e-6), the upper half misses.
        let engine = FakeEngine::new().hit(|o, d| (o.y > 0.0 && d.y < 0.0).then(|| -o.y / d.y));
        let fb = TestFramebuffer::new(40, 30);
        let ctx = FrameBuilder::new(40, 30)
            .look_at(Vec3::Y, Vec3::new(0.0, 1.0, -1.0), 60.0)
            .context(&engine, &fb);
        let out = run_frame(&mut StockTrace, StageKind::Trace, &ctx).unwrap();
        let mut hits = 0;
        for y in 0..30 {
            for x in 0..40 {
                let px = out.pixel(x, y);
                match px.t {
                    Some(t) => {
                        let expected = -px.origin.y / px.direction.y;
                        assert!((t - expected).abs() <= 1e-6 * expected, "({x}, {y})");
                        hits += 1;
                    }
                    None => assert!(px.direction.y >= 0.0, "({x}, {y}) missed the floor"),
                }
            }
        }
        assert_eq!(hits, 40 * 15, "the lower half");
    }
}
