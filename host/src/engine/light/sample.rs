//! Provides the sampling of one light from a point (thesis 6.2): a triangle light by solid
//! angle or by area (`spherical_of` decides), a point light, the environment; and the
//! solid-angle pdf of hitting a triangle light ([`area_pdf`]) that multiple importance sampling
//! weighs the BSDF's samples with.

use glam::Vec3;
use tessera_sdk::abi::HEADLIGHT;
use tessera_sdk::spherical;

use super::super::Engine;
use crate::scene::Light;

/// An emitting triangle as a light sample needs it: vertices, unit normal (the side it emits
/// on), area and a ball around it, derived once when the engine is built.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Emitter {
    tri: [Vec3; 3],
    n: Vec3,
    area: f32,
    /// Centre and radius of a ball holding the triangle (its centroid and the farthest
    /// vertex, the radius rounded up), for [`Emitter::area_pdf_spread_below`].
    centre: Vec3,
    radius: f32,
}

impl Emitter {
    pub(crate) fn new(tri: &[Vec3; 3]) -> Self {
        let centre = (tri[0] + tri[1] + tri[2]) / 3.0;
        let radius = tri
            .iter()
            .map(|&v| (v - centre).length())
            .fold(0.0f32, f32::max);
        Emitter {
            tri: *tri,
            n: crate::scene::face_normal(tri),
            area: triangle_area(tri),
            centre,
            radius: radius * (1.0 + 1e-5),
        }
    }

    /// Whether the area pdf seen from `p` on the front side, as a density of directions,
    /// varies over the triangle by at most the factor `spread`. It is r² / (A cos_l) = r³ /
    /// (A h) at distance r, with h the distance of `p` from the triangle's plane: it depends
    /// on r alone. The farthest point of a triangle is a corner (distance is convex), and the
    /// nearest is at least h away and at least |p - centre| - radius, so the pdf varies by at
    /// most (r_max / r_min)³. `false` means the bound cannot tell.
    #[inline]
    fn area_pdf_spread_below(&self, p: Vec3, spread: f32) -> bool {
        let h = self.n.dot(p - self.tri[0]);
        let [a, b, c] = self.tri.map(|v| (v - p).length_squared());
        let r_max2 = f64::from(a.max(b).max(c));
        let r_min = h.max((p - self.centre).length() - self.radius);
        let r_min2 = f64::from(r_min * r_min);
        // (r_max / r_min)⁶ against spread², in f64 so that no cube overflows; the margin
        // covers the rounding of the bound's few f32 operations.
        let spread = f64::from(spread);
        h > 0.0
            && r_max2 * r_max2 * r_max2 * (1.0 + 1e-4)
                < spread * spread * (r_min2 * r_min2 * r_min2)
    }
}

/// A light sample for next-event estimation.
pub(super) struct LightSample {
    /// Unit direction towards the light.
    pub wi: Vec3,
    /// Radiance (or delta-light equivalent) arriving along `wi`, before the cosine.
    pub li: Vec3,
    /// Shadow-ray length along `wi` (infinite for distant lights).
    pub dist: f32,
    /// Solid-angle pdf, already divided by L (0 for delta lights).
    pub pdf: f32,
}

/// The largest f32 below 1.
const ONE_BELOW: f32 = 1.0 - f32::EPSILON * 0.5;

/// Lights with more triangles than this choose the triangle from the light sample's first
/// number refined by a third one (see [`sample_light`]): up to here each triangle sees at
/// least 2^24 / 256 = 65,536 values of the first number on average.
const FINE_CHOICE_ABOVE: usize = 256;

/// Samples light `light` (or the headlight) from point `p`.
#[inline]
pub(super) fn sample_light<const ENV: bool, const AREA: bool>(
    engine: &Engine,
    light: u32,
    p: Vec3,
    u: [f32; 2],
    fine: impl FnOnce() -> f32,
) -> Option<LightSample> {
    let scene = &engine.scene;
    let select = engine.light_selection_pdf();
    let point = |pos: Vec3, intensity: Vec3| {
        let d = pos - p;
        let dist2 = d.length_squared();
        (dist2 > 0.0).then(|| {
            let dist = dist2.sqrt();
            LightSample {
                wi: d / dist,
                li: intensity / dist2,
                dist: dist * (1.0 - 1e-4),
                pdf: 0.0,
            }
        })
    };
    if light == HEADLIGHT {
        return if scene.headlight {
            point(engine.headlight_position(), scene.headlight_intensity)
        } else {
            None
        };
    }
    match scene.lights.get(light as usize)? {
        Light::Point {
            position,
            intensity,
        } => point(*position, *intensity),
        Light::Directional {
            direction,
            irradiance,
        } => Some(LightSample {
            wi: -*direction,
            li: *irradiance,
            dist: f32::INFINITY,
            pdf: 0.0,
        }),
        Light::Area {
            triangles,
            cdf,
            emission,
        } if AREA => {
            count!(engine, area);
            // The triangle is chosen by area with u[0], which is then rescaled to [0, 1)
            // within the triangle's share of the cdf (sample reuse, as Mitsuba's mesh
            // emitters): the 2D point stays stratified over the whole light, where a separate
            // number for the choice would give each triangle a random subset of the points.
            // u[0] has 24 bits, so a triangle holding 1/N of the area would see about
            // 2^24 / N values of it; above FINE_CHOICE_ABOVE triangles the number `fine`
            // fills in the bits below u[0]'s last (a jitter within one step of u[0], which
            // keeps the stratification).
            // In f64: the refinement lies below f32's resolution of u[0].
            let total = *cdf.last()?;
            let step = if triangles.len() > FINE_CHOICE_ABOVE {
                f64::from(fine()) * (1.0 / f64::from(1u32 << 24))
            } else {
                0.0
            };
            let target = (f64::from(u[0]) + step) * f64::from(total);
            let i = cdf
                .partition_point(|&c| f64::from(c) <= target)
                .min(triangles.len() - 1);
            let lo = if i == 0 { 0.0 } else { f64::from(cdf[i - 1]) };
            let share = f64::from(cdf[i]) - lo;
            let u = if share > 0.0 {
                [(((target - lo) / share) as f32).clamp(0.0, ONE_BELOW), u[1]]
            } else {
                u
            };
            let emitter = engine.emitters.get(light as usize)?.get(i)?;
            let Emitter { tri, n, area, .. } = emitter;
            let (tri, n) = (tri, *n);
            // Emitters are one-sided: they emit on the side their winding faces.
            if n.dot(p - tri[0]) <= 0.0 {
                return None;
            }
            let (wi, dist) = match spherical_of(engine, emitter, p) {
                Some(st) => {
                    // By solid angle: uniform over the spherical triangle, pdf P(tri) / Ω.
                    let sa = st.solid_angle();
                    let wi = st.sample(u)?;
                    let denom = wi.dot(n);
                    let dist = n.dot(tri[0] - p) / denom;
                    if !(denom < 0.0 && dist > 0.0 && dist.is_finite()) {
                        return None;
                    }
                    let pdf = area / total / sa * select;
                    return Some(LightSample {
                        wi,
                        li: *emission,
                        dist: dist * (1.0 - 1e-4),
                        pdf,
                    });
                }
                None => {
                    let bary = tessera_sdk::warp::square_to_uniform_triangle(u);
                    let q = tri[0] + (tri[1] - tri[0]) * bary.x + (tri[2] - tri[0]) * bary.y;
                    let d = q - p;
                    let dist = d.length();
                    (d * dist.recip(), dist)
                }
            };
            // By area (a small spread of the area pdf, or a tiny or huge solid angle): pdf
            // r² / (cos_l A_total).
            let cos_l = -n.dot(wi);
            if !(dist > 0.0 && cos_l > 1e-7) {
                return None;
            }
            let pdf = dist * dist / (cos_l * total) * select;
            Some(LightSample {
                wi,
                li: *emission,
                dist: dist * (1.0 - 1e-4),
                pdf,
            })
        }
        Light::Spot {
            position,
            frame,
            intensity,
            cos_cutoff,
            cos_beam,
            cutoff,
            inv_transition,
        } => {
            let d = *position - p;
            let dist2 = d.length_squared();
            if dist2 <= 0.0 || !dist2.is_finite() {
                return None;
            }
            let dist = dist2.sqrt();
            let wi = d / dist;
            // Mitsuba: the falloff of the direction of emission in the light's frame.
            let cos_theta = (-wi).dot(frame.z_axis);
            let falloff = crate::scene::spot_falloff(
                cos_theta,
                *cos_cutoff,
                *cos_beam,
                *cutoff,
                *inv_transition,
            );
            (falloff > 0.0).then(|| LightSample {
                wi,
                li: *intensity * (falloff / dist2),
                dist: dist * (1.0 - 1e-4),
                pdf: 0.0,
            })
        }
        Light::Environment if ENV => {
            count!(engine, env);
            let env = scene.environment.as_ref()?;
            let (wi, li, pdf) = env.sample(u)?;
            Some(LightSample {
                wi,
                li,
                dist: f32::INFINITY,
                pdf: pdf * select,
            })
        }
        _ => None,
    }
}

/// Area of triangle `tri`: its probability of being picked is this over the light's total.
#[inline]
fn triangle_area(tri: &[Vec3; 3]) -> f32 {
    (tri[1] - tri[0]).cross(tri[2] - tri[0]).length() * 0.5
}

/// The spherical triangle of emitter `e` seen from `p` if light sampling goes by solid angle
/// there, `None` where it goes by area: where the area pdf varies over the triangle by at
/// most `engine.area_spread_max` (then the spherical triangle is not built at all), where the
/// solid angle is below `engine.solid_angle_min`, or too large to sample stably. NEE and
/// [`area_pdf`] both decide with this, from the same point and the same [`Emitter`] values,
/// so their pdfs agree.
#[inline]
fn spherical_of(engine: &Engine, e: &Emitter, p: Vec3) -> Option<spherical::SphericalTriangle> {
    let min = engine.settings.solid_angle_min;
    if min > spherical::MAX_SOLID_ANGLE
        || e.area_pdf_spread_below(p, engine.settings.area_spread_max)
    {
        return None;
    }
    spherical::SphericalTriangle::new(&e.tri, p)
        .filter(|st| (min..=spherical::MAX_SOLID_ANGLE).contains(&st.solid_angle()))
}

/// Solid-angle pdf (times the light-selection probability) with which NEE from `origin`
/// would have sampled the emissive triangle `prim` hit at distance `t` along unit `dir`.
#[inline]
pub(in crate::engine) fn area_pdf(
    engine: &Engine,
    origin: Vec3,
    prim: u32,
    dir: Vec3,
    t: f32,
) -> f32 {
    let Some(&light) = engine.tri_light.get(prim as usize) else {
        return 0.0;
    };
    let Some(Light::Area { cdf, .. }) = engine.scene.lights.get(light as usize) else {
        return 0.0;
    };
    let total = cdf.last().copied().unwrap_or(0.0);
    // The same values as the engine's emitter of this triangle: the same function of it.
    let e = Emitter::new(&engine.scene.triangles[prim as usize]);
    let cos_l = -e.n.dot(dir);
    if total <= 0.0 || cos_l <= 1e-7 {
        return 0.0;
    }
    let select = engine.light_selection_pdf();
    match spherical_of(engine, &e, origin) {
        Some(st) => e.area / total / st.solid_angle() * select,
        None => t * t / (cos_l * total) * select,
    }
}

#[cfg(test)]
mod tests {
    use super::super::tests::{area_light_index, lit_floor};
    use super::*;
    use crate::engine::EngineSettings;
    use crate::engine::AREA_SPREAD_MAX;
    use crate::scene::{builtin, Material, Scene};

    /// A sample of area light `light` from `p` with numbers `u` (and 0.5 for the third) and
    /// the closest hit along it; panics if the point does not see the light's front or the
    /// ray misses everything.
    fn sample_and_hit(
        engine: &Engine,
        light: u32,
        p: Vec3,
        u: [f32; 2],
    ) -> (LightSample, crate::engine::Hit) {
        let ls = sample_light::<false, true>(engine, light, p, u, || 0.5)
            .expect("the point sees the emitter's front");
        let h = engine
            .accel()
            .closest(p, ls.wi, f32::INFINITY)
            .expect("a light sample points at the light");
        (ls, h)
    }

    /// The pdf a light sample reports is the pdf MIS computes for the same direction when a
    /// BSDF ray from the same point hits the emitter (`area_pdf`), within 0.1%, where the
    /// light is sampled by solid angle (near), by area because the area pdf varies little
    /// (two points where the solid angle is above 3e-4 sr, so only the spread rule sends them
    /// to area sampling), and by area far away (solid angle below 3e-4 sr too), so the MIS
    /// weights of the two strategies sum to 1.
    #[test]
    fn light_sample_pdf_is_the_mis_pdf_by_solid_angle_and_by_area() {
        let engine = lit_floor(false, crate::engine::LightSelection::OnePerFrame);
        let area_light = area_light_index(&engine);
        let emitters = &engine.emitters[area_light as usize];
        let mut checked = [0u32; 3];
        let mut rng = crate::test_rng::Rng::new(5);
        for (k, p) in [
            Vec3::new(0.1, 0.5, 0.2),
            Vec3::new(1.5, 0.01, -1.2),
            Vec3::new(0.0, 0.99, 0.0),
            Vec3::new(8.0, 0.5, 0.0),
            Vec3::new(7.0, 0.9, 3.0),
            Vec3::new(300.0, 0.5, 0.0),
        ]
        .into_iter()
        .enumerate()
        {
            let case = [0, 0, 0, 1, 1, 2][k];
            let spread_rule = emitters
                .iter()
                .all(|e| e.area_pdf_spread_below(p, engine.settings.area_spread_max));
            assert_eq!(spread_rule, case > 0, "point {p}");
            if case == 1 {
                for e in emitters {
                    let sa = spherical::triangle_solid_angle(&e.tri, p);
                    assert!(sa > spherical::MIN_SOLID_ANGLE, "point {p}: {sa} sr");
                }
            }
            for _ in 0..500u32 {
                let u = rng.u2();
                let (ls, h) = sample_and_hit(&engine, area_light, p, u);
                assert_ne!(engine.tri_light[h.prim as usize], u32::MAX, "occluded");
                assert!(
                    (h.t - ls.dist / (1.0 - 1e-4)).abs() <= 1e-3 * h.t,
                    "distance {} vs {}",
                    h.t,
                    ls.dist
                );
                let mis = area_pdf(&engine, p, h.prim, ls.wi, h.t);
                assert!(
                    (mis / ls.pdf - 1.0).abs() < 1e-3,
                    "point {p}: sampled pdf {} vs MIS pdf {mis}",
                    ls.pdf
                );
                checked[case] += 1;
            }
        }
        assert_eq!(checked, [1500, 1000, 500]);
    }

    /// Where [`Emitter::area_pdf_spread_below`] says the area pdf varies by at most a factor
    /// rho over the triangle, it does: over 2,000 random triangles (corners in [-1, 1]³) seen
    /// from points 0.01 to 100 units from their centroid, the area pdf as a density of
    /// directions, r² / (A cos_l), computed directly (not as r³ / (A h)) at the three corners,
    /// the foot of the perpendicular from the point when it lies inside, and 4,096 random
    /// points, spans at most rho (1e-3 for its rounding). The bound is also not vacuous: for
    /// rho = 4 it accepts points in front of the triangle and refuses others in front of it.
    #[test]
    fn area_pdf_spread_bound_holds() {
        let mut rng = crate::test_rng::Rng::new(21);
        let mut rnd = || rng.f32() * 2.0 - 1.0;
        let (mut accepted, mut refused) = (0, 0);
        for case in 0..2000 {
            let tri = [0; 3].map(|_| Vec3::new(rnd(), rnd(), rnd()));
            let e = Emitter::new(&tri);
            if e.area <= 1e-3 {
                continue;
            }
            let dir = Vec3::new(rnd(), rnd(), rnd()).normalize_or(Vec3::X);
            let dist = 0.01 * 10_000f32.powf(rnd() * 0.5 + 0.5);
            let p = e.centre + dir * dist;
            let rho = [1.5f32, 4.0, 16.0][case % 3];
            let in_front = e.n.dot(p - tri[0]) > 0.0;
            if !e.area_pdf_spread_below(p, rho) {
                if rho == 4.0 && in_front {
                    refused += 1;
                }
                continue;
            }
            if rho == 4.0 {
                accepted += 1;
            }
            let (mut lo, mut hi) = (f32::INFINITY, 0.0f32);
            let mut grid = crate::test_rng::Rng::new(case as u64);
            // The corners (the farthest points), the foot of the perpendicular (the nearest
            // point when it is inside), then random points.
            let foot = p - e.n * e.n.dot(p - tri[0]);
            let inside = (0..3).all(|i| {
                let (a, b) = (tri[i], tri[(i + 1) % 3]);
                (b - a).cross(foot - a).dot(e.n) >= 0.0
            });
            let special = tri.into_iter().chain(inside.then_some(foot));
            let random = (0..4096).map(|_| {
                let b = tessera_sdk::warp::square_to_uniform_triangle(grid.u2());
                tri[0] + (tri[1] - tri[0]) * b.x + (tri[2] - tri[0]) * b.y
            });
            for q in special.chain(random) {
                let d = q - p;
                let cos_l = e.n.dot(-d.normalize()).abs();
                let pdf = d.length_squared() / (e.area * cos_l);
                (lo, hi) = (lo.min(pdf), hi.max(pdf));
            }
            assert!(
                hi / lo <= rho * (1.0 + 1e-3),
                "case {case}: the pdf spans {} > {rho} from {p}",
                hi / lo
            );
        }
        assert!(
            accepted > 100 && refused > 100,
            "{accepted} accepted, {refused} refused"
        );
    }

    /// The triangle of a light sample is chosen with the 2D sample's first number (sample
    /// reuse), so a stratified point set stays stratified over the whole light: the first 256
    /// Sobol points of any pixel, 2D or the light's pair of a 4D point, put exactly 128
    /// samples on each of the lit floor's two equal emitter triangles, from points near the
    /// light and far from it. A separate number for the choice gives each triangle a binomial
    /// share (standard deviation 8).
    #[test]
    fn stratified_light_samples_split_exactly_by_triangle_area() {
        let engine = lit_floor(false, crate::engine::LightSelection::OnePerFrame);
        let area_light = area_light_index(&engine);
        assert_eq!(engine.emitters[area_light as usize].len(), 2);
        for p in [
            Vec3::new(0.1, 0.5, 0.2),
            Vec3::new(3.0, 0.01, -2.0),
            Vec3::new(0.0, -30.0, 0.0),
        ] {
            for pixel in 0..6u32 {
                let mut per_prim = std::collections::BTreeMap::new();
                for frame in 0..256u32 {
                    // The light's own 2D numbers at the first vertex, the second pair of
                    // a bounce's 4D point at the next ones.
                    let u = if pixel % 2 == 0 {
                        tessera_sdk::sobol::sobol_2d(11, pixel, frame, 16)
                    } else {
                        let q = tessera_sdk::sobol::sobol_4d(11, pixel, frame, 19);
                        [q[2], q[3]]
                    };
                    let (_, h) = sample_and_hit(&engine, area_light, p, u);
                    *per_prim.entry(h.prim).or_insert(0u32) += 1;
                }
                let counts: Vec<u32> = per_prim.values().copied().collect();
                assert_eq!(counts, [128, 128], "from {p}, pixel {pixel}: {per_prim:?}");
            }
        }
    }

    /// A light of more than `FINE_CHOICE_ABOVE` triangles refines its choice with the third
    /// number below the first one's last bit: an emissive icosphere of 1,280 triangles gives
    /// different samples for the same 2D numbers and two third numbers (the first number's
    /// 24 bits would leave each triangle about 13,000 values), on the same triangle; the
    /// 2-triangle quad ignores the third number.
    #[test]
    fn many_triangle_lights_refine_the_choice_below_the_first_numbers_bits() {
        let mut scene = Scene::empty("ball");
        let mut lamp = Material::lambert("lamp", Vec3::ZERO);
        lamp.emission = Vec3::ONE;
        let lamp = scene.add_material(lamp);
        scene
            .add_mesh_grouped(&builtin::icosphere(Vec3::ZERO, 1.0, 3, false), lamp)
            .unwrap();
        scene.finish_lights();
        let ball = Engine::new(scene, EngineSettings::default());
        let quad = lit_floor(false, crate::engine::LightSelection::OnePerFrame);
        let p = Vec3::new(0.0, 0.0, 6.0);
        let mut rng = crate::test_rng::Rng::new(23);
        let (mut differ, mut same_triangle) = (0, 0);
        for _ in 0..200 {
            let u = rng.u2();
            let light = area_light_index(&ball);
            assert!(ball.emitters[light as usize].len() > FINE_CHOICE_ABOVE);
            let a = sample_light::<false, true>(&ball, light, p, u, || 0.1);
            let b = sample_light::<false, true>(&ball, light, p, u, || 0.9);
            if let (Some(a), Some(b)) = (a, b) {
                differ += usize::from(a.wi != b.wi);
                let hit = |w: Vec3| ball.accel().closest(p, w, f32::INFINITY).map(|h| h.prim);
                same_triangle += usize::from(hit(a.wi) == hit(b.wi));
            }
            let light = area_light_index(&quad);
            let q = Vec3::new(0.2, 0.3, 0.1);
            let a = sample_light::<false, true>(&quad, light, q, u, || 0.1).unwrap();
            let b = sample_light::<false, true>(&quad, light, q, u, || 0.9).unwrap();
            assert_eq!(a.wi, b.wi, "the quad light used the third number");
        }
        assert!(differ > 60, "{differ} of the visible samples moved");
        assert_eq!(differ, same_triangle, "a refinement changed the triangle");
    }

    /// With the default settings, light sampling goes by area far from the lit floor's light
    /// (the cheap bound decides: every sample's pdf is the area pdf r² / (cos_l A)) and by
    /// solid angle close to it (nearly every sample's pdf differs from the area pdf by over
    /// 1%).
    #[test]
    fn area_sampling_far_from_the_light_and_solid_angle_near_it() {
        let engine = lit_floor(false, crate::engine::LightSelection::OnePerFrame);
        assert_eq!(engine.settings.area_spread_max, AREA_SPREAD_MAX);
        let area_light = area_light_index(&engine);
        let mut rng = crate::test_rng::Rng::new(5);
        for (p, by_area) in [
            (Vec3::new(0.1, 0.05, 0.2), false),
            (Vec3::new(0.0, -20.0, 0.0), true),
            (Vec3::new(6.0, -30.0, 4.0), true),
        ] {
            let mut differ = 0;
            for _ in 0..64 {
                let u = rng.u2();
                let ls = sample_light::<false, true>(&engine, area_light, p, u, || 0.5).unwrap();
                // The emitter is the 2 x 2 quad at y = 1 facing down.
                let t = (1.0 - p.y) / ls.wi.y;
                let area_pdf = t * t / (ls.wi.y * 4.0) * engine.light_selection_pdf();
                let off = (ls.pdf / area_pdf - 1.0).abs();
                if by_area {
                    assert!(off < 1e-3, "from {p}: pdf {} against {area_pdf}", ls.pdf);
                } else if off > 1e-2 {
                    differ += 1;
                }
            }
            assert!(by_area || differ > 48, "from {p}: {differ} of 64 differ");
        }
    }

    /// `engine.solid_angle_min` moves light sampling from solid angle to area: with it
    /// infinite, 200 samples from a point near the light (sampled by solid angle by default)
    /// have the area pdf r² / (cos_l A) within 0.1%, and the MIS pdf still agrees within 0.1%;
    /// with the default, more than 150 of them differ from the area pdf by over 1%.
    #[test]
    fn solid_angle_min_switches_light_sampling_to_area() {
        let mut engine = lit_floor(false, crate::engine::LightSelection::OnePerFrame);
        let area_light = area_light_index(&engine);
        let p = Vec3::new(0.1, 0.5, 0.2);
        let mut differ_by_default = 0;
        for by_area in [false, true] {
            if by_area {
                engine.settings.solid_angle_min = f32::INFINITY;
            }
            let mut rng = crate::test_rng::Rng::new(9);
            for _ in 0..200 {
                let u = rng.u2();
                let ls = sample_light::<false, true>(&engine, area_light, p, u, || 0.5).unwrap();
                let h = engine.accel().closest(p, ls.wi, f32::INFINITY).unwrap();
                // The emitter is the 2 x 2 quad at y = 1 facing down.
                let cos_l = ls.wi.y;
                let area_pdf_expected = h.t * h.t / (cos_l * 4.0) * engine.light_selection_pdf();
                let off = (ls.pdf / area_pdf_expected - 1.0).abs();
                if by_area {
                    assert!(off < 1e-3, "pdf {} vs area pdf {area_pdf_expected}", ls.pdf);
                    let mis = area_pdf(&engine, p, h.prim, ls.wi, h.t);
                    assert!(
                        (mis / ls.pdf - 1.0).abs() < 1e-3,
                        "MIS pdf {mis} vs {}",
                        ls.pdf
                    );
                } else if off > 1e-2 {
                    differ_by_default += 1;
                }
            }
        }
        assert!(differ_by_default > 150, "{differ_by_default} of 200 differ");
    }
}
