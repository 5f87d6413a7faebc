//! Provides Mitsuba 3's `direct` integrator (`src/integrators/direct.cpp`) as a kernel behind
//! the `shade` service: at the primary hit, `emitter_samples` light samples and `bsdf_samples`
//! BSDF samples, each strategy's pdf weighted by its share of the samples in the power
//! heuristic, and nothing beyond the first bounce. Emitters the camera sees count unless
//! `engine.hide_emitters` (then camera rays pass through area emitters, as Mitsuba's do).
//!
//! One difference from Mitsuba 3.9 on purpose: its delta-light samples are not divided by
//! `emitter_samples` (`mis = select(ds.delta, 1, ...)` skips `m_weight_lum`), so a point light
//! comes out `emitter_samples` times too bright there; here every light sample is averaged.
//! With the default of one sample the two agree.
//!
//! Random numbers: light sample i uses the dimensions of path vertex i (`DIMS_PER_BOUNCE`
//! apart), BSDF sample j those of vertex `emitter_samples + j`; both counts are at most
//! [`crate::scene::MAX_SHADING_SAMPLES`], so every light's block holds them.

use glam::Vec3;
use tessera_sdk::sampler::DIM_PATH_BASE;

use super::light::{area_pdf, direct_lights, power_heuristic, NeeQuery, ShadingFrame};
use super::path::DIMS_PER_BOUNCE;
use super::path::{leave, sample_bounce, skip_emitters, KernelFlags, KernelFn, Vertex};
use super::{Engine, Hit};
use crate::scene::Integrator;

/// The variant for `flags` (shadow rays, general BSDFs; environments and area lights are
/// looked up where the scene has them).
pub fn select(flags: KernelFlags) -> KernelFn {
    match (flags.shadows, flags.general) {
        (false, false) => radiance::<false, false>,
        (false, true) => radiance::<false, true>,
        (true, false) => radiance::<true, false>,
        (true, true) => radiance::<true, true>,
    }
}

/// Radiance arriving against the primary ray direction `d` whose closest hit is `first`, by
/// Mitsuba's `direct` integrator with the counts of `engine.settings.integrator` (1 and 1 if
/// it is another); returns it and the number of secondary rays traced.
pub fn radiance<const SHADOWS: bool, const GENERAL: bool>(
    engine: &Engine,
    pixel: u32,
    frame: u32,
    light: u32,
    d: Vec3,
    first: Option<Hit>,
) -> (Vec3, u64) {
    let (ne, nb) = match engine.settings.integrator {
        Integrator::Direct {
            emitter_samples,
            bsdf_samples,
        } => (emitter_samples, bsdf_samples),
        _ => (1, 1),
    };
    let scene = &engine.scene;
    let Some(dir) = d.try_normalize() else {
        return (Vec3::ZERO, 0);
    };
    let hide = engine.settings.hide_emitters;
    let mut rays = 0u64;
    let hit = if hide {
        skip_emitters(engine, dir, first, &mut rays)
    } else {
        first
    };
    let Some(h) = hit else {
        let l = if hide {
            Vec3::ZERO
        } else {
            engine.background(dir)
        };
        return (l, rays);
    };
    let numbers = engine
        .settings
        .sampler
        .pixel_sample(engine.settings.seed, pixel, frame);
    let s = engine.surface_at_unit(dir, &h);
    let material = &scene.materials[s.material as usize];
    // Textures at the hit, and one-sided materials seen from the back (Mitsuba's BSDFs are
    // one-sided): the `direct` kernel is not specialised on them, both are cheap to test.
    let textured;
    let material = if material.textures.is_empty() {
        material
    } else {
        textured = material.at(engine.uv_at(&s));
        &textured
    };
    let mut radiance = Vec3::ZERO;
    if !hide && material.emission != Vec3::ZERO && s.front_face {
        radiance += material.emission;
    }
    if GENERAL {
        radiance += material.ambient;
    }
    let n = if GENERAL && engine.flip_frame::<true>(material, dir, &s) {
        -s.normal
    } else {
        s.normal
    };
    let frame_l = ShadingFrame::new(n);
    let wo = frame_l.to_local(-dir);

    // Light samples: Mitsuba's mis_weight(pdf_l ne/N, pdf_b nb/N) / ne, i.e. the power
    // heuristic against the BSDF pdf times nb/ne, averaged over the ne samples.
    if ne > 0 && !(GENERAL && material.bsdf.is_pure_delta()) {
        let mut sum = Vec3::ZERO;
        for i in 0..ne {
            let q = NeeQuery {
                surface: &s,
                material,
                frame: &frame_l,
                wo,
                light,
                pixel,
                frame_index: frame,
                numbers: &numbers,
                dim: DIM_PATH_BASE + i * DIMS_PER_BOUNCE,
                mis: nb > 0,
                bsdf_ratio: nb as f32 / ne as f32,
                u: None,
            };
            let (l, r) = direct_lights::<SHADOWS, true, true, GENERAL>(engine, &q);
            sum += l;
            rays += r;
        }
        radiance += sum / ne as f32;
    }

    // BSDF samples: mis_weight(pdf_b nb/N, pdf_l ne/N) / nb where they hit an emitter (weight
    // 1 after a delta lobe, which light samples cannot produce).
    if nb > 0 {
        let ratio = ne as f32 / nb as f32;
        let select = engine.light_selection_pdf();
        let vertex = Vertex {
            surface: &s,
            material,
            frame: &frame_l,
            wo,
        };
        let mut sum = Vec3::ZERO;
        for j in 0..nb {
            let dim = DIM_PATH_BASE + (ne + j) * DIMS_PER_BOUNCE;
            let u = numbers.sample_2d(dim + 3);
            let mut scale = 1.0;
            let Some((wi, weight, pdf, delta)) =
                sample_bounce::<GENERAL>(engine, &vertex, &numbers, dim, u, &mut scale)
            else {
                continue;
            };
            if !weight.is_finite() || weight == Vec3::ZERO {
                continue;
            }
            let Some(origin) = leave::<GENERAL>(&s, material, wi) else {
                continue;
            };
            rays += 1;
            let mis = ne > 0 && !delta;
            match engine.accel().closest(origin, wi, f32::INFINITY) {
                Some(h2) => {
                    let s2 = engine.surface_at_unit(wi, &h2);
                    let emission = scene.materials[s2.material as usize].emission;
                    if emission != Vec3::ZERO && s2.front_face {
                        let w = if mis {
                            power_heuristic(
                                pdf,
                                area_pdf(engine, origin, h2.prim, wi, h2.t) * ratio,
                            )
                        } else {
                            1.0
                        };
                        sum += weight * emission * w;
                    }
                }
                None => match &scene.environment {
                    Some(env) => {
                        let w = if mis && engine.env_light.is_some() {
                            power_heuristic(pdf, env.pdf(wi) * select * ratio)
                        } else {
                            1.0
                        };
                        sum += weight * env.radiance_nearest(wi) * w;
                    }
                    None => sum += weight * scene.background,
                },
            }
        }
        radiance += sum / nb as f32;
    }
    if !radiance.is_finite() {
        return (Vec3::ZERO, rays);
    }
    (radiance.max(Vec3::ZERO), rays)
}

#[cfg(test)]
mod tests {
    use std::f32::consts::PI;

    use super::*;
    use crate::engine::{EngineSettings, LightSelection};
    use crate::scene::{builtin, EnvMap, Light, Material, Scene};

    /// A Lambert floor of albedo 0.5 (the plane y = 0, 100 x 100, facing +Y), black background,
    /// no headlight.
    fn floor() -> Scene {
        let mut scene = Scene::empty("floor");
        let m = scene.add_material(Material::lambert("floor", Vec3::splat(0.5)));
        scene
            .add_mesh_grouped(
                &builtin::quad([-50.0, 0.0, -50.0], [0.0, 0.0, 100.0], [100.0, 0.0, 0.0]),
                m,
            )
            .unwrap();
        scene.background = Vec3::ZERO;
        scene.headlight = false;
        scene
    }

    fn engine(mut scene: Scene, integrator: Integrator, max_depth: u32) -> Engine {
        scene.finish_lights();
        Engine::new(
            scene,
            EngineSettings {
                seed: 7,
                max_depth,
                integrator,
                lights: LightSelection::All,
                ..EngineSettings::default()
            },
        )
    }

    /// The mean red radiance over `frames` frames of the camera ray from `from` to `target`
    /// (pixel `pixel`).
    fn mean(engine: &Engine, from: Vec3, target: Vec3, pixel: u32, frames: u32) -> f32 {
        let d = (target - from).normalize();
        let h = engine.accel().closest(from, d, f32::INFINITY);
        let sum: f64 = (0..frames)
            .map(|f| {
                let (l, _) = (engine.kernel)(engine, pixel, f, engine.light_for_frame(f), d, h);
                f64::from(l.x)
            })
            .sum();
        (sum / f64::from(frames)) as f32
    }

    const DIRECT: Integrator = Integrator::Direct {
        emitter_samples: 1,
        bsdf_samples: 1,
    };

    /// The `direct` kernel honours Mitsuba's one-sided surfaces and textures as the path
    /// tracer does: a one-sided floor lit from both sides is black seen from below and lit
    /// seen from above; two-sided, it is lit from both; a checkerboard's two colours show.
    #[test]
    fn direct_shading_is_one_sided_and_textured_like_the_path_tracer() {
        use crate::scene::texture::{Slot, Texture};
        let lit = |two_sided: bool, texture: Option<Texture>| {
            let mut scene = floor();
            scene.materials[0].two_sided = two_sided;
            if let Some(t) = texture {
                scene.materials[0]
                    .bind_texture(Slot::DiffuseReflectance, std::sync::Arc::new(t))
                    .unwrap();
            }
            for y in [2.0, -2.0] {
                scene.lights.push(Light::Point {
                    position: Vec3::new(0.0, y, 0.0),
                    intensity: Vec3::splat(10.0),
                });
            }
            let e = engine(scene, DIRECT, 0);
            let p = Vec3::new(0.2, 0.0, 0.1);
            let above = mean(&e, p + Vec3::new(0.0, 1.0, 0.3), p, 1, 4);
            let below = mean(&e, p - Vec3::new(0.0, 1.0, 0.3), p, 1, 4);
            (above, below)
        };
        let (above, below) = lit(false, None);
        assert!(above > 0.1 && below == 0.0, "one-sided: {above} {below}");
        let (above, below) = lit(true, None);
        assert!(
            above > 0.1 && (below - above).abs() < 1e-6 * above,
            "{above} {below}"
        );
        let white = lit(true, Some(Texture::Constant(Vec3::ONE))).0;
        assert!(
            (white / above - 2.0).abs() < 1e-4,
            "albedo 1 vs 0.5: {white} {above}"
        );
    }

    /// A camera ray towards floor point `p` (from above and to the side).
    fn eye(p: Vec3) -> Vec3 {
        p + Vec3::new(0.5, 1.0, 0.3)
    }

    /// Each delta emitter's irradiance E on the floor, seen as the Lambert floor's radiance
    /// 0.5 E / pi, equals its analytic value within 1e-4 (relative) by both integrators:
    /// point (intensity / r² times the cosine), Mitsuba's spot (the same times its linear
    /// falloff: full at 10 degrees off the axis, half at 25, none at 35 with a 20-degree beam
    /// and a 30-degree cutoff), directional (irradiance times the cosine). Mitsuba 3.9.1
    /// (`scalar_rgb`, `direct`, a 0.5-degree camera at the same floor points) gives 0.113882,
    /// 0.152010, 0.059243, 0 and 0.427057: the analytic values.
    #[test]
    fn delta_emitters_give_their_analytic_irradiance() {
        let k = 0.5 / PI;
        let mut cases: Vec<(Light, Vec3, f32)> = vec![
            (
                Light::Point {
                    position: Vec3::new(0.0, 2.0, 0.0),
                    intensity: Vec3::splat(4.0),
                },
                Vec3::X,
                k * 4.0 * (2.0 / 5f32.sqrt()) / 5.0,
            ),
            (
                Light::Directional {
                    direction: Vec3::new(1.0, -2.0, 0.0).normalize(),
                    irradiance: Vec3::splat(3.0),
                },
                Vec3::ZERO,
                k * 3.0 * 2.0 / 5f32.sqrt(),
            ),
        ];
        for deg in [10.0f32, 25.0, 35.0] {
            // Looking down: local +z is world -Y.
            let frame = glam::Mat3::from_cols(Vec3::X, Vec3::Z, -Vec3::Y);
            let spot = Light::spot(
                Vec3::new(0.0, 2.0, 0.0),
                frame,
                Vec3::splat(4.0),
                30.0,
                20.0,
            )
            .unwrap();
            let (t, c) = (deg.to_radians().tan(), deg.to_radians().cos());
            // Mitsuba's falloff: 1 inside the beam, (cutoff - angle) / (cutoff - beam) up to
            // the cutoff.
            let falloff = ((30.0 - deg) / 10.0).clamp(0.0, 1.0);
            let r2 = (2.0 / c) * (2.0 / c);
            cases.push((
                spot,
                Vec3::new(2.0 * t, 0.0, 0.0),
                k * 4.0 * falloff * c / r2,
            ));
        }
        for (light, p, want) in cases {
            for integrator in [DIRECT, Integrator::Path] {
                let mut scene = floor();
                scene.lights.push(light.clone());
                let e = engine(scene, integrator, 0);
                let got = mean(&e, eye(p), p, 0, 4);
                // 1e-4: the shadow ray starts at the hit point offset off the floor.
                assert!(
                    (got - want).abs() <= 1e-4 * want.max(1e-3),
                    "{integrator:?}, {light:?} at {p}: {got} vs {want}"
                );
            }
        }
    }

    /// Spot falloff against Mitsuba's formula (`falloff_curve` in `src/emitters/spot.cpp`):
    /// over 1,000 angles from 0 to 40 degrees, with Mitsuba's default beam width (3/4 of the
    /// cutoff) and a hard edge (beam = cutoff), within 1e-5.
    #[test]
    fn spot_falloff_is_mitsubas() {
        for (cutoff, beam) in [(20.0f32, 15.0f32), (30.0, 30.0), (35.0, 0.0)] {
            let Light::Spot {
                cos_cutoff,
                cos_beam,
                cutoff: c,
                inv_transition,
                ..
            } = Light::spot(Vec3::ZERO, glam::Mat3::IDENTITY, Vec3::ONE, cutoff, beam).unwrap()
            else {
                unreachable!()
            };
            for i in 0..1000 {
                let deg = 40.0 * i as f32 / 999.0;
                let cos = deg.to_radians().cos();
                let mitsuba = if cos > cutoff.to_radians().cos() {
                    if cos >= beam.to_radians().cos() {
                        1.0
                    } else {
                        (cutoff.to_radians() - cos.acos()) / (cutoff - beam).to_radians()
                    }
                } else {
                    0.0
                };
                let got = crate::scene::spot_falloff(cos, cos_cutoff, cos_beam, c, inv_transition);
                assert!(
                    (got - mitsuba).abs() < 1e-5,
                    "cutoff {cutoff}, beam {beam}, {deg} deg: {got} vs {mitsuba}"
                );
            }
        }
        assert!(Light::spot(Vec3::ZERO, glam::Mat3::IDENTITY, Vec3::ONE, 20.0, 25.0).is_err());
        assert!(Light::spot(Vec3::ZERO, glam::Mat3::IDENTITY, Vec3::ONE, 0.0, 0.0).is_err());
    }

    /// A constant environment of radiance 0.7 (Mitsuba's `constant`) and a uniform lat-long
    /// map of 0.7 in a rotated Mitsuba frame light the floor with E = 0.7 pi: its radiance is
    /// 0.35 within 2% (mean of 512 frames at 4 points, both integrators; Mitsuba 3.9.1 gives
    /// 0.3505 for the constant at 1,024 spp), and a camera ray into the sky sees 0.7 exactly.
    #[test]
    fn constant_and_envmap_light_the_floor_with_pi_times_their_radiance() {
        for map in [false, true] {
            let mut scene = floor();
            if map {
                let env = EnvMap::from_texels(8, 4, vec![Vec3::splat(0.7); 32], 1.0, 0.0)
                    .with_mitsuba_to_world(glam::Mat3::from_rotation_x(0.7))
                    .unwrap();
                scene.environment = Some(std::sync::Arc::new(env));
            } else {
                scene.set_constant_environment(Vec3::splat(0.7)).unwrap();
            }
            for integrator in [DIRECT, Integrator::Path] {
                let e = engine(scene.clone(), integrator, 0);
                for k in 0..4u32 {
                    let p = Vec3::new(k as f32, 0.0, -(k as f32));
                    let got = mean(&e, eye(p), p, k, 512);
                    assert!(
                        (got / 0.35 - 1.0).abs() < 0.02,
                        "map {map}, {integrator:?}, point {p}: {got}"
                    );
                }
                let sky = mean(&e, Vec3::Y, Vec3::new(0.3, 5.0, 0.1), 0, 1);
                assert!((sky - 0.7).abs() < 1e-6, "sky {sky}");
            }
        }
    }

    /// The 2 x 2 emitter of radiance 3 one unit above the floor gives the point below its
    /// centre E = 4 L A / sqrt(1 + A²) atan(A / sqrt(1 + A²)) with A = 1 (the form factor
    /// of a parallel square): the floor's radiance 0.5 E / pi within 1% over 1,024 frames,
    /// by both integrators; seen from above, the emitter's back is black (one-sided, as
    /// Mitsuba's area emitters). Mitsuba 3.9.1 (`rectangle` with an `area` emitter, 1,024 spp)
    /// gives 0.8314 (`direct`), 0.8306 (`path`, max_depth 2), 0.8302 (`direct` 3/2); the
    /// analytic value is 0.8312.
    #[test]
    fn area_emitters_give_the_form_factor_irradiance_and_emit_on_their_front() {
        let a = 1.0f32 / 2f32.sqrt();
        let want = 0.5 / PI * 4.0 * 3.0 * a * a.atan();
        for integrator in [DIRECT, Integrator::Path] {
            let mut e = super::super::light::tests::lit_floor(false, LightSelection::All);
            e.settings.integrator = integrator;
            let e = Engine::new(e.scene.clone(), e.settings);
            let got = mean(&e, Vec3::new(3.0, 0.5, 0.0), Vec3::ZERO, 0, 1024);
            assert!(
                (got / want - 1.0).abs() < 0.01,
                "{integrator:?}: {got} vs {want}"
            );
            // From above, the emitter's back.
            let back = mean(&e, Vec3::new(0.0, 3.0, 0.0), Vec3::new(0.0, 1.0, 0.0), 0, 1);
            assert_eq!(back, 0.0, "{integrator:?}");
            let front = mean(&e, Vec3::new(0.5, 0.2, 0.0), Vec3::new(0.0, 1.0, 0.0), 0, 1);
            assert!((front - 3.0).abs() < 1e-6, "{integrator:?}: front {front}");
        }
    }

    /// Mitsuba's `direct` estimates the direct light as the path tracer does at tessera's
    /// max_depth 0 (Mitsuba's 2): on the lit floor with an area light, and with an area and a
    /// point light (all lights per vertex), every count pair (1,1), (3,2), (1,0) agrees with
    /// the path tracer's mean within 1.5% at 8 points (2,048 frames each), and so does (0,1),
    /// BSDF samples only (16,384 frames), without the point light (which no BSDF sample can hit).
    #[test]
    fn direct_integrator_agrees_with_the_path_tracer_at_depth_0() {
        for point_light in [false, true] {
            direct_agrees_with_path(point_light);
        }
    }

    fn direct_agrees_with_path(point_light: bool) {
        let base = super::super::light::tests::lit_floor(point_light, LightSelection::All);
        let path = Engine::new(base.scene.clone(), base.settings);
        let points: Vec<Vec3> = (0..8)
            .map(|k| Vec3::new(-2.0 + 0.6 * k as f32, 0.0, -1.5 + 0.4 * k as f32))
            .collect();
        let from = Vec3::new(-4.5, 0.5, -4.5);
        let reference: Vec<f32> = (0..8u32)
            .map(|k| mean(&path, from, points[k as usize], k, 2048))
            .collect();
        let pairs: &[(u32, u32)] = if point_light {
            &[(1, 1), (3, 2), (1, 0)]
        } else {
            &[(1, 1), (3, 2), (1, 0), (0, 1)]
        };
        for &(ne, nb) in pairs {
            let mut settings = base.settings;
            settings.integrator = Integrator::Direct {
                emitter_samples: ne,
                bsdf_samples: nb,
            };
            let direct = Engine::new(base.scene.clone(), settings);
            // BSDF samples alone hit the small light rarely far from it: more frames.
            let frames = if ne == 0 { 16384 } else { 2048 };
            for k in 0..8u32 {
                let got = mean(&direct, from, points[k as usize], k, frames);
                let want = reference[k as usize];
                assert!(
                    want > 0.0 && (got / want - 1.0).abs() < 0.015,
                    "({ne}, {nb}) at {}: {got} vs path {want}",
                    points[k as usize]
                );
            }
        }
    }

    /// `hide_emitters`: a camera ray at the emitter passes through it and sees the floor
    /// behind (exactly the value of a ray that starts past the emitter), a ray into the sky
    /// sees black instead of the constant environment, and the emitter still lights the
    /// floor; without it the ray sees the emitter's radiance. Both integrators.
    #[test]
    fn hidden_emitters_are_passed_through_and_the_sky_is_black() {
        for integrator in [DIRECT, Integrator::Path] {
            let base = super::super::light::tests::lit_floor(false, LightSelection::All);
            let mut scene = base.scene.clone();
            scene.set_constant_environment(Vec3::splat(0.2)).unwrap();
            scene.finish_lights();
            let mut settings = base.settings;
            settings.integrator = integrator;
            let shown = Engine::new(scene.clone(), settings);
            settings.hide_emitters = true;
            let hidden = Engine::new(scene, settings);
            let from = Vec3::new(0.2, 0.5, 0.1);
            let up = Vec3::new(0.2, 1.0, 0.1);
            assert!((mean(&shown, from, up, 0, 1) - 3.0).abs() < 1e-6);
            assert_eq!(mean(&hidden, from, up, 0, 1), 0.0, "the sky behind");
            assert!(mean(&shown, Vec3::Y * 3.0, Vec3::new(3.0, 9.0, 0.0), 0, 1) > 0.19);
            assert_eq!(
                mean(&hidden, Vec3::Y * 3.0, Vec3::new(3.0, 9.0, 0.0), 0, 1),
                0.0
            );
            // From below the floor's far side up through the emitter onto... the floor: a ray
            // from above the emitter down through it.
            let (top, target) = (Vec3::new(0.1, 2.0, 0.2), Vec3::new(0.3, 0.0, 0.1));
            let d = (target - top).normalize();
            let through = mean(&hidden, top, target, 3, 8);
            let past = top + d * ((2.0 - 0.99) / -d.y);
            let h = hidden.accel().closest(past, d, f32::INFINITY);
            let want: f32 = (0..8u32)
                .map(|f| {
                    (hidden.kernel)(&hidden, 3, f, hidden.light_for_frame(f), d, h)
                        .0
                        .x
                })
                .sum::<f32>()
                / 8.0;
            assert!(
                through > 0.0 && (through - want).abs() <= 1e-5 * want,
                "{through} vs {want}"
            );
        }
    }

    /// Mitsuba's `max_depth` mapping: 0 is black, 1 shows only the emitters (the floor
    /// under the lamp is black, the lamp is its radiance), 2 is direct light only (the path
    /// tracer at tessera's depth 0), n is n - 2 bounces, -1 tessera's limit; `rr_depth` 5 is
    /// tessera's 4; negative depths below -1 and rr_depth 0 are refused.
    #[test]
    fn mitsuba_max_depth_maps_to_tessera_depths() {
        use crate::engine::keys::apply_host_keys;
        let base = super::super::light::tests::lit_floor(false, LightSelection::All);
        let render = |depth: i32, from: Vec3, target: Vec3| {
            let mut scene = base.scene.clone();
            scene.set_mitsuba_path(depth, 5, false).unwrap();
            let mut settings = EngineSettings::for_scene(&scene, 3);
            let mut o = scene.effect_overrides;
            apply_host_keys(&scene.render_set, &mut settings, &mut o).unwrap();
            assert_eq!(settings.rr_depth, 4);
            assert_eq!(settings.lights, LightSelection::All);
            assert_eq!(settings.hide_emitters, depth == 0);
            let e = Engine::new(scene, settings);
            (mean(&e, from, target, 0, 256), e.settings.max_depth)
        };
        let floor = (Vec3::new(3.0, 0.5, 0.0), Vec3::ZERO);
        let lamp = (Vec3::new(0.5, 0.2, 0.0), Vec3::new(0.0, 1.0, 0.0));
        assert_eq!(render(0, floor.0, floor.1).0, 0.0);
        assert_eq!(render(0, lamp.0, lamp.1).0, 0.0);
        assert_eq!(
            render(1, floor.0, floor.1).0,
            0.0,
            "depth 1: no direct light"
        );
        assert!((render(1, lamp.0, lamp.1).0 - 3.0).abs() < 1e-6);
        let a = 1.0f32 / 2f32.sqrt();
        let direct = 0.5 / PI * 4.0 * 3.0 * a * a.atan();
        // Mitsuba's 2 segments: one bounce whose last vertex only collects emission.
        let (d2, depth) = render(2, floor.0, floor.1);
        assert_eq!(depth, 1);
        assert!(
            (d2 / direct - 1.0).abs() < 0.02,
            "depth 2: {d2} vs {direct}"
        );
        assert_eq!(render(5, floor.0, floor.1).1, 4);
        assert_eq!(render(-1, floor.0, floor.1).1, crate::scene::MAX_DEPTH);
        // A mirror under a constant sky at Mitsuba's depth 2 shows the sky: the one bounce's
        // BSDF sample collects the emission a light sample cannot reach (a delta lobe); with
        // the depth rule of old (no bounce) it was black.
        let mut sky = self::floor();
        sky.materials[0].bsdf = crate::scene::Bsdf::SmoothConductor {
            specular: Vec3::ONE,
            eta: Vec3::ZERO,
            k: Vec3::ONE,
        };
        sky.set_constant_environment(Vec3::splat(0.7)).unwrap();
        sky.set_mitsuba_path(2, 5, false).unwrap();
        let mut settings = EngineSettings::for_scene(&sky, 3);
        let mut o = sky.effect_overrides;
        apply_host_keys(&sky.render_set, &mut settings, &mut o).unwrap();
        assert!(!settings.last_vertex_nee);
        let e = Engine::new(sky, settings);
        let p = Vec3::new(0.3, 0.0, 0.2);
        let mirrored = mean(&e, eye(p), p, 0, 16);
        assert!(
            (mirrored - 0.7).abs() < 1e-5,
            "the mirror shows {mirrored}, not the sky's 0.7"
        );
        let mut scene = base.scene.clone();
        assert!(scene.set_mitsuba_path(-2, 5, false).is_err());
        assert!(scene.set_mitsuba_path(3, 0, false).is_err());
        assert!(scene.set_mitsuba_direct(0, 0, false).is_err());
    }

    /// Several emitters are summed as Mitsuba sums them: the lit floor's area light (2 x 2,
    /// radiance 3) and point light (intensity 4 at (2, 2, 0.5)), a spot (intensity 5 at
    /// (1, 2, 1) looking down, cutoff 30, beam 15 degrees) and a constant environment of 0.2,
    /// all lights per vertex, give the floor point (1.5, 0, 0.5) Mitsuba 3.9.1's radiance
    /// 0.569 (0.5703 by `direct`, 0.5683 by `path` max_depth 2, 4,096 spp, each +-0.0012)
    /// within 1.2% (4,096 frames), by both integrators.
    #[test]
    fn several_emitters_sum_as_in_mitsuba() {
        let base = super::super::light::tests::lit_floor(true, LightSelection::All);
        let mut scene = base.scene.clone();
        let down = glam::Mat3::from_cols(Vec3::X, Vec3::Z, -Vec3::Y);
        scene.lights.push(
            Light::spot(Vec3::new(1.0, 2.0, 1.0), down, Vec3::splat(5.0), 30.0, 15.0).unwrap(),
        );
        scene.set_constant_environment(Vec3::splat(0.2)).unwrap();
        let p = Vec3::new(1.5, 0.0, 0.5);
        for integrator in [DIRECT, Integrator::Path] {
            let e = engine(scene.clone(), integrator, 0);
            assert_eq!(e.light_count(), 4);
            let got = mean(&e, eye(p), p, 5, 4096);
            assert!(
                (got / 0.569 - 1.0).abs() < 0.012,
                "{integrator:?}: {got} vs Mitsuba's 0.569"
            );
        }
    }
}
