//! Four- and eight-lane f32 vectors for the BVH8 traversal: SSE through `std::arch` on x86_64
//! (SSE2 is part of the x86_64 baseline, so it needs no detection; `bvh` compiles the traversal
//! once more with AVX2 enabled, with 256-bit node tests, and picks it at run time), and a
//! portable array version everywhere else (also used by a test to check the SSE version
//! against it).
//!
//! Every operation is one IEEE-754 operation per lane with round-to-nearest, never fused, so
//! both versions give bit-identical results: the watertight triangle test depends on that.

/// Four f32 lanes.
pub(crate) trait Lanes: Copy {
    fn splat(x: f32) -> Self;
    fn load(a: &[f32; 4]) -> Self;
    fn to_array(self) -> [f32; 4];
    fn add(self, o: Self) -> Self;
    fn sub(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
    fn div(self, o: Self) -> Self;
    /// Lane-wise minimum; for a NaN lane the result is `o`.
    fn min(self, o: Self) -> Self;
    /// Lane-wise maximum; for a NaN lane the result is `o`.
    fn max(self, o: Self) -> Self;
    /// Bit i set where lane i of self < o.
    fn lt(self, o: Self) -> u32;
    /// Bit i set where lane i of self <= o.
    fn le(self, o: Self) -> u32;
    /// Bit i set where lane i of self > o.
    fn gt(self, o: Self) -> u32;
    /// Bit i set where lane i of self == o.
    fn eq(self, o: Self) -> u32;
    /// Bit i set where lane i is finite.
    #[inline(always)]
    fn finite(self) -> u32 {
        // x - x is 0 for finite x and NaN for inf and NaN.
        self.sub(self).eq(Self::splat(0.0))
    }
}

/// Eight f32 lanes, for the BVH8 node test (eight child boxes at once): one AVX register
/// where the CPU has it, two four-lane halves ([`Pair`]) elsewhere. The same IEEE-754
/// operations as [`Lanes`], never fused.
pub(crate) trait Lanes8: Copy {
    fn splat(x: f32) -> Self;
    fn load(a: &[f32; 8]) -> Self;
    fn to_array(self) -> [f32; 8];
    fn sub(self, o: Self) -> Self;
    fn mul(self, o: Self) -> Self;
    /// Lane-wise minimum; for a NaN lane the result is `o`.
    fn min(self, o: Self) -> Self;
    /// Lane-wise maximum; for a NaN lane the result is `o`.
    fn max(self, o: Self) -> Self;
    /// Bit i set where lane i of self <= o.
    fn le(self, o: Self) -> u32;
}

/// Eight lanes as two four-lane halves: lanes 0-3, then 4-7.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Pair<S>(S, S);

impl<S: Lanes> Lanes8 for Pair<S> {
    #[inline(always)]
    fn splat(x: f32) -> Self {
        Pair(S::splat(x), S::splat(x))
    }
    #[inline(always)]
    fn load(a: &[f32; 8]) -> Self {
        let (lo, hi) = (a.first_chunk::<4>(), a.last_chunk::<4>());
        // Both exist: the array has eight lanes.
        Pair(
            S::load(lo.unwrap_or(&[0.0; 4])),
            S::load(hi.unwrap_or(&[0.0; 4])),
        )
    }
    #[inline(always)]
    fn to_array(self) -> [f32; 8] {
        let (lo, hi) = (self.0.to_array(), self.1.to_array());
        std::array::from_fn(|i| if i < 4 { lo[i] } else { hi[i - 4] })
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        Pair(self.0.sub(o.0), self.1.sub(o.1))
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        Pair(self.0.mul(o.0), self.1.mul(o.1))
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        Pair(self.0.min(o.0), self.1.min(o.1))
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        Pair(self.0.max(o.0), self.1.max(o.1))
    }
    #[inline(always)]
    fn le(self, o: Self) -> u32 {
        self.0.le(o.0) | (self.1.le(o.1) << 4)
    }
}

/// The portable version: plain arrays.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Portable([f32; 4]);

macro_rules! lanewise {
    ($a:expr, $b:expr, $f:expr) => {
        Portable(std::array::from_fn(|i| $f($a.0[i], $b.0[i])))
    };
}

macro_rules! bits {
    ($a:expr, $b:expr, $f:expr) => {
        (0..4).fold(0u32, |m, i| m | (u32::from($f($a.0[i], $b.0[i])) << i))
    };
}

impl Lanes for Portable {
    #[inline(always)]
    fn splat(x: f32) -> Self {
        Portable([x; 4])
    }
    #[inline(always)]
    fn load(a: &[f32; 4]) -> Self {
        Portable(*a)
    }
    #[inline(always)]
    fn to_array(self) -> [f32; 4] {
        self.0
    }
    #[inline(always)]
    fn add(self, o: Self) -> Self {
        lanewise!(self, o, |a: f32, b: f32| a + b)
    }
    #[inline(always)]
    fn sub(self, o: Self) -> Self {
        lanewise!(self, o, |a: f32, b: f32| a - b)
    }
    #[inline(always)]
    fn mul(self, o: Self) -> Self {
        lanewise!(self, o, |a: f32, b: f32| a * b)
    }
    #[inline(always)]
    fn div(self, o: Self) -> Self {
        lanewise!(self, o, |a: f32, b: f32| a / b)
    }
    #[inline(always)]
    fn min(self, o: Self) -> Self {
        // As SSE's minps: the second operand unless a < b.
        lanewise!(self, o, |a: f32, b: f32| if a < b { a } else { b })
    }
    #[inline(always)]
    fn max(self, o: Self) -> Self {
        lanewise!(self, o, |a: f32, b: f32| if a > b { a } else { b })
    }
    #[inline(always)]
    fn lt(self, o: Self) -> u32 {
        bits!(self, o, |a: f32, b: f32| a < b)
    }
    #[inline(always)]
    fn le(self, o: Self) -> u32 {
        bits!(self, o, |a: f32, b: f32| a <= b)
    }
    #[inline(always)]
    fn gt(self, o: Self) -> u32 {
        bits!(self, o, |a: f32, b: f32| a > b)
    }
    #[inline(always)]
    fn eq(self, o: Self) -> u32 {
        bits!(self, o, |a: f32, b: f32| a == b)
    }
}

#[cfg(target_arch = "x86_64")]
pub(crate) use sse::{Avx, Sse, SseVex};

#[cfg(target_arch = "x86_64")]
mod sse {
    use std::arch::x86_64::*;

    use super::Lanes;

    /// The SSE version (x86_64 baseline instructions only).
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct Sse(__m128);

    impl Lanes for Sse {
        #[inline(always)]
        fn splat(x: f32) -> Self {
            // SAFETY: SSE is part of the x86_64 baseline.
            Sse(unsafe { _mm_set1_ps(x) })
        }
        #[inline(always)]
        fn load(a: &[f32; 4]) -> Self {
            // SAFETY: `a` is four readable f32.
            Sse(unsafe { _mm_loadu_ps(a.as_ptr()) })
        }
        #[inline(always)]
        fn to_array(self) -> [f32; 4] {
            let mut a = [0.0; 4];
            // SAFETY: `a` is four writable f32.
            unsafe { _mm_storeu_ps(a.as_mut_ptr(), self.0) };
            a
        }
        #[inline(always)]
        fn add(self, o: Self) -> Self {
            // SAFETY: SSE is part of the x86_64 baseline.
            Sse(unsafe { _mm_add_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            // SAFETY: SSE is part of the x86_64 baseline.
            Sse(unsafe { _mm_sub_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            // SAFETY: SSE is part of the x86_64 baseline.
            Sse(unsafe { _mm_mul_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn div(self, o: Self) -> Self {
            // SAFETY: SSE is part of the x86_64 baseline.
            Sse(unsafe { _mm_div_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            // SAFETY: SSE is part of the x86_64 baseline.
            Sse(unsafe { _mm_min_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            // SAFETY: SSE is part of the x86_64 baseline.
            Sse(unsafe { _mm_max_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn lt(self, o: Self) -> u32 {
            // SAFETY: SSE is part of the x86_64 baseline.
            (unsafe { _mm_movemask_ps(_mm_cmplt_ps(self.0, o.0)) }) as u32
        }
        #[inline(always)]
        fn le(self, o: Self) -> u32 {
            // SAFETY: SSE is part of the x86_64 baseline.
            (unsafe { _mm_movemask_ps(_mm_cmple_ps(self.0, o.0)) }) as u32
        }
        #[inline(always)]
        fn gt(self, o: Self) -> u32 {
            // SAFETY: SSE is part of the x86_64 baseline.
            (unsafe { _mm_movemask_ps(_mm_cmpgt_ps(self.0, o.0)) }) as u32
        }
        #[inline(always)]
        fn eq(self, o: Self) -> u32 {
            // SAFETY: SSE is part of the x86_64 baseline.
            (unsafe { _mm_movemask_ps(_mm_cmpeq_ps(self.0, o.0)) }) as u32
        }
    }

    /// The same operations as [`Sse`], as a type of its own for the traversal that `bvh`
    /// compiles with AVX2 enabled: generic code (the traversal closures) monomorphised for it
    /// is called from the AVX2 entry points only, so it is inlined there and compiled with
    /// VEX encodings. Shared with [`Sse`], it stayed one baseline copy called from both.
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct SseVex(Sse);

    macro_rules! delegate {
        ($($f:ident),*) => {$(
            #[inline(always)]
            fn $f(self, o: Self) -> Self {
                SseVex(self.0.$f(o.0))
            }
        )*};
    }
    macro_rules! delegate_mask {
        ($($f:ident),*) => {$(
            #[inline(always)]
            fn $f(self, o: Self) -> u32 {
                self.0.$f(o.0)
            }
        )*};
    }

    impl Lanes for SseVex {
        #[inline(always)]
        fn splat(x: f32) -> Self {
            SseVex(Sse::splat(x))
        }
        #[inline(always)]
        fn load(a: &[f32; 4]) -> Self {
            SseVex(Sse::load(a))
        }
        #[inline(always)]
        fn to_array(self) -> [f32; 4] {
            self.0.to_array()
        }
        delegate!(add, sub, mul, div, min, max);
        delegate_mask!(lt, le, gt, eq);
    }

    /// Eight lanes in one AVX register, for the traversal compiled with AVX2 enabled (the
    /// intrinsics below are inlined into it; the CPU must have AVX, which `bvh` checks).
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct Avx(__m256);

    impl super::Lanes8 for Avx {
        #[inline(always)]
        fn splat(x: f32) -> Self {
            // SAFETY: only reached from the AVX2 entry points (see the type).
            Avx(unsafe { _mm256_set1_ps(x) })
        }
        #[inline(always)]
        fn load(a: &[f32; 8]) -> Self {
            // SAFETY: `a` is eight readable f32; AVX as above.
            Avx(unsafe { _mm256_loadu_ps(a.as_ptr()) })
        }
        #[inline(always)]
        fn to_array(self) -> [f32; 8] {
            let mut a = [0.0; 8];
            // SAFETY: `a` is eight writable f32; AVX as above.
            unsafe { _mm256_storeu_ps(a.as_mut_ptr(), self.0) };
            a
        }
        #[inline(always)]
        fn sub(self, o: Self) -> Self {
            // SAFETY: AVX as above.
            Avx(unsafe { _mm256_sub_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn mul(self, o: Self) -> Self {
            // SAFETY: AVX as above.
            Avx(unsafe { _mm256_mul_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn min(self, o: Self) -> Self {
            // SAFETY: AVX as above.
            Avx(unsafe { _mm256_min_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn max(self, o: Self) -> Self {
            // SAFETY: AVX as above.
            Avx(unsafe { _mm256_max_ps(self.0, o.0) })
        }
        #[inline(always)]
        fn le(self, o: Self) -> u32 {
            // SAFETY: AVX as above.
            (unsafe { _mm256_movemask_ps(_mm256_cmp_ps::<_CMP_LE_OQ>(self.0, o.0)) }) as u32
        }
    }
}
