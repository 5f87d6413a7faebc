//! Provides the in-memory triangle mesh produced by the file readers, its
//! normal generation, and the readers' error type; the helpers the readers
//! share are in `super::mesh_io`.

/// Edges whose faces meet at more than this angle stay sharp when normals are generated
/// (boxes stay boxes; an icosahedron, 41.8 degrees between neighbours, is smoothed).
pub const DEFAULT_CREASE_DEG: f32 = 60.0;

/// A triangle mesh as read from a file, before transforms.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MeshData {
    /// Vertex positions, in the file's frame.
    pub positions: Vec<[f32; 3]>,
    /// Per-vertex normals, same length as positions, when the file has them.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Triangles (polygons fan-triangulated), indices into positions.
    pub triangles: Vec<[u32; 3]>,
    /// Per-vertex texture coordinates (u, v), same length as positions, when the file has
    /// them. v runs up the image, as in OBJ, PLY and Mitsuba (a lookup flips it).
    pub uvs: Option<Vec<[f32; 2]>>,
}

impl MeshData {
    /// Number of vertices.
    pub fn vertex_count(&self) -> usize {
        self.positions.len()
    }

    /// Number of triangles.
    pub fn triangle_count(&self) -> usize {
        self.triangles.len()
    }

    /// Gives a mesh without normals angle-weighted vertex normals (Thürmer and Wüthrich
    /// 1998), keeping edges sharper than `crease_deg` sharp.
    ///
    /// An edge is smooth when the normals of its two triangles are within `crease_deg`. The
    /// triangles around a vertex that are joined by smooth edges share one normal: the sum of
    /// their unit face normals, each weighted by its interior angle at the vertex, so the
    /// result does not depend on how a surface is split into triangles. Each such group gets
    /// its own copy of the vertex (a box's corner becomes three). Degenerate triangles add
    /// nothing. Normals the file has are kept.
    pub fn smooth_normals(&mut self, crease_deg: f32) {
        use glam::Vec3;
        if self.normals.is_some() {
            return;
        }
        let nv = self.positions.len();
        if self.triangles.iter().flatten().any(|&i| i as usize >= nv) {
            // The scene reports the bad index.
            return;
        }
        let p = |i: u32| Vec3::from(self.positions[i as usize]);
        // Face normal and interior angles of every triangle.
        let faces: Vec<(Vec3, [f32; 3])> = self
            .triangles
            .iter()
            .map(|tri| {
                let v = tri.map(p);
                let n = (v[1] - v[0]).cross(v[2] - v[0]).normalize_or_zero();
                let angle = |k: usize| {
                    let a = (v[(k + 1) % 3] - v[k]).normalize_or_zero();
                    let b = (v[(k + 2) % 3] - v[k]).normalize_or_zero();
                    a.dot(b).clamp(-1.0, 1.0).acos()
                };
                (n, [angle(0), angle(1), angle(2)])
            })
            .collect();
        // Triangles around each vertex (compressed rows).
        let mut start = vec![0u32; nv + 1];
        for &i in self.triangles.iter().flatten() {
            start[i as usize + 1] += 1;
        }
        for i in 0..nv {
            start[i + 1] += start[i];
        }
        let mut fill = start.clone();
        let mut around = vec![(0u32, 0u8); self.triangles.len() * 3];
        for (t, tri) in self.triangles.iter().enumerate() {
            for (k, &i) in tri.iter().enumerate() {
                around[fill[i as usize] as usize] = (t as u32, k as u8);
                fill[i as usize] += 1;
            }
        }
        let cos_crease = crease_deg.to_radians().cos();
        let mut positions = Vec::with_capacity(nv);
        let mut normals: Vec<[f32; 3]> = Vec::with_capacity(nv);
        let mut uvs: Vec<[f32; 2]> = Vec::new();
        let has_uvs = self.uvs.as_ref().is_some_and(|u| u.len() == nv);
        let mut triangles = self.triangles.clone();
        let mut group: Vec<usize> = Vec::new();
        for i in 0..nv {
            let fan = &around[start[i] as usize..start[i + 1] as usize];
            // Split the fan into groups joined across smooth edges (union-find over its
            // triangles): two triangles of the fan sharing a second vertex are joined when
            // their normals are within the crease angle.
            group.clear();
            group.extend(0..fan.len());
            fn root(g: &mut [usize], mut a: usize) -> usize {
                while g[a] != a {
                    g[a] = g[g[a]];
                    a = g[a];
                }
                a
            }
            for a in 0..fan.len() {
                for b in a + 1..fan.len() {
                    let (ta, tb) = (fan[a].0 as usize, fan[b].0 as usize);
                    let shared = self.triangles[ta]
                        .iter()
                        .filter(|v| self.triangles[tb].contains(v))
                        .count();
                    if shared >= 2 && faces[ta].0.dot(faces[tb].0) >= cos_crease {
                        let (ra, rb) = (root(&mut group, a), root(&mut group, b));
                        group[ra] = rb;
                    }
                }
            }
            // One vertex copy per group, with the group's angle-weighted normal.
            let first_copy = positions.len();
            let mut roots: Vec<usize> = Vec::new();
            for a in 0..fan.len() {
                let r = root(&mut group, a);
                let slot = match roots.iter().position(|&x| x == r) {
                    Some(slot) => slot,
                    None => {
                        let mut n = Vec3::ZERO;
                        for (b, &(f, c)) in fan.iter().enumerate() {
                            if root(&mut group, b) == r {
                                n += faces[f as usize].0 * faces[f as usize].1[c as usize];
                            }
                        }
                        roots.push(r);
                        positions.push(self.positions[i]);
                        if has_uvs {
                            uvs.push(self.uvs.as_ref().map_or([0.0; 2], |u| u[i]));
                        }
                        normals.push(n.normalize_or_zero().to_array());
                        roots.len() - 1
                    }
                };
                let (t, k) = fan[a];
                triangles[t as usize][k as usize] = (first_copy + slot) as u32;
            }
        }
        self.positions = positions;
        self.normals = Some(normals);
        self.uvs = has_uvs.then_some(uvs);
        self.triangles = triangles;
    }
}

/// Error returned by the mesh file readers.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file's content is malformed; `message` names the cause and, where
    /// known, the line ("line 12: ...").
    #[error("{path}: {message}")]
    Parse {
        /// The file.
        path: String,
        /// What is wrong, with the line where known.
        message: String,
    },
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why it could not be read.
        #[source]
        source: std::io::Error,
    },
}

impl MeshError {
    /// Builds a [`MeshError::Parse`].
    pub fn parse(path: &str, message: impl Into<String>) -> Self {
        MeshError::Parse {
            path: path.to_owned(),
            message: message.into(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_display() {
        let e = MeshError::parse("a.ply", "line 3: boom");
        assert_eq!(e.to_string(), "a.ply: line 3: boom");
        let e = MeshError::Io {
            path: "b.off".into(),
            source: std::io::Error::new(std::io::ErrorKind::NotFound, "gone"),
        };
        assert_eq!(e.to_string(), "b.off: gone");
        assert!(std::error::Error::source(&e).is_some());
    }
}

#[cfg(test)]
mod smooth_tests {
    use super::*;
    use glam::Vec3;

    /// On an icosahedron (41.8 degrees between neighbouring faces) every generated vertex
    /// normal is the vertex's radial direction (by symmetry, the angle-weighted mean of its
    /// five faces) within 1e-5; a box keeps its faces flat at the default crease angle, one
    /// vertex copy per face corner.
    #[test]
    fn generated_normals_smooth_spheres_and_keep_box_edges() {
        let mut ico = crate::scene::builtin::icosphere(Vec3::ZERO, 1.0, 0, false);
        ico.smooth_normals(DEFAULT_CREASE_DEG);
        let normals = ico.normals.as_ref().unwrap();
        assert_eq!(ico.positions.len(), 12, "no creases, no copies");
        for (p, n) in ico.positions.iter().zip(normals) {
            let radial = Vec3::from(*p).normalize();
            assert!(
                (Vec3::from(*n) - radial).length() < 1e-5,
                "{n:?} vs {radial}"
            );
        }
        let mut cube = crate::scene::builtin::cuboid(Vec3::ZERO, Vec3::ONE, 0.0);
        cube.smooth_normals(DEFAULT_CREASE_DEG);
        let normals = cube.normals.as_ref().unwrap();
        assert_eq!(cube.positions.len(), 24, "8 corners x 3 faces");
        for tri in &cube.triangles {
            let v = tri.map(|i| Vec3::from(cube.positions[i as usize]));
            let face = (v[1] - v[0]).cross(v[2] - v[0]).normalize();
            for &i in tri {
                let n = Vec3::from(normals[i as usize]);
                assert!(
                    (n - face).length() < 1e-6,
                    "box corner normal {n} vs face {face}"
                );
            }
        }
        // A crease angle of 180 degrees smooths the box too.
        let mut round = crate::scene::builtin::cuboid(Vec3::ZERO, Vec3::ONE, 0.0);
        round.smooth_normals(180.0);
        assert_eq!(round.positions.len(), 8);
    }
}
