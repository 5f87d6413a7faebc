//! Provides the TOML scene format (`docs/scene-format.md`): camera, resolution, meshes with
//! transforms and materials, lights, environment or background, `effects` overrides and render
//! defaults. Every key is checked: an unknown key is an error naming the key and the file, like
//! pbrt's unused-parameter report.

use std::path::{Path, PathBuf};

use glam::{Mat3, Vec3};
use toml::Value;

use super::bsdf::{named, Bsdf};
use super::envmap::EnvMap;
use super::presets;
use super::texture::{Bitmap, BitmapCache, Filter, Slot, Texture, TextureRef, Wrap};
use super::{
    builtin, frame_automatically, CameraDesc, EffectOverrides, Light, Material, MeshData, Scene,
    SceneError,
};
use table::Table;

mod rough;
mod table;

/// A material's textured colours while it is parsed, and where bitmap files are found.
struct Textures<'a> {
    /// The bindings: key, slot, texture.
    bound: Vec<(&'static str, Slot, TextureRef)>,
    /// The scene file's directory (bitmap paths are relative to it).
    base: &'a Path,
    /// The scene's decoded bitmaps.
    cache: &'a mut BitmapCache,
}

/// One `[[material]]` table named `name`: a `preset`, or a `type` with its parameters;
/// bitmap files relative to `base`, decoded once through `cache`.
fn parse_material(
    t: &mut Table<'_>,
    name: &str,
    base: &Path,
    cache: &mut BitmapCache,
) -> Result<Material, SceneError> {
    let kind = t.str("type")?;
    let preset = t.str("preset")?;
    let emission = t.vec3_or("emission", Vec3::ZERO)?;
    let ambient = t.vec3_or("ambient", Vec3::ZERO)?;
    let two_sided = t.bool("two_sided")?.unwrap_or(true);
    let mut textures = Textures {
        bound: Vec::new(),
        base,
        cache,
    };
    let bsdf = match (kind, preset) {
        (Some(_), Some(_)) => return Err(t.err("preset", "give either `type` or `preset`")),
        (None, Some(p)) => presets::preset(p).ok_or_else(|| {
            t.err(
                "preset",
                format!(
                    "unknown preset `{p}` (known: {})",
                    presets::PRESETS.join(", ")
                ),
            )
        })?,
        (None, None) => return Err(t.err("type", "missing (or give `preset`)")),
        (Some(k), None) => parse_bsdf(t, k, &mut textures)?,
    };
    if emission.min_element() < 0.0 {
        return Err(t.err("emission", "must not be negative"));
    }
    let mut m = Material {
        name: name.to_string(),
        bsdf,
        emission,
        ambient,
        two_sided,
        textures: Vec::new(),
    };
    for (key, slot, tex) in textures.bound {
        m.bind_texture(slot, tex).map_err(|e| t.err(key, e))?;
    }
    Ok(m)
}

/// The material types `parse_bsdf` knows.
const MATERIAL_TYPES: &str = "lambert, phong, fresnel, torrance-sparrow, oren-nayar, mirror, \
                              emissive, conductor, dielectric, thindielectric, plastic, null, mask";

/// The BSDF of a material table of type `kind`; textured colours are added to `textures`
/// with their key.
fn parse_bsdf(
    t: &mut Table<'_>,
    kind: &str,
    textures: &mut Textures<'_>,
) -> Result<Bsdf, SceneError> {
    use Slot::{DiffuseReflectance as Diffuse, SpecularReflectance as Specular};
    let bsdf = match kind {
        "lambert" | "diffuse" => Bsdf::Lambert {
            albedo: colour(t, "color", Vec3::splat(0.8), Diffuse, textures)?,
        },
        "phong" => {
            let kd = colour(t, "diffuse", Vec3::new(0.5, 0.2, 0.7), Diffuse, textures)?;
            let ks = colour(t, "specular", Vec3::ONE, Specular, textures)?;
            let shininess = t.f32_or("shininess", 64.0)?;
            let transparency = t.f32_or("transparency", 0.0)?;
            // Checked before the constructor normalises and clamps.
            let raw = Bsdf::Phong {
                kd,
                ks,
                shininess,
                transparency,
            };
            if let Some(e) = raw.validate() {
                return Err(t.err("type", e));
            }
            Bsdf::phong(kd, ks, shininess, transparency)
        }
        "fresnel" | "dielectric" | "glass" => {
            let eta = match t.f32("ior")? {
                Some(eta) => {
                    if t.table.contains_key("int_ior") || t.table.contains_key("ext_ior") {
                        return Err(t.err("ior", "give either `ior` or `int_ior`/`ext_ior`"));
                    }
                    eta
                }
                None if t.table.contains_key("int_ior") || t.table.contains_key("ext_ior") => {
                    relative_ior(t, "bk7")?
                }
                None => 1.4,
            };
            let r = colour(t, "specular_reflectance", Vec3::ONE, Specular, textures)?;
            let tr = colour(
                t,
                "specular_transmittance",
                Vec3::ONE,
                Slot::SpecularTransmittance,
                textures,
            )?;
            Bsdf::dielectric(eta, r, tr)
        }
        "thindielectric" => Bsdf::ThinDielectric {
            eta: relative_ior(t, "bk7")?,
            reflectance: colour(t, "specular_reflectance", Vec3::ONE, Specular, textures)?,
            transmittance: colour(
                t,
                "specular_transmittance",
                Vec3::ONE,
                Slot::SpecularTransmittance,
                textures,
            )?,
        },
        "plastic" => {
            let eta = relative_ior(t, "polypropylene")?;
            let d = colour(
                t,
                "diffuse_reflectance",
                Vec3::splat(0.5),
                Diffuse,
                textures,
            )?;
            let sp = colour(t, "specular_reflectance", Vec3::ONE, Specular, textures)?;
            let nonlinear = t.bool("nonlinear")?.unwrap_or(false);
            Bsdf::plastic(d, sp, eta, nonlinear)
        }
        "conductor" => {
            if t.table.contains_key("exponent") {
                return Err(t.err(
                    "exponent",
                    "`conductor` is Mitsuba's smooth conductor; the thesis's rough one is \
                     `torrance-sparrow`",
                ));
            }
            let named = t.str("material")?;
            let eta = t.vec3("eta")?;
            let k = t.vec3("k")?;
            let (eta, k) = match (named, eta, k) {
                (Some(_), Some(_), _) | (Some(_), _, Some(_)) => {
                    return Err(t.err("material", "give either `material` or `eta`/`k`"))
                }
                (Some(n), None, None) => named::conductor(n).ok_or_else(|| {
                    t.err(
                        "material",
                        format!(
                            "unknown conductor `{n}` (known: {})",
                            named::conductor_names()
                        ),
                    )
                })?,
                // Mitsuba's defaults without a material: eta 0, k 1 (a perfect mirror).
                (None, eta, k) => (eta.unwrap_or(Vec3::ZERO), k.unwrap_or(Vec3::ONE)),
            };
            Bsdf::SmoothConductor {
                specular: colour(t, "specular_reflectance", Vec3::ONE, Specular, textures)?,
                eta,
                k,
            }
        }
        "null" => Bsdf::Null,
        "mask" => {
            let opacity = colour(t, "opacity", Vec3::splat(0.5), Slot::Opacity, textures)?.x;
            let Some(mut sub) = t.sub("nested")? else {
                return Err(t.err("nested", "missing: the BSDF met with probability `opacity`"));
            };
            let Some(k) = sub.str("type")? else {
                return Err(sub.err("type", "missing"));
            };
            if k == "mask" {
                return Err(sub.err("type", "a mask inside a mask is not supported"));
            }
            let nested = parse_bsdf(&mut sub, k, textures)?;
            sub.finish()?;
            Bsdf::Mask {
                opacity,
                nested: Box::new(nested),
            }
        }
        "torrance-sparrow" => Bsdf::Conductor {
            specular: colour(t, "specular", Vec3::splat(0.8), Specular, textures)?,
            eta: t.vec3_or("eta", Vec3::new(0.16, 0.4, 1.6))?,
            k: t.vec3_or("k", Vec3::new(4.4, 2.5, 1.9))?,
            exponent: t.f32_or("exponent", 500.0)?,
        },
        "oren-nayar" => Bsdf::OrenNayar {
            albedo: colour(t, "color", Vec3::new(0.8, 0.4, 0.4), Diffuse, textures)?,
            sigma: t.f32_or("sigma", 80.0)?.to_radians(),
        },
        "mirror" => Bsdf::Mirror {
            reflectance: colour(t, "reflectance", Vec3::ONE, Specular, textures)?,
        },
        "emissive" => Bsdf::Lambert {
            albedo: t.vec3_or("color", Vec3::ZERO)?,
        },
        other => match rough::parse(t, other)? {
            Some(b) => b,
            None => {
                return Err(t.err(
                    "type",
                    format!(
                        "unknown material type `{other}` (known: {MATERIAL_TYPES}, {})",
                        rough::TYPES
                    ),
                ))
            }
        },
    };
    if let Some(e) = bsdf.validate() {
        return Err(t.err("type", e));
    }
    Ok(bsdf)
}

/// `int_ior / ext_ior` of a table, each a number or one of Mitsuba's names
/// ([`named::DIELECTRICS`]); `int_ior` defaults to `int_default`, `ext_ior` to `air`.
fn relative_ior(t: &mut Table<'_>, int_default: &str) -> Result<f32, SceneError> {
    let mut side = |k: &'static str, d: &str| -> Result<f32, SceneError> {
        let v = match t.get(k) {
            None => d.to_string(),
            Some(Value::String(s)) => s.clone(),
            Some(Value::Float(f)) => f.to_string(),
            Some(Value::Integer(i)) => i.to_string(),
            Some(_) => return Err(t.err(k, "expected a number or an IOR name")),
        };
        named::parse_ior(&v).map_err(|e| t.err(k, e))
    };
    let int = side("int_ior", int_default)?;
    let ext = side("ext_ior", "air")?;
    Ok(int / ext)
}

/// A colour key: a number, `[r, g, b]`, or a texture table (`{ type = "checkerboard", ... }`),
/// whose binding to `slot` is added to `textures` (the constant returned is then its mean).
fn colour(
    t: &mut Table<'_>,
    k: &'static str,
    d: Vec3,
    slot: Slot,
    textures: &mut Textures<'_>,
) -> Result<Vec3, SceneError> {
    if !matches!(t.table.get(k), Some(Value::Table(_))) {
        return t.vec3_or(k, d);
    }
    let Some(mut sub) = t.sub(k)? else {
        return Ok(d);
    };
    let tex = parse_texture(&mut sub, textures)?;
    sub.finish()?;
    let mean = tex.mean();
    textures.bound.push((k, slot, std::sync::Arc::new(tex)));
    Ok(Vec3::splat(mean))
}

/// A texture's `to_uv` table (`{ scale = [su, sv], offset = [ou, ov] }`: uv' = uv * scale +
/// offset); the identity when absent.
fn parse_to_uv(t: &mut Table<'_>) -> Result<glam::Affine2, SceneError> {
    let mut to_uv = glam::Affine2::IDENTITY;
    if let Some(mut m) = t.sub("to_uv")? {
        let pair = |m: &mut Table<'_>, k: &'static str, d: f32| -> Result<glam::Vec2, SceneError> {
            match m.get(k) {
                None => Ok(glam::Vec2::splat(d)),
                Some(Value::Array(a)) if a.len() == 2 => {
                    let f = |v: &Value| match v {
                        Value::Float(f) if f.is_finite() => Some(*f as f32),
                        Value::Integer(i) => Some(*i as f32),
                        _ => None,
                    };
                    match (f(&a[0]), f(&a[1])) {
                        (Some(x), Some(y)) => Ok(glam::Vec2::new(x, y)),
                        _ => Err(m.err(k, "expected two finite numbers")),
                    }
                }
                Some(_) => Err(m.err(k, "expected [u, v]")),
            }
        };
        let scale = pair(&mut m, "scale", 1.0)?;
        let offset = pair(&mut m, "offset", 0.0)?;
        m.finish()?;
        to_uv = glam::Affine2::from_scale_angle_translation(scale, 0.0, offset);
    }
    Ok(to_uv)
}

/// A bitmap texture table: `texture` (the file, relative to the scene file), `filter`
/// (`bilinear` / `nearest`), `wrap` (`repeat` / `mirror` / `clamp`), `raw` (false: 8- and
/// 16-bit images are sRGB) and `to_uv`.
fn parse_bitmap(t: &mut Table<'_>, textures: &mut Textures<'_>) -> Result<Texture, SceneError> {
    let file = t.str("texture")?.unwrap_or_default().to_string();
    let filter = t.str("filter")?.unwrap_or("bilinear");
    let filter = Filter::from_name(filter).ok_or_else(|| {
        t.err(
            "filter",
            format!("`{filter}`: expected bilinear or nearest"),
        )
    })?;
    let wrap = t.str("wrap")?.unwrap_or("repeat");
    let wrap = Wrap::from_name(wrap).ok_or_else(|| {
        t.err(
            "wrap",
            format!("`{wrap}`: expected repeat, mirror or clamp"),
        )
    })?;
    let raw = t.bool("raw")?.unwrap_or(false);
    let to_uv = parse_to_uv(t)?;
    let path = resolve(textures.base, &file);
    let image = textures
        .cache
        .load(&path, raw)
        .map_err(|e| t.err("texture", e))?;
    let tex = Texture::Bitmap(Bitmap {
        image,
        filter,
        wrap,
        to_uv,
    });
    if let Some(e) = tex.validate() {
        return Err(t.err("to_uv", e));
    }
    Ok(tex)
}

/// A texture table: a bitmap (`texture = "file.png"`, see [`parse_bitmap`]), or
/// `type = "checkerboard"` with `color0` (0.4), `color1` (0.2) and `to_uv`.
fn parse_texture(t: &mut Table<'_>, textures: &mut Textures<'_>) -> Result<Texture, SceneError> {
    if t.table.contains_key("texture") {
        if t.table.contains_key("type") {
            return Err(t.err("type", "give either `texture = \"file\"` or `type`"));
        }
        return parse_bitmap(t, textures);
    }
    match t.str("type")? {
        Some("checkerboard") => {
            let c0 = t.vec3_or("color0", Vec3::splat(0.4))?;
            let c1 = t.vec3_or("color1", Vec3::splat(0.2))?;
            let to_uv = parse_to_uv(t)?;
            let tex = Texture::Checkerboard {
                color0: std::sync::Arc::new(Texture::Constant(c0)),
                color1: std::sync::Arc::new(Texture::Constant(c1)),
                to_uv,
            };
            if let Some(e) = tex.validate() {
                return Err(t.err("type", e));
            }
            Ok(tex)
        }
        Some(other) => Err(t.err(
            "type",
            format!("unknown texture type `{other}` (known: checkerboard)"),
        )),
        None => Err(t.err(
            "type",
            "missing (known: checkerboard; a bitmap is `texture = \"file\"`)",
        )),
    }
}

/// The index of the scene material `name`, or of a new material made from the preset `name`.
fn find_material(scene: &mut Scene, names: &[String], name: &str) -> Option<u32> {
    if let Some(i) = names.iter().position(|x| x == name) {
        return Some(i as u32);
    }
    presets::preset(name).map(|b| {
        scene.add_material(Material {
            name: name.to_string(),
            bsdf: b,
            emission: Vec3::ZERO,
            ambient: Vec3::ZERO,
            two_sided: true,
            textures: Vec::new(),
        })
    })
}

/// Rotation from Euler angles in degrees (applied x, then y, then z).
fn rotation(deg: Vec3) -> Mat3 {
    let r = deg * (std::f32::consts::PI / 180.0);
    Mat3::from_rotation_z(r.z) * Mat3::from_rotation_y(r.y) * Mat3::from_rotation_x(r.x)
}

/// Applies the mesh table's `fit`, `scale`, `rotate` and `translate` to its meshes.
fn transform_meshes(meshes: &mut [MeshData], t: &mut Table<'_>) -> Result<(), SceneError> {
    // `fit`: centre the bounding box at the origin and scale its largest side to `fit`.
    if let Some(fit) = t.f32("fit")? {
        if fit <= 0.0 {
            return Err(t.err("fit", "must be positive"));
        }
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for mesh in meshes.iter() {
            for p in mesh
                .positions
                .iter()
                .map(|p| Vec3::from(*p))
                .filter(|p| p.is_finite())
            {
                lo = lo.min(p);
                hi = hi.max(p);
            }
        }
        let size = (hi - lo).max_element();
        if size.is_finite() && size > 0.0 {
            let c = (lo + hi) * 0.5;
            let s = fit / size;
            for mesh in meshes.iter_mut() {
                for p in &mut mesh.positions {
                    *p = ((Vec3::from(*p) - c) * s).to_array();
                }
            }
        }
    }
    let scale = t.vec3_or("scale", Vec3::ONE)?;
    if scale.min_element() <= 0.0 {
        return Err(t.err("scale", "must be positive"));
    }
    let rot = rotation(t.vec3_or("rotate", Vec3::ZERO)?);
    let translate = t.vec3_or("translate", Vec3::ZERO)?;
    let m = rot * Mat3::from_diagonal(scale);
    let n = m.inverse().transpose();
    for mesh in meshes.iter_mut() {
        for p in &mut mesh.positions {
            *p = (m * Vec3::from(*p) + translate).to_array();
        }
        if let Some(normals) = &mut mesh.normals {
            for v in normals {
                *v = (n * Vec3::from(*v)).normalize_or_zero().to_array();
            }
        }
    }
    Ok(())
}

/// `file` relative to the scene file's directory `base`, unless it is absolute.
fn resolve(base: &Path, file: &str) -> PathBuf {
    let p = Path::new(file);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base.join(p)
    }
}

/// Loads a TOML scene file.
pub fn load(path: &Path) -> Result<Scene, SceneError> {
    let bad = |e: &dyn std::fmt::Display| SceneError::Invalid(format!("{}: {e}", path.display()));
    let bytes = super::input::read_regular(path).map_err(|e| bad(&e))?;
    let text = String::from_utf8(bytes).map_err(|_| bad(&"not UTF-8 text"))?;
    parse(&text, path)
}

/// Parses the text of a TOML scene file; `path` names it in errors and anchors relative paths.
pub fn parse(text: &str, path: &Path) -> Result<Scene, SceneError> {
    let shown = path.display().to_string();
    let value = parse_toml(text, &shown)?;
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("scene")
        .to_string();
    let mut root = Table::new(&shown, String::new(), &value);
    let mut scene = Scene::empty(&name);
    let base = path.parent().unwrap_or(Path::new("."));

    if let Some(mut r) = root.sub("render")? {
        parse_render(&mut r, &mut scene)?;
        r.finish()?;
    }
    let framed = match root.sub("camera")? {
        Some(mut c) => {
            scene.camera = parse_camera(&mut c)?;
            c.finish()?;
            true
        }
        None => false,
    };
    if let Some(mut b) = root.sub("background")? {
        scene.background = b.vec3_or("color", Vec3::ZERO)?.max(Vec3::ZERO);
        b.finish()?;
    }
    if let Some(mut e) = root.sub("environment")? {
        parse_environment(&mut e, base, &mut scene)?;
        e.finish()?;
    }

    // Materials: named tables, referenced by meshes (a mesh may also name a preset directly).
    let mut names: Vec<String> = Vec::new();
    let mut bitmaps = BitmapCache::new();
    for mut m in root.array_of_tables("material")? {
        let name = m
            .str("name")?
            .ok_or_else(|| m.err("name", "missing"))?
            .to_string();
        if names.contains(&name) {
            return Err(m.err("name", format!("material `{name}` defined twice")));
        }
        let mat = parse_material(&mut m, &name, base, &mut bitmaps)?;
        m.finish()?;
        scene.add_material(mat);
        names.push(name);
    }
    let materials = Materials {
        default: scene.add_material(Material::default_grey()),
        names,
    };
    for m in root.array_of_tables("mesh")? {
        parse_mesh(m, base, &materials, &mut scene)?;
    }
    for mut l in root.array_of_tables("light")? {
        let light = parse_light(&mut l)?;
        l.finish()?;
        scene.lights.push(light);
    }
    if let Some(h) = root.bool("headlight")? {
        scene.headlight = h;
    }
    if let Some(mut e) = root.sub("effects")? {
        scene.effect_overrides = parse_effects(&mut e)?;
        e.finish()?;
    }
    root.finish()?;

    if scene.triangles.is_empty() && !framed {
        // A background-only scene is fine, but there is nothing to frame automatically.
        return Err(SceneError::Invalid(format!(
            "{shown}: the scene has no triangles; give a [camera] for a background-only scene"
        )));
    }
    if !framed {
        frame_automatically(&mut scene);
    }
    scene.finish_lights();
    Ok(scene)
}

/// The TOML document, or an error naming the file and the line.
fn parse_toml(text: &str, shown: &str) -> Result<toml::Table, SceneError> {
    text.parse().map_err(|e: toml::de::Error| {
        let msg = e.message().to_string();
        let line = e.span().map(|s| {
            let end = (0..=s.start.min(text.len()))
                .rev()
                .find(|&i| text.is_char_boundary(i))
                .unwrap_or(0);
            text[..end].lines().count().max(1)
        });
        match line {
            Some(l) => SceneError::Invalid(format!("{shown}: line {l}: {msg}")),
            None => SceneError::Invalid(format!("{shown}: {msg}")),
        }
    })
}

/// `[render]`: resolution, frames, depth, integrator and the chain parameters of `set`.
fn parse_render(r: &mut Table<'_>, scene: &mut Scene) -> Result<(), SceneError> {
    if let Some(v) = r.get("resolution") {
        let res = v
            .as_array()
            .filter(|a| a.len() == 2)
            .and_then(|a| Some((a[0].as_integer()?, a[1].as_integer()?)))
            .filter(|(w, h)| (1..=32768).contains(w) && (1..=32768).contains(h))
            .ok_or_else(|| r.err("resolution", "expected [width, height], each 1..=32768"))?;
        scene.resolution = (res.0 as u32, res.1 as u32);
    }
    // Out-of-range values are errors, as `--set engine.max_depth` and `--frames` are, not
    // clamped: a render of zero frames or a depth the engine cannot take is a mistake.
    if let Some(f) = r.u32_in("frames", 1..=u32::MAX)? {
        scene.frames = f;
    }
    if let Some(d) = r.u32_in("max_depth", 0..=super::MAX_DEPTH)? {
        scene.max_depth = d;
    }
    if let Some(name) = r.str("integrator")? {
        scene.integrator = super::Integrator::parse(name).ok_or_else(|| {
            r.err(
                "integrator",
                format!(
                    "unknown integrator `{name}` (known: {})",
                    super::Integrator::NAMES.join(", ")
                ),
            )
        })?;
    }
    match r.get("set") {
        None => {}
        Some(Value::Table(t)) => {
            for (k, v) in t {
                let text = match v {
                    Value::String(s) => s.clone(),
                    Value::Integer(i) => i.to_string(),
                    Value::Float(f) => f.to_string(),
                    Value::Boolean(b) => b.to_string(),
                    _ => {
                        return Err(SceneError::Invalid(format!(
                            "{}: `render.set.{k}`: expected a string, number or boolean",
                            r.file
                        )))
                    }
                };
                // Checked against the chain's schema like a --set on the command line.
                scene.render_set.push((k.clone(), text));
            }
        }
        Some(_) => return Err(r.err("set", "expected a table")),
    }
    Ok(())
}

/// `[camera]`: position and either `look_at` or `direction`, `up` and `fov`.
fn parse_camera(c: &mut Table<'_>) -> Result<CameraDesc, SceneError> {
    let position = c
        .vec3("position")?
        .ok_or_else(|| c.err("position", "missing"))?;
    let look_at = match (c.vec3("look_at")?, c.vec3("direction")?) {
        (Some(_), Some(_)) => {
            return Err(c.err("direction", "give either `look_at` or `direction`"))
        }
        (Some(l), None) => l,
        (None, Some(d)) => position + d,
        (None, None) => return Err(c.err("look_at", "missing (or give `direction`)")),
    };
    Ok(CameraDesc {
        position,
        look_at,
        up: c.vec3_or("up", Vec3::Y)?,
        fov_deg: c.f32_or("fov", 40.0)?,
        sensor: None,
    })
}

/// `[environment]`: the map `file` (relative to the scene file), `intensity` and `rotation`.
/// Texels that are not finite are set to 0 by the map and reported as a warning.
fn parse_environment(e: &mut Table<'_>, base: &Path, scene: &mut Scene) -> Result<(), SceneError> {
    let file = e.str("file")?.ok_or_else(|| e.err("file", "missing"))?;
    let intensity = e.f32_or("intensity", 1.0)?;
    let rot = e.f32_or("rotation", 0.0)?;
    if intensity < 0.0 {
        return Err(e.err("intensity", "must not be negative"));
    }
    let path = resolve(base, file);
    let map = EnvMap::load(&path, intensity, rot).map_err(|err| e.err("file", err))?;
    if map.non_finite_texels() > 0 {
        scene.warnings.push(format!(
            "{}: {} non-finite texels set to 0",
            path.display(),
            map.non_finite_texels()
        ));
    }
    scene.environment = Some(std::sync::Arc::new(map));
    Ok(())
}

/// The materials meshes can name: the `[[material]]` tables in order, then the default grey.
struct Materials {
    /// The scene material of a mesh that names none.
    default: u32,
    /// Names of the `[[material]]` tables; the i-th is scene material i.
    names: Vec<String>,
}

/// One `[[mesh]]`: a file or a built-in shape, its material(s), transform and normals, added
/// to `scene`.
fn parse_mesh(
    mut m: Table<'_>,
    base: &Path,
    materials: &Materials,
    scene: &mut Scene,
) -> Result<(), SceneError> {
    let file = m.file;
    let named = m.str("material")?;
    let material = match named {
        None => materials.default,
        Some(n) => find_material(scene, &materials.names, n)
            .ok_or_else(|| m.err("material", format!("no material or preset named `{n}`")))?,
    };
    let mut material_map: Vec<(String, String)> = Vec::new();
    if let Some(Value::Table(t)) = m.get("material_map") {
        for (k, v) in t {
            let v = v
                .as_str()
                .ok_or_else(|| m.err("material_map", "expected MTL name = \"material\""))?;
            material_map.push((k.clone(), v.to_string()));
        }
    } else if m.table.contains_key("material_map") {
        return Err(m.err("material_map", "expected a table"));
    }
    // (mesh, material) pairs.
    let mut parts: Vec<(MeshData, u32)> = match (m.str("file")?, m.str("shape")?) {
        (Some(_), Some(_)) => return Err(m.err("shape", "give either `file` or `shape`")),
        (None, None) => return Err(m.err("file", "missing (or give `shape`)")),
        (Some(f), None) if named.is_none() && f.to_ascii_lowercase().ends_with(".obj") => {
            obj_parts(&m, &resolve(base, f), &material_map, materials, scene)?
        }
        (Some(f), None) => vec![(
            super::read_mesh(&resolve(base, f)).map_err(|err| m.err("file", err))?,
            material,
        )],
        (None, Some(shape)) => vec![(builtin_shape(&mut m, shape)?, material)],
    };
    let from_file = m.table.contains_key("file");
    let located = match m.table.get("file").and_then(Value::as_str) {
        Some(f) => format!("{}: {f}", m.located("file")),
        None => m.located("shape"),
    };
    let mut meshes: Vec<MeshData> = parts.iter_mut().map(|(p, _)| std::mem::take(p)).collect();
    transform_meshes(&mut meshes, &mut m)?;
    // Scans come without normals: smooth them unless asked not to (after the transform,
    // which a non-uniform scale would otherwise break). `smooth = false` renders facets,
    // ignoring the file's normals too.
    let smooth = m.bool("smooth")?.unwrap_or(true);
    let crease = m.f32_or("crease_angle", super::mesh::DEFAULT_CREASE_DEG)?;
    if !(0.0..=180.0).contains(&crease) {
        return Err(m.err("crease_angle", "expected degrees in 0..=180"));
    }
    for mesh in &mut meshes {
        if !smooth {
            mesh.normals = None;
        } else if from_file {
            mesh.smooth_normals(crease);
        }
    }
    m.finish()?;
    let before = (scene.triangles.len(), scene.dropped_triangles);
    for (mesh, (_, mat)) in meshes.iter().zip(&parts) {
        scene
            .add_mesh_grouped(mesh, *mat)
            .map_err(|e| SceneError::Invalid(format!("{file}: {e}")))?;
    }
    if from_file && scene.triangles.len() == before.0 {
        // Not an error: the rest of the scene may still be worth rendering.
        let why = super::why_no_triangles(scene.dropped_triangles - before.1);
        scene
            .warnings
            .push(format!("{located}: adds no triangles ({why})"));
    }
    Ok(())
}

/// The parts of an OBJ file with their materials: the file's MTL materials, each replaced by
/// the scene material or preset `material_map` names for it.
fn obj_parts(
    m: &Table<'_>,
    path: &Path,
    material_map: &[(String, String)],
    materials: &Materials,
    scene: &mut Scene,
) -> Result<Vec<(MeshData, u32)>, SceneError> {
    let (meshes, mtl) = super::obj::read(path).map_err(|err| m.err("file", err))?;
    let mut ids: Vec<Option<u32>> = vec![None; mtl.len()];
    let mut out = Vec::new();
    for (mesh, id) in meshes {
        let mat = match id.filter(|&i| i < mtl.len()) {
            None => materials.default,
            Some(i) => match ids[i] {
                Some(m) => m,
                None => {
                    let mapped = material_map
                        .iter()
                        .find(|(k, _)| *k == mtl[i].name)
                        .map(|(_, v)| v.clone());
                    let id = match mapped {
                        Some(n) => find_material(scene, &materials.names, &n).ok_or_else(|| {
                            m.err("material_map", format!("no material or preset named `{n}`"))
                        })?,
                        None => scene.add_material(mtl[i].clone()),
                    };
                    ids[i] = Some(id);
                    id
                }
            },
        };
        out.push((mesh, mat));
    }
    Ok(out)
}

/// The built-in mesh `shape` of a `[[mesh]]` table (`level` for the Menger sponge).
fn builtin_shape(m: &mut Table<'_>, shape: &str) -> Result<MeshData, SceneError> {
    Ok(match shape {
        "menger" => {
            let level = m.u32("level")?.unwrap_or(3);
            if level > 5 {
                return Err(m.err("level", "at most 5 (level 6 has 64 million cubes)"));
            }
            builtin::menger(level)
        }
        "cube" => builtin::cuboid(Vec3::splat(-0.5), Vec3::splat(0.5), 0.0),
        "sphere" => builtin::icosphere(Vec3::ZERO, 1.0, 4, true),
        "quad" => {
            let mut q = builtin::quad([-0.5, 0.0, -0.5], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
            // Texture coordinates as Mitsuba's rectangle: u along +X, v along +Z.
            q.uvs = Some(vec![[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]]);
            q
        }
        other => {
            return Err(m.err(
                "shape",
                format!("unknown shape `{other}` (known: menger, cube, sphere, quad)"),
            ))
        }
    })
}

/// One `[[light]]`: a point or directional light.
fn parse_light(l: &mut Table<'_>) -> Result<Light, SceneError> {
    let kind = l.str("type")?.ok_or_else(|| l.err("type", "missing"))?;
    let light = match kind {
        "point" => Light::Point {
            position: l
                .vec3("position")?
                .ok_or_else(|| l.err("position", "missing"))?,
            intensity: l.vec3_or("intensity", Vec3::ONE)?,
        },
        "directional" => {
            let d = l
                .vec3("direction")?
                .ok_or_else(|| l.err("direction", "missing"))?;
            Light::Directional {
                direction: d
                    .try_normalize()
                    .ok_or_else(|| l.err("direction", "must not be zero"))?,
                irradiance: l.vec3_or("irradiance", Vec3::ONE)?,
            }
        }
        other => {
            return Err(l.err(
                "type",
                format!(
                    "unknown light type `{other}` (known: point, directional; area lights \
                     come from emissive materials)"
                ),
            ))
        }
    };
    if light.power_hint().min_element() < 0.0 {
        return Err(l.err("intensity", "must not be negative"));
    }
    Ok(light)
}

/// `[effects]`: per-effect overrides of the automatic effect set.
fn parse_effects(e: &mut Table<'_>) -> Result<EffectOverrides, SceneError> {
    let mut o = EffectOverrides::default();
    for (k, slot) in [
        ("shadows", &mut o.shadows),
        ("glossy", &mut o.glossy),
        ("mirror", &mut o.mirror),
        ("refraction", &mut o.refraction),
        ("environment", &mut o.environment),
        ("area_lights", &mut o.area_lights),
        ("indirect", &mut o.indirect),
    ] {
        *slot = e.bool(k)?;
    }
    Ok(o)
}

#[cfg(test)]
mod tests;
