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

use glam::Vec3;
use tessera_sdk::abi::HEADLIGHT;
use tessera_sdk::sampler::DIM_PLUGIN_BASE;

use tessera_sdk::spherical;

use super::{Engine, Surface};
use crate::scene::{Light, Material};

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
pub(super) fn area_pdf(engine: &Engine, origin: Vec3, prim: u32, dir: Vec3, t: f32) -> f32 {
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

/// Dimensions each light owns at a vertex: more than every bounce's own (8 per bounce from
/// `DIM_PATH_BASE`, for depth <= `MAX_DEPTH`; checked below).
const LIGHT_SPAN: u32 = 1 << 13;
/// Lights below this index draw from the engine's range, below the plugins' (128 blocks).
const LOW_LIGHTS: u32 = DIM_PLUGIN_BASE / LIGHT_SPAN;
/// Where the dimensions of the other lights start: above the three stage slots' ranges
/// (`DIM_PLUGIN_BASE` to `DIM_PLUGIN_BASE + 3 DIM_STAGE_SPAN`).
const HIGH_LIGHT_BASE: u32 = 1 << 23;
/// Blocks above [`HIGH_LIGHT_BASE`]: every dimension stays below 2^31, whose bit tags the
/// seeds of the 4D points. Only the lights beyond the 261,248th share dimensions again.
const HIGH_LIGHTS: u32 = ((1 << 31) - HIGH_LIGHT_BASE) / LIGHT_SPAN;

// The layout's premises: a path's dimensions fit in a block, and the high blocks start above
// the stage slots' ranges.
const _: () = assert!(
    tessera_sdk::sampler::DIM_PATH_BASE
        + (crate::scene::MAX_DEPTH + 1) * super::kernel::DIMS_PER_BOUNCE
        <= LIGHT_SPAN
);
const _: () =
    assert!(HIGH_LIGHT_BASE >= DIM_PLUGIN_BASE + 3 * tessera_sdk::sampler::DIM_STAGE_SPAN);

/// Dimension `dim` (a vertex's own) of light `light`'s block: light 0 uses the vertex's own
/// dimensions, lights below [`LOW_LIGHTS`] the blocks above them, the next ones blocks above
/// the plugins' ranges.
#[inline]
fn light_dimension(dim: u32, light: u32) -> u32 {
    if light < LOW_LIGHTS {
        dim + light * LIGHT_SPAN
    } else {
        HIGH_LIGHT_BASE + (light - LOW_LIGHTS) % HIGH_LIGHTS * LIGHT_SPAN + dim
    }
}

/// The sample index and first dimension of light `q.light`'s numbers at this vertex.
///
/// Light j draws from its own block of dimensions ([`light_dimension`]), so lights never
/// share numbers. With one light per frame, light j is sampled in the frames f = m L + j
/// only; its index is then m, so that each light sees consecutive indices. A stratified
/// sequence (Sobol) restricted to every L-th index is no longer stratified, and its error
/// does not vanish like 1/N.
#[inline]
fn light_sample_index(engine: &Engine, q: &NeeQuery<'_>) -> (u32, u32) {
    if q.light == HEADLIGHT {
        return (q.frame_index, q.dim);
    }
    let count = engine.light_count();
    let dim = light_dimension(q.dim, q.light);
    match engine.settings.lights {
        crate::engine::LightSelection::OnePerFrame if count > 1 => (q.frame_index / count, dim),
        _ => (q.frame_index, dim),
    }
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
            power_heuristic_over_first(ls.pdf, pdf_b)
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
mod tests {
    use super::*;
    use crate::engine::AREA_SPREAD_MAX;
    use crate::engine::{EngineSettings, Integrator};
    use crate::scene::{builtin, CameraDesc, Material, Scene};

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
    fn lit_floor(point_light: bool, lights: crate::engine::LightSelection) -> Engine {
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

    /// The index of the scene's (first) area light.
    fn area_light_index(engine: &Engine) -> u32 {
        engine
            .scene
            .lights
            .iter()
            .position(|l| matches!(l, Light::Area { .. }))
            .unwrap() as u32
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

    /// Every light's block of dimensions is its own: for the first 261,248 lights, the blocks
    /// from the first vertex's dimension to the last one's at depth 1000 are disjoint, none
    /// overlaps the plugins' ranges, and all lie below 2^31; the next light wraps around.
    /// Before, lights j and j + 128 drew the same numbers.
    #[test]
    fn lights_draw_from_disjoint_dimensions() {
        use tessera_sdk::sampler::{DIM_PATH_BASE, DIM_STAGE_SPAN};
        let last =
            DIM_PATH_BASE + crate::scene::MAX_DEPTH * crate::engine::kernel::DIMS_PER_BOUNCE + 7;
        let plugins = DIM_PLUGIN_BASE..DIM_PLUGIN_BASE + 3 * DIM_STAGE_SPAN;
        let mut blocks: Vec<(u32, u32)> = (0..LOW_LIGHTS + HIGH_LIGHTS)
            .map(|l| (light_dimension(DIM_PATH_BASE, l), light_dimension(last, l)))
            .collect();
        for &(a, b) in &blocks {
            assert!(a <= b && b < 1 << 31, "block {a}..={b}");
            assert!(
                b < plugins.start || a >= plugins.end,
                "block {a}..={b} in the plugins'"
            );
        }
        blocks.sort_unstable();
        assert!(blocks.windows(2).all(|w| w[0].1 < w[1].0));
        assert_eq!(light_dimension(DIM_PATH_BASE, 0), DIM_PATH_BASE);
        assert_ne!(
            light_dimension(DIM_PATH_BASE, 5),
            light_dimension(DIM_PATH_BASE, 133)
        );
        assert_eq!(
            light_dimension(DIM_PATH_BASE, LOW_LIGHTS + HIGH_LIGHTS),
            light_dimension(DIM_PATH_BASE, LOW_LIGHTS)
        );
    }

    /// The engine clamps a library caller's depth to `MAX_DEPTH`, the depth the light blocks
    /// above are sized for (the command line and scene files refuse or clamp larger ones).
    #[test]
    fn the_engine_clamps_the_depth_light_blocks_are_sized_for() {
        let mut scene = Scene::empty("floor");
        let m = scene.add_material(Material::lambert("floor", Vec3::splat(0.5)));
        scene
            .add_mesh_grouped(
                &builtin::quad([-1.0, 0.0, -1.0], [0.0, 0.0, 2.0], [2.0, 0.0, 0.0]),
                m,
            )
            .unwrap();
        scene.finish_lights();
        for (asked, got) in [(7, 7), (1000, 1000), (5000, 1000), (u32::MAX, 1000)] {
            let settings = EngineSettings {
                max_depth: asked,
                integrator: Integrator::Path,
                ..EngineSettings::default()
            };
            let engine = Engine::new(scene.clone(), settings);
            assert_eq!(engine.settings.max_depth, got, "asked for {asked}");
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
