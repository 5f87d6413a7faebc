//! Provides the adaptive RayGeneration of the thesis "Adaptives Sampling Plug-In für RenderGin"
//! (sections 5-7): before making rays, it evaluates the convergence criterion of its tile and
//! stops shooting pixels whose colour no longer changes; those get NULL rays (thesis 7.3).
//!
//! | parameter | type | default | meaning |
//! |---|---|---|---|
//! | `epsilon` | float | `0.0001` | largest RGB distance between framebuffer and old image that counts as unchanged |
//! | `n` | int | `5` | minimum shots: the criterion counts only once S(P) > n |
//! | `n_eps` | int | `50` | minimum criterion fulfilments: a pixel is a candidate once K > n_eps |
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
//! render. Rays of active pixels are exactly the stock RayGeneration's (same jitter numbers).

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
}

impl AdaptiveRayGen {
    /// A stage with these parameters.
    pub fn new(params: AdaptiveParams) -> Self {
        AdaptiveRayGen {
            params,
            buffers: None,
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
                let (o, d) = info.jittered_primary_ray(x, y);
                rays.set(lane, o, d);
            }
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> Manifest {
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
    .param(
        "epsilon",
        Value::Float(1e-4),
        "Largest RGB distance between framebuffer and old image that counts as unchanged.",
    )
    .param(
        "n",
        Value::Int(5),
        "Minimum shots: the criterion counts only once S(P) > n.",
    )
    .param(
        "n_eps",
        Value::Int(50),
        "Minimum criterion fulfilments: a pixel is a candidate once K > n_eps.",
    )
    .build()
}

/// Builds the stage from its parameters.
pub fn create(params: &Params<'_>) -> Result<AdaptiveRayGen, PluginError> {
    let bad = |key: &str, message: &str| PluginError::InvalidParam {
        key: key.into(),
        message: message.into(),
    };
    let epsilon = params.float("epsilon")?;
    if !(epsilon >= 0.0 && epsilon.is_finite()) {
        return Err(bad("epsilon", "must be a finite number >= 0"));
    }
    let n = params.int("n")?;
    let n_eps = params.int("n_eps")?;
    let n = u32::try_from(n).map_err(|_| bad("n", "must be an integer >= 0"))?;
    let n_eps = i16::try_from(n_eps)
        .ok()
        .filter(|&v| (0..=MAX_N_EPS).contains(&v))
        .ok_or_else(|| {
            bad(
                "n_eps",
                "must be an integer in 0..=32766 (K is stored in 16 bits)",
            )
        })?;
    Ok(AdaptiveRayGen::new(AdaptiveParams {
        epsilon: epsilon.min(f64::from(f32::MAX)) as f32,
        n,
        n_eps,
    }))
}

tessera_sdk::export_stage!(manifest: manifest, create: create);
