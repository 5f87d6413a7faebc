//! Provides the acceleration structure: a BVH8 collapsed from obvhs's BVH2 over every
//! triangle of the scene, traversed with SIMD node tests (eight child boxes at once: one AVX
//! register, or two SSE halves) and triangles stored four to a block in SIMD layout, in leaf
//! order. Single rays for bounces and
//! shadow rays; [`Accel::closest_pack`] traverses a 2x2 pack of primary rays together.
//!
//! The instructions are picked at run time ([`SimdLevel::detect`]): SSE on any x86_64 CPU,
//! 256-bit node tests and the SSE triangle test compiled with AVX2 where present, plain arrays
//! elsewhere.
//!
//! This file holds the layout (nodes, triangle blocks, leaf references) and the queries the
//! engine calls; the work is in the files beside it, build first, then tracing: `build.rs`
//! (obvhs's BVH2, padded), `collapse.rs` (the least-cost BVH8), `memory.rs` (2 MB pages,
//! prefetches), `ray.rs` (per-ray set-up, the box and triangle tests), `traverse.rs` (single
//! rays: closest hit, occlusion) and `traverse_pack.rs` (2x2 packs of primary rays).

mod build;
mod collapse;
mod memory;
mod ray;
mod traverse;
mod traverse_pack;

use glam::{Vec3, Vec3A};

#[cfg(target_arch = "x86_64")]
use super::simd::Sse;
use super::simd::{Pair, Portable};

/// Result of a closest-hit query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Hit {
    /// Ray parameter of the hit.
    pub t: f32,
    /// Scene triangle index.
    pub prim: u32,
    /// Barycentric of vertex 1.
    pub u: f32,
    /// Barycentric of vertex 2.
    pub v: f32,
}

/// Bit of a child reference that marks a leaf. A leaf reference holds its number of triangle
/// blocks less one in the bits from [`COUNT_SHIFT`], and its first block below them.
const LEAF: u32 = 1 << 31;
/// Where a leaf reference's block count starts (three bits: one to eight blocks).
const COUNT_SHIFT: u32 = 28;
/// Most blocks a leaf reference can name (the collapse makes leaves of at most
/// `collapse::COLLAPSE_LEAF_TRIS` triangles, or of an obvhs leaf: two blocks).
const MAX_LEAF_BLOCKS: usize = 8;
/// Triangles per block ([`Tri4`]).
const LEAF_TRIS: u32 = 4;
/// An unused child slot (its box is empty, so no ray ever reaches it).
const EMPTY: u32 = u32::MAX;
/// Traversal stack entries kept on the machine stack; deeper trees use a heap stack.
const STACK: usize = 192;
/// Ize's bound on the rounding error of the slab test ("Robust BVH Ray Traversal", JCGT
/// 2013), 1 + 2 gamma(4): far distances carry four roundings (the difference, the inverse,
/// its scaling by this factor, the product), so scaling the inverse of the far planes by it
/// means rounding never culls a box the ray touches. The boxes are padded as well (see
/// `build.rs`).
const ROBUST: f32 = 1.0 + 2.0 * (4.0 * f32::EPSILON * 0.5) / (1.0 - 4.0 * f32::EPSILON * 0.5);

/// Children per node.
const WIDTH: usize = 8;

/// A BVH8 node: the boxes of its eight children in SIMD layout and their references (224
/// bytes in four cache lines).
#[repr(C, align(64))]
#[derive(Clone, Copy, Debug)]
struct Node8 {
    /// `bounds[2 * axis]`: the children's minima along `axis`; `bounds[2 * axis + 1]`: maxima.
    bounds: [[f32; WIDTH]; 6],
    /// Inner node index, a leaf reference (`LEAF`, block count, first block), or `EMPTY`.
    child: [u32; WIDTH],
}

impl Node8 {
    const EMPTY: Node8 = Node8 {
        bounds: [
            [f32::INFINITY; WIDTH],
            [f32::NEG_INFINITY; WIDTH],
            [f32::INFINITY; WIDTH],
            [f32::NEG_INFINITY; WIDTH],
            [f32::INFINITY; WIDTH],
            [f32::NEG_INFINITY; WIDTH],
        ],
        child: [EMPTY; WIDTH],
    };
}

/// Four triangles in SIMD layout: `v[vertex][axis][lane]`. A leaf's last block repeats its
/// last triangle in unused lanes (a duplicate hit changes nothing).
#[repr(C, align(16))]
#[derive(Clone, Copy, Debug)]
struct Tri4 {
    v: [[[f32; 4]; 3]; 3],
    /// Scene triangle index of each lane.
    prim: [u32; 4],
}

/// Which instructions the traversal runs on, detected once at build time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SimdLevel {
    /// Plain arrays (any CPU).
    Portable,
    /// SSE (the x86_64 baseline).
    Sse,
    /// The SSE code compiled with AVX2 enabled (VEX three-operand forms; x86_64 CPUs that
    /// have it).
    Avx2,
}

impl SimdLevel {
    /// The best level this CPU runs.
    pub fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                SimdLevel::Avx2
            } else {
                SimdLevel::Sse
            }
        }
        #[cfg(not(target_arch = "x86_64"))]
        SimdLevel::Portable
    }
}

/// BVH8 collapsed from obvhs's BVH2, with the triangles in SIMD blocks in leaf order.
pub struct Accel {
    nodes: Vec<Node8>,
    blocks: Vec<Tri4>,
    triangles: usize,
    /// Stack slots the deepest traversal can need.
    stack_need: usize,
    level: SimdLevel,
    /// Whether incoherent queries prefetch the children they will visit: only where the
    /// structure does not fit in the L2 cache (see `memory::PREFETCH_ABOVE`).
    prefetch: bool,
}

/// Whether a ray can hit anything: finite origin, finite non-zero direction.
#[inline(always)]
fn valid_ray(o: Vec3, d: Vec3) -> bool {
    let (o, d) = (Vec3A::from(o), Vec3A::from(d));
    // x * 0 is 0 exactly when x is finite (inf and NaN give NaN): a few vector operations
    // rather than six scalar tests and their branches.
    (o * 0.0 + d * 0.0).cmpeq(Vec3A::ZERO).all() && d.cmpne(Vec3A::ZERO).any()
}

/// The traversal compiled with AVX2 enabled (picked at run time by `SimdLevel::detect`).
#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::super::simd::{Avx, SseVex};
    use super::{Accel, Hit, Vec3, Vec3A};

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn closest_avx2<const PREFETCH: bool>(
        a: &Accel,
        o: Vec3A,
        d: Vec3A,
        t: f32,
    ) -> Option<Hit> {
        a.closest_impl::<SseVex, Avx, PREFETCH>(o, d, t)
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn occluded_avx2<const SKIP: bool, const PREFETCH: bool>(
        a: &Accel,
        o: Vec3A,
        d: Vec3A,
        t: f32,
        skip: u32,
    ) -> bool {
        a.occluded_impl::<SseVex, Avx, SKIP, PREFETCH>(o, d, t, skip)
    }

    #[target_feature(enable = "avx2")]
    pub(super) unsafe fn closest_pack_avx2(
        a: &Accel,
        origins: &[Vec3; 4],
        directions: &[Vec3; 4],
        mask: u32,
    ) -> [Option<Hit>; 4] {
        a.closest_pack_impl::<SseVex, Avx>(origins, directions, mask)
    }
}

impl Accel {
    /// The node `i` (indices come from the build, so they are in range).
    #[inline(always)]
    fn node(&self, i: u32) -> &Node8 {
        debug_assert!((i as usize) < self.nodes.len());
        // SAFETY: every inner child reference was pushed by `collapse` as an index of `nodes`.
        unsafe { self.nodes.get_unchecked(i as usize) }
    }

    /// The first block and the number of blocks of leaf reference `child`.
    #[inline(always)]
    fn leaf_range(child: u32) -> (usize, usize) {
        let first = (child & ((1 << COUNT_SHIFT) - 1)) as usize;
        let count = ((child & !LEAF) >> COUNT_SHIFT) as usize + 1;
        (first, count)
    }

    /// The triangle blocks of leaf reference `child`.
    #[inline(always)]
    fn leaf(&self, child: u32) -> &[Tri4] {
        let (first, count) = Self::leaf_range(child);
        debug_assert!(first + count <= self.blocks.len());
        // SAFETY: `collapse` stores `first` and `count` of blocks it pushed.
        unsafe { self.blocks.get_unchecked(first..first + count) }
    }

    /// Closest hit of the ray (origin, direction) with t in (0, t_max). A zero or non-finite
    /// direction is a miss. Of several hits at the same t, the lowest scene triangle wins.
    /// For rays of any coherence (bounces); [`Accel::closest_coherent`] gives the same hit.
    #[inline]
    pub fn closest(&self, origin: Vec3, direction: Vec3, t_max: f32) -> Option<Hit> {
        if self.prefetch {
            self.closest_dispatch::<true>(origin, direction, t_max)
        } else {
            self.closest_dispatch::<false>(origin, direction, t_max)
        }
    }

    /// [`Accel::closest`] for rays that travel together with their neighbours (primary rays of
    /// neighbouring pixels): the nodes they visit are in cache, so it never prefetches.
    #[inline]
    pub fn closest_coherent(&self, origin: Vec3, direction: Vec3, t_max: f32) -> Option<Hit> {
        self.closest_dispatch::<false>(origin, direction, t_max)
    }

    #[inline]
    fn closest_dispatch<const PREFETCH: bool>(
        &self,
        origin: Vec3,
        direction: Vec3,
        t_max: f32,
    ) -> Option<Hit> {
        if self.nodes.is_empty() || !valid_ray(origin, direction) {
            return None;
        }
        let (o, d) = (Vec3A::from(origin), Vec3A::from(direction));
        match self.level {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `build_with` keeps Avx2 only where the CPU has it.
            SimdLevel::Avx2 => unsafe { x86::closest_avx2::<PREFETCH>(self, o, d, t_max) },
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Sse => self.closest_sse::<PREFETCH>(o, d, t_max),
            _ => self.closest_portable::<PREFETCH>(o, d, t_max),
        }
    }

    // The traversal of each level out of line: the dispatch above stays a few instructions
    // that inline into the caller, without the frame and saved registers of a traversal.

    #[cfg(target_arch = "x86_64")]
    #[inline(never)]
    fn closest_sse<const PREFETCH: bool>(&self, o: Vec3A, d: Vec3A, t_max: f32) -> Option<Hit> {
        self.closest_impl::<Sse, Pair<Sse>, PREFETCH>(o, d, t_max)
    }

    #[inline(never)]
    fn closest_portable<const PREFETCH: bool>(&self, o: Vec3A, d: Vec3A, t: f32) -> Option<Hit> {
        self.closest_impl::<Portable, Pair<Portable>, PREFETCH>(o, d, t)
    }

    #[cfg(target_arch = "x86_64")]
    #[inline(never)]
    fn occluded_sse<const SKIP: bool, const PREFETCH: bool>(
        &self,
        o: Vec3A,
        d: Vec3A,
        t_max: f32,
        skip: u32,
    ) -> bool {
        self.occluded_impl::<Sse, Pair<Sse>, SKIP, PREFETCH>(o, d, t_max, skip)
    }

    #[inline(never)]
    fn occluded_portable<const SKIP: bool, const PREFETCH: bool>(
        &self,
        o: Vec3A,
        d: Vec3A,
        t_max: f32,
        skip: u32,
    ) -> bool {
        self.occluded_impl::<Portable, Pair<Portable>, SKIP, PREFETCH>(o, d, t_max, skip)
    }

    /// Closest hits (t in (0, inf)) of the lanes of `mask` of a 2x2 pack, traversing the BVH
    /// together; other lanes get `None`. Exactly the hits of [`Accel::closest`] lane by lane.
    ///
    /// For primary rays (`Engine::trace_pack`): the four rays of neighbouring pixels visit
    /// nearly the same nodes, so their node tests run side by side (independent work where a
    /// single ray waits on each step) and share the loads and cache misses.
    /// `bench/rays_median.py`, primary rays, median of 7 processes against single rays:
    /// - the Cornell box: 1.27x on 1 thread, 1.13x on 2;
    /// - the dragon: 1.1x-1.3x, where the children visited later are prefetched as well.
    ///
    /// Callgrind counts about as many instructions for packs (633 against 628 per ray on the
    /// dragon): the gain is in latency, which it does not model.
    pub fn closest_pack(
        &self,
        origins: &[Vec3; 4],
        directions: &[Vec3; 4],
        mask: u32,
    ) -> [Option<Hit>; 4] {
        if self.nodes.is_empty() {
            return [None; 4];
        }
        match self.level {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `build_with` keeps Avx2 only where the CPU has it.
            SimdLevel::Avx2 => unsafe { x86::closest_pack_avx2(self, origins, directions, mask) },
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Sse => self.closest_pack_impl::<Sse, Pair<Sse>>(origins, directions, mask),
            _ => self.closest_pack_impl::<Portable, Pair<Portable>>(origins, directions, mask),
        }
    }

    #[inline]
    fn occluded_dispatch<const SKIP: bool, const PREFETCH: bool>(
        &self,
        origin: Vec3,
        direction: Vec3,
        t_max: f32,
        skip: u32,
    ) -> bool {
        if self.nodes.is_empty() || !valid_ray(origin, direction) {
            return false;
        }
        let (o, d) = (Vec3A::from(origin), Vec3A::from(direction));
        match self.level {
            #[cfg(target_arch = "x86_64")]
            // SAFETY: `build_with` keeps Avx2 only where the CPU has it.
            SimdLevel::Avx2 => unsafe {
                x86::occluded_avx2::<SKIP, PREFETCH>(self, o, d, t_max, skip)
            },
            #[cfg(target_arch = "x86_64")]
            SimdLevel::Sse => self.occluded_sse::<SKIP, PREFETCH>(o, d, t_max, skip),
            _ => self.occluded_portable::<SKIP, PREFETCH>(o, d, t_max, skip),
        }
    }

    /// Whether anything blocks the ray before `t_max`.
    #[inline]
    pub fn occluded(&self, origin: Vec3, direction: Vec3, t_max: f32) -> bool {
        if self.prefetch {
            self.occluded_dispatch::<false, true>(origin, direction, t_max, 0)
        } else {
            self.occluded_dispatch::<false, false>(origin, direction, t_max, 0)
        }
    }

    /// Whether anything but scene triangle `skip` blocks the ray before `t_max` (shadow rays
    /// leaving a point lifted off its own triangle, see `engine::light`).
    #[inline]
    pub fn occluded_except(&self, origin: Vec3, direction: Vec3, t_max: f32, skip: u32) -> bool {
        if self.prefetch {
            self.occluded_dispatch::<true, true>(origin, direction, t_max, skip)
        } else {
            self.occluded_dispatch::<true, false>(origin, direction, t_max, skip)
        }
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.triangles
    }

    /// Whether the structure holds no triangle.
    pub fn is_empty(&self) -> bool {
        self.triangles == 0
    }

    /// The instruction level the traversal runs on.
    pub fn simd_level(&self) -> SimdLevel {
        self.level
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Random rays through the bunny: from outside aimed inside its box, and from inside.
    pub(super) fn bunny_rays() -> (Vec<[Vec3; 3]>, Vec<(Vec3, Vec3)>) {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/meshes");
        let mesh = crate::scene::off::load_off(&dir.join("bunny00.off")).unwrap();
        let tris: Vec<[Vec3; 3]> = mesh
            .triangles
            .iter()
            .map(|t| t.map(|i| Vec3::from(mesh.positions[i as usize])))
            .collect();
        let (lo, hi) = tris.iter().flatten().fold(
            (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
            |(lo, hi), v| (lo.min(*v), hi.max(*v)),
        );
        let rays = (0..4000u32)
            .map(|i| {
                let r = |d| tessera_sdk::sampler::sample_1d(5, i, 0, d);
                let p = |k| lo + (hi - lo) * Vec3::new(r(k), r(k + 1), r(k + 2));
                let o = if i % 2 == 0 {
                    p(0)
                } else {
                    p(0) * 3.0 - lo - hi
                };
                (o, p(3) - o)
            })
            .collect();
        (tris, rays)
    }

    /// The portable, SSE and AVX2 traversals give bit-identical hits (same t, triangle and
    /// barycentrics) and occlusion, so the level a CPU picks never changes an image.
    #[test]
    fn every_simd_level_gives_identical_hits() {
        let (tris, rays) = bunny_rays();
        let levels = [SimdLevel::Portable, SimdLevel::Sse, SimdLevel::Avx2];
        let accels: Vec<Accel> = levels
            .iter()
            .map(|&l| Accel::build_with(&tris, l))
            .collect();
        let mut hits = 0;
        for &(o, d) in &rays {
            let reference = accels[0].closest(o, d, f32::INFINITY);
            hits += usize::from(reference.is_some());
            let t_half = reference.map_or(1.0, |h| h.t * 0.5);
            for a in &accels[1..] {
                assert_eq!(a.closest(o, d, f32::INFINITY), reference, "{:?}", a.level);
                assert_eq!(
                    a.occluded(o, d, t_half),
                    accels[0].occluded(o, d, t_half),
                    "{:?}",
                    a.level
                );
            }
        }
        assert!(hits > 1000 && hits < rays.len(), "{hits} hits");
    }
}
