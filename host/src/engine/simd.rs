//! Four-lane f32 vectors for the BVH4 traversal: SSE through `std::arch` on x86_64 (SSE2 is
//! part of the x86_64 baseline, so it needs no detection; `bvh` compiles the traversal once
//! more with AVX2 enabled and picks it at run time), and a portable array version everywhere
//! else (also used by a test to check the SSE version against it).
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
pub(crate) use sse::{Sse, SseVex};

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
}
