//! Provides the variance chain's RayGeneration, an error-driven adaptive sampler: every
//! `interval` frames it estimates each pixel's relative error from the second moments that
//! `variance-shade` accumulates, and stops the pixels whose whole neighbourhood is below
//! `threshold`; stopped pixels get NULL rays for the rest of the render (docs/variance-sampler.md).
//!
//! The estimate of pixel P after n samples with mean I_c and sum of squared deviations M2_c:
//!
//! ```text
//! e(P) = sqrt( 1/3 * sum_c  M2_c / ((n - 1) n)  /  (I_c + 0.01)^2 )
//! ```
//!
//! the relative standard error of the mean, whose square is P's expected contribution to the
//! MRSE. Its parameters (`threshold`, `min_samples`, `interval`, `radius`) and AOVs
//! (`variance.mask`, `variance.error`) are declared in [`manifest`]; `tessera plugins
//! variance-raygen` and `docs/plugins.md` print them.
//!
//! ```text
//! tessera render assets/scenes/cornell.toml --chain variance --noise 0.05 --stats s.json
//! ```
//!
//! Per frame f (frames completed), in each tile: if f + 1 is a multiple of the period
//! (`interval` rounded up to a multiple of the light count), mark the active pixels with at
//! least `min_samples` samples and e(P) < threshold as *below* (stopped pixels count as below).
//! At the next frame, stop every active pixel whose (2 radius + 1)^2 neighbourhood (inside the
//! image) is all below; the neighbours in other tiles are read from the previous frame's copy,
//! written by nobody now. Rays of active pixels are exactly the stock RayGeneration's.
//! Memory: 0.5 bits per pixel here (two double-buffered masks), 12 bytes in the Shade.

use tessera_sdk::prelude::*;
use variance_common::{
    is_below, is_evaluation, relative_error, Params as VarianceParams, BELOW, M2, MASK, MAX_RADIUS,
    SHADED,
};

/// Buffers of the current render epoch.
#[derive(Clone, Copy)]
struct Buffers {
    m2: PixelBuffer<[f32; 3]>,
    mask: TileMask,
    below: TileMask,
}

/// The variance RayGeneration.
pub struct VarianceRayGen {
    params: VarianceParams,
    buffers: Option<Buffers>,
}

impl VarianceRayGen {
    /// A stage with these parameters.
    pub fn new(params: VarianceParams) -> Self {
        VarianceRayGen {
            params,
            buffers: None,
        }
    }
}

impl TileStage for VarianceRayGen {
    fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
        let info = &ctx.info;
        if info.frame > 0 {
            // The estimate needs the variance Shade's moments: refuse a chain without it
            // rather than stop every pixel on a zero variance.
            let frames = Buffer::<u32>::request(ctx, SHADED, 1)?.read(ctx)?[0];
            if frames != info.frame {
                return Err(PluginError::failed(
                    "variance-raygen needs variance-shade as the Shade stage (it accumulates the \
                     second moments of the error estimate); use --chain variance",
                ));
            }
        }
        self.buffers = Some(Buffers {
            m2: PixelBuffer::request(ctx, M2)?,
            mask: TileMask::request(ctx, MASK)?,
            below: TileMask::request(ctx, BELOW)?,
        });
        Ok(())
    }

    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        let info = &ctx.info;
        let p = &self.params;
        let b = self
            .buffers
            .ok_or_else(|| PluginError::failed("process_tile before begin_frame"))?;
        let (w, h) = (tile.width, tile.height);

        // Last frame's stopped pixels of this tile (bit set = stopped).
        let mut stopped = [0u32; MASK_WORDS_PER_TILE];
        let own = b.mask.previous(ctx)?.tile(tile.index);
        stopped[..h as usize].copy_from_slice(&own[..h as usize]);

        // The neighbourhood rule, one frame after an evaluation: stop an active pixel when
        // every pixel within `radius` (inside the image) was below.
        if info.frame > 0 && is_evaluation(info.frame - 1, p.interval, info.light_count) {
            let r = i64::from(p.radius);
            // Last frame's copy of the below mask: other tiles' words are read too.
            let prev_below = b.below.previous(ctx)?;
            let below = |gx: i64, gy: i64| -> bool {
                if gx < 0 || gy < 0 || gx >= i64::from(info.width) || gy >= i64::from(info.height) {
                    return true;
                }
                prev_below.is_set(gx as u32, gy as u32)
            };
            for y in 0..h {
                for x in 0..w {
                    if stopped[y as usize] >> x & 1 == 1 {
                        continue;
                    }
                    let (gx, gy) = (i64::from(tile.x0 + x), i64::from(tile.y0 + y));
                    let all = (-r..=r).all(|dy| (-r..=r).all(|dx| below(gx + dx, gy + dy)));
                    if all {
                        stopped[y as usize] |= 1 << x;
                    }
                }
            }
        }
        b.mask.tile_mut(ctx)?.copy_from_slice(&stopped);

        // The evaluation: which pixels are below now (read by the rule next frame).
        if is_evaluation(info.frame, p.interval, info.light_count) {
            let fb = &ctx.framebuffer;
            // This tile's moments: its Shade runs after this call.
            let m2 = b.m2.tile_mut(ctx)?;
            let mut below = b.below.tile_mut(ctx)?;
            for y in 0..h {
                let mut bits = stopped[y as usize];
                for x in 0..w {
                    if bits >> x & 1 == 1 {
                        continue;
                    }
                    let (px, py) = (tile.x0 + x, tile.y0 + y);
                    let c = fb.color(px, py);
                    let n = fb.samples(px, py);
                    let e = relative_error([c[0], c[1], c[2]], m2[(x, y)], n);
                    if is_below(e, n, p) {
                        bits |= 1 << x;
                    }
                }
                below[y as usize] = bits;
            }
        }

        // Rays: the stock jittered primary rays for active pixels, NULL rays for stopped
        // pixels and for lanes outside the image.
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            let rays = &mut tile.rays[pack];
            for lane in 0..LANES {
                let (x, y) = lane_pixel(tile.x0, tile.y0, pack, lane);
                let (tx, ty) = (x - tile.x0, y - tile.y0);
                if inside & (1 << lane) == 0 || stopped[ty as usize] >> tx & 1 == 1 {
                    rays.set_null(lane);
                    continue;
                }
                let (o, d) = info.jittered_primary_ray(x, y);
                rays.set(lane, o, d);
            }
        }
        Ok(())
    }

    fn fill_aov(
        &self,
        ctx: &FrameContext,
        aov: u32,
        tile: &Tile,
        out: &mut [f32],
    ) -> Result<(), PluginError> {
        let info = &ctx.info;
        let (w, h) = (tile.width, tile.height);
        match aov {
            AOV_MASK_INDEX => {
                // Looked up again: a resumed render that ran no frame in this process has the
                // buffers from its checkpoint only.
                let mask = TileMask::request(ctx, MASK)?;
                let mask = mask.written(ctx)?;
                for y in 0..h {
                    for x in 0..w {
                        let stopped = mask.is_set(tile.x0 + x, tile.y0 + y);
                        out[(y * w + x) as usize] = if stopped { 0.0 } else { 1.0 };
                    }
                }
            }
            AOV_ERROR_INDEX => {
                let m2 = PixelBuffer::<[f32; 3]>::request(ctx, M2)?;
                let m2 = m2.buffer().read(ctx)?;
                let fb = &ctx.framebuffer;
                for y in 0..h {
                    for x in 0..w {
                        let (px, py) = (tile.x0 + x, tile.y0 + y);
                        let c = fb.color(px, py);
                        let i = (py * info.width + px) as usize;
                        out[(y * w + x) as usize] =
                            relative_error([c[0], c[1], c[2]], m2[i], fb.samples(px, py));
                    }
                }
            }
            _ => return Err(PluginError::failed(format!("no AOV {aov}"))),
        }
        Ok(())
    }
}

/// AOV indices, in declaration order.
const AOV_MASK_INDEX: u32 = 0;
const AOV_ERROR_INDEX: u32 = 1;

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new(
        "variance-raygen",
        env!("CARGO_PKG_VERSION"),
        StageKind::RayGeneration,
    )
    .doc(
        "Error-driven adaptive sampler: every `interval` frames estimates each pixel's \
         relative error from variance-shade's second moments and emits NULL rays for pixels \
         whose neighbourhood is below `threshold` (docs/variance-sampler.md).",
    )
    .capabilities(Capabilities::EMITS_NULL_RAYS)
    .param_in(
        "threshold",
        Value::Float(0.01),
        0.0,
        f64::INFINITY,
        "Noise level: a pixel stops once its estimated relative standard error (the square \
         root of its expected MRSE contribution) is below this; 0 never stops. `--noise N` \
         sets it.",
    )
    .param_in(
        "min_samples",
        Value::Int(64),
        2.0,
        f64::from(u32::MAX),
        "Samples a pixel needs before its estimate counts (a variance from few path-traced \
         samples misses rare bright paths).",
    )
    .param_in(
        "interval",
        Value::Int(16),
        1.0,
        65_536.0,
        "Frames between evaluations of the estimate, rounded up to a multiple of the light \
         count.",
    )
    .param_in(
        "radius",
        Value::Int(1),
        0.0,
        f64::from(MAX_RADIUS),
        "A pixel stops only when every pixel within this radius is below the threshold too \
         (1 = 3x3 dilation, 0 = the pixel alone).",
    )
    .aov(
        "variance.mask",
        1,
        AovMeaning::ACTIVE_MASK,
        "The active mask after the last frame: 1 = still shot, 0 = stopped.",
    )
    .aov(
        "variance.error",
        1,
        AovMeaning::ERROR_ESTIMATE,
        "The estimated relative standard error e(P) of each pixel after the last frame \
         (infinite below two samples).",
    )
    .example(
        "tessera render assets/scenes/cornell.toml --chain variance --noise 0.05",
        "Stops each pixel once its estimated relative error is below 5 %.",
    )
    .example(
        "tessera render assets/scenes/cornell.toml --chain variance --set min_samples=16 --set interval=8 --aov variance.error",
        "Earlier, more frequent evaluations, with the error estimate written as an EXR layer.",
    )
    .build()
}

/// Builds the stage from its parameters (their ranges are checked by the host).
pub fn create(params: &Params<'_>) -> Result<VarianceRayGen, PluginError> {
    Ok(VarianceRayGen::new(VarianceParams {
        threshold: params.float("threshold")? as f32,
        min_samples: params.int_as("min_samples")?,
        interval: params.int_as("interval")?,
        radius: params.int_as("radius")?,
    }))
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};

    const W: u32 = 64;
    const H: u32 = 32;

    fn params(radius: i64) -> Vec<ParamValue> {
        [
            ("threshold", Value::Float(0.01)),
            ("min_samples", Value::Int(16)),
            ("interval", Value::Int(16)),
            ("radius", Value::Int(radius)),
        ]
        .into_iter()
        .map(|(n, v)| ParamValue {
            name: n.into(),
            value: v,
        })
        .collect()
    }

    /// Runs the evaluation frame 63 and the next frame on a grey image of 63 samples whose
    /// `noisy` pixels have an estimate far above the threshold (every other pixel has none);
    /// returns the pixels that frame 64 stops (NULL rays).
    fn stopped_after(noisy: &[(u32, u32)], radius: i64) -> Vec<(u32, u32)> {
        let mut engine = FakeEngine::new();
        let mut fb = TestFramebuffer::new(W, H);
        for y in 0..H {
            for x in 0..W {
                fb.set(x, y, Vec3::splat(0.5), 63);
            }
        }
        let p = params(radius);
        let mut stage = create(&Params(&p)).unwrap();
        for frame in [63, 64] {
            engine.shared_mut::<u32>(SHADED, 1)[0] = frame;
            let m2 = engine.shared_mut::<[f32; 3]>(M2, (W * H) as usize);
            for &(x, y) in noisy {
                // Variance 1 per channel: e = sqrt(1 / 63) / 0.51, far above 0.01.
                m2[(y * W + x) as usize] = [62.0; 3];
            }
            let ctx = FrameBuilder::new(W, H).frame(frame).context(&engine, &fb);
            let out = run_frame(&mut stage, StageKind::RayGeneration, &ctx).unwrap();
            if frame == 64 {
                let mut stopped = Vec::new();
                for y in 0..H {
                    for x in 0..W {
                        if out.pixel(x, y).direction == Vec3::ZERO {
                            stopped.push((x, y));
                        }
                    }
                }
                return stopped;
            }
            // The evaluation frame itself stops nothing.
            assert!((0..H).all(|y| (0..W).all(|x| out.pixel(x, y).direction != Vec3::ZERO)));
        }
        unreachable!()
    }

    fn all_but(keep: impl Fn(u32, u32) -> bool) -> Vec<(u32, u32)> {
        (0..H)
            .flat_map(|y| (0..W).map(move |x| (x, y)))
            .filter(|&(x, y)| !keep(x, y))
            .collect()
    }

    #[test]
    fn a_noisy_pixel_keeps_its_3x3_neighbourhood_active_across_tile_borders() {
        // (31, 10) is the last column of tile 0; its neighbours at x = 32 lie in tile 1.
        let got = stopped_after(&[(31, 10)], 1);
        let near = |x: u32, y: u32| x.abs_diff(31) <= 1 && y.abs_diff(10) <= 1;
        assert_eq!(got, all_but(near));
        // At the image corner the neighbourhood is clipped.
        let got = stopped_after(&[(0, 0)], 1);
        assert_eq!(got, all_but(|x, y| x <= 1 && y <= 1));
    }

    #[test]
    fn radius_zero_stops_every_quiet_pixel_and_radius_two_keeps_5x5() {
        let got = stopped_after(&[(40, 20)], 0);
        assert_eq!(got, all_but(|x, y| (x, y) == (40, 20)));
        let got = stopped_after(&[(40, 20)], 2);
        assert_eq!(
            got,
            all_but(|x, y| x.abs_diff(40) <= 2 && y.abs_diff(20) <= 2)
        );
    }

    #[test]
    fn an_isolated_quiet_pixel_in_a_noisy_region_stays_active() {
        // Every pixel of rows 0..8 is noisy except (10, 4): it is below, but its neighbours
        // are not, so it keeps being shot (no salt and pepper).
        let noisy: Vec<(u32, u32)> = (0..8)
            .flat_map(|y| (0..W).map(move |x| (x, y)))
            .filter(|&p| p != (10, 4))
            .collect();
        let got = stopped_after(&noisy, 1);
        assert!(!got.contains(&(10, 4)));
        assert_eq!(got, all_but(|_, y| y <= 8));
    }
}
