//! Provides the engine-services vtable the host hands to stages, and the named shared buffers.
//!
//! Every function catches panics of host code (a panic must not unwind through `extern "C"`):
//! the lane gets no hit / no sample, and the fault is recorded and reported after the tile.

use std::collections::HashMap;
use std::ffi::c_void;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};

use abi_stable::prefix_type::WithMetadata;
use abi_stable::std_types::{RErr, ROk, RResult, RStr};
use parking_lot::Mutex;
use tessera_sdk::abi::{
    EngineHandle, EngineServices, EngineServices_Ref, HitPack, PluginError, RayPack, SamplePack,
    ShadeQuery, SharedBuffer, SurfaceInfo, Vec3f,
};

use crate::engine::Engine;

/// One host-allocated buffer: 16-byte aligned, zeroed.
struct Buffer {
    data: Box<[u128]>,
    elem_size: u32,
    count: u64,
}

/// The named shared buffers of one render epoch.
#[derive(Default)]
pub struct SharedBuffers {
    buffers: Mutex<HashMap<String, Buffer>>,
}

/// Largest shared buffer the host allocates (4 GiB), so a bad request fails cleanly.
const MAX_BUFFER_BYTES: u64 = 4 << 30;

impl SharedBuffers {
    /// Gets or creates a buffer.
    pub fn get_or_create(
        &self,
        name: &str,
        elem_size: u32,
        count: u64,
    ) -> Result<SharedBuffer, String> {
        let mut map = self.buffers.lock();
        if let Some(b) = map.get_mut(name) {
            if b.elem_size != elem_size || b.count != count {
                return Err(format!(
                    "shared buffer `{name}` exists with {} x {} bytes, requested {count} x {elem_size}",
                    b.count, b.elem_size
                ));
            }
            return Ok(SharedBuffer {
                ptr: b.data.as_mut_ptr() as *mut u8,
                len: u64::from(elem_size) * count,
                elem_size,
            });
        }
        let bytes = u64::from(elem_size)
            .checked_mul(count)
            .filter(|&b| b <= MAX_BUFFER_BYTES)
            .ok_or_else(|| {
                format!("shared buffer `{name}`: {count} x {elem_size} bytes is too large")
            })?;
        let mut data = vec![0u128; bytes.div_ceil(16) as usize].into_boxed_slice();
        let ptr = data.as_mut_ptr() as *mut u8;
        map.insert(
            name.to_string(),
            Buffer {
                data,
                elem_size,
                count,
            },
        );
        Ok(SharedBuffer {
            ptr,
            len: bytes,
            elem_size,
        })
    }

    /// Bytes allocated in all buffers (as requested, without alignment padding).
    pub fn total_bytes(&self) -> u64 {
        self.buffers
            .lock()
            .values()
            .map(|b| u64::from(b.elem_size) * b.count)
            .sum()
    }

    /// A copy of the bytes of buffer `name`, if it exists.
    pub fn snapshot(&self, name: &str) -> Option<Vec<u8>> {
        let map = self.buffers.lock();
        let b = map.get(name)?;
        let len = (u64::from(b.elem_size) * b.count) as usize;
        // SAFETY: `data` holds at least `len` initialised bytes.
        let bytes = unsafe { std::slice::from_raw_parts(b.data.as_ptr() as *const u8, len) };
        Some(bytes.to_vec())
    }

    /// Frees every buffer (the render restarts).
    pub fn clear(&self) {
        self.buffers.lock().clear();
    }
}

/// What `this` points to in the [`EngineHandle`] of a render.
pub struct HostServices<'a> {
    /// The engine.
    pub engine: &'a Engine,
    /// The shared buffers.
    pub buffers: &'a SharedBuffers,
    /// True while tiles are processed (buffer creation is refused then).
    pub in_tiles: AtomicBool,
    /// First fault of host code during a call, if any.
    pub fault: Mutex<Option<String>>,
}

impl<'a> HostServices<'a> {
    /// Services over an engine and a buffer set.
    pub fn new(engine: &'a Engine, buffers: &'a SharedBuffers) -> Self {
        HostServices {
            engine,
            buffers,
            in_tiles: AtomicBool::new(false),
            fault: Mutex::new(None),
        }
    }

    /// The ABI handle; valid while `self` lives.
    pub fn handle(&self) -> EngineHandle {
        EngineHandle {
            this: self as *const Self as *const c_void,
            vtable: VTABLE,
        }
    }

    fn record(&self, what: &str) {
        let mut f = self.fault.lock();
        if f.is_none() {
            *f = Some(format!("engine service `{what}` panicked"));
        }
    }
}

/// # Safety
/// `this` must come from [`HostServices::handle`] of a live `HostServices`.
unsafe fn services<'a>(this: *const c_void) -> &'a HostServices<'a> {
    unsafe { &*(this as *const HostServices<'a>) }
}

extern "C" fn trace(this: *const c_void, rays: &RayPack, hits: &mut HitPack, mask: u32) {
    // SAFETY: the host passes its own pointer.
    let s = unsafe { services(this) };
    if catch_unwind(AssertUnwindSafe(|| s.engine.trace_pack(rays, hits, mask))).is_err() {
        *hits = HitPack::default();
        s.record("trace");
    }
}

extern "C" fn occluded(this: *const c_void, rays: &RayPack, t_max: &[f32; 4], mask: u32) -> u32 {
    // SAFETY: as above.
    let s = unsafe { services(this) };
    catch_unwind(AssertUnwindSafe(|| {
        s.engine.occluded_pack(rays, t_max, mask)
    }))
    .unwrap_or_else(|_| {
        s.record("occluded");
        0
    })
}

extern "C" fn shade(
    this: *const c_void,
    query: &ShadeQuery,
    rays: &RayPack,
    hits: &HitPack,
    out: &mut SamplePack,
    mask: u32,
) {
    // SAFETY: as above.
    let s = unsafe { services(this) };
    if catch_unwind(AssertUnwindSafe(|| {
        s.engine.shade_pack(query, rays, hits, out, mask)
    }))
    .is_err()
    {
        out.has_sample &= !mask;
        s.record("shade");
    }
}

extern "C" fn surface(
    this: *const c_void,
    rays: &RayPack,
    hits: &HitPack,
    lane: u32,
    out: &mut SurfaceInfo,
) -> bool {
    // SAFETY: as above.
    let s = unsafe { services(this) };
    match catch_unwind(AssertUnwindSafe(|| {
        s.engine.surface_info(rays, hits, lane as usize)
    })) {
        Ok(Some(info)) => {
            *out = info;
            true
        }
        Ok(None) => false,
        Err(_) => {
            s.record("surface");
            false
        }
    }
}

extern "C" fn background(this: *const c_void, direction: &Vec3f) -> Vec3f {
    // SAFETY: as above.
    let s = unsafe { services(this) };
    s.engine.background((*direction).into()).into()
}

extern "C" fn shared_buffer(
    this: *const c_void,
    name: RStr<'_>,
    elem_size: u32,
    count: u64,
) -> RResult<SharedBuffer, PluginError> {
    // SAFETY: as above.
    let s = unsafe { services(this) };
    if s.in_tiles.load(Ordering::Acquire) {
        return RErr(PluginError::failed(format!(
            "shared buffer `{name}` requested during process_tile; request buffers in begin_frame"
        )));
    }
    match s.buffers.get_or_create(name.as_str(), elem_size, count) {
        Ok(b) => ROk(b),
        Err(e) => RErr(PluginError::failed(e)),
    }
}

const VTABLE: EngineServices_Ref = {
    const S: &WithMetadata<EngineServices> = &WithMetadata::new(EngineServices {
        trace,
        occluded,
        shade,
        surface,
        background,
        shared_buffer,
    });
    EngineServices_Ref(S.static_as_prefix())
};
