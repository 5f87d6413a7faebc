//! Provides the engine services the stages call (RenderGin's AUGENBLICK core): closest-hit and
//! occlusion queries over the BVH, surface facts, background radiance, and the path-tracing
//! kernel behind `shade`. Nothing here knows about plugins; `chain::services` adapts it to the
//! ABI vtable.

pub mod bvh;
pub mod kernel;

use std::sync::atomic::{AtomicU64, Ordering};

use glam::{Vec3, Vec3A};
use tessera_sdk::abi::{HitPack, RayPack, SamplePack, ShadeQuery, SurfaceInfo, HEADLIGHT, LANES};

use crate::scene::Scene;
pub use bvh::{Accel, Hit};

/// Engine settings that are not part of the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineSettings {
    /// Seed of every random number.
    pub seed: u64,
    /// Maximum number of bounces after the primary hit (0 = direct light only).
    pub max_depth: u32,
    /// Bounce from which Russian roulette may end paths.
    pub rr_depth: u32,
}

impl Default for EngineSettings {
    fn default() -> Self {
        EngineSettings {
            seed: 0,
            max_depth: 5,
            rr_depth: 3,
        }
    }
}

/// The scene, its BVH and the settings: everything the services need, shared by all threads.
pub struct Engine {
    /// The scene.
    pub scene: Scene,
    accel: Accel,
    /// Settings.
    pub settings: EngineSettings,
    /// Position of the headlight (the camera).
    pub headlight_position: Vec3,
    /// Secondary rays (shadow and bounce) traced so far.
    secondary_rays: AtomicU64,
}

impl Engine {
    /// Builds the BVH and the engine.
    pub fn new(scene: Scene, settings: EngineSettings) -> Self {
        let accel = Accel::build(&scene.triangles);
        let headlight_position = scene.camera.position;
        Engine {
            scene,
            accel,
            settings,
            headlight_position,
            secondary_rays: AtomicU64::new(0),
        }
    }

    /// Number of scene lights L (the headlight is not counted).
    pub fn light_count(&self) -> u32 {
        self.scene.lights.len() as u32
    }

    /// The light used in frame `frame`: `frame % L`, or the headlight when L = 0 (thesis 6.2).
    pub fn light_for_frame(&self, frame: u32) -> u32 {
        match self.light_count() {
            0 => HEADLIGHT,
            l => frame % l,
        }
    }

    /// Secondary rays traced so far.
    pub fn secondary_rays(&self) -> u64 {
        self.secondary_rays.load(Ordering::Relaxed)
    }

    pub(crate) fn count_rays(&self, n: u64) {
        if n > 0 {
            self.secondary_rays.fetch_add(n, Ordering::Relaxed);
        }
    }

    /// The acceleration structure.
    pub fn accel(&self) -> &Accel {
        &self.accel
    }

    /// Closest hits of the lanes in `mask`; other lanes get no hit.
    pub fn trace_pack(&self, rays: &RayPack, hits: &mut HitPack, mask: u32) {
        *hits = HitPack::default();
        for lane in 0..LANES {
            if mask & (1 << lane) == 0 {
                continue;
            }
            if let Some(h) =
                self.accel
                    .closest(rays.origin(lane), rays.direction(lane), f32::INFINITY)
            {
                hits.t[lane] = h.t;
                hits.prim[lane] = h.prim;
                hits.u[lane] = h.u;
                hits.v[lane] = h.v;
                hits.valid |= 1 << lane;
            }
        }
    }

    /// Lanes of `mask` whose ray is blocked before `t_max[lane]`.
    pub fn occluded_pack(&self, rays: &RayPack, t_max: &[f32; 4], mask: u32) -> u32 {
        let mut out = 0;
        for (lane, &t) in t_max.iter().enumerate() {
            if mask & (1 << lane) != 0
                && self
                    .accel
                    .occluded(rays.origin(lane), rays.direction(lane), t)
            {
                out |= 1 << lane;
            }
        }
        out
    }

    /// Full path contribution of each lane in `mask` (see `kernel`).
    pub fn shade_pack(
        &self,
        query: &ShadeQuery,
        rays: &RayPack,
        hits: &HitPack,
        out: &mut SamplePack,
        mask: u32,
    ) {
        let mut secondary = 0u64;
        for lane in 0..LANES {
            if mask & (1 << lane) == 0 {
                continue;
            }
            let first = (hits.valid & (1 << lane) != 0).then(|| Hit {
                t: hits.t[lane],
                prim: hits.prim[lane],
                u: hits.u[lane],
                v: hits.v[lane],
            });
            let (rgb, n) = kernel::radiance(
                self,
                query.pixel[lane],
                query.frame,
                query.light,
                rays.direction(lane),
                first,
            );
            secondary += n;
            out.set(lane, rgb);
        }
        self.count_rays(secondary);
    }

    /// Surface facts of a hit, with normals facing the incoming direction `d`.
    #[inline]
    pub fn surface_at(&self, d: Vec3, hit: &Hit) -> Surface {
        let prim = hit.prim as usize;
        let tri = &self.scene.triangles[prim];
        let (u, v) = (hit.u, hit.v);
        let w = 1.0 - u - v;
        let position = tri[0] * w + tri[1] * u + tri[2] * v;
        let mut ng = crate::scene::face_normal(tri);
        let mut ns = match self.scene.normals.get(prim) {
            Some(n) => (n[0] * w + n[1] * u + n[2] * v).normalize_or(ng),
            None => ng,
        };
        if ng.dot(d) > 0.0 {
            ng = -ng;
        }
        if ns.dot(ng) < 0.0 {
            ns = -ns;
        }
        Surface {
            position,
            normal: ns,
            geometric_normal: ng,
            material: self.scene.tri_material[prim],
        }
    }

    /// Surface facts of lane `lane` for the ABI.
    pub fn surface_info(&self, rays: &RayPack, hits: &HitPack, lane: usize) -> Option<SurfaceInfo> {
        if lane >= LANES || hits.valid & (1 << lane) == 0 {
            return None;
        }
        let prim = hits.prim[lane];
        if prim as usize >= self.scene.triangles.len() {
            return None;
        }
        let hit = Hit {
            t: hits.t[lane],
            prim,
            u: hits.u[lane],
            v: hits.v[lane],
        };
        let s = self.surface_at(rays.direction(lane), &hit);
        Some(SurfaceInfo {
            position: s.position.into(),
            normal: s.normal.into(),
            geometric_normal: s.geometric_normal.into(),
            albedo: self.scene.materials[s.material as usize].albedo().into(),
            material: s.material,
            prim,
        })
    }

    /// Radiance from infinitely far along `d`.
    #[inline]
    pub fn background(&self, _d: Vec3) -> Vec3 {
        self.scene.background
    }
}

/// Surface facts at a hit, engine-internal form.
#[derive(Debug, Clone, Copy)]
pub struct Surface {
    /// Hit point.
    pub position: Vec3,
    /// Shading normal, facing the incoming ray.
    pub normal: Vec3,
    /// Geometric normal, facing the incoming ray.
    pub geometric_normal: Vec3,
    /// Material index.
    pub material: u32,
}

/// Moves a ray origin off the surface along the geometric normal `n` so the new ray cannot hit
/// the surface it starts on, by an amount that scales with the magnitude of `p` (Wächter and
/// Binder, "A Fast and Robust Method for Avoiding Self-Intersection", Ray Tracing Gems ch. 6).
#[inline]
pub fn offset_ray_origin(p: Vec3, n: Vec3) -> Vec3 {
    const ORIGIN: f32 = 1.0 / 32.0;
    const FLOAT_SCALE: f32 = 1.0 / 65536.0;
    const INT_SCALE: f32 = 256.0;
    let of_i = (n * INT_SCALE).as_ivec3();
    let shift = |p: f32, o: i32| -> f32 {
        let bits = p.to_bits() as i32;
        f32::from_bits(if p < 0.0 { bits - o } else { bits + o } as u32)
    };
    let p_i = Vec3::new(shift(p.x, of_i.x), shift(p.y, of_i.y), shift(p.z, of_i.z));
    let pick = |p: f32, pi: f32, n: f32| {
        if p.abs() < ORIGIN {
            p + FLOAT_SCALE * n
        } else {
            pi
        }
    };
    Vec3::new(
        pick(p.x, p_i.x, n.x),
        pick(p.y, p_i.y, n.y),
        pick(p.z, p_i.z, n.z),
    )
}

/// Converts for the SIMD-friendly types obvhs uses.
#[inline]
pub fn to_a(v: Vec3) -> Vec3A {
    v.into()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_moves_to_the_normal_side_at_every_scale() {
        for scale in [1e-4f32, 1.0, 1e5] {
            for p in [Vec3::new(0.3, -0.7, 0.1) * scale, Vec3::ZERO] {
                let n = Vec3::new(0.2, 0.9, -0.3).normalize();
                let q = offset_ray_origin(p, n);
                assert!((q - p).dot(n) > 0.0, "scale {scale}: {p} -> {q}");
                assert!((q - p).length() < 1e-3 * scale.max(1.0));
            }
        }
    }
}
