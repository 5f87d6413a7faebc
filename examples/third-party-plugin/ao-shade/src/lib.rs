//! Provides an example third-party Shade stage: ambient occlusion (AO) through the engine's
//! occlusion query, or a shading-normal view for debugging.
//!
//! For every live lane that hit something, the stage asks the engine for the surface there
//! (`EngineHandle::surface`) and shoots `samples` cosine-distributed rays over the hemisphere of
//! the shading normal, from the hit point moved off the surface along the geometric normal by
//! the sdk's `offset_ray_origin` (the offset the engine's own bounces use). Each ray is unit
//! length and is blocked if the engine's `occluded` query finds geometry before distance
//! `radius`. The sample is the unblocked
//! fraction, as grey: 1 for an open surface, 0 for a fully enclosed one. The AO rays of the four
//! lanes of a pack go to the engine together, one pack per sample.
//!
//! A lane that hit nothing gets white in `ao` mode (nothing occludes the sky) and black in
//! `normals` mode. A NULL lane (and any lane with a zero direction) gets no sample at all, so its
//! pixel keeps its value: the stage declares `HANDLES_NULL_RAYS` and can follow a RayGeneration
//! that emits NULL rays.
//!
//! | parameter | type | default | meaning |
//! |---|---|---|---|
//! | `samples` | int | `1` | AO rays per pixel per frame (1..=1024). |
//! | `radius` | float | `1.0` | Occlusion distance in world units (> 0): geometry farther away does not occlude. |
//! | `mode` | string | `ao` | `ao`: unoccluded fraction as grey; `normals`: shading normal as colour, `(n + 1) / 2`. |
//!
//! ```text
//! tessera render --shade example-ao-shade --plugin-dir examples/third-party-plugin/target/debug \
//!     --set shade.samples=4 --set shade.radius=0.5 --frames 32
//! ```
//!
//! Random numbers come only from `tessera_sdk::sampler::sample_2d` with (seed, pixel index
//! `y * width + x`, frame, dimension): AO sample `i` uses dimensions [`DIM_AO`] `+ 2i` and
//! `+ 2i + 1`. [`DIM_AO`] is the first dimension of the range the sampler gives the Shade slot
//! (`stage_dimension(StageKind::Shade, 0)`), so the AO directions never correlate with what any
//! RayGeneration, such as the companion `example-stratified-raygen`, draws from its own range.

use tessera_sdk::prelude::*;

/// First dimension of the AO directions (two per sample).
pub const DIM_AO: u32 = stage_dimension(StageKind::Shade, 0);
/// Largest accepted `samples`.
pub const MAX_SAMPLES: i64 = 1024;

/// What the stage outputs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// Unoccluded fraction as grey.
    Ao,
    /// Shading normal mapped to colour, `(n + 1) / 2`.
    Normals,
}

/// The example's Shade stage.
pub struct AoShade {
    samples: u32,
    radius: f32,
    mode: Mode,
}

/// An orthonormal basis completing unit vector `n` (Duff et al. 2017, branchless).
fn basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// A unit direction in the hemisphere around unit vector `n`, cosine-distributed (density
/// `cos θ / π`), from two uniform numbers in [0, 1) (Malley's method: a uniform disk point lifted
/// onto the hemisphere).
#[must_use]
pub fn cosine_hemisphere(n: Vec3, u: [f32; 2]) -> Vec3 {
    let r = u[0].sqrt();
    let phi = 2.0 * std::f32::consts::PI * u[1];
    let z = (1.0 - u[0]).max(0.0).sqrt();
    let (t, b) = basis(n);
    (t * (r * phi.cos()) + b * (r * phi.sin()) + n * z).normalize()
}

impl AoShade {
    /// Unoccluded fraction per lane for the surfaces in `surfaces` (0 for lanes without one).
    fn unoccluded(
        &self,
        ctx: &FrameContext,
        pixel: &[u32; 4],
        surfaces: &[Option<SurfaceInfo>; LANES],
    ) -> [f32; LANES] {
        let mut mask = 0u32;
        let mut origins = [Vec3::ZERO; LANES];
        let mut normals = [Vec3::ZERO; LANES];
        for (lane, s) in surfaces.iter().enumerate() {
            if let Some(s) = s {
                mask |= 1 << lane;
                origins[lane] = offset_ray_origin(s.position.into(), s.geometric_normal.into());
                normals[lane] = s.normal.into();
            }
        }
        let mut open = [0u32; LANES];
        if mask == 0 {
            return [0.0; LANES];
        }
        let info = &ctx.info;
        let t_max = [self.radius; LANES];
        for i in 0..self.samples {
            let mut rays = RayPack::NULL;
            for lane in (0..LANES).filter(|l| mask & (1 << l) != 0) {
                let u = sample_2d(info.seed, pixel[lane], info.frame, DIM_AO + 2 * i);
                rays.set(lane, origins[lane], cosine_hemisphere(normals[lane], u));
            }
            let blocked = ctx.engine.occluded(&rays, &t_max, mask);
            for (lane, n) in open.iter_mut().enumerate() {
                if mask & !blocked & (1 << lane) != 0 {
                    *n += 1;
                }
            }
        }
        open.map(|n| n as f32 / self.samples as f32)
    }
}

impl TileStage for AoShade {
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        for pack in 0..PACKS_PER_TILE {
            let (rays, hits) = (&tile.rays[pack], &tile.hits[pack]);
            // Lanes outside the image are NULL already; masking them keeps us safe regardless.
            let live = rays.live_mask() & tile.inside_mask(pack);
            let mut out = SamplePack::default();
            if live != 0 {
                let mut surfaces = [None; LANES];
                for (lane, s) in surfaces.iter_mut().enumerate() {
                    if live & hits.valid & (1 << lane) != 0 {
                        *s = ctx.engine.surface(rays, hits, lane);
                    }
                }
                let ao = match self.mode {
                    Mode::Ao => self.unoccluded(ctx, &ctx.shade_query(tile, pack).pixel, &surfaces),
                    Mode::Normals => [0.0; LANES],
                };
                for (lane, s) in surfaces.iter().enumerate() {
                    if live & (1 << lane) == 0 {
                        continue; // NULL ray: no sample, the pixel keeps its value
                    }
                    let rgb = match (self.mode, s) {
                        (Mode::Ao, Some(_)) => Vec3::splat(ao[lane]),
                        (Mode::Ao, None) => Vec3::ONE,
                        (Mode::Normals, Some(s)) => (Vec3::from(s.normal) + Vec3::ONE) * 0.5,
                        (Mode::Normals, None) => Vec3::ZERO,
                    };
                    out.set(lane, rgb);
                }
            }
            tile.samples[pack] = out;
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new(
        "example-ao-shade",
        env!("CARGO_PKG_VERSION"),
        StageKind::Shade,
    )
    .doc(
        "Example third-party Shade: ambient occlusion (unoccluded fraction of cosine-distributed \
         rays within a radius) through the engine's occlusion query, or shading normals.",
    )
    .capabilities(Capabilities::HANDLES_NULL_RAYS)
    .param(
        "samples",
        Value::Int(1),
        "AO rays per pixel per frame (1..=1024).",
    )
    .param(
        "radius",
        Value::Float(1.0),
        "Occlusion distance in world units (> 0); farther geometry does not occlude.",
    )
    .param(
        "mode",
        Value::Text("ao".into()),
        "`ao`: unoccluded fraction as grey; `normals`: shading normal as colour.",
    )
    .build()
}

/// Builds the stage from its parameters; refuses `samples` outside 1..=1024, a `radius` that
/// is not a positive finite number and a `mode` other than `ao` or `normals`.
pub fn create(params: &Params<'_>) -> Result<AoShade, PluginError> {
    let samples = params.int("samples")?;
    if !(1..=MAX_SAMPLES).contains(&samples) {
        return Err(PluginError::invalid(
            "samples",
            format!("{samples} is outside 1..={MAX_SAMPLES}"),
        ));
    }
    let radius = params.float("radius")?;
    if !(radius.is_finite() && radius > 0.0) {
        return Err(PluginError::invalid(
            "radius",
            format!("{radius} is not a positive finite distance"),
        ));
    }
    let mode = match params.text("mode")? {
        "ao" => Mode::Ao,
        "normals" => Mode::Normals,
        other => {
            return Err(PluginError::invalid(
                "mode",
                format!("`{other}` is not one of ao, normals"),
            ))
        }
    };
    Ok(AoShade {
        samples: samples as u32,
        radius: radius as f32,
        mode,
    })
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::sampler::sample_2d;
    use tessera_sdk::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};

    #[test]
    fn cosine_directions_are_unit_and_in_the_hemisphere() {
        let normals = [
            Vec3::X,
            Vec3::NEG_Y,
            Vec3::Z,
            Vec3::NEG_Z,
            Vec3::new(0.3, -0.5, 0.8).normalize(),
        ];
        for n in normals {
            for i in 0..4096 {
                let d = cosine_hemisphere(n, sample_2d(1, i, 0, 0));
                assert!((d.length() - 1.0).abs() < 1e-5, "{n}: |{d}| != 1");
                assert!(d.dot(n) >= -1e-6, "{n}: {d} below the hemisphere");
            }
        }
    }

    #[test]
    fn cosine_directions_have_the_cosine_distribution() {
        // Density cos θ / π: E[cos θ] = 2/3 and P(cos θ > c) = 1 - c² (so 0.75 for c = 0.5).
        let n = Vec3::new(-0.6, 0.0, 0.8);
        let count = 100_000u32;
        let (mut sum, mut above) = (0.0f64, 0u32);
        for i in 0..count {
            let c = cosine_hemisphere(n, sample_2d(5, i, 0, 0)).dot(n);
            sum += f64::from(c);
            above += u32::from(c > 0.5);
        }
        let mean = sum / f64::from(count);
        let p = f64::from(above) / f64::from(count);
        assert!((mean - 2.0 / 3.0).abs() < 0.005, "E[cos] = {mean}");
        assert!((p - 0.75).abs() < 0.005, "P(cos > 0.5) = {p}");
    }

    fn params(samples: i64, radius: f64, mode: &str) -> Vec<ParamValue> {
        vec![
            ParamValue {
                name: "samples".into(),
                value: Value::Int(samples),
            },
            ParamValue {
                name: "radius".into(),
                value: Value::Float(radius),
            },
            ParamValue {
                name: "mode".into(),
                value: Value::Text(mode.into()),
            },
        ]
    }

    fn invalid_key(p: &[ParamValue]) -> Option<String> {
        match create(&Params(p)) {
            Err(PluginError::InvalidParam { key, .. }) => Some(key.to_string()),
            Err(e) => panic!("expected InvalidParam, got {e}"),
            Ok(_) => None,
        }
    }

    #[test]
    fn constructor_refuses_bad_parameters_with_their_key() {
        assert_eq!(
            invalid_key(&params(0, 1.0, "ao")).as_deref(),
            Some("samples")
        );
        assert_eq!(
            invalid_key(&params(1025, 1.0, "ao")).as_deref(),
            Some("samples")
        );
        assert_eq!(
            invalid_key(&params(1, 0.0, "ao")).as_deref(),
            Some("radius")
        );
        assert_eq!(
            invalid_key(&params(1, -2.0, "ao")).as_deref(),
            Some("radius")
        );
        assert_eq!(
            invalid_key(&params(1, f64::INFINITY, "ao")).as_deref(),
            Some("radius")
        );
        assert_eq!(invalid_key(&params(1, 1.0, "AO")).as_deref(), Some("mode"));
        assert_eq!(invalid_key(&params(1, 1.0, "normals")), None);
        assert_eq!(invalid_key(&params(1024, 0.01, "ao")), None);
    }

    #[test]
    fn manifest_declares_null_ray_handling_and_its_defaults_build_the_stage() {
        let m = manifest();
        assert_eq!(m.name.as_str(), "example-ao-shade");
        assert_eq!(m.stage, StageKind::Shade);
        assert!(m.capabilities.contains(Capabilities::HANDLES_NULL_RAYS));
        let defaults: Vec<ParamValue> = m
            .params
            .iter()
            .map(|s| ParamValue {
                name: s.name.clone(),
                value: s.default.clone(),
            })
            .collect();
        let stage = create(&Params(&defaults)).expect("defaults are valid");
        assert_eq!(
            (stage.samples, stage.radius, stage.mode),
            (1, 1.0, Mode::Ao)
        );
    }

    // --- A fake engine: a floor y = 0 facing up and, optionally, a ceiling y = h facing down. ---

    /// Distance along (o, d) to the closest of the floor and the ceiling at `ceiling`, if any.
    fn fake_hit(ceiling: f32, o: Vec3, d: Vec3) -> Option<f32> {
        let floor = (d.y < 0.0 && o.y > 0.0).then(|| -o.y / d.y);
        let ceiling =
            (d.y > 0.0 && o.y < ceiling && ceiling.is_finite()).then(|| (ceiling - o.y) / d.y);
        match (floor, ceiling) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// The floor and a ceiling at height `ceiling` (infinite: none); normals face the ray.
    fn scene(ceiling: f32) -> FakeEngine {
        FakeEngine::new()
            .hit(move |o, d| fake_hit(ceiling, o, d))
            .normal(|_, _| Vec3::Y)
    }

    fn frame(frame: u32) -> FrameBuilder {
        FrameBuilder::new(64, 64).seed(11).frame(frame)
    }

    /// A tile whose rays start at height 0.25 above pixel (x, y) (1/100 world unit per pixel)
    /// and point down at the floor, traced like a Trace stage would.
    fn traced_tile(ctx: &FrameContext, width: u32, height: u32) -> Box<Tile> {
        let mut tile = Tile::empty();
        (tile.index, tile.x0, tile.y0, tile.width, tile.height) = (0, 0, 0, width, height);
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            for lane in (0..LANES).filter(|l| inside & (1 << l) != 0) {
                let (x, y) = tile.pixel(pack, lane);
                let origin = Vec3::new(x as f32 * 0.01, 0.25, y as f32 * 0.01);
                tile.rays[pack].set(lane, origin, Vec3::NEG_Y);
            }
            let (rays, hits) = (&tile.rays[pack], &mut tile.hits[pack]);
            ctx.engine.trace(rays, hits, inside);
        }
        tile
    }

    fn mean_grey(tile: &Tile) -> f64 {
        let (mut sum, mut n) = (0.0f64, 0u32);
        for s in &tile.samples {
            for lane in (0..LANES).filter(|l| s.has_sample & (1 << l) != 0) {
                sum += f64::from(s.get(lane).x);
                n += 1;
            }
        }
        sum / f64::from(n)
    }

    #[test]
    fn open_floor_is_unoccluded_and_a_low_ceiling_blocks_the_analytic_fraction() {
        let stage = create(&Params(&params(16, 1.0, "ao"))).unwrap();
        let framebuffer = TestFramebuffer::new(64, 64);
        let open = scene(f32::INFINITY);
        let ctx = frame(0).context(&open, &framebuffer);
        let mut tile = traced_tile(&ctx, 32, 32);
        stage.process_tile(&ctx, &mut tile).unwrap();
        assert!(tile.samples.iter().all(|s| s.has_sample == ALL_LANES));
        assert_eq!(mean_grey(&tile), 1.0);

        // Ceiling at 0.5, radius 1: a ray at angle θ to the normal reaches it within the radius
        // iff cos θ > 0.5, which for cosine-distributed rays has probability 1 - 0.5² = 0.75.
        // 1024 pixels x 16 rays: standard error 0.0034, tolerance 0.02.
        let low = scene(0.5);
        let ctx = frame(0).context(&low, &framebuffer);
        let mut tile = traced_tile(&ctx, 32, 32);
        stage.process_tile(&ctx, &mut tile).unwrap();
        let ao = mean_grey(&tile);
        assert!((ao - 0.25).abs() < 0.02, "mean AO {ao}, expected 0.25");
        for s in &tile.samples {
            let rgb = s.get(0);
            assert!(rgb.x == rgb.y && rgb.y == rgb.z, "not grey: {rgb}");
        }

        // A radius shorter than the ceiling's distance sees nothing.
        let short = create(&Params(&params(4, 0.4, "ao"))).unwrap();
        short.process_tile(&ctx, &mut tile).unwrap();
        assert_eq!(mean_grey(&tile), 1.0);
    }

    #[test]
    fn null_lanes_get_no_sample_and_misses_are_white_or_black() {
        let open = scene(f32::INFINITY);
        let framebuffer = TestFramebuffer::new(64, 64);
        let ctx = frame(3).context(&open, &framebuffer);
        // A 5x3 edge tile: lanes outside the image stay NULL from Tile::empty.
        let mut tile = traced_tile(&ctx, 5, 3);
        tile.rays[0].set_null(1);
        tile.rays[1].set(2, Vec3::new(0.0, 0.25, 0.0), Vec3::Y); // looks up: a miss
        let inside = tile.inside_mask(1);
        let (rays, hits) = (&tile.rays[1], &mut tile.hits[1]);
        ctx.engine.trace(rays, hits, inside);
        tile.samples = [SamplePack {
            color: [[9.0; 4]; 3],
            has_sample: ALL_LANES,
        }; PACKS_PER_TILE];

        for (mode, miss, hit) in [
            ("ao", Vec3::ONE, Vec3::ONE),
            ("normals", Vec3::ZERO, Vec3::new(0.5, 1.0, 0.5)),
        ] {
            let stage = create(&Params(&params(2, 1.0, mode))).unwrap();
            stage.process_tile(&ctx, &mut tile).unwrap();
            assert_eq!(
                tile.samples[0].has_sample, 0b1101,
                "{mode}: NULL lane 1 sampled"
            );
            assert_eq!(tile.samples[1].get(2), miss, "{mode}: miss");
            assert_eq!(tile.samples[0].get(0), hit, "{mode}: hit");
            let sampled: u32 = tile.samples.iter().map(|s| s.has_sample.count_ones()).sum();
            assert_eq!(
                sampled,
                5 * 3 - 1,
                "{mode}: only in-image live lanes carry samples"
            );
        }
    }

    #[test]
    fn samples_depend_only_on_seed_pixel_frame_and_dimension() {
        let low = scene(0.5);
        let framebuffer = TestFramebuffer::new(64, 64);
        let stage = create(&Params(&params(3, 1.0, "ao"))).unwrap();
        let run = |f| {
            let ctx = frame(f).context(&low, &framebuffer);
            let mut tile = traced_tile(&ctx, 32, 32);
            stage.process_tile(&ctx, &mut tile).unwrap();
            tile.samples
        };
        assert_eq!(run(4), run(4));
        assert_ne!(run(4), run(5));
    }

    #[test]
    fn a_whole_frame_under_a_low_ceiling_has_the_analytic_mean() {
        // The camera sits between the floor and the ceiling at 0.5 and looks straight down: every
        // pixel sees the floor, whose AO is 0.25 (see above). 4096 pixels x 16 rays: standard
        // error 0.0024, tolerance 0.02.
        let mut stage = create(&Params(&params(16, 1.0, "ao"))).unwrap();
        let low = scene(0.5);
        let framebuffer = TestFramebuffer::new(64, 64);
        let ctx = frame(0)
            .look_at(Vec3::new(0.0, 0.25, 0.0), Vec3::ZERO, 60.0)
            .context(&low, &framebuffer);
        let samples = run_frame(&mut stage, StageKind::Shade, &ctx).unwrap();
        assert_eq!(samples.count(), 64 * 64);
        let ao = samples.mean().unwrap();
        assert!((ao.x - 0.25).abs() < 0.02, "mean AO {ao}, expected 0.25");
        assert!(ao.x == ao.y && ao.y == ao.z, "not grey: {ao}");
    }
}
