//! Provides the per-ray set-up and the two tests every traversal runs: the slab test of a ray
//! against the eight boxes of a node ([`node_test`]) and the watertight test of a ray against a
//! block of four triangles ([`tri4_test`]), with the scalar form the tests check it against
//! (`Accel::intersect`).

use glam::Vec3A;

use super::super::simd::{Lanes, Lanes8};
#[cfg(test)]
use super::Accel;
use super::{Node8, Tri4, ROBUST, WIDTH};

/// A triangle prepared for the scalar reference test: its three vertices.
#[cfg(test)]
#[derive(Clone, Copy, Debug)]
pub(super) struct TriAccel {
    pub(super) v: [Vec3A; 3],
}

/// Per-ray set-up of the watertight test (Woop, Benthin, Wald, "Watertight Ray/Triangle
/// Intersection", JCGT 2013): the axes permuted so the ray runs along z, and the shear.
#[derive(Clone, Copy, Debug)]
pub(super) struct RaySetup {
    pub(super) org: Vec3A,
    pub(super) k: [usize; 3],
    /// `k` as byte offsets ([`TriRay::k`]).
    pub(super) k_off: &'static [usize; 3],
    pub(super) shear: [f32; 3],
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
pub(super) static AXIS_OFFSETS: [[[usize; 3]; 2]; 4] = {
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
    pub(super) fn new(org: Vec3A, d: Vec3A) -> Self {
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
pub(super) struct TriRay<S> {
    /// Byte offsets of axes kx, ky, kz in a vertex of a [`Tri4`] ([`AXIS`] times the axis):
    /// added to the vertex's address without scaling, as [`BoxRay`]'s plane offsets.
    pub(super) k: [usize; 3],
    pub(super) o: [S; 3],
    pub(super) s: [S; 3],
}

impl<S: Lanes> TriRay<S> {
    #[inline(always)]
    pub(super) fn new(r: &RaySetup) -> Self {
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

/// A ray prepared for the slab test: origin, inverse direction, and which bound of each axis
/// it meets first.
#[derive(Clone, Copy)]
pub(super) struct BoxRay<S> {
    pub(super) o: [S; 3],
    pub(super) inv: [S; 3],
    /// `inv` scaled by [`ROBUST`], for the far planes.
    pub(super) inv_far: [S; 3],
    /// Byte offsets in a [`Node8`] of the plane of each axis met first, then of each met last
    /// ([`OCTANT_PLANES`] of the ray's octant): offsets rather than indices, so the node test
    /// adds them to the node's address without scaling them first (12 of its 44 instructions
    /// were those multiplications), and a reference to a table rather than six values worked
    /// out per ray.
    pub(super) planes: &'static [usize; 6],
}

/// [`BoxRay::planes`] by octant: bit `a` of the octant is set where the ray runs toward -a,
/// so it meets the maximum of axis a first.
pub(super) static OCTANT_PLANES: [[usize; 6]; 8] = {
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
pub(super) const PLANE: usize = 4 * WIDTH;

/// The plane of `n` at byte offset `off` (a [`BoxRay`] offset).
#[inline(always)]
pub(super) fn plane_at(n: &Node8, off: usize) -> &[f32; WIDTH] {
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
    pub(super) fn new(o: Vec3A, d: Vec3A) -> Self {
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
pub(super) fn node_test<W: Lanes8>(n: &Node8, r: &BoxRay<W>, t_max: f32) -> (u32, W) {
    slab_test(r, t_max, |k| plane_at(n, r.planes[k]))
}

/// [`node_test`] with the planes named by index in `bounds` (`idx`: [`BoxRay::planes`] over
/// [`PLANE`]), for the occlusion query: with offsets, its loop kept the ray on the stack.
#[inline(always)]
pub(super) fn node_test_indexed<W: Lanes8>(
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

/// The watertight test ([`Accel::intersect`], the same operations lane by lane) on four
/// triangles: mask of lanes hit with t in (0, t_max] and (t, v, w, det) per lane.
#[inline(always)]
pub(super) fn tri4_test<S: Lanes>(b: &Tri4, r: &TriRay<S>, t_max: f32) -> (u32, S, S, S, S) {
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

#[cfg(test)]
impl Accel {
    /// The watertight test: (t, u, v) of the hit, t = inf for a miss. Rays through an edge or
    /// a vertex hit at least one of the triangles sharing it (no cracks), because the edge
    /// functions are evaluated exactly the same way for both neighbours, with a double-precision
    /// fallback when one of them is exactly zero. The traversal runs the same operations on
    /// four triangles at once ([`tri4_test`]); this scalar form is the reference of the tests.
    #[cfg(test)]
    pub(super) fn intersect(tri: &TriAccel, r: &RaySetup, tmax: f32) -> (f32, f32, f32) {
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
}
