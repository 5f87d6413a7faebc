//! Tests of the testing module: the fake engine, the frame builder and the frame runner.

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
