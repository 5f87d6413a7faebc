//! Provides the stable ABI between the tessera host and its stage plugins.
//!
//! Everything here is `#[repr(C)]` and derives [`StableAbi`], so abi_stable checks the layout of
//! every type when a plugin is loaded. Only sdk-owned plain types cross the boundary: no glam SIMD
//! types, no obvhs nodes (their layout changes with crate features).
//!
//! Conveniences (safe wrappers, the plain-Rust stage trait, the export macro) live in
//! [`crate::prelude`]; this module holds only the types themselves.

#![allow(non_camel_case_types, non_local_definitions)]

use std::ffi::c_void;

use abi_stable::{
    library::RootModule,
    package_version_strings, sabi_trait,
    sabi_types::VersionStrings,
    std_types::{RBox, RErr, RResult, RSlice, RSliceMut, RStr, RString, RVec},
    StableAbi,
};

/// Version of tessera's own ABI contract, carried in every [`Manifest`] and [`StageModule`].
///
/// The host refuses a plugin whose `abi_version` differs. abi_stable additionally refuses a plugin
/// built against an sdk whose semver-incompatible version differs (0.x minor or major). See
/// `docs/abi-versioning.md` for which changes bump it.
pub const ABI_VERSION: u32 = 2;

/// Side of a square tile in pixels (a *Kachel* in the thesis).
pub const TILE_SIZE: u32 = 32;
/// Side of a pack in pixels: a pack is a 2x2 pixel quad traced as four lanes.
pub const PACK_SIZE: u32 = 2;
/// Packs along one side of a tile (32 / 2).
pub const PACKS_PER_SIDE: usize = 16;
/// Packs in one tile (16 x 16).
pub const PACKS_PER_TILE: usize = PACKS_PER_SIDE * PACKS_PER_SIDE;
/// Lanes (pixels) in one pack.
pub const LANES: usize = 4;
/// Bit mask with all four lanes set.
pub const ALL_LANES: u32 = 0b1111;
/// Light index meaning "the headlight at the camera" in [`FrameInfo::light`] and [`ShadeQuery::light`].
pub const HEADLIGHT: u32 = u32::MAX;

/// A 3-component vector of `f32`.
///
/// Layout: `repr(C)`, 12 bytes, align 4. Units depend on the field that holds it (world units for
/// positions, unitless for directions).
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq)]
pub struct Vec3f {
    /// x component.
    pub x: f32,
    /// y component.
    pub y: f32,
    /// z component.
    pub z: f32,
}

/// Four rays in structure-of-arrays form, one per lane of a 2x2 pack.
///
/// Layout: `repr(C)`, 96 bytes, align 4. `origin[axis][lane]`, `direction[axis][lane]` in world
/// units. Lane order inside the quad: (0,0), (1,0), (0,1), (1,1).
///
/// Invariant (thesis 7.3): a lane whose origin and direction are both (0,0,0) is a **NULL ray**,
/// meaning "no ray in this lane". Directions need not be normalised; a zero direction is a miss for
/// every engine call. Owned by the [`Tile`] that contains it.
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq)]
pub struct RayPack {
    /// Ray origins, `[x|y|z][lane]`.
    pub origin: [[f32; 4]; 3],
    /// Ray directions, `[x|y|z][lane]`; zero in all three for a NULL ray.
    pub direction: [[f32; 4]; 3],
}

/// Closest-hit results for the four lanes of a [`RayPack`].
///
/// Layout: `repr(C)`, 68 bytes, align 4. For lane `l` with bit `l` of `valid` set: `t[l]` is the
/// ray parameter of the hit (distance in units of the ray's direction length), `prim[l]` the
/// triangle index in the host's scene, `u[l]`, `v[l]` the barycentrics of vertices 1 and 2.
/// For lanes without the bit the other fields are unspecified (the engine writes `t = inf`,
/// `prim = u32::MAX`).
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, PartialEq)]
pub struct HitPack {
    /// Hit distance per lane.
    pub t: [f32; 4],
    /// Triangle id per lane (`u32::MAX` for no hit).
    pub prim: [u32; 4],
    /// Barycentric coordinate of vertex 1.
    pub u: [f32; 4],
    /// Barycentric coordinate of vertex 2.
    pub v: [f32; 4],
    /// Bit `l` set: lane `l` hit something.
    pub valid: u32,
}

impl Default for HitPack {
    fn default() -> Self {
        HitPack {
            t: [f32::INFINITY; 4],
            prim: [u32::MAX; 4],
            u: [0.0; 4],
            v: [0.0; 4],
            valid: 0,
        }
    }
}

/// Per-lane samples a Shade stage hands to the host for merging.
///
/// Layout: `repr(C)`, 52 bytes, align 4. `color[channel][lane]` is linear RGB radiance. Only lanes
/// with bit `l` of `has_sample` set are merged; a lane without the bit leaves its pixel untouched,
/// bit for bit (docs/architecture.md, "The framebuffer"). Non-finite colours are never merged;
/// the host counts them.
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq)]
pub struct SamplePack {
    /// Linear RGB per lane, `[r|g|b][lane]`.
    pub color: [[f32; 4]; 3],
    /// Bit `l` set: lane `l` carries a sample.
    pub has_sample: u32,
}

/// One 32x32 tile of the image: 16x16 packs of 2x2 pixels, with the rays, hits and samples of
/// one frame.
///
/// Layout: `repr(C)`, 55,316 bytes, align 4. Owned by the host (one per worker thread, reused);
/// a stage gets `&mut Tile` for the duration of one `process_tile` call and must not keep it.
///
/// Pack `p` covers pixels `(x0 + 2*(p % 16) + (l & 1), y0 + 2*(p / 16) + (l >> 1))` for lane `l`.
/// Lanes of edge tiles that fall outside the image (`x >= width` or `y >= height` of the frame)
/// must stay NULL rays and never carry a sample.
#[repr(C)]
#[derive(StableAbi, Clone, Copy)]
pub struct Tile {
    /// Tile index, row-major over the grid of tiles.
    pub index: u32,
    /// Pixel column of the tile's top-left pixel.
    pub x0: u32,
    /// Pixel row of the tile's top-left pixel.
    pub y0: u32,
    /// Pixels of this tile inside the image horizontally (1..=32).
    pub width: u32,
    /// Pixels of this tile inside the image vertically (1..=32).
    pub height: u32,
    /// Rays written by the RayGeneration stage.
    pub rays: [RayPack; PACKS_PER_TILE],
    /// Hits written by the Trace stage.
    pub hits: [HitPack; PACKS_PER_TILE],
    /// Samples written by the Shade stage.
    pub samples: [SamplePack; PACKS_PER_TILE],
}

/// [`CameraInfo::projection`]: rays from one point, through the view plane (thesis 7.1).
pub const PROJECTION_PERSPECTIVE: u32 = 0;
/// [`CameraInfo::projection`]: parallel rays from the view plane.
pub const PROJECTION_ORTHOGRAPHIC: u32 = 1;

/// [`PixelFilterInfo::kind`]: the box of radius 0.5, i.e. uniform jitter inside the pixel.
pub const FILTER_BOX: u32 = 0;
/// [`PixelFilterInfo::kind`]: the tent `max(0, 1 - |x| / radius)`, separable.
pub const FILTER_TENT: u32 = 1;
/// [`PixelFilterInfo::kind`]: Mitsuba's truncated gaussian `exp(-x^2 / 2 stddev^2) -
/// exp(-radius^2 / 2 stddev^2)` on `|x| < radius = 4 stddev`, separable.
pub const FILTER_GAUSSIAN: u32 = 2;

/// The pixel (reconstruction) filter of the image, as RayGenerations importance-sample it.
///
/// Layout: `repr(C)`, 12 bytes, align 4. Units: pixels. A sample of pixel (x, y) is taken at
/// pixel-plane point `(x + 0.5 + dx, y + 0.5 + dy)`, with `dx`, `dy` drawn independently with
/// density proportional to the 1D filter ([`PixelFilterInfo::sample_offset`]), so every sample
/// has the same weight and the running mean converges to the filtered (weighted-average)
/// image. The offset may leave the pixel; the sample still belongs to pixel (x, y).
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq)]
pub struct PixelFilterInfo {
    /// [`FILTER_BOX`], [`FILTER_TENT`] or [`FILTER_GAUSSIAN`].
    pub kind: u32,
    /// Support radius (the box: ignored, 0.5; the gaussian: 4 stddev).
    pub radius: f32,
    /// Standard deviation of the gaussian (0 for the others).
    pub stddev: f32,
}

/// The camera of a frame (thesis 7.1, extended by orthographic projection, a near clip and the
/// pixel filter in sdk 0.2.0).
///
/// Layout: `repr(C)`, 80 bytes, align 4. World units. `top_left` is the view-plane point of the
/// top-left corner of pixel (0, 0); `step_x` / `step_y` move one pixel right / down; the
/// view-plane point of pixel coordinates (px, py) is `P = top_left + px*step_x + py*step_y`.
///
/// - [`PROJECTION_PERSPECTIVE`]: the view plane lies at depth 1 in front of `position`; the
///   primary ray has direction `P - position` and origin `position + near_clip * (P -
///   position)` (so hits closer than `near_clip` along the view axis are skipped, as in
///   Mitsuba).
/// - [`PROJECTION_ORTHOGRAPHIC`]: the view plane is the near plane; the ray has origin `P` and
///   direction `direction` (unit length); `near_clip` is already in `top_left`.
///
/// [`CameraInfo::primary_ray`] builds these rays and [`FrameInfo::jittered_primary_ray_with`]
/// adds the jitter through `filter`.
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq)]
pub struct CameraInfo {
    /// Camera origin (thesis: Position der Kamera); for an orthographic camera the centre of
    /// the view plane's camera (the headlight sits here).
    pub position: Vec3f,
    /// Top-left corner of the view plane (thesis: ObenLinks).
    pub top_left: Vec3f,
    /// One-pixel step to the right (thesis: Schrittvektor v_X).
    pub step_x: Vec3f,
    /// One-pixel step downwards (thesis: Schrittvektor v_Y).
    pub step_y: Vec3f,
    /// [`PROJECTION_PERSPECTIVE`] (0, the thesis's pinhole) or [`PROJECTION_ORTHOGRAPHIC`].
    pub projection: u32,
    /// Direction of every orthographic ray (unit length); zero for a perspective camera.
    pub direction: Vec3f,
    /// Perspective: the depth (in units of the view plane's distance, 1) at which rays start;
    /// 0 starts them at `position`. Orthographic: unused (0).
    pub near_clip: f32,
    /// The pixel filter.
    pub filter: PixelFilterInfo,
}

/// Read-only facts about the frame being rendered.
///
/// Layout: `repr(C)`, 120 bytes, align 8. Same value for every stage call of one frame.
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, PartialEq)]
pub struct FrameInfo {
    /// Frames completed before this one (the thesis's f; 0 on the first frame).
    pub frame: u32,
    /// Render epoch: incremented by the host each time the render restarts (camera, scene,
    /// resolution or parameter change). All shared buffers are zeroed on a new epoch.
    pub epoch: u32,
    /// Seed of the render; every random number is a function of (seed, pixel, frame, dimension).
    pub seed: u64,
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Tiles per row.
    pub tiles_x: u32,
    /// Tiles per column.
    pub tiles_y: u32,
    /// Number of scene lights L, without the headlight (thesis 6.2).
    pub light_count: u32,
    /// The light used in this frame: `frame % light_count`, or [`HEADLIGHT`] when the scene is
    /// lit by the headlight alone.
    pub light: u32,
    /// The camera of this frame.
    pub camera: CameraInfo,
}

/// Which stage of the execution chain a plugin implements (RenderGin's ExecutionStates).
///
/// Layout: `repr(u8)`, 1 byte.
#[repr(u8)]
#[derive(StableAbi, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StageKind {
    /// Makes primary rays (thesis: Strahlgenerierung).
    RayGeneration = 0,
    /// Intersects rays with the scene (thesis: Verfolgen).
    Trace = 1,
    /// Turns hits into samples (thesis: Schattieren/Beleuchten).
    Shade = 2,
}

impl StageKind {
    /// The lower-case name used on the command line (`raygen`, `trace`, `shade`).
    pub fn cli_name(self) -> &'static str {
        match self {
            StageKind::RayGeneration => "raygen",
            StageKind::Trace => "trace",
            StageKind::Shade => "shade",
        }
    }
}

/// Capability bits a plugin declares in its [`Manifest`].
///
/// Layout: `repr(C)`, 4 bytes. Unknown bits are ignored by the host, so new capabilities can be
/// added without breaking old plugins.
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Capabilities {
    /// The raw bit set.
    pub bits: u32,
}

impl Capabilities {
    /// No capabilities.
    pub const NONE: Capabilities = Capabilities { bits: 0 };
    /// A RayGeneration that may leave lanes of in-image pixels as NULL rays.
    pub const EMITS_NULL_RAYS: Capabilities = Capabilities { bits: 1 };
    /// A Trace or Shade that handles NULL rays: no work, no sample for such lanes.
    pub const HANDLES_NULL_RAYS: Capabilities = Capabilities { bits: 2 };

    /// Whether every bit of `other` is set in `self`.
    pub const fn contains(self, other: Capabilities) -> bool {
        self.bits & other.bits == other.bits
    }

    /// The union of two sets.
    pub const fn union(self, other: Capabilities) -> Capabilities {
        Capabilities {
            bits: self.bits | other.bits,
        }
    }
}

/// A parameter value, as declared in a schema or passed to a constructor.
///
/// Layout: `repr(u8)` tagged union, 40 bytes, align 8.
#[repr(u8)]
#[derive(StableAbi, Clone, Debug, PartialEq)]
pub enum Value {
    /// A floating-point number.
    Float(f64),
    /// A signed integer.
    Int(i64),
    /// A boolean.
    Bool(bool),
    /// A string.
    Text(RString),
}

/// One entry of a plugin's parameter schema.
///
/// Layout: `repr(C)`, 104 bytes, align 8. `default` also fixes the parameter's type: the host
/// parses `--set` values to the type of the default and refuses values that do not parse.
#[repr(C)]
#[derive(StableAbi, Clone, Debug, PartialEq)]
pub struct ParamSpec {
    /// Name as used in `--set name=value`.
    pub name: RString,
    /// Default value; its variant is the parameter's type.
    pub default: Value,
    /// One-sentence description for `tessera plugins` and `docs/plugins.md`.
    pub doc: RString,
}

/// A parameter value passed to a plugin's constructor.
///
/// Layout: `repr(C)`, 72 bytes, align 8. The host passes one entry per schema parameter, in
/// schema order, each of the schema's type.
#[repr(C)]
#[derive(StableAbi, Clone, Debug, PartialEq)]
pub struct ParamValue {
    /// Parameter name.
    pub name: RString,
    /// Its value.
    pub value: Value,
}

/// The inclusive range a numeric parameter must lie in, declared beside its [`ParamSpec`].
///
/// Layout: `repr(C)`, 48 bytes, align 8. Returned by [`StageModule::param_ranges`]; the host
/// refuses a `--set` value outside `[min, max]` with a one-line error before it calls `create`,
/// so the plugin need not check it again. Integer parameters use the same `f64` bounds (exact
/// up to 2^53). An infinite bound means "unbounded on that side".
#[repr(C)]
#[derive(StableAbi, Clone, Debug, PartialEq)]
pub struct ParamRange {
    /// Name of the parameter (as in its [`ParamSpec`]).
    pub name: RString,
    /// Smallest accepted value.
    pub min: f64,
    /// Largest accepted value.
    pub max: f64,
}

/// What an AOV's values mean, so the host can present well-known ones without knowing the
/// plugin that makes them. A plain `u32` code (not an enum) so that new meanings can be added
/// compatibly: the host treats a code it does not know as [`AovMeaning::DATA`].
///
/// Layout: `repr(C)`, 4 bytes.
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct AovMeaning {
    /// The raw code.
    pub code: u32,
}

impl AovMeaning {
    /// Any per-pixel data; written as EXR layer channels only.
    pub const DATA: AovMeaning = AovMeaning { code: 0 };
    /// One channel, 1.0 for a pixel still being sampled and 0.0 for one that stopped
    /// (`--mask` writes it as a black and white PNG).
    pub const ACTIVE_MASK: AovMeaning = AovMeaning { code: 1 };
    /// Three channels, the absolute per-channel change of the pixel against an earlier estimate
    /// (`--diff` writes it scaled by 100, as in thesis Abb. 34).
    pub const DIFFERENCE: AovMeaning = AovMeaning { code: 2 };
    /// One channel, the stage's estimate of the pixel's error (non-negative; infinite where
    /// it has none yet). `tessera render` reports its mean and 99th percentile in the stats.
    pub const ERROR_ESTIMATE: AovMeaning = AovMeaning { code: 3 };
}

/// One per-pixel output (arbitrary output variable) a stage can fill on request.
///
/// Layout: `repr(C)`, align 8. Returned by [`StageModule::aovs`]. `name` is a layer name such
/// as `adaptive.mask` (letters, digits, `_`, `-`, with `.` separating a layer prefix);
/// `channels` is 1 to 4; the channels are named `name.0`, `name.1`, ... in this order unless
/// `channel_names` gives one name per channel (e.g. `R`, `G`, `B`).
#[repr(C)]
#[derive(StableAbi, Clone, Debug, PartialEq)]
pub struct AovSpec {
    /// Layer name.
    pub name: RString,
    /// Channels per pixel (1..=4).
    pub channels: u32,
    /// Channel names, empty for the default `0`, `1`, ...; otherwise one per channel.
    pub channel_names: RVec<RString>,
    /// What the values mean.
    pub meaning: AovMeaning,
    /// One-sentence description for `tessera plugins` and `docs/plugins.md`.
    pub doc: RString,
}

/// What a plugin says about itself.
///
/// Layout: `repr(C)`, align 8. Returned by value from [`StageModule::manifest`]; owned by the
/// caller.
#[repr(C)]
#[derive(StableAbi, Clone, Debug, PartialEq)]
pub struct Manifest {
    /// tessera ABI version the plugin was built against ([`ABI_VERSION`] of its sdk).
    pub abi_version: u32,
    /// Plugin name, e.g. `stock-shade`; used on the command line instead of a path.
    pub name: RString,
    /// Plugin version (its crate version).
    pub version: RString,
    /// The stage it implements.
    pub stage: StageKind,
    /// What it can do.
    pub capabilities: Capabilities,
    /// One-paragraph description.
    pub doc: RString,
    /// The parameters it accepts.
    pub params: RVec<ParamSpec>,
}

/// One documented command line of a plugin and what it shows (nushell's
/// `PluginCommand::examples()`): `tessera plugins` prints them and `tests/tests/plugin_examples.rs`
/// runs each one.
///
/// Layout: `repr(C)`, 64 bytes, align 8. Not reachable from [`StageModule`] (so its layout is
/// not part of the root module's): the export macro hands the list to the host through the
/// separate symbol [`EXAMPLES_SYMBOL`] ([`ExamplesExport`]), which a host that predates it never
/// looks up and which a plugin that predates it lacks (no examples).
#[repr(C)]
#[derive(StableAbi, Clone, Debug, PartialEq)]
pub struct PluginExample {
    /// The whole command line, starting with `tessera ` (e.g. `tessera render
    /// assets/scenes/cornell.toml --chain adaptive --set n_eps=20`); paths relative to the
    /// repository root.
    pub command: RString,
    /// One sentence: what running it shows.
    pub what: RString,
}

/// Name of the exported static [`ExamplesExport`] (without the trailing NUL). Versioned in its
/// name: a change of [`ExamplesExport`] or [`PluginExample`] gets a new name, so a host never
/// reads an export of another shape under this one.
pub const EXAMPLES_SYMBOL: &str = "tessera_examples_v1";

/// What the export macro exports under [`EXAMPLES_SYMBOL`]: the plugin's examples, and the
/// abi_stable layout of their list as the plugin was compiled, which the host checks against
/// its own before it calls `examples` (the same check abi_stable makes for the root module).
///
/// Layout: `repr(C)`, 16 bytes, align 8. A `static` of the plugin library; immutable.
#[repr(C)]
pub struct ExamplesExport {
    /// Layout of `RVec<PluginExample>` in the plugin.
    pub layout: &'static abi_stable::type_layout::TypeLayout,
    /// Returns the examples; owned by the caller.
    pub examples: extern "C" fn() -> RVec<PluginExample>,
}

/// An error crossing the plugin boundary.
///
/// Layout: `repr(u8)` tagged union of [`RString`]s. Every message is one line.
#[repr(u8)]
#[derive(StableAbi, Clone, Debug, PartialEq)]
pub enum PluginError {
    /// The plugin panicked; the export macro caught it (a panic must never cross the boundary).
    Panicked {
        /// The panic message.
        message: RString,
        /// `file:line:column` of the panic, when known.
        location: RString,
    },
    /// A parameter value the plugin refuses.
    InvalidParam {
        /// Parameter name.
        key: RString,
        /// Why it is refused.
        message: RString,
    },
    /// Any other failure.
    Failed {
        /// What went wrong.
        message: RString,
    },
}

impl std::fmt::Display for PluginError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            PluginError::Panicked { message, location } if location.is_empty() => {
                write!(f, "panicked: {message}")
            }
            PluginError::Panicked { message, location } => {
                write!(f, "panicked at {location}: {message}")
            }
            PluginError::InvalidParam { key, message } => {
                write!(f, "invalid parameter `{key}`: {message}")
            }
            PluginError::Failed { message } => f.write_str(message),
        }
    }
}

impl std::error::Error for PluginError {}

/// Which lanes to shade and how: the per-pack query of [`EngineServices::shade`].
///
/// Layout: `repr(C)`, 24 bytes, align 4.
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq)]
pub struct ShadeQuery {
    /// Frames completed (selects random numbers).
    pub frame: u32,
    /// Light for next-event estimation: an index below the light count, or [`HEADLIGHT`].
    pub light: u32,
    /// Linear pixel index `y * width + x` of each lane (selects random numbers).
    pub pixel: [u32; 4],
}

/// Surface facts at one hit, for Shade stages that do their own lighting.
///
/// Layout: `repr(C)`, 56 bytes, align 4. World units; `normal` and `geometric_normal` are unit
/// length and face the incoming ray.
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug, Default, PartialEq)]
pub struct SurfaceInfo {
    /// Hit point.
    pub position: Vec3f,
    /// Shading normal (interpolated where the mesh has vertex normals).
    pub normal: Vec3f,
    /// Geometric normal of the triangle.
    pub geometric_normal: Vec3f,
    /// Diffuse reflectance of the material (linear RGB).
    pub albedo: Vec3f,
    /// Material index in the scene.
    pub material: u32,
    /// Triangle index.
    pub prim: u32,
}

/// A host-allocated named buffer shared between stages (docs/architecture.md, "Shared
/// buffers").
///
/// Layout: `repr(C)`, 24 bytes, align 8. `ptr` points to `len` bytes, zeroed at allocation, valid
/// and fixed until the render restarts (a new [`FrameInfo::epoch`]). Writes from `process_tile`
/// must touch only the calling tile's pixels; reads of other tiles' elements must come from
/// elements nobody writes during the frame.
#[repr(C)]
#[derive(StableAbi, Clone, Copy, Debug)]
pub struct SharedBuffer {
    /// Start of the buffer (aligned to 16 bytes).
    pub ptr: *mut u8,
    /// Length in bytes.
    pub len: u64,
    /// Size of one element in bytes, as requested.
    pub elem_size: u32,
}

// SAFETY: the host owns the allocation for the whole epoch; the access rules above make
// concurrent use from tiles race-free.
unsafe impl Send for SharedBuffer {}
unsafe impl Sync for SharedBuffer {}

/// The host's engine services (RenderGin's AUGENBLICK core), as a prefix-type vtable.
///
/// New functions are appended after the last field; a plugin built against an older sdk sees the
/// prefix it knows, and a function appended later reads as `None` from its accessor on a host
/// that predates it (`missing_field(option)`), so a plugin can fall back. Every function takes
/// the opaque `this` from [`EngineHandle`]. All are safe on NULL rays: a zero direction is a
/// miss, contributes nothing, never produces NaN.
#[repr(C)]
#[derive(StableAbi)]
#[sabi(kind(Prefix(prefix_ref = EngineServices_Ref)))]
#[sabi(missing_field(option))]
pub struct EngineServices {
    /// Closest hit of the lanes in `mask`; lanes outside the mask get no hit.
    pub trace: extern "C" fn(this: *const c_void, rays: &RayPack, hits: &mut HitPack, mask: u32),
    /// Bit set of the lanes in `mask` whose ray is blocked before `t_max[lane]`.
    pub occluded:
        extern "C" fn(this: *const c_void, rays: &RayPack, t_max: &[f32; 4], mask: u32) -> u32,
    /// Full path contribution of each primary hit in `mask` (bounces, shadow rays to the query's
    /// light, environment); writes `out.color` and sets `out.has_sample` for those lanes. A lane
    /// that missed gets the background seen along its ray.
    pub shade: extern "C" fn(
        this: *const c_void,
        query: &ShadeQuery,
        rays: &RayPack,
        hits: &HitPack,
        out: &mut SamplePack,
        mask: u32,
    ),
    /// Surface facts of lane `lane`'s hit; false if the lane has no hit.
    pub surface: extern "C" fn(
        this: *const c_void,
        rays: &RayPack,
        hits: &HitPack,
        lane: u32,
        out: &mut SurfaceInfo,
    ) -> bool,
    /// Radiance arriving from infinitely far along `direction` (background or environment).
    pub background: extern "C" fn(this: *const c_void, direction: &Vec3f) -> Vec3f,
    /// Get or create the named shared buffer of `count` elements of `elem_size` bytes.
    /// Allowed only in `begin_frame` / `end_frame`; an existing buffer with another shape is an
    /// error.
    #[sabi(last_prefix_field)]
    pub shared_buffer: extern "C" fn(
        this: *const c_void,
        name: RStr<'_>,
        elem_size: u32,
        count: u64,
    ) -> RResult<SharedBuffer, PluginError>,
}

/// The engine services of the current render: an opaque host pointer plus its vtable.
///
/// Layout: `repr(C)`, 16 bytes, align 8. Valid for the duration of the stage call it is passed to.
#[repr(C)]
#[derive(StableAbi, Clone, Copy)]
pub struct EngineHandle {
    /// Opaque host state; pass it back unchanged.
    pub this: *const c_void,
    /// The functions.
    pub vtable: EngineServices_Ref,
}

/// Read-only view of the host's framebuffer (docs/architecture.md, "The framebuffer").
///
/// Layout: `repr(C)`, 24 bytes, align 8. `color` holds `width*height` RGBA f32 running means,
/// `samples` the per-pixel sample count S(P) (the thesis's Zählbild), both row-major. During
/// `process_tile` only the calling tile's pixels may be read (the host merges other tiles
/// concurrently); in `begin_frame` / `end_frame` every pixel may be read.
#[repr(C)]
#[derive(StableAbi, Clone, Copy)]
pub struct FramebufferView {
    /// Running mean colours, RGBA.
    pub color: *const [f32; 4],
    /// Sample counts S(P).
    pub samples: *const u32,
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

// SAFETY: a view of host memory whose access rules are documented above.
unsafe impl Send for FramebufferView {}
unsafe impl Sync for FramebufferView {}

/// Everything a stage call may use besides its tile.
///
/// Layout: `repr(C)`, align 8. Built by the host once per frame; shared by all threads.
#[repr(C)]
#[derive(StableAbi, Clone, Copy)]
pub struct FrameContext {
    /// Facts about the frame.
    pub info: FrameInfo,
    /// The framebuffer.
    pub framebuffer: FramebufferView,
    /// The engine services.
    pub engine: EngineHandle,
}

// SAFETY: the host's engine is Sync and outlives every call that receives the context; the
// framebuffer access rules (own tile only during process_tile) keep reads race-free.
unsafe impl Send for FrameContext {}
unsafe impl Sync for FrameContext {}

/// A stage object, as the host sees it across the boundary.
///
/// `begin_frame` and `end_frame` run on one thread before the first / after the last tile of a
/// frame; `process_tile` runs concurrently on many threads for distinct tiles.
#[sabi_trait]
pub trait Stage: Send + Sync {
    /// Called once per frame before any tile.
    fn begin_frame(&mut self, ctx: &FrameContext) -> RResult<(), PluginError>;
    /// Processes one tile; must touch only that tile's pixels.
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> RResult<(), PluginError>;
    /// Called once per frame after every tile.
    #[sabi(last_prefix_field)]
    fn end_frame(&mut self, ctx: &FrameContext) -> RResult<(), PluginError>;
    /// Fills AOV number `aov` (an index into the plugin's [`StageModule::aovs`]) for the
    /// pixels of `tile` (its `x0`, `y0`, `width`, `height`; rays, hits and samples are
    /// unspecified): `out[(y * width + x) * channels + c]` for pixel `(x0 + x, y0 + y)`.
    ///
    /// Called after the last `end_frame` of a render, with that frame's context, possibly
    /// from several threads for distinct tiles; every pixel of the framebuffer and every
    /// shared buffer may be read. Appended after the prefix (sdk 0.1.1): a stage from an
    /// older plugin falls back to this default, which reports that it has no AOVs.
    fn fill_aov(
        &self,
        _ctx: &FrameContext,
        _aov: u32,
        _tile: &Tile,
        _out: RSliceMut<'_, f32>,
    ) -> RResult<(), PluginError> {
        RErr(PluginError::Failed {
            message: "this stage declares no AOVs".into(),
        })
    }
}

/// An owned stage object behind the ABI.
pub type StageBox = Stage_TO<'static, RBox<()>>;

/// The root module every stage plugin exports (a prefix type).
///
/// Fields after `create` are appended in later sdk versions and are optional: their accessors
/// return `None` for a plugin built against an sdk that predates them (`missing_field(option)`).
#[repr(C)]
#[derive(StableAbi)]
#[sabi(kind(Prefix(prefix_ref = StageModule_Ref)))]
#[sabi(missing_field(option))]
pub struct StageModule {
    /// tessera ABI version the plugin was built against.
    pub abi_version: u32,
    /// Returns the plugin's manifest.
    pub manifest: extern "C" fn() -> Manifest,
    /// Builds the stage object from parameter values (one per schema entry, schema order).
    #[sabi(last_prefix_field)]
    pub create: extern "C" fn(params: RSlice<'_, ParamValue>) -> RResult<StageBox, PluginError>,
    /// Appended in sdk 0.1.1: the ranges of the numeric parameters, checked by the host
    /// before `create`.
    pub param_ranges: extern "C" fn() -> RVec<ParamRange>,
    /// Appended in sdk 0.1.1: the AOVs the stage fills on request through
    /// [`Stage::fill_aov`].
    pub aovs: extern "C" fn() -> RVec<AovSpec>,
}

impl RootModule for StageModule_Ref {
    abi_stable::declare_root_module_statics! {StageModule_Ref}
    const BASE_NAME: &'static str = "tessera_stage";
    const NAME: &'static str = "tessera_stage";
    const VERSION_STRINGS: VersionStrings = package_version_strings!();
}
