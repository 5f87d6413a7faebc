//! Provides an example third-party RayGeneration stage: one primary ray per pixel per frame,
//! jittered *stratified over frames*, with optional thin-lens depth of field.
//!
//! Each pixel is split into an `s` x `s` grid of cells (`s` = `strata`). Frame `f` puts the
//! pixel's ray into cell `perm(f mod s²)`, where `perm` is a permutation of the s² cells that
//! differs per pixel and per cycle of s² frames, and jitters it uniformly inside that cell. So
//! every s² consecutive frames (starting at a multiple of s²) visit every cell of every pixel
//! exactly once, which converges faster than independent jitter; each pixel has its own order,
//! so neighbouring pixels do not form a visible pattern. With `strata = 1` it is plain jitter.
//!
//! With `aperture > 0` the camera is a thin lens of that radius: each ray starts at a point of
//! the lens disk (in the plane of the step vectors) and passes through the point where the
//! pinhole ray meets the *focus plane*, the plane at `focus_distance` along the view direction.
//! The view direction is the ray through the image centre,
//! `normalise(top_left + step_x*width/2 + step_y*height/2 - position)`. `focus_distance = 0`
//! means autofocus: in `begin_frame` the centre ray is traced and the focus plane goes through
//! its hit (through the view plane, at distance 1, if it misses).
//!
//! | parameter | type | default | meaning |
//! |---|---|---|---|
//! | `strata` | int | `4` | Cells per side of the pixel grid (1..=64); s² frames visit every cell once. |
//! | `aperture` | float | `0.0` | Lens radius in world units; `0` is a pinhole camera. Must be >= 0. |
//! | `focus_distance` | float | `0.0` | Distance of the focus plane along the view direction, world units; `0` autofocuses on the centre pixel's hit. Must be >= 0. |
//!
//! ```text
//! tessera render --raygen example-stratified-raygen --plugin-dir examples/third-party-plugin/target/debug \
//!     --set raygen.strata=8 --set raygen.aperture=0.05 --frames 64
//! ```
//!
//! Random numbers (all from `tessera_sdk::sampler`, so a render is the same for any thread count):
//! dimension [`DIM_STRATUM`] keys the cell permutation, [`DIM_CELL_JITTER`] (+1) jitters inside the
//! cell, [`DIM_LENS`] (+1) picks the lens point. All lie in the range the sampler gives the
//! RayGeneration slot (`stage_dimension(StageKind::RayGeneration, i)`, from `DIM_PLUGIN_BASE`);
//! a Shade such as the companion `example-ao-shade` draws from its own range, so the two do
//! not correlate. Lanes outside the image are NULL rays; in-image lanes always get a ray, so the
//! plugin does not declare `EMITS_NULL_RAYS` and works with the stock Trace and Shade.

use tessera_sdk::glam::Vec2;
use tessera_sdk::prelude::*;
use tessera_sdk::sampler::hash4;

/// Dimension whose hash keys the per-pixel cell permutation (with the cycle index `f / s²` in the
/// frame slot, so each cycle of s² frames has its own order).
pub const DIM_STRATUM: u32 = stage_dimension(StageKind::RayGeneration, 0);
/// First of the two dimensions of the jitter inside the cell.
pub const DIM_CELL_JITTER: u32 = stage_dimension(StageKind::RayGeneration, 1);
/// First of the two dimensions of the lens sample.
pub const DIM_LENS: u32 = stage_dimension(StageKind::RayGeneration, 3);

/// Largest accepted `strata` (64² = 4096 cells).
pub const MAX_STRATA: i64 = 64;

/// Permutes `i` in `0..n` by a bijection of `0..n` chosen by `key` (Kensler, "Correlated
/// Multi-Jittered Sampling", 2013: a hash that is a bijection on the next power of two, plus
/// cycle-walking back into `0..n`).
///
/// # Panics
/// In debug builds, if `n == 0` or `i >= n`.
#[must_use]
pub fn permute(mut i: u32, n: u32, key: u32) -> u32 {
    debug_assert!(n > 0 && i < n, "permute({i}, {n})");
    let mut w = n - 1;
    w |= w >> 1;
    w |= w >> 2;
    w |= w >> 4;
    w |= w >> 8;
    w |= w >> 16;
    loop {
        i ^= key;
        i = i.wrapping_mul(0xe170_893d);
        i ^= key >> 16;
        i ^= (i & w) >> 4;
        i ^= key >> 8;
        i = i.wrapping_mul(0x0929_eb3f);
        i ^= key >> 23;
        i ^= (i & w) >> 1;
        i = i.wrapping_mul(1 | key >> 27);
        i = i.wrapping_mul(0x6935_fa69);
        i ^= (i & w) >> 11;
        i = i.wrapping_mul(0x74dc_b303);
        i ^= (i & w) >> 2;
        i = i.wrapping_mul(0x9e50_1cc3);
        i ^= (i & w) >> 2;
        i = i.wrapping_mul(0xc860_a3df);
        i &= w;
        i ^= i >> 5;
        if i < n {
            break;
        }
    }
    (i + key % n) % n
}

/// The cell `(cx, cy)`, each in `0..strata`, of pixel `pixel` in frame `frame`.
///
/// Over the frames `c*s² .. (c+1)*s²` of any cycle `c` every cell comes up exactly once.
#[must_use]
pub fn stratum(seed: u64, pixel: u32, frame: u32, strata: u32) -> (u32, u32) {
    let cells = strata * strata;
    let cycle = frame / cells;
    let key = hash4(seed, pixel, cycle, DIM_STRATUM) as u32;
    let cell = permute(frame % cells, cells, key);
    (cell % strata, cell / strata)
}

/// Maps two uniform numbers in [0, 1) to the unit disk, area-preserving and with little
/// distortion (Shirley and Chiu's concentric map).
#[must_use]
pub fn concentric_disk(u: [f32; 2]) -> Vec2 {
    let a = 2.0 * u[0] - 1.0;
    let b = 2.0 * u[1] - 1.0;
    if a == 0.0 && b == 0.0 {
        return Vec2::ZERO;
    }
    let quarter = std::f32::consts::FRAC_PI_4;
    let (r, phi) = if a.abs() > b.abs() {
        (a, quarter * (b / a))
    } else {
        (b, 2.0 * quarter - quarter * (a / b))
    };
    Vec2::new(r * phi.cos(), r * phi.sin())
}

/// A thin lens in world space.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lens {
    /// Unit view direction (through the image centre).
    pub view: Vec3,
    /// Unit vector along `step_x` (one axis of the lens disk).
    pub right: Vec3,
    /// Unit vector along `step_y` (the other axis).
    pub down: Vec3,
    /// Lens radius, world units (> 0).
    pub aperture: f32,
    /// Distance of the focus plane from the camera along `view`, world units (> 0).
    pub focus: f32,
}

impl Lens {
    /// The thin-lens ray for the pinhole ray (`origin`, `direction`) and lens sample `u`.
    ///
    /// The ray starts on the lens disk and passes through the point where the pinhole ray meets
    /// the focus plane. Its direction is scaled to the pinhole direction's depth along `view`, so
    /// hit distances keep the units of a pinhole ray.
    #[must_use]
    pub fn ray(&self, origin: Vec3, direction: Vec3, u: [f32; 2]) -> (Vec3, Vec3) {
        // Positive for every ray through the view plane (it lies in front of the camera).
        let depth = direction.dot(self.view);
        let scale = self.focus / depth;
        let on_focus_plane = origin + direction * scale;
        let l = concentric_disk(u) * self.aperture;
        let lens_origin = origin + l.x * self.right + l.y * self.down;
        (lens_origin, (on_focus_plane - lens_origin) / scale)
    }
}

/// The example's RayGeneration stage.
pub struct StratifiedRayGen {
    strata: u32,
    aperture: f32,
    focus_distance: f32,
    /// The lens of the current frame (set in `begin_frame` when `aperture > 0`).
    lens: Option<Lens>,
}

/// Distance along `view` of the scene point hit by the ray (`origin`, `centre`), or 1 (the view
/// plane) if it hits nothing.
fn autofocus(engine: &EngineHandle, origin: Vec3, centre: Vec3, view: Vec3) -> f32 {
    let mut rays = RayPack::NULL;
    rays.set(0, origin, centre);
    let mut hits = HitPack::default();
    engine.trace(&rays, &mut hits, 0b0001);
    let t = hits.t[0];
    if hits.valid & 1 != 0 && t.is_finite() && t > 0.0 {
        t * centre.dot(view)
    } else {
        1.0
    }
}

impl TileStage for StratifiedRayGen {
    fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
        if self.aperture == 0.0 {
            self.lens = None;
            return Ok(());
        }
        let info = &ctx.info;
        let camera = &info.camera;
        if camera.projection != PROJECTION_PERSPECTIVE {
            return Err(PluginError::failed(
                "the thin lens (aperture > 0) needs a perspective camera",
            ));
        }
        let (origin, centre) =
            camera.primary_ray(info.width as f32 * 0.5, info.height as f32 * 0.5);
        let degenerate = || PluginError::failed("camera: degenerate view or step vectors");
        let view = centre.try_normalize().ok_or_else(degenerate)?;
        let right = Vec3::from(camera.step_x)
            .try_normalize()
            .ok_or_else(degenerate)?;
        let down = Vec3::from(camera.step_y)
            .try_normalize()
            .ok_or_else(degenerate)?;
        let focus = if self.focus_distance > 0.0 {
            self.focus_distance
        } else {
            autofocus(&ctx.engine, origin, centre, view)
        };
        self.lens = Some(Lens {
            view,
            right,
            down,
            aperture: self.aperture,
            focus,
        });
        Ok(())
    }

    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
        if self.aperture > 0.0 && self.lens.is_none() {
            return Err(PluginError::failed(
                "process_tile called before begin_frame",
            ));
        }
        let info = &ctx.info;
        let s = self.strata as f32;
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            for lane in 0..LANES {
                if inside & (1 << lane) == 0 {
                    tile.rays[pack].set_null(lane);
                    continue;
                }
                let (x, y) = tile.pixel(pack, lane);
                let pixel = y * info.width + x;
                let (cx, cy) = stratum(info.seed, pixel, info.frame, self.strata);
                let [jx, jy] = sample_2d(info.seed, pixel, info.frame, DIM_CELL_JITTER);
                // The stratified jitter, warped by the camera's pixel filter (`x + u` for the
                // box filter).
                let u = [(cx as f32 + jx) / s, (cy as f32 + jy) / s];
                let (sx, sy) = info.camera.pixel_sample(x, y, u);
                let (mut origin, mut direction) = info.camera.primary_ray(sx, sy);
                if let Some(lens) = &self.lens {
                    let u = sample_2d(info.seed, pixel, info.frame, DIM_LENS);
                    (origin, direction) = lens.ray(origin, direction, u);
                }
                tile.rays[pack].set(lane, origin, direction);
            }
        }
        Ok(())
    }
}

/// The manifest of this plugin.
pub fn manifest() -> PluginManifest {
    ManifestBuilder::new(
        "example-stratified-raygen",
        env!("CARGO_PKG_VERSION"),
        StageKind::RayGeneration,
    )
    .doc(
        "Example third-party RayGeneration: jitter stratified over frames (every s² frames visit \
         each of a pixel's s x s cells once) and optional thin-lens depth of field.",
    )
    .param(
        "strata",
        Value::Int(4),
        "Cells per side of the pixel grid (1..=64); s² frames visit every cell once.",
    )
    .param(
        "aperture",
        Value::Float(0.0),
        "Lens radius in world units; 0 is a pinhole camera.",
    )
    .param(
        "focus_distance",
        Value::Float(0.0),
        "Distance of the focus plane along the view direction (world units); 0 autofocuses on \
         the centre pixel's hit.",
    )
    .build()
}

/// Builds the stage from its parameters; refuses `strata` outside 1..=64 and a negative or
/// non-finite `aperture` or `focus_distance`.
pub fn create(params: &Params<'_>) -> Result<StratifiedRayGen, PluginError> {
    let strata = params.int("strata")?;
    if !(1..=MAX_STRATA).contains(&strata) {
        return Err(PluginError::invalid(
            "strata",
            format!("{strata} is outside 1..={MAX_STRATA}"),
        ));
    }
    let non_negative = |key: &str| -> Result<f32, PluginError> {
        let v = params.float(key)?;
        if v.is_finite() && v >= 0.0 {
            Ok(v as f32)
        } else {
            Err(PluginError::invalid(
                key,
                format!("{v} is negative or not finite"),
            ))
        }
    };
    let aperture = non_negative("aperture")?;
    let focus_distance = non_negative("focus_distance")?;
    Ok(StratifiedRayGen {
        strata: strata as u32,
        aperture,
        focus_distance,
        lens: None,
    })
}

tessera_sdk::export_stage!(manifest: manifest, create: create);

#[cfg(test)]
mod tests {
    use super::*;
    use tessera_sdk::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};

    #[test]
    fn permute_is_a_bijection_for_every_size_and_key() {
        for n in (1..=300).chain([1024, 4095, 4096]) {
            for key in [0u32, 1, 0xdead_beef, u32::MAX] {
                let mut seen = vec![false; n as usize];
                for i in 0..n {
                    let j = permute(i, n, key);
                    assert!(j < n, "permute({i}, {n}, {key:#x}) = {j}");
                    assert!(!seen[j as usize], "permute(_, {n}, {key:#x}) repeats {j}");
                    seen[j as usize] = true;
                }
            }
        }
    }

    #[test]
    fn every_cycle_of_s2_frames_visits_every_cell_of_a_pixel_once() {
        for strata in [1u32, 2, 3, 4, 7, 64] {
            let cells = strata * strata;
            for pixel in [0u32, 1, 77, 640 * 480 - 1] {
                for cycle in 0..3 {
                    let mut seen = vec![false; cells as usize];
                    for frame in cycle * cells..(cycle + 1) * cells {
                        let (cx, cy) = stratum(9, pixel, frame, strata);
                        assert!(cx < strata && cy < strata);
                        let cell = (cy * strata + cx) as usize;
                        assert!(!seen[cell], "s={strata} pixel {pixel}: cell {cell} twice");
                        seen[cell] = true;
                    }
                }
            }
        }
    }

    #[test]
    fn neighbouring_pixels_visit_their_cells_in_different_orders() {
        let order =
            |pixel| -> Vec<(u32, u32)> { (0..16).map(|f| stratum(0, pixel, f, 4)).collect() };
        let first = order(0);
        let same = (1..100).filter(|&p| order(p) == first).count();
        assert_eq!(same, 0, "{same} of 99 pixels share pixel 0's cell order");
        // And the order changes from one cycle to the next.
        let next: Vec<_> = (16..32).map(|f| stratum(0, 0, f, 4)).collect();
        assert_ne!(first, next);
    }

    #[test]
    fn concentric_disk_stays_in_the_unit_disk_and_fills_it_evenly() {
        let n = 64;
        let mut inner = 0;
        for i in 0..n {
            for j in 0..n {
                let u = [(i as f32 + 0.5) / n as f32, (j as f32 + 0.5) / n as f32];
                let p = concentric_disk(u);
                assert!(p.length() <= 1.0 + 1e-6, "{u:?} -> {p}");
                if p.length() < std::f32::consts::FRAC_1_SQRT_2 {
                    inner += 1;
                }
            }
        }
        // Area-preserving: the disk of radius 1/sqrt(2) holds half the points (within 2 %).
        let fraction = inner as f32 / (n * n) as f32;
        assert!((fraction - 0.5).abs() < 0.02, "inner fraction {fraction}");
        assert_eq!(concentric_disk([0.5, 0.5]), Vec2::ZERO);
    }

    #[test]
    fn thin_lens_rays_of_one_pixel_meet_on_the_focus_plane() {
        let lens = Lens {
            view: Vec3::NEG_Z,
            right: Vec3::X,
            down: Vec3::NEG_Y,
            aperture: 0.1,
            focus: 3.0,
        };
        let origin = Vec3::new(0.0, 0.0, 5.0);
        let pinhole = Vec3::new(0.2, -0.1, -1.0);
        let target = origin + pinhole * 3.0;
        for u in [[0.5, 0.5], [0.0, 0.0], [0.9, 0.2], [0.3, 0.99]] {
            let (o, d) = lens.ray(origin, pinhole, u);
            assert!(
                (o - origin).length() <= 0.1 + 1e-6,
                "origin {o} off the lens"
            );
            assert!(
                (o - origin).dot(lens.view).abs() < 1e-6,
                "origin {o} off the lens plane"
            );
            // Same depth scale as the pinhole ray: t = 3 reaches the focus plane.
            assert!(
                (o + d * 3.0 - target).length() < 1e-5,
                "{u:?}: misses {target}"
            );
        }
        // The lens centre gives the pinhole ray itself.
        let (o, d) = lens.ray(origin, pinhole, [0.5, 0.5]);
        assert!((o - origin).length() < 1e-6 && (d - pinhole).length() < 1e-6);
    }

    fn params(strata: i64, aperture: f64, focus: f64) -> Vec<ParamValue> {
        vec![
            ParamValue {
                name: "strata".into(),
                value: Value::Int(strata),
            },
            ParamValue {
                name: "aperture".into(),
                value: Value::Float(aperture),
            },
            ParamValue {
                name: "focus_distance".into(),
                value: Value::Float(focus),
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
        assert_eq!(invalid_key(&params(0, 0.0, 0.0)).as_deref(), Some("strata"));
        assert_eq!(
            invalid_key(&params(65, 0.0, 0.0)).as_deref(),
            Some("strata")
        );
        assert_eq!(
            invalid_key(&params(-3, 0.0, 0.0)).as_deref(),
            Some("strata")
        );
        assert_eq!(
            invalid_key(&params(4, -0.01, 0.0)).as_deref(),
            Some("aperture")
        );
        assert_eq!(
            invalid_key(&params(4, f64::NAN, 0.0)).as_deref(),
            Some("aperture")
        );
        assert_eq!(
            invalid_key(&params(4, 0.0, -1.0)).as_deref(),
            Some("focus_distance")
        );
        assert_eq!(invalid_key(&params(1, 0.0, 0.0)), None);
        assert_eq!(invalid_key(&params(64, 0.5, 2.0)), None);
        // A missing parameter is refused too, not defaulted behind the host's back.
        assert_eq!(
            invalid_key(&params(4, 0.0, 0.0)[..1]).as_deref(),
            Some("aperture")
        );
    }

    #[test]
    fn manifest_defaults_build_the_stage() {
        let m = manifest();
        assert_eq!(m.name.as_str(), "example-stratified-raygen");
        assert_eq!(m.stage, StageKind::RayGeneration);
        assert_eq!(m.capabilities, Capabilities::NONE);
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
            (stage.strata, stage.aperture, stage.focus_distance),
            (4, 0.0, 0.0)
        );
    }

    // --- A fake engine: the plane z = 0, seen by a camera at z = 5 looking down -z. ---

    fn plane() -> FakeEngine {
        FakeEngine::new().hit(|o, d| (d.z < 0.0 && o.z > 0.0).then(|| -o.z / d.z))
    }

    /// A 40x36 frame (edge tiles are partly outside) from (0, 0, 5) looking down -z, 40 degrees.
    fn frame(frame: u32) -> FrameBuilder {
        FrameBuilder::new(40, 36).frame(frame).seed(3).look_at(
            Vec3::new(0.0, 0.0, 5.0),
            Vec3::ZERO,
            40.0,
        )
    }

    /// Asserts that the ray (o, d) of pixel (x, y) leaves the camera and passes through the
    /// pixel's cell of this frame.
    fn assert_in_cell(info: &FrameInfo, x: u32, y: u32, o: Vec3, d: Vec3) {
        let (cx, cy) = stratum(info.seed, y * info.width + x, info.frame, 4);
        assert_eq!(o, Vec3::from(info.camera.position));
        // Back to pixel coordinates: the ray lies in pixel (x, y), cell (cx, cy).
        let p = o + d - Vec3::from(info.camera.top_left);
        let sx = p.x / info.camera.step_x.x;
        let sy = p.y / info.camera.step_y.y;
        // (Tolerance for the round trip through world space.)
        let in_cell = |s: f32, pixel: u32, cell: u32| {
            let c = (s - pixel as f32) * 4.0 - cell as f32;
            (-1e-3..1.0 + 1e-3).contains(&c)
        };
        assert!(in_cell(sx, x, cx), "x of {x},{y}: {sx} not in cell {cx}");
        assert!(in_cell(sy, y, cy), "y of {x},{y}: {sy} not in cell {cy}");
    }

    #[test]
    fn in_image_lanes_get_rays_inside_their_cell_and_the_rest_stay_null() {
        let mut stage = create(&Params(&params(4, 0.0, 0.0))).unwrap();
        let (engine, framebuffer) = (plane(), TestFramebuffer::new(40, 36));
        let ctx = frame(5).context(&engine, &framebuffer);
        stage.begin_frame(&ctx).unwrap();
        // The bottom-right tile: 8x4 pixels inside the image.
        let mut tile = ctx.tile(3);
        assert_eq!((tile.x0, tile.y0, tile.width, tile.height), (32, 32, 8, 4));
        tile.rays = [RayPack {
            origin: [[1.0; 4]; 3],
            direction: [[1.0; 4]; 3],
        }; PACKS_PER_TILE];
        stage.process_tile(&ctx, &mut tile).unwrap();
        let info = &ctx.info;
        let mut live = 0;
        for pack in 0..PACKS_PER_TILE {
            let inside = tile.inside_mask(pack);
            for lane in 0..LANES {
                let rays = &tile.rays[pack];
                if inside & (1 << lane) == 0 {
                    assert!(
                        rays.is_null(lane),
                        "pack {pack} lane {lane} outside but not NULL"
                    );
                    continue;
                }
                live += 1;
                let (x, y) = tile.pixel(pack, lane);
                assert_in_cell(info, x, y, rays.origin(lane), rays.direction(lane));
            }
        }
        assert_eq!(live, 8 * 4);
    }

    #[test]
    fn every_pixel_of_a_frame_gets_a_ray_in_its_cell_that_sees_the_plane() {
        let mut stage = create(&Params(&params(4, 0.0, 0.0))).unwrap();
        let (engine, framebuffer) = (plane(), TestFramebuffer::new(40, 36));
        for f in [0, 7] {
            let ctx = frame(f).context(&engine, &framebuffer);
            let samples = run_frame(&mut stage, StageKind::RayGeneration, &ctx).unwrap();
            for y in 0..36 {
                for x in 0..40 {
                    let p = samples.pixel(x, y);
                    assert_in_cell(&ctx.info, x, y, p.origin, p.direction);
                    // The plane is 5 units ahead; directions reach the view plane at 1.
                    let t = p.t.expect("every ray sees the plane");
                    assert!((t - 5.0).abs() < 1e-4, "({x}, {y}): t = {t}");
                }
            }
            assert_eq!(samples.count(), 40 * 36);
        }
    }

    #[test]
    fn autofocus_puts_the_focus_plane_through_the_centre_hit() {
        let mut stage = create(&Params(&params(4, 0.05, 0.0))).unwrap();
        let (engine, framebuffer) = (plane(), TestFramebuffer::new(40, 36));
        let ctx = frame(0).context(&engine, &framebuffer);
        assert!(stage.process_tile(&ctx, &mut ctx.tile(3)).is_err());
        stage.begin_frame(&ctx).unwrap();
        let lens = stage.lens.expect("a lens for aperture > 0");
        assert!((lens.focus - 5.0).abs() < 1e-5, "focus {}", lens.focus);
        assert!((lens.view - Vec3::NEG_Z).length() < 1e-6);

        let mut fixed = create(&Params(&params(4, 0.05, 2.5))).unwrap();
        fixed.begin_frame(&ctx).unwrap();
        assert_eq!(fixed.lens.map(|l| l.focus), Some(2.5));
    }
}
