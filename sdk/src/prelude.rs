//! Provides the conveniences a stage plugin is written with: the plain-Rust [`TileStage`] trait,
//! the [`export_stage!`](crate::export_stage) macro's helpers, a manifest builder, typed parameter
//! access, and safe wrappers over the raw ABI types.

use std::cell::RefCell;
use std::panic::{catch_unwind, AssertUnwindSafe};

pub use crate::abi::{
    AovMeaning, AovSpec, CameraInfo, Capabilities, EngineHandle, FrameContext, FrameInfo,
    FramebufferView, HitPack, Manifest, ParamRange, ParamSpec, ParamValue, PixelFilterInfo,
    PluginError, PluginExample, RayPack, SamplePack, ShadeQuery, SharedBuffer, StageKind,
    SurfaceInfo, Tile, Value, Vec3f, ABI_VERSION, ALL_LANES, FILTER_BOX, FILTER_GAUSSIAN,
    FILTER_TENT, HEADLIGHT, LANES, PACKS_PER_SIDE, PACKS_PER_TILE, PACK_SIZE,
    PROJECTION_ORTHOGRAPHIC, PROJECTION_PERSPECTIVE, TILE_SIZE,
};
pub use crate::geometry::offset_ray_origin;
pub use crate::sampler::{sample_1d, sample_2d, stage_dimension, SamplerKind};
pub use crate::shared::{
    mask_copy_written, AnyBits, Buffer, MaskCopy, MaskLayout, PixelBuffer, TileMask, TilePixels,
    TileWords, MASK_WORDS_PER_TILE,
};
pub use crate::value::parse_bool;
pub use glam::{Vec3, Vec3A};

use crate::abi::{Stage, StageBox, Stage_TO};
use crate::shared::{in_scope, Scope, TileRegion};
use abi_stable::{
    sabi_trait::TD_Opaque,
    std_types::{RErr, ROk, RResult, RSlice, RSliceMut, RStr, RString, RVec},
};

/// A stage implementation in plain Rust; [`export_stage!`](crate::export_stage) puts it behind
/// the ABI and catches its panics.
///
/// `begin_frame` / `end_frame` run on one thread; `process_tile` runs on many threads at once for
/// distinct tiles, so it takes `&self`.
pub trait TileStage: Send + Sync + 'static {
    /// Called once per frame before any tile. Shared buffers are requested here.
    fn begin_frame(&mut self, _ctx: &FrameContext) -> Result<(), PluginError> {
        Ok(())
    }
    /// Processes one tile.
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError>;
    /// Called once per frame after every tile.
    fn end_frame(&mut self, _ctx: &FrameContext) -> Result<(), PluginError> {
        Ok(())
    }
    /// Fills AOV number `aov` (the order of [`ManifestBuilder::aov`]) for the pixels of `tile`:
    /// `out[(y * tile.width + x) * channels + c]`. Runs after the last `end_frame` of a render
    /// (see [`crate::abi::Stage::fill_aov`]). Only stages that declare AOVs override it.
    fn fill_aov(
        &self,
        _ctx: &FrameContext,
        aov: u32,
        _tile: &Tile,
        _out: &mut [f32],
    ) -> Result<(), PluginError> {
        Err(PluginError::failed(format!(
            "AOV {aov} is declared but this stage does not fill it"
        )))
    }
}

thread_local! {
    static LAST_PANIC: RefCell<Option<(String, String)>> = const { RefCell::new(None) };
    static IN_GUARD: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Installs (once per plugin library) a panic hook that, inside [`guard`], records the message
/// and location for [`PluginError::Panicked`] instead of printing them (the host reports the
/// error in one line); outside [`guard`] it defers to the previous hook, so a plugin's own tests
/// still print their failures.
fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if !IN_GUARD.with(|g| g.get()) {
                previous(info);
                return;
            }
            let message = panic_message(info.payload());
            let location = info
                .location()
                .map(|l| format!("{}:{}:{}", l.file(), l.line(), l.column()))
                .unwrap_or_default();
            LAST_PANIC.with(|p| *p.borrow_mut() = Some((message, location)));
        }));
    });
}

/// The message of a panic payload (`panic!("...")` gives a `&str` or a `String`); used by the
/// sdk's and the host's panic hooks alike.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "non-string panic payload".to_string()
    }
}

/// Runs `f`, turning a panic into [`PluginError::Panicked`] with its message and location.
pub fn guard<T>(f: impl FnOnce() -> Result<T, PluginError>) -> RResult<T, PluginError> {
    install_panic_hook();
    let outer = IN_GUARD.with(|g| g.replace(true));
    let result = catch_unwind(AssertUnwindSafe(f));
    IN_GUARD.with(|g| g.set(outer));
    match result {
        Ok(Ok(v)) => ROk(v),
        Ok(Err(e)) => RErr(e),
        Err(_) => {
            let (message, location) = LAST_PANIC
                .with(|p| p.borrow_mut().take())
                .unwrap_or_else(|| ("unknown panic".to_string(), String::new()));
            RErr(PluginError::Panicked {
                message: message.into(),
                location: location.into(),
            })
        }
    }
}

/// Wraps a [`TileStage`] so that every ABI entry point catches panics.
struct Guarded<S>(S);

// Each entry point also records which call runs on this thread (and for `process_tile`
// which tile, before the stage can change `tile`), for the shared-buffer views
// (`crate::shared`).
impl<S: TileStage> Stage for Guarded<S> {
    fn begin_frame(&mut self, ctx: &FrameContext) -> RResult<(), PluginError> {
        in_scope(Scope::Frame, || guard(|| self.0.begin_frame(ctx)))
    }
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> RResult<(), PluginError> {
        let region = TileRegion::of(tile);
        in_scope(Scope::Tile(region), || {
            guard(|| self.0.process_tile(ctx, tile))
        })
    }
    fn end_frame(&mut self, ctx: &FrameContext) -> RResult<(), PluginError> {
        in_scope(Scope::Frame, || guard(|| self.0.end_frame(ctx)))
    }
    fn fill_aov(
        &self,
        ctx: &FrameContext,
        aov: u32,
        tile: &Tile,
        mut out: RSliceMut<'_, f32>,
    ) -> RResult<(), PluginError> {
        in_scope(Scope::Aov, || {
            guard(|| self.0.fill_aov(ctx, aov, tile, out.as_mut_slice()))
        })
    }
}

/// Boxes a stage behind the ABI. Used by the export macro; also handy for in-process tests.
pub fn into_stage_box<S: TileStage>(stage: S) -> StageBox {
    Stage_TO::from_value(Guarded(stage), TD_Opaque)
}

#[doc(hidden)]
pub fn __create<S: TileStage>(
    params: RSlice<'_, ParamValue>,
    create: fn(&Params<'_>) -> Result<S, PluginError>,
) -> RResult<StageBox, PluginError> {
    guard(|| create(&Params(params.as_slice())).map(into_stage_box))
}

#[doc(hidden)]
pub fn __manifest<M: Into<PluginManifest>>(make: fn() -> M) -> PluginManifest {
    match guard(|| Ok(make().into())) {
        ROk(m) => m,
        // A manifest with ABI version 0 and no name is refused by the host with this message.
        RErr(e) => PluginManifest::from(Manifest {
            abi_version: 0,
            name: RString::new(),
            version: RString::new(),
            stage: StageKind::Shade,
            capabilities: Capabilities::NONE,
            doc: format!("manifest() {e}").into(),
            params: RVec::new(),
        }),
    }
}

/// Everything a plugin declares about itself: the ABI [`Manifest`] plus what later sdk
/// versions added beside it (parameter ranges, AOVs), which the export macro hands to the host
/// through the root module's appended fields. Built by [`ManifestBuilder`]; a plain
/// [`Manifest`] converts into one with no ranges and no AOVs.
#[derive(Clone, Debug, PartialEq)]
pub struct PluginManifest {
    /// The manifest proper.
    pub manifest: Manifest,
    /// Ranges of numeric parameters, checked by the host before `create`.
    pub ranges: Vec<ParamRange>,
    /// The AOVs the stage fills on request.
    pub aovs: Vec<AovSpec>,
    /// Documented command lines ([`ManifestBuilder::example`]).
    pub examples: Vec<PluginExample>,
}

impl From<Manifest> for PluginManifest {
    fn from(manifest: Manifest) -> Self {
        PluginManifest {
            manifest,
            ranges: Vec::new(),
            aovs: Vec::new(),
            examples: Vec::new(),
        }
    }
}

impl std::ops::Deref for PluginManifest {
    type Target = Manifest;
    fn deref(&self) -> &Manifest {
        &self.manifest
    }
}

/// Builds a [`PluginManifest`]: every parameter and AOV is declared once, here, with its
/// type (the default's variant), range and description; the host checks ranges before
/// `create`, and `tessera plugins` and `docs/plugins.md` print the same declarations.
///
/// ```
/// use tessera_sdk::prelude::*;
/// let m = ManifestBuilder::new("my-shade", "0.1.0", StageKind::Shade)
///     .doc("Shades hits by their normal.")
///     .capabilities(Capabilities::HANDLES_NULL_RAYS)
///     .param("scale", Value::Float(1.0), "Multiplies the output.")
///     .param_in("radius", Value::Float(0.5), 0.0, f64::INFINITY, "Occlusion radius.")
///     .aov("my.normal", 3, AovMeaning::DATA, "Shading normal of the first hit.")
///     .build();
/// assert_eq!(m.params.len(), 2);
/// assert_eq!(m.ranges.len(), 1);
/// ```
pub struct ManifestBuilder(PluginManifest);

impl ManifestBuilder {
    /// Starts a manifest; `version` is usually `env!("CARGO_PKG_VERSION")`.
    pub fn new(name: &str, version: &str, stage: StageKind) -> Self {
        ManifestBuilder(PluginManifest::from(Manifest {
            abi_version: ABI_VERSION,
            name: name.into(),
            version: version.into(),
            stage,
            capabilities: Capabilities::NONE,
            doc: RString::new(),
            params: RVec::new(),
        }))
    }
    /// Sets the description.
    pub fn doc(mut self, doc: &str) -> Self {
        self.0.manifest.doc = doc.into();
        self
    }
    /// Adds capability bits.
    pub fn capabilities(mut self, caps: Capabilities) -> Self {
        let m = &mut self.0.manifest;
        m.capabilities = m.capabilities.union(caps);
        self
    }
    /// Declares a parameter; the default's variant is its type.
    pub fn param(mut self, name: &str, default: Value, doc: &str) -> Self {
        self.0.manifest.params.push(ParamSpec {
            name: name.into(),
            default,
            doc: doc.into(),
        });
        self
    }
    /// Declares a numeric parameter that must lie in `[min, max]` (use infinities for an open
    /// side); the host refuses other values before `create`.
    pub fn param_in(self, name: &str, default: Value, min: f64, max: f64, doc: &str) -> Self {
        let mut b = self.param(name, default, doc);
        b.0.ranges.push(ParamRange {
            name: name.into(),
            min,
            max,
        });
        b
    }
    /// Declares an AOV of `channels` channels (1..=4), filled by
    /// [`TileStage::fill_aov`] with its index in declaration order.
    pub fn aov(mut self, name: &str, channels: u32, meaning: AovMeaning, doc: &str) -> Self {
        self.0.aovs.push(AovSpec {
            name: name.into(),
            channels,
            channel_names: RVec::new(),
            meaning,
            doc: doc.into(),
        });
        self
    }
    /// Names the channels of the AOV declared last (one name per channel, e.g. `R`, `G`, `B`).
    pub fn aov_channels(mut self, names: &[&str]) -> Self {
        if let Some(a) = self.0.aovs.last_mut() {
            a.channel_names = names.iter().map(|&n| RString::from(n)).collect();
        }
        self
    }
    /// Adds an example: a whole command line (`tessera render assets/scenes/cornell.toml
    /// --chain adaptive --set n_eps=20`) and one sentence saying what it shows. `tessera
    /// plugins` prints them; tessera's tests run every shipped plugin's examples (at a small
    /// resolution and frame count), so an example that stops working fails a test.
    pub fn example(mut self, command: &str, what: &str) -> Self {
        self.0.examples.push(PluginExample {
            command: command.into(),
            what: what.into(),
        });
        self
    }
    /// Overrides the ABI version (only for testing the host's version check).
    #[doc(hidden)]
    pub fn abi_version(mut self, v: u32) -> Self {
        self.0.manifest.abi_version = v;
        self
    }
    /// The finished declarations.
    pub fn build(self) -> PluginManifest {
        self.0
    }
}

/// Typed access to the parameter values the host passes to a constructor.
pub struct Params<'a>(pub &'a [ParamValue]);

impl Params<'_> {
    fn get(&self, name: &str) -> Result<&Value, PluginError> {
        self.0
            .iter()
            .find(|p| p.name.as_str() == name)
            .map(|p| &p.value)
            .ok_or_else(|| PluginError::InvalidParam {
                key: name.into(),
                message: "the plugin reads a parameter its manifest does not declare (a bug in \
                           the plugin, not in the --set value)"
                    .into(),
            })
    }
    /// The plugin's own mistake: it reads a parameter as another type than it declared (the
    /// host always passes a value of the declared default's type).
    fn wrong(&self, name: &str, what: &str) -> PluginError {
        let declared = self
            .0
            .iter()
            .find(|p| p.name.as_str() == name)
            .map_or("another", |p| p.value.type_name());
        PluginError::InvalidParam {
            key: name.into(),
            message: format!(
                "the plugin reads it as {what} but declares it as a {declared} parameter (a bug \
                 in the plugin, not in the --set value)"
            )
            .into(),
        }
    }
    /// A float parameter (integers are accepted).
    pub fn float(&self, name: &str) -> Result<f64, PluginError> {
        match self.get(name)? {
            Value::Float(f) => Ok(*f),
            Value::Int(i) => Ok(*i as f64),
            _ => Err(self.wrong(name, "a number")),
        }
    }
    /// An integer parameter.
    pub fn int(&self, name: &str) -> Result<i64, PluginError> {
        match self.get(name)? {
            Value::Int(i) => Ok(*i),
            _ => Err(self.wrong(name, "an integer")),
        }
    }
    /// An integer parameter converted to `T` (e.g. `u32`), refused when it does not fit. The
    /// declared range ([`ManifestBuilder::param_in`]) is checked by the host already; this
    /// only guards the conversion.
    pub fn int_as<T: TryFrom<i64>>(&self, name: &str) -> Result<T, PluginError> {
        let v = self.int(name)?;
        T::try_from(v).map_err(|_| PluginError::InvalidParam {
            key: name.into(),
            message: format!("{v} does not fit a {}", std::any::type_name::<T>()).into(),
        })
    }
    /// A boolean parameter.
    pub fn bool(&self, name: &str) -> Result<bool, PluginError> {
        match self.get(name)? {
            Value::Bool(b) => Ok(*b),
            _ => Err(self.wrong(name, "a bool")),
        }
    }
    /// A string parameter.
    pub fn text(&self, name: &str) -> Result<&str, PluginError> {
        match self.get(name)? {
            Value::Text(s) => Ok(s.as_str()),
            _ => Err(self.wrong(name, "a string")),
        }
    }

    /// Text parameter `name` naming a sampler (`independent` or `sobol`); any other value is
    /// an invalid-parameter error naming the key.
    pub fn sampler(&self, name: &str) -> Result<crate::sampler::SamplerKind, PluginError> {
        let text = self.text(name)?;
        crate::sampler::SamplerKind::parse(text).ok_or_else(|| {
            PluginError::invalid(
                name,
                format!(
                    "unknown sampler '{text}' (known: {})",
                    crate::sampler::SamplerKind::NAMES.join(", ")
                ),
            )
        })
    }
}

impl PluginError {
    /// A [`PluginError::Failed`] with this message.
    pub fn failed(message: impl Into<String>) -> Self {
        PluginError::Failed {
            message: RString::from(message.into()),
        }
    }

    /// A [`PluginError::InvalidParam`] for parameter `key` with this message.
    pub fn invalid(key: &str, message: impl Into<String>) -> Self {
        PluginError::InvalidParam {
            key: key.into(),
            message: RString::from(message.into()),
        }
    }
}

impl From<Vec3> for Vec3f {
    fn from(v: Vec3) -> Self {
        Vec3f {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<Vec3f> for Vec3 {
    fn from(v: Vec3f) -> Self {
        Vec3::new(v.x, v.y, v.z)
    }
}

impl RayPack {
    /// A pack of four NULL rays.
    pub const NULL: RayPack = RayPack {
        origin: [[0.0; 4]; 3],
        direction: [[0.0; 4]; 3],
    };

    /// Sets lane `lane` to the ray (origin, direction).
    #[inline(always)]
    pub fn set(&mut self, lane: usize, origin: Vec3, direction: Vec3) {
        for axis in 0..3 {
            self.origin[axis][lane] = origin[axis];
            self.direction[axis][lane] = direction[axis];
        }
    }

    /// Makes lane `lane` a NULL ray.
    #[inline(always)]
    pub fn set_null(&mut self, lane: usize) {
        self.set(lane, Vec3::ZERO, Vec3::ZERO);
    }

    /// Origin of lane `lane`.
    #[inline(always)]
    pub fn origin(&self, lane: usize) -> Vec3 {
        Vec3::new(
            self.origin[0][lane],
            self.origin[1][lane],
            self.origin[2][lane],
        )
    }

    /// Direction of lane `lane`.
    #[inline(always)]
    pub fn direction(&self, lane: usize) -> Vec3 {
        Vec3::new(
            self.direction[0][lane],
            self.direction[1][lane],
            self.direction[2][lane],
        )
    }

    /// Whether lane `lane` is a NULL ray (origin and direction zero, thesis 7.3).
    #[inline(always)]
    pub fn is_null(&self, lane: usize) -> bool {
        self.direction(lane) == Vec3::ZERO && self.origin(lane) == Vec3::ZERO
    }

    /// Bit set of the lanes whose direction is not zero (the adaptive Trace's lane mask,
    /// thesis 7.6). A lane with zero direction can hit nothing, NULL or not.
    #[inline(always)]
    pub fn live_mask(&self) -> u32 {
        let mut mask = 0;
        for lane in 0..LANES {
            if self.direction[0][lane] != 0.0
                || self.direction[1][lane] != 0.0
                || self.direction[2][lane] != 0.0
            {
                mask |= 1 << lane;
            }
        }
        mask
    }
}

impl SamplePack {
    /// Sets lane `lane`'s sample to `rgb` and marks it present.
    #[inline(always)]
    pub fn set(&mut self, lane: usize, rgb: Vec3) {
        self.color[0][lane] = rgb.x;
        self.color[1][lane] = rgb.y;
        self.color[2][lane] = rgb.z;
        self.has_sample |= 1 << lane;
    }

    /// Colour of lane `lane`.
    #[inline(always)]
    pub fn get(&self, lane: usize) -> Vec3 {
        Vec3::new(
            self.color[0][lane],
            self.color[1][lane],
            self.color[2][lane],
        )
    }
}

/// Pixel coordinates of lane `lane` of pack `pack` in a tile whose top-left pixel is (x0, y0).
#[inline(always)]
pub fn lane_pixel(x0: u32, y0: u32, pack: usize, lane: usize) -> (u32, u32) {
    let px = (pack % PACKS_PER_SIDE) as u32 * PACK_SIZE + (lane & 1) as u32;
    let py = (pack / PACKS_PER_SIDE) as u32 * PACK_SIZE + (lane >> 1) as u32;
    (x0 + px, y0 + py)
}

impl Tile {
    /// A tile with every ray NULL, no hits and no samples.
    pub fn empty() -> Box<Tile> {
        Box::new(Tile {
            index: 0,
            x0: 0,
            y0: 0,
            width: 0,
            height: 0,
            rays: [RayPack::NULL; PACKS_PER_TILE],
            hits: [HitPack::default(); PACKS_PER_TILE],
            samples: [SamplePack::default(); PACKS_PER_TILE],
        })
    }

    /// Pixel coordinates of a lane (see [`lane_pixel`]).
    #[inline(always)]
    pub fn pixel(&self, pack: usize, lane: usize) -> (u32, u32) {
        lane_pixel(self.x0, self.y0, pack, lane)
    }

    /// Bit set of the lanes of pack `pack` that lie inside the image.
    #[inline(always)]
    pub fn inside_mask(&self, pack: usize) -> u32 {
        let px = (pack % PACKS_PER_SIDE) as u32 * PACK_SIZE;
        let py = (pack / PACKS_PER_SIDE) as u32 * PACK_SIZE;
        let mut mask = 0;
        for lane in 0..LANES {
            if px + ((lane & 1) as u32) < self.width && py + ((lane >> 1) as u32) < self.height {
                mask |= 1 << lane;
            }
        }
        mask
    }

    /// Number of packs that contain at least one in-image pixel, in row-major pack order the
    /// packs `p` with `p % 16 < packs_x()` and `p / 16 < packs_y()`.
    #[inline(always)]
    pub fn packs_x(&self) -> usize {
        self.width.div_ceil(PACK_SIZE) as usize
    }

    /// See [`Tile::packs_x`].
    #[inline(always)]
    pub fn packs_y(&self) -> usize {
        self.height.div_ceil(PACK_SIZE) as usize
    }
}

impl CameraInfo {
    /// The primary ray through pixel-plane point (sx, sy) (pixel units from the top-left corner,
    /// e.g. `x + 0.5 + offset`), as the type documents: for the perspective camera of thesis
    /// 7.1 the origin is the camera (moved to the near clip, if any) and the direction points to
    /// the 3D raster position (not normalised); for an orthographic camera the origin is the
    /// raster position and the direction the camera's.
    #[inline(always)]
    pub fn primary_ray(&self, sx: f32, sy: f32) -> (Vec3, Vec3) {
        let position = Vec3::from(self.position);
        let raster =
            Vec3::from(self.top_left) + sx * Vec3::from(self.step_x) + sy * Vec3::from(self.step_y);
        if self.projection == crate::abi::PROJECTION_ORTHOGRAPHIC {
            return (raster, Vec3::from(self.direction));
        }
        let direction = raster - position;
        if self.near_clip == 0.0 {
            (position, direction)
        } else {
            (position + self.near_clip * direction, direction)
        }
    }

    /// The pixel-plane point of pixel (x, y) for the jitter `u` in `[0, 1)^2`: `x + u` with the
    /// box filter (the thesis's uniform jitter, bit for bit), else the pixel centre plus the
    /// filter-distributed offset of [`PixelFilterInfo::sample_offset`] on each axis.
    #[inline(always)]
    pub fn pixel_sample(&self, x: u32, y: u32, u: [f32; 2]) -> (f32, f32) {
        if self.filter.kind == crate::abi::FILTER_BOX {
            (x as f32 + u[0], y as f32 + u[1])
        } else {
            (
                x as f32 + 0.5 + self.filter.sample_offset(u[0]),
                y as f32 + 0.5 + self.filter.sample_offset(u[1]),
            )
        }
    }
}

impl FrameInfo {
    /// The stock primary ray of pixel (x, y) in this frame: jittered with the sampler's jitter
    /// dimensions (thesis 7.2) as the camera's pixel filter says ([`CameraInfo::pixel_sample`]),
    /// through the camera ([`CameraInfo::primary_ray`]). Every RayGeneration that wants the same
    /// samples as the stock one uses this.
    #[inline(always)]
    pub fn jittered_primary_ray(&self, x: u32, y: u32) -> (Vec3, Vec3) {
        self.jittered_primary_ray_with(crate::sampler::SamplerKind::Independent, x, y)
    }

    /// Like [`FrameInfo::jittered_primary_ray`] with the jitter drawn from `sampler`: with
    /// [`SamplerKind::Sobol`] a pixel's first 2^k frames
    /// cover it as a (0,k,2)-net (warped by the pixel filter, which keeps the strata).
    /// `Independent` gives exactly `jittered_primary_ray`.
    #[inline(always)]
    pub fn jittered_primary_ray_with(
        &self,
        sampler: crate::sampler::SamplerKind,
        x: u32,
        y: u32,
    ) -> (Vec3, Vec3) {
        use crate::sampler::{SamplerKind, DIM_JITTER_X, DIM_JITTER_Y};
        let pixel = y * self.width + x;
        let u = match sampler {
            SamplerKind::Independent => [
                sample_1d(self.seed, pixel, self.frame, DIM_JITTER_X),
                sample_1d(self.seed, pixel, self.frame, DIM_JITTER_Y),
            ],
            SamplerKind::Sobol => {
                crate::sobol::sobol_2d(self.seed, pixel, self.frame, DIM_JITTER_X)
            }
        };
        let (sx, sy) = self.camera.pixel_sample(x, y, u);
        self.camera.primary_ray(sx, sy)
    }
}

impl FramebufferView {
    /// Running mean colour of pixel (x, y). See the type's access rules.
    ///
    /// # Panics
    /// If (x, y) lies outside the image.
    #[inline(always)]
    pub fn color(&self, x: u32, y: u32) -> [f32; 4] {
        assert!(x < self.width && y < self.height, "pixel outside the image");
        // SAFETY: in bounds; the host keeps the buffer alive and unwritten for this pixel during
        // the call, per the documented access rules.
        unsafe { *self.color.add((y * self.width + x) as usize) }
    }

    /// Sample count S(P) of pixel (x, y).
    ///
    /// # Panics
    /// If (x, y) lies outside the image.
    #[inline(always)]
    pub fn samples(&self, x: u32, y: u32) -> u32 {
        assert!(x < self.width && y < self.height, "pixel outside the image");
        // SAFETY: as for `color`.
        unsafe { *self.samples.add((y * self.width + x) as usize) }
    }
}

impl EngineHandle {
    /// Closest hits of the lanes in `mask`.
    #[inline(always)]
    pub fn trace(&self, rays: &RayPack, hits: &mut HitPack, mask: u32) {
        (self.vtable.trace())(self.this, rays, hits, mask)
    }
    /// Lanes of `mask` blocked before `t_max`.
    #[inline(always)]
    pub fn occluded(&self, rays: &RayPack, t_max: &[f32; 4], mask: u32) -> u32 {
        (self.vtable.occluded())(self.this, rays, t_max, mask)
    }
    /// Full path contribution of the lanes in `mask`.
    #[inline(always)]
    pub fn shade(
        &self,
        query: &ShadeQuery,
        rays: &RayPack,
        hits: &HitPack,
        out: &mut SamplePack,
        mask: u32,
    ) {
        (self.vtable.shade())(self.this, query, rays, hits, out, mask)
    }
    /// Surface facts of one lane's hit.
    #[inline(always)]
    pub fn surface(&self, rays: &RayPack, hits: &HitPack, lane: usize) -> Option<SurfaceInfo> {
        let mut out = SurfaceInfo::default();
        (self.vtable.surface())(self.this, rays, hits, lane as u32, &mut out).then_some(out)
    }
    /// Radiance from infinitely far along `direction`.
    #[inline(always)]
    pub fn background(&self, direction: Vec3) -> Vec3 {
        (self.vtable.background())(self.this, &direction.into()).into()
    }
    /// Gets or creates a shared buffer (only in `begin_frame` / `end_frame`).
    pub fn shared_buffer(
        &self,
        name: &str,
        elem_size: u32,
        count: u64,
    ) -> Result<SharedBuffer, PluginError> {
        (self.vtable.shared_buffer())(self.this, RStr::from(name), elem_size, count).into_result()
    }
}

impl FrameContext {
    /// The [`ShadeQuery`] for pack `pack` of `tile` in this frame.
    #[inline(always)]
    pub fn shade_query(&self, tile: &Tile, pack: usize) -> ShadeQuery {
        let mut pixel = [0u32; 4];
        for (lane, p) in pixel.iter_mut().enumerate() {
            let (x, y) = tile.pixel(pack, lane);
            *p = y.wrapping_mul(self.info.width).wrapping_add(x);
        }
        ShadeQuery {
            frame: self.info.frame,
            light: self.info.light,
            pixel,
        }
    }
}

impl SharedBuffer {
    /// The buffer as a slice of `T`.
    ///
    /// # Safety
    /// `T` must be valid for any bit pattern (zeroed at allocation) and of size `elem_size`; the
    /// caller must follow the buffer's access rules (no element read while another thread writes it).
    pub unsafe fn as_slice<T>(&self) -> &[T] {
        // SAFETY: the host allocated `len` bytes at `ptr`, zeroed, for the render's lifetime;
        // the caller vouches for `T` and the access rules.
        unsafe {
            std::slice::from_raw_parts(
                self.ptr as *const T,
                self.len as usize / std::mem::size_of::<T>(),
            )
        }
    }

    /// Writes one element.
    ///
    /// # Safety
    /// As for [`SharedBuffer::as_slice`]; `index` must be in bounds and owned by the caller's tile.
    pub unsafe fn write<T>(&self, index: usize, value: T) {
        debug_assert!((index + 1) * std::mem::size_of::<T>() <= self.len as usize);
        // SAFETY: the caller vouches that `index` is in bounds and its element is theirs.
        unsafe { (self.ptr as *mut T).add(index).write(value) }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A plugin reading a parameter as another type than it declared, or one it never
    /// declared, is told it is its own mistake, not the user's `--set` value.
    #[test]
    fn reading_a_parameter_as_the_wrong_type_names_the_plugins_mistake() {
        let values = [ParamValue {
            name: "max_distance".into(),
            value: Value::Float(f64::INFINITY),
        }];
        let params = Params(&values);
        assert_eq!(params.float("max_distance").ok(), Some(f64::INFINITY));
        let message = |e: PluginError| match e {
            PluginError::InvalidParam { key, message } => format!("{key}: {message}"),
            other => panic!("{other:?}"),
        };
        let e = message(params.int("max_distance").unwrap_err());
        assert!(
            e.starts_with(
                "max_distance: the plugin reads it as an integer but declares it as a \
                           float parameter (a bug in the plugin"
            ),
            "{e}"
        );
        let e = message(params.bool("radius").unwrap_err());
        assert!(e.contains("does not declare (a bug in the plugin"), "{e}");
    }
}
