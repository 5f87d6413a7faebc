//! Provides a RayGeneration built against tessera-sdk 0.1.0: one jittered primary ray per
//! pixel, the stock RayGeneration's rays, so a current host must render it bit-identically to
//! `stock-raygen`.

use tessera_sdk::prelude::*;

/// The stage.
pub struct V010RayGen;

impl TileStage for V010RayGen {
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            for lane in 0..LANES {
                if inside & (1 << lane) == 0 {
                    tile.rays[pack].set_null(lane);
                    continue;
                }
                let (x, y) = lane_pixel(tile.x0, tile.y0, pack, lane);
                let (o, d) = ctx.info.jittered_primary_ray(x, y);
                tile.rays[pack].set(lane, o, d);
            }
        }
        Ok(())
    }
}

fn manifest() -> Manifest {
    ManifestBuilder::new(
        "fixture-v010-raygen",
        env!("CARGO_PKG_VERSION"),
        StageKind::RayGeneration,
    )
    .doc("The stock rays, from a plugin built against tessera-sdk 0.1.0.")
    .param("unused", Value::Int(3), "A parameter, so the schema crosses the ABI too.")
    .build()
}

fn create(_params: &Params<'_>) -> Result<V010RayGen, PluginError> {
    Ok(V010RayGen)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);
