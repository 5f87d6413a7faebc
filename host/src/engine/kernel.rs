//! Provides the path-tracing kernel behind the `shade` service: from a primary hit, diffuse
//! bounces up to `max_depth` with Russian roulette, next-event estimation towards the frame's one
//! light (weighted by the light count L, thesis 6.2) with a shadow ray, emission, and the
//! background for escaping paths.

use glam::Vec3;
use tessera_sdk::abi::HEADLIGHT;
use tessera_sdk::sampler::{sample_1d, sample_2d, DIM_PATH_BASE};

use super::{offset_ray_origin, Engine, Hit};
use crate::scene::{Light, MaterialKind};

/// Random-number dimensions used per bounce.
const DIMS_PER_BOUNCE: u32 = 4;

/// An orthonormal basis around unit vector `n` (Duff et al. 2017, branchless).
#[inline]
fn basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// A cosine-distributed direction around `n` from two uniform numbers.
#[inline]
pub fn cosine_hemisphere(n: Vec3, u: [f32; 2]) -> Vec3 {
    let r = u[0].sqrt();
    let phi = 2.0 * std::f32::consts::PI * u[1];
    let (t, b) = basis(n);
    let z = (1.0 - u[0]).max(0.0).sqrt();
    (t * (r * phi.cos()) + b * (r * phi.sin()) + n * z).normalize()
}

/// Radiance arriving against the primary ray direction `d` whose closest hit is `first`; returns it and
/// the number of secondary rays traced. Never returns a non-finite value for finite input.
pub fn radiance(
    engine: &Engine,
    pixel: u32,
    frame: u32,
    light: u32,
    d: Vec3,
    first: Option<Hit>,
) -> (Vec3, u64) {
    let settings = &engine.settings;
    let scene = &engine.scene;
    let seed = settings.seed;
    if d == Vec3::ZERO {
        return (Vec3::ZERO, 0);
    }
    let mut rays = 0u64;
    let mut radiance = Vec3::ZERO;
    let mut beta = Vec3::ONE;
    let mut dir = d.normalize();
    let mut hit = first;
    let light_weight = engine.light_count().max(1) as f32;
    let mut depth = 0u32;
    loop {
        let Some(h) = hit else {
            radiance += beta * engine.background(dir);
            break;
        };
        let s = engine.surface_at(dir, &h);
        let material = &scene.materials[s.material as usize];
        // Emitters are not sampled by next-event estimation yet, so every path vertex counts
        // the emission it sees (pure path tracing for area lights).
        radiance += beta * material.emission;
        let MaterialKind::Lambert { albedo } = material.kind;
        let origin = offset_ray_origin(s.position, s.geometric_normal);

        // Next-event estimation towards this frame's light.
        let (light_pos, intensity) = match (light, scene.lights.get(light as usize)) {
            (HEADLIGHT, _) => (engine.headlight_position, scene.headlight_intensity),
            (
                _,
                Some(Light::Point {
                    position,
                    intensity,
                }),
            ) => (*position, *intensity),
            _ => (Vec3::ZERO, Vec3::ZERO),
        };
        if intensity != Vec3::ZERO {
            let to_light = light_pos - origin;
            let dist2 = to_light.length_squared();
            let cos = s.normal.dot(to_light);
            if cos > 0.0 && dist2 > 0.0 && s.geometric_normal.dot(to_light) > 0.0 {
                rays += 1;
                if !engine.accel().occluded(origin, to_light, 1.0 - 1e-4) {
                    let cos = cos / dist2.sqrt();
                    radiance += beta
                        * albedo
                        * std::f32::consts::FRAC_1_PI
                        * intensity
                        * (cos / dist2 * light_weight);
                }
            }
        }

        if depth >= settings.max_depth {
            break;
        }
        let dim = DIM_PATH_BASE + depth * DIMS_PER_BOUNCE;
        beta *= albedo;
        if depth >= settings.rr_depth {
            let q = beta.max_element().min(0.95);
            if q <= 0.0 || sample_1d(seed, pixel, frame, dim + 2) >= q {
                break;
            }
            beta /= q;
        }
        if beta == Vec3::ZERO {
            break;
        }
        let wi = cosine_hemisphere(s.normal, sample_2d(seed, pixel, frame, dim));
        if wi.dot(s.geometric_normal) <= 0.0 {
            // The shading normal bent the sample below the surface: the path ends.
            break;
        }
        rays += 1;
        hit = engine.accel().closest(origin, wi, f32::INFINITY);
        dir = wi;
        depth += 1;
    }
    (radiance, rays)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::EngineSettings;
    use crate::scene::{builtin, Material, Scene};

    #[test]
    fn cosine_samples_are_unit_and_in_the_hemisphere() {
        for i in 0..1000u32 {
            let n = Vec3::new(0.3, -0.5, 0.8).normalize();
            let w = cosine_hemisphere(n, sample_2d(1, i, 0, 0));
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
        scene
            .add_mesh(&builtin::icosphere(Vec3::ZERO, 1.0, 3, false), mat)
            .unwrap();
        scene.headlight_intensity = Vec3::ZERO;
        for depth in [0u32, 1, 4] {
            let settings = EngineSettings {
                seed: 1,
                max_depth: depth,
                rr_depth: 100,
            };
            let engine = Engine::new(scene.clone(), settings);
            let expected: f32 = (0..=depth).map(|k| 0.5f32.powi(k as i32)).sum();
            for i in 0..200u32 {
                let o = Vec3::new(0.1, 0.05, -0.02);
                let d = cosine_hemisphere(Vec3::Y, sample_2d(9, i, 0, 0)) - Vec3::Y * 0.5;
                let first = engine.accel().closest(o, d, f32::INFINITY);
                assert!(first.is_some(), "ray {i} escaped the closed sphere");
                let (l, _) = radiance(&engine, i, 0, HEADLIGHT, d, first);
                assert!(
                    (l - Vec3::splat(expected)).abs().max_element() < 1e-5,
                    "depth {depth}: {l} != {expected}"
                );
            }
        }
    }
}
