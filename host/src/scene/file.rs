//! Provides the TOML scene format (`docs/scene-format.md`): camera, resolution, meshes with
//! transforms and materials, lights, environment or background, `effects` overrides and render
//! defaults. Every key is checked: an unknown key is an error naming the key and the file, like
//! pbrt's unused-parameter report.

use std::path::{Path, PathBuf};

use glam::{Mat3, Vec3};
use toml::Value;

use super::bsdf::{self, Bsdf};
use super::envmap::EnvMap;
use super::{
    builtin, frame_automatically, CameraDesc, EffectOverrides, Light, Material, MeshData, Scene,
    SceneError,
};

/// A TOML table whose keys are tracked, so unknown ones can be reported.
struct Table<'a> {
    file: &'a str,
    path: String,
    table: &'a toml::Table,
    used: Vec<&'static str>,
}

impl<'a> Table<'a> {
    fn new(file: &'a str, path: String, table: &'a toml::Table) -> Self {
        Table {
            file,
            path,
            table,
            used: Vec::new(),
        }
    }

    fn key(&self, k: &str) -> String {
        if self.path.is_empty() {
            k.to_string()
        } else {
            format!("{}.{k}", self.path)
        }
    }

    fn err(&self, k: &str, msg: impl std::fmt::Display) -> SceneError {
        SceneError::Invalid(format!("{}: `{}`: {msg}", self.file, self.key(k)))
    }

    fn get(&mut self, k: &'static str) -> Option<&'a Value> {
        self.used.push(k);
        self.table.get(k)
    }

    fn f32(&mut self, k: &'static str) -> Result<Option<f32>, SceneError> {
        match self.get(k) {
            None => Ok(None),
            Some(v) => {
                let f = match v {
                    Value::Float(f) => *f,
                    Value::Integer(i) => *i as f64,
                    _ => return Err(self.err(k, "expected a number")),
                };
                if !f.is_finite() || f.abs() > 1e30 {
                    return Err(self.err(k, "expected a finite number"));
                }
                Ok(Some(f as f32))
            }
        }
    }

    fn f32_or(&mut self, k: &'static str, d: f32) -> Result<f32, SceneError> {
        Ok(self.f32(k)?.unwrap_or(d))
    }

    fn u32(&mut self, k: &'static str) -> Result<Option<u32>, SceneError> {
        match self.get(k) {
            None => Ok(None),
            Some(Value::Integer(i)) if *i >= 0 && *i <= i64::from(u32::MAX) => Ok(Some(*i as u32)),
            Some(_) => Err(self.err(k, "expected a non-negative integer")),
        }
    }

    fn bool(&mut self, k: &'static str) -> Result<Option<bool>, SceneError> {
        match self.get(k) {
            None => Ok(None),
            Some(Value::Boolean(b)) => Ok(Some(*b)),
            Some(_) => Err(self.err(k, "expected true or false")),
        }
    }

    fn str(&mut self, k: &'static str) -> Result<Option<&'a str>, SceneError> {
        match self.get(k) {
            None => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.as_str())),
            Some(_) => Err(self.err(k, "expected a string")),
        }
    }

    /// A 3-vector; a single number is splatted (`color = 0.8`).
    fn vec3(&mut self, k: &'static str) -> Result<Option<Vec3>, SceneError> {
        let Some(v) = self.get(k) else {
            return Ok(None);
        };
        let num = |v: &Value| match v {
            Value::Float(f) if f.is_finite() && f.abs() <= 1e30 => Some(*f as f32),
            Value::Integer(i) => Some(*i as f32),
            _ => None,
        };
        match v {
            Value::Array(a) if a.len() == 3 => {
                let c: Option<Vec<f32>> = a.iter().map(num).collect();
                c.map(|c| Some(Vec3::new(c[0], c[1], c[2])))
                    .ok_or_else(|| self.err(k, "expected three finite numbers"))
            }
            other => num(other)
                .map(|f| Some(Vec3::splat(f)))
                .ok_or_else(|| self.err(k, "expected [x, y, z] or a number")),
        }
    }

    fn vec3_or(&mut self, k: &'static str, d: Vec3) -> Result<Vec3, SceneError> {
        Ok(self.vec3(k)?.unwrap_or(d))
    }

    fn sub(&mut self, k: &'static str) -> Result<Option<Table<'a>>, SceneError> {
        match self.get(k) {
            None => Ok(None),
            Some(Value::Table(t)) => Ok(Some(Table::new(self.file, self.key(k), t))),
            Some(_) => Err(self.err(k, "expected a table")),
        }
    }

    fn array_of_tables(&mut self, k: &'static str) -> Result<Vec<Table<'a>>, SceneError> {
        match self.get(k) {
            None => Ok(Vec::new()),
            Some(Value::Array(a)) => a
                .iter()
                .enumerate()
                .map(|(i, v)| match v {
                    Value::Table(t) => {
                        Ok(Table::new(self.file, format!("{}[{i}]", self.key(k)), t))
                    }
                    _ => Err(self.err(k, "expected an array of tables ([[...]])")),
                })
                .collect(),
            Some(_) => Err(self.err(k, "expected an array of tables ([[...]])")),
        }
    }

    /// Errors on the first key nobody read.
    fn finish(self) -> Result<(), SceneError> {
        let mut keys: Vec<&String> = self.table.keys().collect();
        keys.sort();
        for k in keys {
            if !self.used.contains(&k.as_str()) {
                let mut accepted = self.used.clone();
                accepted.sort();
                accepted.dedup();
                return Err(SceneError::Invalid(format!(
                    "{}: unknown key `{}` (accepted here: {})",
                    self.file,
                    self.key(k),
                    accepted.join(", ")
                )));
            }
        }
        Ok(())
    }
}

fn parse_material(t: &mut Table<'_>, name: &str) -> Result<Material, SceneError> {
    let kind = t.str("type")?;
    let preset = t.str("preset")?;
    let emission = t.vec3_or("emission", Vec3::ZERO)?;
    let ambient = t.vec3_or("ambient", Vec3::ZERO)?;
    let bsdf = match (kind, preset) {
        (Some(_), Some(_)) => return Err(t.err("preset", "give either `type` or `preset`")),
        (None, Some(p)) => bsdf::preset(p).ok_or_else(|| {
            t.err(
                "preset",
                format!("unknown preset `{p}` (known: {})", bsdf::PRESETS.join(", ")),
            )
        })?,
        (None, None) => return Err(t.err("type", "missing (or give `preset`)")),
        (Some(k), None) => match k {
            "lambert" | "diffuse" => Bsdf::Lambert {
                albedo: t.vec3_or("color", Vec3::splat(0.8))?,
            },
            "phong" => {
                let kd = t.vec3_or("diffuse", Vec3::new(0.5, 0.2, 0.7))?;
                let ks = t.vec3_or("specular", Vec3::ONE)?;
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
            "fresnel" | "dielectric" | "glass" => Bsdf::Dielectric {
                eta: t.f32_or("ior", 1.4)?,
            },
            "torrance-sparrow" | "conductor" => Bsdf::Conductor {
                specular: t.vec3_or("specular", Vec3::splat(0.8))?,
                eta: t.vec3_or("eta", Vec3::new(0.16, 0.4, 1.6))?,
                k: t.vec3_or("k", Vec3::new(4.4, 2.5, 1.9))?,
                exponent: t.f32_or("exponent", 500.0)?,
            },
            "oren-nayar" => Bsdf::OrenNayar {
                albedo: t.vec3_or("color", Vec3::new(0.8, 0.4, 0.4))?,
                sigma: t.f32_or("sigma", 80.0)?.to_radians(),
            },
            "mirror" => Bsdf::Mirror {
                reflectance: t.vec3_or("reflectance", Vec3::ONE)?,
            },
            "emissive" => Bsdf::Lambert {
                albedo: t.vec3_or("color", Vec3::ZERO)?,
            },
            other => {
                return Err(t.err(
                    "type",
                    format!(
                        "unknown material type `{other}` (known: lambert, phong, fresnel, \
                         torrance-sparrow, oren-nayar, mirror, emissive)"
                    ),
                ))
            }
        },
    };
    if let Some(e) = bsdf.validate() {
        return Err(t.err("type", e));
    }
    if emission.min_element() < 0.0 {
        return Err(t.err("emission", "must not be negative"));
    }
    Ok(Material {
        name: name.to_string(),
        bsdf,
        emission,
        ambient,
    })
}

/// The index of the scene material `name`, or of a new material made from the preset `name`.
fn find_material(scene: &mut Scene, names: &[String], name: &str) -> Option<u32> {
    if let Some(i) = names.iter().position(|x| x == name) {
        return Some(i as u32);
    }
    bsdf::preset(name).map(|b| {
        scene.add_material(Material {
            name: name.to_string(),
            bsdf: b,
            emission: Vec3::ZERO,
            ambient: Vec3::ZERO,
        })
    })
}

/// Rotation from Euler angles in degrees (applied x, then y, then z).
fn rotation(deg: Vec3) -> Mat3 {
    let r = deg * (std::f32::consts::PI / 180.0);
    Mat3::from_rotation_z(r.z) * Mat3::from_rotation_y(r.y) * Mat3::from_rotation_x(r.x)
}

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
    let text = std::fs::read_to_string(path)
        .map_err(|e| SceneError::Invalid(format!("{}: {e}", path.display())))?;
    parse(&text, path)
}

/// Parses the text of a TOML scene file; `path` names it in errors and anchors relative paths.
pub fn parse(text: &str, path: &Path) -> Result<Scene, SceneError> {
    let shown = path.display().to_string();
    let value: toml::Table = text.parse().map_err(|e: toml::de::Error| {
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
    })?;
    let base = path.parent().unwrap_or(Path::new("."));
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("scene")
        .to_string();
    let mut root = Table::new(&shown, String::new(), &value);
    let mut scene = Scene::empty(&name);

    if let Some(mut r) = root.sub("render")? {
        if let Some(v) = r.get("resolution") {
            let res = v
                .as_array()
                .filter(|a| a.len() == 2)
                .and_then(|a| Some((a[0].as_integer()?, a[1].as_integer()?)))
                .filter(|(w, h)| (1..=32768).contains(w) && (1..=32768).contains(h))
                .ok_or_else(|| r.err("resolution", "expected [width, height], each 1..=32768"))?;
            scene.resolution = (res.0 as u32, res.1 as u32);
        }
        if let Some(f) = r.u32("frames")? {
            scene.frames = f.max(1);
        }
        if let Some(d) = r.u32("max_depth")? {
            scene.max_depth = d.min(1000);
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
                                "{shown}: `render.set.{k}`: expected a string, number or boolean"
                            )))
                        }
                    };
                    // Checked against the chain's schema like a --set on the command line.
                    scene.render_set.push((k.clone(), text));
                }
            }
            Some(_) => return Err(r.err("set", "expected a table")),
        }
        r.finish()?;
    }

    let mut framed = false;
    if let Some(mut c) = root.sub("camera")? {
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
        scene.camera = CameraDesc {
            position,
            look_at,
            up: c.vec3_or("up", Vec3::Y)?,
            fov_deg: c.f32_or("fov", 40.0)?,
        };
        framed = true;
        c.finish()?;
    }

    if let Some(mut b) = root.sub("background")? {
        scene.background = b.vec3_or("color", Vec3::ZERO)?.max(Vec3::ZERO);
        b.finish()?;
    }
    if let Some(mut e) = root.sub("environment")? {
        let file = e.str("file")?.ok_or_else(|| e.err("file", "missing"))?;
        let intensity = e.f32_or("intensity", 1.0)?;
        let rot = e.f32_or("rotation", 0.0)?;
        if intensity < 0.0 {
            return Err(e.err("intensity", "must not be negative"));
        }
        let env =
            EnvMap::load(&resolve(base, file), intensity, rot).map_err(|err| e.err("file", err))?;
        scene.environment = Some(std::sync::Arc::new(env));
        e.finish()?;
    }

    // Materials: named tables, referenced by meshes (a mesh may also name a preset directly).
    let mut names: Vec<String> = Vec::new();
    for mut m in root.array_of_tables("material")? {
        let name = m
            .str("name")?
            .ok_or_else(|| m.err("name", "missing"))?
            .to_string();
        if names.contains(&name) {
            return Err(m.err("name", format!("material `{name}` defined twice")));
        }
        let mat = parse_material(&mut m, &name)?;
        m.finish()?;
        scene.add_material(mat);
        names.push(name);
    }
    let default_material = scene.add_material(Material::default_grey());

    for mut m in root.array_of_tables("mesh")? {
        let named = m.str("material")?;
        let material = match named {
            None => default_material,
            Some(n) => find_material(&mut scene, &names, n)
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
                // An OBJ keeps its MTL materials, optionally replaced through `material_map`.
                let (meshes, mtl) =
                    super::obj::read(&resolve(base, f)).map_err(|err| m.err("file", err))?;
                let mut ids: Vec<Option<u32>> = vec![None; mtl.len()];
                let mut out = Vec::new();
                for (mesh, id) in meshes {
                    let mat = match id.filter(|&i| i < mtl.len()) {
                        None => default_material,
                        Some(i) => match ids[i] {
                            Some(m) => m,
                            None => {
                                let mapped = material_map
                                    .iter()
                                    .find(|(k, _)| *k == mtl[i].name)
                                    .map(|(_, v)| v.clone());
                                let id = match mapped {
                                    Some(n) => {
                                        find_material(&mut scene, &names, &n).ok_or_else(|| {
                                            m.err(
                                                "material_map",
                                                format!("no material or preset named `{n}`"),
                                            )
                                        })?
                                    }
                                    None => scene.add_material(mtl[i].clone()),
                                };
                                ids[i] = Some(id);
                                id
                            }
                        },
                    };
                    out.push((mesh, mat));
                }
                out
            }
            (Some(f), None) => vec![(
                super::read_mesh(&resolve(base, f)).map_err(|err| m.err("file", err))?,
                material,
            )],
            (None, Some(shape)) => {
                let mesh = match shape {
                    "menger" => {
                        let level = m.u32("level")?.unwrap_or(3);
                        if level > 5 {
                            return Err(m.err("level", "at most 5 (level 6 has 64 million cubes)"));
                        }
                        builtin::menger(level)
                    }
                    "cube" => builtin::cuboid(Vec3::splat(-0.5), Vec3::splat(0.5), 0.0),
                    "sphere" => builtin::icosphere(Vec3::ZERO, 1.0, 4, true),
                    "quad" => builtin::quad([-0.5, 0.0, -0.5], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
                    other => {
                        return Err(m.err(
                            "shape",
                            format!("unknown shape `{other}` (known: menger, cube, sphere, quad)"),
                        ))
                    }
                };
                vec![(mesh, material)]
            }
        };
        let from_file = m.table.contains_key("file");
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
        for (mesh, (_, mat)) in meshes.iter().zip(&parts) {
            scene
                .add_mesh_grouped(mesh, *mat)
                .map_err(|e| SceneError::Invalid(format!("{shown}: {e}")))?;
        }
    }

    for mut l in root.array_of_tables("light")? {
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
        l.finish()?;
        scene.lights.push(light);
    }
    if let Some(h) = root.bool("headlight")? {
        scene.headlight = h;
    }
    if let Some(mut e) = root.sub("effects")? {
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
        scene.effect_overrides = o;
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

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let p = dir.join(name);
        std::fs::write(&p, text).unwrap();
        p
    }

    fn error_of(text: &str) -> String {
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), "s.toml", text);
        match load(&p) {
            Ok(_) => panic!("accepted: {text}"),
            Err(e) => {
                let e = e.to_string();
                assert!(e.contains("s.toml"), "error does not name the file: {e}");
                assert_eq!(e.lines().count(), 1, "{e}");
                e
            }
        }
    }

    const CUBE: &str = "[[mesh]]\nshape = \"cube\"\n";

    #[test]
    fn unknown_keys_are_errors_naming_key_and_file() {
        let e = error_of(&format!("colour = 1\n{CUBE}"));
        assert!(e.contains("`colour`"), "{e}");
        let e = error_of("[[mesh]]\nshape = \"cube\"\ncolour = 1\n");
        assert!(
            e.contains("`mesh[0].colour`") && e.contains("accepted here"),
            "{e}"
        );
        let e = error_of(&format!(
            "{CUBE}[camera]\nposition = [0, 0, 5]\nlook_at = [0, 0, 0]\nfov_y = 3\n"
        ));
        assert!(e.contains("`camera.fov_y`"), "{e}");
        let e = error_of(&format!("{CUBE}[effects]\nshadow = false\n"));
        assert!(e.contains("`effects.shadow`"), "{e}");
    }

    #[test]
    fn bad_values_are_errors_naming_the_key() {
        for (text, key) in [
            (
                format!("{CUBE}[[material]]\nname = \"m\"\ntype = \"velvet\"\n"),
                "material[0].type",
            ),
            (
                format!("{CUBE}[[light]]\ntype = \"spot\"\n"),
                "light[0].type",
            ),
            (
                format!("{CUBE}[[light]]\ntype = \"point\"\n"),
                "light[0].position",
            ),
            (
                format!("{CUBE}[render]\nresolution = [0, 10]\n"),
                "render.resolution",
            ),
            (
                format!("{CUBE}[render]\nresolution = [1000000, 1000000]\n"),
                "render.resolution",
            ),
            (
                "[[mesh]]\nshape = \"cube\"\nmaterial = \"nope\"\n".into(),
                "mesh[0].material",
            ),
            (
                "[[mesh]]\nshape = \"menger\"\nlevel = 9\n".into(),
                "mesh[0].level",
            ),
            (
                "[[mesh]]\nshape = \"cube\"\nscale = -1\n".into(),
                "mesh[0].scale",
            ),
            (
                format!("{CUBE}[[material]]\nname = \"g\"\ntype = \"fresnel\"\nior = -2\n"),
                "material[0]",
            ),
            (
                format!("{CUBE}[[material]]\nname = \"p\"\ntype = \"phong\"\ntransparency = 2\n"),
                "material[0]",
            ),
            (
                format!("{CUBE}[environment]\nfile = \"missing.exr\"\n"),
                "missing.exr",
            ),
            ("[[mesh]]\nfile = \"missing.ply\"\n".into(), "missing.ply"),
        ] {
            let e = error_of(&text);
            assert!(e.contains(key), "`{key}` not in: {e}");
        }
        let e = error_of("[[mesh]\nshape = 1");
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn materials_transforms_and_lights_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "s.toml",
            r#"
headlight = false
[render]
resolution = [64, 32]
frames = 7
max_depth = 2
set = { "raygen.jitter" = false }
[camera]
position = [0, 0, 5]
direction = [0, 0, -1]
fov = 30
[[material]]
name = "p"
type = "phong"
diffuse = [0.5, 0.2, 0.7]
[[material]]
name = "lamp"
type = "emissive"
emission = [2, 2, 2]
[[mesh]]
shape = "cube"
material = "p"
translate = [1, 2, 3]
scale = 2
[[mesh]]
shape = "quad"
material = "lamp"
translate = [0, 3, 0]
[[mesh]]
shape = "sphere"
material = "gold"
[[light]]
type = "directional"
direction = [0, -1, 0]
irradiance = 3
[effects]
refraction = false
"#,
        );
        let s = load(&p).unwrap();
        assert_eq!(s.resolution, (64, 32));
        assert_eq!(s.frames, 7);
        assert_eq!(s.max_depth, 2);
        assert!(!s.headlight);
        assert_eq!(
            s.render_set,
            vec![("raygen.jitter".to_string(), "false".to_string())]
        );
        assert_eq!(s.effect_overrides.refraction, Some(false));
        assert_eq!(s.camera.fov_deg, 30.0);
        // The cube was scaled by 2 and moved to (1, 2, 3).
        let (lo, hi) = {
            let cube: Vec<_> = s.triangles.iter().take(12).flatten().copied().collect();
            (
                cube.iter().fold(Vec3::splat(f32::MAX), |a, b| a.min(*b)),
                cube.iter().fold(Vec3::splat(f32::MIN), |a, b| a.max(*b)),
            )
        };
        assert!((lo - Vec3::new(0.0, 1.0, 2.0)).length() < 1e-5, "{lo}");
        assert!((hi - Vec3::new(2.0, 3.0, 4.0)).length() < 1e-5, "{hi}");
        // One directional light and one area light (the emissive quad).
        assert!(matches!(s.lights[0], Light::Directional { .. }));
        assert!(matches!(&s.lights[1], Light::Area { triangles, .. } if triangles.len() == 2));
        assert_eq!(s.lights.len(), 2);
        assert!(s
            .materials
            .iter()
            .any(|m| m.name == "gold" && m.bsdf.is_glossy()));
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// Random byte mutations and truncations of real scene files: an error or a valid
        /// scene, never a panic.
        #[test]
        fn mutated_scene_files_never_panic(
            which in 0usize..3,
            edits in proptest::collection::vec((0usize..4096, proptest::prelude::any::<u8>()), 0..8),
            cut in 0usize..4096,
        ) {
            let names = ["bunny-shadow.toml", "cornell.toml", "menger.toml"];
            let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes").join(names[which]);
            let mut bytes = std::fs::read(&path).unwrap();
            for (at, b) in edits {
                if !bytes.is_empty() {
                    let i = at % bytes.len();
                    bytes[i] = b;
                }
            }
            bytes.truncate(cut.max(1));
            let text = String::from_utf8_lossy(&bytes);
            let _ = parse(&text, &path);
        }
    }

    #[test]
    fn every_shipped_scene_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let p = entry.unwrap().path();
            if p.extension().is_some_and(|e| e == "toml") {
                let s = load(&p).unwrap_or_else(|e| panic!("{e}"));
                assert!(!s.triangles.is_empty());
                assert!(
                    s.camera.info(s.resolution.0, s.resolution.1).is_ok(),
                    "{}",
                    p.display()
                );
                n += 1;
            }
        }
        assert_eq!(n, 10, "the thesis test set has ten scenes");
    }

    /// The thesis's scenes are ray traced as RenderGin was; the others are path traced. Each
    /// scan is smooth-shaded (it has a normal per triangle corner).
    #[test]
    fn thesis_scenes_are_ray_traced_and_smooth() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes");
        for (name, integrator) in [
            ("dragon-white", super::super::Integrator::Whitted),
            ("dragon-env", super::super::Integrator::Whitted),
            ("dragon-phong-env", super::super::Integrator::Whitted),
            ("armadillo-gold-env", super::super::Integrator::Whitted),
            ("armadillo-phong-white", super::super::Integrator::Whitted),
            ("bunny-diffuse-env", super::super::Integrator::Whitted),
            ("bunny-shadow", super::super::Integrator::Whitted),
            ("cornell", super::super::Integrator::Path),
            ("materials", super::super::Integrator::Path),
            ("menger", super::super::Integrator::Path),
        ] {
            let p = dir.join(format!("{name}.toml"));
            let text = std::fs::read_to_string(&p).unwrap();
            let s = parse(&text, &p).unwrap();
            assert_eq!(s.integrator, integrator, "{name}");
            if integrator == super::super::Integrator::Whitted {
                assert!(
                    text.contains("Abb."),
                    "{name} names the thesis figure it stands for"
                );
                assert_eq!(
                    s.normals.len(),
                    s.triangles.len(),
                    "{name} is smooth-shaded"
                );
            }
        }
    }

    #[test]
    fn integrator_smooth_and_crease_keys_are_checked() {
        let dir = tempfile::tempdir().unwrap();
        let mesh = write(
            dir.path(),
            "ico.off",
            "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n",
        );
        let scene = |extra: &str, mesh_extra: &str| {
            format!(
                "[render]\n{extra}\n[[mesh]]\nfile = \"{}\"\n{mesh_extra}\n",
                mesh.display()
            )
        };
        let load_text = |t: String| parse(&t, &dir.path().join("s.toml"));
        let s = load_text(scene("integrator = \"whitted\"", "")).unwrap();
        assert_eq!(s.integrator, super::super::Integrator::Whitted);
        // A tetrahedron's edges (109.5 degrees between face normals) stay sharp at the default
        // 60 degrees and are smoothed at 180.
        assert_eq!(s.normals.len(), 4);
        let flat = |s: &Scene| {
            s.normals.iter().zip(&s.triangles).all(|(n, t)| {
                n.iter()
                    .all(|v| (*v - super::super::face_normal(t)).length() < 1e-5)
            })
        };
        assert!(flat(&s), "sharp at the default crease angle");
        let s = load_text(scene("", "crease_angle = 180")).unwrap();
        assert!(!flat(&s), "smoothed at 180 degrees");
        assert_eq!(s.integrator, super::super::Integrator::Path, "the default");
        let s = load_text(scene("", "smooth = false\ncrease_angle = 180")).unwrap();
        assert!(s.normals.is_empty(), "smooth = false renders facets");
        let e = error_of(&format!("[render]\nintegrator = \"photons\"\n{CUBE}"));
        assert!(
            e.contains("`render.integrator`") && e.contains("whitted, path"),
            "{e}"
        );
        let e = error_of(&format!("{CUBE}crease_angle = 200\n"));
        assert!(e.contains("crease_angle"), "{e}");
    }

    #[test]
    fn cornell_box_obj_keeps_its_objects_and_maps_its_materials() {
        let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes/cornell.toml");
        let s = load(&p).unwrap();
        let area: Vec<_> = s
            .lights
            .iter()
            .filter_map(|l| match l {
                Light::Area { emission, cdf, .. } => Some((*emission, *cdf.last().unwrap())),
                _ => None,
            })
            .collect();
        assert_eq!(area.len(), 1, "one area light");
        assert_eq!(area[0].0, Vec3::new(18.4, 14.0, 6.8));
        // The light quad is 130 x 105.
        assert!((area[0].1 - 130.0 * 105.0).abs() < 1.0, "{}", area[0].1);
        let red = s
            .materials
            .iter()
            .find(|m| m.name == "cornell-red")
            .unwrap();
        assert_eq!(red.albedo(), Vec3::new(0.63, 0.065, 0.05));
    }
}
