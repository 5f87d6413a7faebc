//! Provides what the variance chain's stages agree on: the names and layouts of their shared
//! buffers, the per-pixel error estimate, the evaluation schedule and the neighbourhood rule as
//! pure functions (docs/variance-sampler.md).
//!
//! The chain stops each pixel once an estimate of *its own* error is below a threshold, rather
//! than once its mean stops changing (the thesis's criterion, `adaptive-*`). Each stage is its
//! own cdylib, so state is shared only through host-allocated named buffers:
//!
//! | buffer | element | per pixel | written by | meaning |
//! |---|---|---|---|---|
//! | [`M2`] | `[f32; 3]` | 12 B | Shade | sum of squared deviations from the running mean, per channel (Welford) |
//! | [`MASK`] | `u32` words | 2 bits | RayGeneration | stopped pixels, double-buffered; bit set = stopped |
//! | [`BELOW`] | `u32` words | 2 bits | RayGeneration | pixels whose estimate was below the threshold at the last evaluation, double-buffered |
//! | [`SHADED`] | `u32` | (4 B in all) | Shade | frames shaded, so the RayGeneration can refuse a chain without this Shade |
//!
//! 12.5 bytes per pixel for images whose sides are multiples of 32. The mean and the sample
//! count are the host framebuffer's. Both masks are [`tessera_sdk::shared::TileMask`]s
//! (tile-major, so a tile writes only its own words; see [`tessera_sdk::shared::MaskLayout`]);
//! a zeroed buffer means "every pixel active, none below".
//!
//! Why second moments and not Cycles' half buffer: the half buffer (the mean of every other
//! sample, also 12 B per pixel) gives one draw of the error, |I - A|, whose spread is as large
//! as the error itself, so single pixels stop early by luck; the second moments give an
//! estimate with n - 1 degrees of freedom at the same memory. The half buffer's advantage, that
//! it sees the benefit of correlated (stratified) sampling, does not apply to tessera's
//! independent per-frame samples, and with L rotating lights every other sample would put
//! all of one light's samples into one half for even L.

/// Name of the second-moment buffer.
pub const M2: &str = "variance.m2";
/// Name of the double-buffered stopped-pixel mask.
pub const MASK: &str = "variance.mask";
/// Name of the double-buffered below-threshold mask.
pub const BELOW: &str = "variance.below";
/// Name of the one-word buffer counting the frames the variance Shade has run.
pub const SHADED: &str = "variance.shaded";

/// Offset of the relative error's denominator, as in pbrt-v4's MRSE (`(v - r)^2 / (r +
/// 0.01)^2`), so that the estimate is in the units of the metric the chain is judged by.
pub const RELATIVE_OFFSET: f32 = 0.01;

/// Largest neighbourhood radius: a tile reads at most one tile beyond its border.
pub const MAX_RADIUS: u32 = 4;

/// The parameters of the variance chain.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Params {
    /// A pixel is below once its estimated relative error ([`relative_error`]) is below this.
    pub threshold: f32,
    /// Samples a pixel needs before it is evaluated (at least 2).
    pub min_samples: u32,
    /// Frames between evaluations (rounded up to a multiple of the light count).
    pub interval: u32,
    /// Radius of the neighbourhood that must be below for a pixel to stop (1 = 3x3).
    pub radius: u32,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            threshold: 0.01,
            min_samples: 64,
            interval: 16,
            radius: 1,
        }
    }
}

/// Welford's update of the sum of squared deviations `m2` of one channel when sample `x`
/// joins `n` earlier samples with mean `mean`; the host's merge makes the new mean
/// `mean + (x - mean) / (n + 1)`.
#[inline]
pub fn welford(m2: f32, mean: f32, n: u32, x: f32) -> f32 {
    let delta = x - mean;
    let new_mean = mean + delta / (n as f32 + 1.0);
    m2 + delta * (x - new_mean)
}

/// The estimated relative standard error of a pixel's mean after `n` samples: per channel the
/// sample variance `m2 / (n - 1)` over `n`, divided by `(mean + 0.01)^2`, averaged over the
/// three channels, square root. Its square is the pixel's expected contribution to the MRSE
/// against the true value. Infinite below two samples.
#[inline]
pub fn relative_error(mean: [f32; 3], m2: [f32; 3], n: u32) -> f32 {
    if n < 2 {
        return f32::INFINITY;
    }
    let n = n as f32;
    let mut sum = 0.0;
    for c in 0..3 {
        let var_of_mean = m2[c].max(0.0) / ((n - 1.0) * n);
        let d = mean[c].max(0.0) + RELATIVE_OFFSET;
        sum += var_of_mean / (d * d);
    }
    (sum / 3.0).sqrt()
}

/// Frames between evaluations: `interval` rounded up to a multiple of the light count, so that
/// every light contributed equally to the samples a pixel stops with.
pub fn period(interval: u32, light_count: u32) -> u32 {
    let l = light_count.max(1);
    interval.max(1).div_ceil(l) * l
}

/// Whether the RayGeneration evaluates the estimate at the start of frame `frame` (frames
/// completed): when `frame + 1` is a multiple of the period, so that a pixel stopped by the
/// evaluation (one frame later, after the neighbourhood rule) holds a multiple of the period's
/// samples.
pub fn is_evaluation(frame: u32, interval: u32, light_count: u32) -> bool {
    (frame + 1).is_multiple_of(period(interval, light_count))
}

/// Whether a pixel counts as below the threshold at an evaluation: it has at least
/// `min_samples` samples and its estimate is below `threshold`.
#[inline]
pub fn is_below(error: f32, samples: u32, p: &Params) -> bool {
    samples >= p.min_samples.max(2) && error < p.threshold
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A small deterministic generator for the tests (xorshift).
    fn uniform(state: &mut u64) -> f32 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 40) as f32 / (1u64 << 24) as f32
    }

    #[test]
    fn welford_matches_the_two_pass_variance() {
        let mut s = 0x9e37_79b9_7f4a_7c15u64;
        let xs: Vec<f32> = (0..1000).map(|_| uniform(&mut s) * 3.0).collect();
        let (mut mean, mut m2) = (0.0f32, 0.0f32);
        for (i, &x) in xs.iter().enumerate() {
            m2 = welford(m2, mean, i as u32, x);
            mean += (x - mean) / (i as f32 + 1.0);
        }
        let m = xs.iter().map(|&x| f64::from(x)).sum::<f64>() / 1000.0;
        let two_pass = xs.iter().map(|&x| (f64::from(x) - m).powi(2)).sum::<f64>();
        assert!(
            (f64::from(m2) / two_pass - 1.0).abs() < 1e-4,
            "{m2} vs {two_pass}"
        );
    }

    #[test]
    fn relative_error_is_the_standard_error_over_the_offset_mean() {
        // Variance 0.04 per channel after 101 samples: m2 = 4; standard error sqrt(0.04/101).
        let e = relative_error([0.49; 3], [4.0; 3], 101);
        let expected = (0.04f32 / 101.0).sqrt() / 0.5;
        assert!((e - expected).abs() < 1e-6 * expected.max(1.0), "{e}");
        // A constant pixel has no error; fewer than two samples have no estimate.
        assert_eq!(relative_error([0.3; 3], [0.0; 3], 50), 0.0);
        assert_eq!(relative_error([0.3; 3], [0.0; 3], 1), f32::INFINITY);
        // The channels average: noise in one of three channels counts a third of its square.
        let one = relative_error([0.49, 0.49, 0.49], [4.0, 0.0, 0.0], 101);
        assert!((one - expected / 3f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn relative_error_predicts_the_spread_of_the_mean() {
        // 2000 pixels of 64 uniform samples in [0, 1): the estimate averaged over pixels must
        // match the measured relative error of their means within 5 %.
        let mut s = 12345u64;
        let (mut est2, mut true2) = (0.0f64, 0.0f64);
        for _ in 0..2000 {
            let (mut mean, mut m2) = (0.0f32, 0.0f32);
            for i in 0..64u32 {
                let x = uniform(&mut s);
                m2 = welford(m2, mean, i, x);
                mean += (x - mean) / (i as f32 + 1.0);
            }
            let e = relative_error([mean; 3], [m2; 3], 64);
            est2 += f64::from(e * e);
            let t = (mean - 0.5) / (0.5 + RELATIVE_OFFSET);
            true2 += f64::from(t * t);
        }
        let ratio = (est2 / true2).sqrt();
        assert!((ratio - 1.0).abs() < 0.05, "estimate / truth = {ratio}");
    }

    #[test]
    fn evaluations_fall_on_multiples_of_the_light_rotation() {
        assert_eq!(period(16, 0), 16);
        assert_eq!(period(16, 3), 18);
        assert_eq!(period(1, 4), 4);
        assert_eq!(period(0, 0), 1);
        let frames: Vec<u32> = (0..50).filter(|&f| is_evaluation(f, 16, 1)).collect();
        assert_eq!(frames, [15, 31, 47]);
        let frames: Vec<u32> = (0..40).filter(|&f| is_evaluation(f, 16, 3)).collect();
        assert_eq!(frames, [17, 35]);
    }

    #[test]
    fn below_needs_the_minimum_samples_and_a_small_estimate() {
        let p = Params::default();
        assert!(is_below(0.005, 64, &p));
        assert!(!is_below(0.005, 63, &p));
        assert!(!is_below(0.01, 1000, &p));
        // Two samples at least, whatever min_samples says.
        let p0 = Params {
            min_samples: 0,
            ..p
        };
        assert!(!is_below(0.0, 1, &p0));
        assert!(is_below(0.0, 2, &p0));
    }
}
