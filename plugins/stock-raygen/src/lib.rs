//! Provides the stock RayGeneration stage: one jittered primary ray per pixel per frame, exactly
//! as thesis 7.1/7.2 build them (camera axes, step vectors, view-plane top-left corner).
//!
//! Its one parameter, `jitter`, is declared in [`manifest`]; `tessera plugins stock-raygen` and
//! `docs/plugins.md` print the table generated from that declaration.
//!
//! ```text
//! tessera render --raygen stock-raygen --set raygen.jitter=false
//! tessera render assets/scenes/cornell.toml --set jitter_sampler=sobol
//! ```
//!
//! Deviation from the thesis's printed formulas: they add `Rand() * 2 * v_X` (and
//! `(1 + Rand()) * 2 * v_X`) to the pack position, which would scatter a pixel's ray over two
//! pixels and into the neighbouring pack. The prose says a ray is jittered "inside the area of the
//! pixel", so lane `l` uses `(dx + Rand()) * v_X` with `dx = l & 1` (and likewise for y).

use tessera_sdk::prelude::*;

/// The stock RayGeneration.
pub struct StockRayGen {
    jitter: bool,
    sequence: SamplerKind,
}

impl TileStage for StockRayGen {
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        let info = &ctx.info;
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            let rays = &mut tile.rays[pack];
            for lane in 0..LANES {
                if inside & (1 << lane) == 0 {
                    rays.set_null(lane);
                    continue;
                }
                let (x, y) = lane_pixel(tile.x0, tile.y0, pack, lane);
                let (origin, direction) = if self.jitter {
                    info.jittered_primary_ray_with(self.sequence, x, y)
                } else {
                    info.camera.primary_ray(x as f32 + 0.5, y as f32 + 0.5)
                };
                rays.set(lane, origin, direction);
            }
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new(
        "stock-raygen",
        env!("CARGO_PKG_VERSION"),
        StageKind::RayGeneration,
    )
    .doc("One jittered primary ray per pixel and frame (thesis 7.1/7.2).")
    .param(
        "jitter",
        Value::Bool(true),
        "Jitter each ray uniformly inside its pixel; false shoots through pixel centres.",
    )
    .param(
        "jitter_sampler",
        Value::Text("independent".into()),
        "Sequence of the jitter: independent (the thesis's Rand()) or sobol (stratified: \
         a pixel's first 2^k frames cover it as a (0,k,2)-net).",
    )
    .example(
        "tessera render assets/scenes/cornell.toml --set raygen.jitter=false",
        "Pixel-centre rays: no jitter noise, aliased edges.",
    )
    .example(
        "tessera render assets/scenes/cornell.toml --set jitter_sampler=sobol",
        "Stratified (Sobol) jitter: edges converge faster than with independent jitter.",
    )
    .build()
}

/// Builds the stage from its parameters.
pub fn create(params: &Params<'_>) -> Result<StockRayGen, PluginError> {
    Ok(StockRayGen {
        jitter: params.bool("jitter")?,
        sequence: params.sampler("jitter_sampler")?,
    })
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};

    fn stage(jitter: bool, sampler: &str) -> StockRayGen {
        let p = [
            ParamValue {
                name: "jitter".into(),
                value: Value::Bool(jitter),
            },
            ParamValue {
                name: "jitter_sampler".into(),
                value: Value::Text(sampler.into()),
            },
        ];
        create(&Params(&p)).unwrap()
    }

    #[test]
    fn every_pixel_gets_the_jittered_primary_ray_of_its_sampler() {
        let (engine, fb) = (FakeEngine::new(), TestFramebuffer::new(45, 33));
        let ctx = FrameBuilder::new(45, 33)
            .frame(5)
            .seed(3)
            .context(&engine, &fb);
        for (name, kind) in [
            ("independent", SamplerKind::Independent),
            ("sobol", SamplerKind::Sobol),
        ] {
            let out = run_frame(&mut stage(true, name), StageKind::RayGeneration, &ctx).unwrap();
            for y in 0..33 {
                for x in 0..45 {
                    let (o, d) = ctx.info.jittered_primary_ray_with(kind, x, y);
                    let px = out.pixel(x, y);
                    assert_eq!((px.origin, px.direction), (o, d), "{name} ({x}, {y})");
                }
            }
        }
    }

    #[test]
    fn orthographic_and_filtered_cameras_reach_the_rays() {
        // An orthographic camera with Mitsuba's gaussian filter, and a perspective one with a
        // near clip and a tent filter: every ray is the sdk helper's, and the projection shows
        // (orthographic: one direction, per-pixel origins; near clip: origins off the eye).
        let (engine, fb) = (FakeEngine::new(), TestFramebuffer::new(20, 12));
        let v = |x, y, z| Vec3f { x, y, z };
        let ortho = CameraInfo {
            top_left: v(-1.0, 0.6, 0.0),
            step_x: v(0.1, 0.0, 0.0),
            step_y: v(0.0, -0.1, 0.0),
            projection: PROJECTION_ORTHOGRAPHIC,
            direction: v(0.0, 0.0, -1.0),
            filter: PixelFilterInfo::gaussian(0.5),
            ..CameraInfo::default()
        };
        let near = CameraInfo {
            position: v(0.0, 0.0, 3.0),
            top_left: v(-1.0, 0.6, 2.0),
            step_x: v(0.1, 0.0, 0.0),
            step_y: v(0.0, -0.1, 0.0),
            near_clip: 0.5,
            filter: PixelFilterInfo::tent(1.0),
            ..CameraInfo::default()
        };
        for camera in [ortho, near] {
            let mut outside = 0;
            let ctx = FrameBuilder::new(20, 12)
                .camera(camera)
                .context(&engine, &fb);
            let out = run_frame(
                &mut stage(true, "independent"),
                StageKind::RayGeneration,
                &ctx,
            )
            .unwrap();
            for y in 0..12 {
                for x in 0..20 {
                    let (o, d) = ctx.info.jittered_primary_ray(x, y);
                    let px = out.pixel(x, y);
                    assert_eq!((px.origin, px.direction), (o, d), "({x}, {y})");
                    if camera.projection == PROJECTION_ORTHOGRAPHIC {
                        assert_eq!(d, Vec3::NEG_Z);
                        assert_eq!(o.z, 0.0);
                        // The gaussian's offset leaves the pixel about a third of the time.
                        let dx = (o.x + 1.0) / 0.1 - (x as f32 + 0.5);
                        outside += usize::from(dx.abs() > 0.5);
                    } else {
                        // Half way to the view plane at depth 1: z = 3 - 0.5.
                        assert!((o.z - 2.5).abs() < 1e-6, "{o}");
                    }
                }
            }
            if camera.projection == PROJECTION_ORTHOGRAPHIC {
                // 240 pixels, P(|dx| > 0.5) = 0.32 for stddev 0.5: expect ~76, fewer than 30
                // is a 9-sigma event.
                assert!(outside > 30, "{outside} of 240 offsets outside the pixel");
            }
        }
    }

    #[test]
    fn without_jitter_rays_go_through_pixel_centres_and_outside_lanes_stay_null() {
        let (engine, fb) = (FakeEngine::new(), TestFramebuffer::new(33, 33));
        let ctx = FrameBuilder::new(33, 33).context(&engine, &fb);
        let s = stage(false, "independent");
        let mut tile = ctx.tile(3); // pixel (32, 32) alone
        ctx.process_tile(&s, &mut tile).unwrap();
        let (o, d) = ctx.info.camera.primary_ray(32.5, 32.5);
        assert_eq!((tile.rays[0].origin(0), tile.rays[0].direction(0)), (o, d));
        assert!((1..LANES).all(|l| tile.rays[0].is_null(l)));
        assert!((1..PACKS_PER_TILE).all(|p| tile.rays[p].live_mask() == 0));
    }
}
