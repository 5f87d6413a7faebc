//! Provides the adaptive RayGeneration of the thesis "Adaptives Sampling Plug-In für RenderGin"
//! (sections 5-7): before making rays, it evaluates the convergence criterion of its tile and
//! stops shooting pixels whose colour no longer changes; those get NULL rays (thesis 7.3).
//!
//! Its parameters (`epsilon`, `n`, `n_eps`) and AOVs (`adaptive.mask`, `adaptive.criterion`,
//! `adaptive.diff`) are declared once, in [`manifest`], with type, default, range and meaning;
//! `tessera plugins adaptive-raygen` and `docs/plugins.md` print the tables generated from it.
//!
//! ```text
//! tessera render assets/scenes/armadillo-phong-white.toml --chain adaptive --until-converged \
//!     --set epsilon=0.001 --set n_eps=5
//! ```
//!
//! State machine by frames completed f, gated by the light rotation (thesis 6.2, only frames lit
//! by the headlight or with f mod L == 0): f = 0 shoot everything; f = 1 copy the framebuffer
//! into the old image; f >= 2 evaluate, then copy the still-active pixels. Evaluation of a pixel
//! P active at the start: K += 1 if |fb - old| < epsilon and S(P) > n, else K -= 1; K > n_eps
//! makes P a candidate; a candidate stays active if its left and right, or its upper and lower,
//! neighbours are active (inside the tile: active and not a candidate; other tiles: last frame's
//! mask; outside the image: inactive). All other candidates are deactivated for the rest of the
//! render. Rays of active pixels are exactly the stock RayGeneration's (same jitter numbers,
//! for either `jitter_sampler`).

use adaptive_common::{
    deactivate, phase, rgb_distance, update_criterion, Params as AdaptiveParams, Phase, CRITERION,
    MASK, MAX_N_EPS, OLD_IMAGE,
};
use tessera_sdk::prelude::*;

/// Buffers of the current render epoch.
#[derive(Clone, Copy)]
struct Buffers {
    old: PixelBuffer<[f32; 3]>,
    k: PixelBuffer<i16>,
    mask: TileMask,
}

impl Buffers {
    /// Gets (or creates) the buffers of the context's epoch.
    fn request(ctx: &FrameContext) -> Result<Self, PluginError> {
        Ok(Buffers {
            old: PixelBuffer::request(ctx, OLD_IMAGE)?,
            k: PixelBuffer::request(ctx, CRITERION)?,
            mask: TileMask::request(ctx, MASK)?,
        })
    }
}

/// The adaptive RayGeneration.
pub struct AdaptiveRayGen {
    params: AdaptiveParams,
    buffers: Option<Buffers>,
    /// Sequence of the primary-ray jitter (the thesis's independent Rand() by default).
    jitter: SamplerKind,
}

impl AdaptiveRayGen {
    /// A stage with these parameters.
    pub fn new(params: AdaptiveParams) -> Self {
        AdaptiveRayGen {
            params,
            buffers: None,
            jitter: SamplerKind::Independent,
        }
    }
}

impl TileStage for AdaptiveRayGen {
    fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
        self.buffers = Some(Buffers::request(ctx)?);
        Ok(())
    }

    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        let info = &ctx.info;
        let b = self
            .buffers
            .ok_or_else(|| PluginError::failed("process_tile before begin_frame"))?;
        let (w, h) = (tile.width, tile.height);
        let fb = &ctx.framebuffer;
        let mut old = b.old.tile_mut(ctx)?;
        let mut kbuf = b.k.tile_mut(ctx)?;
        // Last frame's copy: other tiles' words are read by the neighbour guard.
        let prev = b.mask.previous(ctx)?;

        // Last frame's state of this tile (bit set = inactive).
        let mut inactive = [0u32; MASK_WORDS_PER_TILE];
        let own = prev.tile(tile.index);
        inactive[..h as usize].copy_from_slice(&own[..h as usize]);
        let phase = phase(info.frame, info.light_count);
        if phase != Phase::Shoot {
            let mut candidate = [0u32; MASK_WORDS_PER_TILE];
            if phase == Phase::Evaluate {
                // Step 1: the criterion of every pixel active at the start.
                for y in 0..h {
                    for x in 0..w {
                        if inactive[y as usize] >> x & 1 == 1 {
                            continue;
                        }
                        let (px, py) = (tile.x0 + x, tile.y0 + y);
                        let c = fb.color(px, py);
                        let (k, cand) = update_criterion(
                            kbuf[(x, y)],
                            rgb_distance([c[0], c[1], c[2]], old[(x, y)]),
                            fb.samples(px, py),
                            &self.params,
                        );
                        kbuf[(x, y)] = k;
                        if cand {
                            candidate[y as usize] |= 1 << x;
                        }
                    }
                }
                // Step 2: the neighbour guard.
                let active = |x: i64, y: i64| -> bool {
                    let (gx, gy) = (i64::from(tile.x0) + x, i64::from(tile.y0) + y);
                    if gx < 0
                        || gy < 0
                        || gx >= i64::from(info.width)
                        || gy >= i64::from(info.height)
                    {
                        return false;
                    }
                    if x >= 0 && y >= 0 && x < i64::from(w) && y < i64::from(h) {
                        let bits = inactive[y as usize] | candidate[y as usize];
                        return bits >> x & 1 == 0;
                    }
                    !prev.is_set(gx as u32, gy as u32)
                };
                let mut off = [0u32; MASK_WORDS_PER_TILE];
                for y in 0..h as i64 {
                    for x in 0..w as i64 {
                        if candidate[y as usize] >> x & 1 == 1
                            && deactivate(
                                active(x - 1, y),
                                active(x + 1, y),
                                active(x, y - 1),
                                active(x, y + 1),
                            )
                        {
                            off[y as usize] |= 1 << x;
                        }
                    }
                }
                for (row, bits) in off.iter().enumerate() {
                    inactive[row] |= bits;
                }
            }
            // Copy the colour of the (still) active pixels into the old image.
            for y in 0..h {
                for x in 0..w {
                    if inactive[y as usize] >> x & 1 == 0 {
                        let c = fb.color(tile.x0 + x, tile.y0 + y);
                        old[(x, y)] = [c[0], c[1], c[2]];
                    }
                }
            }
        }
        b.mask.tile_mut(ctx)?.copy_from_slice(&inactive);

        // Rays: jittered primary rays for active pixels (as the stock RayGeneration), NULL rays
        // for inactive pixels and for lanes outside the image.
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            let rays = &mut tile.rays[pack];
            for lane in 0..LANES {
                let (x, y) = lane_pixel(tile.x0, tile.y0, pack, lane);
                let (tx, ty) = (x - tile.x0, y - tile.y0);
                if inside & (1 << lane) == 0 || inactive[ty as usize] >> tx & 1 == 1 {
                    rays.set_null(lane);
                    continue;
                }
                let (o, d) = info.jittered_primary_ray_with(self.jitter, x, y);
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
        self.fill(ctx, aov, tile, out)
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new(
        "adaptive-raygen",
        env!("CARGO_PKG_VERSION"),
        StageKind::RayGeneration,
    )
    .doc(
        "The thesis's adaptive sampler: evaluates the convergence criterion per tile and \
             emits NULL rays for pixels whose colour no longer changes.",
    )
    .capabilities(Capabilities::EMITS_NULL_RAYS)
    .param_in(
        "epsilon",
        Value::Float(1e-4),
        0.0,
        f64::INFINITY,
        "Largest RGB distance between framebuffer and old image that counts as unchanged.",
    )
    .param_in(
        "n",
        Value::Int(5),
        0.0,
        f64::from(u32::MAX),
        "Minimum shots: the criterion counts only once S(P) > n.",
    )
    .param_in(
        "n_eps",
        Value::Int(50),
        0.0,
        f64::from(MAX_N_EPS),
        "Minimum criterion fulfilments: a pixel is a candidate once K > n_eps (K is stored in \
         16 bits).",
    )
    .param(
        "jitter_sampler",
        Value::Text("independent".into()),
        "Sequence of the jitter, as the stock RayGeneration's: independent (the thesis) or \
         sobol.",
    )
    .aov(
        AOV_MASK,
        1,
        AovMeaning::ACTIVE_MASK,
        "The active mask after the last frame: 1 = still shot, 0 = converged (thesis: Bool-Bild).",
    )
    .aov(
        AOV_CRITERION,
        1,
        AovMeaning::DATA,
        "The criterion counter K(P) after the last frame.",
    )
    .aov(
        AOV_DIFF,
        3,
        AovMeaning::DIFFERENCE,
        "Absolute difference of image and old image per channel (thesis Abb. 34 shows it x100).",
    )
    .aov_channels(&["R", "G", "B"])
    .example(
        "tessera render assets/scenes/cornell.toml --chain adaptive --set n_eps=20",
        "The thesis's adaptive sampler, deactivating pixels after 20 criterion fulfilments.",
    )
    .example(
        "tessera render assets/scenes/cornell.toml --chain adaptive --set epsilon=0.001 --aov adaptive.mask",
        "A looser epsilon, with the active mask written as an EXR layer.",
    )
    .build()
}

/// AOV names, in declaration order (the index `fill_aov` receives).
const AOV_MASK: &str = "adaptive.mask";
const AOV_CRITERION: &str = "adaptive.criterion";
const AOV_DIFF: &str = "adaptive.diff";

impl AdaptiveRayGen {
    /// Fills the AOVs for one tile from the shared buffers (looked up again: a resumed render
    /// that ran no frame in this process has them from its checkpoint only).
    fn fill(
        &self,
        ctx: &FrameContext,
        aov: u32,
        tile: &Tile,
        out: &mut [f32],
    ) -> Result<(), PluginError> {
        let info = &ctx.info;
        let b = Buffers::request(ctx)?;
        let (w, h) = (tile.width, tile.height);
        let each = |out: &mut [f32], channels: usize, f: &mut dyn FnMut(u32, u32, &mut [f32])| {
            for y in 0..h {
                for x in 0..w {
                    let o = (y * w + x) as usize * channels;
                    f(tile.x0 + x, tile.y0 + y, &mut out[o..o + channels]);
                }
            }
        };
        match aov {
            0 => {
                let mask = b.mask.written(ctx)?;
                each(out, 1, &mut |x, y, px| {
                    px[0] = if mask.is_set(x, y) { 0.0 } else { 1.0 };
                });
            }
            1 => {
                let k = b.k.buffer().read(ctx)?;
                each(out, 1, &mut |x, y, px| {
                    px[0] = f32::from(k[(y * info.width + x) as usize]);
                });
            }
            2 => {
                let old = b.old.buffer().read(ctx)?;
                let fb = &ctx.framebuffer;
                each(out, 3, &mut |x, y, px| {
                    let c = fb.color(x, y);
                    let o = old[(y * info.width + x) as usize];
                    for ch in 0..3 {
                        px[ch] = (c[ch] - o[ch]).abs();
                    }
                });
            }
            _ => return Err(PluginError::failed(format!("no AOV {aov}"))),
        }
        Ok(())
    }
}

/// Builds the stage from its parameters (their ranges are checked by the host).
pub fn create(params: &Params<'_>) -> Result<AdaptiveRayGen, PluginError> {
    let mut stage = AdaptiveRayGen::new(AdaptiveParams {
        epsilon: params.float("epsilon")? as f32,
        n: params.int_as("n")?,
        n_eps: params.int_as("n_eps")?,
    });
    stage.jitter = params.sampler("jitter_sampler")?;
    Ok(stage)
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    //! The evaluation on hand-made states (moved from tests/tests/adaptive_guard.rs, which ran
    //! it through the host's engine services and shared buffers): a framebuffer, old image,
    //! criterion and last frame's mask set up by hand in the sdk's fake engine, and the neighbour
    //! guard checked pixel by pixel (isolated candidates, horizontal and vertical active pairs,
    //! image borders, tile borders).

    use super::*;
    use tessera_sdk::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};

    const W: u32 = 64;
    const H: u32 = 32;
    const TILES_X: u32 = 2;

    fn values(list: &[(&str, Value)]) -> Vec<ParamValue> {
        list.iter()
            .map(|(n, v)| ParamValue {
                name: (*n).into(),
                value: v.clone(),
            })
            .collect()
    }

    /// Runs one evaluating frame (f = 2, headlight) with n = 0, n_eps = 0: `candidates` have
    /// K = 0 (-> 1 > n_eps), every other active pixel K = -100; `inactive` are deactivated in
    /// last frame's mask. The colour equals the old image everywhere. Returns the pixels
    /// inactive after the frame, and checks that exactly they got NULL rays.
    fn evaluate(candidates: &[(u32, u32)], inactive: &[(u32, u32)]) -> Vec<(u32, u32)> {
        let mut engine = FakeEngine::new();
        let mut fb = TestFramebuffer::new(W, H);
        for y in 0..H {
            for x in 0..W {
                fb.set(x, y, Vec3::splat(0.5), 10);
            }
        }
        let p = values(&[
            ("epsilon", Value::Float(0.01)),
            ("n", Value::Int(0)),
            ("n_eps", Value::Int(0)),
            ("jitter_sampler", Value::Text("independent".into())),
        ]);
        let mut stage = create(&Params(&p)).unwrap();
        let frame = 2;
        let pixels = (W * H) as usize;
        let layout = MaskLayout::new(TILES_X, 1);
        let words = layout.words();
        engine
            .shared_mut::<[f32; 3]>(OLD_IMAGE, pixels)
            .fill([0.5; 3]);
        let k = engine.shared_mut::<i16>(CRITERION, pixels);
        k.fill(-100);
        for &(x, y) in candidates {
            k[(y * W + x) as usize] = 0;
        }
        let prev = 1 - mask_copy_written(frame);
        let mask = engine.shared_mut::<u32>(MASK, 2 * words);
        for &(x, y) in inactive {
            let (word, bit) = layout.position(x, y);
            mask[prev * words + word] |= 1 << bit;
        }
        let ctx = FrameBuilder::new(W, H).frame(frame).context(&engine, &fb);
        let out = run_frame(&mut stage, StageKind::RayGeneration, &ctx).unwrap();
        let mask = engine.shared_mut::<u32>(MASK, 2 * words);
        let cur = mask_copy_written(frame);
        let mut off = Vec::new();
        for y in 0..H {
            for x in 0..W {
                let (word, bit) = layout.position(x, y);
                let is_off = mask[cur * words + word] >> bit & 1 == 1;
                // Inactive pixels get NULL rays, active ones real rays.
                let px = out.pixel(x, y);
                let null = px.origin == Vec3::ZERO && px.direction == Vec3::ZERO;
                assert_eq!(null, is_off, "ray of ({x}, {y})");
                if is_off {
                    off.push((x, y));
                }
            }
        }
        off
    }

    fn newly_off(candidates: &[(u32, u32)], inactive: &[(u32, u32)]) -> Vec<(u32, u32)> {
        evaluate(candidates, inactive)
            .into_iter()
            .filter(|p| !inactive.contains(p))
            .collect()
    }

    #[test]
    fn isolated_candidate_stays_active() {
        assert_eq!(newly_off(&[(10, 10)], &[]), []);
    }

    #[test]
    fn horizontal_or_vertical_active_pair_blocks() {
        // A vertical line of candidates: each one's up and down are candidates (inactive after
        // step 1), but its left and right are active, so the horizontal pair keeps all of them.
        assert_eq!(newly_off(&[(10, 10), (10, 9), (10, 11)], &[]), []);
        // A horizontal line: the vertical pair keeps all of them.
        assert_eq!(newly_off(&[(10, 10), (9, 10), (11, 10)], &[]), []);
        // Break the horizontal pair of the vertical line's middle pixel: only it goes.
        assert_eq!(
            newly_off(&[(10, 10), (10, 9), (10, 11)], &[(11, 10)]),
            [(10, 10)]
        );
    }

    #[test]
    fn candidate_with_one_neighbour_missing_in_each_pair_is_deactivated() {
        // Left inactive since last frame, down a candidate: neither pair is complete.
        let off = newly_off(&[(10, 10), (10, 11)], &[(9, 10)]);
        assert!(off.contains(&(10, 10)), "{off:?}");
        // A whole candidate block deactivates together (no pixel inside has an active pair).
        let block: Vec<(u32, u32)> = (4..8).flat_map(|x| (4..8).map(move |y| (x, y))).collect();
        assert_eq!(newly_off(&block, &[]).len(), 16);
    }

    #[test]
    fn outside_the_image_counts_as_inactive() {
        // Left edge, not a corner: up and down active -> stays.
        assert_eq!(newly_off(&[(0, 5)], &[]), []);
        // Corner (0, 0): left and up are outside; with right a candidate, no pair is complete.
        assert_eq!(newly_off(&[(0, 0), (1, 0)], &[]), [(0, 0), (1, 0)]);
        // Bottom-right corner of the image.
        assert_eq!(newly_off(&[(63, 31), (62, 31)], &[]), [(62, 31), (63, 31)]);
    }

    #[test]
    fn tile_borders_read_the_neighbour_tile_from_last_frames_mask() {
        // (31, 10) is in tile 0; its right neighbour (32, 10) in tile 1 is a candidate this
        // frame, but tile 0 reads last frame's mask, where it is active: left (30,10) active
        // too -> the horizontal pair blocks. Up/down are candidates so the vertical pair cannot.
        let c = [(31, 10), (32, 10), (31, 9), (31, 11)];
        let off = newly_off(&c, &[]);
        assert!(!off.contains(&(31, 10)), "{off:?}");
        // The same from the other side: (32, 10) sees (31, 10) active in last frame's mask and
        // (33, 10) active: it stays too.
        assert!(!off.contains(&(32, 10)), "{off:?}");
        // With (32, 10) inactive since last frame, (31, 10) loses its horizontal pair.
        let off = newly_off(&[(31, 10), (31, 9), (31, 11)], &[(32, 10)]);
        assert!(off.contains(&(31, 10)), "{off:?}");
    }

    /// A constant image converges at the frame the rule of adaptive-common predicts, every
    /// pixel at once, and the AOVs then say so: mask 0, K = n_eps + 1, no difference.
    #[test]
    fn a_constant_image_stops_at_the_predicted_frame_and_the_aovs_show_it() {
        let (w, h) = (40, 36); // edge tiles in both directions
        let rule = AdaptiveParams {
            epsilon: 1e-3,
            n: 2,
            n_eps: 3,
        };
        let expected = adaptive_common::constant_image_convergence_frame(&rule, 0, 100).unwrap();
        let p = values(&[
            ("epsilon", Value::Float(1e-3)),
            ("n", Value::Int(2)),
            ("n_eps", Value::Int(3)),
            ("jitter_sampler", Value::Text("independent".into())),
        ]);
        let mut stage = create(&Params(&p)).unwrap();
        let engine = FakeEngine::new().shade(|_| Vec3::new(0.25, 0.5, 0.75));
        let mut fb = TestFramebuffer::new(w, h);
        let mut stopped_at = None;
        for f in 0..expected + 2 {
            let ctx = FrameBuilder::new(w, h).frame(f).context(&engine, &fb);
            let out = run_frame(&mut stage, StageKind::RayGeneration, &ctx).unwrap();
            match out.count() {
                0 => {
                    stopped_at.get_or_insert(f);
                }
                n => assert_eq!(n, (w * h) as usize, "frame {f}: all pixels or none"),
            }
            fb.merge(&out);
        }
        assert_eq!(stopped_at, Some(expected));
        let last = FrameBuilder::new(w, h)
            .frame(expected + 1)
            .context(&engine, &fb);
        let mask = last.fill_aov(&stage, 0, 1).unwrap();
        assert!(mask.iter().all(|&m| m == 0.0), "every pixel converged");
        let k = last.fill_aov(&stage, 1, 1).unwrap();
        assert!(k.iter().all(|&k| k == 4.0), "K = n_eps + 1: {:?}", &k[..4]);
        let diff = last.fill_aov(&stage, 2, 3).unwrap();
        // The old image is the colour itself, up to the running mean's rounding.
        assert!(
            diff.iter().all(|&d| d < 1e-6),
            "max {:?}",
            diff.iter().cloned().fold(0.0, f32::max)
        );
    }

    #[test]
    fn active_pixels_get_the_stock_rays_and_outside_lanes_none() {
        let p = values(&[
            ("epsilon", Value::Float(1e-4)),
            ("n", Value::Int(5)),
            ("n_eps", Value::Int(50)),
            ("jitter_sampler", Value::Text("independent".into())),
        ]);
        let mut stage = create(&Params(&p)).unwrap();
        let engine = FakeEngine::new();
        let fb = TestFramebuffer::new(33, 33);
        let ctx = FrameBuilder::new(33, 33)
            .frame(3)
            .seed(7)
            .context(&engine, &fb);
        let out = run_frame(&mut stage, StageKind::RayGeneration, &ctx).unwrap();
        for y in 0..33 {
            for x in 0..33 {
                let (o, d) = ctx.info.jittered_primary_ray(x, y);
                let px = out.pixel(x, y);
                assert_eq!((px.origin, px.direction), (o, d), "({x}, {y}) bit for bit");
            }
        }
        // Tile 3 (pixel (32, 32) alone): its other lanes lie outside and stay NULL.
        let mut tile = ctx.tile(3);
        ctx.process_tile(&stage, &mut tile).unwrap();
        assert_eq!(tile.rays[0].live_mask(), 0b0001);
        assert!((1..PACKS_PER_TILE).all(|p| tile.rays[p].live_mask() == 0));
    }
}
