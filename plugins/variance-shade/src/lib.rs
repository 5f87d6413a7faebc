//! Provides the variance chain's Shade: shades the lanes with a live ray (NULL lanes get no
//! sample and keep their pixel, as in `adaptive-shade`) and accumulates, per pixel and channel,
//! the sum of squared deviations from the running mean (Welford) into the shared buffer
//! `variance.m2`, from which `variance-raygen` estimates each pixel's error
//! (docs/variance-sampler.md).
//!
//! Memory: 12 bytes per pixel (`[f32; 3]`); time: a few flops per sample. Writes only its own
//! tile's pixels. No parameters. Declares `HANDLES_NULL_RAYS`.
//!
//! ```text
//! tessera render assets/scenes/cornell.toml --chain variance --noise 0.05
//! ```

use tessera_sdk::prelude::*;
use variance_common::{welford, M2, SHADED};

/// The variance Shade.
pub struct VarianceShade {
    /// The second-moment buffer and the frame counter of the current epoch.
    m2: Option<PixelBuffer<[f32; 3]>>,
}

impl TileStage for VarianceShade {
    fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
        self.m2 = Some(PixelBuffer::request(ctx, M2)?);
        Buffer::<u32>::request(ctx, SHADED, 1)?.frame_mut(ctx)?[0] = ctx.info.frame + 1;
        Ok(())
    }

    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        let mut m2 = self
            .m2
            .ok_or_else(|| PluginError::failed("process_tile before begin_frame"))?
            .tile_mut(ctx)?;
        let fb = &ctx.framebuffer;
        let (x0, y0) = (tile.x0, tile.y0);
        for pack in 0..PACKS_PER_TILE {
            let mask = tile.rays[pack].live_mask() & tile.inside_mask(pack);
            tile.samples[pack].has_sample = 0;
            if mask == 0 {
                continue;
            }
            let query = ctx.shade_query(tile, pack);
            let samples = &mut tile.samples[pack];
            ctx.engine
                .shade(&query, &tile.rays[pack], &tile.hits[pack], samples, mask);
            for lane in 0..LANES {
                if samples.has_sample & mask & (1 << lane) == 0 {
                    continue;
                }
                let x = samples.get(lane);
                // The host's merge refuses non-finite samples; so does the estimate.
                if !x.is_finite() {
                    continue;
                }
                let (px, py) = lane_pixel(x0, y0, pack, lane);
                let (mean, n) = (fb.color(px, py), fb.samples(px, py));
                // The host merges the sample only after this call: fb is still the old mean.
                let acc = &mut m2[(px - x0, py - y0)];
                for (c, v) in [x.x, x.y, x.z].into_iter().enumerate() {
                    acc[c] = welford(acc[c], mean[c], n, v);
                }
            }
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new(
        "variance-shade",
        env!("CARGO_PKG_VERSION"),
        StageKind::Shade,
    )
    .doc(
        "Shades live lanes only (NULL lanes keep their pixel) and accumulates each pixel's \
         second moments (Welford, 12 B per pixel) for variance-raygen's error estimate.",
    )
    .capabilities(Capabilities::HANDLES_NULL_RAYS)
    .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<VarianceShade, PluginError> {
    Ok(VarianceShade { m2: None })
}

tessera_sdk::export_stage!(manifest: manifest, create: create);
