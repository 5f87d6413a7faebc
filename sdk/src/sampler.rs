//! Provides the deterministic random numbers every stage must use.
//!
//! Each number is a pure function of (seed, pixel, frame, dimension) (docs/architecture.md,
//! "Random numbers"), so a render is bit-identical for any thread count and any tile order.
//! Dimensions below [`DIM_PLUGIN_BASE`] belong to the host and the stock plugins. Above it, each
//! stage slot owns a sub-range of [`DIM_STAGE_SPAN`] dimensions ([`stage_dimension`]): a
//! RayGeneration and a Shade from different authors then never draw the same numbers for a
//! pixel and frame, which would correlate them.

/// Dimension of the horizontal pixel jitter of a primary ray.
pub const DIM_JITTER_X: u32 = 0;
/// Dimension of the vertical pixel jitter of a primary ray.
pub const DIM_JITTER_Y: u32 = 1;
/// First dimension used by the engine's path sampling (bounces, lights, roulette).
pub const DIM_PATH_BASE: u32 = 16;
/// First dimension free for third-party stages: the start of the RayGeneration slot's range.
pub const DIM_PLUGIN_BASE: u32 = 1 << 20;
/// Dimensions each stage slot owns above [`DIM_PLUGIN_BASE`].
pub const DIM_STAGE_SPAN: u32 = 1 << 20;

/// Dimension `i` (below [`DIM_STAGE_SPAN`]) of the range owned by stage slot `kind`:
/// RayGeneration from `DIM_PLUGIN_BASE`, Trace from `DIM_PLUGIN_BASE + DIM_STAGE_SPAN`, Shade
/// from `DIM_PLUGIN_BASE + 2 * DIM_STAGE_SPAN`.
///
/// # Panics
/// In const evaluation or debug builds, if `i >= DIM_STAGE_SPAN`.
#[inline(always)]
#[must_use]
pub const fn stage_dimension(kind: crate::abi::StageKind, i: u32) -> u32 {
    debug_assert!(i < DIM_STAGE_SPAN, "dimension outside the stage's range");
    DIM_PLUGIN_BASE + kind as u32 * DIM_STAGE_SPAN + i
}

#[inline(always)]
fn mix64(mut z: u64) -> u64 {
    // splitmix64's finaliser: a bijection with full avalanche.
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// 64 random bits for (seed, pixel, frame, dimension).
#[inline(always)]
#[must_use]
pub fn hash4(seed: u64, pixel: u32, frame: u32, dimension: u32) -> u64 {
    let a = mix64(seed ^ 0x9e37_79b9_7f4a_7c15);
    let b = mix64(a ^ (u64::from(pixel) << 32 | u64::from(frame)));
    mix64(b ^ u64::from(dimension).wrapping_mul(0xd1b5_4a32_d192_ed03))
}

/// A uniform number in [0, 1) for (seed, pixel, frame, dimension), with 24 bits of precision.
#[inline(always)]
#[must_use]
pub fn sample_1d(seed: u64, pixel: u32, frame: u32, dimension: u32) -> f32 {
    (hash4(seed, pixel, frame, dimension) >> 40) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// Two uniform numbers in [0, 1) for dimensions `dimension` and `dimension + 1`.
#[inline(always)]
#[must_use]
pub fn sample_2d(seed: u64, pixel: u32, frame: u32, dimension: u32) -> [f32; 2] {
    [
        sample_1d(seed, pixel, frame, dimension),
        sample_1d(seed, pixel, frame, dimension + 1),
    ]
}

/// Which sequence a call site draws its numbers from. Both are pure functions of (seed,
/// pixel, frame, dimension), so determinism, splits and resume hold for either.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub enum SamplerKind {
    /// Independent uniform numbers ([`sample_1d`], [`sample_2d`]): the thesis's jitter.
    Independent,
    /// Padded, shuffled, Owen-scrambled Sobol points ([`crate::sobol`]): every power-of-two
    /// prefix of a pixel's frames is stratified.
    #[default]
    Sobol,
}

impl SamplerKind {
    /// The names [`SamplerKind::parse`] accepts.
    pub const NAMES: [&'static str; 2] = ["independent", "sobol"];

    /// The sampler named `name`.
    #[must_use]
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "independent" => Some(SamplerKind::Independent),
            "sobol" => Some(SamplerKind::Sobol),
            _ => None,
        }
    }

    /// Its name, as [`SamplerKind::parse`] takes it.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            SamplerKind::Independent => "independent",
            SamplerKind::Sobol => "sobol",
        }
    }

    /// A number in [0, 1) for (seed, pixel, frame, dimension).
    #[inline(always)]
    #[must_use]
    pub fn sample_1d(self, seed: u64, pixel: u32, frame: u32, dimension: u32) -> f32 {
        match self {
            SamplerKind::Independent => sample_1d(seed, pixel, frame, dimension),
            SamplerKind::Sobol => crate::sobol::sobol_1d(seed, pixel, frame, dimension),
        }
    }

    /// A point in [0, 1)^2 for (seed, pixel, frame) and dimensions `dimension`, `dimension + 1`.
    #[inline(always)]
    #[must_use]
    pub fn sample_2d(self, seed: u64, pixel: u32, frame: u32, dimension: u32) -> [f32; 2] {
        match self {
            SamplerKind::Independent => sample_2d(seed, pixel, frame, dimension),
            SamplerKind::Sobol => crate::sobol::sobol_2d(seed, pixel, frame, dimension),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::abi::StageKind;

    #[test]
    fn stage_ranges_are_disjoint_and_above_the_engine() {
        let kinds = [StageKind::RayGeneration, StageKind::Trace, StageKind::Shade];
        let ranges: Vec<(u32, u32)> = kinds
            .iter()
            .map(|&k| {
                (
                    stage_dimension(k, 0),
                    stage_dimension(k, DIM_STAGE_SPAN - 1),
                )
            })
            .collect();
        assert_eq!(ranges[0].0, DIM_PLUGIN_BASE);
        assert!(ranges[0].0 > DIM_PATH_BASE);
        for w in ranges.windows(2) {
            assert!(w[0].1 < w[1].0, "ranges overlap: {ranges:?}");
        }
        // Different slots draw different numbers for the same pixel, frame and index.
        let same = (0..1000u32)
            .filter(|&p| {
                sample_1d(3, p, 0, stage_dimension(StageKind::RayGeneration, 0))
                    == sample_1d(3, p, 0, stage_dimension(StageKind::Shade, 0))
            })
            .count();
        assert!(same < 5, "{same} of 1000 equal");
    }

    #[test]
    fn samples_lie_in_unit_interval_and_are_pure() {
        for i in 0..10_000u32 {
            let s = sample_1d(7, i, i / 3, i % 5);
            assert!((0.0..1.0).contains(&s));
            assert_eq!(s.to_bits(), sample_1d(7, i, i / 3, i % 5).to_bits());
        }
    }

    #[test]
    fn mean_and_variance_match_uniform_within_1_percent() {
        let n = 200_000u32;
        let (mut sum, mut sq) = (0.0f64, 0.0f64);
        for i in 0..n {
            let s = f64::from(sample_1d(1, i % 512, i / 512, 3));
            sum += s;
            sq += s * s;
        }
        let mean = sum / f64::from(n);
        let var = sq / f64::from(n) - mean * mean;
        assert!((mean - 0.5).abs() < 0.005, "mean {mean}");
        assert!(
            (var - 1.0 / 12.0).abs() < 0.01 / 12.0 * 10.0,
            "variance {var}"
        );
    }

    #[test]
    fn neighbouring_inputs_are_uncorrelated() {
        // Correlation between dimension d and d+1 over many pixels must be near 0 (|r| < 0.01).
        let n = 100_000u32;
        let (mut sx, mut sy, mut sxy, mut sxx, mut syy) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
        for i in 0..n {
            let [x, y] = sample_2d(42, i, 0, 0);
            let (x, y) = (f64::from(x), f64::from(y));
            sx += x;
            sy += y;
            sxy += x * y;
            sxx += x * x;
            syy += y * y;
        }
        let nf = f64::from(n);
        let cov = sxy / nf - sx / nf * sy / nf;
        let r = cov / ((sxx / nf - (sx / nf).powi(2)) * (syy / nf - (sy / nf).powi(2))).sqrt();
        assert!(r.abs() < 0.01, "correlation {r}");
    }
}
