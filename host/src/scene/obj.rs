//! Provides OBJ/MTL loading through tobj: `tessera render model.obj` frames the model with an
//! automatic camera and a headlight.

use std::path::Path;

use glam::Vec3;

use super::input::read_regular;
use super::{finish_file_scene, Bsdf, Material, MeshData, Scene, SceneError};

/// Meshes (each with its material index, if any) and the materials of an OBJ file.
pub type ObjContents = (Vec<(MeshData, Option<usize>)>, Vec<Material>);

/// Reads an OBJ file (and its MTL libraries) into meshes with material indices into the
/// returned material list (index `materials.len()` stands for "no material": default grey).
pub fn read(path: &Path) -> Result<ObjContents, SceneError> {
    let shown = path.display();
    let bytes = read_regular(path).map_err(|e| SceneError::Invalid(format!("{shown}: {e}")))?;
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    // MTL libraries pass the same check as the OBJ (a `mtllib` naming a FIFO must not block);
    // tobj's error cannot carry why, so the first refusal is kept here.
    let mtl_refusal = std::cell::RefCell::new(None::<String>);
    let load_mtl = |name: &Path| {
        let full = path.parent().map_or(name.to_path_buf(), |p| p.join(name));
        match read_regular(&full) {
            Ok(text) => tobj::load_mtl_buf(&mut std::io::Cursor::new(text)),
            Err(e) => {
                mtl_refusal
                    .borrow_mut()
                    .get_or_insert_with(|| format!("{}: {e}", full.display()));
                Err(tobj::LoadError::OpenFileFailed)
            }
        }
    };
    let (models, materials) =
        tobj::load_obj_buf(&mut std::io::Cursor::new(bytes), &options, load_mtl)
            .map_err(|e| SceneError::Invalid(format!("{shown}: {e}")))?;
    let materials = materials.map_err(|e| {
        let cause = mtl_refusal.take().unwrap_or_else(|| e.to_string());
        SceneError::Invalid(format!(
            "{shown}: material library could not be read: {cause}"
        ))
    })?;
    let materials = materials.iter().map(material_from_mtl).collect();
    let meshes = models
        .into_iter()
        .map(|model| {
            let mesh = model.mesh;
            let positions = mesh
                .positions
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect::<Vec<_>>();
            let normals = (mesh.normals.len() == mesh.positions.len()).then(|| {
                mesh.normals
                    .chunks_exact(3)
                    .map(|c| [c[0], c[1], c[2]])
                    .collect()
            });
            // `vt`, when every vertex of the part has one (v up, as the file has it).
            let uvs = (!mesh.texcoords.is_empty() && mesh.texcoords.len() / 2 == positions.len())
                .then(|| {
                    mesh.texcoords
                        .chunks_exact(2)
                        .map(|c| [c[0], c[1]])
                        .collect()
                });
            let triangles = mesh
                .indices
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect();
            (
                MeshData {
                    positions,
                    normals,
                    triangles,
                    uvs,
                },
                mesh.material_id,
            )
        })
        .collect();
    Ok((meshes, materials))
}

/// Maps an MTL material to a thesis material: `Ke` is emission; `d < 1` or a refracting
/// `illum` (4, 6, 7, 9) with `Ni > 1` is a Fresnel dielectric; a reflecting `illum` (3, 5) with
/// `Ks` is a mirror; `Ks` with `Ns` is modified Phong (transparency 1 - d); otherwise Lambert `Kd`.
pub fn material_from_mtl(m: &tobj::Material) -> Material {
    let clamp01 = |c: [f32; 3]| Vec3::from(c).clamp(Vec3::ZERO, Vec3::ONE);
    let kd = clamp01(m.diffuse.unwrap_or([0.8; 3]));
    let ks = clamp01(m.specular.unwrap_or([0.0; 3]));
    let ns = m.shininess.unwrap_or(0.0).clamp(0.0, 10_000.0);
    let ni = m.optical_density.unwrap_or(1.0);
    let d = m.dissolve.unwrap_or(1.0).clamp(0.0, 1.0);
    let illum = m.illumination_model.unwrap_or(2);
    let bsdf = if (d < 1.0 || matches!(illum, 4 | 6 | 7 | 9)) && ni > 1.0 && ni < 10.0 {
        Bsdf::Dielectric { eta: ni }
    } else if matches!(illum, 3 | 5) && ks.max_element() > 0.0 {
        Bsdf::Mirror { reflectance: ks }
    } else if ks.max_element() > 0.0 && ns > 0.0 {
        Bsdf::phong(kd, ks, ns, 1.0 - d)
    } else {
        Bsdf::Lambert { albedo: kd }
    };
    Material {
        name: m.name.clone(),
        bsdf,
        emission: m
            .emissive
            .map(Vec3::from)
            .filter(|e| e.is_finite())
            .unwrap_or(Vec3::ZERO)
            .max(Vec3::ZERO),
        ambient: Vec3::ZERO,
        two_sided: true,
        textures: Vec::new(),
    }
}

/// A scene made of one OBJ file (smooth-shaded where it has no `vn`), framed automatically
/// and lit by the headlight.
pub fn load_scene(path: &Path) -> Result<Scene, SceneError> {
    let (mut meshes, materials) = read(path)?;
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("obj")
        .to_string();
    let mut scene = Scene::empty(&name);
    let n = materials.len();
    scene.materials = materials;
    let grey = scene.add_material(Material::default_grey());
    for (mesh, mat) in &mut meshes {
        mesh.smooth_normals(super::mesh::DEFAULT_CREASE_DEG);
        let m = mat.filter(|&i| i < n).map_or(grey, |i| i as u32);
        scene
            .add_mesh_grouped(mesh, m)
            .map_err(|e| SceneError::Invalid(format!("{}: {e}", path.display())))?;
    }
    finish_file_scene(scene, path)
}

#[cfg(test)]
mod tests {
    use super::*;

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
        /// Random mutations of the Cornell box OBJ: an error or a valid mesh, never a panic.
        #[test]
        fn mutated_obj_files_never_panic(
            edits in proptest::collection::vec((0usize..8192, proptest::prelude::any::<u8>()), 0..16),
            cut in 0usize..8192,
        ) {
            let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/cornell");
            let dir = tempfile::tempdir().unwrap();
            std::fs::copy(src.join("cornell_box.mtl"), dir.path().join("cornell_box.mtl")).unwrap();
            let mut bytes = std::fs::read(src.join("cornell_box.obj")).unwrap();
            for (at, b) in edits {
                let i = at % bytes.len();
                bytes[i] = b;
            }
            bytes.truncate(cut.max(1));
            let p = dir.path().join("m.obj");
            std::fs::write(&p, &bytes).unwrap();
            if let Ok((meshes, _)) = read(&p) {
                for (m, _) in meshes {
                    let n = m.positions.len() as u32;
                    proptest::prop_assert!(m.triangles.iter().flatten().all(|&i| i < n) || n == 0);
                }
            }
        }
    }

    /// `vt` coordinates reach the mesh as the file has them, one per vertex; a part without
    /// them has none.
    #[test]
    fn texture_coordinates_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.obj");
        std::fs::write(
            &p,
            "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0.25 0.5\nvt 1 0\nvt 0 1\nf 1/1 2/2 3/3\n\
             o plain\nf 1 2 3\n",
        )
        .unwrap();
        let (meshes, _) = read(&p).unwrap();
        assert_eq!(
            meshes[0].0.uvs,
            Some(vec![[0.25, 0.5], [1.0, 0.0], [0.0, 1.0]])
        );
        assert_eq!(meshes[1].0.uvs, None);
    }

    #[test]
    fn mtl_parameters_map_to_the_thesis_materials() {
        let m = |f: &dyn Fn(&mut tobj::Material)| {
            let mut t = tobj::Material::default();
            f(&mut t);
            material_from_mtl(&t).bsdf
        };
        assert!(matches!(
            m(&|t| t.diffuse = Some([0.2, 0.3, 0.4])),
            Bsdf::Lambert { .. }
        ));
        assert!(matches!(
            m(&|t| {
                t.specular = Some([0.5; 3]);
                t.shininess = Some(40.0);
            }),
            Bsdf::Phong { .. }
        ));
        assert!(matches!(
            m(&|t| {
                t.specular = Some([0.9; 3]);
                t.illumination_model = Some(3);
            }),
            Bsdf::Mirror { .. }
        ));
        assert!(matches!(
            m(&|t| {
                t.dissolve = Some(0.0);
                t.optical_density = Some(1.5);
            }),
            Bsdf::Dielectric { eta } if (eta - 1.5).abs() < 1e-6
        ));
        let t = tobj::Material {
            emissive: Some([3.0, 2.0, 1.0]),
            ..Default::default()
        };
        assert_eq!(material_from_mtl(&t).emission, Vec3::new(3.0, 2.0, 1.0));
    }
}
