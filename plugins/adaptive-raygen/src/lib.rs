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
    deactivate, mask_copy_written, mask_position, mask_words, phase, rgb_distance,
    update_criterion, Params as AdaptiveParams, Phase, CRITERION, MASK, MASK_WORDS_PER_TILE,
    MAX_N_EPS, OLD_IMAGE,
};
use tessera_sdk::prelude::*;

/// Buffers of the current render epoch.
#[derive(Clone, Copy)]
struct Buffers {
    old: SharedBuffer,
    k: SharedBuffer,
    mask: SharedBuffer,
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

/// Bit `bit` of word `word` of mask copy `copy`.
///
/// # Safety
/// The word must not be written concurrently (another copy, or this tile's own words).
#[inline(always)]
unsafe fn mask_word(mask: &SharedBuffer, copy: usize, words: usize, word: usize) -> u32 {
    unsafe { *(mask.ptr as *const u32).add(copy * words + word) }
}

impl TileStage for AdaptiveRayGen {
    fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
        let info = &ctx.info;
        let pixels = u64::from(info.width) * u64::from(info.height);
        let tiles = (info.tiles_x * info.tiles_y) as usize;
        let e = &ctx.engine;
        self.buffers = Some(Buffers {
            old: e.shared_buffer(OLD_IMAGE, 12, pixels)?,
            k: e.shared_buffer(CRITERION, 2, pixels)?,
            mask: e.shared_buffer(MASK, 4, 2 * mask_words(tiles) as u64)?,
        });
        Ok(())
    }

    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        let info = &ctx.info;
        let b = self
            .buffers
            .ok_or_else(|| PluginError::failed("process_tile before begin_frame"))?;
        let words = mask_words((info.tiles_x * info.tiles_y) as usize);
        let cur = mask_copy_written(info.frame);
        let prev = 1 - cur;
        let base = tile.index as usize * MASK_WORDS_PER_TILE;
        let (w, h) = (tile.width, tile.height);
        let fb = &ctx.framebuffer;
        let old = b.old.ptr as *mut [f32; 3];
        let kbuf = b.k.ptr as *mut i16;
        let cur_words = (b.mask.ptr as *mut u32).wrapping_add(cur * words + base);

        // Last frame's state of this tile (bit set = inactive).
        let mut inactive = [0u32; MASK_WORDS_PER_TILE];
        for (row, word) in inactive.iter_mut().enumerate().take(h as usize) {
            // SAFETY: the previous copy is written by nobody this frame.
            *word = unsafe { mask_word(&b.mask, prev, words, base + row) };
        }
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
                        let i = (py * info.width + px) as usize;
                        let c = fb.color(px, py);
                        // SAFETY: pixel i belongs to this tile.
                        let (k, cand) = unsafe {
                            update_criterion(
                                *kbuf.add(i),
                                rgb_distance([c[0], c[1], c[2]], *old.add(i)),
                                fb.samples(px, py),
                                &self.params,
                            )
                        };
                        unsafe { *kbuf.add(i) = k };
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
                    let (word, bit) = mask_position(gx as u32, gy as u32, info.tiles_x);
                    // SAFETY: another tile's word in the previous copy: written by nobody now.
                    unsafe { mask_word(&b.mask, prev, words, word) >> bit & 1 == 0 }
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
                        let (px, py) = (tile.x0 + x, tile.y0 + y);
                        let c = fb.color(px, py);
                        // SAFETY: pixel of this tile.
                        unsafe { *old.add((py * info.width + px) as usize) = [c[0], c[1], c[2]] };
                    }
                }
            }
        }
        for (row, word) in inactive.iter().enumerate() {
            // SAFETY: this tile's own words of the copy written this frame.
            unsafe { *cur_words.add(row) = *word };
        }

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
        let pixels = u64::from(info.width) * u64::from(info.height);
        let tiles = (info.tiles_x * info.tiles_y) as usize;
        let words = mask_words(tiles);
        let e = &ctx.engine;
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
                let mask = e.shared_buffer(MASK, 4, 2 * words as u64)?;
                let copy = mask_copy_written(info.frame);
                each(out, 1, &mut |x, y, px| {
                    let (word, bit) = mask_position(x, y, info.tiles_x);
                    // SAFETY: after the last frame nobody writes the mask.
                    let inactive = unsafe { mask_word(&mask, copy, words, word) } >> bit & 1;
                    px[0] = if inactive == 0 { 1.0 } else { 0.0 };
                });
            }
            1 => {
                let k = e.shared_buffer(CRITERION, 2, pixels)?;
                // SAFETY: i16 is valid for any bits; nobody writes after the last frame.
                let k = unsafe { k.as_slice::<i16>() };
                each(out, 1, &mut |x, y, px| {
                    px[0] = f32::from(k[(y * info.width + x) as usize]);
                });
            }
            2 => {
                let old = e.shared_buffer(OLD_IMAGE, 12, pixels)?;
                // SAFETY: as above.
                let old = unsafe { old.as_slice::<[f32; 3]>() };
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
