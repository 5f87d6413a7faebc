//! Provides the single-ray traversals: the closest hit (`Accel::closest_impl`, for bounces)
//! and occlusion (`Accel::occluded_impl`, for shadow rays), with what the pack traversal shares
//! with them: the best hit so far ([`Best`]) and the traversal stack ([`with_stack`],
//! [`insert_far_first`]).

use std::mem::MaybeUninit;

use glam::Vec3A;

use super::super::simd::{Lanes, Lanes8};
use super::ray::{node_test, node_test_indexed, tri4_test, BoxRay, RaySetup, TriRay, PLANE};
use super::{Accel, Hit, Tri4, EMPTY, LEAF, STACK, WIDTH};

/// The best hit so far: the smallest (t, scene triangle) pair, so the result does not depend on
/// the order leaves are visited in (packs and single rays agree exactly).
#[derive(Clone, Copy, Debug)]
pub(super) struct Best {
    pub(super) t: f32,
    pub(super) prim: u32,
    pub(super) u: f32,
    pub(super) v: f32,
}

impl Best {
    pub(super) fn none(t_max: f32) -> Self {
        Best {
            t: t_max,
            prim: u32::MAX,
            u: 0.0,
            v: 0.0,
        }
    }

    pub(super) fn hit(&self, t_max: f32) -> Option<Hit> {
        (self.prim != u32::MAX && self.t < t_max).then_some(Hit {
            t: self.t,
            prim: self.prim,
            u: self.u,
            v: self.v,
        })
    }
}

/// Inserts `e` into the entries `base..sp` of `stack`, kept sorted farthest first by `key`
/// (nearer entries move up one slot), filling slot `sp`.
///
/// # Safety
/// Slots `base..sp` are written and `sp < stack.len()`.
#[inline(always)]
pub(super) unsafe fn insert_far_first<T: Copy>(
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
pub(super) fn with_stack<T: Copy, R>(need: usize, f: impl FnOnce(&mut [MaybeUninit<T>]) -> R) -> R {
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

impl Accel {
    /// Intersects one ray with a leaf, keeping the smallest (t, triangle).
    #[inline(always)]
    pub(super) fn leaf_closest<S: Lanes>(&self, blocks: &[Tri4], r: &TriRay<S>, best: &mut Best) {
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
    pub(super) fn closest_impl<S: Lanes, W: Lanes8, const PREFETCH: bool>(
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
    pub(super) fn occluded_impl<S: Lanes, W: Lanes8, const SKIP: bool, const PREFETCH: bool>(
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
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::super::ray::TriAccel;
    use super::super::tests::bunny_rays;
    use super::super::SimdLevel;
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
