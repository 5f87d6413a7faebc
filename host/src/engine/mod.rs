//! Provides the engine services the stages call (RenderGin's AUGENBLICK core): closest-hit and
//! occlusion queries over the BVH, surface facts, background radiance, and the shading
//! kernel behind `shade`. Nothing here knows about plugins; `chain::services` adapts it to the
//! ABI vtable.

/// Counts an effect code path (tests only; see `path::Counters`).
macro_rules! count {
    ($engine:expr, $field:ident) => {
        #[cfg(test)]
        $engine
            .counters
            .$field
            .fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    };
}

pub mod bvh;
pub mod direct;
pub mod effects;
#[cfg(test)]
mod identical;
pub mod keys;
mod light;
#[cfg(test)]
mod material_tests;
pub mod path;
mod simd;
pub mod whitted;

use std::sync::atomic::{AtomicU64, Ordering};

use glam::Vec3;
use tessera_sdk::abi::{HitPack, RayPack, SamplePack, ShadeQuery, SurfaceInfo, HEADLIGHT, LANES};

pub use crate::scene::Integrator;
use crate::scene::{Light, Scene, MAX_DEPTH};
pub use bvh::{Accel, Hit};
pub use effects::Effects;
use path::{KernelFlags, KernelFn};
pub use tessera_sdk::geometry::offset_ray_origin;
pub use tessera_sdk::sampler::SamplerKind;

/// Engine settings that are not part of the scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EngineSettings {
    /// Seed of every random number.
    pub seed: u64,
    /// Maximum number of bounces after the primary hit (0 = direct light only), at most
    /// [`MAX_DEPTH`]: the engine clamps it there.
    pub max_depth: u32,
    /// Bounce from which Russian roulette may end paths: after the bounce sampled at path
    /// vertex `rr_depth` (0 = the primary hit) the path survives with probability
    /// min(0.95, max(throughput) / refraction scaling) and is reweighted by its inverse.
    pub rr_depth: u32,
    /// The integrator.
    pub integrator: Integrator,
    /// The sequence the kernels draw their bounce, light and roulette numbers from.
    pub sampler: SamplerKind,
    /// Which lights next-event estimation samples at each vertex.
    pub lights: LightSelection,
    /// Triangle lights are sampled by area where they subtend less than this many steradians
    /// (or more than [`tessera_sdk::spherical::MAX_SOLID_ANGLE`]), and otherwise by solid
    /// angle unless [`EngineSettings::area_spread_max`] sends them to area sampling.
    /// Solid-angle samples cost more and have less variance close to a light; the default is
    /// the smallest solid angle they are stable at.
    pub solid_angle_min: f32,
    /// Triangle lights are sampled by area, not by solid angle, where the area pdf (as a
    /// density of directions) provably varies over the triangle by at most this factor
    /// (see `light::Emitter::area_pdf_spread_below`): there the two have nearly the same
    /// variance, and an area sample costs a fraction of a solid-angle one. 1: never by this
    /// rule; `inf`: always by area.
    pub area_spread_max: f32,
    /// Mitsuba's `hide_emitters`: camera rays pass through area emitters and see no
    /// environment or background (black), as in Mitsuba 3's `path` and `direct`.
    pub hide_emitters: bool,
    /// Next-event estimation at the last vertex of a path (tessera's depth rule). Off, the
    /// path ends as Mitsuba's `path` ends it: the last vertex's BSDF sample is traced for the
    /// emission it hits (MIS-weighted) and nothing else, so `max_depth` bounces light a scene as
    /// Mitsuba's `max_depth + 1` does.
    pub last_vertex_nee: bool,
}

/// The default [`EngineSettings::area_spread_max`]: where the area pdf varies by at most 4x
/// over a triangle, the second moment of a light sample of constant radiance grows by at most
/// (1 + 4)² / (4 · 4) = 1.56x over solid-angle sampling (Kantorovich's inequality), and by 1.16x
/// if the pdf's values spread evenly over that range (docs/architecture.md, "Light sampling").
pub const AREA_SPREAD_MAX: f32 = 4.0;

/// Which lights next-event estimation samples at each path vertex.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum LightSelection {
    /// Light `frame % L` only, its contribution weighted by L: RenderGin's rotation (thesis
    /// 6.2), which the adaptive criterion's light gating relies on.
    #[default]
    OnePerFrame,
    /// Every light at every vertex, each with its own shadow ray: L times the shadow rays,
    /// no selection noise.
    All,
}

impl LightSelection {
    /// The names [`LightSelection::parse`] accepts.
    pub const NAMES: [&'static str; 2] = ["one", "all"];

    /// The selection named `name`.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "one" => Some(LightSelection::OnePerFrame),
            "all" => Some(LightSelection::All),
            _ => None,
        }
    }

    /// Its name, as [`LightSelection::parse`] takes it.
    pub fn name(self) -> &'static str {
        match self {
            LightSelection::OnePerFrame => "one",
            LightSelection::All => "all",
        }
    }
}

impl Default for EngineSettings {
    fn default() -> Self {
        EngineSettings {
            seed: 0,
            max_depth: 5,
            // Mitsuba 3's default (its rr_depth 5 counts the camera vertex): roulette decides
            // from the fifth path vertex on.
            rr_depth: 4,
            integrator: Integrator::Path,
            sampler: SamplerKind::default(),
            lights: LightSelection::default(),
            solid_angle_min: tessera_sdk::spherical::MIN_SOLID_ANGLE,
            area_spread_max: AREA_SPREAD_MAX,
            hide_emitters: false,
            last_vertex_nee: true,
        }
    }
}

impl EngineSettings {
    /// Refuses combinations no kernel implements (one line naming the keys):
    /// `engine.hide_emitters` with the `whitted` integrator.
    pub fn check(&self) -> Result<(), String> {
        if self.hide_emitters && self.integrator == Integrator::Whitted {
            return Err(
                "engine.hide_emitters=true: not supported by integrator whitted (use path or \
                 direct)"
                    .into(),
            );
        }
        Ok(())
    }

    /// The scene's own settings (bounce limit, integrator) with `seed`; `--set` keys may
    /// change them afterwards.
    pub fn for_scene(scene: &Scene, seed: u64) -> Self {
        EngineSettings {
            seed,
            max_depth: scene.max_depth,
            integrator: scene.integrator,
            ..EngineSettings::default()
        }
    }
}

/// The scene, its BVH and the settings: everything the services need, shared by all threads.
pub struct Engine {
    /// The scene.
    pub scene: Scene,
    accel: Accel,
    /// Settings.
    pub settings: EngineSettings,
    /// Position of the headlight (the camera), as f32 bits: the camera may move between frames.
    headlight: Headlight,
    /// Secondary rays (shadow and bounce) traced so far.
    secondary_rays: ShardedCounter,
    /// The effects simulated.
    pub effects: Effects,
    /// The kernel flags chosen for them.
    pub flags: KernelFlags,
    /// The kernel variant specialised for `flags`.
    pub kernel: KernelFn,
    /// Light index of each triangle's area light (`u32::MAX` if not emissive or not sampled).
    pub tri_light: Vec<u32>,
    /// Index of the environment light, if it is sampled.
    pub env_light: Option<u32>,
    /// Per light, its emitting triangles with their normals and areas (empty for lights
    /// other than area lights), so a light sample does not re-derive them.
    pub(crate) emitters: Vec<Vec<light::Emitter>>,
    /// Per material, its BSDF's albedo ([`crate::scene::Bsdf::albedo`]): the Lambert
    /// kernels' reflectance, read per vertex instead of re-derived.
    pub(crate) albedo: Vec<Vec3>,
    /// Effect code-path counters (tests only).
    #[cfg(test)]
    pub counters: path::Counters,
}

impl Engine {
    /// Derives the effect set (the scene's, minus its and the settings' switches), reduces the
    /// scene to it, picks the specialised kernel and builds the BVH.
    pub fn new(mut scene: Scene, mut settings: EngineSettings) -> Self {
        // The scene and its effects see the clamped depth too (`with_effects` clamps the
        // settings for callers that come with their own effects).
        scene.max_depth = settings.max_depth.min(MAX_DEPTH);
        scene.integrator = settings.integrator;
        let effects = Effects::derive(&scene).with_overrides(&scene.effect_overrides);
        effects::reduce_scene(&mut scene, &effects);
        settings.max_depth = effects.max_depth;
        Self::with_effects(scene, settings, effects, None)
    }

    /// Like [`Engine::new`] with an explicit effect set (already applied to `scene`) and
    /// optionally forced kernel flags (the benchmark's all-effects kernel).
    pub fn with_effects(
        mut scene: Scene,
        mut settings: EngineSettings,
        effects: Effects,
        force: Option<KernelFlags>,
    ) -> Self {
        settings.max_depth = settings.max_depth.min(MAX_DEPTH);
        let (textures, one_sided) = effects::material_extras(&scene);
        let general = textures
            || one_sided
            || scene.materials.iter().any(|m| {
                !matches!(m.bsdf, crate::scene::Bsdf::Lambert { .. }) || m.ambient != Vec3::ZERO
            });
        if !general {
            drop_flat_normals(&mut scene);
        }
        let accel = Accel::build(&scene.triangles);
        let headlight = Headlight(
            scene
                .camera
                .position
                .to_array()
                .map(|c| std::sync::atomic::AtomicU32::new(c.to_bits())),
        );
        let mut tri_light = vec![u32::MAX; scene.triangles.len()];
        let mut env_light = None;
        let mut emitters = vec![Vec::new(); scene.lights.len()];
        for (i, l) in scene.lights.iter().enumerate() {
            match l {
                Light::Area { triangles, .. } => {
                    for &t in triangles {
                        tri_light[t as usize] = i as u32;
                    }
                    emitters[i] = triangles
                        .iter()
                        .map(|&t| light::Emitter::new(&scene.triangles[t as usize]))
                        .collect();
                }
                Light::Environment => env_light = Some(i as u32),
                _ => {}
            }
        }
        let flags = force.unwrap_or(KernelFlags {
            shadows: effects.shadows,
            env: scene.environment.is_some(),
            area: scene.lights.iter().any(|l| matches!(l, Light::Area { .. })),
            indirect: settings.max_depth > 0,
            general,
            whitted: effects.integrator == Integrator::Whitted,
            textures,
            one_sided,
        });
        let albedo = scene.materials.iter().map(|m| m.bsdf.albedo()).collect();
        Engine {
            scene,
            accel,
            settings,
            headlight,
            secondary_rays: ShardedCounter::default(),
            effects,
            flags,
            kernel: if matches!(effects.integrator, Integrator::Direct { .. }) {
                direct::select(flags)
            } else {
                path::select(flags)
            },
            tri_light,
            env_light,
            emitters,
            albedo,
            #[cfg(test)]
            counters: path::Counters::default(),
        }
    }

    /// Position of the headlight.
    #[inline]
    pub fn headlight_position(&self) -> Vec3 {
        Vec3::from_array(
            self.headlight
                .0
                .each_ref()
                .map(|c| f32::from_bits(c.load(Ordering::Relaxed))),
        )
    }

    /// Moves the headlight (with the camera, between frames).
    pub fn set_headlight_position(&self, p: Vec3) {
        for (c, v) in self.headlight.0.iter().zip(p.to_array()) {
            c.store(v.to_bits(), Ordering::Relaxed);
        }
    }

    /// Number of scene lights L (the headlight is not counted).
    pub fn light_count(&self) -> u32 {
        self.scene.lights.len() as u32
    }

    /// Probability with which next-event estimation picks a given light: 1/L for one light
    /// per frame, 1 when every light is sampled.
    #[inline]
    pub fn light_selection_pdf(&self) -> f32 {
        match self.settings.lights {
            LightSelection::OnePerFrame => 1.0 / self.light_count().max(1) as f32,
            LightSelection::All => 1.0,
        }
    }

    /// The light used in frame `frame`: `frame % L`, or the headlight when L = 0 (thesis 6.2).
    /// Frames lit by the headlight evaluate the adaptive criterion every frame.
    pub fn light_for_frame(&self, frame: u32) -> u32 {
        match self.light_count() {
            0 => HEADLIGHT,
            l => frame % l,
        }
    }

    /// Secondary rays traced so far.
    pub fn secondary_rays(&self) -> u64 {
        self.secondary_rays.sum()
    }

    pub(crate) fn count_rays(&self, n: u64) {
        if n > 0 {
            self.secondary_rays.add(n);
        }
    }

    /// The acceleration structure.
    pub fn accel(&self) -> &Accel {
        &self.accel
    }

    /// Closest hits of the lanes in `mask`; other lanes get no hit. The four rays traverse the
    /// BVH together ([`Accel::closest_pack`]: the hits of single rays, at 1.1x-1.3x their
    /// rate; see `tessera bench rays`).
    pub fn trace_pack(&self, rays: &RayPack, hits: &mut HitPack, mask: u32) {
        *hits = HitPack::default();
        const { assert!(LANES == 4, "a pack is 2x2 rays") };
        let origins = [
            rays.origin(0),
            rays.origin(1),
            rays.origin(2),
            rays.origin(3),
        ];
        let d = |lane| rays.direction(lane);
        let directions = [d(0), d(1), d(2), d(3)];
        let found = self.accel.closest_pack(&origins, &directions, mask);
        for (lane, h) in found.into_iter().enumerate() {
            if let Some(h) = h {
                hits.t[lane] = h.t;
                hits.prim[lane] = h.prim;
                hits.u[lane] = h.u;
                hits.v[lane] = h.v;
                hits.valid |= 1 << lane;
            }
        }
    }

    /// Lanes of `mask` whose ray is blocked before `t_max[lane]` (counted as secondary rays:
    /// only stages doing their own lighting call this).
    pub fn occluded_pack(&self, rays: &RayPack, t_max: &[f32; 4], mask: u32) -> u32 {
        self.count_rays(u64::from((mask & 0b1111).count_ones()));
        let mut out = 0;
        for (lane, &t) in t_max.iter().enumerate() {
            if mask & (1 << lane) != 0
                && self
                    .accel
                    .occluded(rays.origin(lane), rays.direction(lane), t)
            {
                out |= 1 << lane;
            }
        }
        out
    }

    /// Full path contribution of each lane in `mask` (see `path`).
    pub fn shade_pack(
        &self,
        query: &ShadeQuery,
        rays: &RayPack,
        hits: &HitPack,
        out: &mut SamplePack,
        mask: u32,
    ) {
        let mut secondary = 0u64;
        for lane in 0..LANES {
            if mask & (1 << lane) == 0 {
                continue;
            }
            let first = (hits.valid & (1 << lane) != 0).then(|| Hit {
                t: hits.t[lane],
                prim: hits.prim[lane],
                u: hits.u[lane],
                v: hits.v[lane],
            });
            let (rgb, n) = (self.kernel)(
                self,
                query.pixel[lane],
                query.frame,
                query.light,
                rays.direction(lane),
                first,
            );
            secondary += n;
            out.set(lane, rgb);
        }
        self.count_rays(secondary);
    }

    /// Surface facts of a hit, with normals facing the incoming direction `d`.
    #[inline]
    pub fn surface_at(&self, d: Vec3, hit: &Hit) -> Surface {
        self.surface_at_unit(d.try_normalize().unwrap_or(d), hit)
    }

    /// [`Engine::surface_at`] for a unit direction `d` (the kernels' own), which it does not
    /// normalise again.
    #[inline]
    pub(crate) fn surface_at_unit(&self, d: Vec3, hit: &Hit) -> Surface {
        let prim = hit.prim as usize;
        let tri = &self.scene.triangles[prim];
        let (u, v) = (hit.u, hit.v);
        let w = 1.0 - u - v;
        let position = tri[0] * w + tri[1] * u + tri[2] * v;
        let mut ng = crate::scene::face_normal(tri);
        let mut ns = match self.scene.normals.get(prim) {
            Some(n) => (n[0] * w + n[1] * u + n[2] * v).normalize_or(ng),
            None => ng,
        };
        let front_face = ng.dot(d) <= 0.0;
        if !front_face {
            ng = -ng;
        }
        if ns.dot(ng) < 0.0 {
            ns = -ns;
        }
        // At grazing views of a smooth mesh the viewer can be below the shading hemisphere
        // while above the triangle; every BSDF would then be black there (dark silhouette
        // facets). Bend the shading normal just far enough towards the viewer.
        if d != Vec3::ZERO {
            const MIN_COS: f32 = 1e-3;
            let wo = -d;
            let c = ns.dot(wo);
            if c < MIN_COS {
                ns = (ns + wo * (MIN_COS - c) * 2.0).normalize_or(ng);
            }
        }
        Surface {
            position,
            normal: ns,
            geometric_normal: ng,
            origin: offset_ray_origin(position, ng),
            material: self.scene.tri_material[prim],
            front_face,
            prim: hit.prim,
            bary: (u, v),
        }
    }

    /// Texture coordinates at surface `s`: the triangle's uvs interpolated with the hit's
    /// barycentrics, or, in a scene without uvs, the barycentrics `(u, v)` themselves (as
    /// Mitsuba's meshes without texture coordinates).
    #[inline]
    pub(crate) fn uv_at(&self, s: &Surface) -> glam::Vec2 {
        let (u, v) = s.bary;
        match self.scene.uvs.get(s.prim as usize) {
            Some(t) => t[0] * (1.0 - u - v) + t[1] * u + t[2] * v,
            None => glam::Vec2::new(u, v),
        }
    }

    /// Whether the viewer looking along `d` sees surface `s` from the back of its shading
    /// normal (the interpolated vertex normal, else the face normal, unflipped): Mitsuba's
    /// side test, `cos_theta(si.wi) < 0` in the shading frame.
    #[inline]
    pub(crate) fn shading_back_facing(&self, d: Vec3, s: &Surface) -> bool {
        let prim = s.prim as usize;
        let n = match self.scene.normals.get(prim) {
            Some(n) => {
                let (u, v) = s.bary;
                n[0] * (1.0 - u - v) + n[1] * u + n[2] * v
            }
            None => crate::scene::face_normal(&self.scene.triangles[prim]),
        };
        n.dot(d) > 0.0
    }

    /// Whether the kernels flip the shading frame at `s` (normal `-s.normal`): for a BSDF with
    /// an inside seen from the triangle's back, and (with `EXT`) for a one-sided material seen
    /// from the back of its shading normal, whose `wo.z < 0` then makes a reflecting BSDF
    /// black as in Mitsuba.
    #[inline(always)]
    pub(crate) fn flip_frame<const EXT: bool>(
        &self,
        material: &crate::scene::Material,
        d: Vec3,
        s: &Surface,
    ) -> bool {
        if material.bsdf.has_inside() {
            return !s.front_face;
        }
        EXT && !material.two_sided && self.shading_back_facing(d, s)
    }

    /// The origin of a shadow ray towards a light below the triangle's plane but above the
    /// smooth surface at `s`: the hit point lifted onto the surface the vertex normals describe
    /// (Hanika 2021), offset along the shading normal. `None` without vertex normals or where
    /// the lift would not move towards the viewer (concave or flat surroundings), so a light
    /// behind such a surface stays blocked.
    pub fn terminator_origin(&self, s: &Surface) -> Option<Vec3> {
        let prim = s.prim as usize;
        let normals = self.scene.normals.get(prim)?;
        let tri = &self.scene.triangles[prim];
        let (u, v) = s.bary;
        let b = [1.0 - u - v, u, v];
        let mut lift = Vec3::ZERO;
        for i in 0..3 {
            // Vertex normals on the viewer's side of the triangle.
            let n = if normals[i].dot(s.geometric_normal) < 0.0 {
                -normals[i]
            } else {
                normals[i]
            };
            let below = (s.position - tri[i]).dot(n).min(0.0);
            lift -= n * (below * b[i]);
        }
        let lifted = s.position + lift;
        (lift.dot(s.geometric_normal) > 0.0 && lifted.is_finite())
            .then(|| offset_ray_origin(lifted, s.normal))
    }

    /// Surface facts of lane `lane` for the ABI.
    pub fn surface_info(&self, rays: &RayPack, hits: &HitPack, lane: usize) -> Option<SurfaceInfo> {
        if lane >= LANES || hits.valid & (1 << lane) == 0 {
            return None;
        }
        let prim = hits.prim[lane];
        if prim as usize >= self.scene.triangles.len() {
            return None;
        }
        let hit = Hit {
            t: hits.t[lane],
            prim,
            u: hits.u[lane],
            v: hits.v[lane],
        };
        let s = self.surface_at(rays.direction(lane), &hit);
        let material = &self.scene.materials[s.material as usize];
        // A textured material's albedo is the one at the hit.
        let albedo = if material.textures.is_empty() {
            material.albedo()
        } else {
            material.at(self.uv_at(&s)).albedo()
        };
        Some(SurfaceInfo {
            position: s.position.into(),
            normal: s.normal.into(),
            geometric_normal: s.geometric_normal.into(),
            albedo: albedo.into(),
            material: s.material,
            prim,
        })
    }

    /// Radiance from infinitely far along `d` (environment or background).
    #[inline]
    pub fn background(&self, d: Vec3) -> Vec3 {
        match &self.scene.environment {
            Some(env) => env.radiance(d),
            None => self.scene.background,
        }
    }
}

/// The headlight position on a cache line of its own: it is read on every shadow ray towards
/// the headlight and must not share a line with anything written during a frame.
#[repr(align(128))]
struct Headlight([std::sync::atomic::AtomicU32; 3]);

/// A counter split over cache-line-sized shards, one per worker thread (round-robin), so
/// threads counting rays do not fight over one cache line.
#[derive(Default)]
struct ShardedCounter {
    shards: [PaddedU64; 16],
}

#[repr(align(128))]
#[derive(Default)]
struct PaddedU64(AtomicU64);

thread_local! {
    static SHARD: usize = {
        static NEXT: AtomicU64 = AtomicU64::new(0);
        (NEXT.fetch_add(1, Ordering::Relaxed) % 16) as usize
    };
}

impl ShardedCounter {
    #[inline]
    fn add(&self, n: u64) {
        let i = SHARD.with(|s| *s);
        self.shards[i].0.fetch_add(n, Ordering::Relaxed);
    }

    fn sum(&self) -> u64 {
        self.shards
            .iter()
            .map(|s| s.0.load(Ordering::Relaxed))
            .sum()
    }
}

/// Drops the scene's vertex normals if every one is within 1e-5 in cosine (0.26 degrees) of
/// its triangle's face normal: a flat-shaded scene, such as boxes whose every edge is a crease
/// (the Cornell box's quads are a little bent, so their two triangles' normals differ by up
/// to 0.24 degrees). Called for all-Lambert scenes only: there a normal 0.26 degrees off
/// changes a cosine by under 0.5% at grazing light, while a mirror or glass would show the
/// reflected direction jump between a dense mesh's faces. The normals would cost an
/// interpolation and a normalisation per hit.
fn drop_flat_normals(scene: &mut Scene) {
    let flat = scene.normals.iter().zip(&scene.triangles).all(|(ns, tri)| {
        let ng = crate::scene::face_normal(tri);
        ns.iter().all(|n| n.dot(ng) >= 1.0 - 1e-5)
    });
    if flat {
        scene.normals = Vec::new();
    }
}

/// Surface facts at a hit, engine-internal form.
#[derive(Debug, Clone, Copy)]
pub struct Surface {
    /// Hit point.
    pub position: Vec3,
    /// Shading normal, facing the incoming ray.
    pub normal: Vec3,
    /// Geometric normal, facing the incoming ray.
    pub geometric_normal: Vec3,
    /// The origin of rays leaving towards the incoming ray's side: the hit point offset
    /// along the geometric normal ([`offset_ray_origin`]), shared by the shadow ray and a
    /// reflected bounce.
    pub origin: Vec3,
    /// Material index.
    pub material: u32,
    /// Whether the ray hit the side the triangle's winding faces (outside of a closed mesh).
    pub front_face: bool,
    /// Scene triangle index.
    pub prim: u32,
    /// Barycentrics of vertices 1 and 2.
    pub bary: (f32, f32),
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{builtin, mesh::DEFAULT_CREASE_DEG, Material};

    /// A box whose generated vertex normals all equal their faces' loses them when the engine
    /// is built (a flat scene), and its hits get the same shading normal (within 1e-5) as with
    /// them; a smooth sphere keeps its normals.
    #[test]
    fn flat_vertex_normals_are_dropped_and_smooth_ones_kept() {
        let scene_with = |mesh: &crate::scene::MeshData| {
            let mut scene = Scene::empty("normals");
            let m = scene.add_material(Material::lambert("grey", Vec3::splat(0.5)));
            scene.add_mesh(mesh, m).unwrap();
            scene.finish_lights();
            scene
        };
        let mut cube = builtin::cuboid(Vec3::splat(-1.0), Vec3::splat(1.0), 0.4);
        cube.smooth_normals(DEFAULT_CREASE_DEG);
        let flat = scene_with(&cube);
        assert_eq!(flat.normals.len(), 12, "the box has vertex normals before");
        let engine = Engine::new(flat.clone(), EngineSettings::default());
        assert!(engine.scene.normals.is_empty());
        // The same hits shade the same with the normals as without.
        let mut kept = Engine::new(flat, EngineSettings::default());
        kept.scene.normals = scene_with(&cube).normals;
        for i in 0..64u32 {
            let d = Vec3::new(0.2 - 0.006 * i as f32, 0.1, -1.0).normalize();
            let o = Vec3::new(0.0, 0.0, 5.0);
            let hit = engine
                .accel()
                .closest(o, d, f32::INFINITY)
                .expect("the box");
            let (a, b) = (engine.surface_at(d, &hit), kept.surface_at(d, &hit));
            assert!(
                (a.normal - b.normal).length() < 1e-5,
                "{} vs {}",
                a.normal,
                b.normal
            );
        }
        let sphere = scene_with(&builtin::icosphere(Vec3::ZERO, 1.0, 2, true));
        let n = sphere.normals.len();
        assert!(n > 0);
        let engine = Engine::new(sphere, EngineSettings::default());
        assert_eq!(engine.scene.normals.len(), n);
    }
}
