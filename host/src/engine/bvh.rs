//! Provides the acceleration structure: an obvhs BVH2 over every triangle of the scene, with the
//! triangles stored in BVH leaf order so a leaf's triangles are contiguous in memory.
//!
//! BVH2 rather than CWBVH: on this machine obvhs's BVH2 traced primary rays faster.

use glam::{Vec3, Vec3A};
use obvhs::{
    bvh2::{builder::build_bvh2_from_tris, Bvh2},
    ray::{Ray, RayHit},
    triangle::Triangle,
    BvhBuildParams,
};

/// A triangle prepared for intersection: its three vertices.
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
    shear: [f32; 3],
}

impl RaySetup {
    #[inline(always)]
    fn new(org: Vec3A, d: Vec3A) -> Self {
        let a = d.abs();
        let kz = if a.x > a.y {
            if a.x > a.z {
                0
            } else {
                2
            }
        } else if a.y > a.z {
            1
        } else {
            2
        };
        let mut kx = (kz + 1) % 3;
        let mut ky = (kx + 1) % 3;
        // Keep the winding: swap x and y when the ray runs along -z.
        if d[kz] < 0.0 {
            std::mem::swap(&mut kx, &mut ky);
        }
        RaySetup {
            org,
            k: [kx, ky, kz],
            shear: [d[kx] / d[kz], d[ky] / d[kz], 1.0 / d[kz]],
        }
    }
}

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

/// BVH plus triangles in leaf order.
pub struct Accel {
    bvh: Bvh2,
    tris: Vec<TriAccel>,
    /// Scene triangle index of each leaf-order triangle.
    prim_of: Vec<u32>,
}

impl Accel {
    /// Builds the BVH over `triangles` (which must be finite and non-degenerate).
    pub fn build(triangles: &[[Vec3; 3]]) -> Self {
        let obvhs_tris: Vec<Triangle> = triangles
            .iter()
            .map(|t| Triangle {
                v0: t[0].into(),
                v1: t[1].into(),
                v2: t[2].into(),
            })
            .collect();
        if obvhs_tris.is_empty() {
            return Accel {
                bvh: Bvh2::default(),
                tris: Vec::new(),
                prim_of: Vec::new(),
            };
        }
        let mut build_time = std::time::Duration::ZERO;
        let mut bvh =
            build_bvh2_from_tris(&obvhs_tris, BvhBuildParams::medium_build(), &mut build_time);
        // obvhs's slab test is exact, so a ray through a vertex or an edge lying on a node's
        // boundary can be rejected by rounding. Padding every box by a little more than the
        // rounding error makes traversal conservative (cf. Ize, "Robust BVH Ray Traversal").
        for node in &mut bvh.nodes {
            let (lo, hi) = (node.aabb.min, node.aabb.max);
            let pad = (hi - lo).max_element() * 1e-5 + lo.abs().max(hi.abs()).max_element() * 1e-6;
            node.aabb.min -= Vec3A::splat(pad);
            node.aabb.max += Vec3A::splat(pad);
        }
        let prim_of = bvh.primitive_indices.clone();
        let tris = prim_of
            .iter()
            .map(|&i| {
                let t = &triangles[i as usize];
                TriAccel {
                    v: t.map(Vec3A::from),
                }
            })
            .collect();
        Accel { bvh, tris, prim_of }
    }

    /// The watertight test: (t, u, v) of the hit, t = inf for a miss. Rays through an edge or
    /// a vertex hit at least one of the triangles sharing it (no cracks), because the edge
    /// functions are evaluated exactly the same way for both neighbours, with a double-precision
    /// fallback when one of them is exactly zero.
    #[inline(always)]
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

    /// Closest hit of the ray (origin, direction) with t in (0, t_max). A zero or non-finite
    /// direction is a miss.
    #[inline]
    pub fn closest(&self, origin: Vec3, direction: Vec3, t_max: f32) -> Option<Hit> {
        if direction == Vec3::ZERO || !direction.is_finite() || !origin.is_finite() {
            return None;
        }
        let (o, d) = (Vec3A::from(origin), Vec3A::from(direction));
        let ray = Ray::new(o, d, 0.0, t_max);
        let setup = RaySetup::new(o, d);
        let mut hit = RayHit::none();
        let (mut best_u, mut best_v) = (0.0, 0.0);
        let mut best_t = t_max;
        let found = self.bvh.ray_traverse(ray, &mut hit, |_ray, id| {
            let (t, u, v) = Self::intersect(&self.tris[id], &setup, best_t);
            if t < best_t {
                best_t = t;
                best_u = u;
                best_v = v;
            }
            t
        });
        (found && best_t < t_max).then(|| Hit {
            t: best_t,
            prim: self.prim_of[hit.primitive_id as usize],
            u: best_u,
            v: best_v,
        })
    }

    /// Closest hits (t in (0, inf)) of the lanes of `mask` of a 2x2 pack; other lanes get
    /// `None`. The same hits as [`Accel::closest`] lane by lane.
    pub fn closest_pack(
        &self,
        origins: &[Vec3; 4],
        directions: &[Vec3; 4],
        mask: u32,
    ) -> [Option<Hit>; 4] {
        std::array::from_fn(|i| {
            if mask & (1 << i) == 0 {
                return None;
            }
            self.closest(origins[i], directions[i], f32::INFINITY)
        })
    }

    /// Whether anything blocks the ray before `t_max`.
    #[inline]
    pub fn occluded(&self, origin: Vec3, direction: Vec3, t_max: f32) -> bool {
        if direction == Vec3::ZERO || !direction.is_finite() || !origin.is_finite() {
            return false;
        }
        let (o, d) = (Vec3A::from(origin), Vec3A::from(direction));
        let ray = Ray::new(o, d, 0.0, t_max);
        let setup = RaySetup::new(o, d);
        !self.bvh.ray_traverse_miss(ray, |_ray, id| {
            Self::intersect(&self.tris[id], &setup, t_max).0
        })
    }

    /// Whether anything but scene triangle `skip` blocks the ray before `t_max` (shadow rays
    /// leaving a point lifted off its own triangle, see `engine::light`).
    #[inline]
    pub fn occluded_except(&self, origin: Vec3, direction: Vec3, t_max: f32, skip: u32) -> bool {
        if direction == Vec3::ZERO || !direction.is_finite() || !origin.is_finite() {
            return false;
        }
        let (o, d) = (Vec3A::from(origin), Vec3A::from(direction));
        let ray = Ray::new(o, d, 0.0, t_max);
        let setup = RaySetup::new(o, d);
        !self.bvh.ray_traverse_miss(ray, |_ray, id| {
            if self.prim_of[id] == skip {
                f32::INFINITY
            } else {
                Self::intersect(&self.tris[id], &setup, t_max).0
            }
        })
    }

    /// Number of triangles.
    pub fn len(&self) -> usize {
        self.tris.len()
    }

    /// Whether the structure holds no triangle.
    pub fn is_empty(&self) -> bool {
        self.tris.is_empty()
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

    #[test]
    fn zero_direction_is_a_miss() {
        let accel = Accel::build(&[[Vec3::ZERO, Vec3::X, Vec3::Y]]);
        assert_eq!(accel.closest(Vec3::ZERO, Vec3::ZERO, f32::INFINITY), None);
        assert!(!accel.occluded(Vec3::ZERO, Vec3::ZERO, f32::INFINITY));
    }
}
