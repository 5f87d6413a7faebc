//! Provides what both integrators share at a surface: sampling the frame's one light (thesis
//! 6.2), the solid-angle pdfs that multiple importance sampling needs, and next-event
//! estimation with shadow rays that handles smooth shading normals on coarse meshes.
//!
//! Shading normals. A mesh with vertex normals has two normals at a hit: the flat triangle's
//! (geometric, `ng`) and the interpolated one (`ns`). The cosine and the BSDF use `ns`, so the
//! shading is continuous across edges. A light that `ns` sees but that lies below the triangle's
//! plane (the "terminator" band of a coarse sphere, up to ~37 degrees wide on an icosahedron)
//! would be cut off at every triangle edge if the shadow ray started on the flat triangle: it
//! would hit the neighbouring triangles, giving black facets. There the shadow ray starts from
//! the point lifted onto the smooth surface the vertex normals describe (Hanika, "Hacking the
//! Shadow Terminator", Ray Tracing Gems II ch. 4, 2021) and skips its own triangle. The lift
//! is used only on the convex side (where it moves the point towards the viewer), so a light
//! behind a concave or flat surface never leaks through it.
//!
//! This file holds the next-event estimate and what it needs at a vertex (the MIS weights, the
//! shading frame); `sample.rs` samples a light and gives the pdfs, `dimensions.rs` the random
//! dimensions each light draws from.

mod dimensions;
mod sample;

use glam::Vec3;
use tessera_sdk::abi::HEADLIGHT;

use super::{Engine, Surface};
use crate::scene::Material;
use dimensions::light_sample_index;
pub(super) use sample::area_pdf;
use sample::sample_light;
pub(crate) use sample::Emitter;

/// Power heuristic (beta = 2) weight of a strategy with pdf `a` against one with pdf `b`.
#[inline]
pub(super) fn power_heuristic(a: f32, b: f32) -> f32 {
    let (a2, b2) = (a * a, b * b);
    if a2 + b2 > 0.0 && (a2 + b2).is_finite() {
        a2 / (a2 + b2)
    } else if a.is_infinite() {
        1.0
    } else {
        0.0
    }
}

/// `power_heuristic(a, b) / a` for a > 0 (a light sample's MIS weight over its pdf) with one
/// division: a / (a² + b²); 0 where that sum is 0 or not finite, as `power_heuristic` gives.
#[inline]
fn power_heuristic_over_first(a: f32, b: f32) -> f32 {
    let s = a * a + b * b;
    if s > 0.0 && s.is_finite() {
        a / s
    } else {
        0.0
    }
}

/// The local shading frame at a surface: tangent, bitangent and normal.
#[derive(Clone, Copy)]
pub(super) struct ShadingFrame {
    pub t: Vec3,
    pub b: Vec3,
    pub n: Vec3,
}

impl ShadingFrame {
    #[inline]
    pub fn new(n: Vec3) -> Self {
        let (t, b) = tessera_sdk::warp::orthonormal_basis(n);
        ShadingFrame { t, b, n }
    }

    #[inline]
    pub fn to_local(self, w: Vec3) -> Vec3 {
        Vec3::new(w.dot(self.t), w.dot(self.b), w.dot(self.n))
    }

    #[inline]
    pub fn to_world(self, w: Vec3) -> Vec3 {
        self.t * w.x + self.b * w.y + self.n * w.z
    }
}

/// Where one next-event estimate is taken.
#[derive(Clone, Copy)]
pub(super) struct NeeQuery<'a> {
    pub surface: &'a Surface,
    pub material: &'a Material,
    pub frame: &'a ShadingFrame,
    /// Outgoing direction in the local frame.
    pub wo: Vec3,
    /// The frame's light (index or `HEADLIGHT`).
    pub light: u32,
    pub pixel: u32,
    pub frame_index: u32,
    /// The numbers of (seed, pixel, frame_index).
    pub numbers: &'a tessera_sdk::sampler::PixelSample,
    /// First random dimension of this vertex: the light sample uses `dim` and `dim + 1`
    /// unless it was drawn with the bounce that led here ([`NeeQuery::u`]), and `dim + 2`
    /// for the triangle choice of lights with many triangles.
    pub dim: u32,
    /// Whether a BSDF sample of this vertex also gathers emitted light, so the light sample
    /// takes its multiple-importance weight rather than the full contribution.
    pub mis: bool,
    /// Factor on the BSDF pdf in that weight: the BSDF samples per light sample (1 in the path
    /// tracer; Mitsuba's `direct` weighs each strategy's pdf by its share of the samples).
    pub bsdf_ratio: f32,
    /// The light sample's two numbers when the caller drew them (jointly with the bounce that
    /// led here). Used by light 0 only, and only where every frame samples it at the path's
    /// own index (one light, or `engine.lights=all`): with one light of several per frame,
    /// light j draws at index frame / L, and its sequence must come from one set of numbers.
    pub u: Option<[f32; 2]>,
}

/// Next-event estimation towards the frame's light, or towards every light when the settings
/// say so (each light with its own random dimensions): as [`direct_light`].
#[inline]
pub(super) fn direct_lights<
    const SHADOWS: bool,
    const ENV: bool,
    const AREA: bool,
    const GENERAL: bool,
>(
    engine: &Engine,
    q: &NeeQuery<'_>,
) -> (Vec3, u64) {
    let count = engine.light_count();
    if engine.settings.lights == crate::engine::LightSelection::OnePerFrame || count <= 1 {
        return direct_light::<SHADOWS, ENV, AREA, GENERAL>(engine, q);
    }
    let (mut sum, mut rays) = (Vec3::ZERO, 0);
    for light in 0..count {
        let qi = NeeQuery { light, ..*q };
        let (l, r) = direct_light::<SHADOWS, ENV, AREA, GENERAL>(engine, &qi);
        sum += l;
        rays += r;
    }
    (sum, rays)
}

/// Next-event estimation towards the frame's light: the contribution leaving towards `wo`
/// (before the path throughput) and the number of shadow rays traced.
#[inline]
pub(super) fn direct_light<
    const SHADOWS: bool,
    const ENV: bool,
    const AREA: bool,
    const GENERAL: bool,
>(
    engine: &Engine,
    q: &NeeQuery<'_>,
) -> (Vec3, u64) {
    let seed = engine.settings.seed;
    let sampler = engine.settings.sampler;
    let s = q.surface;
    let (index, dim) = light_sample_index(engine, q);
    // With one light per frame among several, light j draws at index frame / L: another
    // pixel sample than the path's.
    let other;
    let numbers = if index == q.frame_index {
        q.numbers
    } else {
        other = sampler.pixel_sample(seed, q.pixel, index);
        &other
    };
    let own_index =
        engine.settings.lights == crate::engine::LightSelection::All || engine.light_count() <= 1;
    let u = match q.u {
        Some(u) if q.light == 0 && own_index => u,
        _ => numbers.sample_2d(dim),
    };
    let origin = s.origin;
    let fine = || numbers.sample_1d(dim + 2);
    let Some(ls) = sample_light::<ENV, AREA>(engine, q.light, origin, u, fine) else {
        return (Vec3::ZERO, 0);
    };
    let wi_l = q.frame.to_local(ls.wi);
    // Every non-delta lobe reflects: a light below the shading hemisphere adds nothing.
    if wi_l.z <= 0.0 {
        return (Vec3::ZERO, 0);
    }
    let (f, pdf_b) = if GENERAL {
        count!(engine, general);
        (
            q.material.bsdf.eval(q.wo, wi_l),
            q.material.bsdf.pdf(q.wo, wi_l),
        )
    } else {
        let albedo = engine.albedo[s.material as usize];
        (
            albedo * std::f32::consts::FRAC_1_PI,
            wi_l.z * std::f32::consts::FRAC_1_PI,
        )
    };
    let contrib = f * ls.li * wi_l.z;
    if contrib == Vec3::ZERO {
        return (Vec3::ZERO, 0);
    }
    let mut rays = 0;
    if SHADOWS {
        count!(engine, shadow_rays);
        rays = 1;
        let blocked = if ls.wi.dot(s.geometric_normal) > 0.0 {
            engine.accel().occluded(origin, ls.wi, ls.dist)
        } else {
            // The terminator band: the light is below the flat triangle but above the smooth
            // surface (see the module documentation).
            match engine.terminator_origin(s) {
                Some(lifted) => {
                    let t_max = ls.dist - (lifted - s.position).length();
                    t_max <= 0.0 || engine.accel().occluded_except(lifted, ls.wi, t_max, s.prim)
                }
                None => true,
            }
        };
        if blocked {
            return (Vec3::ZERO, rays);
        }
    } else if ls.wi.dot(s.geometric_normal) <= 0.0 && engine.terminator_origin(s).is_none() {
        // Without shadow rays a light behind a flat or concave surface still cannot reach it.
        return (Vec3::ZERO, 0);
    }
    let weight = if ls.pdf > 0.0 {
        if q.mis {
            power_heuristic_over_first(ls.pdf, pdf_b * q.bsdf_ratio)
        } else {
            1.0 / ls.pdf
        }
    } else if q.light == HEADLIGHT {
        1.0
    } else {
        // Delta light: one light per frame, weighted by L (1 when every light is sampled).
        1.0 / engine.light_selection_pdf()
    };
    (contrib * weight, rays)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::engine::{EngineSettings, Integrator};
    use crate::scene::{builtin, CameraDesc, Light, Scene};

    /// A 20-triangle icosahedron (level 0) of radius 1 with or without its vertex normals,
    /// under a point light to the side, so the terminator crosses the visible face.
    fn icosahedron(smooth: bool) -> Engine {
        let mut scene = Scene::empty("icosahedron");
        let m = scene.add_material(Material::lambert("white", Vec3::splat(0.8)));
        let ico = builtin::icosphere(Vec3::ZERO, 1.0, 0, smooth);
        assert_eq!(ico.triangles.len(), 20);
        scene.add_mesh_grouped(&ico, m).unwrap();
        scene.lights.push(Light::Point {
            position: Vec3::new(6.0, 1.0, 2.0),
            intensity: Vec3::splat(40.0),
        });
        scene.background = Vec3::ZERO;
        scene.camera = CameraDesc {
            position: Vec3::new(0.0, 0.0, 3.5),
            look_at: Vec3::ZERO,
            up: Vec3::Y,
            fov_deg: 40.0,
            sensor: None,
        };
        scene.finish_lights();
        Engine::new(
            scene,
            EngineSettings {
                seed: 1,
                max_depth: 0,
                rr_depth: 3,
                integrator: Integrator::Whitted,
                ..EngineSettings::default()
            },
        )
    }

    /// (largest step between neighbouring pixels on different triangles, largest step
    /// between neighbouring pixels on the same triangle, pixels lit beyond the smooth
    /// terminator) over a 128x128 image of pixel-centre rays.
    fn steps(engine: &Engine) -> (f32, f32, usize) {
        const N: u32 = 128;
        let cam = engine.scene.camera.info(N, N).unwrap();
        let light_pos = Vec3::new(6.0, 1.0, 2.0);
        let mut img = vec![None; (N * N) as usize];
        let mut leaks = 0;
        for y in 0..N {
            for x in 0..N {
                let (o, d) = cam.primary_ray(x as f32 + 0.5, y as f32 + 0.5);
                if let Some(h) = engine.accel().closest(o, d, f32::INFINITY) {
                    let (l, _) = (engine.kernel)(engine, y * N + x, 0, 0, d, Some(h));
                    let s = engine.surface_at(d.normalize(), &h);
                    if s.normal.dot(light_pos - s.position) <= 0.0 && l.x > 0.0 {
                        leaks += 1;
                    }
                    img[(y * N + x) as usize] = Some((l.x, h.prim));
                }
            }
        }
        let (mut across, mut within) = (0.0f32, 0.0f32);
        for y in 0..N - 1 {
            for x in 0..N - 1 {
                let Some((a, pa)) = img[(y * N + x) as usize] else {
                    continue;
                };
                for (dx, dy) in [(1, 0), (0, 1)] {
                    if let Some((b, pb)) = img[((y + dy) * N + x + dx) as usize] {
                        let step = (a - b).abs();
                        if pa == pb {
                            within = within.max(step);
                        } else {
                            across = across.max(step);
                        }
                    }
                }
            }
        }
        (across, within, leaks)
    }

    /// Smooth shading of a coarse sphere is continuous across its edges, also in the
    /// terminator band, where shadow rays from the flat triangles would hit the neighbours:
    /// the largest step between pixels on neighbouring triangles is at most 1.5x the largest
    /// step within one triangle (the shading gradient times a pixel, plus the jitter of the
    /// edge position within a pixel). Flat shading, the control, jumps by far more (> 4x).
    /// No pixel beyond the smooth terminator receives light.
    #[test]
    fn coarse_sphere_shades_without_edges_or_terminator_facets() {
        let (across, within, leaks) = steps(&icosahedron(true));
        assert!(within > 0.0);
        assert!(
            across <= 1.5 * within,
            "smooth: step across edges {across} vs within triangles {within}"
        );
        assert_eq!(leaks, 0, "pixels lit beyond the terminator");
        let (across, within, _) = steps(&icosahedron(false));
        assert!(
            across > 4.0 * within.max(1e-3),
            "flat control: across {across}, within {within}"
        );
    }

    /// No light leaks through a smooth closed surface: a camera inside a smooth icosphere with
    /// the point light outside sees black everywhere (the background is black too).
    #[test]
    fn no_light_leaks_into_a_closed_smooth_sphere() {
        let mut scene = Scene::empty("inside");
        let m = scene.add_material(Material::lambert("white", Vec3::splat(0.8)));
        scene
            .add_mesh_grouped(&builtin::icosphere(Vec3::ZERO, 1.0, 1, true), m)
            .unwrap();
        scene.lights.push(Light::Point {
            position: Vec3::new(0.0, 0.0, 3.0),
            intensity: Vec3::splat(40.0),
        });
        scene.background = Vec3::ZERO;
        scene.camera = CameraDesc {
            position: Vec3::new(0.0, 0.0, 0.2),
            look_at: Vec3::new(0.0, 0.0, 1.0),
            up: Vec3::Y,
            fov_deg: 120.0,
            sensor: None,
        };
        scene.finish_lights();
        for integrator in [Integrator::Whitted, Integrator::Path] {
            let engine = Engine::new(
                scene.clone(),
                EngineSettings {
                    seed: 1,
                    max_depth: 2,
                    rr_depth: 3,
                    integrator,
                    ..EngineSettings::default()
                },
            );
            let cam = engine.scene.camera.info(48, 48).unwrap();
            for i in 0..48 * 48u32 {
                let (o, d) = cam.primary_ray((i % 48) as f32 + 0.5, (i / 48) as f32 + 0.5);
                let h = engine.accel().closest(o, d, f32::INFINITY);
                assert!(h.is_some(), "the sphere is closed");
                let (l, _) = (engine.kernel)(&engine, i, 0, 0, d, h);
                assert_eq!(l, Vec3::ZERO, "{integrator:?}: light leaked into pixel {i}");
            }
        }
    }

    /// A 2x2 emitter in the plane y = 1 facing down (-Y), over a grey floor at y = 0, plus
    /// optionally a point light; Lambert floor.
    pub(crate) fn lit_floor(point_light: bool, lights: crate::engine::LightSelection) -> Engine {
        let mut scene = Scene::empty("lit-floor");
        let floor = scene.add_material(Material::lambert("floor", Vec3::splat(0.5)));
        let mut emitter = Material::lambert("light", Vec3::ZERO);
        emitter.emission = Vec3::splat(3.0);
        let light = scene.add_material(emitter);
        scene
            .add_mesh_grouped(
                &builtin::quad([-5.0, 0.0, -5.0], [0.0, 0.0, 10.0], [10.0, 0.0, 0.0]),
                floor,
            )
            .unwrap();
        // Edges a = +X, b = +Z: normal a x b = -Y, facing the floor.
        scene
            .add_mesh_grouped(
                &builtin::quad([-1.0, 1.0, -1.0], [2.0, 0.0, 0.0], [0.0, 0.0, 2.0]),
                light,
            )
            .unwrap();
        if point_light {
            scene.lights.push(Light::Point {
                position: Vec3::new(2.0, 2.0, 0.5),
                intensity: Vec3::splat(4.0),
            });
        }
        scene.background = Vec3::ZERO;
        scene.finish_lights();
        Engine::new(
            scene,
            EngineSettings {
                seed: 3,
                max_depth: 0,
                rr_depth: 4,
                integrator: Integrator::Path,
                lights,
                ..EngineSettings::default()
            },
        )
    }

    /// The index of the scene's (first) area light.
    pub(super) fn area_light_index(engine: &Engine) -> u32 {
        engine
            .scene
            .lights
            .iter()
            .position(|l| matches!(l, Light::Area { .. }))
            .unwrap() as u32
    }

    /// The one-division MIS weight of a light sample equals `power_heuristic(a, b) / a`
    /// within 2 ulp-sized relative error (4e-7) over twelve decades of pdfs, and both give 0
    /// where the squares overflow or underflow.
    #[test]
    fn light_weight_over_pdf_is_the_power_heuristic_over_the_pdf() {
        let mut rng = crate::test_rng::Rng::new(17);
        for _ in 0..100_000 {
            let a = 10f32.powf(rng.f32() * 12.0 - 6.0);
            let b = if rng.f32() < 0.1 {
                0.0
            } else {
                10f32.powf(rng.f32() * 12.0 - 6.0)
            };
            let (fast, slow) = (power_heuristic_over_first(a, b), power_heuristic(a, b) / a);
            assert!(
                (fast - slow).abs() <= 4e-7 * slow,
                "a {a}, b {b}: {fast} vs {slow}"
            );
        }
        for (a, b) in [
            (1e20f32, 1.0),
            (1.0, 1e20),
            (1e-30, 0.0),
            (f32::INFINITY, 1.0),
        ] {
            assert_eq!(power_heuristic_over_first(a, b), 0.0, "a {a}, b {b}");
            assert!(power_heuristic(a, b) / a < 1e-19, "a {a}, b {b}");
        }
    }

    /// Sampling every light at every vertex and RenderGin's one light per frame (weighted by
    /// L) estimate the same image: the mean over 2,048 frames of a floor lit by an area and a
    /// point light agrees within 1% at each of 16 pixels, and the one-light-per-frame estimate
    /// is noisier.
    #[test]
    fn all_lights_and_one_light_per_frame_agree_in_the_mean() {
        use crate::engine::LightSelection;
        let one = lit_floor(true, LightSelection::OnePerFrame);
        let all = lit_floor(true, LightSelection::All);
        assert_eq!(one.light_count(), 2);
        let (mut var_one, mut var_all) = (0.0f64, 0.0f64);
        for k in 0..16u32 {
            // From below the emitter towards floor points around it.
            let p = Vec3::new(-4.5, 0.5, -4.5);
            let d = (Vec3::new(-3.0 + 0.4 * k as f32, 0.0, -2.0 + 0.25 * k as f32) - p).normalize();
            let stats = |e: &Engine| {
                let h = e.accel().closest(p, d, f32::INFINITY);
                let (mut sum, mut sq) = (0.0f64, 0.0f64);
                for f in 0..2048u32 {
                    let (l, _) = (e.kernel)(e, k, f, e.light_for_frame(f), d, h);
                    sum += f64::from(l.x);
                    sq += f64::from(l.x) * f64::from(l.x);
                }
                let mean = sum / 2048.0;
                (mean, sq / 2048.0 - mean * mean)
            };
            let (m1, v1) = stats(&one);
            let (ma, va) = stats(&all);
            assert!(
                m1 > 0.0 && (m1 / ma - 1.0).abs() < 0.01,
                "pixel {k}: {m1} vs {ma}"
            );
            var_one += v1;
            var_all += va;
        }
        assert!(
            var_all < var_one,
            "variance: all {var_all} vs one {var_one}"
        );
    }
}
