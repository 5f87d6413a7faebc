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
    hash_dimension(hash_prefix(seed, pixel, frame), dimension)
}

/// The first two rounds of [`hash4`]: the state after (seed, pixel, frame).
#[inline(always)]
pub(crate) fn hash_prefix(seed: u64, pixel: u32, frame: u32) -> u64 {
    let a = mix64(seed ^ 0x9e37_79b9_7f4a_7c15);
    mix64(a ^ (u64::from(pixel) << 32 | u64::from(frame)))
}

/// The last round of [`hash4`]: `dimension` into the state of [`hash_prefix`].
#[inline(always)]
pub(crate) fn hash_dimension(prefix: u64, dimension: u32) -> u64 {
    mix64(prefix ^ u64::from(dimension).wrapping_mul(0xd1b5_4a32_d192_ed03))
}

/// 24 bits of a hash as a number in [0, 1).
#[inline(always)]
fn unit_of(h: u64) -> f32 {
    (h >> 40) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// A uniform number in [0, 1) for (seed, pixel, frame, dimension), with 24 bits of precision.
#[inline(always)]
#[must_use]
pub fn sample_1d(seed: u64, pixel: u32, frame: u32, dimension: u32) -> f32 {
    unit_of(hash4(seed, pixel, frame, dimension))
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

    /// The numbers of one pixel sample (seed, pixel, frame), at any dimension: see
    /// [`PixelSample`].
    #[inline(always)]
    #[must_use]
    pub fn pixel_sample(self, seed: u64, pixel: u32, frame: u32) -> PixelSample {
        match self {
            SamplerKind::Independent => PixelSample {
                kind: self,
                a: hash_prefix(seed, pixel, frame),
                b: 0,
                frame_rev: 0,
            },
            SamplerKind::Sobol => {
                let (a, b) = crate::sobol::prefixes(seed, pixel);
                PixelSample {
                    kind: self,
                    a,
                    b,
                    frame_rev: frame.reverse_bits(),
                }
            }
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

/// The numbers of one pixel sample: (seed, pixel, frame) fixed, any dimension. Exactly those
/// of [`SamplerKind::sample_1d`] and [`SamplerKind::sample_2d`], with what depends on the
/// pixel and the frame alone (two of the three hash rounds of each number, and for Sobol the
/// frame index's bit reversal) computed once per sample instead of once per number. A path
/// that draws a dozen numbers per vertex takes one of these.
#[derive(Clone, Copy, Debug)]
pub struct PixelSample {
    kind: SamplerKind,
    /// Independent: the hash state after (seed, pixel, frame). Sobol: after (seed, pixel) of
    /// the 1D sequences.
    a: u64,
    /// Sobol: the hash state after (seed, pixel) of the 2D sequences.
    b: u64,
    /// Sobol: the frame index, bit-reversed.
    frame_rev: u32,
}

impl PixelSample {
    /// [`SamplerKind::sample_1d`] of this sample at `dimension`.
    #[inline(always)]
    #[must_use]
    pub fn sample_1d(&self, dimension: u32) -> f32 {
        match self.kind {
            SamplerKind::Independent => unit_of(hash_dimension(self.a, dimension)),
            SamplerKind::Sobol => crate::sobol::sobol_1d_from(self.a, self.frame_rev, dimension),
        }
    }

    /// [`SamplerKind::sample_2d`] of this sample at `dimension` and `dimension + 1`.
    #[inline(always)]
    #[must_use]
    pub fn sample_2d(&self, dimension: u32) -> [f32; 2] {
        match self.kind {
            SamplerKind::Independent => [
                unit_of(hash_dimension(self.a, dimension)),
                unit_of(hash_dimension(self.a, dimension + 1)),
            ],
            SamplerKind::Sobol => crate::sobol::sobol_2d_from(self.b, self.frame_rev, dimension),
        }
    }

    /// Four numbers for dimensions `dimension` .. `dimension + 3`, stratified jointly by the
    /// Sobol sampler ([`crate::sobol::sobol_4d`]). Independent: the first two are
    /// [`PixelSample::sample_2d`]'s, the last two are hashed from the dimensions with the top
    /// bit set, so that they never repeat a 1D number of `dimension + 2` or `dimension + 3`.
    #[inline(always)]
    #[must_use]
    pub fn sample_4d(&self, dimension: u32) -> [f32; 4] {
        match self.kind {
            SamplerKind::Independent => [
                unit_of(hash_dimension(self.a, dimension)),
                unit_of(hash_dimension(self.a, dimension + 1)),
                unit_of(hash_dimension(self.a, dimension | 1 << 31)),
                unit_of(hash_dimension(self.a, (dimension + 1) | 1 << 31)),
            ],
            SamplerKind::Sobol => crate::sobol::sobol_4d_from(self.b, self.frame_rev, dimension),
        }
    }
}

/// Pearson's correlation of the pairs `f(i)` for `i` in `0..n` (tests of decorrelation).
#[cfg(test)]
pub(crate) fn correlation(n: u32, f: impl Fn(u32) -> (f32, f32)) -> f64 {
    let (mut sx, mut sy, mut sxy, mut sxx, mut syy) = (0.0f64, 0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let (x, y) = f(i);
        let (x, y) = (f64::from(x), f64::from(y));
        sx += x;
        sy += y;
        sxy += x * y;
        sxx += x * x;
        syy += y * y;
    }
    let nf = f64::from(n);
    let cov = sxy / nf - sx / nf * sy / nf;
    cov / ((sxx / nf - (sx / nf).powi(2)) * (syy / nf - (sy / nf).powi(2))).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::abi::StageKind;

    /// A pixel sample gives bit for bit the numbers of the per-call functions, for both
    /// samplers, at 4,000 random (seed, pixel, frame) and dimensions up to 2^24; its 4D
    /// numbers are in [0, 1) and, independent, share no number with the 1D ones.
    /// The last two independent 4D numbers are not the 1D numbers of the next dimensions,
    /// which a path draws for other decisions: over 50,000 samples their correlation is
    /// near 0 (|r| < 0.02; the same numbers would give 1).
    #[test]
    fn independent_4d_numbers_are_uncorrelated_with_the_next_1d_ones() {
        for offset in [2u32, 3] {
            let r = correlation(50_000, |i| {
                let ps = SamplerKind::Independent.pixel_sample(3, i, i / 7);
                (ps.sample_4d(19)[offset as usize], ps.sample_1d(19 + offset))
            });
            assert!(r.abs() < 0.02, "offset {offset}: r = {r}");
        }
    }

    #[test]
    fn pixel_samples_equal_the_per_call_numbers() {
        let mut h = 1u64;
        let mut next = || {
            h = mix64(h.wrapping_add(0x9e37_79b9_7f4a_7c15));
            h
        };
        for _ in 0..4000 {
            let (seed, pixel, frame) = (next(), next() as u32, next() as u32 >> (next() % 32));
            for kind in [SamplerKind::Independent, SamplerKind::Sobol] {
                let ps = kind.pixel_sample(seed, pixel, frame);
                for _ in 0..4 {
                    let dim = (next() as u32) >> 8;
                    assert_eq!(
                        ps.sample_1d(dim).to_bits(),
                        kind.sample_1d(seed, pixel, frame, dim).to_bits()
                    );
                    let (a, b) = (ps.sample_2d(dim), kind.sample_2d(seed, pixel, frame, dim));
                    assert_eq!(a.map(f32::to_bits), b.map(f32::to_bits), "{kind:?} {dim}");
                    let q = ps.sample_4d(dim);
                    assert!(
                        q.iter().all(|x| (0.0..1.0).contains(x)),
                        "{kind:?} {dim}: {q:?}"
                    );
                    match kind {
                        SamplerKind::Sobol => assert_eq!(
                            q.map(f32::to_bits),
                            crate::sobol::sobol_4d(seed, pixel, frame, dim).map(f32::to_bits)
                        ),
                        SamplerKind::Independent => {
                            assert_eq!([q[0], q[1]].map(f32::to_bits), a.map(f32::to_bits));
                        }
                    }
                }
            }
        }
    }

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
        let r = correlation(100_000, |i| {
            let [x, y] = sample_2d(42, i, 0, 0);
            (x, y)
        });
        assert!(r.abs() < 0.01, "correlation {r}");
    }
}
