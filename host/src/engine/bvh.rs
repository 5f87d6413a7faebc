//! Provides the acceleration structure: a BVH8 collapsed from obvhs's BVH2 over every
//! triangle of the scene, traversed with SIMD node tests (eight child boxes at once: one AVX
//! register, or two SSE halves) and triangles stored four to a block in SIMD layout, in leaf
//! order. Single rays for bounces and
//! shadow rays; [`Accel::closest_pack`] traverses a 2x2 pack of primary rays together.
//!
//! The instructions are picked at run time ([`SimdLevel::detect`]): SSE on any x86_64 CPU,
//! 256-bit node tests and the SSE triangle test compiled with AVX2 where present, plain arrays
//! elsewhere.

use std::mem::MaybeUninit;

use glam::{Vec3, Vec3A};
use obvhs::{
    bvh2::{builder::build_bvh2_from_tris, Bvh2},
    triangle::Triangle,
    BvhBuildParams,
};

#[cfg(target_arch = "x86_64")]
use super::simd::Sse;
use super::simd::{Lanes, Lanes8, Pair, Portable};

/// A triangle prepared for the scalar reference test: its three vertices.
#[cfg(test)]
#[derive(Clone, Copy, Debug)]
struct TriAccel {
    v: [Vec3A; 3],
}

/// Per-ray set-up of the watertight test (Woop, Benthin, Wald, "Watertight Ray/Triangle
/// Intersection", JCGT 2013): the axes permuted so the ray runs along z, and the shear.
#[derive(Clone, Copy, Debug)]
struct RaySetup {
    org: Vec3A,
    k: [usize; 3],
    /// `k` as byte offsets ([`TriRay::k`]).
    k_off: &'static [usize; 3],
    shear: [f32; 3],
}

/// [kx, ky, kz] of [`RaySetup`] by the axis of largest |d| (`pick`: 0 for z, 1 for x, 2 for y,
/// 3 unused) and by the swap of x and y that keeps the winding where the ray runs along -z.
static AXES: [[[usize; 3]; 2]; 4] = [
    [[0, 1, 2], [1, 0, 2]],
    [[1, 2, 0], [2, 1, 0]],
    [[2, 0, 1], [0, 2, 1]],
    [[0, 1, 2], [1, 0, 2]],
];

/// [`AXES`] as byte offsets in a vertex of a [`Tri4`] ([`TriRay::k`]).
static AXIS_OFFSETS: [[[usize; 3]; 2]; 4] = {
    let mut t = [[[0; 3]; 2]; 4];
    let mut i = 0;
    while i < 8 {
        let (pick, swap) = (i / 2, i % 2);
        let mut a = 0;
        while a < 3 {
            t[pick][swap][a] = AXES[pick][swap][a] * AXIS;
            a += 1;
        }
        i += 1;
    }
    t
};

impl RaySetup {
    /// Without branches: the axis picks were a branch each (0.9 mispredictions per
    /// incoherent ray), so they are table lookups.
    #[inline(always)]
    fn new(org: Vec3A, d: Vec3A) -> Self {
        let a = d.abs();
        let x_gt_y = a.x > a.y;
        // `pick` of AXES: 1 where x is largest, 2 where y is, 0 where z is (ties broken as in
        // `pack_setup`).
        let pick = ((x_gt_y & (a.x > a.z)) as usize) | (((!x_gt_y & (a.y > a.z)) as usize) << 1);
        let d = d.to_array();
        let kz = AXES[pick][0][2];
        debug_assert!(kz < 3);
        // SAFETY: every axis in AXES is 0, 1 or 2.
        let dz = unsafe { *d.get_unchecked(kz) };
        let swap = (dz < 0.0) as usize;
        let [kx, ky, kz] = AXES[pick][swap];
        debug_assert!(kx < 3 && ky < 3);
        // SAFETY: as above, for kx and ky.
        let (dx, dy) = unsafe { (*d.get_unchecked(kx), *d.get_unchecked(ky)) };
        RaySetup {
            org,
            k: [kx, ky, kz],
            k_off: &AXIS_OFFSETS[pick][swap],
            // One division: the shear's x and y from its z by multiplication (a rounding
            // more than dividing each, the same for every triangle the ray meets, which is
            // all the watertight test needs; Embree shears with a reciprocal too).
            shear: {
                let sz = 1.0 / dz;
                [dx * sz, dy * sz, sz]
            },
        }
    }
}

/// A ray prepared for [`tri4_test`]: [`RaySetup`] with the permuted origin and the shear
/// broadcast to the lanes, once per ray rather than once per triangle block.
#[derive(Clone, Copy)]
struct TriRay<S> {
    /// Byte offsets of axes kx, ky, kz in a vertex of a [`Tri4`] ([`AXIS`] times the axis):
    /// added to the vertex's address without scaling, as [`BoxRay`]'s plane offsets.
    k: [usize; 3],
    o: [S; 3],
    s: [S; 3],
}

impl<S: Lanes> TriRay<S> {
    #[inline(always)]
    fn new(r: &RaySetup) -> Self {
        let o = r.org.to_array();
        let [kx, ky, kz] = r.k;
        TriRay {
            k: *r.k_off,
            o: [S::splat(o[kx]), S::splat(o[ky]), S::splat(o[kz])],
            s: r.shear.map(S::splat),
        }
    }
}

/// Bytes of one axis of a [`Tri4`] vertex (four f32).
const AXIS: usize = 16;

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
/// [`COLLAPSE_LEAF_TRIS`] triangles, or of an obvhs leaf: two blocks).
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
/// `build`).
const ROBUST: f32 = 1.0 + 2.0 * (4.0 * f32::EPSILON * 0.5) / (1.0 - 4.0 * f32::EPSILON * 0.5);

/// obvhs's build for scenes that fit in the L2 cache (at most [`SMALL_SCENE_TRIS`]
/// triangles), with one triangle per BVH2 leaf: the collapse to BVH8 groups triangles into
/// leaf blocks itself (see `collapse`). obvhs's own leaves (up to eight triangles, merged by a
/// cost model of scalar BVH2 traversal) can join triangles far apart: in the Cornell box one
/// leaf held the right wall and a face of the tall block, so its box filled half the room
/// (2.4 blocks per ray; with leaves of one triangle, rays there run 1.2x-1.3x faster). On
/// the dragon (871k triangles) the finer tree is deeper and larger, and primary closest hits
/// ran ~12% slower, so larger scenes keep obvhs's leaves ([`BVH2_PARAMS`]). With the
/// least-cost collapse ([`collapse_costs`]) they still ran ~7% slower (0.99x against 1.06x
/// Embree, five alternating runs), incoherent rays no faster.
const BVH2_PARAMS_SMALL: BvhBuildParams = BvhBuildParams {
    max_prims_per_leaf: 1,
    ..BvhBuildParams::medium_build()
};

/// obvhs's build for scenes larger than [`SMALL_SCENE_TRIS`].
const BVH2_PARAMS: BvhBuildParams = BvhBuildParams::medium_build();

/// Scenes up to this many triangles (about 1 MB of nodes and blocks, as [`PREFETCH_ABOVE`])
/// build with [`BVH2_PARAMS_SMALL`].
const SMALL_SCENE_TRIS: usize = 16_384;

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

/// The best hit so far: the smallest (t, scene triangle) pair, so the result does not depend on
/// the order leaves are visited in (packs and single rays agree exactly).
#[derive(Clone, Copy, Debug)]
struct Best {
    t: f32,
    prim: u32,
    u: f32,
    v: f32,
}

impl Best {
    fn none(t_max: f32) -> Self {
        Best {
            t: t_max,
            prim: u32::MAX,
            u: 0.0,
            v: 0.0,
        }
    }

    fn hit(&self, t_max: f32) -> Option<Hit> {
        (self.prim != u32::MAX && self.t < t_max).then_some(Hit {
            t: self.t,
            prim: self.prim,
            u: self.u,
            v: self.v,
        })
    }
}

/// A ray prepared for the slab test: origin, inverse direction, and which bound of each axis
/// it meets first.
#[derive(Clone, Copy)]
struct BoxRay<S> {
    o: [S; 3],
    inv: [S; 3],
    /// `inv` scaled by [`ROBUST`], for the far planes.
    inv_far: [S; 3],
    /// Byte offsets in a [`Node8`] of the plane of each axis met first, then of each met last
    /// ([`OCTANT_PLANES`] of the ray's octant): offsets rather than indices, so the node test
    /// adds them to the node's address without scaling them first (12 of its 44 instructions
    /// were those multiplications), and a reference to a table rather than six values worked
    /// out per ray.
    planes: &'static [usize; 6],
}

/// [`BoxRay::planes`] by octant: bit `a` of the octant is set where the ray runs toward -a,
/// so it meets the maximum of axis a first.
static OCTANT_PLANES: [[usize; 6]; 8] = {
    let mut t = [[0; 6]; 8];
    let mut oct = 0;
    while oct < 8 {
        let mut a = 0;
        while a < 3 {
            let near = 2 * a + ((oct >> a) & 1);
            t[oct][a] = near * PLANE;
            t[oct][3 + a] = (near ^ 1) * PLANE;
            a += 1;
        }
        oct += 1;
    }
    t
};

/// Bytes of one plane of a [`Node8`] (eight f32).
const PLANE: usize = 4 * WIDTH;

/// The plane of `n` at byte offset `off` (a [`BoxRay`] offset).
#[inline(always)]
fn plane_at(n: &Node8, off: usize) -> &[f32; WIDTH] {
    debug_assert!(off.is_multiple_of(PLANE) && off < 6 * PLANE);
    // SAFETY: `off` is a multiple of PLANE below 6 * PLANE (BoxRay's offsets are built from
    // plane indices 0..6), so it names one of the six planes of `bounds`, the first field of
    // the `repr(C)` node.
    unsafe {
        &*(n as *const Node8)
            .cast::<u8>()
            .add(off)
            .cast::<[f32; WIDTH]>()
    }
}

impl<S: Lanes8> BoxRay<S> {
    #[inline(always)]
    fn new(o: Vec3A, d: Vec3A) -> Self {
        // A zero component becomes a tiny one: the slab test stays finite (no 0 * inf).
        let tiny = d.abs().cmplt(Vec3A::splat(1e-30));
        let inv = Vec3A::select(tiny, Vec3A::splat(1e-30).copysign(d), d).recip();
        let neg = inv.cmplt(Vec3A::ZERO).bitmask() as usize;
        BoxRay {
            o: [S::splat(o.x), S::splat(o.y), S::splat(o.z)],
            inv: [S::splat(inv.x), S::splat(inv.y), S::splat(inv.z)],
            inv_far: (inv * ROBUST).to_array().map(S::splat),
            planes: &OCTANT_PLANES[neg & 7],
        }
    }
}

/// The children of `n` the ray meets with t in [0, t_max]: bit mask and entry distances.
#[inline(always)]
fn node_test<W: Lanes8>(n: &Node8, r: &BoxRay<W>, t_max: f32) -> (u32, W) {
    slab_test(r, t_max, |k| plane_at(n, r.planes[k]))
}

/// [`node_test`] with the planes named by index in `bounds` (`idx`: [`BoxRay::planes`] over
/// [`PLANE`]), for the occlusion query: with offsets, its loop kept the ray on the stack.
#[inline(always)]
fn node_test_indexed<W: Lanes8>(
    n: &Node8,
    r: &BoxRay<W>,
    idx: &[usize; 6],
    t_max: f32,
) -> (u32, W) {
    slab_test(r, t_max, |k| &n.bounds[idx[k]])
}

/// The slab test of `r` against the planes `plane(k)`: k = 0, 1, 2 those of axes x, y, z the
/// ray meets first, k = 3, 4, 5 those it meets last.
#[inline(always)]
fn slab_test<'a, W: Lanes8>(
    r: &BoxRay<W>,
    t_max: f32,
    plane: impl Fn(usize) -> &'a [f32; WIDTH],
) -> (u32, W) {
    let t = |k: usize, inv: &[W; 3]| W::load(plane(k)).sub(r.o[k % 3]).mul(inv[k % 3]);
    // Balanced trees of max and min: two steps after the planes rather than four.
    let tn = t(0, &r.inv)
        .max(t(1, &r.inv))
        .max(t(2, &r.inv).max(W::splat(0.0)));
    let tf = t(3, &r.inv_far)
        .min(t(4, &r.inv_far))
        .min(t(5, &r.inv_far).min(W::splat(t_max)));
    (tn.le(tf), tn)
}

/// The rays of a pack of one octant as intervals, for one conservative slab test of the
/// four ([`Interval::test`]) in place of four.
struct Interval<W> {
    /// Per axis, the origin coordinate that makes the near plane's distance least (the
    /// largest where the rays run toward +a, the smallest where toward -a)...
    o_near: [W; 3],
    /// ... and the one that makes the far plane's distance greatest.
    o_far: [W; 3],
    /// Least and greatest [`BoxRay::inv`] of the four per axis.
    inv: [[W; 2]; 3],
    /// Least and greatest [`BoxRay::inv_far`].
    inv_far: [[W; 2]; 3],
    /// The planes met first and last ([`BoxRay::planes`], the same for the four).
    planes: &'static [usize; 6],
    /// The same planes as indices in [`Node8::bounds`].
    idx: [usize; 6],
}

impl<W: Lanes8> Interval<W> {
    /// The intervals of the rays of `b`, which run into one octant
    /// ([`PackBoxes::one_octant`]).
    #[inline(always)]
    fn new(b: &PackBoxes) -> Self {
        let lo = |v: glam::Vec4| W::splat(v.min_element());
        let hi = |v: glam::Vec4| W::splat(v.max_element());
        // The rays run toward -a where bit a of the octant is set, and meet the maximum first.
        let oct = (b.negative[0] & 1) | ((b.negative[1] & 1) << 1) | ((b.negative[2] & 1) << 2);
        let near = |a: usize| {
            if b.negative[a] != 0 {
                lo(b.o[a])
            } else {
                hi(b.o[a])
            }
        };
        let far = |a: usize| {
            if b.negative[a] != 0 {
                hi(b.o[a])
            } else {
                lo(b.o[a])
            }
        };
        Interval {
            o_near: [near(0), near(1), near(2)],
            o_far: [far(0), far(1), far(2)],
            inv: [
                [lo(b.inv[0]), hi(b.inv[0])],
                [lo(b.inv[1]), hi(b.inv[1])],
                [lo(b.inv[2]), hi(b.inv[2])],
            ],
            inv_far: [
                [lo(b.inv_far[0]), hi(b.inv_far[0])],
                [lo(b.inv_far[1]), hi(b.inv_far[1])],
                [lo(b.inv_far[2]), hi(b.inv_far[2])],
            ],
            planes: &OCTANT_PLANES[oct as usize],
            idx: OCTANT_PLANES[oct as usize].map(|off| off / PLANE),
        }
    }

    /// The children of `n` that any of the rays may meet with t in [0, t_max]: a superset of
    /// the union of [`node_test`] of each, and entry distances no greater than any of theirs.
    ///
    /// Each ray's test computes t = fl(fl(p - o) * inv) per plane p. Rounding to nearest is
    /// monotone in each operand, and the rays' inverses along an axis share a sign, so over
    /// the four rays t is least at `o_near` and one of the two inverses, and greatest at
    /// `o_far` and one of the two: the same operations on those values bound every ray's t
    /// exactly, not up to rounding. The near distance is then the greatest over the axes of
    /// those least values (no more than any ray's greatest), and the far distance the least
    /// of the greatest (no less than any ray's least).
    #[inline(always)]
    fn test(&self, n: &Node8, t_max: f32) -> (u32, W) {
        let p = |k: usize| W::load(plane_at(n, self.planes[k]));
        let near = |a: usize| {
            let x = p(a).sub(self.o_near[a]);
            x.mul(self.inv[a][0]).min(x.mul(self.inv[a][1]))
        };
        let far = |a: usize| {
            let x = p(3 + a).sub(self.o_far[a]);
            x.mul(self.inv_far[a][0]).max(x.mul(self.inv_far[a][1]))
        };
        let tn = near(0).max(near(1)).max(near(2).max(W::splat(0.0)));
        let tf = far(0).min(far(1)).min(far(2).min(W::splat(t_max)));
        (tn.le(tf), tn)
    }
}

/// The watertight test ([`Accel::intersect`], the same operations lane by lane) on four
/// triangles: mask of lanes hit with t in (0, t_max] and (t, v, w, det) per lane.
#[inline(always)]
fn tri4_test<S: Lanes>(b: &Tri4, r: &TriRay<S>, t_max: f32) -> (u32, S, S, S, S) {
    let [kx, ky, kz] = r.k;
    let [ox, oy, oz] = r.o;
    let [sx, sy, sz] = r.s;
    let vertex = |i: usize| {
        let v = (&b.v[i] as *const [[f32; 4]; 3]).cast::<u8>();
        debug_assert!([kx, ky, kz]
            .iter()
            .all(|&k| k.is_multiple_of(AXIS) && k < 3 * AXIS));
        // SAFETY: `TriRay`'s offsets are AXIS times an axis that `RaySetup::new` picks from
        // 0, 1, 2, so each names one of the vertex's three axes.
        let (vx, vy, vz) = unsafe {
            let axis = |k: usize| &*v.add(k).cast::<[f32; 4]>();
            (axis(kx), axis(ky), axis(kz))
        };
        let z = S::load(vz).sub(oz);
        (
            S::load(vx).sub(ox).sub(sx.mul(z)),
            S::load(vy).sub(oy).sub(sy.mul(z)),
            z,
        )
    };
    let (ax, ay, az) = vertex(0);
    let (bx, by, bz) = vertex(1);
    let (cx, cy, cz) = vertex(2);
    let mut u = cx.mul(by).sub(cy.mul(bx));
    let mut v = ax.mul(cy).sub(ay.mul(cx));
    let mut w = bx.mul(ay).sub(by.mul(ax));
    let zero = S::splat(0.0);
    let exact = u.eq(zero) | v.eq(zero) | w.eq(zero);
    if exact != 0 {
        // The double-precision fallback of the scalar test, for the lanes that need it.
        let [ax, ay, bx, by, cx, cy] = [ax, ay, bx, by, cx, cy].map(|x| x.to_array());
        let (mut ua, mut va, mut wa) = (u.to_array(), v.to_array(), w.to_array());
        for l in 0..4 {
            if exact & (1 << l) != 0 {
                let f = |x: [f32; 4]| f64::from(x[l]);
                let (ax, ay, bx, by, cx, cy) = (f(ax), f(ay), f(bx), f(by), f(cx), f(cy));
                ua[l] = (cx * by - cy * bx) as f32;
                va[l] = (ax * cy - ay * cx) as f32;
                wa[l] = (bx * ay - by * ax) as f32;
            }
        }
        (u, v, w) = (S::load(&ua), S::load(&va), S::load(&wa));
    }
    let neg = u.lt(zero) | v.lt(zero) | w.lt(zero);
    let pos = u.gt(zero) | v.gt(zero) | w.gt(zero);
    if (neg & pos) & 0xF == 0xF {
        // Every lane misses an edge (the common case): skip the division. The lanes that
        // pass are computed exactly as before, so the result does not change.
        return (0, zero, zero, zero, zero);
    }
    let det = u.add(v).add(w);
    let t_scaled = u
        .mul(sz.mul(az))
        .add(v.mul(sz.mul(bz)))
        .add(w.mul(sz.mul(cz)));
    let t = t_scaled.div(det);
    let ok = !(neg & pos)
        & !det.eq(zero)
        & det.finite()
        & t.gt(zero)
        & t.le(S::splat(t_max))
        & t.finite()
        & 0xF;
    (ok, t, v, w, det)
}

/// The box side of a pack's set-up, lane by lane: origins, inverse directions (a zero
/// component made tiny, as [`BoxRay::new`]), the far planes' inverses ([`BoxRay::inv_far`]),
/// and per axis the lanes whose ray runs toward -axis.
struct PackBoxes {
    o: [glam::Vec4; 3],
    d: [glam::Vec4; 3],
    inv: [glam::Vec4; 3],
    inv_far: [glam::Vec4; 3],
    negative: [u32; 3],
    /// The lanes of valid rays.
    active: u32,
}

impl PackBoxes {
    /// Whether the four rays run into one octant (neighbouring primary rays nearly always do).
    #[inline(always)]
    fn one_octant(&self) -> bool {
        self.negative.iter().all(|&m| m == 0 || m == 0xF)
    }
}

/// The box side ([`PackBoxes`]) of the four rays of a pack, computed across the lanes (one
/// vector operation for the four rays where [`BoxRay::new`] takes one per ray, and no
/// branch) with the same operations per lane, so the same values, and the lanes of `mask`
/// whose ray is valid ([`PackBoxes::active`]; `None` if there is none). Inactive lanes get a
/// copy of the first active lane's ray. The triangle side waits for the first leaf
/// ([`pack_tri_rays`]).
#[inline(always)]
fn pack_setup(origins: &[Vec3; 4], directions: &[Vec3; 4], mask: u32) -> Option<PackBoxes> {
    use glam::Vec4;
    let [o0, o1, o2, o3] = *origins;
    let [d0, d1, d2, d3] = *directions;
    let o = [
        Vec4::new(o0.x, o1.x, o2.x, o3.x),
        Vec4::new(o0.y, o1.y, o2.y, o3.y),
        Vec4::new(o0.z, o1.z, o2.z, o3.z),
    ];
    let d = [
        Vec4::new(d0.x, d1.x, d2.x, d3.x),
        Vec4::new(d0.y, d1.y, d2.y, d3.y),
        Vec4::new(d0.z, d1.z, d2.z, d3.z),
    ];
    // `valid_ray` lane by lane: finite (x * 0 == 0) and a non-zero direction.
    let finite = |a: usize| (o[a] * 0.0 + d[a] * 0.0).cmpeq(Vec4::ZERO);
    let finite = finite(0) & finite(1) & finite(2);
    let nonzero = d[0].cmpne(Vec4::ZERO) | d[1].cmpne(Vec4::ZERO) | d[2].cmpne(Vec4::ZERO);
    let active = (finite & nonzero).bitmask() & mask & 0xF;
    if active == 0 {
        return None;
    }
    let first = active.trailing_zeros() as usize;
    let lanes = glam::BVec4A::new(
        active & 1 != 0,
        active & 2 != 0,
        active & 4 != 0,
        active & 8 != 0,
    );
    let copy = |v: Vec4| Vec4::select(lanes, v, Vec4::splat(v.to_array()[first]));
    // Explicit arrays: `array::map` is left out of line in the AVX2 entry points.
    let o = [copy(o[0]), copy(o[1]), copy(o[2])];
    let d = [copy(d[0]), copy(d[1]), copy(d[2])];
    // `BoxRay::new`: a zero component becomes a tiny one.
    let recip = |c: Vec4| {
        let tiny = c.abs().cmplt(Vec4::splat(1e-30));
        Vec4::ONE / Vec4::select(tiny, Vec4::splat(1e-30).copysign(c), c)
    };
    let inv = [recip(d[0]), recip(d[1]), recip(d[2])];
    Some(PackBoxes {
        o,
        d,
        inv,
        inv_far: [inv[0] * ROBUST, inv[1] * ROBUST, inv[2] * ROBUST],
        negative: [
            inv[0].cmplt(Vec4::ZERO).bitmask(),
            inv[1].cmplt(Vec4::ZERO).bitmask(),
            inv[2].cmplt(Vec4::ZERO).bitmask(),
        ],
        active,
    })
}

/// The [`TriRay`]s of the rays of `b`, computed across the lanes as [`RaySetup::new`] computes
/// one: the axis of largest |d| becomes z; x and y follow it cyclically and swap where the ray
/// runs along -z. Only for packs that reach a leaf (a third of the dragon's primary packs).
#[inline(always)]
fn pack_tri_rays<S: Lanes>(b: &PackBoxes) -> [TriRay<S>; 4] {
    use glam::Vec4;
    let (o, d) = (&b.o, &b.d);
    let a = [d[0].abs(), d[1].abs(), d[2].abs()];
    let x_gt_y = a[0].cmpgt(a[1]);
    let z0 = x_gt_y & a[0].cmpgt(a[2]);
    let z1 = !x_gt_y & a[1].cmpgt(a[2]);
    // Component `kz`, `kx` and `ky` (before the swap) of a vector.
    let pick = |v: &[Vec4; 3], k0: usize, k1: usize, k2: usize| {
        Vec4::select(z0, v[k0], Vec4::select(z1, v[k1], v[k2]))
    };
    let (dz, dx, dy) = (pick(d, 0, 1, 2), pick(d, 1, 2, 0), pick(d, 2, 0, 1));
    let (oz, ox, oy) = (pick(o, 0, 1, 2), pick(o, 1, 2, 0), pick(o, 2, 0, 1));
    let swap = dz.cmplt(Vec4::ZERO);
    let (dx, dy) = (Vec4::select(swap, dy, dx), Vec4::select(swap, dx, dy));
    let (ox, oy) = (Vec4::select(swap, oy, ox), Vec4::select(swap, ox, oy));
    // As `RaySetup::new`: one division per lane, so a lane shears exactly as a single ray.
    let sz = Vec4::ONE / dz;
    let shear = [(dx * sz).to_array(), (dy * sz).to_array(), sz.to_array()];
    let permuted = [ox.to_array(), oy.to_array(), oz.to_array()];
    let axes = [z0.bitmask(), z1.bitmask(), swap.bitmask()];
    let tri = |l: usize| tri_ray::<S>(&permuted, &shear, axes, l);
    [tri(0), tri(1), tri(2), tri(3)]
}

/// Lane `l`'s [`BoxRay`]. A function of its own, always inlined: as a closure called four
/// times, it was left out of line.
#[inline(always)]
fn box_ray<W: Lanes8>(b: &PackBoxes, l: usize) -> BoxRay<W> {
    let bit = |m: u32| ((m >> l) & 1) as usize;
    let octant = bit(b.negative[0]) | (bit(b.negative[1]) << 1) | (bit(b.negative[2]) << 2);
    let lane = |v: &[glam::Vec4; 3]| {
        [
            W::splat(v[0].to_array()[l]),
            W::splat(v[1].to_array()[l]),
            W::splat(v[2].to_array()[l]),
        ]
    };
    BoxRay {
        o: lane(&b.o),
        inv: lane(&b.inv),
        inv_far: lane(&b.inv_far),
        planes: &OCTANT_PLANES[octant],
    }
}

/// Lane `l`'s [`TriRay`] from the lanes' permuted origins and shears and the masks of the
/// lanes whose z axis is x (`axes[0]`) or y (`axes[1]`) and whose x and y swap (`axes[2]`).
#[inline(always)]
fn tri_ray<S: Lanes>(
    permuted: &[[f32; 4]; 3],
    shear: &[[f32; 4]; 3],
    axes: [u32; 3],
    l: usize,
) -> TriRay<S> {
    let [z0, z1, swap] = axes;
    // `pick` of `RaySetup::new`: 1 where the z axis is x, 2 where it is y, 0 otherwise.
    let pick = ((z0 >> l) & 1) as usize | ((((z1 >> l) & 1) as usize) << 1);
    TriRay {
        k: AXIS_OFFSETS[pick][((swap >> l) & 1) as usize],
        o: [
            S::splat(permuted[0][l]),
            S::splat(permuted[1][l]),
            S::splat(permuted[2][l]),
        ],
        s: [
            S::splat(shear[0][l]),
            S::splat(shear[1][l]),
            S::splat(shear[2][l]),
        ],
    }
}

/// The box tests of a 2x2 pack's traversal ([`Accel::closest_pack`]).
trait PackTest<S, W> {
    /// Whether [`PackTest::node`] may pass a lane on to a leaf its ray misses, so that the
    /// traversal asks [`PackTest::leaf`] before the triangle tests.
    const NARROW_AT_LEAVES: bool;

    /// The children of `n` the rays of `lanes` may meet with t up to their best hits `bt`:
    /// byte l of the mask holds lane l's children. With the least entry distance per child.
    fn node(&self, n: &Node8, bt: &[f32; 4], lanes: u32) -> (u32, W);

    /// The lanes whose ray meets the box in slot `slot` of `n` with t in [0, t_max].
    fn leaf(&self, n: &Node8, slot: usize, t_max: S) -> u32;
}

/// Each ray on its own: four [`node_test`]s per node, so the lanes passed on are exact.
impl<S: Lanes, W: Lanes8> PackTest<S, W> for [BoxRay<W>; 4] {
    const NARROW_AT_LEAVES: bool = false;

    #[inline(always)]
    fn node(&self, n: &Node8, bt: &[f32; 4], _lanes: u32) -> (u32, W) {
        // All four rays against the eight boxes, without branches. A lane not interested in
        // this node (it missed the box, or its best hit is nearer) misses the children too,
        // up to the padding: a hit of one costs a test, never a wrong result. Inactive lanes
        // never hit (t_max = -inf).
        let mut near = W::splat(f32::INFINITY);
        let mut by_lane = 0u32;
        for l in 0..4 {
            let (hits, tn) = node_test(n, &self[l], bt[l]);
            by_lane |= hits << (8 * l);
            near = near.min(tn);
        }
        (by_lane, near)
    }

    #[inline(always)]
    fn leaf(&self, _n: &Node8, _slot: usize, _t_max: S) -> u32 {
        0xF
    }
}

/// Rays of one octant: one [`Interval::test`] per node passes the entry's lanes on to every
/// child any of them may meet; at a leaf, [`PackRays::box_test`] drops the lanes whose ray
/// misses its box (one box test of the four rays costs less than one lane's triangle test).
struct IntervalTest<S, W> {
    interval: Interval<W>,
    rays: PackRays<S>,
}

impl<S: Lanes, W: Lanes8> PackTest<S, W> for IntervalTest<S, W> {
    const NARROW_AT_LEAVES: bool = true;

    #[inline(always)]
    fn node(&self, n: &Node8, bt: &[f32; 4], lanes: u32) -> (u32, W) {
        let t_max = bt[0].max(bt[1]).max(bt[2].max(bt[3]));
        let (hits, tn) = self.interval.test(n, t_max);
        // Bit l of `lanes` to bit 8l, times the children's bits.
        let spread = (lanes & 1) | ((lanes & 2) << 7) | ((lanes & 4) << 14) | ((lanes & 8) << 21);
        (hits * spread, tn)
    }

    #[inline(always)]
    fn leaf(&self, n: &Node8, slot: usize, t_max: S) -> u32 {
        self.rays.box_test(n, slot, &self.interval.idx, t_max)
    }
}

/// A traversal stack slot of a 2x2 pack: child reference, the lanes whose rays hit its box,
/// and the least of their entry distances.
#[derive(Clone, Copy)]
struct PackEntry {
    node: u32,
    lanes: u32,
    tn: f32,
    /// Where the entry's box is: its parent node times eight plus its slot there.
    place: u32,
}

/// The four rays of a pack across the lanes: origin, inverse direction and [`BoxRay::inv_far`]
/// per axis, for one box against the four ([`PackRays::box_test`]).
struct PackRays<S> {
    o: [S; 3],
    inv: [S; 3],
    inv_far: [S; 3],
}

impl<S: Lanes> PackRays<S> {
    #[inline(always)]
    fn new(b: &PackBoxes) -> Self {
        let lanes = |v: &[glam::Vec4; 3]| {
            [
                S::load(&v[0].to_array()),
                S::load(&v[1].to_array()),
                S::load(&v[2].to_array()),
            ]
        };
        PackRays {
            o: lanes(&b.o),
            inv: lanes(&b.inv),
            inv_far: lanes(&b.inv_far),
        }
    }

    /// The lanes whose ray meets the box in slot `slot` of `n` with t in [0, t_max]: the
    /// operations of [`node_test`], one ray per lane. `idx`: the plane indices of the rays'
    /// common octant.
    #[inline(always)]
    fn box_test(&self, n: &Node8, slot: usize, idx: &[usize; 6], t_max: S) -> u32 {
        let t = |k: usize, inv: &[S; 3]| {
            S::splat(n.bounds[idx[k]][slot])
                .sub(self.o[k % 3])
                .mul(inv[k % 3])
        };
        let tn = t(0, &self.inv)
            .max(t(1, &self.inv))
            .max(t(2, &self.inv).max(S::splat(0.0)));
        let tf = t(3, &self.inv_far)
            .min(t(4, &self.inv_far))
            .min(t(5, &self.inv_far).min(t_max));
        tn.le(tf)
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
    /// structure does not fit in the L2 cache (see [`PREFETCH_ABOVE`]).
    prefetch: bool,
}

/// Structures larger than this (bytes of nodes and triangle blocks) prefetch children on
/// incoherent rays. On the dragon (58 MB) that makes incoherent closest hits ~1.35x faster;
/// on coherent rays, and on scenes that stay in cache, the prefetches only cost instructions.
const PREFETCH_ABOVE: usize = 1 << 20;

/// `v` moved to memory that the kernel backs with 2 MB pages where it can (Linux, arrays of
/// several MB; `madvise(MADV_HUGEPAGE)` before the pages are first touched, as Embree does).
/// The dragon's 58 MB of nodes and blocks span ~15,000 pages of 4 KB, far more than the TLB
/// holds, so an incoherent ray missed the TLB at nearly every node; on 2 MB pages they are
/// ~30. Measured on the dragon (`tessera bench rays`, six alternating runs, median ratio to
/// Embree): incoherent closest hits 0.73x -> 0.79x, occlusion 0.78x -> 0.85x.
fn huge_pages<T: Copy>(v: Vec<T>) -> Vec<T> {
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

/// Inserts `e` into the entries `base..sp` of `stack`, kept sorted farthest first by `key`
/// (nearer entries move up one slot), filling slot `sp`.
///
/// # Safety
/// Slots `base..sp` are written and `sp < stack.len()`.
#[inline(always)]
unsafe fn insert_far_first<T: Copy>(
    stack: &mut [MaybeUninit<T>],
    base: usize,
    sp: usize,
    e: T,
    key: impl Fn(&T) -> f32,
) {
    debug_assert!(base <= sp && sp < stack.len());
    let mut j = sp;
    while j > base {
        // SAFETY: slots `base..sp` were written (the caller's contract).
        let below = unsafe { stack.get_unchecked(j - 1).assume_init() };
        if key(&below) >= key(&e) {
            break;
        }
        // SAFETY: `j <= sp < stack.len()`.
        unsafe { stack.get_unchecked_mut(j).write(below) };
        j -= 1;
    }
    // SAFETY: `j <= sp < stack.len()`.
    unsafe { stack.get_unchecked_mut(j).write(e) };
}

/// Runs `f` with an uninitialised traversal stack of at least `need` slots.
///
/// `f` is called from one place, so it is inlined into the caller: the traversal closures are
/// then compiled with the caller's instructions (the AVX2 entry points in `x86`). Called from
/// two branches, the closure stayed a function of its own, compiled for the SSE baseline.
#[inline(always)]
fn with_stack<T: Copy, R>(need: usize, f: impl FnOnce(&mut [MaybeUninit<T>]) -> R) -> R {
    let mut small = [const { MaybeUninit::<T>::uninit() }; STACK];
    let mut big = Vec::new();
    let stack: &mut [MaybeUninit<T>] = if need <= STACK {
        &mut small
    } else {
        big.resize_with(need, MaybeUninit::uninit);
        &mut big
    };
    f(stack)
}

/// obvhs's BVH2 over `triangles`.
fn bvh2(triangles: &[[Vec3; 3]], params: BvhBuildParams) -> Bvh2 {
    let tris: Vec<Triangle> = triangles
        .iter()
        .map(|t| Triangle {
            v0: t[0].into(),
            v1: t[1].into(),
            v2: t[2].into(),
        })
        .collect();
    let mut build_time = std::time::Duration::ZERO;
    build_bvh2_from_tris(&tris, params, &mut build_time)
}

/// Cost of a leaf visit in [`collapse_costs`], in node visits: popping it and reading its
/// reference (a node visit, the unit, is a test of eight boxes and the pushes of the children
/// hit, about 76 instructions on the dragon; a leaf visit about 25 before its blocks).
const COST_LEAF: f32 = 0.3;
/// Cost of a triangle block's test in node visits (about 60 instructions: most blocks are
/// missed by every lane before the division). Of 0.5, 0.7, 0.85, 1.0 and 1.5, 0.7 traced the
/// dragon's incoherent rays fastest (`tessera bench rays`, five alternating runs), the others
/// within a few percent.
const COST_BLOCK: f32 = 0.7;
/// Most triangles [`collapse_costs`] puts in a leaf made of a BVH2 subtree (two blocks).
const COLLAPSE_LEAF_TRIS: u32 = 8;

/// How [`collapse_costs`] hangs a BVH2 subtree from a BVH8 node in at most j slots.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Choice {
    /// One slot: a leaf holding the subtree's triangles.
    Leaf,
    /// One slot: a BVH8 node whose children split eight slots over the subtree.
    Node,
    /// The left child in at most this many slots, the right child in the others.
    Split(u8),
}

/// The least surface-area costs of the collapse ([`Accel::collapse`]) per BVH2 node.
struct CollapseCosts {
    /// `cost[n][j - 1]`: the least cost of subtree n in at most j slots: over the slots and
    /// every node below them, surface area times cost per visit (1 per node, [`COST_LEAF`]
    /// plus [`COST_BLOCK`] per block for a leaf).
    cost: Vec<[f32; WIDTH]>,
    /// The choice that reaches `cost`.
    choice: Vec<[Choice; WIDTH]>,
}

impl CollapseCosts {
    /// The BVH2 subtrees that become the slots of the BVH8 node made of inner node `n`.
    fn node_slots(&self, b2: &[obvhs::bvh2::node::Bvh2Node], n: usize, out: &mut Vec<usize>) {
        let l = b2[n].first_index as usize;
        let k = self.node_split(l);
        self.slots(b2, l, k, out);
        self.slots(b2, l + 1, WIDTH - k, out);
    }

    /// How many of a node's eight slots go to its left child `l` (the right child is l + 1).
    fn node_split(&self, l: usize) -> usize {
        (1..WIDTH)
            .min_by(|&a, &b| {
                let c = |k: usize| self.cost[l][k - 1] + self.cost[l + 1][WIDTH - k - 1];
                c(a).total_cmp(&c(b))
            })
            .unwrap_or(1)
    }

    /// The slots of subtree `n` given at most `j`.
    fn slots(&self, b2: &[obvhs::bvh2::node::Bvh2Node], n: usize, j: usize, out: &mut Vec<usize>) {
        match self.choice[n][j - 1] {
            Choice::Split(k) => {
                let l = b2[n].first_index as usize;
                self.slots(b2, l, k as usize, out);
                self.slots(b2, l + 1, j - k as usize, out);
            }
            Choice::Leaf | Choice::Node => out.push(n),
        }
    }
}

/// The costs of [`CollapseCosts`], children before parents. A subtree in one slot is a leaf
/// (a BVH2 leaf, or at most [`COLLAPSE_LEAF_TRIS`] triangles: its area times [`COST_LEAF`]
/// plus its blocks times [`COST_BLOCK`]) or a node (its area, plus its children's least cost
/// in eight slots), whichever costs less; in j > 1 slots it may also split them between its
/// children.
fn collapse_costs(bvh: &Bvh2) -> CollapseCosts {
    let b2 = &bvh.nodes;
    // That children come after their parent in obvhs's order is not guaranteed, so the costs
    // follow an explicit post-order.
    let mut order = Vec::with_capacity(b2.len());
    let mut todo = vec![0usize];
    while let Some(n) = todo.pop() {
        order.push(n);
        if b2[n].prim_count == 0 {
            let f = b2[n].first_index as usize;
            todo.extend([f, f + 1]);
        }
    }
    let area = |n: usize| {
        let e = b2[n].aabb.max - b2[n].aabb.min;
        e.x * e.y + e.y * e.z + e.z * e.x
    };
    let mut count = vec![0u32; b2.len()];
    let mut c = CollapseCosts {
        cost: vec![[0.0; WIDTH]; b2.len()],
        choice: vec![[Choice::Leaf; WIDTH]; b2.len()],
    };
    for &n in order.iter().rev() {
        let f = b2[n].first_index as usize;
        count[n] = if b2[n].prim_count > 0 {
            b2[n].prim_count
        } else {
            count[f] + count[f + 1]
        };
        let a = area(n);
        let leaf = a * (COST_LEAF + count[n].div_ceil(LEAF_TRIS) as f32 * COST_BLOCK);
        if b2[n].prim_count > 0 {
            c.cost[n] = [leaf; WIDTH];
            continue;
        }
        let split = |c: &CollapseCosts, j: usize| {
            (1..j)
                .map(|k| (c.cost[f][k - 1] + c.cost[f + 1][j - k - 1], k))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap_or((f32::INFINITY, 1))
        };
        let node = a + split(&c, WIDTH).0;
        let (mut cost, mut choice) = if count[n] <= COLLAPSE_LEAF_TRIS && leaf <= node {
            (leaf, Choice::Leaf)
        } else {
            (node, Choice::Node)
        };
        c.cost[n][0] = cost;
        c.choice[n][0] = choice;
        for j in 2..=WIDTH {
            let (s, k) = split(&c, j);
            if s < cost {
                (cost, choice) = (s, Choice::Split(k as u8));
            }
            c.cost[n][j - 1] = cost;
            c.choice[n][j - 1] = choice;
        }
    }
    c
}

impl Accel {
    /// Builds the BVH over `triangles` (which must be finite and non-degenerate).
    pub fn build(triangles: &[[Vec3; 3]]) -> Self {
        Self::build_with(triangles, SimdLevel::detect())
    }

    /// [`Accel::build`] with the traversal running on `level` (which the CPU must support;
    /// tests compare the levels).
    pub fn build_with(triangles: &[[Vec3; 3]], level: SimdLevel) -> Self {
        let level = if level == SimdLevel::Avx2 && SimdLevel::detect() != SimdLevel::Avx2 {
            SimdLevel::detect()
        } else {
            level
        };
        let mut accel = Accel {
            nodes: Vec::new(),
            blocks: Vec::new(),
            triangles: triangles.len(),
            stack_need: 1,
            level,
            prefetch: false,
        };
        if triangles.is_empty() {
            return accel;
        }
        let params = if triangles.len() <= SMALL_SCENE_TRIS {
            BVH2_PARAMS_SMALL
        } else {
            BVH2_PARAMS
        };
        let mut bvh = bvh2(triangles, params);
        // The slab test is exact up to rounding, so a ray through a vertex or an edge lying on
        // a node's boundary could be rejected by rounding. Padding every box by a little more
        // than the rounding error makes traversal conservative (cf. Ize, "Robust BVH Ray
        // Traversal").
        for node in &mut bvh.nodes {
            let (lo, hi) = (node.aabb.min, node.aabb.max);
            let pad = (hi - lo).max_element() * 1e-5 + lo.abs().max(hi.abs()).max_element() * 1e-6;
            node.aabb.min -= Vec3A::splat(pad);
            node.aabb.max += Vec3A::splat(pad);
        }
        accel.collapse(&bvh, triangles);
        accel.nodes = huge_pages(std::mem::take(&mut accel.nodes));
        accel.blocks = huge_pages(std::mem::take(&mut accel.blocks));
        let bytes = accel.nodes.len() * std::mem::size_of::<Node8>()
            + accel.blocks.len() * std::mem::size_of::<Tri4>();
        accel.prefetch = bytes > PREFETCH_ABOVE;
        accel
    }

    /// Collapses the BVH2 into BVH8 nodes by the least surface-area cost (Ylitie, Karras,
    /// Laine, "Efficient Incoherent Ray Traversal on GPUs Through Compressed Wide BVHs", HPG
    /// 2017): [`collapse_costs`] finds, for every BVH2 subtree, the cheapest way to hang it
    /// from a node as at most j slots (j = 1..8), each slot a leaf or a BVH8 node of its own;
    /// the build then follows those choices from the root.
    fn collapse(&mut self, bvh: &Bvh2, triangles: &[[Vec3; 3]]) {
        let b2 = &bvh.nodes;
        let costs = collapse_costs(bvh);
        // Scene triangles of a subtree, in leaf order.
        let gather = |n: usize, out: &mut Vec<u32>| {
            let mut todo = vec![n];
            while let Some(n) = todo.pop() {
                let f = b2[n].first_index as usize;
                if b2[n].prim_count > 0 {
                    out.extend(&bvh.primitive_indices[f..f + b2[n].prim_count as usize]);
                } else {
                    todo.extend([f + 1, f]);
                }
            }
        };
        self.nodes.push(Node8::EMPTY);
        let mut queue = vec![(0usize, 0usize, 1usize)];
        let mut depth = 1;
        let mut prims = Vec::new();
        let mut kids = Vec::with_capacity(WIDTH);
        while let Some((n2, n8, d)) = queue.pop() {
            depth = depth.max(d);
            kids.clear();
            if costs.choice[n2][0] == Choice::Leaf {
                // Only at the root: a tree of one leaf.
                kids.push(n2);
            } else {
                costs.node_slots(b2, n2, &mut kids);
            }
            for (slot, &k) in kids.iter().enumerate() {
                let (lo, hi) = (b2[k].aabb.min, b2[k].aabb.max);
                for a in 0..3 {
                    self.nodes[n8].bounds[2 * a][slot] = lo[a];
                    self.nodes[n8].bounds[2 * a + 1][slot] = hi[a];
                }
                if costs.choice[k][0] == Choice::Leaf {
                    prims.clear();
                    gather(k, &mut prims);
                    let first = self.blocks.len() as u32;
                    for chunk in prims.chunks(4) {
                        let mut block = Tri4 {
                            v: [[[0.0; 4]; 3]; 3],
                            prim: [0; 4],
                        };
                        for lane in 0..4 {
                            let p = chunk[lane.min(chunk.len() - 1)];
                            block.prim[lane] = p;
                            for (vi, v) in triangles[p as usize].iter().enumerate() {
                                for a in 0..3 {
                                    block.v[vi][a][lane] = v[a];
                                }
                            }
                        }
                        self.blocks.push(block);
                    }
                    let count = self.blocks.len() - first as usize;
                    assert!(
                        count <= MAX_LEAF_BLOCKS,
                        "a BVH2 leaf of {} triangles",
                        prims.len()
                    );
                    self.nodes[n8].child[slot] = LEAF | ((count as u32 - 1) << COUNT_SHIFT) | first;
                } else {
                    let i = self.nodes.len();
                    self.nodes.push(Node8::EMPTY);
                    self.nodes[n8].child[slot] = i as u32;
                    queue.push((k, i, d + 1));
                }
            }
        }
        assert!(self.blocks.len() < 1 << COUNT_SHIFT, "too many triangles");
        // Each visit pops one slot and pushes at most eight.
        self.stack_need = (WIDTH - 1) * depth + 2;
    }

    /// The surface-area cost of the tree (the expected cost of a ray through the root's box,
    /// in node visits: [`COST_LEAF`] and [`COST_BLOCK`] per leaf and block), as
    /// [`collapse_costs`] counts it.
    #[cfg(test)]
    fn sah_cost(&self) -> f32 {
        let area = |n: &Node8, c: usize| {
            let e = [0, 1, 2].map(|a| n.bounds[2 * a + 1][c] - n.bounds[2 * a][c]);
            e[0] * e[1] + e[1] * e[2] + e[2] * e[0]
        };
        let root = &self.nodes[0];
        let (lo, hi) = (0..WIDTH).filter(|&c| root.child[c] != EMPTY).fold(
            (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY)),
            |(lo, hi), c| {
                let b = |k: usize| {
                    Vec3::new(
                        root.bounds[k][c],
                        root.bounds[k + 2][c],
                        root.bounds[k + 4][c],
                    )
                };
                (lo.min(b(0)), hi.max(b(1)))
            },
        );
        let e = hi - lo;
        let root_area = e.x * e.y + e.y * e.z + e.z * e.x;
        let mut total = root_area;
        for n in &self.nodes {
            for c in (0..WIDTH).filter(|&c| n.child[c] != EMPTY) {
                total += area(n, c)
                    * if n.child[c] & LEAF != 0 {
                        COST_LEAF + Self::leaf_range(n.child[c]).1 as f32 * COST_BLOCK
                    } else {
                        1.0
                    };
            }
        }
        total / root_area
    }

    /// The watertight test: (t, u, v) of the hit, t = inf for a miss. Rays through an edge or
    /// a vertex hit at least one of the triangles sharing it (no cracks), because the edge
    /// functions are evaluated exactly the same way for both neighbours, with a double-precision
    /// fallback when one of them is exactly zero. The traversal runs the same operations on
    /// four triangles at once ([`tri4_test`]); this scalar form is the reference of the tests.
    #[cfg(test)]
    fn intersect(tri: &TriAccel, r: &RaySetup, tmax: f32) -> (f32, f32, f32) {
        const MISS: (f32, f32, f32) = (f32::INFINITY, 0.0, 0.0);
        let [kx, ky, kz] = r.k;
        let [sx, sy, sz] = r.shear;
        let a = tri.v[0] - r.org;
        let b = tri.v[1] - r.org;
        let c = tri.v[2] - r.org;
        let (ax, ay) = (a[kx] - sx * a[kz], a[ky] - sy * a[kz]);
        let (bx, by) = (b[kx] - sx * b[kz], b[ky] - sy * b[kz]);
        let (cx, cy) = (c[kx] - sx * c[kz], c[ky] - sy * c[kz]);
        let mut u = cx * by - cy * bx;
        let mut v = ax * cy - ay * cx;
        let mut w = bx * ay - by * ax;
        if u == 0.0 || v == 0.0 || w == 0.0 {
            let (ax, ay, bx, by, cx, cy) = (
                f64::from(ax),
                f64::from(ay),
                f64::from(bx),
                f64::from(by),
                f64::from(cx),
                f64::from(cy),
            );
            u = (cx * by - cy * bx) as f32;
            v = (ax * cy - ay * cx) as f32;
            w = (bx * ay - by * ax) as f32;
        }
        if (u < 0.0 || v < 0.0 || w < 0.0) && (u > 0.0 || v > 0.0 || w > 0.0) {
            return MISS;
        }
        let det = u + v + w;
        if det == 0.0 || !det.is_finite() {
            return MISS;
        }
        let (az, bz, cz) = (sz * a[kz], sz * b[kz], sz * c[kz]);
        let t_scaled = u * az + v * bz + w * cz;
        let t = t_scaled / det;
        if t > 0.0 && t < tmax && t.is_finite() {
            (t, v / det, w / det)
        } else {
            MISS
        }
    }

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

    /// Asks the CPU to fetch child `child` (a node or a leaf's blocks) into the cache: the
    /// traversal visits it later, and on incoherent rays its loads miss (most of the
    /// traversal's time was spent waiting on them). Issued as the children are pushed, the
    /// misses overlap. Always four lines (a node; up to 256 bytes of blocks), so the
    /// prefetches need no branch.
    #[inline(always)]
    fn prefetch_child(&self, child: u32) {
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

    /// Intersects one ray with a leaf, keeping the smallest (t, triangle).
    #[inline(always)]
    fn leaf_closest<S: Lanes>(&self, blocks: &[Tri4], r: &TriRay<S>, best: &mut Best) {
        for b in blocks {
            let (mut ok, t, v, w, det) = tri4_test::<S>(b, r, best.t);
            if ok == 0 {
                continue;
            }
            let (t, v, w, det) = (t.to_array(), v.to_array(), w.to_array(), det.to_array());
            while ok != 0 {
                let l = ok.trailing_zeros() as usize;
                ok &= ok - 1;
                if t[l] < best.t || (t[l] == best.t && b.prim[l] < best.prim) {
                    *best = Best {
                        t: t[l],
                        prim: b.prim[l],
                        u: v[l] / det[l],
                        v: w[l] / det[l],
                    };
                }
            }
        }
    }

    #[inline(always)]
    fn closest_impl<S: Lanes, W: Lanes8, const PREFETCH: bool>(
        &self,
        o: Vec3A,
        d: Vec3A,
        t_max: f32,
    ) -> Option<Hit> {
        let setup = TriRay::<S>::new(&RaySetup::new(o, d));
        let ray = BoxRay::<W>::new(o, d);
        let mut best = Best::none(t_max);
        with_stack::<(u32, f32), _>(self.stack_need, |stack| {
            // The entry being visited (child reference, entry distance). Leaves go on the
            // stack like inner nodes, so they are tested nearest first and those behind the
            // best hit so far are skipped; the nearest child hit is visited next without a
            // trip through the stack.
            let mut cur = (0u32, 0.0f32);
            let mut sp = 0;
            loop {
                let (child, tn) = cur;
                if tn <= best.t {
                    if child & LEAF != 0 {
                        self.leaf_closest::<S>(self.leaf(child), &setup, &mut best);
                    } else {
                        let n = self.node(child);
                        let (mut hits, tn) = node_test(n, &ray, best.t);
                        if hits != 0 {
                            let tn = tn.to_array();
                            let c = hits.trailing_zeros() as usize;
                            hits &= hits - 1;
                            let first = (n.child[c], tn[c]);
                            if hits == 0 {
                                cur = first;
                                continue;
                            }
                            // Two or more: onto the stack, sorted there farthest first, and
                            // the nearest taken off again.
                            let base = sp;
                            debug_assert!(sp + WIDTH <= stack.len());
                            // SAFETY: `stack_need` bounds the depth of the traversal.
                            unsafe { stack.get_unchecked_mut(sp).write(first) };
                            sp += 1;
                            if PREFETCH {
                                self.prefetch_child(first.0);
                            }
                            while hits != 0 {
                                let c = hits.trailing_zeros() as usize;
                                hits &= hits - 1;
                                let e = (n.child[c], tn[c]);
                                if PREFETCH {
                                    self.prefetch_child(e.0);
                                }
                                // SAFETY: slots `base..sp` were written; `stack_need` bounds
                                // the depth, so slot `sp` exists.
                                unsafe { insert_far_first(stack, base, sp, e, |x| x.1) };
                                sp += 1;
                            }
                            sp -= 1;
                            // SAFETY: slot `sp` was written just now.
                            cur = unsafe { stack.get_unchecked(sp).assume_init() };
                            continue;
                        }
                    }
                }
                if sp == 0 {
                    break;
                }
                sp -= 1;
                // SAFETY: slots below `sp` were written.
                cur = unsafe { stack.get_unchecked(sp).assume_init() };
            }
        });
        best.hit(t_max)
    }

    #[inline(always)]
    fn occluded_impl<S: Lanes, W: Lanes8, const SKIP: bool, const PREFETCH: bool>(
        &self,
        o: Vec3A,
        d: Vec3A,
        t_max: f32,
        skip: u32,
    ) -> bool {
        let setup = TriRay::<S>::new(&RaySetup::new(o, d));
        let ray = BoxRay::<W>::new(o, d);
        let idx = ray.planes.map(|off| off / PLANE);
        // Strictly before t_max.
        let t_inside = if t_max > 0.0 {
            f32::from_bits(t_max.to_bits() - 1).min(t_max)
        } else {
            return false;
        };
        with_stack::<u32, _>(self.stack_need, |stack| {
            // Leaves are tested as soon as their box is hit (any hit ends the query); the
            // first inner child hit is visited next without a trip through the stack.
            let mut cur = 0u32;
            let mut sp = 0;
            loop {
                let n = self.node(cur);
                let (mut hits, _) = node_test_indexed(n, &ray, &idx, t_max);
                let mut next = EMPTY;
                while hits != 0 {
                    let c = hits.trailing_zeros() as usize;
                    hits &= hits - 1;
                    let child = n.child[c];
                    if child & LEAF != 0 {
                        for b in self.leaf(child) {
                            let (mut ok, ..) = tri4_test::<S>(b, &setup, t_inside);
                            if SKIP {
                                for l in 0..4 {
                                    if b.prim[l] == skip {
                                        ok &= !(1 << l);
                                    }
                                }
                            }
                            if ok != 0 {
                                return true;
                            }
                        }
                    } else {
                        if PREFETCH {
                            // Its loads overlap the tests of the leaves still to come.
                            self.prefetch_child(child);
                        }
                        if next == EMPTY {
                            next = child;
                            continue;
                        }
                        debug_assert!(sp < stack.len());
                        // SAFETY: `stack_need` bounds the depth of the traversal.
                        unsafe { stack.get_unchecked_mut(sp).write(child) };
                        sp += 1;
                    }
                }
                if next != EMPTY {
                    cur = next;
                } else if sp == 0 {
                    return false;
                } else {
                    sp -= 1;
                    // SAFETY: slots below `sp` were written.
                    cur = unsafe { stack.get_unchecked(sp).assume_init() };
                }
            }
        })
    }

    #[inline(always)]
    fn closest_pack_impl<S: Lanes, W: Lanes8>(
        &self,
        origins: &[Vec3; 4],
        directions: &[Vec3; 4],
        mask: u32,
    ) -> [Option<Hit>; 4] {
        // The set-up returns its values rather than call a closure: a closure this large was
        // compiled out of line, without AVX2.
        let Some(boxes) = pack_setup(origins, directions, mask) else {
            return [None; 4];
        };
        let active = boxes.active;
        let none = |l: usize| {
            Best::none(if active & (1 << l) != 0 {
                f32::INFINITY
            } else {
                f32::NEG_INFINITY
            })
        };
        // Explicit arrays: `std::array::from_fn` was not inlined here (it went through an
        // erased closure, called indirectly per element).
        let mut best = [none(0), none(1), none(2), none(3)];
        // Rays of one octant (neighbouring primary rays, nearly always) are traced with one
        // slab test for the four ([`Interval`]).
        if boxes.one_octant() {
            let test = IntervalTest::<S, W> {
                interval: Interval::new(&boxes),
                rays: PackRays::new(&boxes),
            };
            self.traverse_pack::<S, W, _>(&test, &boxes, &mut best);
        } else {
            let rays = [
                box_ray::<W>(&boxes, 0),
                box_ray::<W>(&boxes, 1),
                box_ray::<W>(&boxes, 2),
                box_ray::<W>(&boxes, 3),
            ];
            self.traverse_pack::<S, W, _>(&rays, &boxes, &mut best);
        }
        let hit = |l: usize| {
            if active & (1 << l) != 0 {
                best[l].hit(f32::INFINITY)
            } else {
                None
            }
        };
        [hit(0), hit(1), hit(2), hit(3)]
    }

    /// The traversal of [`Accel::closest_pack`] for the rays of `boxes` (its active lanes),
    /// with the box tests of `test`.
    #[inline(always)]
    fn traverse_pack<S: Lanes, W: Lanes8, T: PackTest<S, W>>(
        &self,
        test: &T,
        boxes: &PackBoxes,
        best: &mut [Best; 4],
    ) {
        let active = boxes.active;
        let mut bt = [best[0].t, best[1].t, best[2].t, best[3].t];
        // The triangle tests' set-up, at the first leaf.
        let mut tri_rays: Option<[TriRay<S>; 4]> = None;
        with_stack::<PackEntry, _>(self.stack_need, |stack| {
            // As the single-ray traversal (`closest_impl`): the entry being visited, the
            // nearest child hit visited next, the others on the stack farthest first. An
            // entry's distance is the least over the four rays of their entry distances,
            // so an entry is skipped only when it lies behind every lane's best hit.
            let mut cur = PackEntry {
                node: 0,
                lanes: active,
                tn: 0.0,
                place: 0,
            };
            let mut sp = 0;
            loop {
                let mut lanes = cur.lanes & S::splat(cur.tn).le(S::load(&bt));
                if T::NARROW_AT_LEAVES && lanes != 0 && cur.node & LEAF != 0 {
                    let (parent, slot) = (cur.place / WIDTH as u32, cur.place as usize % WIDTH);
                    lanes &= test.leaf(self.node(parent), slot, S::load(&bt));
                }
                if lanes != 0 {
                    if cur.node & LEAF != 0 {
                        let blocks = self.leaf(cur.node);
                        if tri_rays.is_none() {
                            tri_rays = Some(pack_tri_rays::<S>(boxes));
                        }
                        // SAFETY: set just now if it was not.
                        let tri_rays = unsafe { tri_rays.as_ref().unwrap_unchecked() };
                        let mut ls = lanes;
                        while ls != 0 {
                            let l = ls.trailing_zeros() as usize;
                            ls &= ls - 1;
                            self.leaf_closest::<S>(blocks, &tri_rays[l], &mut best[l]);
                            bt[l] = best[l].t;
                        }
                    } else {
                        let n = self.node(cur.node);
                        // All four rays against the eight boxes, without branches. A lane
                        // not interested in this node (it missed the box, or its best hit is
                        // nearer) misses the children too, up to the padding: a hit of one
                        // costs a test, never a wrong result. Inactive lanes never hit
                        // (t_max = -inf).
                        let (by_lane, near) = test.node(n, &bt, lanes);
                        let mut hits = {
                            let b = by_lane | (by_lane >> 16);
                            (b | (b >> 8)) & 0xFF
                        };
                        if hits != 0 {
                            let near = near.to_array();
                            // The lanes hitting child `c`: bit c of each lane's byte, gathered
                            // into bits 24-27 by one multiply (the partial products do not
                            // overlap, so nothing carries).
                            let child_lanes = |c: usize| {
                                (((by_lane >> c) & 0x0101_0101).wrapping_mul(0x0102_0408) >> 24)
                                    & 0xF
                            };
                            let entry = |c: usize| PackEntry {
                                node: n.child[c],
                                lanes: child_lanes(c),
                                tn: near[c],
                                place: cur.node * WIDTH as u32 + c as u32,
                            };
                            let c = hits.trailing_zeros() as usize;
                            hits &= hits - 1;
                            let first = entry(c);
                            if hits == 0 {
                                cur = first;
                                continue;
                            }
                            let base = sp;
                            debug_assert!(sp + WIDTH <= stack.len());
                            // SAFETY: `stack_need` bounds the depth of the traversal.
                            unsafe { stack.get_unchecked_mut(sp).write(first) };
                            sp += 1;
                            // On structures larger than the L2 cache the children visited later
                            // are fetched now, for the four rays at once (packs 1.12x-1.22x
                            // faster on the dragon than without).
                            if self.prefetch {
                                self.prefetch_child(first.node);
                            }
                            while hits != 0 {
                                let c = hits.trailing_zeros() as usize;
                                hits &= hits - 1;
                                let e = entry(c);
                                if self.prefetch {
                                    self.prefetch_child(e.node);
                                }
                                // SAFETY: slots `base..sp` were written; `stack_need` bounds
                                // the depth, so slot `sp` exists.
                                unsafe { insert_far_first(stack, base, sp, e, |x| x.tn) };
                                sp += 1;
                            }
                            sp -= 1;
                            // SAFETY: slot `sp` was written just now.
                            cur = unsafe { stack.get_unchecked(sp).assume_init() };
                            continue;
                        }
                    }
                }
                if sp == 0 {
                    break;
                }
                sp -= 1;
                // SAFETY: slots below `sp` were written.
                cur = unsafe { stack.get_unchecked(sp).assume_init() };
            }
        });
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

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(tris: &[[Vec3; 3]], o: Vec3, d: Vec3) -> Option<(f32, u32)> {
        let mut best: Option<(f32, u32)> = None;
        for (i, t) in tris.iter().enumerate() {
            let ta = TriAccel {
                v: t.map(Vec3A::from),
            };
            let setup = RaySetup::new(o.into(), d.into());
            let (h, _, _) = Accel::intersect(&ta, &setup, f32::INFINITY);
            if h.is_finite() && best.is_none_or(|b| h < b.0) {
                best = Some((h, i as u32));
            }
        }
        best
    }

    #[test]
    fn bvh_agrees_with_brute_force_on_random_rays() {
        let mesh = crate::scene::builtin::icosphere(Vec3::ZERO, 1.0, 3, false);
        let tris: Vec<[Vec3; 3]> = mesh
            .triangles
            .iter()
            .map(|t| t.map(|i| Vec3::from(mesh.positions[i as usize])))
            .collect();
        let accel = Accel::build(&tris);
        let mut agree = 0;
        for i in 0..2000u32 {
            let r = |d| tessera_sdk::sampler::sample_1d(3, i, 0, d) * 2.0 - 1.0;
            let o = Vec3::new(r(0), r(1), r(2)) * 3.0;
            let target = Vec3::new(r(3), r(4), r(5)) * 0.8;
            let d = target - o;
            let a = accel.closest(o, d, f32::INFINITY).map(|h| (h.t, h.prim));
            let b = brute(&tris, o, d);
            match (a, b) {
                (Some(a), Some(b)) => {
                    assert!((a.0 - b.0).abs() <= 1e-5 * b.0.max(1.0), "{a:?} vs {b:?}");
                    agree += 1;
                }
                (None, None) => agree += 1,
                _ => panic!("bvh {a:?} vs brute force {b:?} for ray {o} {d}"),
            }
            assert_eq!(accel.occluded(o, d, f32::INFINITY), b.is_some());
        }
        assert_eq!(agree, 2000);
    }

    /// Watertightness: rays from inside closed meshes aimed exactly at vertices and edge
    /// points never escape. Counts over more than a million rays; the escape rate must be 0.
    #[test]
    fn rays_from_inside_closed_meshes_aimed_at_edges_and_vertices_never_escape() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/meshes");
        let meshes = [
            crate::scene::builtin::icosphere(Vec3::ZERO, 1.0, 5, false),
            crate::scene::off::load_off(&dir.join("bunny00.off")).unwrap(),
            crate::scene::off::load_off(&dir.join("armadillo.off")).unwrap(),
        ];
        let (mut rays, mut escaped) = (0u64, 0u64);
        for mesh in &meshes {
            let tris: Vec<[Vec3; 3]> = mesh
                .triangles
                .iter()
                .map(|t| t.map(|i| Vec3::from(mesh.positions[i as usize])))
                .collect();
            let accel = Accel::build(&tris);
            // Interior points: random points from which all six axis rays first hit a back face.
            let (lo, hi) = tris.iter().flatten().fold(
                (Vec3::splat(f32::MAX), Vec3::splat(f32::MIN)),
                |(lo, hi), v| (lo.min(*v), hi.max(*v)),
            );
            let mut origins = Vec::new();
            let mut k = 0u32;
            while origins.len() < 4 && k < 10_000 {
                let r = |d| tessera_sdk::sampler::sample_1d(11, k, 0, d);
                let p = lo + (hi - lo) * Vec3::new(r(0), r(1), r(2));
                k += 1;
                let inside = [Vec3::X, -Vec3::X, Vec3::Y, -Vec3::Y, Vec3::Z, -Vec3::Z]
                    .iter()
                    .all(|d| {
                        accel.closest(p, *d, f32::INFINITY).is_some_and(|h| {
                            let n = crate::scene::face_normal(&tris[h.prim as usize]);
                            n.dot(*d) > 0.0
                        })
                    });
                if inside {
                    origins.push(p);
                }
            }
            assert!(!origins.is_empty(), "no interior point found");
            for o in &origins {
                for t in &tris {
                    // Each vertex, and the midpoint and a third of each edge.
                    let targets = [
                        t[0],
                        t[1],
                        t[2],
                        (t[0] + t[1]) * 0.5,
                        (t[1] + t[2]) * 0.5,
                        (t[2] + t[0]) * 0.5,
                        t[0] + (t[1] - t[0]) / 3.0,
                    ];
                    for target in targets {
                        rays += 1;
                        if accel.closest(*o, target - *o, f32::INFINITY).is_none() {
                            escaped += 1;
                        }
                    }
                }
            }
        }
        eprintln!("watertightness: {escaped} of {rays} rays escaped");
        assert!(rays > 1_000_000, "only {rays} rays");
        assert_eq!(escaped, 0, "{escaped} of {rays} rays escaped");
    }

    /// Random rays through the bunny: from outside aimed inside its box, and from inside.
    fn bunny_rays() -> (Vec<[Vec3; 3]>, Vec<(Vec3, Vec3)>) {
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

    /// Prefetching changes no result: on every level, closest hits with prefetching
    /// ([`Accel::closest`] on a structure above [`PREFETCH_ABOVE`]) equal those without
    /// ([`Accel::closest_coherent`]), and occlusion with and without agrees.
    #[test]
    fn prefetching_traversal_gives_identical_hits() {
        let (tris, rays) = bunny_rays();
        for level in [SimdLevel::Portable, SimdLevel::Sse, SimdLevel::Avx2] {
            let with = Accel::build_with(&tris, level);
            assert!(with.prefetch, "the bunny is above the prefetch threshold");
            let mut without = Accel::build_with(&tris, level);
            without.prefetch = false;
            for &(o, d) in &rays {
                let h = with.closest(o, d, f32::INFINITY);
                assert_eq!(h, with.closest_coherent(o, d, f32::INFINITY), "{level:?}");
                assert_eq!(h, without.closest(o, d, f32::INFINITY), "{level:?}");
                let t_half = h.map_or(1.0, |h| h.t * 0.5);
                assert_eq!(with.occluded(o, d, t_half), without.occluded(o, d, t_half));
                let skip = h.map_or(0, |h| h.prim);
                assert_eq!(
                    with.occluded_except(o, d, f32::INFINITY, skip),
                    without.occluded_except(o, d, f32::INFINITY, skip)
                );
            }
        }
    }

    /// Packs of four random rays (their octants differ), of four neighbouring rays (one
    /// octant: the common case of primary rays, traced with one interval test for the four),
    /// and of four random rays turned into the first one's octant (one octant, but origins
    /// and directions far apart, so the interval test passes lanes to many boxes their rays
    /// miss; some directions have a zero component).
    fn packs(rays: &[(Vec3, Vec3)]) -> Vec<[(Vec3, Vec3); 4]> {
        let random = rays.chunks_exact(4).map(|p| [p[0], p[1], p[2], p[3]]);
        let neighbours = rays.iter().map(|&(o, d)| {
            std::array::from_fn(|l| {
                let off = Vec3::new((l & 1) as f32, (l >> 1) as f32, 0.5) * 1e-3;
                (o, d + off * d.length())
            })
        });
        let spread = rays.chunks_exact(4).enumerate().map(|(k, p)| {
            let sign = p[0].1.signum();
            std::array::from_fn(|l| {
                let mut d = p[l].1.abs() * sign;
                if k % 5 == 0 && l == 1 {
                    d.y = 0.0;
                }
                (p[l].0, d)
            })
        });
        random.chain(neighbours).chain(spread).collect()
    }

    /// A 2x2 pack traversed together gets exactly the hits of its rays traced one by one, on
    /// every SIMD level and for every lane mask, whether the rays share an octant or not.
    #[test]
    fn packs_agree_exactly_with_single_rays() {
        let (tris, rays) = bunny_rays();
        let packs = packs(&rays);
        let one_octant = packs
            .iter()
            .filter(|p| {
                let signs = |d: Vec3| d.cmplt(Vec3::ZERO).bitmask();
                p.iter().all(|r| signs(r.1) == signs(p[0].1))
            })
            .count();
        assert!(
            one_octant > packs.len() / 2 && one_octant < packs.len(),
            "{one_octant} of {} packs in one octant",
            packs.len()
        );
        for level in [SimdLevel::Portable, SimdLevel::Sse, SimdLevel::Avx2] {
            let accel = Accel::build_with(&tris, level);
            for (k, pack) in packs.iter().enumerate() {
                let origins = pack.map(|r| r.0);
                let directions = pack.map(|r| r.1);
                let mask = (k % 16) as u32;
                let got = accel.closest_pack(&origins, &directions, mask);
                for l in 0..4 {
                    let want = (mask & (1 << l) != 0)
                        .then(|| accel.closest(origins[l], directions[l], f32::INFINITY))
                        .flatten();
                    assert_eq!(got[l], want, "{level:?} pack {k} lane {l}");
                }
            }
        }
    }

    /// The collapse's cost is the least over every way to collapse the BVH2 (checked by
    /// enumerating them on a small tree), and the tree it builds has the cost it predicts.
    #[test]
    fn collapse_is_the_least_cost_one_and_builds_what_it_costs() {
        let mesh = crate::scene::builtin::icosphere(Vec3::ZERO, 1.0, 0, false);
        let tris: Vec<[Vec3; 3]> = mesh
            .triangles
            .iter()
            .map(|t| t.map(|i| Vec3::from(mesh.positions[i as usize])))
            .collect();
        assert_eq!(tris.len(), 20);
        let bvh = bvh2(&tris, BVH2_PARAMS_SMALL);
        let b2 = &bvh.nodes;
        let area = |n: usize| {
            let e = b2[n].aabb.max - b2[n].aabb.min;
            e.x * e.y + e.y * e.z + e.z * e.x
        };
        fn tris_under(b2: &[obvhs::bvh2::node::Bvh2Node], n: usize) -> u32 {
            let f = b2[n].first_index as usize;
            if b2[n].prim_count > 0 {
                b2[n].prim_count
            } else {
                tris_under(b2, f) + tris_under(b2, f + 1)
            }
        }
        // Every frontier of subtree n (a set of disjoint subtrees covering its triangles) of at
        // most eight subtrees, listed explicitly.
        fn frontiers(b2: &[obvhs::bvh2::node::Bvh2Node], n: usize) -> Vec<Vec<usize>> {
            let mut out = vec![vec![n]];
            if b2[n].prim_count == 0 {
                let f = b2[n].first_index as usize;
                for l in frontiers(b2, f) {
                    for r in frontiers(b2, f + 1) {
                        if l.len() + r.len() <= WIDTH {
                            out.push([l.clone(), r].concat());
                        }
                    }
                }
            }
            out
        }
        // The least cost of subtree n as a BVH8 node: its area plus the least, over the
        // frontiers below it, of each slot's least cost as a leaf or as a node.
        fn node_cost(
            b2: &[obvhs::bvh2::node::Bvh2Node],
            n: usize,
            area: &dyn Fn(usize) -> f32,
        ) -> f32 {
            let f = b2[n].first_index as usize;
            let mut best = f32::INFINITY;
            for l in frontiers(b2, f) {
                for r in frontiers(b2, f + 1) {
                    if l.len() + r.len() > WIDTH {
                        continue;
                    }
                    let total: f32 = l
                        .iter()
                        .chain(&r)
                        .map(|&s| {
                            let count = tris_under(b2, s);
                            let leaf = if b2[s].prim_count > 0 || count <= COLLAPSE_LEAF_TRIS {
                                area(s)
                                    * (COST_LEAF + count.div_ceil(LEAF_TRIS) as f32 * COST_BLOCK)
                            } else {
                                f32::INFINITY
                            };
                            let node = if b2[s].prim_count > 0 {
                                f32::INFINITY
                            } else {
                                node_cost(b2, s, area)
                            };
                            leaf.min(node)
                        })
                        .sum();
                    best = best.min(total);
                }
            }
            area(n) + best
        }
        let enumerated = node_cost(b2, 0, &area);
        let costs = collapse_costs(&bvh);
        let dp = costs.cost[0][0];
        assert_eq!(costs.choice[0][0], Choice::Node);
        assert!(
            (dp - enumerated).abs() <= 1e-5 * enumerated,
            "collapse {dp} against {enumerated} enumerated"
        );
        // The built tree (the bunny: obvhs leaves of one triangle, 2 MB of blocks) costs what
        // the collapse predicts, up to the order of the sums.
        let (tris, _) = bunny_rays();
        let bvh = bvh2(&tris, BVH2_PARAMS);
        let predicted = collapse_costs(&bvh).cost[0][0] / {
            let e = bvh.nodes[0].aabb.max - bvh.nodes[0].aabb.min;
            e.x * e.y + e.y * e.z + e.z * e.x
        };
        let mut accel = Accel::build(&[]);
        accel.collapse(&bvh, &tris);
        let built = accel.sah_cost();
        assert!(
            (built - predicted).abs() <= 1e-3 * predicted,
            "built {built}, predicted {predicted}"
        );
    }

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

    /// Occlusion honours t_max strictly and `occluded_except` ignores exactly its triangle.
    #[test]
    fn occlusion_respects_t_max_and_the_skipped_triangle() {
        let tri = [
            Vec3::new(-1.0, -1.0, 2.0),
            Vec3::new(1.0, -1.0, 2.0),
            Vec3::new(0.0, 1.0, 2.0),
        ];
        let accel = Accel::build(&[tri]);
        let (o, d) = (Vec3::ZERO, Vec3::Z);
        assert_eq!(accel.closest(o, d, f32::INFINITY).map(|h| h.t), Some(2.0));
        assert!(accel.occluded(o, d, 2.5));
        assert!(
            !accel.occluded(o, d, 2.0),
            "a hit at t_max is not before t_max"
        );
        assert!(!accel.occluded(o, d, 1.5));
        assert_eq!(accel.closest(o, d, 2.0), None);
        assert!(!accel.occluded_except(o, d, 2.5, 0));
        assert!(accel.occluded_except(o, d, 2.5, 1));
    }

    #[test]
    fn zero_direction_is_a_miss() {
        let accel = Accel::build(&[[Vec3::ZERO, Vec3::X, Vec3::Y]]);
        assert_eq!(accel.closest(Vec3::ZERO, Vec3::ZERO, f32::INFINITY), None);
        assert!(!accel.occluded(Vec3::ZERO, Vec3::ZERO, f32::INFINITY));
    }
}
