//! Provides OBJ/MTL loading through tobj: `tessera render model.obj` frames the model with an
//! automatic camera and a headlight.

use std::path::Path;

use glam::Vec3;

use super::{frame_automatically, Material, MeshData, Scene, SceneError};

/// Meshes (each with its material index, if any) and the materials of an OBJ file.
pub type ObjContents = (Vec<(MeshData, Option<usize>)>, Vec<Material>);

/// Reads an OBJ file (and its MTL libraries) into meshes with material indices into the
/// returned material list (index `materials.len()` stands for "no material": default grey).
pub fn read(path: &Path) -> Result<ObjContents, SceneError> {
    let shown = path.display();
    if !path.is_file() {
        return Err(SceneError::Invalid(format!("{shown}: no such file")));
    }
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: true,
        ..Default::default()
    };
    let (models, materials) =
        tobj::load_obj(path, &options).map_err(|e| SceneError::Invalid(format!("{shown}: {e}")))?;
    let materials = materials.map_err(|e| {
        SceneError::Invalid(format!("{shown}: material library could not be read: {e}"))
    })?;
    let materials = materials
        .iter()
        .map(|m| {
            let kd = m.diffuse.unwrap_or([0.8; 3]);
            let mut mat = Material::lambert(&m.name, Vec3::from(kd));
            if let Some(ke) = m.emissive {
                mat.emission = Vec3::from(ke).max(Vec3::ZERO);
            }
            mat
        })
        .collect();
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
                },
                mesh.material_id,
            )
        })
        .collect();
    Ok((meshes, materials))
}

/// A scene made of one OBJ file, framed automatically and lit by the headlight.
pub fn load_scene(path: &Path) -> Result<Scene, SceneError> {
    let (meshes, materials) = read(path)?;
    let name = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("obj")
        .to_string();
    let mut scene = Scene::empty(&name);
    let n = materials.len();
    scene.materials = materials;
    let grey = scene.add_material(Material::default_grey());
    for (mesh, mat) in &meshes {
        let m = mat.filter(|&i| i < n).map_or(grey, |i| i as u32);
        scene
            .add_mesh(mesh, m)
            .map_err(|e| SceneError::Invalid(format!("{}: {e}", path.display())))?;
    }
    if scene.triangles.is_empty() {
        return Err(SceneError::Invalid(format!(
            "{}: contains no usable triangles",
            path.display()
        )));
    }
    scene.background = Vec3::splat(0.6);
    frame_automatically(&mut scene);
    Ok(scene)
}
