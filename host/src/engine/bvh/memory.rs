//! Provides how the structure sits in memory: nodes and triangle blocks on 2 MB pages
//! ([`huge_pages`]), and the prefetch of a child the traversal visits later
//! (`Accel::prefetch_child`), used only on structures larger than the L2 cache
//! ([`PREFETCH_ABOVE`]).

use super::{Accel, LEAF};

/// Structures larger than this (bytes of nodes and triangle blocks) prefetch children on
/// incoherent rays. On the dragon (58 MB) that makes incoherent closest hits ~1.35x faster;
/// on coherent rays, and on scenes that stay in cache, the prefetches only cost instructions.
pub(super) const PREFETCH_ABOVE: usize = 1 << 20;

/// `v` moved to memory that the kernel backs with 2 MB pages where it can (Linux, arrays of
/// several MB; `madvise(MADV_HUGEPAGE)` before the pages are first touched, as Embree does).
/// The dragon's 58 MB of nodes and blocks span ~15,000 pages of 4 KB, far more than the TLB
/// holds, so an incoherent ray missed the TLB at nearly every node; on 2 MB pages they are
/// ~30. Measured on the dragon (`tessera bench rays`, six alternating runs, median ratio to
/// Embree): incoherent closest hits 0.73x -> 0.79x, occlusion 0.78x -> 0.85x.
pub(super) fn huge_pages<T: Copy>(v: Vec<T>) -> Vec<T> {
    #[cfg(target_os = "linux")]
    {
        let bytes = std::mem::size_of_val(v.as_slice());
        if bytes >= HUGE_PAGES_ABOVE {
            let mut out = Vec::with_capacity(v.len());
            let start = out.as_ptr() as usize;
            let page = start & !4095;
            // SAFETY: the range lies in the allocation of `out` (rounded down to its first
            // page, which belongs to the same mapping); madvise only changes how the
            // untouched pages are backed.
            unsafe {
                libc::madvise(
                    page as *mut libc::c_void,
                    start + bytes - page,
                    libc::MADV_HUGEPAGE,
                )
            };
            out.extend_from_slice(&v);
            return out;
        }
    }
    v
}

/// Arrays of at least this many bytes go to 2 MB pages ([`huge_pages`]).
const HUGE_PAGES_ABOVE: usize = 4 << 20;

impl Accel {
    /// Asks the CPU to fetch child `child` (a node or a leaf's blocks) into the cache: the
    /// traversal visits it later, and on incoherent rays its loads miss (most of the
    /// traversal's time was spent waiting on them). Issued as the children are pushed, the
    /// misses overlap. Always four lines (a node; up to 256 bytes of blocks), so the
    /// prefetches need no branch.
    #[inline(always)]
    pub(super) fn prefetch_child(&self, child: u32) {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
            let (first, count) = Self::leaf_range(child);
            let start = if child & LEAF != 0 {
                // SAFETY (of the arithmetic): `collapse` stores blocks it pushed.
                self.blocks.as_ptr().wrapping_add(first).cast::<i8>()
            } else {
                self.nodes
                    .as_ptr()
                    .wrapping_add(child as usize)
                    .cast::<i8>()
            };
            // A leaf of one block (160 bytes) lies in three lines: its fourth prefetch
            // repeats the third rather than fetch a line it does not need.
            let fourth = if child & LEAF != 0 && count == 1 {
                128
            } else {
                192
            };
            for line in [0, 64, 128, fourth] {
                // SAFETY: a prefetch never faults, whatever the address.
                unsafe { _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(line)) };
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        let _ = child;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Moving an array to 2 MB pages keeps its contents, above and below the threshold.
    #[test]
    fn huge_pages_keep_the_contents() {
        for n in [1000, HUGE_PAGES_ABOVE / 4 + 12_345] {
            let v: Vec<u32> = (0..n as u32)
                .map(|i| i.wrapping_mul(2_654_435_761))
                .collect();
            let moved = huge_pages(v.clone());
            assert_eq!(moved, v, "{n} elements");
        }
    }
}
