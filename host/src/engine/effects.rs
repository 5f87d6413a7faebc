//! Provides the effect set: which light-transport effects a scene calls for, the user's
//! switches, and the reduction of a scene to the effects that stay on. The kernel is then
//! specialised for the set (see `path::select`), so an effect that is off costs nothing.

use glam::Vec3;

use crate::scene::{Bsdf, EffectOverrides, Integrator, Light, Scene};

/// The effects simulated for a scene.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Effects {
    /// Shadow rays for next-event estimation.
    pub shadows: bool,
    /// Glossy lobes (Phong specular, Torrance-Sparrow).
    pub glossy: bool,
    /// Perfect mirrors.
    pub mirror: bool,
    /// Refraction (Fresnel dielectric, Phong transparency).
    pub refraction: bool,
    /// Environment-map lookups and sampling.
    pub environment: bool,
    /// Next-event estimation of emissive triangles.
    pub area_lights: bool,
    /// Indirect (diffuse and glossy) bounces: the path tracer only.
    pub indirect: bool,
    /// Maximum bounces after the primary hit (path tracer: 0 when `indirect` is off; ray
    /// tracer: the length of mirror and refraction chains, 0 when neither is on).
    pub max_depth: u32,
    /// The integrator the effects are simulated with.
    pub integrator: Integrator,
}

/// The effect names, as in `effects.NAME` and the stats JSON.
pub const NAMES: &[&str] = &[
    "shadows",
    "glossy",
    "mirror",
    "refraction",
    "environment",
    "area_lights",
    "indirect",
];

impl Effects {
    /// What `scene` calls for.
    pub fn derive(scene: &Scene) -> Effects {
        let has = |f: fn(&Bsdf) -> bool| scene.materials.iter().any(|m| f(&m.bsdf));
        let emissive = scene
            .materials
            .iter()
            .any(|m| m.emission.max_element() > 0.0);
        let lit = !scene.lights.is_empty() || scene.headlight;
        Effects {
            shadows: lit,
            glossy: has(Bsdf::is_glossy),
            mirror: has(Bsdf::reflects_specularly),
            refraction: has(Bsdf::transmits),
            environment: scene.environment.is_some(),
            area_lights: emissive,
            indirect: scene.integrator == Integrator::Path && scene.max_depth > 0,
            max_depth: scene.max_depth,
            integrator: scene.integrator,
        }
        .with_depth()
    }

    /// The bounce limit the other effects leave: nothing to follow, nothing to bound.
    fn with_depth(mut self) -> Effects {
        let follows = match self.integrator {
            Integrator::Path => self.indirect,
            Integrator::Whitted => self.mirror || self.refraction,
            Integrator::Direct { .. } => false,
        };
        if !follows {
            self.max_depth = 0;
        }
        self
    }

    /// Applies switches: an override can turn an effect off (or leave it); turning on an effect
    /// the scene does not call for changes nothing.
    pub fn with_overrides(mut self, o: &EffectOverrides) -> Effects {
        let apply = |on: &mut bool, o: Option<bool>| {
            if o == Some(false) {
                *on = false;
            }
        };
        apply(&mut self.shadows, o.shadows);
        apply(&mut self.glossy, o.glossy);
        apply(&mut self.mirror, o.mirror);
        apply(&mut self.refraction, o.refraction);
        apply(&mut self.environment, o.environment);
        apply(&mut self.area_lights, o.area_lights);
        apply(&mut self.indirect, o.indirect);
        self.with_depth()
    }

    /// Names of the effects that are on.
    pub fn names(&self) -> Vec<&'static str> {
        let on = [
            self.shadows,
            self.glossy,
            self.mirror,
            self.refraction,
            self.environment,
            self.area_lights,
            self.indirect,
        ];
        NAMES
            .iter()
            .zip(on)
            .filter(|(_, on)| *on)
            .map(|(n, _)| *n)
            .collect()
    }
}

/// Whether some material of `scene` has textures, and whether some is one-sided: the kernel
/// flags `textures` and `one_sided` (`path::KernelFlags`), which compile the per-hit texture
/// evaluation and the side test out of scenes without them.
pub fn material_extras(scene: &Scene) -> (bool, bool) {
    let textures = scene.materials.iter().any(|m| !m.textures.is_empty());
    let one_sided = scene.materials.iter().any(|m| !m.two_sided);
    (textures, one_sided)
}

/// Parses `effects.NAME=true|false` into `o`; false if `key` is not an effects key.
pub fn parse_override(key: &str, value: &str, o: &mut EffectOverrides) -> Result<bool, String> {
    let Some(name) = key.strip_prefix("effects.") else {
        return Ok(false);
    };
    let v = tessera_sdk::value::parse_bool(value)
        .ok_or_else(|| format!("--set {key}={value}: expected true or false"))?;
    let slot = match name {
        "shadows" => &mut o.shadows,
        "glossy" => &mut o.glossy,
        "mirror" => &mut o.mirror,
        "refraction" => &mut o.refraction,
        "environment" => &mut o.environment,
        "area_lights" => &mut o.area_lights,
        "indirect" => &mut o.indirect,
        _ => {
            return Err(format!(
                "--set {key}: unknown effect (known: {})",
                NAMES.join(", ")
            ))
        }
    };
    *slot = Some(v);
    Ok(true)
}

/// Rewrites `scene` so that only `effects` remain: materials fall back to what the remaining
/// effects can show (glossy -> its diffuse part or its normal-incidence colour, mirror ->
/// Lambert of its reflectance, refraction -> opaque: Phong without transparency, glass -> a
/// mirror of its normal-incidence reflectance or Lambert; Mitsuba's smooth conductor and
/// plastic without `mirror` -> Lambert of their colour, its thin and tinted dielectrics as
/// glass, a mask without `refraction` -> its nested BSDF, `null` unchanged; textures stay on
/// the parameters the fallback still has), a switched-off environment becomes
/// a constant background of its mean radiance, switched-off area lights are not sampled.
pub fn reduce_scene(scene: &mut Scene, effects: &Effects) {
    for m in &mut scene.materials {
        m.bsdf = reduce_bsdf(&m.bsdf, effects);
        // A fallback BSDF keeps the textures of the parameters it still has.
        let bsdf = &m.bsdf;
        m.textures.retain(|b| bsdf.has_param(b.slot));
    }
    if !effects.environment {
        if let Some(env) = scene.environment.take() {
            scene.background = env.average();
        }
        scene.lights.retain(|l| !matches!(l, Light::Environment));
    }
    if !effects.area_lights {
        scene.lights.retain(|l| !matches!(l, Light::Area { .. }));
    }
    scene.max_depth = effects.max_depth;
}

fn reduce_bsdf(b: &Bsdf, e: &Effects) -> Bsdf {
    match b {
        Bsdf::Phong {
            kd,
            ks,
            shininess,
            transparency,
        } => {
            let ks = if e.glossy { *ks } else { Vec3::ZERO };
            let t = if e.refraction { *transparency } else { 0.0 };
            if ks == Vec3::ZERO && t == 0.0 {
                Bsdf::Lambert { albedo: *kd }
            } else {
                Bsdf::Phong {
                    kd: *kd,
                    ks,
                    shininess: *shininess,
                    transparency: t,
                }
            }
        }
        Bsdf::Conductor { .. } if !e.glossy => Bsdf::Lambert { albedo: b.albedo() },
        Bsdf::Mirror { reflectance } if !e.mirror => Bsdf::Lambert {
            albedo: *reflectance,
        },
        // Mitsuba's smooth BSDFs: a switched-off delta reflection falls back to Lambert of
        // the colour it shows, a switched-off refraction to the reflection (as glass).
        Bsdf::SmoothConductor { .. } if !e.mirror => Bsdf::Lambert { albedo: b.albedo() },
        Bsdf::Plastic { diffuse, .. } if !e.mirror => Bsdf::Lambert { albedo: *diffuse },
        Bsdf::TintedDielectric { eta, .. } | Bsdf::ThinDielectric { eta, .. } if !e.refraction => {
            reduce_bsdf(&Bsdf::Dielectric { eta: *eta }, e)
        }
        Bsdf::Mask { opacity, nested } => {
            let nested = reduce_bsdf(nested, e);
            if e.refraction {
                Bsdf::Mask {
                    opacity: *opacity,
                    nested: Box::new(nested),
                }
            } else {
                nested
            }
        }
        Bsdf::Dielectric { eta } if !e.refraction => {
            let f0 = ((eta - 1.0) / (eta + 1.0)).powi(2);
            if e.mirror {
                Bsdf::Mirror {
                    reflectance: Vec3::splat(f0),
                }
            } else {
                Bsdf::Lambert {
                    albedo: Vec3::splat(0.8),
                }
            }
        }
        other => other.clone(),
    }
}

#[cfg(test)]
mod tests {
    use std::sync::atomic::Ordering::Relaxed;
    use std::sync::Arc;

    use super::*;
    use crate::engine::{Engine, EngineSettings};
    use crate::scene::{builtin, EnvMap, Integrator, Material, Scene};

    /// Mean radiance per pixel over `frames` frames of pixel-centre primary rays.
    fn render(engine: &Engine, w: u32, h: u32, frames: u32) -> Vec<Vec3> {
        let cam = engine.scene.camera.info(w, h).unwrap();
        let mut sum = vec![Vec3::ZERO; (w * h) as usize];
        for f in 0..frames {
            for y in 0..h {
                for x in 0..w {
                    let (o, d) = cam.primary_ray(x as f32 + 0.5, y as f32 + 0.5);
                    let hit = engine.accel().closest(o, d, f32::INFINITY);
                    let pixel = y * w + x;
                    let (l, _) =
                        (engine.kernel)(engine, pixel, f, engine.light_for_frame(f), d, hit);
                    sum[pixel as usize] += l;
                }
            }
        }
        sum.iter().map(|s| *s / frames as f32).collect()
    }

    fn settings(max_depth: u32) -> EngineSettings {
        EngineSettings {
            seed: 3,
            max_depth,
            rr_depth: 3,
            integrator: crate::scene::Integrator::Path,
            ..EngineSettings::default()
        }
    }

    #[test]
    fn default_scene_calls_for_shadows_and_indirect_only_and_never_enters_other_code() {
        let engine = Engine::new(builtin::default_scene(), settings(5));
        assert_eq!(engine.effects.names(), ["shadows", "indirect"]);
        render(&engine, 24, 16, 2);
        let c = &engine.counters;
        assert!(c.shadow_rays.load(Relaxed) > 0 && c.bounces.load(Relaxed) > 0);
        assert_eq!(c.env.load(Relaxed), 0, "environment code entered");
        assert_eq!(c.area.load(Relaxed), 0, "area-light code entered");
        assert_eq!(c.general.load(Relaxed), 0, "general BSDF code entered");
    }

    /// The ray tracer simulates only what the scene calls for too: on the default scene
    /// (Lambert, one light) it is shadow rays and nothing else, with no bounce at all.
    #[test]
    fn ray_tracer_on_the_default_scene_traces_shadow_rays_only() {
        let engine = Engine::new(
            builtin::default_scene(),
            EngineSettings {
                integrator: Integrator::Whitted,
                ..settings(5)
            },
        );
        assert_eq!(engine.effects.names(), ["shadows"]);
        assert_eq!(
            engine.settings.max_depth, 0,
            "no mirror, no refraction: no chain"
        );
        assert!(engine.flags.whitted);
        render(&engine, 24, 16, 2);
        let c = &engine.counters;
        assert!(c.shadow_rays.load(Relaxed) > 0);
        assert_eq!(c.bounces.load(Relaxed), 0, "bounced");
        assert_eq!(c.env.load(Relaxed), 0, "environment code entered");
        assert_eq!(c.area.load(Relaxed), 0, "area-light code entered");
        assert_eq!(c.general.load(Relaxed), 0, "general BSDF code entered");
    }

    #[test]
    fn switched_off_effects_are_never_entered() {
        let mut scene = builtin::default_scene();
        scene.effect_overrides.shadows = Some(false);
        scene.effect_overrides.indirect = Some(false);
        let engine = Engine::new(scene, settings(5));
        assert!(engine.effects.names().is_empty());
        render(&engine, 24, 16, 2);
        assert_eq!(engine.counters.shadow_rays.load(Relaxed), 0);
        assert_eq!(engine.counters.bounces.load(Relaxed), 0);
    }

    #[test]
    fn glossy_and_environment_effects_switch_off_with_fallbacks() {
        let mut scene = builtin::default_scene();
        scene.materials[2].bsdf = crate::scene::presets::preset("gold").unwrap();
        scene.environment = Some(Arc::new(EnvMap::from_texels(
            4,
            2,
            vec![Vec3::splat(0.7); 8],
            1.0,
            0.0,
        )));
        scene.finish_lights();
        let on = Engine::new(scene.clone(), settings(2));
        assert_eq!(
            on.effects.names(),
            ["shadows", "glossy", "environment", "indirect"]
        );
        scene.effect_overrides.glossy = Some(false);
        scene.effect_overrides.environment = Some(false);
        let off = Engine::new(scene, settings(2));
        assert_eq!(off.effects.names(), ["shadows", "indirect"]);
        assert!(matches!(off.scene.materials[2].bsdf, Bsdf::Lambert { .. }));
        assert!(
            (off.scene.background - Vec3::splat(0.7))
                .abs()
                .max_element()
                < 1e-5
        );
        render(&off, 16, 12, 1);
        assert_eq!(off.counters.env.load(Relaxed), 0);
        assert_eq!(off.counters.general.load(Relaxed), 0);
        assert_eq!(off.light_count(), 1, "the environment light is gone");
    }

    /// A convex Lambert sphere of albedo 0.5 in a uniform environment of radiance 1 reflects
    /// exactly 0.5 (every reflected ray escapes). Environment NEE and BSDF sampling combined by
    /// MIS must reproduce it: mean over the sphere's pixels within 1%.
    #[test]
    fn sphere_in_uniform_environment_matches_the_analytic_value() {
        let mut scene = Scene::empty("env-furnace");
        let m = scene.add_material(Material::lambert("half", Vec3::splat(0.5)));
        scene
            .add_mesh_grouped(&builtin::icosphere(Vec3::ZERO, 1.0, 4, true), m)
            .unwrap();
        scene.environment = Some(Arc::new(EnvMap::from_texels(
            8,
            4,
            vec![Vec3::ONE; 32],
            1.0,
            0.0,
        )));
        scene.camera.position = Vec3::new(0.0, 0.0, 4.0);
        scene.finish_lights();
        let engine = Engine::new(scene, settings(4));
        assert!(engine.flags.env);
        let img = render(&engine, 24, 24, 64);
        let cam = engine.scene.camera.info(24, 24).unwrap();
        let (mut sum, mut n) = (0.0f64, 0);
        for (i, l) in img.iter().enumerate() {
            let (o, d) = cam.primary_ray((i % 24) as f32 + 0.5, (i / 24) as f32 + 0.5);
            if engine.accel().closest(o, d, f32::INFINITY).is_some() {
                sum += f64::from(l.x + l.y + l.z) / 3.0;
                n += 1;
            } else {
                assert!((l.x - 1.0).abs() < 1e-3, "background pixel {l}");
            }
        }
        let mean = sum / f64::from(n);
        assert!(
            n > 100 && (mean - 0.5).abs() < 0.005,
            "mean {mean} over {n} pixels"
        );
    }

    /// Area-light NEE with MIS and pure BSDF sampling (area lights switched off) estimate the
    /// same image: the per-image means agree within 3% on a small Cornell-like box.
    #[test]
    fn area_light_sampling_is_unbiased_against_pure_path_tracing() {
        let mut scene = Scene::empty("box");
        let white = scene.add_material(Material::lambert("white", Vec3::splat(0.7)));
        let mut lamp = Material::lambert("lamp", Vec3::ZERO);
        lamp.emission = Vec3::splat(8.0);
        let lamp = scene.add_material(lamp);
        // An open box (floor, back, sides) with a small emitter under the missing lid.
        for (o, a, b) in [
            ([-1.0, 0.0, -1.0], [2.0, 0.0, 0.0], [0.0, 0.0, 2.0]),
            ([-1.0, 0.0, -1.0], [0.0, 2.0, 0.0], [2.0, 0.0, 0.0]),
            ([-1.0, 0.0, -1.0], [0.0, 0.0, 2.0], [0.0, 2.0, 0.0]),
            ([1.0, 0.0, -1.0], [0.0, 2.0, 0.0], [0.0, 0.0, 2.0]),
        ] {
            scene
                .add_mesh_grouped(&builtin::quad(o, a, b), white)
                .unwrap();
        }
        scene
            .add_mesh_grouped(
                // Facing down, into the box (emitters are one-sided).
                &builtin::quad([-0.3, 1.9, -0.3], [0.6, 0.0, 0.0], [0.0, 0.0, 0.6]),
                lamp,
            )
            .unwrap();
        scene.background = Vec3::ZERO;
        scene.camera.position = Vec3::new(0.0, 1.0, 3.5);
        scene.camera.look_at = Vec3::new(0.0, 0.8, 0.0);
        scene.finish_lights();
        let mis = Engine::new(scene.clone(), settings(3));
        assert!(mis.flags.area);
        scene.effect_overrides.area_lights = Some(false);
        let pt = Engine::new(scene, settings(3));
        assert!(!pt.flags.area);
        let mean = |e: &Engine, frames| {
            let img = render(e, 16, 16, frames);
            img.iter().map(|l| f64::from(l.x)).sum::<f64>() / img.len() as f64
        };
        let (a, b) = (mean(&mis, 64), mean(&pt, 512));
        assert!(mis.counters.area.load(Relaxed) > 0);
        assert_eq!(pt.counters.area.load(Relaxed), 0);
        assert!((a - b).abs() / b < 0.03, "MIS {a} vs path tracing {b}");
    }
}
