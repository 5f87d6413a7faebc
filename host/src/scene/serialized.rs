//! Provides Mitsuba's `serialized` mesh format (versions 3 and 4, as Mitsuba 3's
//! `src/shapes/serialized.cpp` reads them): a little-endian header (`0x041C`, version), then a
//! zlib stream with flags, the shape name (version 4), vertex and triangle counts, positions,
//! normals, texture coordinates, colours and `u32` triangle indices; several meshes are
//! concatenated and indexed by a dictionary of offsets at the end of the file.

use std::io::Read;
use std::path::Path;

use super::input::read_regular;
use super::mesh::{MeshData, MeshError};

/// The format identifier at the start of every mesh.
const MAGIC: u16 = 0x041C;
/// Flag: per-vertex normals follow the positions.
const HAS_NORMALS: u32 = 0x0001;
/// Flag: per-vertex texture coordinates follow.
const HAS_TEXCOORDS: u32 = 0x0002;
/// Flag: per-vertex colours follow (read and dropped, as Mitsuba does).
const HAS_COLORS: u32 = 0x0008;
/// Flag: the data is in double precision.
const DOUBLE_PRECISION: u32 = 0x2000;

/// Reads mesh `shape_index` of the serialized file `path`.
pub fn load_serialized(path: &Path, shape_index: u32) -> Result<MeshData, MeshError> {
    let shown = path.display().to_string();
    let bytes = read_regular(path).map_err(|source| MeshError::Io {
        path: shown.clone(),
        source,
    })?;
    parse_serialized(&bytes, shape_index, &shown)
}

/// Parses mesh `shape_index` of a serialized file's bytes; `shown` names it in errors.
pub fn parse_serialized(
    bytes: &[u8],
    shape_index: u32,
    shown: &str,
) -> Result<MeshData, MeshError> {
    let bad = |m: String| MeshError::parse(shown, m);
    let u16_at = |at: usize| -> Option<u16> {
        Some(u16::from_le_bytes(bytes.get(at..at + 2)?.try_into().ok()?))
    };
    let (magic, version) = (u16_at(0), u16_at(2));
    if magic != Some(MAGIC) {
        return Err(bad(
            "not a Mitsuba serialized mesh (bad format identifier)".into()
        ));
    }
    let version = version.unwrap_or(0);
    if version != 3 && version != 4 {
        return Err(bad(format!(
            "serialized version {version} is not supported (supported: 3, 4)"
        )));
    }
    let start = if shape_index == 0 {
        0usize
    } else {
        let n = bytes.len();
        let count = n
            .checked_sub(4)
            .and_then(|at| bytes.get(at..at + 4))
            .map(|b| u32::from_le_bytes(b.try_into().unwrap_or([0; 4])))
            .ok_or_else(|| bad("truncated offset dictionary".into()))?;
        if shape_index >= count {
            return Err(bad(format!(
                "shape_index {shape_index} is out of range (the file has {count} meshes)"
            )));
        }
        let k = u64::from(count - shape_index);
        let offset = if version == 4 {
            (n as u64)
                .checked_sub(8 * k + 4)
                .and_then(|at| bytes.get(at as usize..at as usize + 8))
                .map(|b| u64::from_le_bytes(b.try_into().unwrap_or([0; 8])))
        } else {
            (n as u64)
                .checked_sub(4 * (k + 1))
                .and_then(|at| bytes.get(at as usize..at as usize + 4))
                .map(|b| u64::from(u32::from_le_bytes(b.try_into().unwrap_or([0; 4]))))
        };
        let offset = offset.ok_or_else(|| bad("truncated offset dictionary".into()))?;
        usize::try_from(offset)
            .ok()
            .filter(|&o| o < n)
            .ok_or_else(|| bad(format!("mesh offset {offset} is past the end of the file")))?
    };
    if u16_at(start) != Some(MAGIC) || u16_at(start + 2) != Some(version) {
        return Err(bad(format!("mesh {shape_index} has a bad header")));
    }
    let mut z = flate2::read::ZlibDecoder::new(&bytes[start + 4..]);
    let mut r = Reader { z: &mut z, shown };
    let flags = r.u32()?;
    if version == 4 {
        // The shape's name, NUL-terminated.
        let mut len = 0;
        while r.u8()? != 0 {
            len += 1;
            if len > 1 << 16 {
                return Err(bad("shape name longer than 64 KiB".into()));
            }
        }
    }
    let vertices = r.u64()?;
    let faces = r.u64()?;
    // Every vertex needs at least 12 bytes and every face 12: a count the file cannot hold is
    // refused before anything is allocated.
    let limit = (bytes.len() as u64).saturating_mul(1032);
    if vertices.saturating_mul(12) > limit || faces.saturating_mul(12) > limit {
        return Err(bad(format!(
            "{vertices} vertices and {faces} triangles do not fit in the file"
        )));
    }
    let (nv, nf) = (vertices as usize, faces as usize);
    let double = flags & DOUBLE_PRECISION != 0;
    let positions = r.vec3s(nv, double)?;
    let normals = if flags & HAS_NORMALS != 0 {
        Some(r.vec3s(nv, double)?)
    } else {
        None
    };
    let uvs = if flags & HAS_TEXCOORDS != 0 {
        let mut uv = Vec::with_capacity(nv);
        for _ in 0..nv {
            uv.push([r.float(double)?, r.float(double)?]);
        }
        Some(uv)
    } else {
        None
    };
    if flags & HAS_COLORS != 0 {
        r.vec3s(nv, double)?;
    }
    let mut triangles = Vec::with_capacity(nf);
    for i in 0..nf {
        let t = [r.u32()?, r.u32()?, r.u32()?];
        if t.iter().any(|&v| v as usize >= nv) {
            return Err(bad(format!(
                "triangle {i} has a vertex index out of range ({nv} vertices)"
            )));
        }
        triangles.push(t);
    }
    Ok(MeshData {
        positions,
        normals,
        triangles,
        uvs,
    })
}

/// Little-endian reads from the decompressed stream.
struct Reader<'a, R: Read> {
    z: &'a mut R,
    shown: &'a str,
}

impl<R: Read> Reader<'_, R> {
    fn bytes<const N: usize>(&mut self) -> Result<[u8; N], MeshError> {
        let mut b = [0u8; N];
        self.z.read_exact(&mut b).map_err(|e| {
            MeshError::parse(
                self.shown,
                format!("compressed data truncated or corrupt ({e})"),
            )
        })?;
        Ok(b)
    }
    fn u8(&mut self) -> Result<u8, MeshError> {
        Ok(self.bytes::<1>()?[0])
    }
    fn u32(&mut self) -> Result<u32, MeshError> {
        Ok(u32::from_le_bytes(self.bytes()?))
    }
    fn u64(&mut self) -> Result<u64, MeshError> {
        Ok(u64::from_le_bytes(self.bytes()?))
    }
    fn float(&mut self, double: bool) -> Result<f32, MeshError> {
        Ok(if double {
            f64::from_le_bytes(self.bytes()?) as f32
        } else {
            f32::from_le_bytes(self.bytes()?)
        })
    }
    fn vec3s(&mut self, n: usize, double: bool) -> Result<Vec<[f32; 3]>, MeshError> {
        let mut v = Vec::with_capacity(n);
        for _ in 0..n {
            v.push([
                self.float(double)?,
                self.float(double)?,
                self.float(double)?,
            ]);
        }
        Ok(v)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use std::io::Write;

    /// A version 4 file of the meshes `meshes` (single precision, normals and uvs when given).
    pub(crate) fn write_v4(meshes: &[MeshData]) -> Vec<u8> {
        let mut out = Vec::new();
        let mut offsets = Vec::new();
        for m in meshes {
            offsets.push(out.len() as u64);
            out.extend(MAGIC.to_le_bytes());
            out.extend(4u16.to_le_bytes());
            let mut body = Vec::new();
            let flags = u32::from(m.normals.is_some()) * HAS_NORMALS
                + u32::from(m.uvs.is_some()) * HAS_TEXCOORDS
                + 0x1000;
            body.extend(flags.to_le_bytes());
            body.extend(b"mesh\0");
            body.extend((m.positions.len() as u64).to_le_bytes());
            body.extend((m.triangles.len() as u64).to_le_bytes());
            let f =
                |body: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| body.extend(x.to_le_bytes()));
            m.positions.iter().for_each(|p| f(&mut body, p));
            if let Some(n) = &m.normals {
                n.iter().for_each(|p| f(&mut body, p));
            }
            if let Some(uv) = &m.uvs {
                uv.iter().for_each(|p| f(&mut body, p));
            }
            for t in &m.triangles {
                t.iter().for_each(|i| body.extend(i.to_le_bytes()));
            }
            let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
            z.write_all(&body).unwrap();
            out.extend(z.finish().unwrap());
        }
        for o in &offsets {
            out.extend(o.to_le_bytes());
        }
        out.extend((meshes.len() as u32).to_le_bytes());
        out
    }

    fn quad(z: f32) -> MeshData {
        MeshData {
            positions: vec![[0.0, 0.0, z], [1.0, 0.0, z], [1.0, 1.0, z], [0.0, 1.0, z]],
            normals: Some(vec![[0.0, 0.0, 1.0]; 4]),
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            uvs: Some(vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]),
        }
    }

    /// Each mesh of a two-mesh file reads back as written, by its `shape_index`; an index past
    /// the end is an error naming the count.
    #[test]
    fn serialized_meshes_read_back_by_index() {
        let a = quad(0.0);
        let mut b = quad(2.0);
        b.normals = None;
        let bytes = write_v4(&[a.clone(), b.clone()]);
        assert_eq!(parse_serialized(&bytes, 0, "t").unwrap(), a);
        assert_eq!(parse_serialized(&bytes, 1, "t").unwrap(), b);
        let e = parse_serialized(&bytes, 2, "t").unwrap_err().to_string();
        assert!(e.contains("out of range (the file has 2 meshes)"), "{e}");
    }

    /// Truncated, corrupted and random inputs are errors, never panics (fixed-seed cases).
    #[test]
    fn damaged_serialized_files_are_errors_not_panics() {
        let good = write_v4(&[quad(0.0), quad(1.0)]);
        let mut rng = crate::test_rng::Rng::new(7);
        let mut below = |n: u64| if n == 0 { 0 } else { rng.next_u64() % n };
        for case in 0..2000 {
            let mut b = good.clone();
            match case % 3 {
                0 => b.truncate(below(b.len() as u64) as usize),
                1 => {
                    for _ in 0..1 + below(4) {
                        let i = below(b.len() as u64) as usize;
                        b[i] = below(256) as u8;
                    }
                }
                _ => {
                    b = (0..below(64)).map(|_| below(256) as u8).collect();
                    if case % 2 == 0 && b.len() > 4 {
                        b[..4].copy_from_slice(&[0x1C, 0x04, 4, 0]);
                    }
                }
            }
            let _ = parse_serialized(&b, (case % 2) as u32, "t");
        }
    }
}
