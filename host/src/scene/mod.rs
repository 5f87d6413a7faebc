//! Provides the scene: triangles with materials, lights, background and camera, built from the
//! built-in `default` scene or from mesh files.

pub mod bsdf;
pub mod builtin;
pub mod camera;
pub mod envmap;
pub mod file;
mod input;
pub mod mesh;
mod mesh_io;
pub mod mitsuba;
pub mod obj;
pub mod off;
pub mod ply;
pub mod presets;
pub mod serialized;
pub mod shapes;
pub mod texture;

use std::path::Path;
use std::sync::Arc;

use glam::Vec3;

pub use bsdf::Bsdf;
pub use camera::{
    fov_from_focal_length, CameraDesc, FovAxis, PixelFilter, Projection, SensorCamera, SensorSpec,
};
pub use envmap::EnvMap;
use input::NotReadable;
pub use mesh::{MeshData, MeshError};

/// The most bounces a path takes (`max_depth` of a scene file, `--set engine.max_depth`, and
/// the engine's clamp): a vertex's random dimensions, 8 per bounce from `DIM_PATH_BASE`, must
/// stay inside each light's block of 2^13 (`engine::light::dimensions::light_dimension`).
pub const MAX_DEPTH: u32 = 1000;

/// Why a scene could not be built. Every message is one line naming the file or key.
#[derive(Debug, thiserror::Error)]
pub enum SceneError {
    /// A mesh file could not be read.
    #[error(transparent)]
    Mesh(#[from] MeshError),
    /// Anything else wrong with the input (file or key named in the message).
    #[error("{0}")]
    Invalid(String),
}

/// A material: how the surface scatters, what it emits, and its ambient term.
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    /// Name (from the MTL or the scene).
    pub name: String,
    /// Scattering.
    pub bsdf: Bsdf,
    /// Emitted radiance (linear RGB); zero for non-emitters. Emissive triangles are area lights.
    pub emission: Vec3,
    /// Phong's ambient colour: constant radiance added where a camera ray hits the surface.
    pub ambient: Vec3,
    /// Whether the back of the surface scatters like its front (tessera's thesis scenes and
    /// TOML files: true). False is Mitsuba's one-sided surface: where the viewer is below the
    /// shading normal (Mitsuba's `cos_theta(si.wi) < 0` in the shading frame) a reflecting
    /// BSDF is black; transmitting ones (dielectrics, null, mask's pass-through) work on both
    /// sides anyway. Mitsuba's `twosided` wrapper is `true`, also where it sits inside a
    /// `mask` (`mask(twosided(diffuse))` is `two_sided` with `Bsdf::Mask { nested: Lambert }`:
    /// the pass-through works from both sides either way). A `twosided` with two different
    /// BSDFs for the two sides has no equivalent.
    pub two_sided: bool,
    /// Textures driving parameters of `bsdf` (see [`texture`]); empty for constant materials.
    pub textures: Vec<texture::TextureBinding>,
}

impl Material {
    /// A grey Lambert material of reflectance 0.8, used where a mesh names none.
    pub fn default_grey() -> Self {
        Material::lambert("default", Vec3::splat(0.8))
    }

    /// A Lambert material.
    pub fn lambert(name: &str, albedo: Vec3) -> Self {
        Material::new(
            name,
            Bsdf::Lambert {
                albedo: albedo.clamp(Vec3::ZERO, Vec3::ONE),
            },
        )
    }

    /// A two-sided material of BSDF `bsdf` that emits nothing, without ambient term or
    /// textures.
    pub fn new(name: &str, bsdf: Bsdf) -> Self {
        Material {
            name: name.to_string(),
            bsdf,
            emission: Vec3::ZERO,
            ambient: Vec3::ZERO,
            two_sided: true,
            textures: Vec::new(),
        }
    }

    /// The diffuse-like colour (for `SurfaceInfo::albedo`).
    pub fn albedo(&self) -> Vec3 {
        self.bsdf.albedo()
    }
}

/// A light source for next-event estimation. One light per frame (thesis 6.2), or all of them
/// at every vertex (`engine.lights=all`, the default of scenes from Mitsuba's XML).
#[derive(Debug, Clone, PartialEq)]
pub enum Light {
    /// Isotropic point light: radiant intensity (W/sr per channel) at a position.
    Point {
        /// World position.
        position: Vec3,
        /// Radiant intensity.
        intensity: Vec3,
    },
    /// Light from infinitely far in one direction (the sun): irradiance on a surface facing it.
    Directional {
        /// Unit direction the light travels in.
        direction: Vec3,
        /// Irradiance (W/m^2 per channel) on a surface perpendicular to it.
        irradiance: Vec3,
    },
    /// The emissive triangles of one mesh, sampled uniformly by area; they emit on their front
    /// side (counter-clockwise winding) only.
    Area {
        /// Scene triangle indices.
        triangles: Vec<u32>,
        /// Cumulative areas (last = total area).
        cdf: Vec<f32>,
        /// Emitted radiance.
        emission: Vec3,
    },
    /// The environment map, importance-sampled.
    Environment,
    /// Mitsuba 3's `spot` light: a point light whose radiant intensity `intensity` (W/sr per
    /// channel, at the centre of the beam) is shaped by [`spot_falloff`] around the axis
    /// `frame.z_axis` (it looks along its local +z, as Mitsuba's `to_world`).
    ///
    /// Mitsuba's optional `texture` (issue 36, a projected image multiplying the intensity at
    /// the local direction's uv) is not supported yet: a loader refuses it. It would be a field
    /// here, evaluated beside [`spot_falloff`] in `engine::light::sample`.
    Spot {
        /// World position (the translation of `to_world`).
        position: Vec3,
        /// Unit axes of the light's local frame in world space; the beam points along `z_axis`.
        frame: glam::Mat3,
        /// Radiant intensity at the centre of the beam.
        intensity: Vec3,
        /// Cosine of the cutoff angle: no light outside it.
        cos_cutoff: f32,
        /// Cosine of the beam width: full intensity inside it.
        cos_beam: f32,
        /// Cutoff angle in radians.
        cutoff: f32,
        /// 1 / (cutoff - beam width) in 1/radians (infinite when they are equal: a hard edge).
        inv_transition: f32,
    },
}

/// Mitsuba 3's spot falloff (`src/emitters/spot.cpp`, `falloff_curve`) for the cosine of the
/// angle between the beam axis and the direction of emission: 1 inside the beam width, 0
/// outside the cutoff, linear in the angle between them.
#[inline]
pub fn spot_falloff(cos_theta: f32, cos_cutoff: f32, cos_beam: f32, cutoff: f32, inv: f32) -> f32 {
    if cos_theta <= cos_cutoff {
        0.0
    } else if cos_theta >= cos_beam {
        1.0
    } else {
        ((cutoff - cos_theta.clamp(-1.0, 1.0).acos()) * inv).clamp(0.0, 1.0)
    }
}

impl Light {
    /// Mitsuba 3's `spot` light at `position` looking along `frame`'s z axis (its other axes
    /// only orient the frame; they are re-orthonormalised here), with the cutoff angle and the
    /// beam width in degrees (Mitsuba's defaults: 20 and 3/4 of the cutoff). Errors name the
    /// offending parameter: a cutoff outside (0, 180), a beam width outside [0, cutoff] (Mitsuba asserts it), a degenerate frame,
    /// non-finite values.
    pub fn spot(
        position: Vec3,
        frame: glam::Mat3,
        intensity: Vec3,
        cutoff_deg: f32,
        beam_width_deg: f32,
    ) -> Result<Light, SceneError> {
        let bad = |what: &str| Err(SceneError::Invalid(format!("spot light: {what}")));
        if !(cutoff_deg > 0.0 && cutoff_deg < 180.0) {
            return bad(&format!(
                "cutoff_angle {cutoff_deg} must be in (0, 180) degrees"
            ));
        }
        if !(beam_width_deg >= 0.0 && beam_width_deg <= cutoff_deg) {
            return bad(&format!(
                "beam_width {beam_width_deg} must be in [0, cutoff_angle {cutoff_deg}] degrees"
            ));
        }
        if !position.is_finite() || !intensity.is_finite() {
            return bad("position and intensity must be finite");
        }
        let Some(z) = frame.z_axis.try_normalize() else {
            return bad("to_world maps +z to a zero or non-finite direction");
        };
        let x = (frame.x_axis - z * frame.x_axis.dot(z))
            .try_normalize()
            .unwrap_or_else(|| tessera_sdk::warp::orthonormal_basis(z).0);
        let frame = glam::Mat3::from_cols(x, z.cross(x), z);
        // Mitsuba asserts beam width <= cutoff (refused above).
        let beam = beam_width_deg.to_radians();
        let cutoff = cutoff_deg.to_radians();
        Ok(Light::Spot {
            position,
            frame,
            intensity: intensity.max(Vec3::ZERO),
            cos_cutoff: cutoff.cos(),
            cos_beam: beam.cos(),
            cutoff,
            inv_transition: 1.0 / (cutoff - beam),
        })
    }
}

impl Light {
    /// A rough strength, for checks.
    pub fn power_hint(&self) -> Vec3 {
        match self {
            Light::Point { intensity, .. } => *intensity,
            Light::Directional { irradiance, .. } => *irradiance,
            Light::Area { emission, .. } => *emission,
            Light::Environment => Vec3::ONE,
            Light::Spot { intensity, .. } => *intensity,
        }
    }
}

/// How light transport is simulated (`[render] integrator`, `--set integrator=...`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum Integrator {
    /// RenderGin's ray tracer, the thesis's integrator: direct light from the frame's light,
    /// mirror and refraction chains, no diffuse or glossy bounce.
    Whitted,
    /// A path tracer with next-event estimation and Russian roulette.
    #[default]
    Path,
    /// Mitsuba 3's `direct` integrator (`src/integrators/direct.cpp`): at the primary hit,
    /// `emitter_samples` light samples and `bsdf_samples` BSDF samples (rays that count only
    /// where they hit an emitter), combined by the power heuristic over the sample counts;
    /// no bounce beyond. Both 0 (refused by [`Scene::set_mitsuba_direct`], as Mitsuba does)
    /// shows only the emitters the camera sees: Mitsuba's `path` with `max_depth` 1.
    Direct {
        /// Light samples per primary hit.
        emitter_samples: u32,
        /// BSDF samples per primary hit.
        bsdf_samples: u32,
    },
}

/// The most samples of one strategy [`Integrator::Direct`] takes per pixel sample: its samples
/// use the random dimensions of that many path vertices (`engine::direct`).
pub const MAX_SHADING_SAMPLES: u32 = MAX_DEPTH / 2;

impl Integrator {
    /// The accepted names.
    pub const NAMES: &'static [&'static str] = &["whitted", "path", "direct"];

    /// The integrator called `name` (`direct`: one sample of each strategy, Mitsuba's default).
    pub fn parse(name: &str) -> Option<Integrator> {
        match name {
            "whitted" => Some(Integrator::Whitted),
            "path" => Some(Integrator::Path),
            "direct" => Some(Integrator::Direct {
                emitter_samples: 1,
                bsdf_samples: 1,
            }),
            _ => None,
        }
    }

    /// Its name, as in scene files, logs and stats.
    pub fn name(self) -> &'static str {
        match self {
            Integrator::Whitted => "whitted",
            Integrator::Path => "path",
            Integrator::Direct { .. } => "direct",
        }
    }
}

/// `effects` overrides of a scene or the command line: `Some(false)` switches an effect off.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct EffectOverrides {
    /// Shadow rays.
    pub shadows: Option<bool>,
    /// Glossy lobes (Phong specular, Torrance-Sparrow).
    pub glossy: Option<bool>,
    /// Perfect mirrors.
    pub mirror: Option<bool>,
    /// Refraction (Fresnel dielectric, Phong transparency).
    pub refraction: Option<bool>,
    /// The environment map (off: its mean radiance as a constant background).
    pub environment: Option<bool>,
    /// Next-event estimation of area lights.
    pub area_lights: Option<bool>,
    /// Indirect bounces.
    pub indirect: Option<bool>,
}

/// A scene ready for the engine.
#[derive(Debug, Clone)]
pub struct Scene {
    /// Name for logs and stats.
    pub name: String,
    /// Triangle vertices in world space.
    pub triangles: Vec<[Vec3; 3]>,
    /// Per-triangle vertex normals (unit length), or empty when the meshes have none.
    pub normals: Vec<[Vec3; 3]>,
    /// Per-triangle vertex texture coordinates, or empty when no mesh has them (a mesh
    /// without them among ones with them gets (0, 0)).
    pub uvs: Vec<[glam::Vec2; 3]>,
    /// Material index per triangle.
    pub tri_material: Vec<u32>,
    /// Materials.
    pub materials: Vec<Material>,
    /// Lights; when empty the headlight lights the scene.
    pub lights: Vec<Light>,
    /// Radiance seen by rays that escape (when there is no environment map).
    pub background: Vec3,
    /// Environment map seen by escaping rays and sampled as a light.
    pub environment: Option<Arc<EnvMap>>,
    /// Whether the headlight lights the scene when it has no other light.
    pub headlight: bool,
    /// Maximum number of bounces after the primary hit (the ray tracer: of a mirror or
    /// refraction chain).
    pub max_depth: u32,
    /// The integrator the scene asks for.
    pub integrator: Integrator,
    /// Effect overrides from the scene file.
    pub effect_overrides: EffectOverrides,
    /// Mesh index of each triangle (area lights group emissive triangles by mesh).
    pub tri_mesh: Vec<u32>,
    /// Meshes added so far.
    pub mesh_count: u32,
    /// `--set` defaults from the scene file's `[render.set]`, applied before the command line's.
    pub render_set: Vec<(String, String)>,
    /// Camera.
    pub camera: CameraDesc,
    /// Default image size.
    pub resolution: (u32, u32),
    /// Default frame count.
    pub frames: u32,
    /// Radiant intensity of the headlight (used when `lights` is empty).
    pub headlight_intensity: Vec3,
    /// Triangles dropped at load (zero area or non-finite), for the warning.
    pub dropped_triangles: usize,
    /// Problems the loader worked around, one line each naming the file (a mesh that adds no
    /// triangles, environment texels set to 0), for the front end to print as warnings.
    pub warnings: Vec<String>,
}

impl Scene {
    /// Axis-aligned bounds of all triangles (min, max).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let mut lo = Vec3::splat(f32::INFINITY);
        let mut hi = Vec3::splat(f32::NEG_INFINITY);
        for t in &self.triangles {
            for v in t {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
        }
        (lo, hi)
    }

    /// An empty scene with the given name, to be filled by a builder.
    pub fn empty(name: &str) -> Self {
        Scene {
            name: name.to_string(),
            triangles: Vec::new(),
            normals: Vec::new(),
            uvs: Vec::new(),
            tri_material: Vec::new(),
            materials: Vec::new(),
            lights: Vec::new(),
            background: Vec3::splat(0.5),
            environment: None,
            headlight: true,
            max_depth: 5,
            integrator: Integrator::Path,
            effect_overrides: EffectOverrides::default(),
            tri_mesh: Vec::new(),
            mesh_count: 0,
            render_set: Vec::new(),
            camera: CameraDesc::default(),
            resolution: (320, 240),
            frames: 32,
            headlight_intensity: Vec3::ONE,
            dropped_triangles: 0,
            warnings: Vec::new(),
        }
    }

    /// Appends a mesh with material `material`, dropping triangles that are degenerate (zero
    /// area) or have non-finite vertices; vertex normals that are zero or non-finite fall back
    /// to the face normal.
    pub fn add_mesh(&mut self, mesh: &MeshData, material: u32) -> Result<(), SceneError> {
        let n = mesh.positions.len() as u32;
        let has_normals = mesh
            .normals
            .as_ref()
            .is_some_and(|v| v.len() == mesh.positions.len());
        let has_uvs = mesh
            .uvs
            .as_ref()
            .is_some_and(|v| v.len() == mesh.positions.len());
        if has_uvs && self.uvs.len() != self.triangles.len() {
            let missing = self.triangles.len() - self.uvs.len();
            self.uvs
                .extend(std::iter::repeat_n([glam::Vec2::ZERO; 3], missing));
        }
        if has_normals && self.normals.len() != self.triangles.len() {
            // Earlier meshes had no normals: give them their face normals.
            let missing: Vec<[Vec3; 3]> = self.triangles[self.normals.len()..]
                .iter()
                .map(|t| [face_normal(t); 3])
                .collect();
            self.normals.extend(missing);
        }
        for tri in &mesh.triangles {
            if tri.iter().any(|&i| i >= n) {
                return Err(SceneError::Invalid(format!(
                    "triangle index {} out of range ({} vertices)",
                    tri.iter().max().copied().unwrap_or(0),
                    n
                )));
            }
            let v = tri.map(|i| Vec3::from(mesh.positions[i as usize]));
            let area2 = (v[1] - v[0]).cross(v[2] - v[0]).length();
            if !v.iter().all(|p| p.is_finite())
                || area2.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater)
                || !area2.is_finite()
            {
                self.dropped_triangles += 1;
                continue;
            }
            let ng = face_normal(&v);
            self.triangles.push(v);
            self.tri_material.push(material);
            self.tri_mesh.push(self.mesh_count);
            if has_normals || !self.normals.is_empty() {
                let ns = match (&mesh.normals, has_normals) {
                    (Some(normals), true) => tri.map(|i| {
                        let nv = Vec3::from(normals[i as usize]);
                        match nv.try_normalize() {
                            Some(nv) => nv,
                            None => ng,
                        }
                    }),
                    _ => [ng; 3],
                };
                self.normals.push(ns);
            }
            if has_uvs || !self.uvs.is_empty() {
                let uv = match (&mesh.uvs, has_uvs) {
                    (Some(uvs), true) => tri.map(|i| glam::Vec2::from(uvs[i as usize])),
                    _ => [glam::Vec2::ZERO; 3],
                };
                self.uvs.push(uv);
            }
        }
        Ok(())
    }

    /// Appends a mesh as its own group (see [`Scene::add_mesh`]); emissive groups become area
    /// lights in [`Scene::finish_lights`].
    pub fn add_mesh_grouped(&mut self, mesh: &MeshData, material: u32) -> Result<(), SceneError> {
        self.add_mesh(mesh, material)?;
        self.mesh_count += 1;
        Ok(())
    }

    /// Builds the area lights from emissive triangles (one light per mesh and material) and
    /// the environment light, after the scene's explicit lights. Call once, after all meshes.
    pub fn finish_lights(&mut self) {
        self.lights
            .retain(|l| !matches!(l, Light::Area { .. } | Light::Environment));
        let mut groups: Vec<((u32, u32), Vec<u32>)> = Vec::new();
        for (i, (&mesh, &mat)) in self.tri_mesh.iter().zip(&self.tri_material).enumerate() {
            if self.materials[mat as usize].emission.max_element() <= 0.0 {
                continue;
            }
            match groups.iter_mut().find(|(k, _)| *k == (mesh, mat)) {
                Some((_, v)) => v.push(i as u32),
                None => groups.push(((mesh, mat), vec![i as u32])),
            }
        }
        for ((_, mat), triangles) in groups {
            let mut acc = 0.0f32;
            let cdf = triangles
                .iter()
                .map(|&t| {
                    let v = &self.triangles[t as usize];
                    acc += 0.5 * (v[1] - v[0]).cross(v[2] - v[0]).length();
                    acc
                })
                .collect();
            self.lights.push(Light::Area {
                triangles,
                cdf,
                emission: self.materials[mat as usize].emission,
            });
        }
        if self.environment.is_some() {
            self.lights.push(Light::Environment);
        }
    }

    /// Sets a `--set` default of the scene ([`Scene::render_set`]): replaces an earlier one of
    /// the same key, so the last call wins; the command line still overrides it.
    pub fn set_default(&mut self, key: &str, value: &str) {
        self.render_set.retain(|(k, _)| k != key);
        self.render_set.push((key.to_string(), value.to_string()));
    }

    /// Sums every light at every path vertex (`engine.lights=all` as a scene default), as
    /// Mitsuba's expected value does; scenes from Mitsuba's XML use this instead of the thesis's
    /// one light per frame (docs/architecture.md, "Light sampling").
    pub fn sum_all_lights(&mut self) {
        self.set_default("engine.lights", "all");
    }

    /// Mitsuba 3's `path` integrator: `max_depth` counts path vertices including the camera's
    /// (-1: unlimited, i.e. [`MAX_DEPTH`] bounces; 0: black; 1: only the emitters the camera
    /// sees; 2: direct light; n: n - 2 bounces after the primary hit), `rr_depth` (> 0) the vertex
    /// from which Russian roulette plays (tessera's `engine.rr_depth` is it minus 1), and
    /// `hide_emitters` makes emitters the camera sees directly black, the environment
    /// included (camera rays pass through area emitters, as Mitsuba's do). Also sums all
    /// lights ([`Scene::sum_all_lights`]). Errors name the parameter.
    pub fn set_mitsuba_path(
        &mut self,
        max_depth: i32,
        rr_depth: i32,
        hide_emitters: bool,
    ) -> Result<(), SceneError> {
        if max_depth < -1 {
            return Err(SceneError::Invalid(format!(
                "integrator path: max_depth {max_depth} must be -1 (unlimited) or >= 0"
            )));
        }
        if rr_depth <= 0 {
            return Err(SceneError::Invalid(format!(
                "integrator path: rr_depth {rr_depth} must be > 0"
            )));
        }
        let mut hide = hide_emitters;
        match max_depth {
            // Mitsuba returns 0 at once; the emitters-only image with them hidden is black.
            0 | 1 => {
                hide |= max_depth == 0;
                self.integrator = Integrator::Direct {
                    emitter_samples: 0,
                    bsdf_samples: 0,
                };
                self.max_depth = 0;
            }
            _ => {
                self.integrator = Integrator::Path;
                // Mitsuba's max_depth counts ray segments, the last one collecting only the
                // emission a BSDF sample hits: tessera's bounces, one fewer, with no light
                // sampled at the last vertex (`engine.last_vertex_nee=false`).
                self.max_depth = if max_depth < 0 {
                    MAX_DEPTH
                } else {
                    (max_depth as u32 - 1).min(MAX_DEPTH)
                };
                self.set_default("engine.last_vertex_nee", "false");
                if max_depth > 0 && max_depth as u32 - 1 > MAX_DEPTH {
                    self.warnings.push(format!(
                        "integrator path: max_depth {max_depth} clamped to {} (tessera's limit of \
                         {MAX_DEPTH} bounces)",
                        MAX_DEPTH + 1
                    ));
                }
            }
        }
        let rr = (rr_depth as u32 - 1).min(MAX_DEPTH);
        self.set_default("engine.rr_depth", &rr.to_string());
        self.set_default("engine.hide_emitters", if hide { "true" } else { "false" });
        self.sum_all_lights();
        Ok(())
    }

    /// Mitsuba 3's `direct` integrator ([`Integrator::Direct`]) with `hide_emitters` as in
    /// [`Scene::set_mitsuba_path`]; also sums all lights. Both counts 0, or one above
    /// [`MAX_SHADING_SAMPLES`], is an error naming the parameter.
    pub fn set_mitsuba_direct(
        &mut self,
        emitter_samples: u32,
        bsdf_samples: u32,
        hide_emitters: bool,
    ) -> Result<(), SceneError> {
        if emitter_samples + bsdf_samples == 0 {
            return Err(SceneError::Invalid(
                "integrator direct: emitter_samples and bsdf_samples are both 0 (Mitsuba: \
                 \"Must have at least 1 BSDF or emitter sample\")"
                    .into(),
            ));
        }
        for (name, n) in [
            ("emitter_samples", emitter_samples),
            ("bsdf_samples", bsdf_samples),
        ] {
            if n > MAX_SHADING_SAMPLES {
                return Err(SceneError::Invalid(format!(
                    "integrator direct: {name} {n} above tessera's limit of \
                     {MAX_SHADING_SAMPLES}"
                )));
            }
        }
        self.integrator = Integrator::Direct {
            emitter_samples,
            bsdf_samples,
        };
        self.max_depth = 0;
        self.set_default(
            "engine.hide_emitters",
            if hide_emitters { "true" } else { "false" },
        );
        self.sum_all_lights();
        Ok(())
    }

    /// Mitsuba 3's `constant` emitter: an environment of uniform `radiance` (W/(m² sr) per
    /// channel) seen by escaping rays and sampled uniformly over the sphere (a 1x1
    /// [`EnvMap`]: its one texel is the whole sphere, sampled uniformly in solid angle).
    /// Replaces an environment set before. Non-finite or negative radiance is an error.
    pub fn set_constant_environment(&mut self, radiance: Vec3) -> Result<(), SceneError> {
        if !radiance.is_finite() || radiance.min_element() < 0.0 {
            return Err(SceneError::Invalid(format!(
                "constant emitter: radiance {radiance} must be finite and >= 0"
            )));
        }
        self.environment = Some(Arc::new(EnvMap::from_texels(
            1,
            1,
            vec![radiance],
            1.0,
            0.0,
        )));
        Ok(())
    }

    /// Adds a material and returns its index.
    pub fn add_material(&mut self, m: Material) -> u32 {
        self.materials.push(m);
        (self.materials.len() - 1) as u32
    }
}

/// Unit normal of a triangle (zero for a degenerate one).
pub fn face_normal(v: &[Vec3; 3]) -> Vec3 {
    (v[1] - v[0]).cross(v[2] - v[0]).normalize_or_zero()
}

/// Loads a scene from a built-in name or a scene file (.toml) or a mesh file (.obj, .ply,
/// .ply.gz, .off); a mesh file is framed automatically and lit by the headlight. A path that
/// does not exist, a directory, or a device or FIFO is refused before anything is opened.
pub fn load(spec: &str) -> Result<Scene, SceneError> {
    load_with(spec, &[])
}

/// [`load`], with the `-D name=value` definitions of a Mitsuba scene (`.xml`,
/// docs/mitsuba-scenes.md); other scenes given definitions are an error.
pub fn load_with(spec: &str, defines: &[(String, String)]) -> Result<Scene, SceneError> {
    let is_xml = Path::new(spec)
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("xml"));
    if let (Some((name, _)), false) = (defines.first(), is_xml) {
        return Err(SceneError::Invalid(format!(
            "{spec}: -D {name}=... defines a parameter of a Mitsuba scene (.xml); this scene \
             has none"
        )));
    }
    if let Some(scene) = builtin::by_name(spec) {
        return Ok(scene);
    }
    let path = Path::new(spec);
    match input::refusal(path) {
        None => {}
        // A name without an extension may have been meant as a built-in.
        Some(NotReadable::Missing) if path.extension().is_none() => {
            return Err(SceneError::Invalid(format!(
                "{spec}: does not exist, and no built-in scene has that name (built-ins: {})",
                builtin::NAMES.join(", ")
            )))
        }
        Some(NotReadable::Directory) => {
            return Err(SceneError::Invalid(format!(
                "{spec}: is a directory, not a scene file"
            )))
        }
        Some(why) => return Err(SceneError::Invalid(format!("{spec}: {why}"))),
    }
    let lower = spec.to_ascii_lowercase();
    let ext = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    match ext.as_str() {
        "toml" => file::load(path),
        "xml" => mitsuba::load(path, defines),
        "obj" => obj::load_scene(path),
        _ if lower.ends_with(".ply") || lower.ends_with(".ply.gz") => {
            mesh_scene(path, ply::load_ply(path)?)
        }
        "off" => mesh_scene(path, off::load_off(path)?),
        _ => Err(SceneError::Invalid(format!(
            "{spec}: unsupported scene format `.{ext}` (supported: .toml, .xml, .obj, .ply, .ply.gz, .off)"
        ))),
    }
}

/// Reads a mesh file (.ply, .ply.gz, .off, .obj without its materials).
pub fn read_mesh(path: &Path) -> Result<MeshData, SceneError> {
    let lower = path.to_string_lossy().to_ascii_lowercase();
    if lower.ends_with(".ply") || lower.ends_with(".ply.gz") {
        Ok(ply::load_ply(path)?)
    } else if lower.ends_with(".off") {
        Ok(off::load_off(path)?)
    } else if lower.ends_with(".obj") {
        let (meshes, _) = obj::read(path)?;
        let mut all = MeshData::default();
        // The file's `vn` and `vt` are kept when every part has them.
        let all_normals = meshes.iter().all(|(m, _)| m.normals.is_some());
        let all_uvs = meshes.iter().all(|(m, _)| m.uvs.is_some());
        let mut normals = Vec::new();
        let mut uvs = Vec::new();
        for (m, _) in meshes {
            let base = all.positions.len() as u32;
            all.positions.extend(&m.positions);
            all.triangles
                .extend(m.triangles.iter().map(|t| t.map(|i| i + base)));
            if let Some(n) = &m.normals {
                normals.extend(n);
            }
            if let Some(uv) = &m.uvs {
                uvs.extend(uv);
            }
        }
        if all_normals && normals.len() == all.positions.len() {
            all.normals = Some(normals);
        }
        if all_uvs && uvs.len() == all.positions.len() {
            all.uvs = Some(uvs);
        }
        Ok(all)
    } else {
        Err(SceneError::Invalid(format!(
            "{}: unsupported mesh format (supported: .ply, .ply.gz, .off, .obj)",
            path.display()
        )))
    }
}

/// A scene of one mesh in a grey Lambert material (smooth-shaded), framed automatically,
/// headlight-lit.
pub fn mesh_scene(path: &Path, mut mesh: MeshData) -> Result<Scene, SceneError> {
    mesh.smooth_normals(mesh::DEFAULT_CREASE_DEG);
    let name = path
        .file_name()
        .and_then(|s| s.to_str())
        .map(|n| n.split('.').next().unwrap_or(n).to_string())
        .unwrap_or_else(|| "mesh".into());
    let mut scene = Scene::empty(&name);
    let grey = scene.add_material(Material::default_grey());
    scene
        .add_mesh(&mesh, grey)
        .map_err(|e| SceneError::Invalid(format!("{}: {e}", path.display())))?;
    finish_file_scene(scene, path)
}

/// Finishes a scene made of one mesh file: refuses it without usable triangles (a render of
/// nothing is a mistake), gives it the grey background, frames it automatically and prepares
/// its lights.
pub(crate) fn finish_file_scene(mut scene: Scene, path: &Path) -> Result<Scene, SceneError> {
    if scene.triangles.is_empty() {
        return Err(SceneError::Invalid(format!(
            "{}: no triangles ({})",
            path.display(),
            why_no_triangles(scene.dropped_triangles)
        )));
    }
    scene.background = Vec3::splat(0.6);
    frame_automatically(&mut scene);
    scene.finish_lights();
    Ok(scene)
}

/// Why a mesh file gave no triangles when `dropped` of its triangles were dropped.
pub(crate) fn why_no_triangles(dropped: usize) -> String {
    match dropped {
        0 => "the file has no faces".to_string(),
        n => format!("all {n} are degenerate or non-finite"),
    }
}

/// Frames the bounding box of the scene with the camera looking from the front-right-above,
/// and lights it with a headlight whose irradiance at the box centre is 1.5.
pub fn frame_automatically(scene: &mut Scene) {
    let (lo, hi) = scene.bounds();
    let center = (lo + hi) * 0.5;
    let radius = ((hi - lo).length() * 0.5).max(1e-6);
    let fov = 40.0f32;
    // A bounding sphere is conservative for elongated models: frame 80% of it.
    let dist = radius / (fov.to_radians() * 0.5).sin() * 0.8;
    let dir = Vec3::new(0.35, 0.3, 1.0).normalize();
    scene.camera = CameraDesc {
        position: center + dir * dist,
        look_at: center,
        up: Vec3::Y,
        fov_deg: fov,
        sensor: None,
    };
    scene.headlight_intensity = Vec3::splat(dist * dist * 1.5);
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Texture coordinates stay aligned with the triangles: a mesh without them among ones
    /// with them gets (0, 0), whichever comes first, and a dropped triangle drops its own.
    #[test]
    fn uvs_follow_their_triangles() {
        let mut plain = builtin::quad([0.0; 3], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]);
        let mut textured = plain.clone();
        textured.uvs = Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]);
        // A degenerate third triangle, dropped.
        textured.triangles.push([0, 0, 1]);
        let mut s = Scene::empty("uv");
        s.add_mesh(&plain, 0).unwrap();
        s.add_mesh(&textured, 0).unwrap();
        plain.uvs = None;
        s.add_mesh(&plain, 0).unwrap();
        assert_eq!(s.triangles.len(), 6);
        assert_eq!(s.uvs.len(), 6);
        let zero = [glam::Vec2::ZERO; 3];
        assert_eq!(s.uvs[0], zero);
        assert_eq!(s.uvs[5], zero);
        let uv = |u: f32, v: f32| glam::Vec2::new(u, v);
        assert_eq!(s.uvs[2], [uv(0.0, 0.0), uv(1.0, 0.0), uv(1.0, 1.0)]);
        assert_eq!(s.uvs[3], [uv(0.0, 0.0), uv(1.0, 1.0), uv(0.0, 1.0)]);
        // Generated normals copy the uvs with the vertices they split.
        let mut cube = builtin::cuboid(Vec3::ZERO, Vec3::ONE, 0.0);
        cube.uvs = Some((0..8).map(|i| [i as f32, 0.0]).collect());
        let before: Vec<[f32; 3]> = cube.positions.clone();
        cube.smooth_normals(mesh::DEFAULT_CREASE_DEG);
        let uvs = cube.uvs.as_ref().unwrap();
        assert_eq!(uvs.len(), cube.positions.len());
        for (p, uv) in cube.positions.iter().zip(uvs) {
            assert_eq!(*p, before[uv[0] as usize]);
        }
    }

    /// The message of `load(spec)`'s error (it must fail), checked to be one line naming `spec`.
    fn load_error(spec: &str) -> String {
        match load(spec) {
            Ok(s) => panic!("{spec} loaded as {}", s.name),
            Err(e) => {
                let e = e.to_string();
                assert!(e.starts_with(&format!("{spec}: ")), "{e}");
                assert_eq!(e.lines().count(), 1, "{e}");
                e
            }
        }
    }

    /// A directory, a missing path (with or without a scene extension) and a character device
    /// given as the scene each say what they are, before anything is opened.
    #[test]
    fn scenes_that_are_no_files_say_what_they_are() {
        let dir = tempfile::tempdir().unwrap();
        let sub = dir.path().join("some_dir");
        std::fs::create_dir(&sub).unwrap();
        let spec = format!("{}/", sub.display());
        let e = load_error(&spec);
        assert!(e.ends_with(": is a directory, not a scene file"), "{e}");
        for name in ["gone.toml", "gone.obj", "gone.ply", "gone.off", "gone"] {
            let spec = dir.path().join(name).display().to_string();
            let e = load_error(&spec);
            assert!(e.contains("does not exist"), "{e}");
        }
        #[cfg(unix)]
        {
            let zero = dir.path().join("zero.ply");
            std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
            let e = load_error(&zero.display().to_string());
            assert!(
                e.ends_with("not a regular file (a character device)"),
                "{e}"
            );
        }
    }

    /// A FIFO given as the scene or as a scene's mesh is refused without being opened (opening
    /// one blocks until a writer comes); the load runs on a thread so that a regression fails
    /// instead of hanging the suite.
    #[cfg(target_os = "linux")]
    #[test]
    fn fifos_are_refused_without_blocking() {
        let dir = tempfile::tempdir().unwrap();
        let fifo = dir.path().join("pipe.ply");
        let c = std::ffi::CString::new(fifo.display().to_string()).unwrap();
        // SAFETY: `c` is a valid NUL-terminated path inside the temporary directory.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo");
        let scene = dir.path().join("s.toml");
        std::fs::write(&scene, "[[mesh]]\nfile = \"pipe.ply\"\n").unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        let specs = [fifo.display().to_string(), scene.display().to_string()];
        std::thread::spawn(move || {
            for spec in specs {
                let _ = tx.send(load(&spec).map(|s| s.name).map_err(|e| e.to_string()));
            }
        });
        for _ in 0..2 {
            let got = rx
                .recv_timeout(std::time::Duration::from_secs(60))
                .expect("loading a FIFO blocked");
            let e = got.expect_err("a FIFO is no mesh");
            assert!(e.contains("not a regular file (a FIFO)"), "{e}");
        }
    }

    /// A mesh file with no faces given as the scene is an error saying so (a render of nothing
    /// is a mistake); one whose faces are all degenerate says that instead.
    #[test]
    fn bare_mesh_files_without_triangles_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        let cases = [
            (
                "empty.obj",
                "v 0 0 0\nv 1 0 0\nv 0 1 0\n",
                "no triangles (the file has no faces)",
            ),
            (
                "empty.off",
                "OFF\n1 0 0\n0 0 0\n",
                "no triangles (the file has no faces)",
            ),
            (
                "empty.ply",
                "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
                 property float z\nelement face 0\nproperty list uchar int vertex_indices\n\
                 end_header\n",
                "no triangles (the file has no faces)",
            ),
            (
                "flat.off",
                "OFF\n3 2 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n3 2 1 0\n",
                "no triangles (all 2 are degenerate or non-finite)",
            ),
        ];
        for (name, text, want) in cases {
            let p = dir.path().join(name);
            std::fs::write(&p, text).unwrap();
            let e = load_error(&p.display().to_string());
            assert!(e.ends_with(want), "{e}");
        }
    }
}
