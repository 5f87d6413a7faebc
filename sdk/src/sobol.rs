//! Provides the low-discrepancy sampler: padded, shuffled, Owen-scrambled Sobol points that
//! stay a pure function of (seed, pixel, frame, dimension).
//!
//! Each call site draws from its own 2D (or 1D) sequence: the first two Sobol dimensions (van der
//! Corput and its (0,2) partner), Owen-scrambled with a seed hashed from (seed, pixel,
//! dimension), and indexed by the frame after a nested uniform shuffle of the frame index with
//! another such seed (Burley, "Practical Hash-based Owen Scrambling", JCGT 2020; pbrt-v4's
//! `PaddedSobolSampler` and `FastOwenScrambler`). So:
//! - the first 2^k frames of any pixel and dimension pair form a (0,k,2)-net: every
//!   elementary interval of area 2^-k holds exactly one point, whatever k (a progressive
//!   render stays stratified at every power of two);
//! - different pixels and different dimension pairs are decorrelated like independent
//!   samples (the padding), so no structure appears across the image;
//! - no table of samples per pixel, no sample count fixed in advance, and any frame range can
//!   be evaluated on its own (farm splits, resume).
//!
//! [`sobol_4d`] stratifies four dimensions jointly instead: Sobol dimensions 0 to 3 of one
//! shuffled index, a (3,k,4)-net whose first pair is the (0,k,2)-net above; its first two
//! numbers are `sobol_2d`'s at `dimension ^ 2^31`, which no caller draws.
//!
//! The cost is four 32-bit hash rounds and four table lookups per 2D sample, about that of
//! the independent sampler.

/// The generator matrix of Sobol dimension 1 (primitive polynomial x + 1): column `k` is
/// `v_k = v_{k-1} ^ (v_{k-1} >> 1)` from `v_0 = 1 << 31`, Pascal's triangle mod 2.
const SOBOL_DIM1: [u32; 32] = {
    let mut m = [0u32; 32];
    m[0] = 1 << 31;
    let mut k = 1;
    while k < 32 {
        m[k] = m[k - 1] ^ (m[k - 1] >> 1);
        k += 1;
    }
    m
};

/// Sobol dimension 0 of index `i`: the base-2 radical inverse (the sampler scrambles `i`
/// itself, see [`owen_scramble_reversed`]).
#[cfg(test)]
fn sobol0(i: u32) -> u32 {
    i.reverse_bits()
}

/// The generator matrix of the Sobol dimension with primitive polynomial of degree `s`,
/// inner coefficients `a` (bit j - 1 from the top is a_j, Joe and Kuo's convention) and
/// initial direction numbers `m[..s]`: column k is `m_k << (31 - k)` with
/// m_k = 2 a_1 m_{k-1} ^ 4 a_2 m_{k-2} ^ ... ^ 2^s m_{k-s} ^ m_{k-s} (Joe and Kuo 2008).
const fn generator(s: usize, a: u32, m: [u32; 3]) -> [u32; 32] {
    let mut mk = [0u32; 32];
    let mut k = 0;
    while k < 32 {
        if k < s {
            mk[k] = m[k];
        } else {
            let mut v = mk[k - s] ^ (mk[k - s] << s);
            let mut j = 1;
            while j < s {
                if (a >> (s - 1 - j)) & 1 != 0 {
                    v ^= mk[k - j] << j;
                }
                j += 1;
            }
            mk[k] = v;
        }
        k += 1;
    }
    let mut cols = [0u32; 32];
    let mut k = 0;
    while k < 32 {
        cols[k] = mk[k] << (31 - k);
        k += 1;
    }
    cols
}

/// Sobol dimension 2 (Joe and Kuo's third: x^2 + x + 1, m = 1, 3).
const SOBOL_DIM2: [u32; 32] = generator(2, 1, [1, 3, 0]);
/// Sobol dimension 3 (Joe and Kuo's fourth: x^3 + x + 1, m = 1, 3, 1).
const SOBOL_DIM3: [u32; 32] = generator(3, 1, [1, 3, 1]);

/// A generator matrix by bytes, bit-reversed: `t[b][x]` is the XOR of the columns
/// `8 b .. 8 b + 8` selected by the bits of `x`, each column bit-reversed (4 KiB). Bit
/// reversal is linear over XOR, so the lookups give the reversed product, which is what the
/// scramble works on.
const fn byte_tables(cols: &[u32; 32]) -> [[u32; 256]; 4] {
    let mut t = [[0u32; 256]; 4];
    let mut b = 0;
    while b < 4 {
        let mut x = 0;
        while x < 256 {
            let mut v = 0u32;
            let mut j = 0;
            while j < 8 {
                if x & (1 << j) != 0 {
                    v ^= cols[8 * b + j].reverse_bits();
                }
                j += 1;
            }
            t[b][x] = v;
            x += 1;
        }
        b += 1;
    }
    t
}

/// Sobol dimension 1 by bytes, bit-reversed ([`byte_tables`]).
const SOBOL_DIM1_BYTES: [[u32; 256]; 4] = byte_tables(&SOBOL_DIM1);
/// Sobol dimension 2 by bytes, bit-reversed.
const SOBOL_DIM2_BYTES: [[u32; 256]; 4] = byte_tables(&SOBOL_DIM2);
/// Sobol dimension 3 by bytes, bit-reversed.
const SOBOL_DIM3_BYTES: [[u32; 256]; 4] = byte_tables(&SOBOL_DIM3);

/// The bit-reversed product of the byte tables `t` with index `i`.
#[inline(always)]
fn product_reversed(t: &[[u32; 256]; 4], i: u32) -> u32 {
    t[0][(i & 0xff) as usize]
        ^ t[1][((i >> 8) & 0xff) as usize]
        ^ t[2][((i >> 16) & 0xff) as usize]
        ^ t[3][(i >> 24) as usize]
}

/// Sobol dimension 1 of index `i`, bit-reversed: the matrix-vector product over GF(2), one
/// table lookup per byte of `i` (the shuffled indices use all 32 bits, so a loop over the bits
/// would run 32 times).
#[inline(always)]
fn sobol1_reversed(i: u32) -> u32 {
    product_reversed(&SOBOL_DIM1_BYTES, i)
}

/// Sobol dimension 1 of index `i` (tests).
#[cfg(test)]
fn sobol1(i: u32) -> u32 {
    sobol1_reversed(i).reverse_bits()
}

/// A hash-based Owen scramble of the 32-bit fraction `v` (pbrt-v4's `FastOwenScrambler`,
/// after Laine and Karras 2011): each bit is flipped depending only on the bits above it and
/// the seed, so every elementary interval is mapped onto one of the same size.
#[inline(always)]
#[must_use]
pub fn owen_scramble(v: u32, seed: u32) -> u32 {
    owen_scramble_reversed(v.reverse_bits(), seed)
}

/// [`owen_scramble`] of the fraction whose bit-reversal is `r`: the scramble works on reversed
/// bits (a multiply carries from low bits to high ones, so each reversed bit depends only on
/// those below it), so callers that have the reversed fraction skip one reversal.
#[inline(always)]
fn owen_scramble_reversed(r: u32, seed: u32) -> u32 {
    owen_core(r, seed).reverse_bits()
}

/// [`owen_scramble_reversed`] before its final bit reversal: the scrambled fraction with its
/// bits reversed.
#[inline(always)]
fn owen_core(r: u32, seed: u32) -> u32 {
    let mut v = r;
    v ^= v.wrapping_mul(0x3d20_adea);
    v = v.wrapping_add(seed);
    v = v.wrapping_mul((seed >> 16) | 1);
    v ^= v.wrapping_mul(0x0552_6c56);
    v ^= v.wrapping_mul(0x53a2_2864);
    v
}

/// 64 random bits naming the sequence of (seed, pixel, dimension) and a role tag (1: the 1D
/// sequences, 2: the 2D ones): the last hash round of [`prefixes`]' state of the tag.
#[inline(always)]
fn seed_of(prefix: u64, dimension: u32) -> u64 {
    crate::sampler::hash_dimension(prefix, dimension)
}

/// The hash states of (seed, pixel) for the 1D and the 2D sequences, which [`seed_of`] turns
/// into each dimension's seeds.
#[inline(always)]
pub(crate) fn prefixes(seed: u64, pixel: u32) -> (u64, u64) {
    let seed = seed ^ 0x5bd1_e995_0000_0000;
    (
        crate::sampler::hash_prefix(seed, pixel, 1),
        crate::sampler::hash_prefix(seed, pixel, 2),
    )
}

/// The frame's index in the pixel's sequence after the nested uniform shuffle: the first 2^k
/// frames map onto one aligned block of 2^k Sobol indices, in scrambled order.
#[inline(always)]
fn shuffled_index(frame_rev: u32, seeds: u64) -> u32 {
    // Each bit of the index is flipped depending only on the bits above it, so the indices
    // below 2^k keep one common high part and permute their low k bits (Burley 2020, 4).
    // `owen_scramble(frame, seed)` of the frame given bit-reversed.
    owen_scramble_reversed(frame_rev, seeds as u32)
}

#[inline(always)]
fn to_unit(v: u32) -> f32 {
    (v >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// A Sobol number in [0, 1) for (seed, pixel, frame, dimension), 24 bits of precision; its
/// sequence is distinct from that of [`sobol_2d`] at the same dimension.
#[inline(always)]
#[must_use]
pub fn sobol_1d(seed: u64, pixel: u32, frame: u32, dimension: u32) -> f32 {
    sobol_1d_from(prefixes(seed, pixel).0, frame.reverse_bits(), dimension)
}

/// [`sobol_1d`] from the 1D prefix of [`prefixes`] and the bit-reversed frame.
#[inline(always)]
pub(crate) fn sobol_1d_from(prefix: u64, frame_rev: u32, dimension: u32) -> f32 {
    let s = seed_of(prefix, dimension);
    let i = shuffled_index(frame_rev, s);
    to_unit(owen_scramble_reversed(i, (s >> 32) as u32))
}

/// A 2D Sobol point in [0, 1)^2 for (seed, pixel, frame) and the dimension pair
/// (`dimension`, `dimension + 1`).
#[inline(always)]
#[must_use]
pub fn sobol_2d(seed: u64, pixel: u32, frame: u32, dimension: u32) -> [f32; 2] {
    sobol_2d_from(prefixes(seed, pixel).1, frame.reverse_bits(), dimension)
}

/// [`sobol_2d`] from the 2D prefix of [`prefixes`] and the bit-reversed frame.
#[inline(always)]
pub(crate) fn sobol_2d_from(prefix: u64, frame_rev: u32, dimension: u32) -> [f32; 2] {
    let s = seed_of(prefix, dimension);
    let i = shuffled_index(frame_rev, s);
    // A third 32-bit seed from the same 64 bits, by one more multiply-xorshift round.
    let t = (s ^ (s >> 29)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    // Both scrambles' final bit reversals as one reversal of 64 bits: reversing (x << 32 | y)
    // gives (rev(y) << 32 | rev(x)).
    let x = owen_core(i, (s >> 32) as u32);
    let y = owen_core(sobol1_reversed(i), (t >> 32) as u32);
    let both = (u64::from(x) << 32 | u64::from(y)).reverse_bits();
    [to_unit(both as u32), to_unit((both >> 32) as u32)]
}

/// A 4D Sobol point in [0, 1)^4 for (seed, pixel, frame) and the dimensions `dimension` ..
/// `dimension + 3`: Sobol dimensions 0 to 3 of one shuffled index, each Owen-scrambled with
/// its own seed. Where [`sobol_2d`] twice stratifies each pair alone (and pairs them at
/// random), this stratifies the four dimensions jointly: the first 2^k frames form a
/// (3,k,4)-net (t = the sum of the polynomial degrees less one), and each pair of the
/// first two is a (0,k,2)-net, and of the last two a (2,k,2)-net (for k <= 10; t is 0 to 2).
#[inline(always)]
#[must_use]
pub fn sobol_4d(seed: u64, pixel: u32, frame: u32, dimension: u32) -> [f32; 4] {
    sobol_4d_from(prefixes(seed, pixel).1, frame.reverse_bits(), dimension)
}

/// [`sobol_4d`] from the 2D prefix of [`prefixes`] and the bit-reversed frame; its sequence
/// is distinct from [`sobol_2d_from`]'s at the same dimension (another seed round).
#[inline(always)]
pub(crate) fn sobol_4d_from(prefix: u64, frame_rev: u32, dimension: u32) -> [f32; 4] {
    let s = seed_of(prefix, dimension ^ 0x8000_0000);
    let i = shuffled_index(frame_rev, s);
    let t = (s ^ (s >> 29)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    let w = (t ^ (t >> 31)).wrapping_mul(0x94d0_49bb_1331_11eb);
    let x = owen_core(i, (s >> 32) as u32);
    let y = owen_core(sobol1_reversed(i), (t >> 32) as u32);
    let z = owen_core(product_reversed(&SOBOL_DIM2_BYTES, i), w as u32);
    let q = owen_core(product_reversed(&SOBOL_DIM3_BYTES, i), (w >> 32) as u32);
    let xy = (u64::from(x) << 32 | u64::from(y)).reverse_bits();
    let zq = (u64::from(z) << 32 | u64::from(q)).reverse_bits();
    [
        to_unit(xy as u32),
        to_unit((xy >> 32) as u32),
        to_unit(zq as u32),
        to_unit((zq >> 32) as u32),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sampler::sample_2d;

    /// The byte tables give exactly the (bit-reversed) matrix-vector product of the generator
    /// matrix.
    #[test]
    fn dimension_1_tables_equal_the_bitwise_product() {
        let bitwise = |mut i: u32| {
            let (mut v, mut k) = (0u32, 0);
            while i != 0 {
                if i & 1 != 0 {
                    v ^= SOBOL_DIM1[k];
                }
                i >>= 1;
                k += 1;
            }
            v
        };
        let mut x = 0x9e37_79b9u32;
        for i in (0..70_000u32).chain([u32::MAX, 1 << 31, 0xdead_beef]) {
            x ^= x << 13;
            x ^= x >> 17;
            x ^= x << 5;
            assert_eq!(sobol1_reversed(i), bitwise(i).reverse_bits(), "index {i}");
            assert_eq!(sobol1_reversed(x), bitwise(x).reverse_bits(), "index {x}");
        }
        // Column k alone is the generator's column k.
        for (k, column) in SOBOL_DIM1.iter().enumerate() {
            assert_eq!(sobol1_reversed(1 << k), column.reverse_bits());
        }
    }

    /// [`generator`] reproduces dimension 1's matrix (x + 1, m = 1) and the first direction
    /// numbers of Joe and Kuo's third dimension (m = 1, 3, then m_3 = 2 m_2 ^ 4 m_1 ^ m_1 = 3
    /// and m_4 = 2 m_3 ^ 4 m_2 ^ m_2 = 9) and fourth (m = 1, 3, 1, then m_4 = 4 m_2 ^ 8 m_1 ^
    /// m_1 = 5), and every column has its diagonal bit (each dimension alone is a (0,k,1)
    /// sequence).
    #[test]
    fn generator_matrices_follow_the_recurrence() {
        assert_eq!(generator(1, 0, [1, 0, 0]), SOBOL_DIM1);
        let m = |cols: &[u32; 32], k: usize| cols[k] >> (31 - k);
        assert_eq!(
            (0..4).map(|k| m(&SOBOL_DIM2, k)).collect::<Vec<_>>(),
            [1, 3, 3, 9]
        );
        assert_eq!(
            (0..4).map(|k| m(&SOBOL_DIM3, k)).collect::<Vec<_>>(),
            [1, 3, 1, 5]
        );
        for cols in [&SOBOL_DIM1, &SOBOL_DIM2, &SOBOL_DIM3] {
            for (k, c) in cols.iter().enumerate() {
                // m_k is odd: column k's lowest set bit is bit 31 - k, its diagonal.
                assert_eq!(c.trailing_zeros() as usize, 31 - k, "column {k}");
            }
        }
    }

    /// Points per cell of the 4D grid with 2^a[j] cells along axis j.
    fn cells_4d(points: &[[f32; 4]], a: [u32; 4]) -> Vec<u32> {
        let total: u32 = a.iter().sum();
        let mut cells = vec![0u32; 1 << total];
        for p in points {
            let mut idx = 0usize;
            for j in 0..4 {
                idx = (idx << a[j]) | (p[j] * (1u32 << a[j]) as f32) as usize;
            }
            cells[idx] += 1;
        }
        cells
    }

    /// The first 2^k frames of a 4D point are a (3,k,4)-net, for k up to 10, scrambled and
    /// shuffled as the sampler draws them: every elementary box of volume 2^(3-k) holds
    /// exactly 8 points, for every shape. Its first two coordinates alone are a (0,k,2)-net
    /// and its last two a (2,k,2)-net. No tolerance: the properties are exact.
    #[test]
    fn four_d_prefixes_are_3_k_4_nets() {
        for (seed, pixel, dim) in [(0u64, 0u32, 19u32), (7, 12345, 27), (99, 7, 3)] {
            for k in 3..=10u32 {
                let pts: Vec<[f32; 4]> = (0..1u32 << k)
                    .map(|f| sobol_4d(seed, pixel, f, dim))
                    .collect();
                let m = k - 3;
                for a0 in 0..=m {
                    for a1 in 0..=m - a0 {
                        for a2 in 0..=m - a0 - a1 {
                            let a = [a0, a1, a2, m - a0 - a1 - a2];
                            let cells = cells_4d(&pts, a);
                            assert!(
                                cells.iter().all(|&c| c == 8),
                                "seed {seed} pixel {pixel} dim {dim}, k = {k}, shape {a:?}"
                            );
                        }
                    }
                }
                let first: Vec<[f32; 2]> = pts.iter().map(|p| [p[0], p[1]]).collect();
                assert_eq!(net_violations(&first, k), 0, "first pair, k = {k}");
                for a in 0..=k - 2 {
                    let cells = cells_4d(&pts, [0, 0, a, k - 2 - a]);
                    assert!(cells.iter().all(|&c| c == 4), "last pair, k = {k}, {a}");
                }
            }
        }
    }

    /// pbrt-v4 `sampling_test.cpp` (RadicalInverse): dimension 0 is the base-2 radical
    /// inverse, exactly.
    #[test]
    fn dimension_0_is_the_radical_inverse() {
        for i in 0..4096u32 {
            let mut expect = 0.0f64;
            let mut f = 0.5;
            let mut n = i;
            while n > 0 {
                expect += f * f64::from(n & 1);
                n >>= 1;
                f *= 0.5;
            }
            assert_eq!(f64::from(sobol0(i)) / 2f64.powi(32), expect, "index {i}");
        }
    }

    /// Counts of points per cell of the 2^a x 2^b grid, for every a + b = k.
    fn net_violations(points: &[[f32; 2]], k: u32) -> usize {
        let mut bad = 0;
        for a in 0..=k {
            let b = k - a;
            let mut cells = vec![0u32; 1 << k];
            for p in points {
                let x = (p[0] * (1u32 << a) as f32) as usize;
                let y = (p[1] * (1u32 << b) as f32) as usize;
                cells[(y << a) | x] += 1;
            }
            bad += cells.iter().filter(|&&c| c != 1).count();
        }
        bad
    }

    /// The unscrambled and the scrambled, shuffled points of the first 2^k frames are
    /// (0,k,2)-nets: exactly one point in every elementary interval of area 2^-k, for every
    /// shape (pbrt-v4's `sampling_test.cpp`, "Sobol, ElementaryIntervals"), for k up to 8,
    /// for many pixels, seeds and dimensions. No tolerance: the property is exact.
    #[test]
    fn every_power_of_two_prefix_is_a_0_k_2_net() {
        for k in 1..=8u32 {
            let plain: Vec<[f32; 2]> = (0..1u32 << k)
                .map(|i| [to_unit(sobol0(i)), to_unit(sobol1(i))])
                .collect();
            assert_eq!(net_violations(&plain, k), 0, "unscrambled, k = {k}");
            for (seed, pixel, dim) in [(0u64, 0u32, 0u32), (7, 12345, 16), (99, 7, 63)] {
                let pts: Vec<[f32; 2]> = (0..1u32 << k)
                    .map(|f| sobol_2d(seed, pixel, f, dim))
                    .collect();
                assert_eq!(
                    net_violations(&pts, k),
                    0,
                    "seed {seed} pixel {pixel} dim {dim}, k = {k}"
                );
            }
        }
    }

    /// 1D: the first 2^k frames put exactly one point in each interval [j/2^k, (j+1)/2^k).
    #[test]
    fn one_d_prefixes_are_stratified() {
        for k in 1..=10u32 {
            let mut cells = vec![0u32; 1 << k];
            for f in 0..1u32 << k {
                cells[(sobol_1d(3, 77, f, 21) * (1u32 << k) as f32) as usize] += 1;
            }
            assert!(cells.iter().all(|&c| c == 1), "k = {k}");
        }
    }

    /// Star discrepancy (over anchored boxes at a 64x64 grid of corners) of 256 points.
    fn discrepancy(points: &[[f32; 2]]) -> f64 {
        let n = points.len() as f64;
        let mut worst = 0.0f64;
        for gx in 1..=64 {
            for gy in 1..=64 {
                let (x, y) = (gx as f32 / 64.0, gy as f32 / 64.0);
                let inside = points.iter().filter(|p| p[0] < x && p[1] < y).count() as f64;
                worst = worst.max((inside / n - f64::from(x) * f64::from(y)).abs());
            }
        }
        worst
    }

    /// The 2D discrepancy of 256 Sobol points is far below that of 256 independent ones:
    /// averaged over 20 pixels, at most a third (a (0,8,2)-net has D* below about
    /// (log2 N)/N, ~0.03; independent points have ~1/sqrt(N), ~0.06-0.1).
    #[test]
    fn discrepancy_is_well_below_the_independent_samplers() {
        let (mut sobol, mut indep) = (0.0, 0.0);
        for pixel in 0..20u32 {
            let s: Vec<_> = (0..256).map(|f| sobol_2d(5, pixel, f, 16)).collect();
            let i: Vec<_> = (0..256).map(|f| sample_2d(5, pixel, f, 16)).collect();
            sobol += discrepancy(&s);
            indep += discrepancy(&i);
        }
        assert!(
            sobol < indep / 3.0,
            "mean D*: sobol {} vs independent {}",
            sobol / 20.0,
            indep / 20.0
        );
    }

    /// Different pixels and dimension pairs draw decorrelated sequences: the correlation of
    /// the same frame's first coordinate between neighbouring pixels, and between dimension
    /// pairs, is near 0 (|r| < 0.02 over 50,000 pairs).
    #[test]
    fn pixels_and_dimensions_are_decorrelated() {
        let corr = |f: &dyn Fn(u32) -> (f32, f32)| crate::sampler::correlation(50_000, f);
        let r_pixel = corr(&|i| {
            (
                sobol_2d(1, i % 1000, i / 1000, 16)[0],
                sobol_2d(1, i % 1000 + 1, i / 1000, 16)[0],
            )
        });
        let r_dim = corr(&|i| {
            (
                sobol_2d(1, i % 1000, i / 1000, 16)[0],
                sobol_2d(1, i % 1000, i / 1000, 24)[0],
            )
        });
        let r_1d_2d = corr(&|i| {
            (
                sobol_2d(1, i % 1000, i / 1000, 16)[0],
                sobol_1d(1, i % 1000, i / 1000, 16),
            )
        });
        for (name, r) in [("pixel", r_pixel), ("dimension", r_dim), ("1d/2d", r_1d_2d)] {
            assert!(r.abs() < 0.02, "{name} correlation {r}");
        }
    }

    /// Pure and in [0, 1).
    #[test]
    fn values_are_pure_and_in_the_unit_square() {
        for i in 0..20_000u32 {
            let p = sobol_2d(9, i, i / 7, i % 11);
            assert!(p.iter().all(|v| (0.0..1.0).contains(v)));
            assert_eq!(p, sobol_2d(9, i, i / 7, i % 11));
            let q = sobol_1d(9, i, i / 7, i % 11);
            assert!((0.0..1.0).contains(&q));
        }
    }
}
