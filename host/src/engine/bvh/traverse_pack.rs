//! Provides the traversal of a 2x2 pack of primary rays together (`Accel::closest_pack`): the
//! pack's set-up across the lanes ([`pack_setup`], [`pack_tri_rays`]), its box tests (one
//! conservative slab test of the four where they run into one octant, [`Interval`]; else one
//! exact test per ray) and the traversal both share (`Accel::traverse_pack`).

use glam::Vec3;

use super::super::simd::{Lanes, Lanes8};
use super::ray::{node_test, plane_at, BoxRay, TriRay, AXIS_OFFSETS, OCTANT_PLANES, PLANE};
use super::traverse::{insert_far_first, with_stack, Best};
use super::{Accel, Hit, Node8, LEAF, ROBUST, WIDTH};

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

/// The [`TriRay`]s of the rays of `b`, computed across the lanes as `RaySetup::new` computes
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

impl Accel {
    #[inline(always)]
    pub(super) fn closest_pack_impl<S: Lanes, W: Lanes8>(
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
}

#[cfg(test)]
mod tests {
    use super::super::tests::bunny_rays;
    use super::super::SimdLevel;
    use super::*;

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
}
