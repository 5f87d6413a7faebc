//! Provides [`Rng`], the small deterministic generator (SplitMix64) every host unit test uses,
//! so tests are reproducible and need no extra crate.

/// SplitMix64 (Steele, Lea and Flood 2014): a 64-bit state advanced by the golden-ratio step
/// and finalised with full avalanche.
pub(crate) struct Rng(u64);

impl Rng {
    /// A generator starting from `seed`.
    pub(crate) fn new(seed: u64) -> Self {
        Rng(seed)
    }

    /// The next 64 random bits.
    pub(crate) fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A uniform number in `[0, 1)` with 24 bits of precision.
    pub(crate) fn f32(&mut self) -> f32 {
        (self.next_u64() >> 40) as f32 * (1.0 / 16_777_216.0)
    }

    /// Two uniform numbers in `[0, 1)`.
    pub(crate) fn u2(&mut self) -> [f32; 2] {
        [self.f32(), self.f32()]
    }
}
