//! Provides what the three adaptive stages and the host agree on: the names and layouts of the
//! adaptive sampler's shared buffers, the state machine by frame count, and the convergence
//! criterion with its neighbour guard as pure functions (docs/architecture.md, "The adaptive sampler", thesis
//! 5-8).
//!
//! Each adaptive stage is its own cdylib with its own statics, so state is shared only through
//! host-allocated named buffers:
//!
//! | buffer | element | per pixel | meaning |
//! |---|---|---|---|
//! | [`OLD_IMAGE`] | `[f32; 3]` | 12 B | the *old image* (thesis: altes Bild), colour at the last copy |
//! | [`CRITERION`] | `i16` | 2 B | the criterion counter K(P), saturating (thesis: Zählbild der Kriteriumserfüllungen) |
//! | [`MASK`] | `u32` words | 2 bits | the *active mask* (thesis: Bool-Bild), double-buffered; bit set = deactivated |
//!
//! 14.25 bytes per pixel in all (the thesis needed 24 1/8; the target was 16.25) for images
//! whose sides are multiples of 32 (edge tiles pad the mask); the sample count S(P) is the host
//! framebuffer's, shared with the stock chain. The mask is a [`tessera_sdk::shared::TileMask`]
//! (tile-major, so a tile writes only its own words; see [`tessera_sdk::shared::MaskLayout`]).
//! Bit 1 means *deactivated*, so a freshly zeroed buffer means "all pixels active".

/// Name of the old-image buffer.
pub const OLD_IMAGE: &str = "adaptive.old_image";
/// Name of the criterion buffer.
pub const CRITERION: &str = "adaptive.criterion";
/// Name of the double-buffered active-mask buffer.
pub const MASK: &str = "adaptive.mask";

/// Largest `n_eps`: K saturates at `i16::MAX`, and a candidate needs K > n_eps.
pub const MAX_N_EPS: i16 = i16::MAX - 1;

/// The adaptive parameters (thesis 5).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// Largest Euclidean RGB distance between framebuffer and old image that counts as
    /// "no longer changing".
    pub epsilon: f32,
    /// Minimum shots: the criterion counts only when S(P) > n.
    pub n: u32,
    /// Minimum criterion fulfilments: a pixel is a candidate once K > n_eps. At most
    /// [`MAX_N_EPS`], since K is stored in 16 bits.
    pub n_eps: i16,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            epsilon: 1e-4,
            n: 5,
            n_eps: 50,
        }
    }
}

/// What the adaptive RayGeneration does at the start of frame `frame` (frames completed).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// Shoot the active pixels, evaluate nothing (f = 0, or a frame that is not gated).
    Shoot,
    /// Copy the framebuffer colour into the old image, then shoot (f = 1).
    Copy,
    /// Evaluate the criterion, copy the colour of still-active pixels, then shoot (f >= 2).
    Evaluate,
}

/// The state machine by frame count with the light gating of thesis 6.2: evaluation and copying
/// happen only on frames lit by the headlight (`light_count == 0`) or with `f mod L == 0`.
pub fn phase(frame: u32, light_count: u32) -> Phase {
    let gated = light_count == 0 || frame.is_multiple_of(light_count);
    match frame {
        0 => Phase::Shoot,
        _ if !gated => Phase::Shoot,
        1 => Phase::Copy,
        _ => Phase::Evaluate,
    }
}

/// Step 1 of the evaluation for one active pixel: the new K and whether the pixel is a
/// candidate for deactivation. `distance` is the Euclidean RGB distance between framebuffer
/// and old image, `samples` is S(P). K also decrements (thesis 7.3), saturating.
pub fn update_criterion(k: i16, distance: f32, samples: u32, p: &Params) -> (i16, bool) {
    let k = if distance < p.epsilon && samples > p.n {
        k.saturating_add(1)
    } else {
        k.saturating_sub(1)
    };
    (k, k > p.n_eps)
}

/// Euclidean distance of two RGB colours.
pub fn rgb_distance(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt()
}

/// Step 2, the salt-and-pepper guard (thesis 7.3 rule 3 and 7.5, as the prose states it): a
/// candidate stays active if both its left and right neighbours, or both its upper and lower
/// neighbours, are active. Returns whether the candidate is deactivated.
pub fn deactivate(left: bool, right: bool, up: bool, down: bool) -> bool {
    !((left && right) || (up && down))
}

/// The frame at which (frames completed) a pixel of a constant-colour image stops being shot,
/// by running the rule of this module; `None` if it never converges within `limit` frames.
/// Used by tests that check the plugins against the rule.
pub fn constant_image_convergence_frame(p: &Params, light_count: u32, limit: u32) -> Option<u32> {
    let mut k = 0i16;
    let mut copied = false;
    for f in 0..limit {
        match phase(f, light_count) {
            Phase::Shoot => {}
            Phase::Copy => copied = true,
            Phase::Evaluate => {
                // S(P) = f after f frames; the old image equals the colour once it was copied,
                // else it is still zero and the distance is the colour's length (> epsilon for
                // any colour a test uses).
                let distance = if copied { 0.0 } else { f32::INFINITY };
                let (nk, candidate) = update_criterion(k, distance, f, p);
                k = nk;
                copied = true;
                // All pixels of a constant image become candidates together; inside a tile
                // candidates count as inactive for each other, so the guard never holds.
                if candidate {
                    return Some(f);
                }
            }
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn phases_follow_the_frame_count_and_light_gating() {
        assert_eq!(phase(0, 0), Phase::Shoot);
        assert_eq!(phase(1, 0), Phase::Copy);
        assert_eq!(phase(2, 0), Phase::Evaluate);
        assert_eq!(phase(7, 1), Phase::Evaluate);
        // L = 2: only even frames are gated; f = 1 is not, so no copy happens there.
        assert_eq!(phase(1, 2), Phase::Shoot);
        assert_eq!(phase(2, 2), Phase::Evaluate);
        assert_eq!(phase(3, 2), Phase::Shoot);
        // L = 3.
        assert_eq!(
            (0..7).map(|f| phase(f, 3)).collect::<Vec<_>>(),
            [
                Phase::Shoot,
                Phase::Shoot,
                Phase::Shoot,
                Phase::Evaluate,
                Phase::Shoot,
                Phase::Shoot,
                Phase::Evaluate
            ]
        );
    }

    #[test]
    fn criterion_counts_up_and_down_and_saturates() {
        let p = Params::default();
        assert_eq!(update_criterion(0, 0.0, 6, &p), (1, false));
        // Too few shots: decrement even when the colour is stable.
        assert_eq!(update_criterion(0, 0.0, 5, &p), (-1, false));
        // Colour still changing: decrement.
        assert_eq!(update_criterion(3, 1e-3, 100, &p), (2, false));
        // Strictly greater than n_eps.
        assert_eq!(update_criterion(50, 0.0, 100, &p), (51, true));
        assert_eq!(update_criterion(49, 0.0, 100, &p), (50, false));
        assert_eq!(update_criterion(i16::MAX, 0.0, 100, &p).0, i16::MAX);
        assert_eq!(update_criterion(i16::MIN, 1.0, 100, &p).0, i16::MIN);
        // epsilon 0: d < 0 never holds.
        let zero = Params { epsilon: 0.0, ..p };
        assert_eq!(update_criterion(0, 0.0, 100, &zero), (-1, false));
    }

    #[test]
    fn neighbour_guard_is_the_prose_rule() {
        assert!(!deactivate(true, true, false, false));
        assert!(!deactivate(false, false, true, true));
        assert!(!deactivate(true, true, true, true));
        assert!(deactivate(true, false, true, false));
        assert!(deactivate(false, true, false, true));
        assert!(deactivate(false, false, false, false));
    }

    #[test]
    fn constant_image_convergence_matches_the_closed_form() {
        // Headlight (every frame gated): K after the evaluation at frame f >= max(n, 1) is
        // (f - 1) - 2 * max(0, n - 1), so the first candidate frame is n_eps + 2 + 2*max(0, n-1).
        for (n, n_eps) in [(5u32, 50i16), (0, 0), (1, 0), (3, 1), (5, 5)] {
            let p = Params {
                epsilon: 1e-4,
                n,
                n_eps,
            };
            let expected = n_eps as u32 + 2 + 2 * n.saturating_sub(1);
            assert_eq!(
                constant_image_convergence_frame(&p, 0, 10_000),
                Some(expected),
                "n {n}, n_eps {n_eps}"
            );
        }
        // epsilon 0 never converges.
        let p = Params {
            epsilon: 0.0,
            ..Params::default()
        };
        assert_eq!(constant_image_convergence_frame(&p, 0, 10_000), None);
    }
}
