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

/// A triangle prepared for intersection: vertex 0 and the two edges.
#[derive(Clone, Copy, Debug)]
struct TriAccel {
    v0: Vec3A,
    e1: Vec3A,
    e2: Vec3A,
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
        let bvh =
            build_bvh2_from_tris(&obvhs_tris, BvhBuildParams::medium_build(), &mut build_time);
        let prim_of = bvh.primitive_indices.clone();
        let tris = prim_of
            .iter()
            .map(|&i| {
                let t = &triangles[i as usize];
                TriAccel {
                    v0: t[0].into(),
                    e1: (t[1] - t[0]).into(),
                    e2: (t[2] - t[0]).into(),
                }
            })
            .collect();
        Accel { bvh, tris, prim_of }
    }

    /// Möller-Trumbore: (t, u, v) of the hit, t = inf for a miss.
    #[inline(always)]
    fn intersect(tri: &TriAccel, o: Vec3A, d: Vec3A, tmax: f32) -> (f32, f32, f32) {
        let p = d.cross(tri.e2);
        let det = tri.e1.dot(p);
        if det == 0.0 || !det.is_finite() {
            return (f32::INFINITY, 0.0, 0.0);
        }
        let inv = 1.0 / det;
        let s = o - tri.v0;
        let u = s.dot(p) * inv;
        if !(0.0..=1.0).contains(&u) {
            return (f32::INFINITY, 0.0, 0.0);
        }
        let q = s.cross(tri.e1);
        let v = d.dot(q) * inv;
        if v < 0.0 || u + v > 1.0 {
            return (f32::INFINITY, 0.0, 0.0);
        }
        let t = tri.e2.dot(q) * inv;
        if t > 0.0 && t < tmax {
            (t, u, v)
        } else {
            (f32::INFINITY, 0.0, 0.0)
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
        let mut hit = RayHit::none();
        let (mut best_u, mut best_v) = (0.0, 0.0);
        let mut best_t = t_max;
        let found = self.bvh.ray_traverse(ray, &mut hit, |_ray, id| {
            let (t, u, v) = Self::intersect(&self.tris[id], o, d, best_t);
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

    /// Whether anything blocks the ray before `t_max`.
    #[inline]
    pub fn occluded(&self, origin: Vec3, direction: Vec3, t_max: f32) -> bool {
        if direction == Vec3::ZERO || !direction.is_finite() || !origin.is_finite() {
            return false;
        }
        let (o, d) = (Vec3A::from(origin), Vec3A::from(direction));
        let ray = Ray::new(o, d, 0.0, t_max);
        !self.bvh.ray_traverse_miss(ray, |_ray, id| {
            Self::intersect(&self.tris[id], o, d, t_max).0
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
                v0: t[0].into(),
                e1: (t[1] - t[0]).into(),
                e2: (t[2] - t[0]).into(),
            };
            let (h, _, _) = Accel::intersect(&ta, o.into(), d.into(), f32::INFINITY);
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

    #[test]
    fn zero_direction_is_a_miss() {
        let accel = Accel::build(&[[Vec3::ZERO, Vec3::X, Vec3::Y]]);
        assert_eq!(accel.closest(Vec3::ZERO, Vec3::ZERO, f32::INFINITY), None);
        assert!(!accel.occluded(Vec3::ZERO, Vec3::ZERO, f32::INFINITY));
    }
}
