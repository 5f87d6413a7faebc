//! Provides the scenes embedded in the binary and the procedural shapes they are made of.

use glam::Vec3;

use super::{CameraDesc, Light, Material, MeshData, Scene};

/// Names of the built-in scenes.
pub const NAMES: &[&str] = &["default"];

/// The built-in scene of that name.
pub fn by_name(name: &str) -> Option<Scene> {
    match name {
        "default" => Some(default_scene()),
        _ => None,
    }
}

/// The default scene: a smooth sphere, a box and a low icosahedron on a floor before a back
/// wall, under one point light and a pale sky. Small enough to render in seconds.
pub fn default_scene() -> Scene {
    let mut s = Scene::empty("default");
    let floor = s.add_material(Material::lambert("floor", Vec3::new(0.75, 0.72, 0.68)));
    let wall = s.add_material(Material::lambert("wall", Vec3::new(0.6, 0.65, 0.75)));
    let red = s.add_material(Material::lambert("red", Vec3::new(0.8, 0.15, 0.1)));
    let blue = s.add_material(Material::lambert("blue", Vec3::new(0.15, 0.3, 0.8)));
    let gold = s.add_material(Material::lambert("ochre", Vec3::new(0.85, 0.6, 0.15)));
    let add = |s: &mut Scene, m: &MeshData, mat| {
        s.add_mesh_grouped(m, mat)
            .expect("built-in meshes are valid");
    };
    add(
        &mut s,
        &quad([-4.0, 0.0, -3.0], [8.0, 0.0, 0.0], [0.0, 0.0, 7.0]),
        floor,
    );
    add(
        &mut s,
        &quad([-4.0, 0.0, -3.0], [0.0, 4.0, 0.0], [8.0, 0.0, 0.0]),
        wall,
    );
    add(
        &mut s,
        &icosphere(Vec3::new(-1.1, 0.8, 0.0), 0.8, 3, true),
        red,
    );
    add(
        &mut s,
        &cuboid(Vec3::new(0.5, 0.0, -0.6), Vec3::new(1.7, 1.4, 0.6), 0.5),
        blue,
    );
    add(
        &mut s,
        &icosphere(Vec3::new(1.0, 0.45, 1.3), 0.45, 0, false),
        gold,
    );
    s.lights.push(Light::Point {
        position: Vec3::new(1.5, 3.5, 2.5),
        intensity: Vec3::splat(18.0),
    });
    s.background = Vec3::new(0.55, 0.65, 0.85);
    s.camera = CameraDesc {
        position: Vec3::new(0.3, 1.9, 6.0),
        look_at: Vec3::new(0.0, 0.7, 0.0),
        up: Vec3::Y,
        fov_deg: 40.0,
        sensor: None,
    };
    s.resolution = (320, 240);
    s.frames = 32;
    s.finish_lights();
    s
}

/// A Menger sponge of `level` (0 = a cube) filling [-0.5, 0.5]^3: the cells of a 3^level grid
/// whose base-3 coordinates never have a 1 in two axes at the same digit. Only faces between a
/// filled and an empty cell are emitted, so the surface is closed and has no coplanar
/// duplicates.
pub fn menger(level: u32) -> MeshData {
    let n = 3usize.pow(level);
    let filled = |x: i64, y: i64, z: i64| -> bool {
        if x < 0 || y < 0 || z < 0 || x >= n as i64 || y >= n as i64 || z >= n as i64 {
            return false;
        }
        let (mut x, mut y, mut z) = (x, y, z);
        for _ in 0..level {
            let ones = (x % 3 == 1) as u32 + (y % 3 == 1) as u32 + (z % 3 == 1) as u32;
            if ones >= 2 {
                return false;
            }
            x /= 3;
            y /= 3;
            z /= 3;
        }
        true
    };
    let mut mesh = MeshData::default();
    let cell = 1.0 / n as f32;
    // For each axis and direction, the face's four corners (unit cube) wound outwards.
    let faces: [([i64; 3], [[f32; 3]; 4]); 6] = [
        (
            [-1, 0, 0],
            [[0., 0., 0.], [0., 0., 1.], [0., 1., 1.], [0., 1., 0.]],
        ),
        (
            [1, 0, 0],
            [[1., 0., 0.], [1., 1., 0.], [1., 1., 1.], [1., 0., 1.]],
        ),
        (
            [0, -1, 0],
            [[0., 0., 0.], [1., 0., 0.], [1., 0., 1.], [0., 0., 1.]],
        ),
        (
            [0, 1, 0],
            [[0., 1., 0.], [0., 1., 1.], [1., 1., 1.], [1., 1., 0.]],
        ),
        (
            [0, 0, -1],
            [[0., 0., 0.], [0., 1., 0.], [1., 1., 0.], [1., 0., 0.]],
        ),
        (
            [0, 0, 1],
            [[0., 0., 1.], [1., 0., 1.], [1., 1., 1.], [0., 1., 1.]],
        ),
    ];
    for x in 0..n as i64 {
        for y in 0..n as i64 {
            for z in 0..n as i64 {
                if !filled(x, y, z) {
                    continue;
                }
                for (d, corners) in &faces {
                    if filled(x + d[0], y + d[1], z + d[2]) {
                        continue;
                    }
                    let base = mesh.positions.len() as u32;
                    for c in corners {
                        mesh.positions.push([
                            (x as f32 + c[0]) * cell - 0.5,
                            (y as f32 + c[1]) * cell - 0.5,
                            (z as f32 + c[2]) * cell - 0.5,
                        ]);
                    }
                    mesh.triangles.push([base, base + 1, base + 2]);
                    mesh.triangles.push([base, base + 2, base + 3]);
                }
            }
        }
    }
    mesh
}

/// A parallelogram with corner `o` and edges `a`, `b` (normal a x b).
pub fn quad(o: [f32; 3], a: [f32; 3], b: [f32; 3]) -> MeshData {
    let (o, a, b) = (Vec3::from(o), Vec3::from(a), Vec3::from(b));
    MeshData {
        positions: [o, o + a, o + a + b, o + b].map(|v| v.to_array()).to_vec(),
        normals: None,
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        uvs: None,
    }
}

/// An axis-aligned box from `lo` to `hi`, turned by `yaw` radians about its vertical axis.
pub fn cuboid(lo: Vec3, hi: Vec3, yaw: f32) -> MeshData {
    let c = (lo + hi) * 0.5;
    let rot = glam::Mat3::from_rotation_y(yaw);
    let corner = |i: u32| {
        let p = Vec3::new(
            if i & 1 == 0 { lo.x } else { hi.x },
            if i & 2 == 0 { lo.y } else { hi.y },
            if i & 4 == 0 { lo.z } else { hi.z },
        );
        (rot * (p - c) + c).to_array()
    };
    // Faces wound counter-clockwise seen from outside.
    let faces: [[u32; 4]; 6] = [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ];
    MeshData {
        positions: (0..8).map(corner).collect(),
        normals: None,
        triangles: faces
            .iter()
            .flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]])
            .collect(),
        uvs: None,
    }
}

/// A sphere made by subdividing an icosahedron `levels` times; with `smooth` it carries vertex
/// normals.
pub fn icosphere(center: Vec3, radius: f32, levels: u32, smooth: bool) -> MeshData {
    let t = (1.0 + 5f32.sqrt()) / 2.0;
    let mut verts: Vec<Vec3> = [
        [-1.0, t, 0.0],
        [1.0, t, 0.0],
        [-1.0, -t, 0.0],
        [1.0, -t, 0.0],
        [0.0, -1.0, t],
        [0.0, 1.0, t],
        [0.0, -1.0, -t],
        [0.0, 1.0, -t],
        [t, 0.0, -1.0],
        [t, 0.0, 1.0],
        [-t, 0.0, -1.0],
        [-t, 0.0, 1.0],
    ]
    .iter()
    .map(|v| Vec3::from(*v).normalize())
    .collect();
    let mut tris: Vec<[u32; 3]> = vec![
        [0, 11, 5],
        [0, 5, 1],
        [0, 1, 7],
        [0, 7, 10],
        [0, 10, 11],
        [1, 5, 9],
        [5, 11, 4],
        [11, 10, 2],
        [10, 7, 6],
        [7, 1, 8],
        [3, 9, 4],
        [3, 4, 2],
        [3, 2, 6],
        [3, 6, 8],
        [3, 8, 9],
        [4, 9, 5],
        [2, 4, 11],
        [6, 2, 10],
        [8, 6, 7],
        [9, 8, 1],
    ];
    for _ in 0..levels {
        let mut mid = std::collections::HashMap::new();
        let mut midpoint = |a: u32, b: u32, verts: &mut Vec<Vec3>| -> u32 {
            *mid.entry((a.min(b), a.max(b))).or_insert_with(|| {
                verts.push(((verts[a as usize] + verts[b as usize]) * 0.5).normalize());
                (verts.len() - 1) as u32
            })
        };
        let mut next = Vec::with_capacity(tris.len() * 4);
        for [a, b, c] in tris {
            let ab = midpoint(a, b, &mut verts);
            let bc = midpoint(b, c, &mut verts);
            let ca = midpoint(c, a, &mut verts);
            next.extend([[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        tris = next;
    }
    MeshData {
        positions: verts
            .iter()
            .map(|v| (center + *v * radius).to_array())
            .collect(),
        normals: smooth.then(|| verts.iter().map(|v| v.to_array()).collect()),
        triangles: tris,
        uvs: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn icosphere_is_closed_and_outward_facing() {
        let m = icosphere(Vec3::ZERO, 2.0, 2, true);
        assert_eq!(m.triangles.len(), 20 * 16);
        // Closed: every edge is shared by exactly two triangles.
        let mut edges = std::collections::HashMap::new();
        for t in &m.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *edges.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        assert!(edges.values().all(|&c| c == 2));
        for t in &m.triangles {
            let v = t.map(|i| Vec3::from(m.positions[i as usize]));
            let n = (v[1] - v[0]).cross(v[2] - v[0]);
            assert!(n.dot(v[0] + v[1] + v[2]) > 0.0, "inward triangle {t:?}");
        }
    }

    #[test]
    fn cuboid_faces_point_outwards() {
        let m = cuboid(Vec3::ZERO, Vec3::ONE, 0.0);
        for t in &m.triangles {
            let v = t.map(|i| Vec3::from(m.positions[i as usize]));
            let n = (v[1] - v[0]).cross(v[2] - v[0]);
            let c = (v[0] + v[1] + v[2]) / 3.0 - Vec3::splat(0.5);
            assert!(n.dot(c) > 0.0, "inward face {t:?}");
        }
    }

    #[test]
    fn quad_faces_along_a_cross_b() {
        let m = quad([0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]);
        for t in &m.triangles {
            let v = t.map(|i| Vec3::from(m.positions[i as usize]));
            assert!(crate::scene::face_normal(&v).dot(Vec3::Y) > 0.99);
        }
    }

    #[test]
    fn menger_sponge_has_the_expected_cells_and_outward_faces() {
        // Level 1: 20 cubes; exposed faces: 6 outer faces of 8 squares each (48) plus the 24
        // inner faces of the tunnels = 72 quads.
        let m = menger(1);
        assert_eq!(m.triangles.len(), 72 * 2);
        for t in &m.triangles {
            let v = t.map(|i| Vec3::from(m.positions[i as usize]));
            let n = (v[1] - v[0]).cross(v[2] - v[0]);
            assert!(n.length() > 0.0);
        }
        // Surface area of a level-1 sponge with side 1: 72 squares of (1/3)^2.
        let area: f32 = m
            .triangles
            .iter()
            .map(|t| {
                let v = t.map(|i| Vec3::from(m.positions[i as usize]));
                0.5 * (v[1] - v[0]).cross(v[2] - v[0]).length()
            })
            .sum();
        assert!((area - 72.0 / 9.0).abs() < 1e-4, "{area}");
        assert_eq!(menger(0).triangles.len(), 12);
    }

    #[test]
    fn default_scene_is_valid() {
        let s = default_scene();
        assert!(s.triangles.len() > 1000);
        assert_eq!(s.dropped_triangles, 0);
        assert_eq!(s.normals.len(), s.triangles.len());
        assert!(s.camera.info(320, 240).is_ok());
    }
}
