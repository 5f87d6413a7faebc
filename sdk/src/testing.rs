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
use std::marker::PhantomData;
use std::ops::Deref;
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

fn scene<'a>(this: *const c_void) -> &'a Scene {
    // SAFETY: `this` comes from `FakeEngine::handle`, whose scene outlives the contexts built
    // from it (`TestContext` borrows the engine).
    unsafe { &*(this as *const Scene) }
}

fn lanes(mask: u32) -> impl Iterator<Item = usize> {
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

/// A framebuffer for tests: per-pixel running mean colour and sample count S(P), all zero at
/// first; [`TestFramebuffer::merge`] adds a frame's samples as the host does.
#[derive(Clone, Debug, PartialEq)]
pub struct TestFramebuffer {
    width: u32,
    height: u32,
    color: Vec<[f32; 4]>,
    samples: Vec<u32>,
}

impl TestFramebuffer {
    /// A black framebuffer of `width` x `height` pixels without samples.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        let pixels = width as usize * height as usize;
        TestFramebuffer {
            width,
            height,
            color: vec![[0.0, 0.0, 0.0, 1.0]; pixels],
            samples: vec![0; pixels],
        }
    }

    /// Sets pixel (x, y) to colour `rgb` with `samples` samples.
    ///
    /// # Panics
    /// If (x, y) lies outside the image.
    pub fn set(&mut self, x: u32, y: u32, rgb: Vec3, samples: u32) {
        let i = self.index(x, y);
        self.color[i] = [rgb.x, rgb.y, rgb.z, 1.0];
        self.samples[i] = samples;
    }

    /// Running mean colour of pixel (x, y).
    ///
    /// # Panics
    /// If (x, y) lies outside the image.
    #[must_use]
    pub fn color(&self, x: u32, y: u32) -> Vec3 {
        let [r, g, b, _] = self.color[self.index(x, y)];
        Vec3::new(r, g, b)
    }

    /// Sample count S(P) of pixel (x, y).
    ///
    /// # Panics
    /// If (x, y) lies outside the image.
    #[must_use]
    pub fn samples(&self, x: u32, y: u32) -> u32 {
        self.samples[self.index(x, y)]
    }

    /// Merges a frame's samples into the running means; like the host, skips non-finite ones.
    ///
    /// # Panics
    /// If the frame's size differs from the framebuffer's.
    pub fn merge(&mut self, frame: &FrameSamples) {
        assert_eq!(
            (frame.width, frame.height),
            (self.width, self.height),
            "frame size"
        );
        for (i, pixel) in frame.pixels.iter().enumerate() {
            let Some(s) = pixel.sample.filter(|s| s.is_finite()) else {
                continue;
            };
            let n = self.samples[i] + 1;
            let c = &mut self.color[i];
            for (channel, v) in c.iter_mut().zip(s.to_array()) {
                *channel += (v - *channel) / n as f32;
            }
            self.samples[i] = n;
        }
    }

    /// A view for a [`FrameContext`]; valid while the framebuffer lives unchanged.
    #[must_use]
    pub fn view(&self) -> FramebufferView {
        FramebufferView {
            color: self.color.as_ptr(),
            samples: self.samples.as_ptr(),
            width: self.width,
            height: self.height,
        }
    }

    fn index(&self, x: u32, y: u32) -> usize {
        assert!(x < self.width && y < self.height, "pixel outside the image");
        (y * self.width + x) as usize
    }
}

/// Builds the [`FrameInfo`] of a test frame: its size, frame number, seed, light, epoch and
/// camera.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameBuilder(FrameInfo);

impl FrameBuilder {
    /// Frame 0 of a `width` x `height` image, seed 0, epoch 0, headlight only, a camera at the
    /// origin looking down -z with a vertical field of view of 45 degrees.
    ///
    /// # Panics
    /// If `width` or `height` is 0.
    #[must_use]
    pub fn new(width: u32, height: u32) -> Self {
        assert!(width > 0 && height > 0, "empty image");
        FrameBuilder(FrameInfo {
            frame: 0,
            epoch: 0,
            seed: 0,
            width,
            height,
            tiles_x: width.div_ceil(TILE_SIZE),
            tiles_y: height.div_ceil(TILE_SIZE),
            light_count: 0,
            light: HEADLIGHT,
            camera: CameraInfo::default(),
        })
        .look_at(Vec3::ZERO, Vec3::NEG_Z, 45.0)
    }

    /// Frames completed before this one.
    #[must_use]
    pub fn frame(mut self, frame: u32) -> Self {
        self.0.frame = frame;
        self
    }

    /// The render's seed.
    #[must_use]
    pub fn seed(mut self, seed: u64) -> Self {
        self.0.seed = seed;
        self
    }

    /// The render epoch.
    #[must_use]
    pub fn epoch(mut self, epoch: u32) -> Self {
        self.0.epoch = epoch;
        self
    }

    /// `light_count` scene lights, of which `light` (an index, or [`HEADLIGHT`]) lights the
    /// frame.
    #[must_use]
    pub fn lights(mut self, light_count: u32, light: u32) -> Self {
        (self.0.light_count, self.0.light) = (light_count, light);
        self
    }

    /// The camera, as given.
    #[must_use]
    pub fn camera(mut self, camera: CameraInfo) -> Self {
        self.0.camera = camera;
        self
    }

    /// A pinhole camera at `position` looking at `target`, +y up (-z up when looking straight
    /// up or down), with a vertical field of view of `vfov_degrees`; square pixels.
    #[must_use]
    pub fn look_at(mut self, position: Vec3, target: Vec3, vfov_degrees: f32) -> Self {
        let (width, height) = (self.0.width as f32, self.0.height as f32);
        let forward = (target - position).normalize();
        let up_hint = if forward.cross(Vec3::Y).length() < 1e-6 {
            Vec3::NEG_Z
        } else {
            Vec3::Y
        };
        let right = forward.cross(up_hint).normalize();
        let up = right.cross(forward);
        let half_h = (vfov_degrees.to_radians() / 2.0).tan();
        let half_w = half_h * width / height;
        let corner = forward + up * half_h - right * half_w;
        self.0.camera = CameraInfo {
            position: position.into(),
            top_left: (position + corner).into(),
            step_x: (right * (2.0 * half_w / width)).into(),
            step_y: (up * (-2.0 * half_h / height)).into(),
        };
        self
    }

    /// The frame's facts.
    #[must_use]
    pub fn info(&self) -> FrameInfo {
        self.0
    }

    /// The context of this frame with `engine`'s services and a view of `framebuffer`.
    ///
    /// # Panics
    /// If the framebuffer's size differs from the frame's.
    #[must_use]
    pub fn context<'a>(
        &self,
        engine: &'a FakeEngine,
        framebuffer: &'a TestFramebuffer,
    ) -> TestContext<'a> {
        assert_eq!(
            (framebuffer.width, framebuffer.height),
            (self.0.width, self.0.height),
            "framebuffer size"
        );
        TestContext {
            ctx: FrameContext {
                info: self.0,
                framebuffer: framebuffer.view(),
                engine: engine.handle(),
            },
            fake: engine,
            _framebuffer: PhantomData,
        }
    }
}

/// A [`FrameContext`] that borrows the engine and framebuffer it points into; it dereferences
/// to the [`FrameContext`], so `stage.process_tile(&ctx, &mut tile)` works.
pub struct TestContext<'a> {
    ctx: FrameContext,
    fake: &'a FakeEngine,
    _framebuffer: PhantomData<&'a TestFramebuffer>,
}

impl Deref for TestContext<'_> {
    type Target = FrameContext;
    fn deref(&self) -> &FrameContext {
        &self.ctx
    }
}

impl TestContext<'_> {
    /// The empty tile `index` of this frame (row-major), with its position and size set.
    ///
    /// # Panics
    /// If the frame has no tile `index`.
    #[must_use]
    pub fn tile(&self, index: u32) -> Box<Tile> {
        let info = &self.ctx.info;
        assert!(index < info.tiles_x * info.tiles_y, "no tile {index}");
        let mut tile = Tile::empty();
        tile.index = index;
        tile.x0 = index % info.tiles_x * TILE_SIZE;
        tile.y0 = index / info.tiles_x * TILE_SIZE;
        tile.width = (info.width - tile.x0).min(TILE_SIZE);
        tile.height = (info.height - tile.y0).min(TILE_SIZE);
        tile
    }

    /// Fills `tile` as the stock RayGeneration does: the jittered primary ray of every in-image
    /// lane ([`FrameInfo::jittered_primary_ray`]), NULL rays elsewhere.
    pub fn primary_rays(&self, tile: &mut Tile) {
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            for lane in 0..LANES {
                if inside & (1 << lane) == 0 {
                    tile.rays[pack].set_null(lane);
                } else {
                    let (x, y) = tile.pixel(pack, lane);
                    let (origin, direction) = self.ctx.info.jittered_primary_ray(x, y);
                    tile.rays[pack].set(lane, origin, direction);
                }
            }
        }
    }

    /// Traces every in-image lane of `tile` through the engine, as the stock Trace does.
    pub fn trace(&self, tile: &mut Tile) {
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            self.ctx
                .engine
                .trace(&tile.rays[pack], &mut tile.hits[pack], inside);
        }
    }

    /// Shades every in-image lane of `tile` through the engine, as the stock Shade does.
    pub fn shade(&self, tile: &mut Tile) {
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            let query = self.ctx.shade_query(tile, pack);
            let mut out = SamplePack::default();
            self.ctx
                .engine
                .shade(&query, &tile.rays[pack], &tile.hits[pack], &mut out, inside);
            tile.samples[pack] = out;
        }
    }
}

/// What one pixel's lane held after a frame: its ray, its hit and its sample.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PixelResult {
    /// Ray origin (zero for a NULL ray).
    pub origin: Vec3,
    /// Ray direction (zero for a NULL ray).
    pub direction: Vec3,
    /// Ray parameter of the hit, `None` for a miss.
    pub t: Option<f32>,
    /// The sample, `None` when the lane carried none.
    pub sample: Option<Vec3>,
}

/// The result of [`run_frame`]: one [`PixelResult`] per pixel, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameSamples {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// The pixels, row-major.
    pub pixels: Vec<PixelResult>,
}

impl FrameSamples {
    /// Pixel (x, y).
    ///
    /// # Panics
    /// If (x, y) lies outside the image.
    #[must_use]
    pub fn pixel(&self, x: u32, y: u32) -> &PixelResult {
        assert!(x < self.width && y < self.height, "pixel outside the image");
        &self.pixels[(y * self.width + x) as usize]
    }

    /// The sample of pixel (x, y), `None` when it got none.
    ///
    /// # Panics
    /// If (x, y) lies outside the image.
    #[must_use]
    pub fn sample(&self, x: u32, y: u32) -> Option<Vec3> {
        self.pixel(x, y).sample
    }

    /// Number of pixels with a sample.
    #[must_use]
    pub fn count(&self) -> usize {
        self.pixels.iter().filter(|p| p.sample.is_some()).count()
    }

    /// Mean of the samples, `None` when there are none.
    #[must_use]
    pub fn mean(&self) -> Option<Vec3> {
        let n = self.count();
        let sum: Vec3 = self.pixels.iter().filter_map(|p| p.sample).sum();
        (n > 0).then(|| sum / n as f32)
    }
}

/// Runs `stage` over one frame as the host does: `begin_frame`, then `process_tile` for every
/// tile in row-major order, then `end_frame`; returns every pixel's ray, hit and sample.
///
/// `kind` says which slot of the chain `stage` fills; the fake engine stands in for the other
/// two, as the stock plugins would: before a Trace or Shade, [`TestContext::primary_rays`];
/// before a Shade, [`TestContext::trace`]; after a RayGeneration or Trace,
/// [`TestContext::trace`] (RayGeneration only) and [`TestContext::shade`]. Every tile starts
/// reset (NULL rays, no hits, no samples). Shared buffers requested during `process_tile` are
/// refused, as by the host. The first error of the stage is returned.
pub fn run_frame<S: TileStage>(
    stage: &mut S,
    kind: StageKind,
    ctx: &TestContext<'_>,
) -> Result<FrameSamples, PluginError> {
    let info = ctx.info;
    let mut result = FrameSamples {
        width: info.width,
        height: info.height,
        pixels: vec![PixelResult::default(); info.width as usize * info.height as usize],
    };
    stage.begin_frame(ctx)?;
    for index in 0..info.tiles_x * info.tiles_y {
        let mut tile = ctx.tile(index);
        if kind != StageKind::RayGeneration {
            ctx.primary_rays(&mut tile);
        }
        if kind == StageKind::Shade {
            ctx.trace(&mut tile);
        }
        ctx.fake.scene.in_tiles.store(true, Ordering::SeqCst);
        let processed = stage.process_tile(ctx, &mut tile);
        ctx.fake.scene.in_tiles.store(false, Ordering::SeqCst);
        processed?;
        if kind == StageKind::RayGeneration {
            ctx.trace(&mut tile);
        }
        if kind != StageKind::Shade {
            ctx.shade(&mut tile);
        }
        for pack in 0..PACKS_PER_TILE {
            let (rays, hits, samples) = (&tile.rays[pack], &tile.hits[pack], &tile.samples[pack]);
            for lane in lanes(tile.inside_mask(pack)) {
                let (x, y) = tile.pixel(pack, lane);
                result.pixels[(y * info.width + x) as usize] = PixelResult {
                    origin: rays.origin(lane),
                    direction: rays.direction(lane),
                    t: (hits.valid & (1 << lane) != 0).then_some(hits.t[lane]),
                    sample: (samples.has_sample & (1 << lane) != 0).then(|| samples.get(lane)),
                };
            }
        }
    }
    stage.end_frame(ctx)?;
    Ok(result)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A floor at y = 0 facing up.
    fn floor() -> FakeEngine {
        FakeEngine::new()
            .hit(|o, d| (o.y > 0.0 && d.y < 0.0).then(|| -o.y / d.y))
            .normal(|_, _| Vec3::Y)
    }

    /// A Shade that writes the pixel coordinates and the frame as the sample of every lane.
    struct Coordinates;

    impl TileStage for Coordinates {
        fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
            for pack in 0..PACKS_PER_TILE {
                let mut out = SamplePack::default();
                for lane in lanes(tile.inside_mask(pack)) {
                    let (x, y) = tile.pixel(pack, lane);
                    out.set(lane, Vec3::new(x as f32, y as f32, ctx.info.frame as f32));
                }
                tile.samples[pack] = out;
            }
            Ok(())
        }
    }

    #[test]
    fn a_stage_gets_back_the_samples_it_writes_for_every_pixel() {
        let engine = FakeEngine::new();
        // 70 x 40: three columns and two rows of tiles, the last ones partly outside.
        let framebuffer = TestFramebuffer::new(70, 40);
        let ctx = FrameBuilder::new(70, 40)
            .frame(7)
            .context(&engine, &framebuffer);
        assert_eq!((ctx.info.tiles_x, ctx.info.tiles_y), (3, 2));
        let frame = run_frame(&mut Coordinates, StageKind::Shade, &ctx).unwrap();
        assert_eq!(frame.count(), 70 * 40);
        for y in 0..40 {
            for x in 0..70 {
                let expected = Vec3::new(x as f32, y as f32, 7.0);
                assert_eq!(frame.sample(x, y), Some(expected), "pixel ({x}, {y})");
            }
        }
    }

    #[test]
    fn merged_frames_are_running_means_the_next_context_sees() {
        struct Frame;
        impl TileStage for Frame {
            fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
                // Reads its own pixel's running mean and count, as a stage may.
                let (x, y) = tile.pixel(0, 0);
                let seen = ctx.framebuffer.samples(x, y);
                assert_eq!(seen, ctx.info.frame, "S(P) before frame {}", ctx.info.frame);
                for pack in 0..PACKS_PER_TILE {
                    let mut out = SamplePack::default();
                    for lane in lanes(tile.inside_mask(pack)) {
                        out.set(lane, Vec3::splat(ctx.info.frame as f32));
                    }
                    tile.samples[pack] = out;
                }
                Ok(())
            }
        }
        let engine = FakeEngine::new();
        let mut framebuffer = TestFramebuffer::new(8, 8);
        for f in 0..4 {
            let ctx = FrameBuilder::new(8, 8)
                .frame(f)
                .context(&engine, &framebuffer);
            let frame = run_frame(&mut Frame, StageKind::Shade, &ctx).unwrap();
            framebuffer.merge(&frame);
        }
        // Mean of 0, 1, 2, 3.
        assert_eq!(framebuffer.color(5, 3), Vec3::splat(1.5));
        assert_eq!(framebuffer.samples(5, 3), 4);
    }

    /// A Shade that requests a shared buffer of one u32 per pixel in `begin_frame`, checks it
    /// still holds last frame's values, and adds 1 to each of its tile's pixels.
    struct Counter {
        buffer: Option<SharedBuffer>,
    }

    impl TileStage for Counter {
        fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
            let pixels = u64::from(ctx.info.width * ctx.info.height);
            let buffer = ctx.engine.shared_buffer("count", 4, pixels)?;
            assert_eq!(buffer.ptr as usize % 16, 0, "16-byte aligned");
            assert_eq!(buffer.len, 4 * pixels);
            self.buffer = Some(buffer);
            Ok(())
        }

        fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
            let buffer = self.buffer.as_ref().expect("begin_frame ran");
            for pack in 0..PACKS_PER_TILE {
                let mut out = SamplePack::default();
                for lane in lanes(tile.inside_mask(pack)) {
                    let (x, y) = tile.pixel(pack, lane);
                    let i = (y * ctx.info.width + x) as usize;
                    // SAFETY: u32 is valid for any bits; each pixel belongs to this tile only.
                    let n = unsafe { buffer.as_slice::<u32>()[i] };
                    unsafe { buffer.write::<u32>(i, n + 1) };
                    out.set(lane, Vec3::splat(n as f32));
                }
                tile.samples[pack] = out;
            }
            Ok(())
        }
    }

    #[test]
    fn shared_buffers_start_zeroed_and_persist_across_frames() {
        let engine = FakeEngine::new();
        let framebuffer = TestFramebuffer::new(40, 33);
        let mut stage = Counter { buffer: None };
        for f in 0..3 {
            let ctx = FrameBuilder::new(40, 33)
                .frame(f)
                .context(&engine, &framebuffer);
            let frame = run_frame(&mut stage, StageKind::Shade, &ctx).unwrap();
            // The value read before this frame's increment: 0 on the first frame.
            assert!(frame
                .pixels
                .iter()
                .all(|p| p.sample == Some(Vec3::splat(f as f32))));
        }
        let bytes = engine.shared_bytes("count").expect("the buffer exists");
        assert_eq!(bytes.len(), 40 * 33 * 4);
        assert!(bytes
            .chunks(4)
            .all(|b| u32::from_ne_bytes(b.try_into().unwrap()) == 3));

        // Another shape under the same name is refused.
        let ctx = FrameBuilder::new(40, 33).context(&engine, &framebuffer);
        assert!(ctx.engine.shared_buffer("count", 8, 1).is_err());
        assert!(ctx.engine.shared_buffer("other", 8, 3).is_ok());
    }

    #[test]
    fn shared_buffers_are_refused_in_process_tile() {
        struct Greedy;
        impl TileStage for Greedy {
            fn process_tile(&self, ctx: &FrameContext, _: &mut Tile) -> Result<(), PluginError> {
                ctx.engine.shared_buffer("late", 4, 1).map(|_| ())
            }
        }
        let engine = FakeEngine::new();
        let framebuffer = TestFramebuffer::new(4, 4);
        let ctx = FrameBuilder::new(4, 4).context(&engine, &framebuffer);
        let err = run_frame(&mut Greedy, StageKind::Shade, &ctx).unwrap_err();
        assert!(err.to_string().contains("process_tile"), "{err}");
        // Outside process_tile the same request succeeds.
        assert!(ctx.engine.shared_buffer("late", 4, 1).is_ok());
    }

    /// A Shade that records, as its sample, the hit distance, the surface normal's y and
    /// whether a ray straight up from the hit point is blocked by the ceiling at y = 2.
    struct Probe;

    impl TileStage for Probe {
        fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
            for pack in 0..PACKS_PER_TILE {
                let (rays, hits) = (&tile.rays[pack], &tile.hits[pack]);
                let mut out = SamplePack::default();
                for lane in lanes(rays.live_mask() & hits.valid) {
                    let s = ctx
                        .engine
                        .surface(rays, hits, lane)
                        .expect("a hit has a surface");
                    let mut up = RayPack::NULL;
                    let origin = offset_ray_origin(s.position.into(), s.geometric_normal.into());
                    up.set(lane, origin, Vec3::Y);
                    let blocked = ctx.engine.occluded(&up, &[10.0; LANES], 1 << lane);
                    out.set(
                        lane,
                        Vec3::new(hits.t[lane], s.normal.y, f32::from(u8::from(blocked != 0))),
                    );
                }
                tile.samples[pack] = out;
            }
            Ok(())
        }
    }

    #[test]
    fn the_fake_traces_hits_come_back_to_the_stage() {
        // A floor at 0 and a ceiling at 2, seen from (0, 1, 0) looking down at the floor.
        let engine = FakeEngine::new()
            .hit(|o, d| {
                let floor = (o.y > 0.0 && d.y < 0.0).then(|| -o.y / d.y);
                let ceiling = (o.y < 2.0 && d.y > 0.0).then(|| (2.0 - o.y) / d.y);
                floor.or(ceiling)
            })
            .normal(|_, _| Vec3::Y);
        let framebuffer = TestFramebuffer::new(9, 9);
        let ctx = FrameBuilder::new(9, 9)
            .look_at(Vec3::Y, Vec3::ZERO, 10.0)
            .context(&engine, &framebuffer);
        let frame = run_frame(&mut Probe, StageKind::Shade, &ctx).unwrap();
        assert_eq!(frame.count(), 81);
        for p in &frame.pixels {
            let t = p.t.expect("every pixel sees the floor");
            // The hit distance in units of the direction's length: the direction reaches the
            // view plane one unit down, the floor is one unit down.
            assert!((t - 1.0).abs() < 1e-5, "t = {t}");
            assert!((p.origin + p.direction * t).y.abs() < 1e-5);
            // Floor normal up; the ray up from the floor meets the ceiling.
            assert_eq!(p.sample, Some(Vec3::new(t, 1.0, 1.0)));
        }
    }

    #[test]
    fn surface_normals_face_the_ray_and_null_rays_miss() {
        let engine = floor();
        let handle = engine.handle();
        let mut rays = RayPack::NULL;
        rays.set(0, Vec3::new(0.0, 2.0, 0.0), Vec3::new(0.0, -1.0, 0.0));
        rays.set(1, Vec3::new(0.0, 2.0, 0.0), Vec3::new(0.0, 1.0, 0.0));
        // Lane 2 stays NULL.
        let mut hits = HitPack::default();
        handle.trace(&rays, &mut hits, ALL_LANES);
        assert_eq!(hits.valid, 0b0001);
        assert_eq!(hits.t[0], 2.0);
        let s = handle.surface(&rays, &hits, 0).unwrap();
        assert_eq!(Vec3::from(s.position), Vec3::ZERO);
        assert_eq!(Vec3::from(s.normal), Vec3::Y);
        assert!(handle.surface(&rays, &hits, 1).is_none());
        assert!(handle.surface(&rays, &hits, 2).is_none());
        assert_eq!(
            handle.occluded(&rays, &[3.0, 3.0, 3.0, 3.0], ALL_LANES),
            0b0001
        );
        assert_eq!(handle.occluded(&rays, &[1.0, 1.0, 1.0, 1.0], ALL_LANES), 0);

        // From below, the floor's normal is turned to face the ray.
        let below = FakeEngine::new()
            .hit(|o, d| (o.y < 0.0 && d.y > 0.0).then(|| -o.y / d.y))
            .normal(|_, _| Vec3::Y);
        let below = below.handle();
        let mut up = RayPack::NULL;
        up.set(0, Vec3::NEG_Y, Vec3::Y);
        below.trace(&up, &mut hits, 1);
        assert_eq!(
            Vec3::from(below.surface(&up, &hits, 0).unwrap().normal),
            Vec3::NEG_Y
        );
    }

    /// A RayGeneration that makes the stock primary rays in odd columns and NULL rays elsewhere.
    struct OddColumns;

    impl TileStage for OddColumns {
        fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
            for pack in 0..PACKS_PER_TILE {
                let inside = tile.inside_mask(pack);
                for lane in 0..LANES {
                    let (x, y) = tile.pixel(pack, lane);
                    if inside & (1 << lane) != 0 && x % 2 == 1 {
                        let (o, d) = ctx.info.jittered_primary_ray(x, y);
                        tile.rays[pack].set(lane, o, d);
                    } else {
                        tile.rays[pack].set_null(lane);
                    }
                }
            }
            Ok(())
        }
    }

    #[test]
    fn a_raygeneration_is_traced_and_shaded_by_the_fake() {
        let engine = floor()
            .albedo(Vec3::new(0.1, 0.2, 0.3))
            .background(|_| Vec3::ONE);
        let framebuffer = TestFramebuffer::new(16, 16);
        let ctx = FrameBuilder::new(16, 16)
            .look_at(Vec3::Y, Vec3::new(0.0, 1.0, -1.0), 90.0)
            .seed(5)
            .context(&engine, &framebuffer);
        let frame = run_frame(&mut OddColumns, StageKind::RayGeneration, &ctx).unwrap();
        for y in 0..16 {
            for x in 0..16 {
                let p = frame.pixel(x, y);
                if x % 2 == 0 {
                    assert_eq!(*p, PixelResult::default(), "NULL ray at ({x}, {y})");
                    continue;
                }
                // The horizon splits the image: the lower half sees the floor.
                let expected = if y >= 8 {
                    Vec3::new(0.1, 0.2, 0.3)
                } else {
                    Vec3::ONE
                };
                assert_eq!(p.sample, Some(expected), "({x}, {y})");
                assert_eq!(p.t.is_some(), y >= 8, "({x}, {y})");
                assert_eq!((p.origin, p.direction), ctx.info.jittered_primary_ray(x, y));
            }
        }
    }

    #[test]
    fn look_at_is_the_documented_pinhole() {
        let info = FrameBuilder::new(40, 36)
            .look_at(Vec3::new(0.0, 0.0, 5.0), Vec3::ZERO, 40.0)
            .info();
        let half_h = 20f32.to_radians().tan();
        let half_w = half_h * 40.0 / 36.0;
        let c = info.camera;
        assert_eq!(Vec3::from(c.position), Vec3::new(0.0, 0.0, 5.0));
        assert_eq!(Vec3::from(c.top_left), Vec3::new(-half_w, half_h, 4.0));
        assert_eq!(
            Vec3::from(c.step_x),
            Vec3::new(2.0 * half_w / 40.0, 0.0, 0.0)
        );
        assert_eq!(
            Vec3::from(c.step_y),
            Vec3::new(0.0, -2.0 * half_h / 36.0, 0.0)
        );
        // The centre of the image looks at the target.
        let (_, d) = c.primary_ray(20.0, 18.0);
        assert!(d.normalize().abs_diff_eq(Vec3::NEG_Z, 1e-6), "{d}");
    }
}
