//! Provides the engine-services vtable the host hands to stages, and the named shared buffers.
//!
//! Every function catches panics of host code (a panic must not unwind through `extern "C"`):
//! the lane gets no hit / no sample, and the fault is recorded (service, tile, panic message
//! and location) and reported after the tile's frame, which stops the render with the image of
//! the completed frames.
//!
//! Test hook: `TESSERA_TEST_PANIC_SERVICE=SERVICE[@TILE]` (e.g. `trace@3`) makes the named
//! service panic on its first call (on tile TILE). It exists so the end-to-end tests can prove
//! the path above; it is read once and costs one load per call otherwise.

use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::ffi::c_void;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::OnceLock;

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

/// One shared buffer seen from outside: its name, layout and bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BufferView<'a> {
    /// The name the stages use.
    pub name: &'a str,
    /// Bytes per element.
    pub elem_size: u32,
    /// Elements.
    pub count: u64,
    /// `elem_size * count` bytes.
    pub bytes: &'a [u8],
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

    /// Calls `f` with every buffer (sorted by name, so a checkpoint's bytes do not depend on
    /// hash order) while holding the lock: between frames nobody else touches them.
    pub fn with_all<R>(&self, f: impl FnOnce(&[BufferView<'_>]) -> R) -> R {
        let map = self.buffers.lock();
        let mut views: Vec<BufferView<'_>> = map
            .iter()
            .map(|(name, b)| {
                let len = (u64::from(b.elem_size) * b.count) as usize;
                BufferView {
                    name,
                    elem_size: b.elem_size,
                    count: b.count,
                    // SAFETY: `data` holds at least `len` initialised bytes.
                    bytes: unsafe { std::slice::from_raw_parts(b.data.as_ptr() as *const u8, len) },
                }
            })
            .collect();
        views.sort_by(|a, b| a.name.cmp(b.name));
        f(&views)
    }

    /// Creates buffer `name` with the bytes of a checkpoint, so the stage that asks for it in
    /// its next `begin_frame` finds its state as it was.
    pub fn restore(&self, view: &BufferView<'_>) -> Result<(), String> {
        let expected = u64::from(view.elem_size).checked_mul(view.count);
        if expected != Some(view.bytes.len() as u64) {
            return Err(format!(
                "shared buffer `{}`: {} bytes for {} x {}",
                view.name,
                view.bytes.len(),
                view.count,
                view.elem_size
            ));
        }
        self.get_or_create(view.name, view.elem_size, view.count)?;
        let mut map = self.buffers.lock();
        let b = map
            .get_mut(view.name)
            .ok_or_else(|| format!("shared buffer `{}` vanished", view.name))?;
        // SAFETY: the buffer holds at least `bytes.len()` bytes (checked above at creation).
        let dst = unsafe {
            std::slice::from_raw_parts_mut(b.data.as_mut_ptr() as *mut u8, view.bytes.len())
        };
        dst.copy_from_slice(view.bytes);
        Ok(())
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

    fn record(&self, what: &str, panic: String) {
        let mut f = self.fault.lock();
        if f.is_none() {
            let tile = super::current_tile().map_or_else(String::new, |(i, x, y)| {
                format!(" on tile {i} (pixels {x},{y})")
            });
            *f = Some(format!("engine service `{what}` panicked{tile}: {panic}"));
        }
    }
}

thread_local! {
    /// Set while a service runs under [`guarded`]: the host's panic hook records instead of
    /// printing, so the fault is reported in the render's one error line.
    static IN_SERVICE: Cell<bool> = const { Cell::new(false) };
    static SERVICE_PANIC: RefCell<Option<String>> = const { RefCell::new(None) };
}

fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !IN_SERVICE.with(Cell::get) {
                previous(info);
                return;
            }
            let message = tessera_sdk::prelude::panic_message(info.payload());
            let at = info
                .location()
                .map(|l| format!(" at {}:{}", l.file(), l.line()))
                .unwrap_or_default();
            SERVICE_PANIC.with(|p| *p.borrow_mut() = Some(format!("{message}{at}")));
        }));
    });
}

/// The service and tile named by `TESSERA_TEST_PANIC_SERVICE`, read once.
fn injected_fault() -> Option<&'static (String, Option<u32>)> {
    static FAULT: OnceLock<Option<(String, Option<u32>)>> = OnceLock::new();
    FAULT
        .get_or_init(|| {
            let v = std::env::var("TESSERA_TEST_PANIC_SERVICE").ok()?;
            let (name, tile) = match v.split_once('@') {
                Some((n, t)) => (n.to_string(), t.parse().ok()),
                None => (v, None),
            };
            Some((name, tile))
        })
        .as_ref()
}

/// Runs service `what`, turning a panic into `Err(message at location)`.
fn guarded<T>(what: &str, f: impl FnOnce() -> T) -> Result<T, String> {
    install_panic_hook();
    let outer = IN_SERVICE.with(|g| g.replace(true));
    let result = catch_unwind(AssertUnwindSafe(|| {
        if let Some((name, tile)) = injected_fault() {
            let tile_matches =
                tile.is_none_or(|t| super::current_tile().is_some_and(|(i, _, _)| i == t));
            if name == what && tile_matches {
                panic!("injected fault (TESSERA_TEST_PANIC_SERVICE)");
            }
        }
        f()
    }));
    IN_SERVICE.with(|g| g.set(outer));
    result.map_err(|_| {
        SERVICE_PANIC
            .with(|p| p.borrow_mut().take())
            .unwrap_or_else(|| "unknown panic".to_string())
    })
}

/// # Safety
/// `this` must come from [`HostServices::handle`] of a live `HostServices`.
unsafe fn services<'a>(this: *const c_void) -> &'a HostServices<'a> {
    unsafe { &*(this as *const HostServices<'a>) }
}

extern "C" fn trace(this: *const c_void, rays: &RayPack, hits: &mut HitPack, mask: u32) {
    // SAFETY: the host passes its own pointer.
    let s = unsafe { services(this) };
    if let Err(e) = guarded("trace", || s.engine.trace_pack(rays, hits, mask)) {
        *hits = HitPack::default();
        s.record("trace", e);
    }
}

extern "C" fn occluded(this: *const c_void, rays: &RayPack, t_max: &[f32; 4], mask: u32) -> u32 {
    // SAFETY: as above.
    let s = unsafe { services(this) };
    guarded("occluded", || s.engine.occluded_pack(rays, t_max, mask)).unwrap_or_else(|e| {
        s.record("occluded", e);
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
    if let Err(e) = guarded("shade", || {
        s.engine.shade_pack(query, rays, hits, out, mask)
    }) {
        out.has_sample &= !mask;
        s.record("shade", e);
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
    match guarded("surface", || {
        s.engine.surface_info(rays, hits, lane as usize)
    }) {
        Ok(Some(info)) => {
            *out = info;
            true
        }
        Ok(None) => false,
        Err(e) => {
            s.record("surface", e);
            false
        }
    }
}

extern "C" fn background(this: *const c_void, direction: &Vec3f) -> Vec3f {
    // SAFETY: as above.
    let s = unsafe { services(this) };
    guarded("background", || {
        s.engine.background((*direction).into()).into()
    })
    .unwrap_or_else(|e| {
        s.record("background", e);
        Vec3f::default()
    })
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
