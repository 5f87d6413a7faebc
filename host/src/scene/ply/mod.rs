//! Provides a reader for PLY triangle meshes: ascii, binary little-endian and
//! binary big-endian bodies, optionally gzip-compressed (`.ply.gz`).
//!
//! Vertex positions come from the `x`, `y`, `z` properties of the `vertex`
//! element (any scalar type), normals from `nx`, `ny`, `nz` when all three are
//! present, and polygons from the `vertex_indices` (or `vertex_index`) list of
//! the `face` element, fan-triangulated. Every other property and element is
//! skipped. Malformed input yields a [`MeshError`], never a panic, and
//! allocations are bounded by what the input could actually hold.
//!
//! The reader is split by stage: `header` parses the header into elements
//! and properties, `source` reads property values from an ascii or binary
//! body, and `body` decodes the `vertex` and `face` elements.

use std::path::Path;

mod body;
mod header;
mod source;

use super::mesh::{MeshData, MeshError};
use super::mesh_io::{load_with, parse_with};
use body::parse_body;
use header::{parse_header, Format};
use source::{Ascii, Binary};

/// Reads a PLY mesh from `path`; gzip-compressed files are detected by their
/// magic bytes and decompressed transparently.
pub fn load_ply(path: &Path) -> Result<MeshData, MeshError> {
    load_with(path, parse_plain)
}

/// Parses a PLY mesh from `bytes` (plain or gzip-compressed);
/// `path_for_errors` names the source in error messages.
pub fn parse_ply(bytes: &[u8], path_for_errors: &str) -> Result<MeshData, MeshError> {
    parse_with(bytes, path_for_errors, parse_plain)
}

/// Parses an uncompressed PLY file; errors are one line without the file name.
fn parse_plain(data: &[u8]) -> Result<MeshData, String> {
    let header = parse_header(data)?;
    let body = data.get(header.body_start..).unwrap_or_default();
    match header.format {
        Format::Ascii => parse_body(&mut Ascii::new(body, header.body_line), &header),
        Format::BinaryLe => parse_body(&mut Binary::<false>::new(body, header.body_start), &header),
        Format::BinaryBe => parse_body(&mut Binary::<true>::new(body, header.body_start), &header),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use flate2::write::GzEncoder;
    use flate2::Compression;
    use proptest::prelude::*;
    use std::io::Write;
    use std::path::PathBuf;

    pub(super) const ASCII: &str = "ply\r
format ascii 1.0\r
comment made by hand\r
obj_info scanner 7\r
element vertex 5\r
property float x\r
property float y\r
property float confidence\r
property double z\r
property uchar red\r
property uchar green\r
property uchar blue\r
property list uchar float texcoord\r
element edge 2\r
property int vertex1\r
property int vertex2\r
property list int int extra\r
element face 3\r
property uchar flags\r
property list uchar int vertex_indices\r
property list uchar float texcoord\r
element material 1\r
property float shininess\r
end_header\r
0 0 0.5 0 255 0 0 2 0.1 0.2\r
1 0 0.5 0 0 255 0 0\r
1 1 0.5 0 0 0 255 1 3\r
0 1 0.5 0 1 2 3 3 1 2 3\r
0.5 0.5 0.5 -1e1 4 5 6 0\r
0 1 2 7 8\r
2 3 0\r
9 4 0 1 2 3 6 0 1 2 3 4 5\r
1 1 3 0\r
0 3 3 2 0 0\r
32.5\r
";

    pub(super) fn tmp_path(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("meshread-ply-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    pub(super) fn err_msg(bytes: &[u8], name: &str) -> String {
        match parse_ply(bytes, name) {
            Ok(m) => panic!("expected an error, got {m:?}"),
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.starts_with(&format!("{name}: ")), "{msg}");
                assert!(!msg.contains('\n'), "{msg}");
                msg
            }
        }
    }

    pub(super) fn gzip(bytes: &[u8]) -> Vec<u8> {
        let mut enc = GzEncoder::new(Vec::new(), Compression::default());
        enc.write_all(bytes).unwrap();
        enc.finish().unwrap()
    }

    #[test]
    fn ascii_with_extra_properties_and_elements() {
        let m = parse_ply(ASCII.as_bytes(), "a.ply").unwrap();
        assert_eq!(
            m.positions,
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.5, 0.5, -10.0]
            ]
        );
        assert_eq!(m.normals, None);
        // Quad fanned into two triangles, the one-index face skipped,
        // the triangle kept.
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [3, 2, 0]]);
        let m2 = parse_ply(ASCII.replace('\r', "").as_bytes(), "a.ply").unwrap();
        assert_eq!(m, m2);
    }

    #[test]
    fn ascii_normals_and_vertex_index_name() {
        let src = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float nx\nproperty float ny\n\
                   property float nz\nproperty short x\nproperty int y\nproperty uint8 z\n\
                   element face 1\nproperty list uint16 uint32 vertex_index\nend_header\n\
                   0 0 1 1 2 3\n0 1 0 4 5 6\n1 0 0 -7 8 9\n3 2 1 0\n";
        let m = parse_ply(src.as_bytes(), "n.ply").unwrap();
        assert_eq!(
            m.positions,
            vec![[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [-7.0, 8.0, 9.0]]
        );
        assert_eq!(
            m.normals,
            Some(vec![[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
        );
        assert_eq!(m.triangles, vec![[2, 1, 0]]);
    }

    #[test]
    fn non_finite_coordinates_are_kept() {
        let src = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                   property float z\nend_header\nnan inf -inf\n1 2 3\n";
        let m = parse_ply(src.as_bytes(), "nf.ply").unwrap();
        assert!(m.positions[0][0].is_nan());
        assert_eq!(m.positions[0][1], f32::INFINITY);
        assert_eq!(m.positions[0][2], f32::NEG_INFINITY);
    }

    /// Writes a binary PLY exercising mixed types, normals, skipped
    /// properties, a skipped element before and after the faces, a quad,
    /// a degenerate face and a ushort/uint list.
    pub(super) fn binary_ply(big_endian: bool) -> Vec<u8> {
        let fmt = if big_endian {
            "binary_big_endian"
        } else {
            "binary_little_endian"
        };
        let mut out = format!(
            "ply\nformat {fmt} 1.0\ncomment binary test\n\
             element vertex 4\nproperty double x\nproperty float y\nproperty float32 z\n\
             property float nx\nproperty float ny\nproperty float nz\n\
             property uchar red\nproperty list uchar int16 junk\nproperty float intensity\n\
             element edge 2\nproperty int vertex1\nproperty int vertex2\n\
             element face 3\nproperty int8 tag\nproperty list ushort uint vertex_indices\n\
             property list uint8 double texcoord\n\
             element material 1\nproperty uchar r\nproperty list int char name\n\
             end_header\n"
        )
        .into_bytes();
        macro_rules! put {
            ($v:expr) => {
                if big_endian {
                    out.extend_from_slice(&$v.to_be_bytes())
                } else {
                    out.extend_from_slice(&$v.to_le_bytes())
                }
            };
        }
        let verts = [
            [0.0f64, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [1.0, 1.0, 0.0],
            [0.0, 1.0, 2.5],
        ];
        for (i, v) in verts.iter().enumerate() {
            put!(v[0]);
            put!(v[1] as f32);
            put!(v[2] as f32);
            put!(0.0f32);
            put!(0.0f32);
            put!(1.0f32);
            put!(200u8);
            put!(i as u8); // junk list of i shorts
            for k in 0..i {
                put!(k as i16);
            }
            put!(0.25f32);
        }
        for e in [[0i32, 1], [1, 2]] {
            put!(e[0]);
            put!(e[1]);
        }
        // face 0: quad with 2 texcoords
        put!(-1i8);
        put!(4u16);
        for i in [0u32, 1, 2, 3] {
            put!(i);
        }
        put!(2u8);
        put!(0.5f64);
        put!(0.5f64);
        // face 1: degenerate (2 indices), skipped
        put!(0i8);
        put!(2u16);
        put!(0u32);
        put!(1u32);
        put!(0u8);
        // face 2: triangle
        put!(5i8);
        put!(3u16);
        for i in [3u32, 1, 0] {
            put!(i);
        }
        put!(0u8);
        // material
        put!(7u8);
        put!(3i32);
        out.extend_from_slice(b"abc");
        out
    }

    pub(super) fn check_binary_mesh(m: &MeshData) {
        assert_eq!(
            m.positions,
            vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 2.5]
            ]
        );
        assert_eq!(m.normals, Some(vec![[0.0, 0.0, 1.0]; 4]));
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 3], [3, 1, 0]]);
    }

    #[test]
    fn binary_little_endian() {
        check_binary_mesh(&parse_ply(&binary_ply(false), "le.ply").unwrap());
    }

    #[test]
    fn binary_big_endian() {
        check_binary_mesh(&parse_ply(&binary_ply(true), "be.ply").unwrap());
    }

    #[test]
    fn binary_with_crlf_header() {
        let bytes = binary_ply(false);
        let split = bytes
            .windows(11)
            .position(|w| w == b"end_header\n")
            .unwrap()
            + 11;
        let (head, body) = bytes.split_at(split);
        let mut crlf = String::from_utf8(head.to_vec())
            .unwrap()
            .replace('\n', "\r\n")
            .into_bytes();
        crlf.extend_from_slice(body);
        check_binary_mesh(&parse_ply(&crlf, "crlf.ply").unwrap());
    }

    #[test]
    fn gzip_files_are_detected_by_magic() {
        let gz = tmp_path("mesh.ply.gz");
        std::fs::write(&gz, gzip(&binary_ply(true))).unwrap();
        check_binary_mesh(&load_ply(&gz).unwrap());
        // Compressed content under a plain name.
        let disguised = tmp_path("disguised.ply");
        std::fs::write(&disguised, gzip(ASCII.as_bytes())).unwrap();
        assert_eq!(load_ply(&disguised).unwrap().triangles.len(), 3);
        // Plain content under a .gz name.
        let plain = tmp_path("plain.ply.gz");
        std::fs::write(&plain, ASCII).unwrap();
        assert_eq!(load_ply(&plain).unwrap().triangles.len(), 3);
        // Concatenated gzip members decode as one stream.
        let bytes = ASCII.as_bytes();
        let (a, b) = bytes.split_at(100);
        let mut multi = gzip(a);
        multi.extend(gzip(b));
        assert_eq!(
            parse_ply(&multi, "multi.ply.gz").unwrap().triangles.len(),
            3
        );
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let path = tmp_path("does-not-exist.ply");
        let err = load_ply(&path).unwrap_err();
        assert!(matches!(err, MeshError::Io { .. }));
        assert!(err.to_string().contains("does-not-exist.ply"), "{err}");
    }

    /// Headers declaring far more vertices or faces than a small file can hold are refused with
    /// one line, ascii or binary, from a file as from memory, without reserving for the
    /// declared counts (a 10^12-vertex reservation would abort the process).
    #[test]
    fn absurd_declared_counts_in_a_small_file_are_refused() {
        let head = |fmt: &str, nv: u64, nf: u64| {
            format!(
                "ply\nformat {fmt} 1.0\nelement vertex {nv}\nproperty float x\n\
                 property float y\nproperty float z\nelement face {nf}\n\
                 property list uchar int vertex_indices\nend_header\n"
            )
        };
        // Zeros either way: ascii "0 0 0" lines, binary zero bytes (empty face lists).
        let ascii = "0 0 0\n".repeat(150).into_bytes();
        let binary = vec![0u8; ascii.len()];
        for (nv, nf, fmt, want) in [
            (1_000_000_000_000, 1, "ascii", "exceeds the supported"),
            (
                4_000_000_000,
                1,
                "ascii",
                "unexpected end of file in vertex",
            ),
            (
                4_000_000_000,
                1,
                "binary_little_endian",
                "header declares 4000000000 vertex",
            ),
            (
                3,
                1_000_000_000_000,
                "ascii",
                "unexpected end of file in face",
            ),
            (
                3,
                1_000_000_000_000,
                "binary_big_endian",
                "unexpected end of file in face",
            ),
        ] {
            let mut bytes = head(fmt, nv, nf).into_bytes();
            bytes.extend(if fmt == "ascii" { &ascii } else { &binary });
            assert!(bytes.len() < 2048, "a small file");
            let msg = err_msg(&bytes, "big.ply");
            assert!(msg.contains(want), "{nv} {nf} {fmt}: {msg}");
            let path = tmp_path("big.ply");
            std::fs::write(&path, &bytes).unwrap();
            let e = load_ply(&path).unwrap_err().to_string();
            assert!(e.contains(want) && !e.contains('\n'), "{e}");
        }
    }

    #[test]
    fn corrupt_gzip_is_an_error() {
        let mut gz = gzip(ASCII.as_bytes());
        gz.truncate(gz.len() / 2);
        let msg = err_msg(&gz, "cut.ply.gz");
        assert!(msg.contains("invalid gzip data"), "{msg}");
    }

    pub(super) const HEAD3: &str = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n\
                         property float y\nproperty float z\nelement face 1\n\
                         property list uchar int vertex_indices\nend_header\n";

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = parse_ply(&bytes, "random.ply");
        }

        #[test]
        fn random_header_prefixed_bytes_never_panic(
            fmt in 0usize..3,
            body in proptest::collection::vec(any::<u8>(), 0..512),
        ) {
            let f = ["ascii", "binary_little_endian", "binary_big_endian"][fmt];
            let mut bytes = format!(
                "ply\nformat {f} 1.0\nelement vertex 3\nproperty float x\nproperty uchar y\n\
                 property double z\nelement face 2\nproperty list uchar int vertex_indices\n\
                 end_header\n"
            )
            .into_bytes();
            bytes.extend(body);
            let _ = parse_ply(&bytes, "random.ply");
        }

        #[test]
        fn mutated_files_never_panic(
            which in 0usize..4,
            edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
            cut in any::<prop::sample::Index>(),
            truncate in any::<bool>(),
        ) {
            let mut bytes = match which {
                0 => ASCII.as_bytes().to_vec(),
                1 => binary_ply(false),
                2 => binary_ply(true),
                _ => gzip(&binary_ply(false)),
            };
            for (at, b) in edits {
                let i = at.index(bytes.len());
                bytes[i] = b;
            }
            if truncate {
                bytes.truncate(cut.index(bytes.len() + 1));
            }
            if let Ok(m) = parse_ply(&bytes, "mutated.ply") {
                let n = m.positions.len() as u64;
                prop_assert!(m.triangles.iter().flatten().all(|&i| u64::from(i) < n));
                if let Some(normals) = &m.normals {
                    prop_assert_eq!(normals.len(), m.positions.len());
                }
            }
        }
    }

    /// The project's committed mesh assets (`assets/meshes`).
    pub(super) fn assets_dir() -> Option<PathBuf> {
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/meshes"))
    }

    #[test]
    fn real_dragon_res4() {
        let dir = assets_dir().expect("assets/meshes is committed");
        let m = load_ply(&dir.join("dragon_vrip_res4.ply.gz")).unwrap();
        assert_eq!(m.triangles.len(), 11_102);
        assert_eq!(m.positions.len(), 5_205);
        assert_eq!(m.normals, None);
    }

    /// Full-resolution dragon (about 1 s in debug builds, 0.2 s in release);
    /// `cargo test --release real_dragon_full -- --nocapture` prints the time.
    #[test]
    fn real_dragon_full_timed() {
        let dir = assets_dir().expect("assets/meshes is committed");
        let start = std::time::Instant::now();
        let m = load_ply(&dir.join("dragon_vrip.ply.gz")).unwrap();
        let elapsed = start.elapsed();
        eprintln!("dragon_vrip.ply.gz loaded in {elapsed:?}");
        assert_eq!(m.triangles.len(), 871_414);
        assert_eq!(m.positions.len(), 437_645);
    }
}
