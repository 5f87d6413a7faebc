//! Provides the frame side of the testing kit: a framebuffer, a frame builder, the test
//! context and the frame runner.

use std::marker::PhantomData;
use std::ops::Deref;
use std::sync::atomic::Ordering;

use super::{lanes, FakeEngine};
use crate::prelude::*;
use crate::shared::{in_scope, Scope, TileRegion};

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
            ..CameraInfo::default()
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

    /// Calls `stage.begin_frame` as the host does (one thread, no tile running), so that its
    /// shared-buffer views ([`crate::shared`]) work.
    pub fn begin_frame<S: TileStage>(&self, stage: &mut S) -> Result<(), PluginError> {
        in_scope(Scope::Frame, || stage.begin_frame(&self.ctx))
    }

    /// Calls `stage.process_tile` on `tile` as the host does: the tile is recorded as the
    /// calling tile of its shared-buffer views, and shared buffers requested meanwhile are
    /// refused.
    pub fn process_tile<S: TileStage>(
        &self,
        stage: &S,
        tile: &mut Tile,
    ) -> Result<(), PluginError> {
        self.fake.scene.in_tiles.store(true, Ordering::SeqCst);
        let region = TileRegion::of(tile);
        let processed = in_scope(Scope::Tile(region), || stage.process_tile(&self.ctx, tile));
        self.fake.scene.in_tiles.store(false, Ordering::SeqCst);
        processed
    }

    /// Calls `stage.end_frame` as the host does.
    pub fn end_frame<S: TileStage>(&self, stage: &mut S) -> Result<(), PluginError> {
        in_scope(Scope::Frame, || stage.end_frame(&self.ctx))
    }

    /// Fills AOV `aov` of `stage` for every pixel of the frame (tile by tile, as the host
    /// does after the last frame); returns `width * height * channels` values, row-major.
    pub fn fill_aov<S: TileStage>(
        &self,
        stage: &S,
        aov: u32,
        channels: usize,
    ) -> Result<Vec<f32>, PluginError> {
        let info = self.ctx.info;
        let mut image = vec![0.0; info.width as usize * info.height as usize * channels];
        for index in 0..info.tiles_x * info.tiles_y {
            let tile = self.tile(index);
            let mut out = vec![0.0; (tile.width * tile.height) as usize * channels];
            in_scope(Scope::Aov, || {
                stage.fill_aov(&self.ctx, aov, &tile, &mut out)
            })?;
            for y in 0..tile.height {
                for x in 0..tile.width {
                    let from = (y * tile.width + x) as usize * channels;
                    let to = ((tile.y0 + y) * info.width + tile.x0 + x) as usize * channels;
                    image[to..to + channels].copy_from_slice(&out[from..from + channels]);
                }
            }
        }
        Ok(image)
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
/// refused, as by the host, and each call is recorded for the shared-buffer views
/// ([`TestContext::process_tile`]). The first error of the stage is returned.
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
    ctx.begin_frame(stage)?;
    for index in 0..info.tiles_x * info.tiles_y {
        let mut tile = ctx.tile(index);
        if kind != StageKind::RayGeneration {
            ctx.primary_rays(&mut tile);
        }
        if kind == StageKind::Shade {
            ctx.trace(&mut tile);
        }
        ctx.process_tile(stage, &mut tile)?;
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
    ctx.end_frame(stage)?;
    Ok(result)
}
