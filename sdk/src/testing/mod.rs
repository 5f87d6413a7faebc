//! Provides what a plugin's unit tests need to run a stage without the host: a fake engine
//! ([`FakeEngine`]) whose scene is a few Rust closures, a frame builder ([`FrameBuilder`]), a
//! framebuffer ([`TestFramebuffer`]) and [`run_frame`], which runs a [`TileStage`] over every
//! tile of a frame the way the host does and returns the samples per pixel.
//!
//! Enabled by the sdk's cargo feature `testing`; depend on it for tests only:
//!
//! ```toml
//! [dev-dependencies]
//! tessera-sdk = { path = "../tessera/sdk", features = ["testing"] }
//! ```
//!
//! A Shade stage that makes hits white, over a floor at y = 0 seen from height 1, looking at
//! the horizon:
//!
//! ```
//! use tessera_sdk::prelude::*;
//! use tessera_sdk::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};
//!
//! struct White;
//! impl TileStage for White {
//!     fn process_tile(&self, _ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
//!         for pack in 0..PACKS_PER_TILE {
//!             let live = tile.rays[pack].live_mask() & tile.hits[pack].valid;
//!             tile.samples[pack] = SamplePack::default();
//!             for lane in (0..LANES).filter(|l| live & (1 << l) != 0) {
//!                 tile.samples[pack].set(lane, Vec3::ONE);
//!             }
//!         }
//!         Ok(())
//!     }
//! }
//!
//! let engine = FakeEngine::new()
//!     .hit(|o, d| (o.y > 0.0 && d.y < 0.0).then(|| -o.y / d.y))
//!     .normal(|_, _| Vec3::Y);
//! let framebuffer = TestFramebuffer::new(40, 30);
//! let ctx = FrameBuilder::new(40, 30)
//!     .look_at(Vec3::new(0.0, 1.0, 0.0), Vec3::new(0.0, 1.0, -1.0), 60.0)
//!     .context(&engine, &framebuffer);
//! let samples = run_frame(&mut White, StageKind::Shade, &ctx).unwrap();
//! assert_eq!(samples.sample(20, 29), Some(Vec3::ONE)); // the bottom row sees the floor
//! assert_eq!(samples.sample(20, 0), None); // the top row sees the sky
//! ```

use std::collections::HashMap;
use std::ffi::c_void;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Mutex;

use abi_stable::prefix_type::WithMetadata;
use abi_stable::std_types::{RErr, ROk, RResult, RStr};

use crate::abi::{EngineServices, EngineServices_Ref};
use crate::prelude::*;

/// One lane the fake engine's `shade` is asked for: what a [`FakeEngine::shade`] closure sees.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ShadeLane {
    /// Linear pixel index `y * width + x` of the lane (from the [`ShadeQuery`]).
    pub pixel: u32,
    /// Frames completed (from the [`ShadeQuery`]).
    pub frame: u32,
    /// The frame's light (from the [`ShadeQuery`]).
    pub light: u32,
    /// Ray origin.
    pub origin: Vec3,
    /// Ray direction (not normalised).
    pub direction: Vec3,
    /// The surface at the lane's hit, `None` for a miss.
    pub surface: Option<SurfaceInfo>,
}

type HitFn = dyn Fn(Vec3, Vec3) -> Option<f32> + Send + Sync;
type NormalFn = dyn Fn(Vec3, Vec3) -> Vec3 + Send + Sync;
type BackgroundFn = dyn Fn(Vec3) -> Vec3 + Send + Sync;
type ShadeFn = dyn Fn(&ShadeLane) -> Vec3 + Send + Sync;

/// One shared buffer: 16-byte chunks so the allocation is 16-byte aligned, as the host's are.
#[derive(Clone, Copy)]
#[repr(C, align(16))]
struct Chunk([u8; 16]);

struct Buffer {
    memory: Vec<Chunk>,
    elem_size: u32,
    count: u64,
}

/// What the vtable's `this` points to; boxed so a [`FakeEngine`] can move after handing out
/// handles.
struct Scene {
    hit: Box<HitFn>,
    normal: Box<NormalFn>,
    albedo: Vec3,
    background: Box<BackgroundFn>,
    shade: Option<Box<ShadeFn>>,
    buffers: Mutex<HashMap<String, Buffer>>,
    in_tiles: AtomicBool,
}

impl Scene {
    /// The closest hit of one ray: `None` for a zero direction (a NULL ray) and for a distance
    /// that is not a positive finite number.
    fn closest(&self, origin: Vec3, direction: Vec3) -> Option<f32> {
        if direction == Vec3::ZERO {
            return None;
        }
        (self.hit)(origin, direction).filter(|t| t.is_finite() && *t > 0.0)
    }

    fn surface(&self, origin: Vec3, direction: Vec3, t: f32) -> SurfaceInfo {
        let position = origin + direction * t;
        let n = (self.normal)(position, direction).normalize_or(-direction.normalize());
        let n = if n.dot(direction) > 0.0 { -n } else { n };
        SurfaceInfo {
            position: position.into(),
            normal: n.into(),
            geometric_normal: n.into(),
            albedo: self.albedo.into(),
            material: 0,
            prim: 0,
        }
    }
}

/// A fake engine for unit tests: a scene given as closures behind a real [`EngineServices`]
/// vtable, and real shared buffers.
///
/// - `trace` gives each lane in the mask the distance [`FakeEngine::hit`] returns (prim 0,
///   barycentrics 0); `occluded` blocks a lane whose hit is closer than its `t_max`;
/// - `surface` is the hit point with the normal of [`FakeEngine::normal`] (turned to face the
///   ray; shading and geometric normal are the same) and the albedo of [`FakeEngine::albedo`];
/// - `background` is [`FakeEngine::background`];
/// - `shade` sets a sample for every lane in the mask: [`FakeEngine::shade`]'s colour, by
///   default the albedo for a hit and the background for a miss;
/// - `shared_buffer` allocates zeroed, 16-byte aligned buffers that live as long as the engine
///   (one render epoch) and refuses requests while [`run_frame`] is in `process_tile`.
///
/// Every call treats a zero direction as a miss without calling the closures, as the host does.
/// The default scene is empty: every ray misses, the background is black.
pub struct FakeEngine {
    scene: Box<Scene>,
}

impl Default for FakeEngine {
    fn default() -> Self {
        Self::new()
    }
}

impl FakeEngine {
    /// An empty scene: every ray misses, black background, albedo 0.5.
    #[must_use]
    pub fn new() -> Self {
        FakeEngine {
            scene: Box::new(Scene {
                hit: Box::new(|_, _| None),
                normal: Box::new(|_, d| -d),
                albedo: Vec3::splat(0.5),
                background: Box::new(|_| Vec3::ZERO),
                shade: None,
                buffers: Mutex::new(HashMap::new()),
                in_tiles: AtomicBool::new(false),
            }),
        }
    }

    /// The scene's geometry: `hit(origin, direction)` is the ray parameter of the closest hit
    /// (in units of the direction's length), `None` for a miss. Distances that are not positive
    /// and finite count as misses.
    #[must_use]
    pub fn hit(mut self, hit: impl Fn(Vec3, Vec3) -> Option<f32> + Send + Sync + 'static) -> Self {
        self.scene.hit = Box::new(hit);
        self
    }

    /// The surface normal at a hit: `normal(position, direction)`; it is normalised and turned
    /// to face the incoming ray. Without it the normal faces straight back along the ray.
    #[must_use]
    pub fn normal(mut self, normal: impl Fn(Vec3, Vec3) -> Vec3 + Send + Sync + 'static) -> Self {
        self.scene.normal = Box::new(normal);
        self
    }

    /// The albedo of every surface (linear RGB).
    #[must_use]
    pub fn albedo(mut self, albedo: Vec3) -> Self {
        self.scene.albedo = albedo;
        self
    }

    /// The radiance from infinitely far along a direction.
    #[must_use]
    pub fn background(mut self, background: impl Fn(Vec3) -> Vec3 + Send + Sync + 'static) -> Self {
        self.scene.background = Box::new(background);
        self
    }

    /// The colour the engine's `shade` gives one lane (instead of albedo or background).
    #[must_use]
    pub fn shade(mut self, shade: impl Fn(&ShadeLane) -> Vec3 + Send + Sync + 'static) -> Self {
        self.scene.shade = Some(Box::new(shade));
        self
    }

    /// The handle a [`FrameContext`] carries; valid as long as this engine lives (moving the
    /// engine does not invalidate it). [`FrameBuilder::context`] ties the two lifetimes
    /// together; a bare handle must not outlive the engine.
    #[must_use]
    pub fn handle(&self) -> EngineHandle {
        EngineHandle {
            this: &*self.scene as *const Scene as *const c_void,
            vtable: VTABLE,
        }
    }

    /// The shared buffer called `name` as elements of `T`, created zeroed with `count`
    /// elements of `size_of::<T>()` bytes if no stage has made it yet, to set up a state
    /// between frames (or read one after a frame). It borrows the engine mutably, so no frame
    /// context, and hence no stage's view of the buffer, is alive meanwhile.
    ///
    /// # Panics
    /// If the buffer exists with another element size or count, or `T` is aligned to more
    /// than 16 bytes.
    pub fn shared_mut<T: crate::shared::AnyBits>(&mut self, name: &str, count: usize) -> &mut [T] {
        let size = std::mem::size_of::<T>();
        assert!(
            std::mem::align_of::<T>() <= 16,
            "element alignment above 16"
        );
        let buffers = self
            .scene
            .buffers
            .get_mut()
            .unwrap_or_else(|e| e.into_inner());
        let len = (size * count) as u64;
        let buffer = buffers.entry(name.to_string()).or_insert_with(|| Buffer {
            memory: vec![Chunk([0; 16]); len.div_ceil(16) as usize],
            elem_size: size as u32,
            count: count as u64,
        });
        assert_eq!(
            (buffer.elem_size as usize, buffer.count as usize),
            (size, count),
            "shared buffer `{name}` has another shape"
        );
        let chunks: &mut [Chunk] = &mut buffer.memory;
        chunks_as_mut::<T>(chunks, count)
    }

    /// The shared buffer called `name`, if a stage created it, as its bytes (zeroed at creation).
    #[must_use]
    pub fn shared_bytes(&self, name: &str) -> Option<Vec<u8>> {
        let buffers = self.scene.buffers.lock().unwrap_or_else(|e| e.into_inner());
        buffers.get(name).map(|b| {
            let len = b.elem_size as usize * b.count as usize;
            b.memory.iter().flat_map(|c| c.0).take(len).collect()
        })
    }
}

/// `count` elements of `T` at the start of `chunks`.
fn chunks_as_mut<T: crate::shared::AnyBits>(chunks: &mut [Chunk], count: usize) -> &mut [T] {
    assert!(count * std::mem::size_of::<T>() <= std::mem::size_of_val(chunks));
    if count == 0 {
        return &mut [];
    }
    // SAFETY: the chunks are 16-byte aligned (>= align_of::<T>(), asserted by the caller),
    // hold at least `count` elements' bytes (asserted above), are borrowed exclusively for the
    // result's lifetime, and `T: AnyBits` is valid for every bit pattern.
    unsafe { std::slice::from_raw_parts_mut(chunks.as_mut_ptr() as *mut T, count) }
}

fn scene<'a>(this: *const c_void) -> &'a Scene {
    // SAFETY: `this` comes from `FakeEngine::handle`, whose scene outlives the contexts built
    // from it (`TestContext` borrows the engine).
    unsafe { &*(this as *const Scene) }
}

pub(super) fn lanes(mask: u32) -> impl Iterator<Item = usize> {
    (0..LANES).filter(move |l| mask & (1 << l) != 0)
}

extern "C" fn fake_trace(this: *const c_void, rays: &RayPack, hits: &mut HitPack, mask: u32) {
    let scene = scene(this);
    *hits = HitPack::default();
    for lane in lanes(mask) {
        if let Some(t) = scene.closest(rays.origin(lane), rays.direction(lane)) {
            hits.t[lane] = t;
            hits.prim[lane] = 0;
            hits.valid |= 1 << lane;
        }
    }
}

extern "C" fn fake_occluded(
    this: *const c_void,
    rays: &RayPack,
    t_max: &[f32; 4],
    mask: u32,
) -> u32 {
    let scene = scene(this);
    lanes(mask)
        .filter(|&l| {
            scene
                .closest(rays.origin(l), rays.direction(l))
                .is_some_and(|t| t < t_max[l])
        })
        .fold(0, |m, l| m | 1 << l)
}

extern "C" fn fake_shade(
    this: *const c_void,
    query: &ShadeQuery,
    rays: &RayPack,
    hits: &HitPack,
    out: &mut SamplePack,
    mask: u32,
) {
    let scene = scene(this);
    for lane in lanes(mask) {
        let (origin, direction) = (rays.origin(lane), rays.direction(lane));
        if direction == Vec3::ZERO {
            continue;
        }
        let surface =
            (hits.valid & (1 << lane) != 0).then(|| scene.surface(origin, direction, hits.t[lane]));
        let rgb = match &scene.shade {
            Some(shade) => shade(&ShadeLane {
                pixel: query.pixel[lane],
                frame: query.frame,
                light: query.light,
                origin,
                direction,
                surface,
            }),
            None => match surface {
                Some(s) => s.albedo.into(),
                None => (scene.background)(direction),
            },
        };
        out.set(lane, rgb);
    }
}

extern "C" fn fake_surface(
    this: *const c_void,
    rays: &RayPack,
    hits: &HitPack,
    lane: u32,
    out: &mut SurfaceInfo,
) -> bool {
    let lane = lane as usize;
    if lane >= LANES || hits.valid & (1 << lane) == 0 || rays.direction(lane) == Vec3::ZERO {
        return false;
    }
    let direction = rays.direction(lane);
    *out = scene(this).surface(rays.origin(lane), direction, hits.t[lane]);
    true
}

extern "C" fn fake_background(this: *const c_void, direction: &Vec3f) -> Vec3f {
    let direction = Vec3::from(*direction);
    if direction == Vec3::ZERO {
        return Vec3f::default();
    }
    (scene(this).background)(direction).into()
}

extern "C" fn fake_shared_buffer(
    this: *const c_void,
    name: RStr<'_>,
    elem_size: u32,
    count: u64,
) -> RResult<SharedBuffer, PluginError> {
    let scene = scene(this);
    if scene.in_tiles.load(Ordering::SeqCst) {
        return RErr(PluginError::failed(format!(
            "shared buffer `{name}` requested in process_tile; request it in begin_frame"
        )));
    }
    let mut buffers = scene.buffers.lock().unwrap_or_else(|e| e.into_inner());
    let len = u64::from(elem_size) * count;
    let buffer = buffers.entry(name.to_string()).or_insert_with(|| Buffer {
        memory: vec![Chunk([0; 16]); len.div_ceil(16) as usize],
        elem_size,
        count,
    });
    if (buffer.elem_size, buffer.count) != (elem_size, count) {
        return RErr(PluginError::failed(format!(
            "shared buffer `{name}` exists with {} elements of {} bytes, asked for {count} of \
             {elem_size}",
            buffer.count, buffer.elem_size
        )));
    }
    ROk(SharedBuffer {
        ptr: buffer.memory.as_mut_ptr() as *mut u8,
        len,
        elem_size,
    })
}

const VTABLE: EngineServices_Ref = {
    const S: &WithMetadata<EngineServices> = &WithMetadata::new(EngineServices {
        trace: fake_trace,
        occluded: fake_occluded,
        shade: fake_shade,
        surface: fake_surface,
        background: fake_background,
        shared_buffer: fake_shared_buffer,
    });
    EngineServices_Ref(S.static_as_prefix())
};

mod frame;

pub use frame::{run_frame, FrameBuilder, FrameSamples, PixelResult, TestContext, TestFramebuffer};

#[cfg(test)]
mod tests;
