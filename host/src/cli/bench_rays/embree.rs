//! Embree 3 (Debian's libembree-dev 3.13.5 through the `embree3` crate's raw bindings) on the
//! same triangles and rays as the engine: `rtcIntersect1`/`rtcOccluded1` one ray at a time and
//! `rtcIntersect16`/`rtcOccluded16` on 16 consecutive rays.

use embree3::sys::*;

use super::{occlusion_value, BenchRay};
use glam::Vec3;

/// An Embree device and a committed scene of one triangle mesh.
pub struct Embree {
    device: RTCDevice,
    scene: RTCScene,
}

// SAFETY: Embree's committed scenes may be traversed from any number of threads at once, and
// the handles are released only on drop.
unsafe impl Send for Embree {}
unsafe impl Sync for Embree {}

impl Drop for Embree {
    fn drop(&mut self) {
        // SAFETY: both handles were created by `new` and are released once.
        unsafe {
            rtcReleaseScene(self.scene);
            rtcReleaseDevice(self.device);
        }
    }
}

/// A fresh intersection context (what `rtcInitIntersectContext` does in C).
fn context(coherent: bool) -> RTCIntersectContext {
    RTCIntersectContext {
        flags: if coherent {
            RTCIntersectContextFlags::COHERENT
        } else {
            RTCIntersectContextFlags::INCOHERENT
        },
        filter: None,
        instID: [u32::MAX],
    }
}

/// 16 ray-hits, aligned as `rtcIntersect16` requires.
#[repr(C, align(64))]
struct RayHit16(RTCRayHit16);

/// The valid mask of a 16-ray packet: Embree reads it with an aligned vector load.
#[repr(C, align(64))]
struct Valid16([i32; 16]);

impl Embree {
    /// A medium-quality Embree BVH over `triangles` (one mesh, unshared vertices).
    pub fn new(triangles: &[[Vec3; 3]]) -> Result<Self, String> {
        // SAFETY: plain calls of the Embree C API; every buffer written is sized by Embree
        // for exactly the items written.
        unsafe {
            let device = rtcNewDevice(std::ptr::null());
            if device.is_null() {
                return Err("embree: rtcNewDevice failed".into());
            }
            let scene = rtcNewScene(device);
            rtcSetSceneBuildQuality(scene, RTCBuildQuality::MEDIUM);
            let geom = rtcNewGeometry(device, RTCGeometryType::TRIANGLE);
            let n = triangles.len();
            let vb = rtcSetNewGeometryBuffer(
                geom,
                RTCBufferType::VERTEX,
                0,
                RTCFormat::FLOAT3,
                12,
                3 * n,
            ) as *mut f32;
            let ib = rtcSetNewGeometryBuffer(geom, RTCBufferType::INDEX, 0, RTCFormat::UINT3, 12, n)
                as *mut u32;
            if vb.is_null() || ib.is_null() {
                return Err("embree: could not allocate the mesh buffers".into());
            }
            let vertices = std::slice::from_raw_parts_mut(vb, 9 * n);
            let indices = std::slice::from_raw_parts_mut(ib, 3 * n);
            for (i, t) in triangles.iter().enumerate() {
                for (k, v) in t.iter().enumerate() {
                    vertices[9 * i + 3 * k..9 * i + 3 * k + 3].copy_from_slice(&v.to_array());
                    indices[3 * i + k] = (3 * i + k) as u32;
                }
            }
            rtcCommitGeometry(geom);
            rtcAttachGeometry(scene, geom);
            rtcReleaseGeometry(geom);
            rtcCommitScene(scene);
            Ok(Embree { device, scene })
        }
    }

    fn ray(r: &BenchRay) -> RTCRay {
        RTCRay {
            org_x: r.origin.x,
            org_y: r.origin.y,
            org_z: r.origin.z,
            tnear: 0.0,
            dir_x: r.direction.x,
            dir_y: r.direction.y,
            dir_z: r.direction.z,
            time: 0.0,
            tfar: f32::INFINITY,
            mask: u32::MAX,
            id: 0,
            flags: 0,
        }
    }

    /// `rtcIntersect1` per ray; t of the hit or inf.
    pub fn closest1(&self, rays: &[BenchRay], out: &mut [f32]) {
        let mut ctx = context(false);
        for (r, o) in rays.iter().zip(out) {
            let mut rh = RTCRayHit {
                ray: Self::ray(r),
                hit: RTCHit {
                    Ng_x: 0.0,
                    Ng_y: 0.0,
                    Ng_z: 0.0,
                    u: 0.0,
                    v: 0.0,
                    primID: u32::MAX,
                    geomID: u32::MAX,
                    instID: [u32::MAX],
                },
            };
            // SAFETY: a committed scene, a valid context and ray-hit.
            unsafe { rtcIntersect1(self.scene, &mut ctx, &mut rh) };
            *o = if rh.hit.geomID == u32::MAX {
                f32::INFINITY
            } else {
                rh.ray.tfar
            };
        }
    }

    /// `rtcOccluded1` per ray; [`occlusion_value`].
    pub fn occluded1(&self, rays: &[BenchRay], out: &mut [f32]) {
        let mut ctx = context(false);
        for (r, o) in rays.iter().zip(out) {
            let mut ray = Self::ray(r);
            // SAFETY: as above.
            unsafe { rtcOccluded1(self.scene, &mut ctx, &mut ray) };
            *o = occlusion_value(ray.tfar == f32::NEG_INFINITY);
        }
    }

    /// Fills a 16-ray packet from `rays` (at most 16); returns the valid mask.
    fn packet(rays: &[BenchRay], p: &mut RayHit16) -> Valid16 {
        let mut valid = Valid16([0; 16]);
        let ray = &mut p.0.ray;
        for (i, r) in rays.iter().enumerate() {
            valid.0[i] = -1;
            ray.org_x[i] = r.origin.x;
            ray.org_y[i] = r.origin.y;
            ray.org_z[i] = r.origin.z;
            ray.dir_x[i] = r.direction.x;
            ray.dir_y[i] = r.direction.y;
            ray.dir_z[i] = r.direction.z;
            ray.tnear[i] = 0.0;
            ray.tfar[i] = f32::INFINITY;
            ray.time[i] = 0.0;
            ray.mask[i] = u32::MAX;
            ray.id[i] = i as u32;
            ray.flags[i] = 0;
            p.0.hit.geomID[i] = u32::MAX;
            p.0.hit.primID[i] = u32::MAX;
            p.0.hit.instID[0][i] = u32::MAX;
        }
        valid
    }

    fn empty_packet() -> Box<RayHit16> {
        // SAFETY: every field of RTCRayHit16 is a plain number array, for which zero is valid.
        Box::new(unsafe { std::mem::zeroed() })
    }

    /// `rtcIntersect16` on groups of 16 consecutive rays.
    pub fn closest16(&self, rays: &[BenchRay], out: &mut [f32]) {
        let mut ctx = context(true);
        let mut p = Self::empty_packet();
        for (r, o) in rays.chunks(16).zip(out.chunks_mut(16)) {
            let valid = Self::packet(r, &mut p);
            // SAFETY: a committed scene, a valid context and a 64-byte aligned packet.
            unsafe { rtcIntersect16(valid.0.as_ptr(), self.scene, &mut ctx, &mut p.0) };
            for (i, o) in o.iter_mut().enumerate() {
                *o = if p.0.hit.geomID[i] == u32::MAX {
                    f32::INFINITY
                } else {
                    p.0.ray.tfar[i]
                };
            }
        }
    }

    /// `rtcOccluded16` on groups of 16 consecutive rays.
    pub fn occluded16(&self, rays: &[BenchRay], out: &mut [f32]) {
        let mut ctx = context(true);
        let mut p = Self::empty_packet();
        for (r, o) in rays.chunks(16).zip(out.chunks_mut(16)) {
            let valid = Self::packet(r, &mut p);
            // SAFETY: as above; RTCRay16 is the first field of the aligned packet.
            unsafe { rtcOccluded16(valid.0.as_ptr(), self.scene, &mut ctx, &mut p.0.ray) };
            for (i, o) in o.iter_mut().enumerate() {
                *o = occlusion_value(p.0.ray.tfar[i] == f32::NEG_INFINITY);
            }
        }
    }
}
