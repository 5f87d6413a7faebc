//! Provides the path-tracing kernel behind the `shade` service, specialised per effect set.
//!
//! From a primary hit: next-event estimation towards the frame's one light (weighted by the
//! light count L, thesis 6.2), BSDF-sampled bounces up to `max_depth` with Russian roulette,
//! one-sided emission, and the environment or background for escaping paths. With
//! `engine.hide_emitters` (Mitsuba's `hide_emitters`) camera rays pass through area emitters
//! and escaping camera rays are black. Mitsuba's `direct` integrator is `super::direct`. Area and environment lights
//! are combined with BSDF sampling by multiple importance sampling (power heuristic); since each
//! frame samples light `frame % L`, the light-selection probability in the weights is 1/L.
//!
//! The kernel is generic over five effect flags; [`select`] picks one of the 32 monomorphised
//! variants once per scene, so a switched-off effect costs nothing (no branch, no lookup).

use glam::Vec3;
use tessera_sdk::sampler::{PixelSample, DIM_PATH_BASE};
use tessera_sdk::warp;

use super::light::{area_pdf, direct_lights, power_heuristic, NeeQuery, ShadingFrame};
use super::{offset_ray_origin, Engine, Hit, Surface};
use crate::scene::Material;

/// Random-number dimensions used per path vertex.
pub(super) const DIMS_PER_BOUNCE: u32 = 8;

/// Signature of every kernel variant: (engine, pixel, frame, light, primary direction,
/// primary hit) -> (radiance, secondary rays traced).
pub type KernelFn = fn(&Engine, u32, u32, u32, Vec3, Option<Hit>) -> (Vec3, u64);

/// The kernel flags of an effect set (see [`select`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct KernelFlags {
    /// Shadow rays.
    pub shadows: bool,
    /// Environment map present (lookups and sampling).
    pub env: bool,
    /// Area lights sampled (MIS on emitter hits).
    pub area: bool,
    /// Bounces.
    pub indirect: bool,
    /// Materials other than Lambert (or an ambient term) present.
    pub general: bool,
    /// RenderGin's ray tracer ([`super::whitted`]) instead of the path tracer; `indirect` is
    /// then ignored (specular chains follow `max_depth`).
    pub whitted: bool,
    /// Some material has textures (evaluated per hit: [`crate::scene::Material::at`]).
    /// Implies `general`.
    pub textures: bool,
    /// Some material is one-sided ([`crate::scene::Material::two_sided`] false). Implies
    /// `general`.
    pub one_sided: bool,
}

impl KernelFlags {
    /// Whether the kernel needs the per-material extras (textures, one-sided surfaces): the
    /// `EXT` parameter of the kernels, compiled out of every other variant.
    pub fn ext(&self) -> bool {
        self.general && (self.textures || self.one_sided)
    }
}

impl KernelFlags {
    /// Every flag on: the unspecialised kernel, for the benchmark.
    pub const ALL: KernelFlags = KernelFlags {
        shadows: true,
        env: true,
        area: true,
        indirect: true,
        general: true,
        whitted: false,
        textures: true,
        one_sided: true,
    };
}

macro_rules! select_kernel {
    ($f:expr; $($s:literal $e:literal $a:literal $i:literal $g:literal),* $(,)?) => {
        match ($f.shadows, $f.env, $f.area, $f.indirect, $f.general) {
            $(($s, $e, $a, $i, $g) => radiance::<$s, $e, $a, $i, $g, false> as KernelFn,)*
        }
    };
}

macro_rules! select_ext_kernel {
    ($f:expr; $($s:literal $e:literal $a:literal $i:literal),* $(,)?) => {
        match ($f.shadows, $f.env, $f.area, $f.indirect) {
            $(($s, $e, $a, $i) => radiance::<$s, $e, $a, $i, true, true> as KernelFn,)*
        }
    };
}

/// The kernel variant for `flags`.
pub fn select(flags: KernelFlags) -> KernelFn {
    if flags.whitted {
        return super::whitted::select(flags);
    }
    if flags.ext() {
        return select_ext_kernel!(flags;
            false false false false, false false false true,
            false false true false, false false true true,
            false true false false, false true false true,
            false true true false, false true true true,
            true false false false, true false false true,
            true false true false, true false true true,
            true true false false, true true false true,
            true true true false, true true true true,
        );
    }
    select_kernel!(flags;
        false false false false false, false false false false true,
        false false false true false, false false false true true,
        false false true false false, false false true false true,
        false false true true false, false false true true true,
        false true false false false, false true false false true,
        false true false true false, false true false true true,
        false true true false false, false true true false true,
        false true true true false, false true true true true,
        true false false false false, true false false false true,
        true false false true false, true false false true true,
        true false true false false, true false true false true,
        true false true true false, true false true true true,
        true true false false false, true true false false true,
        true true false true false, true true false true true,
        true true true false false, true true true false true,
        true true true true false, true true true true true,
    )
}

/// Counts of effect code paths, for tests that prove a switched-off effect is never entered.
#[cfg(test)]
#[derive(Debug, Default)]
pub struct Counters {
    /// Shadow rays traced.
    pub shadow_rays: std::sync::atomic::AtomicU64,
    /// Environment-map lookups or samples.
    pub env: std::sync::atomic::AtomicU64,
    /// Area-light samples or MIS evaluations.
    pub area: std::sync::atomic::AtomicU64,
    /// Bounces.
    pub bounces: std::sync::atomic::AtomicU64,
    /// General (non-Lambert) BSDF evaluations.
    pub general: std::sync::atomic::AtomicU64,
}

/// Radiance arriving against the primary ray direction `d` whose closest hit is `first`;
/// returns it and the number of secondary rays traced. Finite for finite input.
#[allow(clippy::too_many_arguments)]
pub fn radiance<
    const SHADOWS: bool,
    const ENV: bool,
    const AREA: bool,
    const INDIRECT: bool,
    const GENERAL: bool,
    const EXT: bool,
>(
    engine: &Engine,
    pixel: u32,
    frame: u32,
    light: u32,
    d: Vec3,
    first: Option<Hit>,
) -> (Vec3, u64) {
    let scene = &engine.scene;
    let seed = engine.settings.seed;
    let sampler = engine.settings.sampler;
    let max_depth = if INDIRECT {
        engine.settings.max_depth
    } else {
        0
    };
    let rr_depth = engine.settings.rr_depth;
    let Some(mut dir) = d.try_normalize() else {
        return (Vec3::ZERO, 0);
    };
    // The path's numbers: what depends on (seed, pixel, frame) alone is hashed once.
    let numbers = sampler.pixel_sample(seed, pixel, frame);
    let select = engine.light_selection_pdf();
    let mut rays = 0u64;
    let mut radiance = Vec3::ZERO;
    let mut beta = Vec3::ONE;
    let hide_emitters = engine.settings.hide_emitters;
    let mut hit = if hide_emitters {
        skip_emitters(engine, dir, first, &mut rays)
    } else {
        first
    };
    // pdf of the BSDF sample that led here (0 = camera ray or delta: no MIS), and where it
    // started (the light-sampling pdf depends on the point: solid angle).
    let mut prev_pdf = 0.0f32;
    let mut prev_origin = Vec3::ZERO;
    // Product of the radiance scalings in beta from refractions (see `BsdfSample`).
    let mut radiance_scale = 1.0f32;
    let mut depth = 0u32;
    // The light sample numbers of the next vertex, drawn with the bounce (see below).
    let mut light_u: Option<[f32; 2]> = None;
    loop {
        let Some(h) = hit else {
            if !(hide_emitters && depth == 0) {
                add_escaped::<ENV>(engine, dir, depth, prev_pdf, select, beta, &mut radiance);
            }
            break;
        };
        let s = engine.surface_at_unit(dir, &h);
        let material = &scene.materials[s.material as usize];
        let textured;
        let material = if EXT && !material.textures.is_empty() {
            textured = material.at(engine.uv_at(&s));
            &textured
        } else {
            material
        };
        // One-sided emitters: light leaves only the front face (as in pbrt), so a light quad
        // just below a ceiling does not flood the thin gap above it (fireflies).
        if material.emission != Vec3::ZERO && s.front_face {
            let w = if AREA && prev_pdf > 0.0 {
                count!(engine, area);
                power_heuristic(prev_pdf, area_pdf(engine, prev_origin, h.prim, dir, h.t))
            } else {
                1.0
            };
            radiance += beta * material.emission * w;
        }
        if GENERAL && depth == 0 {
            radiance += beta * material.ambient;
        }

        // The shading frame: normal facing the incoming ray, except for dielectrics, which
        // need to know the outside (wo.z < 0 inside), and one-sided surfaces seen from their
        // back (wo.z < 0: black unless the BSDF transmits).
        let n = if GENERAL && engine.flip_frame::<EXT>(material, dir, &s) {
            -s.normal
        } else {
            s.normal
        };
        let frame_l = ShadingFrame::new(n);
        let wo = frame_l.to_local(-dir);
        let dim = DIM_PATH_BASE + depth * DIMS_PER_BOUNCE;
        let delta_only = GENERAL && material.bsdf.is_pure_delta();

        // Next-event estimation towards this frame's light; MIS with the bounce below, which
        // exists only before the last vertex. Mitsuba's depth rule lights no last vertex: its
        // last segment only collects the emission the previous BSDF sample hits.
        if !delta_only && (depth < max_depth || engine.settings.last_vertex_nee) {
            let q = NeeQuery {
                surface: &s,
                material,
                frame: &frame_l,
                wo,
                light,
                pixel,
                frame_index: frame,
                numbers: &numbers,
                dim,
                mis: depth < max_depth,
                bsdf_ratio: 1.0,
                u: light_u,
            };
            let (l, n_rays) = direct_lights::<SHADOWS, ENV, AREA, GENERAL>(engine, &q);
            radiance += beta * l;
            rays += n_rays;
        }

        if depth >= max_depth {
            break;
        }
        // Bounce. Its direction and the next vertex's light sample are one 4D point: the
        // one-bounce light they carry is a 4D integral, which a Sobol point stratifies
        // jointly where two 2D points pair their strata at random.
        let q4 = numbers.sample_4d(dim + 3);
        let u = [q4[0], q4[1]];
        light_u = Some([q4[2], q4[3]]);
        let bounce = Vertex {
            surface: &s,
            material,
            frame: &frame_l,
            wo,
        };
        let Some((wi, weight, pdf, delta)) =
            sample_bounce::<GENERAL>(engine, &bounce, &numbers, dim, u, &mut radiance_scale)
        else {
            break;
        };
        if !weight.is_finite() {
            break;
        }
        beta *= weight;
        if depth >= rr_depth {
            // Survival probability: the throughput without the refractions' radiance
            // scaling (which leaving the glass undoes), capped at 0.95, as Mitsuba 3's.
            let q = (beta.max_element() / radiance_scale).min(0.95);
            if q <= 0.0 || numbers.sample_1d(dim + 6) >= q {
                break;
            }
            beta /= q;
        }
        if beta == Vec3::ZERO {
            break;
        }
        let Some(origin) = leave::<GENERAL>(&s, material, wi) else {
            break;
        };
        count!(engine, bounces);
        rays += 1;
        hit = engine.accel().closest(origin, wi, f32::INFINITY);
        prev_pdf = if delta { 0.0 } else { pdf };
        prev_origin = origin;
        dir = wi;
        depth += 1;
    }
    if !radiance.is_finite() {
        return (Vec3::ZERO, rays);
    }
    (radiance.max(Vec3::ZERO), rays)
}

/// Adds to `radiance` what a path escaping along `dir` after `depth` bounces gathers (with
/// throughput `beta`): the environment, weighted by MIS against its light sample (chosen with
/// probability `select`) after a BSDF sample of pdf `prev_pdf`, or the constant background.
#[inline(always)]
fn add_escaped<const ENV: bool>(
    engine: &Engine,
    dir: Vec3,
    depth: u32,
    prev_pdf: f32,
    select: f32,
    beta: Vec3,
    radiance: &mut Vec3,
) {
    let scene = &engine.scene;
    if ENV {
        count!(engine, env);
        if let Some(env) = &scene.environment {
            if depth == 0 {
                *radiance += beta * env.radiance(dir);
            } else {
                let w = if prev_pdf > 0.0 && engine.env_light.is_some() {
                    power_heuristic(prev_pdf, env.pdf(dir) * select)
                } else {
                    1.0
                };
                *radiance += beta * env.radiance_nearest(dir) * w;
            }
        }
    } else {
        *radiance += beta * scene.background;
    }
}

/// The first hit along the camera ray from `first` on that is not an emitter (any side of an
/// emissive triangle): Mitsuba's `hide_emitters` lets camera rays pass through area emitters
/// (`Integrator::skip_area_emitters`). Adds the rays it traces to `rays`; gives up (no hit)
/// after 64 emitters in a row.
pub(super) fn skip_emitters(
    engine: &Engine,
    dir: Vec3,
    first: Option<Hit>,
    rays: &mut u64,
) -> Option<Hit> {
    let scene = &engine.scene;
    let mut hit = first;
    for _ in 0..64 {
        let h = hit?;
        let material = scene.tri_material[h.prim as usize];
        if scene.materials[material as usize].emission == Vec3::ZERO {
            return Some(h);
        }
        let s = engine.surface_at_unit(dir, &h);
        *rays += 1;
        hit = engine.accel().closest(
            offset_ray_origin(s.position, -s.geometric_normal),
            dir,
            f32::INFINITY,
        );
    }
    None
}

/// A path vertex as the bounce sees it.
pub(super) struct Vertex<'a> {
    pub surface: &'a Surface,
    pub material: &'a Material,
    /// The shading frame (its normal faces the incoming ray, or the outside of a dielectric).
    pub frame: &'a ShadingFrame,
    /// Outgoing direction in the local frame.
    pub wo: Vec3,
}

/// The bounce from `v` for the numbers `u` (and `dim + 5` for a BSDF's lobe choice):
/// world direction (unit), weight, pdf and whether it was a delta lobe (or a refraction the
/// light sample cannot produce, which MIS treats alike); `None` where the
/// path ends. Multiplies `radiance_scale` by a refraction's radiance scaling.
#[inline(always)]
pub(super) fn sample_bounce<const GENERAL: bool>(
    engine: &Engine,
    v: &Vertex<'_>,
    numbers: &PixelSample,
    dim: u32,
    u: [f32; 2],
    radiance_scale: &mut f32,
) -> Option<(Vec3, Vec3, f32, bool)> {
    let (wi, weight, pdf, delta) = if GENERAL {
        count!(engine, general);
        let uc = numbers.sample_1d(dim + 5);
        let bs = v.material.bsdf.sample(v.wo, u, uc)?;
        *radiance_scale *= bs.radiance_scale;
        // A rough refraction, or any bounce from inside a rough dielectric, counts as delta
        // for MIS: the light sample covers reflection on the outside only
        // (light::direct_lights), so the BSDF sample alone finds that light, with weight 1.
        let unmatched = bs.delta || bs.wi.z <= 0.0 || v.wo.z <= 0.0;
        (v.frame.to_world(bs.wi), bs.weight, bs.pdf, unmatched)
    } else {
        // The same warp and frame as the Lambert lobe of the general kernel, so both
        // kernels follow the same directions for the same random numbers (up to the
        // rounding of the general kernel's normalisation).
        let local = warp::square_to_cosine_hemisphere(u);
        (
            v.frame.to_world(local),
            engine.albedo[v.surface.material as usize],
            warp::cosine_hemisphere_pdf(local.z),
            false,
        )
    };
    // A Lambert bounce is unit up to rounding (a unit vector in an orthonormal frame);
    // a BSDF sample is normalised.
    let wi = if GENERAL { wi.try_normalize()? } else { wi };
    Some((wi, weight, pdf, delta))
}

/// Where a bounce along `wi` leaves surface `s`: on the side the new direction points to
/// (refraction goes through); `None` where a shading normal bent the sample below a surface
/// that does not transmit, which ends the path.
#[inline(always)]
pub(super) fn leave<const GENERAL: bool>(
    s: &Surface,
    material: &Material,
    wi: Vec3,
) -> Option<Vec3> {
    if wi.dot(s.geometric_normal) >= 0.0 {
        Some(s.origin)
    } else if !(GENERAL && material.bsdf.transmits()) {
        None
    } else {
        Some(offset_ray_origin(s.position, -s.geometric_normal))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::EngineSettings;
    use crate::scene::{builtin, Material, Scene};
    use tessera_sdk::abi::HEADLIGHT;
    use tessera_sdk::sampler::sample_2d;

    /// A cosine-distributed world direction around unit `n`, as the kernels draw bounces.
    fn cosine_around(n: Vec3, u: [f32; 2]) -> Vec3 {
        ShadingFrame::new(n).to_world(warp::square_to_cosine_hemisphere(u))
    }

    #[test]
    fn cosine_samples_are_unit_and_in_the_hemisphere() {
        for i in 0..1000u32 {
            let n = Vec3::new(0.3, -0.5, 0.8).normalize();
            let w = cosine_around(n, sample_2d(1, i, 0, 0));
            assert!((w.length() - 1.0).abs() < 1e-5);
            assert!(w.dot(n) >= 0.0);
        }
    }

    /// Furnace test: inside a closed sphere of albedo 0.5 that emits 1 everywhere, with no
    /// light and no roulette, every path of depth D carries exactly sum_{k<=D} 0.5^k.
    #[test]
    fn emissive_furnace_gives_the_geometric_series() {
        let mut scene = Scene::empty("furnace");
        let mut m = Material::lambert("grey", Vec3::splat(0.5));
        m.emission = Vec3::ONE;
        let mat = scene.add_material(m);
        // Emitters are one-sided: turn the sphere's faces inwards.
        let mut sphere = builtin::icosphere(Vec3::ZERO, 1.0, 3, false);
        for t in &mut sphere.triangles {
            t.swap(1, 2);
        }
        scene.add_mesh(&sphere, mat).unwrap();
        scene.headlight = false;
        // Pure path tracing: emitters are not sampled, so every path's value is exact.
        scene.effect_overrides.area_lights = Some(false);
        scene.finish_lights();
        for depth in [0u32, 1, 4] {
            scene.max_depth = depth;
            let settings = EngineSettings {
                seed: 1,
                max_depth: depth,
                rr_depth: 100,
                integrator: crate::scene::Integrator::Path,
                ..EngineSettings::default()
            };
            let engine = Engine::new(scene.clone(), settings);
            let expected: f32 = (0..=depth).map(|k| 0.5f32.powi(k as i32)).sum();
            for i in 0..200u32 {
                let o = Vec3::new(0.1, 0.05, -0.02);
                let d = cosine_around(Vec3::Y, sample_2d(9, i, 0, 0)) - Vec3::Y * 0.5;
                let first = engine.accel().closest(o, d, f32::INFINITY);
                assert!(first.is_some(), "ray {i} escaped the closed sphere");
                let (l, _) = (engine.kernel)(&engine, i, 0, HEADLIGHT, d, first);
                assert!(
                    (l - Vec3::splat(expected)).abs().max_element() < 1e-5,
                    "depth {depth}: {l} != {expected}"
                );
            }
        }
    }

    /// Self-intersection: a plane lit by a directional light renders uniform (direct light
    /// only, so every pixel is exactly albedo/pi * E * cos) at scene scales 1e-4, 1 and 1e5 and
    /// for grazing light; shadow acne would make pixels darker.
    #[test]
    fn lit_plane_is_uniform_at_every_scale_and_for_grazing_light() {
        for scale in [1e-4f32, 1.0, 1e5] {
            for theta in [60f32, 85.0, 89.0] {
                let mut scene = Scene::empty("plane");
                let m = scene.add_material(Material::lambert("half", Vec3::splat(0.5)));
                scene
                    .add_mesh_grouped(
                        &builtin::quad(
                            [-scale, 0.0, -scale],
                            [0.0, 0.0, 2.0 * scale],
                            [2.0 * scale, 0.0, 0.0],
                        ),
                        m,
                    )
                    .unwrap();
                let t = theta.to_radians();
                scene.lights.push(crate::scene::Light::Directional {
                    direction: Vec3::new(t.sin(), -t.cos(), 0.0),
                    irradiance: Vec3::ONE,
                });
                scene.background = Vec3::ZERO;
                scene.camera = crate::scene::CameraDesc {
                    position: Vec3::new(0.0, 2.0 * scale, 0.0),
                    look_at: Vec3::ZERO,
                    up: Vec3::Z,
                    fov_deg: 40.0,
                    sensor: None,
                };
                scene.finish_lights();
                let engine = Engine::new(
                    scene,
                    EngineSettings {
                        seed: 1,
                        max_depth: 0,
                        rr_depth: 3,
                        integrator: crate::scene::Integrator::Path,
                        ..EngineSettings::default()
                    },
                );
                let expected = 0.5 * std::f32::consts::FRAC_1_PI * t.cos();
                let cam = engine.scene.camera.info(32, 32).unwrap();
                let mut worst = 0.0f32;
                for y in 0..32 {
                    for x in 0..32 {
                        let (o, d) = cam.primary_ray(x as f32 + 0.5, y as f32 + 0.5);
                        let hit = engine.accel().closest(o, d, f32::INFINITY);
                        assert!(
                            hit.is_some(),
                            "scale {scale}: pixel ({x}, {y}) missed the plane"
                        );
                        let (l, _) = (engine.kernel)(&engine, y * 32 + x, 0, 0, d, hit);
                        worst = worst.max((l.x - expected).abs() / expected);
                    }
                }
                assert!(
                    worst < 1e-3,
                    "scale {scale}, light at {theta} degrees: worst {worst:e}"
                );
            }
        }
    }

    /// The kernel specialised for a Lambert scene and the all-effects kernel draw their
    /// bounces with the same cosine warp in the same shading frame, so for the same random
    /// numbers they follow the same paths: every sample agrees (not only the image mean) and
    /// both trace the same number of rays.
    #[test]
    fn specialised_and_general_kernels_agree_sample_by_sample() {
        let mut scene = Scene::empty("box");
        let white = scene.add_material(Material::lambert("white", Vec3::splat(0.7)));
        let red = scene.add_material(Material::lambert("red", Vec3::new(0.7, 0.1, 0.1)));
        let mut lamp = Material::lambert("lamp", Vec3::ZERO);
        lamp.emission = Vec3::splat(8.0);
        let lamp = scene.add_material(lamp);
        for (o, a, b, m) in [
            ([-1.0, 0.0, -1.0], [2.0, 0.0, 0.0], [0.0, 0.0, 2.0], white),
            ([-1.0, 0.0, -1.0], [0.0, 2.0, 0.0], [2.0, 0.0, 0.0], white),
            ([-1.0, 0.0, -1.0], [0.0, 0.0, 2.0], [0.0, 2.0, 0.0], red),
            ([1.0, 0.0, -1.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0], white),
        ] {
            scene.add_mesh_grouped(&builtin::quad(o, a, b), m).unwrap();
        }
        scene
            .add_mesh_grouped(
                &builtin::quad([-0.3, 1.9, -0.3], [0.6, 0.0, 0.0], [0.0, 0.0, 0.6]),
                lamp,
            )
            .unwrap();
        scene.background = Vec3::splat(0.2);
        scene.camera.position = Vec3::new(0.0, 1.0, 3.5);
        scene.camera.look_at = Vec3::new(0.0, 0.8, 0.0);
        scene.finish_lights();
        let settings = EngineSettings {
            seed: 5,
            max_depth: 4,
            // No roulette: its decision would amplify rounding differences of the weights.
            rr_depth: 100,
            integrator: crate::scene::Integrator::Path,
            ..EngineSettings::default()
        };
        let engine = Engine::new(scene, settings);
        assert!(!engine.flags.general && engine.flags.indirect);
        let general = select(KernelFlags {
            general: true,
            ..engine.flags
        });
        let (w, h) = (16u32, 16u32);
        let cam = engine.scene.camera.info(w, h).unwrap();
        let mut worst = 0.0f32;
        for frame in 0..4 {
            let light = engine.light_for_frame(frame);
            for y in 0..h {
                for x in 0..w {
                    let (o, d) = cam.primary_ray(x as f32 + 0.5, y as f32 + 0.5);
                    let hit = engine.accel().closest(o, d, f32::INFINITY);
                    let pixel = y * w + x;
                    let (a, rays_a) = (engine.kernel)(&engine, pixel, frame, light, d, hit);
                    let (b, rays_b) = general(&engine, pixel, frame, light, d, hit);
                    assert_eq!(rays_a, rays_b, "pixel {pixel} frame {frame}: {a} vs {b}");
                    let diff = (a - b).abs().max_element() / a.max_element().max(1.0);
                    worst = worst.max(diff);
                }
            }
        }
        assert!(worst <= 1e-5, "worst relative difference {worst:e}");
    }
}
