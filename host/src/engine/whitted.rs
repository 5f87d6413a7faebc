//! Provides RenderGin's ray tracer (`integrator = "whitted"`), the integrator of the thesis's
//! test scenes: the thesis ran RenderGin as a ray tracer and left path tracing out of its scope
//! (section 11).
//!
//! At each diffuse or glossy hit: direct light from the frame's one light with a shadow ray
//! (weighted by the light count L, thesis 6.2); the environment is one of those lights,
//! importance-sampled. Glossy lobes also draw one BSDF sample that gathers only emitted light
//! (environment or area light, no diffuse or glossy bounce), combined with the light sample by
//! multiple importance sampling (power heuristic): a sharp gold lobe is then lit by the
//! environment it reflects, where light sampling alone would almost never find it. Mirror and
//! refraction chains recurse up to `max_depth` (one stochastic Fresnel choice per vertex). Rays
//! that escape see the environment or the background colour; a constant background is not a
//! light.
//!
//! The kernel is generic over four effect flags; [`select`] picks one of the 16 variants once
//! per scene, as for the path tracer.

use glam::Vec3;
use tessera_sdk::sampler::DIM_PATH_BASE;

use super::light::{area_pdf, direct_lights, power_heuristic, NeeQuery, ShadingFrame};
use super::path::{KernelFlags, KernelFn, DIMS_PER_BOUNCE};
use super::{offset_ray_origin, Engine, Hit};

macro_rules! select_whitted {
    ($f:expr; $($s:literal $e:literal $a:literal $g:literal),* $(,)?) => {
        match ($f.shadows, $f.env, $f.area, $f.general) {
            $(($s, $e, $a, $g) => radiance::<$s, $e, $a, $g, false> as KernelFn,)*
        }
    };
}

macro_rules! select_whitted_ext {
    ($f:expr; $($s:literal $e:literal $a:literal),* $(,)?) => {
        match ($f.shadows, $f.env, $f.area) {
            $(($s, $e, $a) => radiance::<$s, $e, $a, true, true> as KernelFn,)*
        }
    };
}

/// The ray-tracer variant for `flags` (`flags.indirect` is ignored).
pub fn select(flags: KernelFlags) -> KernelFn {
    if flags.ext() {
        return select_whitted_ext!(flags;
            false false false, false false true, false true false, false true true,
            true false false, true false true, true true false, true true true,
        );
    }
    select_whitted!(flags;
        false false false false, false false false true,
        false false true false, false false true true,
        false true false false, false true false true,
        false true true false, false true true true,
        true false false false, true false false true,
        true false true false, true false true true,
        true true false false, true true false true,
        true true true false, true true true true,
    )
}

/// Radiance arriving against the primary ray direction `d` whose closest hit is `first`, and
/// the number of secondary rays traced. Finite for finite input.
pub fn radiance<
    const SHADOWS: bool,
    const ENV: bool,
    const AREA: bool,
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
    let max_depth = engine.settings.max_depth;
    let Some(mut dir) = d.try_normalize() else {
        return (Vec3::ZERO, 0);
    };
    // The path's numbers: what depends on (seed, pixel, frame) alone is hashed once.
    let numbers = sampler.pixel_sample(seed, pixel, frame);
    let select = engine.light_selection_pdf();
    let mut rays = 0u64;
    let mut radiance = Vec3::ZERO;
    let mut beta = Vec3::ONE;
    let mut hit = first;
    let mut depth = 0u32;
    loop {
        let Some(h) = hit else {
            // Camera rays and specular chains see the environment or background directly.
            if ENV {
                count!(engine, env);
                if let Some(env) = &scene.environment {
                    radiance += beta * env.radiance(dir);
                }
            } else {
                radiance += beta * scene.background;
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
        // One-sided emitters, seen directly or through a specular chain (no MIS: nothing else
        // could have found them along a delta path).
        if material.emission != Vec3::ZERO && s.front_face {
            radiance += beta * material.emission;
        }
        if GENERAL {
            // Phong's ambient term is part of the local model, so mirrors show it too.
            radiance += beta * material.ambient;
        }
        let n = if GENERAL && engine.flip_frame::<EXT>(material, dir, &s) {
            -s.normal
        } else {
            s.normal
        };
        let frame_l = ShadingFrame::new(n);
        let wo = frame_l.to_local(-dir);
        let dim = DIM_PATH_BASE + depth * DIMS_PER_BOUNCE;
        let delta_only = GENERAL && material.bsdf.is_pure_delta();
        // Glossy lobes gather emitted light with a BSDF sample as well (MIS).
        let gather = GENERAL && (ENV || AREA) && !delta_only && material.bsdf.is_glossy();
        if !delta_only {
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
                mis: gather,
                bsdf_ratio: 1.0,
                u: None,
            };
            let (l, n_rays) = direct_lights::<SHADOWS, ENV, AREA, GENERAL>(engine, &q);
            radiance += beta * l;
            rays += n_rays;
        }
        // Delta lobes (mirror-like or pass-through) go on as a chain; plastic's coating too.
        if !(GENERAL
            && (delta_only || gather || material.bsdf.transmits() || material.bsdf.has_delta()))
        {
            break;
        }
        let u = numbers.sample_2d(dim + 3);
        let uc = numbers.sample_1d(dim + 5);
        count!(engine, general);
        let Some(bs) = material.bsdf.sample(wo, u, uc) else {
            break;
        };
        let Some(wi) = frame_l.to_world(bs.wi).try_normalize() else {
            break;
        };
        if !bs.weight.is_finite() || (bs.delta && depth >= max_depth) || (!bs.delta && !gather) {
            break;
        }
        let origin = if wi.dot(s.geometric_normal) >= 0.0 {
            s.origin
        } else if material.bsdf.transmits() {
            offset_ray_origin(s.position, -s.geometric_normal)
        } else {
            // A shading normal bent the sample below the surface.
            break;
        };
        rays += 1;
        let next = engine.accel().closest(origin, wi, f32::INFINITY);
        if bs.delta {
            // The specular chain goes on.
            count!(engine, bounces);
            beta *= bs.weight;
            if beta == Vec3::ZERO {
                break;
            }
            hit = next;
            dir = wi;
            depth += 1;
            continue;
        }
        // A glossy sample: emitted light only, weighted against the light sample.
        let emitted = match next {
            None if ENV => {
                count!(engine, env);
                match (&scene.environment, engine.env_light) {
                    (Some(env), Some(_)) => {
                        env.radiance_nearest(wi) * power_heuristic(bs.pdf, env.pdf(wi) * select)
                    }
                    (Some(env), None) => env.radiance_nearest(wi),
                    _ => Vec3::ZERO,
                }
            }
            Some(h2) if AREA => {
                let m2 = &scene.materials[scene.tri_material[h2.prim as usize] as usize];
                let front =
                    crate::scene::face_normal(&scene.triangles[h2.prim as usize]).dot(wi) < 0.0;
                if m2.emission != Vec3::ZERO && front {
                    count!(engine, area);
                    m2.emission
                        * power_heuristic(bs.pdf, area_pdf(engine, origin, h2.prim, wi, h2.t))
                } else {
                    Vec3::ZERO
                }
            }
            _ => Vec3::ZERO,
        };
        radiance += beta * bs.weight * emitted;
        break;
    }
    if !radiance.is_finite() {
        return (Vec3::ZERO, rays);
    }
    (radiance.max(Vec3::ZERO), rays)
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::Ordering::Relaxed;
    use std::sync::Arc;

    use super::*;
    use crate::engine::EngineSettings;
    use crate::scene::{builtin, EnvMap, Integrator, Light, Material, Scene};

    fn settings(integrator: Integrator, max_depth: u32) -> EngineSettings {
        EngineSettings {
            seed: 5,
            max_depth,
            rr_depth: 100,
            integrator,
            ..EngineSettings::default()
        }
    }

    /// Mean radiance over the pixels whose camera ray hits something, `frames` samples each.
    fn mean_over_hits(engine: &Engine, size: u32, frames: u32) -> (f64, usize) {
        let cam = engine.scene.camera.info(size, size).unwrap();
        let (mut sum, mut n) = (0.0f64, 0usize);
        for y in 0..size {
            for x in 0..size {
                let (o, d) = cam.primary_ray(x as f32 + 0.5, y as f32 + 0.5);
                let Some(hit) = engine.accel().closest(o, d, f32::INFINITY) else {
                    continue;
                };
                let pixel = y * size + x;
                for f in 0..frames {
                    let light = engine.light_for_frame(f);
                    let (l, _) = (engine.kernel)(engine, pixel, f, light, d, Some(hit));
                    sum += f64::from(l.x + l.y + l.z) / 3.0 / f64::from(frames);
                }
                n += 1;
            }
        }
        (sum / n.max(1) as f64, n)
    }

    fn uniform_env(radiance: f32) -> Arc<EnvMap> {
        Arc::new(EnvMap::from_texels(
            8,
            4,
            vec![Vec3::splat(radiance); 32],
            1.0,
            0.0,
        ))
    }

    /// A sphere of `material` in a uniform environment of radiance 1, seen from the front.
    fn sphere_in_env(material: Material) -> Scene {
        let mut scene = Scene::empty("sphere-env");
        let m = scene.add_material(material);
        scene
            .add_mesh_grouped(&builtin::icosphere(Vec3::ZERO, 1.0, 3, true), m)
            .unwrap();
        scene.environment = Some(uniform_env(1.0));
        scene.camera.position = Vec3::new(0.0, 0.0, 4.0);
        scene.camera.look_at = Vec3::ZERO;
        scene.finish_lights();
        scene
    }

    /// The ray tracer traces no diffuse bounce: inside a closed emissive sphere of albedo 0.5
    /// with no light, every sample is exactly the emission, 1 (the path tracer gives the
    /// geometric series there, see `path`'s furnace test).
    #[test]
    fn whitted_traces_no_diffuse_bounce() {
        let mut scene = Scene::empty("furnace");
        let mut m = Material::lambert("grey", Vec3::splat(0.5));
        m.emission = Vec3::ONE;
        let mat = scene.add_material(m);
        let mut sphere = builtin::icosphere(Vec3::ZERO, 1.0, 3, false);
        for t in &mut sphere.triangles {
            t.swap(1, 2);
        }
        scene.add_mesh(&sphere, mat).unwrap();
        scene.headlight = false;
        scene.effect_overrides.area_lights = Some(false);
        scene.finish_lights();
        let engine = Engine::new(scene, settings(Integrator::Whitted, 5));
        assert!(engine.flags.whitted);
        assert!(!engine.effects.indirect);
        for i in 0..100u32 {
            let d = Vec3::new(0.3, -0.2, 1.0) + Vec3::splat(i as f32 * 0.01);
            let first = engine.accel().closest(Vec3::ZERO, d, f32::INFINITY);
            let (l, rays) = (engine.kernel)(&engine, i, 0, tessera_sdk::abi::HEADLIGHT, d, first);
            assert!((l - Vec3::ONE).abs().max_element() < 1e-6, "{l}");
            assert_eq!(rays, 0, "no bounce, no light to sample");
        }
        assert_eq!(engine.counters.bounces.load(Relaxed), 0);
    }

    /// Mirror chains recurse: a mirror sphere of reflectance 0.9 in a uniform environment of
    /// radiance 1 shows exactly 0.9 wherever its camera rays hit (every reflection escapes);
    /// with `max_depth = 0` the chain is cut and the sphere is black.
    #[test]
    fn mirror_chains_follow_max_depth() {
        let mirror = Material {
            name: "mirror".into(),
            bsdf: crate::scene::Bsdf::Mirror {
                reflectance: Vec3::splat(0.9),
            },
            emission: Vec3::ZERO,
            ambient: Vec3::ZERO,
            two_sided: true,
            textures: Vec::new(),
        };
        let scene = sphere_in_env(mirror);
        let engine = Engine::new(scene.clone(), settings(Integrator::Whitted, 4));
        assert_eq!(
            engine.settings.max_depth, 4,
            "mirrors keep the chain length"
        );
        let (mean, n) = mean_over_hits(&engine, 24, 1);
        assert!(n > 100 && (mean - 0.9).abs() < 1e-4, "mean {mean} over {n}");
        let cut = Engine::new(scene, settings(Integrator::Whitted, 0));
        let (mean, _) = mean_over_hits(&cut, 24, 1);
        assert!(mean.abs() < 1e-9, "a cut chain is black, got {mean}");
    }

    /// Glossy lobes see the environment through MIS of light and BSDF samples: on a convex
    /// sphere in a uniform environment every reflected direction escapes, so the ray tracer's
    /// direct light equals pure BSDF sampling of one bounce (the path tracer with the
    /// environment not sampled as a light). Gold (Torrance-Sparrow, exponent 500) and the
    /// thesis's Phong (exponent 64) agree within 2% of the image mean.
    #[test]
    fn glossy_lobes_are_lit_by_the_environment_through_mis() {
        for preset in ["gold", "phong"] {
            let material = Material {
                name: preset.into(),
                bsdf: crate::scene::presets::preset(preset).unwrap(),
                emission: Vec3::ZERO,
                ambient: Vec3::ZERO,
                two_sided: true,
                textures: Vec::new(),
            };
            let scene = sphere_in_env(material);
            let whitted = Engine::new(scene.clone(), settings(Integrator::Whitted, 5));
            assert!(whitted.flags.whitted && whitted.flags.env && whitted.flags.general);
            let (w, n) = mean_over_hits(&whitted, 20, 64);
            // Reference: no environment light (so no light sample), one BSDF bounce.
            let mut pure = scene;
            pure.lights.retain(|l| !matches!(l, Light::Environment));
            pure.headlight = false;
            let reference = Engine::new(pure, settings(Integrator::Path, 1));
            assert!(reference.env_light.is_none());
            let (r, _) = mean_over_hits(&reference, 20, 256);
            assert!(
                n > 100 && r > 0.05 && (w - r).abs() / r < 0.02,
                "{preset}: ray tracer {w} vs BSDF sampling {r}"
            );
        }
    }
}
