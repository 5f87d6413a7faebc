//! Provides the Mitsuba 3 scene XML loader: `tessera render scene.xml` reads a Mitsuba scene
//! (format versions 2.x and 3.x) into a [`Scene`]. The supported subset, and what each refused
//! element needs, is the table of docs/mitsuba-scenes.md.
//!
//! The XML front end (`xml`) builds a tree of objects whose properties remember whether they
//! were read; the translation here reads what it supports and then calls `xml::Obj::finish`
//! on every object, so an unknown parameter or nested object is an error naming the plugin's
//! accepted parameters, and an unsupported type is refused with the file, line and column.
//! Nothing is silently ignored: what is accepted without effect is listed in the docs, and
//! what is rendered differently from Mitsuba is a line in [`Scene::warnings`].

use std::collections::HashMap;
use std::path::Path;
use std::rc::Rc;
use std::sync::Arc;

use glam::{DMat3, DMat4, DVec3, Vec3};

use super::bsdf::{named, Bsdf};
use super::camera::{fov_from_focal_length, FovAxis, PixelFilter, Projection, SensorSpec};
use super::serialized::load_serialized;
use super::texture::{Bitmap, BitmapCache, Filter, Slot, Texture, TextureRef, Wrap};
use super::{obj, ply, shapes, CameraDesc, Light, Material, MeshData, Scene, SceneError};
use xml::{err_at, Document, Obj};

mod spectrum;
mod xml;

pub use xml::look_at;

/// Loads the Mitsuba scene file `path`, with the `-D name=value` definitions `defines`
/// (overriding the file's `<default>`s).
pub fn load(path: &Path, defines: &[(String, String)]) -> Result<Scene, SceneError> {
    let doc = xml::parse_file(path, defines)?;
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("scene")
        .to_string();
    let mut b = Builder {
        doc: &doc,
        scene: Scene::empty(&name),
        materials: HashMap::new(),
        bitmaps: BitmapCache::new(),
    };
    b.scene.headlight = false;
    b.scene.background = Vec3::ZERO;
    b.build()?;
    let mut scene = b.scene;
    scene.finish_lights();
    Ok(scene)
}

/// The translation's state.
struct Builder<'a> {
    doc: &'a Document,
    scene: Scene,
    /// Scene material of each (bsdf object, emission) pair seen, by the object's address.
    materials: HashMap<(usize, [u32; 3]), u32>,
    /// Bitmap images decoded so far (one per file and `raw`).
    bitmaps: BitmapCache,
}

impl Builder<'_> {
    fn build(&mut self) -> Result<(), SceneError> {
        let root = self.doc.root.clone();
        let sensors = root.children("sensor");
        match sensors.len() {
            0 => return Err(root.err("the scene has no <sensor>")),
            1 => self.sensor(&sensors[0])?,
            _ => {
                return Err(err_at(
                    &sensors[1].loc,
                    "more than one <sensor> (tessera renders one camera)",
                ))
            }
        }
        let integrators = root.children("integrator");
        match integrators.len() {
            // Mitsuba's default integrator is `path` with max_depth -1.
            0 => self.scene.set_mitsuba_path(-1, 5, false)?,
            1 => self.integrator(&integrators[0])?,
            _ => return Err(err_at(&integrators[1].loc, "more than one <integrator>")),
        }
        for s in root.children("shape") {
            self.shape(&s, DMat4::IDENTITY)?;
        }
        if !self.scene.triangles.is_empty() {
            let bounds = self.scene.bounds();
            self.scene
                .camera
                .check_far_clip(bounds)
                .map_err(|e| sensors[0].err(e))?;
        }
        for e in root.children("emitter") {
            // An area emitter declared with an id is attached by the shapes referring to it.
            if e.kind == "area" && e.id.is_some() {
                continue;
            }
            self.emitter(&e)?;
        }
        // Declared, maybe unreferenced objects are checked as Mitsuba instantiates them.
        for b in root.children("bsdf") {
            self.bsdf(&b, &mut Vec::new())?;
        }
        for t in root.children("texture") {
            self.texture(&t)?;
        }
        for tag in ["film", "rfilter", "sampler"] {
            if let Some(o) = root.children(tag).first() {
                return Err(o.err(format!("<{tag}> belongs inside a <sensor>")));
            }
        }
        root.finish()
    }

    /// The `<sensor>`: camera, film (resolution) and sampler (frames).
    fn sensor(&mut self, s: &Obj) -> Result<(), SceneError> {
        let mut spec = SensorSpec::default();
        if let Some(f) = s.child("film")? {
            self.film(&f, &mut spec)?;
        }
        self.scene.frames = match s.child("sampler")? {
            Some(smp) => self.sampler(&smp)?,
            None => 4,
        };
        let at = |key: &str, e: SceneError| err_at(&s.loc_of(key), e);
        match s.kind.as_str() {
            "perspective" => {
                let fov_axis = match s.string("fov_axis")?.as_deref().unwrap_or("x") {
                    "x" => FovAxis::X,
                    "y" => FovAxis::Y,
                    "diagonal" => FovAxis::Diagonal,
                    "smaller" => FovAxis::Smaller,
                    "larger" => FovAxis::Larger,
                    other => {
                        return Err(err_at(
                            &s.loc_of("fov_axis"),
                            format!(
                                "unknown fov_axis `{other}` (accepted: x, y, diagonal, smaller, larger)"
                            ),
                        ))
                    }
                };
                let (fov_deg, fov_axis) = match (s.float("fov")?, s.string("focal_length")?) {
                    (Some(_), Some(_)) => {
                        return Err(s.err("perspective: give either `fov` or `focal_length`"))
                    }
                    (Some(f), None) => (f as f32, fov_axis),
                    (None, focal) => {
                        let text = focal.unwrap_or_else(|| "50mm".into());
                        let mm: f32 = text
                            .trim()
                            .trim_end_matches("mm")
                            .parse()
                            .ok()
                            .filter(|v: &f32| *v > 0.0 && v.is_finite())
                            .ok_or_else(|| {
                                err_at(
                                    &s.loc_of("focal_length"),
                                    format!("focal_length `{text}` is not a length like `50mm`"),
                                )
                            })?;
                        (fov_from_focal_length(mm), FovAxis::Diagonal)
                    }
                };
                spec.projection = Projection::Perspective { fov_deg, fov_axis };
                spec.principal_point = [
                    s.float_or("principal_point_offset_x", 0.0)? as f32,
                    s.float_or("principal_point_offset_y", 0.0)? as f32,
                ];
            }
            "orthographic" => spec.projection = Projection::Orthographic,
            _ => return Err(s.unsupported("")),
        }
        spec.to_world = s.transform("to_world")?.as_mat4();
        spec.near_clip = s.float_or("near_clip", 1e-2)? as f32;
        spec.far_clip = s.float_or("far_clip", 1e4)? as f32;
        // A pinhole camera has no focus; Mitsuba's perspective reads and ignores it too.
        s.float("focus_distance")?;
        let camera = CameraDesc::from_sensor(&spec).map_err(|e| at("to_world", e))?;
        self.scene.camera = camera;
        self.scene.resolution = match spec.crop {
            Some((_, size)) => (size[0], size[1]),
            None => spec.film,
        };
        s.finish()
    }

    /// `hdrfilm`: its size, crop window and pixel filter.
    fn film(&mut self, f: &Obj, spec: &mut SensorSpec) -> Result<(), SceneError> {
        if f.kind != "hdrfilm" {
            return Err(f.unsupported(""));
        }
        let size = |key: &'static str, default: i64| -> Result<u32, SceneError> {
            let v = f.int(key)?.unwrap_or(default);
            if (1..=32768).contains(&v) {
                Ok(v as u32)
            } else {
                Err(err_at(
                    &f.loc_of(key),
                    format!("`{key}` {v} is outside 1..=32768"),
                ))
            }
        };
        let (w, h) = (size("width", 768)?, size("height", 576)?);
        spec.film = (w, h);
        let offset = |key: &'static str| -> Result<Option<u32>, SceneError> {
            match f.int(key)? {
                None => Ok(None),
                Some(v) if (0..=32768).contains(&v) => Ok(Some(v as u32)),
                Some(v) => Err(err_at(
                    &f.loc_of(key),
                    format!("`{key}` {v} is outside 0..=32768"),
                )),
            }
        };
        let crop = [
            offset("crop_offset_x")?,
            offset("crop_offset_y")?,
            offset("crop_width")?,
            offset("crop_height")?,
        ];
        if crop.iter().any(Option::is_some) {
            spec.crop = Some((
                [crop[0].unwrap_or(0), crop[1].unwrap_or(0)],
                [crop[2].unwrap_or(w), crop[3].unwrap_or(h)],
            ));
        }
        // Output formatting only; the image's values do not depend on them.
        f.string("pixel_format")?;
        f.string("component_format")?;
        f.string("file_format")?;
        f.bool_or("banner", false)?;
        f.bool_or("sample_border", false)?;
        if let Some(r) = f.child("rfilter")? {
            spec.filter = match r.kind.as_str() {
                "box" => {
                    if r.float("radius")?.is_some_and(|v| v != 0.5) {
                        return Err(err_at(
                            &r.loc_of("radius"),
                            "box: only radius 0.5 is supported",
                        ));
                    }
                    PixelFilter::Box
                }
                "gaussian" => PixelFilter::Gaussian {
                    stddev: r.float_or("stddev", 0.5)? as f32,
                },
                "tent" => PixelFilter::Tent {
                    radius: r.float_or("radius", 1.0)? as f32,
                },
                _ => return Err(r.unsupported("")),
            };
            r.finish()?;
        }
        f.finish()
    }

    /// The sampler: its `sample_count` is the frame count (tessera's own sequence is used).
    fn sampler(&mut self, s: &Obj) -> Result<u32, SceneError> {
        match s.kind.as_str() {
            "independent" | "stratified" | "multijitter" | "orthogonal" | "ldsampler" => {}
            _ => return Err(s.unsupported("")),
        }
        let n = s.int("sample_count")?.unwrap_or(4);
        if n < 1 || n > i64::from(u32::MAX) {
            return Err(err_at(
                &s.loc_of("sample_count"),
                format!("sample_count {n} is outside 1..={}", u32::MAX),
            ));
        }
        // The sequence's own parameters: tessera samples with its own (docs/mitsuba-scenes.md).
        s.int("seed")?;
        s.bool_or("jitter", true)?;
        s.float("strength")?;
        s.finish()?;
        Ok(n as u32)
    }

    fn integrator(&mut self, i: &Obj) -> Result<(), SceneError> {
        let at = |key: &str, e: SceneError| err_at(&i.loc_of(key), e);
        let int = |key: &'static str, default: i64| -> Result<i32, SceneError> {
            let v = i.int(key)?.unwrap_or(default);
            i32::try_from(v)
                .map_err(|_| err_at(&i.loc_of(key), format!("`{key}` {v} is out of range")))
        };
        match i.kind.as_str() {
            "moment" => {
                let inner = i.children("integrator");
                i.finish()?;
                return match inner.as_slice() {
                    [one] => self.integrator(one),
                    _ => Err(i.err("moment needs exactly one nested <integrator>")),
                };
            }
            "path" | "ptracer" | "volpath" => {
                if i.kind != "path" {
                    self.scene.warnings.push(format!(
                        "integrator `{}` at {} is rendered by the path tracer (the same \
                         expected image in a scene without media)",
                        i.kind, i.loc
                    ));
                }
                let md = int("max_depth", -1)?;
                let rr = int("rr_depth", 5)?;
                let hide = i.bool_or("hide_emitters", false)?;
                if i.kind == "ptracer" {
                    i.int("samples_per_pass")?;
                }
                self.scene
                    .set_mitsuba_path(md, rr, hide)
                    .map_err(|e| at("max_depth", e))?;
            }
            "direct" => {
                let es = int("emitter_samples", 1)?;
                let bs = int("bsdf_samples", 1)?;
                let hide = i.bool_or("hide_emitters", false)?;
                if es < 0 || bs < 0 {
                    return Err(i.err("emitter_samples and bsdf_samples must not be negative"));
                }
                self.scene
                    .set_mitsuba_direct(es as u32, bs as u32, hide)
                    .map_err(|e| at("emitter_samples", e))?;
            }
            _ => return Err(i.unsupported("")),
        }
        i.finish()
    }

    /// The material of a shape: its bsdf (default: Mitsuba's one-sided diffuse 0.5) and
    /// emission.
    fn material(&mut self, bsdf: Option<Rc<Obj>>, emission: Vec3) -> Result<u32, SceneError> {
        let key = (
            bsdf.as_ref().map_or(0, |b| Rc::as_ptr(b) as usize),
            emission.to_array().map(f32::to_bits),
        );
        if let Some(&m) = self.materials.get(&key) {
            return Ok(m);
        }
        let mut textures = Vec::new();
        let (name, (bsdf, two_sided)) = match &bsdf {
            Some(b) => (
                b.id.clone().unwrap_or_else(|| b.kind.clone()),
                self.bsdf(b, &mut textures)?,
            ),
            None => (
                "default".to_string(),
                (
                    Bsdf::Lambert {
                        albedo: Vec3::splat(0.5),
                    },
                    false,
                ),
            ),
        };
        let mut m = Material::new(&name, bsdf);
        m.emission = emission;
        m.two_sided = two_sided;
        for (slot, texture, loc) in textures {
            m.bind_texture(slot, texture).map_err(|e| err_at(&loc, e))?;
        }
        let m = self.scene.add_material(m);
        self.materials.insert(key, m);
        Ok(m)
    }

    /// A bsdf and whether it is two-sided (Mitsuba's `twosided`; transmitting BSDFs work on
    /// both sides anyway).
    fn bsdf(
        &mut self,
        b: &Obj,
        textures: &mut Vec<(Slot, TextureRef, xml::Loc)>,
    ) -> Result<(Bsdf, bool), SceneError> {
        let white = DVec3::ONE;
        // A colour parameter: a constant, or a texture bound to `slot` (the constant then is
        // the default, replaced at every hit).
        let mut colour =
            |key: &'static str, slot: Slot, default: DVec3| -> Result<Vec3, SceneError> {
                if let Some(t) = b.texture_param(key) {
                    let tex = self.texture(&t)?;
                    textures.push((slot, tex, t.loc.clone()));
                    return Ok(default.as_vec3());
                }
                Ok(b.color(key, false)?.unwrap_or(default).as_vec3())
            };
        let bsdf = match b.kind.as_str() {
            "twosided" => {
                let inner = b.children("bsdf");
                let (bsdf, _) =
                    match inner.as_slice() {
                        [one] => self.bsdf(one, textures)?,
                        _ => return Err(b.err(
                            "twosided with two different sides is not supported (give one bsdf)",
                        )),
                    };
                b.finish()?;
                return Ok((bsdf, true));
            }
            "diffuse" => Bsdf::Lambert {
                albedo: colour("reflectance", Slot::DiffuseReflectance, DVec3::splat(0.5))?
                    .clamp(Vec3::ZERO, Vec3::ONE),
            },
            "dielectric" | "thindielectric" => {
                let eta = (ior(b, "int_ior", 1.5046)? / ior(b, "ext_ior", 1.000277)?) as f32;
                let r = colour("specular_reflectance", Slot::SpecularReflectance, white)?;
                let t = colour("specular_transmittance", Slot::SpecularTransmittance, white)?;
                if b.kind == "dielectric" {
                    Bsdf::dielectric(eta, r, t)
                } else {
                    Bsdf::ThinDielectric {
                        eta,
                        reflectance: r,
                        transmittance: t,
                    }
                }
            }
            "conductor" => {
                let specular = colour("specular_reflectance", Slot::SpecularReflectance, white)?;
                let material = b.string("material")?;
                let (eta, k) = (b.color("eta", false)?, b.color("k", false)?);
                let (eta, k) = match (material, eta, k) {
                    (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                        return Err(b.err("conductor: give either `material` or `eta` and `k`"))
                    }
                    (_, Some(eta), Some(k)) => (eta.as_vec3(), k.as_vec3()),
                    (None, None, None) => {
                        named::conductor("none").unwrap_or((Vec3::ZERO, Vec3::ONE))
                    }
                    (Some(m), None, None) => named::conductor(&m).ok_or_else(|| {
                        err_at(
                            &b.loc_of("material"),
                            format!(
                                "unknown conductor `{m}` (known: {})",
                                named::conductor_names()
                            ),
                        )
                    })?,
                    _ => return Err(b.err("conductor: give both `eta` and `k`")),
                };
                Bsdf::SmoothConductor { specular, eta, k }
            }
            "plastic" => {
                let diffuse = colour(
                    "diffuse_reflectance",
                    Slot::DiffuseReflectance,
                    DVec3::splat(0.5),
                )?;
                let specular = colour("specular_reflectance", Slot::SpecularReflectance, white)?;
                let eta = (ior(b, "int_ior", 1.49)? / ior(b, "ext_ior", 1.000277)?) as f32;
                let nonlinear = b.bool_or("nonlinear", false)?;
                Bsdf::plastic(diffuse, specular, eta, nonlinear)
            }
            "roughconductor" | "roughdielectric" | "roughplastic" => rough_bsdf(b)?,
            "null" => Bsdf::Null,
            "mask" => {
                let opacity = match b.texture_param("opacity") {
                    Some(t) => {
                        let tex = self.texture(&t)?;
                        textures.push((Slot::Opacity, tex, t.loc.clone()));
                        0.5
                    }
                    None => b.float_or("opacity", 0.5)?,
                };
                if !(0.0..=1.0).contains(&opacity) {
                    return Err(err_at(
                        &b.loc_of("opacity"),
                        "mask: opacity must be in [0, 1]",
                    ));
                }
                let inner = b.children("bsdf");
                let (nested, two_sided) = match inner.as_slice() {
                    [one] => self.bsdf(one, textures)?,
                    _ => return Err(b.err("mask needs exactly one nested bsdf")),
                };
                b.finish()?;
                return Ok((
                    Bsdf::Mask {
                        opacity: opacity as f32,
                        nested: Box::new(nested),
                    },
                    two_sided,
                ));
            }
            _ => return Err(b.unsupported("")),
        };
        if let Some(e) = bsdf.validate() {
            return Err(b.err(format!("{}: {e}", b.what())));
        }
        b.finish()?;
        Ok((bsdf, false))
    }

    /// A texture: Mitsuba's `checkerboard` (`color0`, `color1`: colours or textures; `to_uv`)
    /// or `bitmap` (`filename`, `filter_type`, `wrap_mode`, `raw`, `to_uv`, `format`).
    fn texture(&mut self, t: &Obj) -> Result<TextureRef, SceneError> {
        let to_uv_of = |t: &Obj| -> Result<glam::Affine2, SceneError> {
            let m = t.transform("to_uv")?;
            // The 2D part of Mitsuba's transform: x, y and the translation.
            Ok(glam::Affine2::from_cols(
                glam::Vec2::new(m.x_axis.x as f32, m.x_axis.y as f32),
                glam::Vec2::new(m.y_axis.x as f32, m.y_axis.y as f32),
                glam::Vec2::new(m.w_axis.x as f32, m.w_axis.y as f32),
            ))
        };
        let tex = match t.kind.as_str() {
            "bitmap" => {
                let Some(name) = t.string("filename")? else {
                    return Err(t.err("bitmap: `filename` is missing"));
                };
                let filter = t.string("filter_type")?.unwrap_or("bilinear".into());
                let filter = Filter::from_name(&filter).ok_or_else(|| {
                    err_at(
                        &t.loc_of("filter_type"),
                        format!("bitmap: `filter_type` `{filter}`: expected bilinear or nearest"),
                    )
                })?;
                let wrap = t.string("wrap_mode")?.unwrap_or("repeat".into());
                let wrap = Wrap::from_name(&wrap).ok_or_else(|| {
                    err_at(
                        &t.loc_of("wrap_mode"),
                        format!("bitmap: `wrap_mode` `{wrap}`: expected repeat, mirror or clamp"),
                    )
                })?;
                // Storage precision only: tessera stores f32 texels whatever is asked.
                let format = t.string("format")?.unwrap_or("auto".into());
                if !matches!(
                    format.as_str(),
                    "auto" | "variant" | "float16" | "fp16" | "uint8"
                ) {
                    return Err(err_at(
                        &t.loc_of("format"),
                        format!(
                            "bitmap: `format` `{format}`: expected auto, variant, float16 or uint8"
                        ),
                    ));
                }
                let raw = t.bool_or("raw", false)?;
                let to_uv = to_uv_of(t)?;
                let path = self.doc.resolve(&name);
                let image = self
                    .bitmaps
                    .load(&path, raw)
                    .map_err(|e| err_at(&t.loc_of("filename"), e))?;
                Texture::Bitmap(Bitmap {
                    image,
                    filter,
                    wrap,
                    to_uv,
                })
            }
            "checkerboard" => {
                let mut part =
                    |key: &'static str, default: f64| -> Result<TextureRef, SceneError> {
                        if let Some(inner) = t.texture_param(key) {
                            return self.texture(&inner);
                        }
                        let c = t.color(key, false)?.unwrap_or(DVec3::splat(default));
                        Ok(Arc::new(Texture::Constant(c.as_vec3())))
                    };
                let color0 = part("color0", 0.4)?;
                let color1 = part("color1", 0.2)?;
                let to_uv = to_uv_of(t)?;
                Texture::Checkerboard {
                    color0,
                    color1,
                    to_uv,
                }
            }
            _ => return Err(t.unsupported("")),
        };
        if let Some(e) = tex.validate() {
            return Err(t.err(e));
        }
        t.finish()?;
        Ok(Arc::new(tex))
    }

    /// A scene-level emitter.
    fn emitter(&mut self, e: &Obj) -> Result<(), SceneError> {
        let to_world = e.transform("to_world")?;
        let light = match e.kind.as_str() {
            "point" => {
                let intensity = e.color("intensity", true)?.unwrap_or(DVec3::ONE);
                let position = match e.point("position")? {
                    Some(p) => to_world.transform_point3(p),
                    None => to_world.transform_point3(DVec3::ZERO),
                };
                Light::Point {
                    position: position.as_vec3(),
                    intensity: intensity.as_vec3(),
                }
            }
            "spot" => {
                let intensity = e.color("intensity", true)?.unwrap_or(DVec3::ONE);
                let cutoff = e.float_or("cutoff_angle", 20.0)?;
                let beam = e.float_or("beam_width", cutoff * 0.75)?;
                let position = to_world.transform_point3(DVec3::ZERO).as_vec3();
                let frame = DMat3::from_mat4(to_world).as_mat3();
                Light::spot(
                    position,
                    frame,
                    intensity.as_vec3(),
                    cutoff as f32,
                    beam as f32,
                )
                .map_err(|err| e.err(err))?
            }
            "directional" => {
                let irradiance = e.color("irradiance", true)?.unwrap_or(DVec3::ONE);
                let d = to_world.transform_vector3(e.vector("direction")?.unwrap_or(DVec3::Z));
                let direction = d
                    .try_normalize()
                    .ok_or_else(|| err_at(&e.loc_of("direction"), "directional: zero direction"))?;
                Light::Directional {
                    direction: direction.as_vec3(),
                    irradiance: irradiance.as_vec3(),
                }
            }
            "constant" => {
                let r = e.color("radiance", true)?.unwrap_or(DVec3::ONE);
                e.finish()?;
                self.one_environment(e)?;
                return self
                    .scene
                    .set_constant_environment(r.as_vec3())
                    .map_err(|err| e.err(err));
            }
            "envmap" => {
                let path = self.file(e)?;
                let scale = e.float_or("scale", 1.0)?;
                if scale.is_nan() || scale < 0.0 {
                    return Err(err_at(
                        &e.loc_of("scale"),
                        "envmap: scale must not be negative",
                    ));
                }
                e.finish()?;
                self.one_environment(e)?;
                let map = super::EnvMap::load(&path, scale as f32, 0.0)
                    .map_err(|err| err_at(&e.loc_of("filename"), err))?
                    .with_mitsuba_to_world(DMat3::from_mat4(to_world).as_mat3())
                    .map_err(|err| err_at(&e.loc_of("to_world"), err))?;
                if map.non_finite_texels() > 0 {
                    self.scene.warnings.push(format!(
                        "{}: {} non-finite texels set to 0",
                        path.display(),
                        map.non_finite_texels()
                    ));
                }
                self.scene.environment = Some(std::sync::Arc::new(map));
                return Ok(());
            }
            "area" => return Err(e.err("an area emitter belongs inside a <shape>")),
            _ => return Err(e.unsupported("")),
        };
        e.finish()?;
        self.scene.lights.push(light);
        Ok(())
    }

    /// Refuses a second environment emitter (tessera has one environment).
    fn one_environment(&mut self, e: &Obj) -> Result<(), SceneError> {
        if self.scene.environment.is_some() {
            return Err(e.err("a second constant or envmap emitter is not supported"));
        }
        Ok(())
    }

    /// A shape (or a shapegroup's member, placed by `outer`).
    fn shape(&mut self, s: &Obj, outer: DMat4) -> Result<(), SceneError> {
        match s.kind.as_str() {
            "shapegroup" => {
                // Instantiated by `instance` only; its members are checked there.
                if s.id.is_none() {
                    return Err(s.err("a shapegroup needs an id (instances refer to it)"));
                }
                return Ok(());
            }
            "instance" => {
                let to_world = outer * s.transform("to_world")?;
                let groups = s.children("shape");
                let group = match groups.as_slice() {
                    [g] if g.kind == "shapegroup" => g.clone(),
                    _ => return Err(s.err("an instance needs one <ref> to a shapegroup")),
                };
                s.finish()?;
                for member in group.children("shape") {
                    if matches!(member.kind.as_str(), "shapegroup" | "instance") {
                        return Err(
                            member.err("nested shapegroups and instances are not supported")
                        );
                    }
                    self.shape(&member, to_world)?;
                }
                return group.finish();
            }
            _ => {}
        }
        let to_world = outer * s.transform("to_world")?;
        let flip = s.bool_or("flip_normals", false)?;
        let mut mesh = match s.kind.as_str() {
            "obj" => {
                let path = self.file(s)?;
                let (parts, _) = obj::read(&path)?;
                let mut m = merge(parts.into_iter().map(|(m, _)| m).collect());
                if s.bool_or("flip_tex_coords", true)? {
                    flip_v(&mut m);
                }
                m
            }
            "ply" => {
                let path = self.file(s)?;
                let mut m = ply::load_ply(&path)?;
                if s.bool_or("flip_tex_coords", false)? {
                    flip_v(&mut m);
                }
                m
            }
            "serialized" => {
                let path = self.file(s)?;
                let index = s.int("shape_index")?.unwrap_or(0);
                let index = u32::try_from(index).map_err(|_| {
                    err_at(&s.loc_of("shape_index"), "shape_index must not be negative")
                })?;
                load_serialized(&path, index)?
            }
            "rectangle" => shapes::rectangle(),
            "cube" => shapes::cube(),
            "disk" => shapes::disk(),
            "sphere" => {
                let c = s.point("center")?.unwrap_or(DVec3::ZERO);
                let r = s.float_or("radius", 1.0)?;
                if r.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
                    return Err(err_at(
                        &s.loc_of("radius"),
                        "sphere: radius must be positive",
                    ));
                }
                let mut m = shapes::sphere();
                shapes::place(
                    &mut m,
                    DMat4::from_translation(c) * DMat4::from_scale(DVec3::splat(r)),
                    false,
                );
                m
            }
            "cylinder" => {
                let p0 = s.point("p0")?.unwrap_or(DVec3::ZERO);
                let p1 = s.point("p1")?.unwrap_or(DVec3::Z);
                let r = s.float_or("radius", 1.0)?;
                let d = p1 - p0;
                let len = d.length();
                if r.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) || len <= 0.0 {
                    return Err(s.err("cylinder: radius and length must be positive"));
                }
                let frame = shapes::frame(d / len);
                let m4 = DMat4::from_translation(p0)
                    * DMat4::from_mat3(frame)
                    * DMat4::from_scale(DVec3::new(r, r, len));
                let mut m = shapes::cylinder();
                shapes::place(&mut m, m4, false);
                m
            }
            "sdfgrid" => return Err(s.unsupported("signed-distance grids are not supported yet")),
            _ => return Err(s.unsupported("")),
        };
        let face_normals = match s.kind.as_str() {
            "obj" | "ply" | "serialized" => s.bool_or("face_normals", false)?,
            _ => false,
        };
        if face_normals {
            mesh.normals = None;
        } else if mesh.normals.is_none() {
            // Mitsuba computes smooth vertex normals for a mesh without them.
            mesh.smooth_normals(180.0);
        }
        shapes::place(&mut mesh, to_world, flip);
        let emission = match s.children("emitter").as_slice() {
            [] => Vec3::ZERO,
            [e] => {
                if e.kind != "area" {
                    return Err(err_at(
                        &e.loc,
                        format!("a shape's emitter must be `area`, not `{}`", e.kind),
                    ));
                }
                let r = e.color("radiance", true)?.unwrap_or(DVec3::ONE);
                e.finish()?;
                r.as_vec3()
            }
            [_, second, ..] => return Err(err_at(&second.loc, "a shape takes one emitter")),
        };
        let bsdf = s.child("bsdf")?;
        let mat = self.material(bsdf, emission)?;
        s.finish()?;
        self.scene
            .add_mesh_grouped(&mesh, mat)
            .map_err(|e| s.err(e))?;
        Ok(())
    }

    /// The `filename` of a shape, resolved against the `<path>`s and the scene's directory.
    fn file(&mut self, s: &Obj) -> Result<std::path::PathBuf, SceneError> {
        let name = s
            .string("filename")?
            .ok_or_else(|| s.err(format!("{} needs a `filename`", s.what())))?;
        let path = self.doc.resolve(&name);
        if !path.exists() {
            return Err(err_at(
                &s.loc_of("filename"),
                format!("mesh file `{}` does not exist", path.display()),
            ));
        }
        Ok(path)
    }
}

/// An index of refraction: a float, or a named material of Mitsuba's table
/// ([`named::DIELECTRICS`]).
/// Mitsuba's rough BSDFs (`roughconductor`, `roughdielectric`, `roughplastic`) with their
/// parameter names and defaults. Their colours are constants: a texture on one is refused.
fn rough_bsdf(b: &Obj) -> Result<Bsdf, SceneError> {
    use super::bsdf::{MicrofacetDistribution, MicrofacetType, RoughPlastic};
    let colour = |key: &'static str, default: DVec3| -> Result<Vec3, SceneError> {
        if b.texture_param(key).is_some() {
            return Err(err_at(
                &b.loc_of(key),
                format!("a texture on {}'s `{key}` is not supported yet", b.kind),
            ));
        }
        Ok(b.color(key, false)?.unwrap_or(default).as_vec3())
    };
    for key in ["alpha", "alpha_u", "alpha_v"] {
        if b.texture_param(key).is_some() {
            return Err(err_at(
                &b.loc_of(key),
                format!("a texture on {}'s `{key}` is not supported yet", b.kind),
            ));
        }
    }
    let kind = match b.string("distribution")? {
        None => MicrofacetType::Beckmann,
        Some(name) => MicrofacetType::parse(&name).ok_or_else(|| {
            err_at(
                &b.loc_of("distribution"),
                format!("unknown distribution `{name}` (known: beckmann, ggx)"),
            )
        })?,
    };
    let alpha = b.float("alpha")?;
    let (alpha_u, alpha_v) = (b.float("alpha_u")?, b.float("alpha_v")?);
    let (au, av) = match (alpha, alpha_u, alpha_v) {
        (Some(a), None, None) => (a, a),
        (None, None, None) => (0.1, 0.1),
        (None, Some(u), Some(v)) if b.kind != "roughplastic" => (u, v),
        (None, Some(_), Some(_)) => {
            return Err(b.err("roughplastic is isotropic: give `alpha`, not `alpha_u`/`alpha_v`"))
        }
        _ => return Err(b.err("give `alpha`, or both `alpha_u` and `alpha_v`")),
    };
    for (key, a) in [("alpha", au), ("alpha_v", av)] {
        if !(a > 0.0 && a.is_finite()) {
            return Err(err_at(
                &b.loc_of(key),
                format!("`{key}` {a} must be positive"),
            ));
        }
    }
    let visible = b.bool_or("sample_visible", true)?;
    let distribution = MicrofacetDistribution::new(kind, au as f32, av as f32, visible);
    let white = DVec3::ONE;
    let bsdf = match b.kind.as_str() {
        "roughconductor" => {
            let material = b.string("material")?;
            let (eta, k) = (b.color("eta", false)?, b.color("k", false)?);
            let (eta, k) = match (material, eta, k) {
                (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                    return Err(b.err("roughconductor: give either `material` or `eta` and `k`"))
                }
                (_, Some(eta), Some(k)) => (eta.as_vec3(), k.as_vec3()),
                (None, None, None) => named::conductor("none").unwrap_or((Vec3::ZERO, Vec3::ONE)),
                (Some(m), None, None) => named::conductor(&m).ok_or_else(|| {
                    err_at(
                        &b.loc_of("material"),
                        format!(
                            "unknown conductor `{m}` (known: {})",
                            named::conductor_names()
                        ),
                    )
                })?,
                _ => return Err(b.err("roughconductor: give both `eta` and `k`")),
            };
            Bsdf::RoughConductor {
                distribution,
                eta,
                k,
                specular_reflectance: colour("specular_reflectance", white)?,
            }
        }
        "roughdielectric" => Bsdf::RoughDielectric {
            distribution,
            eta: (ior(b, "int_ior", 1.5046)? / ior(b, "ext_ior", 1.000277)?) as f32,
            specular_reflectance: colour("specular_reflectance", white)?,
            specular_transmittance: colour("specular_transmittance", white)?,
        },
        _ => {
            let eta = (ior(b, "int_ior", 1.49)? / ior(b, "ext_ior", 1.000277)?) as f32;
            if (eta - 1.0).abs() < 1e-6 {
                return Err(b.err("roughplastic: int_ior equals ext_ior (no coating)"));
            }
            Bsdf::RoughPlastic(Box::new(RoughPlastic::new(
                kind,
                au as f32,
                visible,
                eta,
                colour("diffuse_reflectance", DVec3::splat(0.5))?,
                colour("specular_reflectance", white)?,
                b.bool_or("nonlinear", false)?,
            )))
        }
    };
    Ok(bsdf)
}

fn ior(b: &Obj, key: &'static str, default: f64) -> Result<f64, SceneError> {
    let v = match b.string(key) {
        Ok(Some(name)) => named::parse_ior(&name)
            .map(f64::from)
            .map_err(|e| err_at(&b.loc_of(key), e))?,
        Ok(None) => default,
        Err(_) => b.float(key)?.unwrap_or(default),
    };
    if !(v > 0.0 && v.is_finite()) {
        return Err(err_at(
            &b.loc_of(key),
            format!("`{key}` {v} must be positive"),
        ));
    }
    Ok(v)
}

/// The parts of an OBJ file as one mesh (normals and uvs kept where every part has them).
fn merge(parts: Vec<MeshData>) -> MeshData {
    let all_normals = parts.iter().all(|m| m.normals.is_some());
    let all_uvs = parts.iter().all(|m| m.uvs.is_some());
    let mut out = MeshData {
        normals: all_normals.then(Vec::new),
        uvs: all_uvs.then(Vec::new),
        ..Default::default()
    };
    for m in parts {
        let base = out.positions.len() as u32;
        out.positions.extend(&m.positions);
        out.triangles
            .extend(m.triangles.iter().map(|t| t.map(|i| i + base)));
        if let (Some(o), Some(n)) = (&mut out.normals, &m.normals) {
            o.extend(n);
        }
        if let (Some(o), Some(n)) = (&mut out.uvs, &m.uvs) {
            o.extend(n);
        }
    }
    out
}

/// `v` to `1 - v` (Mitsuba's `flip_tex_coords`).
fn flip_v(m: &mut MeshData) {
    if let Some(uvs) = &mut m.uvs {
        for uv in uvs {
            uv[1] = 1.0 - uv[1];
        }
    }
}

#[cfg(test)]
mod tests;
