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
    buffers: Option<(SharedBuffer, SharedBuffer)>,
}

impl TileStage for VarianceShade {
    fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
        let pixels = u64::from(ctx.info.width) * u64::from(ctx.info.height);
        let m2 = ctx.engine.shared_buffer(M2, 12, pixels)?;
        let shaded = ctx.engine.shared_buffer(SHADED, 4, 1)?;
        // SAFETY: begin_frame runs on one thread; nobody else writes this word.
        unsafe { shaded.write::<u32>(0, ctx.info.frame + 1) };
        self.buffers = Some((m2, shaded));
        Ok(())
    }

    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        let (m2, _) = self
            .buffers
            .ok_or_else(|| PluginError::failed("process_tile before begin_frame"))?;
        let m2 = m2.ptr as *mut [f32; 3];
        let (fb, width) = (&ctx.framebuffer, ctx.info.width);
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
                // SAFETY: pixel of this tile; the host merges it only after this call.
                let acc = unsafe { &mut *m2.add((py * width + px) as usize) };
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
    Ok(VarianceShade { buffers: None })
}

tessera_sdk::export_stage!(manifest: manifest, create: create);
