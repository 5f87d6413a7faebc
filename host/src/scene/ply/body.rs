//! Provides the decoding of a PLY body: a plan per element saying which
//! property values to keep, then the vertices (positions, optional normals and texture
//! coordinates)
//! and the fan-triangulated faces, with every count and index checked.

use super::header::{Element, Header, PropKind, Scalar};
use super::source::{ReadErr, Source};
use crate::scene::mesh::MeshData;
use crate::scene::mesh_io::{fan_triangulate, vertex_index};

/// What to do with one property value.
#[derive(Clone, Copy, Debug)]
enum Action {
    Skip(Scalar),
    SkipList {
        count: Scalar,
        item: Scalar,
    },
    /// Store into slot 0..8 (x, y, z, nx, ny, nz, u, v).
    Coord(usize, Scalar),
    Indices {
        count: Scalar,
        item: Scalar,
    },
}

fn skip_action(kind: PropKind) -> Action {
    match kind {
        PropKind::Scalar(t) => Action::Skip(t),
        PropKind::List { count, item } => Action::SkipList { count, item },
    }
}

/// The plan for the vertex element: whether it has normals and texture coordinates (`u, v`,
/// `s, t`, `texture_u, texture_v` or `texture_s, texture_t`, the names Mitsuba reads).
fn vertex_plan(el: &Element) -> Result<(Vec<Action>, bool, bool), String> {
    let find = |name: &str| el.props.iter().position(|p| p.name == name);
    let mut plan: Vec<Action> = el.props.iter().map(|p| skip_action(p.kind)).collect();
    let mut set_slot = |idx: usize, slot: usize| -> Result<(), String> {
        let prop = el.props.get(idx).ok_or("internal: bad property index")?;
        match prop.kind {
            PropKind::Scalar(t) => {
                if let Some(a) = plan.get_mut(idx) {
                    *a = Action::Coord(slot, t);
                }
                Ok(())
            }
            PropKind::List { .. } => Err(format!(
                "vertex property '{}' is a list, expected a scalar",
                prop.name
            )),
        }
    };
    for (slot, name) in ["x", "y", "z"].into_iter().enumerate() {
        let idx = find(name).ok_or_else(|| format!("vertex element lacks property '{name}'"))?;
        set_slot(idx, slot)?;
    }
    let normals = match (find("nx"), find("ny"), find("nz")) {
        (Some(a), Some(b), Some(c)) => {
            set_slot(a, 3)?;
            set_slot(b, 4)?;
            set_slot(c, 5)?;
            true
        }
        _ => false,
    };
    let mut uvs = false;
    for (a, b) in [
        ("u", "v"),
        ("s", "t"),
        ("texture_u", "texture_v"),
        ("texture_s", "texture_t"),
    ] {
        if let (Some(a), Some(b)) = (find(a), find(b)) {
            set_slot(a, 6)?;
            set_slot(b, 7)?;
            uvs = true;
            break;
        }
    }
    Ok((plan, normals, uvs))
}

fn face_plan(el: &Element) -> Result<Vec<Action>, String> {
    let mut plan: Vec<Action> = el.props.iter().map(|p| skip_action(p.kind)).collect();
    let idx = el
        .props
        .iter()
        .position(|p| p.name == "vertex_indices" || p.name == "vertex_index");
    match idx.and_then(|i| el.props.get(i).map(|p| (i, p))) {
        Some((i, p)) => match p.kind {
            PropKind::List { count, item } if item.is_integer() => {
                if let Some(a) = plan.get_mut(i) {
                    *a = Action::Indices { count, item };
                }
            }
            PropKind::List { .. } => {
                return Err(format!(
                    "face property '{}' must have an integer index type",
                    p.name
                ))
            }
            PropKind::Scalar(_) => {
                return Err(format!("face property '{}' must be a list", p.name));
            }
        },
        None if el.count > 0 => {
            return Err("face element has no 'vertex_indices' list property".to_owned());
        }
        None => {}
    }
    Ok(plan)
}

/// Message for a failed read of property `prop` of instance `i` of `el`.
fn read_error<S: Source>(src: &S, err: ReadErr, el: &Element, i: u64, prop: &str) -> String {
    match err {
        ReadErr::Eof => format!(
            "{}unexpected end of file in {} {} of {} (property '{}'){}",
            src.prefix(),
            el.name,
            i,
            el.count,
            prop,
            src.suffix()
        ),
        ReadErr::Invalid(m) => format!(
            "{}{} in property '{}' of {} {}{}",
            src.prefix(),
            m,
            prop,
            el.name,
            i,
            src.suffix()
        ),
    }
}

/// Reads a list count and checks it is not negative.
fn read_count<S: Source>(src: &mut S, ty: Scalar) -> Result<u64, ReadErr> {
    let n = src.read_int(ty)?;
    u64::try_from(n).map_err(|_| ReadErr::Invalid(format!("negative list count {n}")))
}

/// Performs a skip action (also used for stray actions in other elements).
fn skip_value<S: Source>(src: &mut S, action: Action) -> Result<(), ReadErr> {
    match action {
        Action::Skip(t) | Action::Coord(_, t) => src.skip(t, 1),
        Action::SkipList { count, item } | Action::Indices { count, item } => {
            let n = read_count(src, count)?;
            src.skip(item, n)
        }
    }
}

/// Capacity to reserve for `count` records: at most what the remaining
/// bytes could hold.
fn bounded_capacity<S: Source>(src: &S, el: &Element) -> usize {
    let per = src.min_record_bytes(&el.props).max(1);
    let fit = src.remaining() / per + 1;
    usize::try_from(el.count).map_or(fit, |c| c.min(fit))
}

/// Fails fast when a binary element of fixed-size records cannot fit.
fn check_fixed_fits<S: Source>(src: &S, el: &Element) -> Result<(), String> {
    if !src.fixed_size()
        || el
            .props
            .iter()
            .any(|p| matches!(p.kind, PropKind::List { .. }))
    {
        return Ok(());
    }
    let per = src.min_record_bytes(&el.props) as u64;
    let need = el.count.saturating_mul(per);
    if need > src.remaining() as u64 {
        return Err(format!(
            "unexpected end of file: header declares {} {} records of {} bytes ({} bytes) but only {} bytes remain{}",
            el.count,
            el.name,
            per,
            need,
            src.remaining(),
            src.suffix()
        ));
    }
    Ok(())
}

fn skip_element<S: Source>(src: &mut S, el: &Element) -> Result<(), String> {
    if el.props.is_empty() || el.count == 0 {
        return Ok(());
    }
    check_fixed_fits(src, el)?;
    for i in 0..el.count {
        for p in &el.props {
            skip_value(src, skip_action(p.kind)).map_err(|e| read_error(src, e, el, i, &p.name))?;
        }
    }
    Ok(())
}

fn read_vertices<S: Source>(
    src: &mut S,
    el: &Element,
    plan: &[Action],
    normals: Option<&mut Vec<[f32; 3]>>,
    uvs: Option<&mut Vec<[f32; 2]>>,
    positions: &mut Vec<[f32; 3]>,
) -> Result<(), String> {
    check_fixed_fits(src, el)?;
    let cap = bounded_capacity(src, el);
    positions.reserve(cap);
    let mut normals = normals;
    if let Some(n) = normals.as_deref_mut() {
        n.reserve(cap);
    }
    let mut uvs = uvs;
    if let Some(n) = uvs.as_deref_mut() {
        n.reserve(cap);
    }
    for i in 0..el.count {
        let mut v = [0f32; 8];
        for (p, &action) in el.props.iter().zip(plan) {
            let r = match action {
                Action::Coord(slot, t) => src.read_f32(t).map(|x| {
                    if let Some(s) = v.get_mut(slot) {
                        *s = x;
                    }
                }),
                other => skip_value(src, other),
            };
            r.map_err(|e| read_error(src, e, el, i, &p.name))?;
        }
        positions.push([v[0], v[1], v[2]]);
        if let Some(n) = normals.as_deref_mut() {
            n.push([v[3], v[4], v[5]]);
        }
        if let Some(n) = uvs.as_deref_mut() {
            n.push([v[6], v[7]]);
        }
    }
    Ok(())
}

fn read_faces<S: Source>(
    src: &mut S,
    el: &Element,
    plan: &[Action],
    vertex_count: u64,
    triangles: &mut Vec<[u32; 3]>,
) -> Result<(), String> {
    triangles.reserve(bounded_capacity(src, el));
    let mut poly: Vec<u32> = Vec::new();
    for i in 0..el.count {
        poly.clear();
        for (p, &action) in el.props.iter().zip(plan) {
            let Action::Indices { count, item } = action else {
                skip_value(src, action).map_err(|e| read_error(src, e, el, i, &p.name))?;
                continue;
            };
            let n = read_count(src, count).map_err(|e| read_error(src, e, el, i, &p.name))?;
            if src.fixed_size() && n.saturating_mul(item.size() as u64) > src.remaining() as u64 {
                return Err(read_error(src, ReadErr::Eof, el, i, &p.name));
            }
            for _ in 0..n {
                let idx = src
                    .read_int(item)
                    .map_err(|e| read_error(src, e, el, i, &p.name))?;
                let v = vertex_index(idx, i, vertex_count)
                    .map_err(|e| format!("{}{e}{}", src.prefix(), src.suffix()))?;
                poly.push(v);
            }
        }
        fan_triangulate(&poly, triangles);
    }
    Ok(())
}

pub(super) fn parse_body<S: Source>(src: &mut S, header: &Header) -> Result<MeshData, String> {
    let mut vertex_el = None;
    let mut face_el = None;
    for (i, el) in header.elements.iter().enumerate() {
        let slot = match el.name.as_str() {
            "vertex" => &mut vertex_el,
            "face" => &mut face_el,
            _ => continue,
        };
        if slot.replace(i).is_some() {
            return Err(format!("duplicate element '{}'", el.name));
        }
    }
    let vertex_idx = vertex_el.ok_or("header has no 'vertex' element")?;
    let vertex = header
        .elements
        .get(vertex_idx)
        .ok_or("internal: bad element index")?;
    if vertex.count > u64::from(u32::MAX) {
        return Err(format!(
            "element vertex {} exceeds the supported {} vertices",
            vertex.count,
            u32::MAX
        ));
    }
    let (vplan, has_normals, has_uvs) = vertex_plan(vertex)?;
    let fplan = match face_el.and_then(|i| header.elements.get(i)) {
        Some(el) => face_plan(el)?,
        None => Vec::new(),
    };

    let mut mesh = MeshData::default();
    let mut normals = has_normals.then(Vec::new);
    let mut uvs = has_uvs.then(Vec::new);
    for (i, el) in header.elements.iter().enumerate() {
        if i == vertex_idx {
            read_vertices(
                src,
                el,
                &vplan,
                normals.as_mut(),
                uvs.as_mut(),
                &mut mesh.positions,
            )?;
        } else if Some(i) == face_el {
            read_faces(src, el, &fplan, vertex.count, &mut mesh.triangles)?;
        } else {
            skip_element(src, el)?;
        }
    }
    mesh.normals = normals;
    mesh.uvs = uvs;
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use crate::scene::ply::parse_ply;
    use crate::scene::ply::tests::{err_msg, HEAD3};

    #[test]
    fn texture_coordinates_are_read_under_each_name() {
        for (u, v) in [("u", "v"), ("s", "t"), ("texture_u", "texture_v")] {
            let src = format!(
                "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n\
                 property float z\nproperty float {u}\nproperty float {v}\nelement face 1\n\
                 property list uchar int vertex_indices\nend_header\n\
                 0 0 0 0.25 0.5\n1 0 0 1 0\n0 1 0 0 1\n3 0 1 2\n"
            );
            let m = crate::scene::ply::parse_ply(src.as_bytes(), "t.ply").unwrap();
            assert_eq!(
                m.uvs,
                Some(vec![[0.25, 0.5], [1.0, 0.0], [0.0, 1.0]]),
                "{u}, {v}"
            );
        }
    }

    #[test]
    fn partial_normals_are_ignored() {
        let src = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                   property float z\nproperty float nx\nproperty float ny\nend_header\n1 2 3 4 5\n";
        let m = parse_ply(src.as_bytes(), "p.ply").unwrap();
        assert_eq!(m.positions, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(m.normals, None);
        assert!(m.triangles.is_empty());
    }

    #[test]
    fn lying_vertex_count_ascii() {
        let src = "ply\nformat ascii 1.0\nelement vertex 4000000000\nproperty float x\n\
                   property float y\nproperty float z\nend_header\n0 0 0\n1 1 1\n";
        let msg = err_msg(src.as_bytes(), "lie.ply");
        assert!(msg.contains("unexpected end of file"), "{msg}");
        assert!(msg.contains("vertex 2 of 4000000000"), "{msg}");
    }

    #[test]
    fn lying_vertex_count_binary() {
        let mut src = b"ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n\
                        property float x\nproperty float y\nproperty float z\nend_header\n"
            .to_vec();
        src.extend_from_slice(&[0u8; 24]);
        let msg = err_msg(&src, "lie.ply");
        assert!(msg.contains("unexpected end of file"), "{msg}");
        assert!(msg.contains("4000000000"), "{msg}");
    }

    #[test]
    fn lying_face_and_list_counts() {
        let src = b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty uchar x\n\
                   property uchar y\nproperty uchar z\nelement face 4000000000\n\
                   property list uint uint vertex_indices\nend_header\n\x01\x02\x03\
                   \x7f\xff\xff\xff\x00\x00\x00\x00";
        let msg = err_msg(src, "lie.ply");
        assert!(msg.contains("unexpected end of file in face 0"), "{msg}");
        let src = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n\
                   property float y\nproperty float z\nelement junk 18446744073709551615\n\
                   property list uint uint stuff\nend_header\n1 2 3 4000000000 1 2\n";
        let msg = err_msg(src.as_bytes(), "lie.ply");
        assert!(
            msg.contains("line 10: unexpected end of file in junk 0"),
            "{msg}"
        );
        // Property-less elements with a huge count are skipped instantly.
        let src = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n\
                   property float y\nproperty float z\nelement empty 18446744073709551615\n\
                   end_header\n1 2 3\n";
        assert_eq!(
            parse_ply(src.as_bytes(), "e.ply").unwrap().positions.len(),
            1
        );
    }

    #[test]
    fn too_many_vertices() {
        let src = "ply\nformat ascii 1.0\nelement vertex 99999999999\nproperty float x\n\
                   property float y\nproperty float z\nend_header\n";
        let msg = err_msg(src.as_bytes(), "big.ply");
        assert!(msg.contains("exceeds"), "{msg}");
    }

    #[test]
    fn index_out_of_range() {
        let src = format!("{HEAD3}0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n");
        let msg = err_msg(src.as_bytes(), "oob.ply");
        assert!(
            msg.contains("line 13: face 0: vertex index 3 out of range"),
            "{msg}"
        );
        let src = format!("{HEAD3}0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n");
        let msg = err_msg(src.as_bytes(), "neg.ply");
        assert!(
            msg.contains("face 0: vertex index -1 out of range"),
            "{msg}"
        );
        // Binary too.
        let mut bin = b"ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty uchar x\n\
                        property uchar y\nproperty uchar z\nelement face 2\n\
                        property list uchar uint vertex_indices\nend_header\n\x01\x02\x03"
            .to_vec();
        bin.extend_from_slice(&[3, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0]);
        bin.extend_from_slice(&[3, 0, 0, 0, 0, 0, 0, 0, 0, 9, 0, 0, 0]);
        let msg = err_msg(&bin, "oob.ply");
        assert!(
            msg.contains("face 1: vertex index 9 out of range (1 vertices)"),
            "{msg}"
        );
    }

    #[test]
    fn point_cloud_without_faces() {
        let src = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                   property float z\nend_header\n1 2 3\n4 5 6\n";
        let m = parse_ply(src.as_bytes(), "pc.ply").unwrap();
        assert_eq!(m.positions.len(), 2);
        assert!(m.triangles.is_empty());
    }
}
