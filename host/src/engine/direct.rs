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
use super::path::{leave, sample_bounce, skip_emitters, KernelFlags, KernelFn, Vertex};
use super::path::DIMS_PER_BOUNCE;
use super::{Engine, Hit};
use crate::scene::{Bsdf, Integrator};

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
    let mut radiance = Vec3::ZERO;
    if !hide && material.emission != Vec3::ZERO && s.front_face {
        radiance += material.emission;
    }
    if GENERAL {
        radiance += material.ambient;
    }
    let n = if GENERAL && matches!(material.bsdf, Bsdf::Dielectric { .. }) && !s.front_face {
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
                            power_heuristic(pdf, area_pdf(engine, origin, h2.prim, wi, h2.t) * ratio)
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
