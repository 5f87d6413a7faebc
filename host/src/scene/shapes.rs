//! Provides Mitsuba's analytic shapes as triangle meshes in their object frames, with exact
//! vertex normals and Mitsuba's uv parameterisation (Mitsuba 3's `src/shapes/*.cpp`), and the
//! placement of a mesh by a to-world transform as Mitsuba bakes it (`PackedMesh::set_transform`:
//! normals by the inverse transpose, winding reversed when the transform mirrors or the
//! normals are flipped, but not both).

use std::f64::consts::{PI, TAU};

use glam::{DMat3, DMat4, DVec3};

use super::MeshData;

/// Segments around a disk or cylinder.
pub const SEGMENTS: u32 = 256;
/// Quads around (u) and from pole to pole (v) of a sphere.
pub const SPHERE_QUADS: (u32, u32) = (256, 128);

/// Mitsuba's `rectangle`: [-1, 1]^2 in the plane z = 0, facing +z, uv = (x + 1, y + 1) / 2.
pub fn rectangle() -> MeshData {
    MeshData {
        positions: vec![
            [-1.0, -1.0, 0.0],
            [1.0, -1.0, 0.0],
            [1.0, 1.0, 0.0],
            [-1.0, 1.0, 0.0],
        ],
        normals: Some(vec![[0.0, 0.0, 1.0]; 4]),
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        uvs: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
    }
}

/// Mitsuba's `cube`: [-1, 1]^3, four vertices per face with its normal and uv, the same
/// vertex order and triangles as `src/shapes/cube.cpp`.
pub fn cube() -> MeshData {
    const NORMALS: [[f32; 3]; 6] = [
        [0.0, -1.0, 0.0],
        [0.0, 1.0, 0.0],
        [1.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        [-1.0, 0.0, 0.0],
        [0.0, 0.0, -1.0],
    ];
    const UV: [[f32; 2]; 4] = [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]];
    // Corner c is at (+-1, +-1, +-1), bit k of c giving the sign of axis k.
    const CORNER: [u32; 24] = [
        1, 5, 4, 0, 3, 2, 6, 7, 1, 3, 7, 5, 5, 7, 6, 4, 4, 6, 2, 0, 3, 1, 0, 2,
    ];
    let corner = |c: u32| {
        let s = |bit: u32| if c & bit != 0 { 1.0 } else { -1.0 };
        [s(1), s(2), s(4)]
    };
    let mut m = MeshData::default();
    let (mut normals, mut uvs): (Vec<[f32; 3]>, Vec<[f32; 2]>) = (Vec::new(), Vec::new());
    for (s, n) in NORMALS.iter().enumerate() {
        let v = 4 * s as u32;
        for (k, uv) in UV.iter().enumerate() {
            m.positions.push(corner(CORNER[4 * s + k]));
            normals.push(*n);
            uvs.push(*uv);
        }
        m.triangles.push([v, v + 1, v + 2]);
        m.triangles.push([v + 3, v, v + 2]);
    }
    m.normals = Some(normals);
    m.uvs = Some(uvs);
    m
}

/// Mitsuba's `disk`: the unit disk in z = 0 facing +z, uv = (r, phi / 2pi), as a fan of
/// [`SEGMENTS`] triangles (the centre repeated per segment so that its uv follows phi).
pub fn disk() -> MeshData {
    let mut m = MeshData::default();
    let (mut normals, mut uvs): (Vec<[f32; 3]>, Vec<[f32; 2]>) = (Vec::new(), Vec::new());
    let n = SEGMENTS;
    for i in 0..=n {
        let v = f64::from(i) / f64::from(n);
        let (s, c) = (TAU * v).sin_cos();
        m.positions.push([c as f32, s as f32, 0.0]);
        uvs.push([1.0, v as f32]);
    }
    for i in 0..n {
        let v = (f64::from(i) + 0.5) / f64::from(n);
        m.positions.push([0.0; 3]);
        uvs.push([0.0, v as f32]);
        m.triangles.push([n + 1 + i, i, i + 1]);
    }
    normals.resize(m.positions.len(), [0.0, 0.0, 1.0]);
    m.normals = Some(normals);
    m.uvs = Some(uvs);
    m
}

/// Mitsuba's `cylinder` in its object frame: radius 1 around z from z = 0 to 1, no caps,
/// normals outwards, uv = (phi / 2pi, z), [`SEGMENTS`] quads around.
pub fn cylinder() -> MeshData {
    let mut m = MeshData::default();
    let (mut normals, mut uvs): (Vec<[f32; 3]>, Vec<[f32; 2]>) = (Vec::new(), Vec::new());
    let n = SEGMENTS;
    for i in 0..=n {
        let u = f64::from(i) / f64::from(n);
        let (s, c) = (TAU * u).sin_cos();
        for z in [0.0f32, 1.0] {
            m.positions.push([c as f32, s as f32, z]);
            normals.push([c as f32, s as f32, 0.0]);
            uvs.push([u as f32, z]);
        }
    }
    for i in 0..n {
        let (a, b, c, d) = (2 * i, 2 * i + 2, 2 * i + 3, 2 * i + 1);
        m.triangles.push([a, b, c]);
        m.triangles.push([a, c, d]);
    }
    m.normals = Some(normals);
    m.uvs = Some(uvs);
    m
}

/// Mitsuba's `sphere` of radius 1 at the origin: normals outwards, uv = (phi / 2pi,
/// theta / pi) with theta from +z, [`SPHERE_QUADS`] quads (one triangle at the poles).
pub fn sphere() -> MeshData {
    let (nu, nv) = SPHERE_QUADS;
    let mut m = MeshData::default();
    let (mut normals, mut uvs): (Vec<[f32; 3]>, Vec<[f32; 2]>) = (Vec::new(), Vec::new());
    for i in 0..=nu {
        let u = f64::from(i) / f64::from(nu);
        for j in 0..=nv {
            let v = f64::from(j) / f64::from(nv);
            let (st, ct) = (PI * v).sin_cos();
            let (sp, cp) = (TAU * u).sin_cos();
            let p = [(st * cp) as f32, (st * sp) as f32, ct as f32];
            m.positions.push(p);
            normals.push(p);
            uvs.push([u as f32, v as f32]);
        }
    }
    let at = |i: u32, j: u32| i * (nv + 1) + j;
    for i in 0..nu {
        for j in 0..nv {
            let (a, b, c, d) = (at(i, j), at(i, j + 1), at(i + 1, j + 1), at(i + 1, j));
            if j + 1 < nv {
                m.triangles.push([a, b, c]);
            }
            if j > 0 {
                m.triangles.push([a, c, d]);
            }
        }
    }
    m.normals = Some(normals);
    m.uvs = Some(uvs);
    m
}

/// Mitsuba's `Frame3f(n)` (Duff et al. 2017's orthonormal basis) as the columns s, t, n.
pub fn frame(n: DVec3) -> DMat3 {
    let sign = 1f64.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    let s = DVec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x);
    let t = DVec3::new(b, sign + n.y * n.y * a, -n.y);
    DMat3::from_cols(s, t, n)
}

/// Places `mesh` by `to_world` as Mitsuba bakes a mesh: positions transformed, normals by the
/// inverse transpose (negated by `flip_normals`), winding reversed when the transform mirrors
/// or `flip_normals` is set, but not both.
pub fn place(mesh: &mut MeshData, to_world: DMat4, flip_normals: bool) {
    let linear = DMat3::from_mat4(to_world);
    let normal_m = linear.inverse().transpose();
    for p in &mut mesh.positions {
        let q = to_world.transform_point3(DVec3::new(
            f64::from(p[0]),
            f64::from(p[1]),
            f64::from(p[2]),
        ));
        *p = q.as_vec3().to_array();
    }
    if let Some(normals) = &mut mesh.normals {
        for n in normals {
            let v = normal_m * DVec3::new(f64::from(n[0]), f64::from(n[1]), f64::from(n[2]));
            let v = v.normalize_or_zero();
            let v = if flip_normals { -v } else { v };
            *n = v.as_vec3().to_array();
        }
    }
    if (linear.determinant() < 0.0) != flip_normals {
        for t in &mut mesh.triangles {
            t.swap(0, 2);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// Every shape's vertex normals are unit length and agree with the winding (the face
    /// normal within 2 degrees of each corner's normal); the sphere's vertices are on the unit
    /// sphere and its normals radial within 1e-6.
    #[test]
    fn shapes_have_exact_normals_that_agree_with_their_winding() {
        for (name, m) in [
            ("rectangle", rectangle()),
            ("cube", cube()),
            ("disk", disk()),
            ("cylinder", cylinder()),
            ("sphere", sphere()),
        ] {
            let normals = m.normals.as_ref().unwrap();
            assert_eq!(normals.len(), m.positions.len(), "{name}");
            assert_eq!(m.uvs.as_ref().unwrap().len(), m.positions.len(), "{name}");
            for t in &m.triangles {
                let v = t.map(|i| Vec3::from(m.positions[i as usize]));
                let f = (v[1] - v[0]).cross(v[2] - v[0]).normalize();
                for &i in t {
                    let n = Vec3::from(normals[i as usize]);
                    assert!((n.length() - 1.0).abs() < 1e-5, "{name}: {n}");
                    assert!(n.dot(f) > 2f32.to_radians().cos(), "{name}: {n} vs {f}");
                }
            }
        }
        let s = sphere();
        for (p, n) in s.positions.iter().zip(s.normals.as_ref().unwrap()) {
            assert!((Vec3::from(*p).length() - 1.0).abs() < 1e-6);
            assert!((Vec3::from(*p) - Vec3::from(*n)).length() < 1e-6);
        }
    }

    /// A mirroring transform reverses the winding so that the face normal still agrees with
    /// the transformed vertex normals; flip_normals reverses both; the two together keep the
    /// winding and negate the normals.
    #[test]
    fn placement_keeps_winding_and_normals_consistent() {
        for (m, flip) in [
            (DMat4::from_scale(DVec3::new(-1.0, 2.0, 1.0)), false),
            (DMat4::from_rotation_x(0.3), true),
            (DMat4::from_scale(DVec3::new(1.0, 1.0, -3.0)), true),
        ] {
            let mut r = rectangle();
            place(&mut r, m, flip);
            let t = r.triangles[0];
            let v = t.map(|i| Vec3::from(r.positions[i as usize]));
            let f = (v[1] - v[0]).cross(v[2] - v[0]).normalize();
            let n = Vec3::from(r.normals.as_ref().unwrap()[0]);
            assert!((f - n).length() < 1e-6, "{m} {flip}: {f} vs {n}");
            let want = (DMat3::from_mat4(m).inverse().transpose() * DVec3::Z)
                .normalize()
                .as_vec3();
            let want = if flip { -want } else { want };
            assert!((n - want).length() < 1e-6, "{n} vs {want}");
        }
    }

    /// Mitsuba's frame is orthonormal with n as its third column.
    #[test]
    fn frames_are_orthonormal() {
        for n in [DVec3::Z, -DVec3::Z, DVec3::new(1.0, 2.0, -0.5).normalize()] {
            let f = frame(n);
            assert!((f.x_axis.dot(f.y_axis)).abs() < 1e-12);
            assert!((f.x_axis.cross(f.y_axis) - n).length() < 1e-12);
        }
    }
}
