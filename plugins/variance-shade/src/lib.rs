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
    .example(
        "tessera render assets/scenes/cornell.toml --chain variance --set radius=0",
        "The variance chain stopping pixels one by one (no neighbourhood).",
    )
    .build()
}

/// Builds the stage.
pub fn create(_params: &Params<'_>) -> Result<VarianceShade, PluginError> {
    Ok(VarianceShade { m2: None })
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};

    /// The sample of pixel `pixel` in frame `frame`: a different value per pixel and frame.
    fn value(pixel: u32, frame: u32) -> Vec3 {
        let v = ((pixel * 7 + frame * 13) % 17) as f32 / 17.0;
        Vec3::new(v, 0.5 * v, 1.0 - v)
    }

    #[test]
    fn the_moments_are_the_two_pass_sums_of_squared_deviations() {
        let (w, h) = (40, 33);
        let engine = FakeEngine::new().shade(|l| value(l.pixel, l.frame));
        let mut fb = TestFramebuffer::new(w, h);
        let mut stage = create(&Params(&[])).unwrap();
        let frames = 12;
        for f in 0..frames {
            let ctx = FrameBuilder::new(w, h).frame(f).context(&engine, &fb);
            let out = run_frame(&mut stage, StageKind::Shade, &ctx).unwrap();
            assert_eq!(out.count(), (w * h) as usize);
            fb.merge(&out);
        }
        let mut engine = engine;
        assert_eq!(engine.shared_mut::<u32>(SHADED, 1)[0], frames);
        let m2 = engine.shared_mut::<[f32; 3]>(M2, (w * h) as usize).to_vec();
        for pixel in 0..w * h {
            let xs: Vec<Vec3> = (0..frames).map(|f| value(pixel, f)).collect();
            let mean = xs.iter().sum::<Vec3>() / frames as f32;
            let two_pass = xs.iter().map(|x| (*x - mean) * (*x - mean)).sum::<Vec3>();
            for c in 0..3 {
                let (got, want) = (m2[pixel as usize][c], two_pass[c]);
                assert!(
                    (got - want).abs() <= 1e-4 * want.max(1.0),
                    "pixel {pixel}: {got} vs {want}"
                );
            }
        }
    }

    #[test]
    fn null_lanes_get_no_sample_and_leave_their_moments() {
        let engine = FakeEngine::new().shade(|l| value(l.pixel, l.frame));
        // One earlier sample of mean 0: a new sample x makes m2 = x * (x - x / 2) = x^2 / 2.
        let mut fb = TestFramebuffer::new(32, 32);
        for y in 0..32 {
            for x in 0..32 {
                fb.set(x, y, Vec3::ZERO, 1);
            }
        }
        let ctx = FrameBuilder::new(32, 32).frame(1).context(&engine, &fb);
        let mut stage = create(&Params(&[])).unwrap();
        ctx.begin_frame(&mut stage).unwrap();
        let mut tile = ctx.tile(0);
        ctx.primary_rays(&mut tile);
        tile.rays[0].set_null(0);
        ctx.process_tile(&stage, &mut tile).unwrap();
        assert_eq!(tile.samples[0].has_sample, 0b1110);
        let mut engine = engine;
        let m2 = engine.shared_mut::<[f32; 3]>(M2, 32 * 32);
        assert_eq!(m2[0], [0.0; 3], "pixel (0, 0) was a NULL lane");
        for pixel in 1..32 * 32u32 {
            let x = value(pixel, 1);
            let want = x * x / 2.0;
            for c in 0..3 {
                let got = m2[pixel as usize][c];
                assert!(
                    (got - want[c]).abs() <= 1e-6,
                    "pixel {pixel}: {got} vs {}",
                    want[c]
                );
            }
        }
    }
}
