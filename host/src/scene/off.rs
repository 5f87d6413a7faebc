//! Provides a reader for OFF (Object File Format) polygon meshes, optionally
//! gzip-compressed.
//!
//! Accepted layout: `#` comments anywhere and blank lines; a header keyword
//! `OFF` (also `COFF`, `NOFF`, `CNOFF`, `STOFF` … whose extra per-vertex
//! values are ignored, except that `N` variants supply normals); the counts
//! `nv nf [ne]` on the header line or the next line (also glued to the
//! keyword, as in `OFF8 6 0`); one vertex per line (`x y z ...`); one face per
//! line (`n i0 i1 ... [colour]`). Polygons are fan-triangulated, faces with
//! fewer than three vertices are skipped. Malformed input yields a
//! [`MeshError`], never a panic, and allocations are bounded by the input
//! size.

use std::path::Path;

use super::mesh::{MeshData, MeshError};
use super::mesh_io::{fan_triangulate, load_with, parse_int_token, parse_with, show, vertex_index};

/// Reads an OFF mesh from `path`; gzip-compressed files are detected by
/// their magic bytes and decompressed transparently.
pub fn load_off(path: &Path) -> Result<MeshData, MeshError> {
    load_with(path, parse_plain)
}

/// Parses an OFF mesh from `bytes` (plain or gzip-compressed);
/// `path_for_errors` names the source in error messages.
pub fn parse_off(bytes: &[u8], path_for_errors: &str) -> Result<MeshData, MeshError> {
    parse_with(bytes, path_for_errors, parse_plain)
}

/// Lines of the input with comments stripped and blank lines skipped.
struct Lines<'a> {
    data: &'a [u8],
    pos: usize,
    /// Number of lines consumed so far (1-based number of the last one).
    line_no: usize,
}

impl<'a> Lines<'a> {
    /// Next line with content, as (line number, text without comment).
    fn next_content(&mut self) -> Option<(usize, &'a [u8])> {
        loop {
            let rest = self.data.get(self.pos..).filter(|r| !r.is_empty())?;
            let line = match rest.iter().position(|&b| b == b'\n') {
                Some(i) => {
                    self.pos += i + 1;
                    rest.split_at(i).0
                }
                None => {
                    self.pos = self.data.len();
                    rest
                }
            };
            self.line_no += 1;
            let line = match line.iter().position(|&b| b == b'#') {
                Some(i) => line.split_at(i).0,
                None => line,
            };
            if line.iter().any(|b| !b.is_ascii_whitespace()) {
                return Some((self.line_no, line));
            }
        }
    }

    fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }
}

fn tokens(line: &[u8]) -> impl Iterator<Item = &[u8]> {
    line.split(|b| b.is_ascii_whitespace())
        .filter(|t| !t.is_empty())
}

fn parse_f32(tok: &[u8]) -> Option<f32> {
    std::str::from_utf8(tok).ok()?.parse().ok()
}

/// Per-vertex layout announced by the header keyword.
struct Layout {
    normals: bool,
}

/// Splits a header keyword such as `CNOFF` or `OFF12` into its layout and
/// any count glued to it.
fn parse_keyword(line_no: usize, kw: &[u8]) -> Result<(Layout, Option<&[u8]>), String> {
    let not_off = || {
        format!(
            "line {line_no}: not an OFF file (expected 'OFF' header, found '{}')",
            show(kw)
        )
    };
    let at = kw
        .windows(3)
        .position(|w| w == b"OFF")
        .ok_or_else(not_off)?;
    let (prefix, rest) = kw.split_at(at);
    let suffix = rest.get(3..).unwrap_or_default();
    let glued = if suffix.is_empty() {
        None
    } else if suffix.iter().all(u8::is_ascii_digit) {
        Some(suffix)
    } else {
        return Err(not_off());
    };
    let mut p = prefix;
    p = p.strip_prefix(b"ST").unwrap_or(p);
    p = p.strip_prefix(b"C").unwrap_or(p);
    let normals = p.first() == Some(&b'N');
    p = p.strip_prefix(b"N").unwrap_or(p);
    match p {
        [] => Ok((Layout { normals }, glued)),
        [b'4', ..] | [b'n', ..] => Err(format!(
            "line {line_no}: unsupported OFF variant '{}' (only 3-D vertices are supported)",
            show(kw)
        )),
        _ => Err(not_off()),
    }
}

fn parse_count(line_no: usize, tok: Option<&[u8]>, what: &str) -> Result<u64, String> {
    let tok = tok.ok_or_else(|| format!("line {line_no}: counts line lacks the {what} count"))?;
    std::str::from_utf8(tok)
        .ok()
        .and_then(|s| s.parse::<u64>().ok())
        .ok_or_else(|| format!("line {line_no}: invalid {what} count '{}'", show(tok)))
}

fn parse_plain(data: &[u8]) -> Result<MeshData, String> {
    // Tolerate a UTF-8 byte-order mark written by some text editors.
    let data = data.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(data);
    let mut lines = Lines {
        data,
        pos: 0,
        line_no: 0,
    };
    let (line_no, header) = lines
        .next_content()
        .ok_or("empty file (expected 'OFF' header)")?;
    let mut toks = tokens(header);
    let kw = toks.next().unwrap_or_default();
    let (layout, glued) = parse_keyword(line_no, kw)?;
    let mut counts: Vec<&[u8]> = glued.into_iter().chain(toks).collect();
    let mut counts_line = line_no;
    if counts.first() == Some(&b"BINARY".as_slice()) {
        return Err(format!("line {line_no}: binary OFF is not supported"));
    }
    if counts.is_empty() {
        let (n, line) = lines.next_content().ok_or_else(|| {
            format!(
                "line {}: unexpected end of file before the counts line",
                lines.line_no
            )
        })?;
        counts_line = n;
        counts = tokens(line).collect();
    }
    let mut counts = counts.into_iter();
    let nv = parse_count(counts_line, counts.next(), "vertex")?;
    let nf = parse_count(counts_line, counts.next(), "face")?;
    if nv > u64::from(u32::MAX) {
        return Err(format!(
            "line {counts_line}: {nv} vertices exceed the supported {}",
            u32::MAX
        ));
    }

    let mut mesh = MeshData::default();
    // A vertex line holds at least "0 0 0\n".
    let cap = usize::try_from(nv).map_or(usize::MAX, |n| n.min(lines.remaining() / 6 + 1));
    mesh.positions.reserve(cap);
    let mut normals = layout.normals.then(|| Vec::with_capacity(cap));
    let dims = if layout.normals { 6 } else { 3 };
    for i in 0..nv {
        let (ln, line) = lines.next_content().ok_or_else(|| {
            format!(
                "line {}: unexpected end of file: expected {nv} vertices, found {i}",
                lines.line_no
            )
        })?;
        let mut v = [0f32; 6];
        let mut toks = tokens(line);
        for slot in v.iter_mut().take(dims) {
            let tok = toks.next().ok_or_else(|| {
                format!("line {ln}: vertex {i} has fewer than {dims} coordinates")
            })?;
            *slot = parse_f32(tok).ok_or_else(|| {
                format!(
                    "line {ln}: expected a number, found '{}' in vertex {i}",
                    show(tok)
                )
            })?;
        }
        mesh.positions.push([v[0], v[1], v[2]]);
        if let Some(n) = normals.as_mut() {
            n.push([v[3], v[4], v[5]]);
        }
    }
    mesh.normals = normals;

    // A triangle line holds at least "3 0 0 0\n".
    let cap = usize::try_from(nf).map_or(usize::MAX, |n| n.min(lines.remaining() / 8 + 1));
    mesh.triangles.reserve(cap);
    let mut poly: Vec<u32> = Vec::new();
    for i in 0..nf {
        let (ln, line) = lines.next_content().ok_or_else(|| {
            format!(
                "line {}: unexpected end of file: expected {nf} faces, found {i}",
                lines.line_no
            )
        })?;
        let mut toks = tokens(line);
        let count_tok = toks.next().unwrap_or_default();
        let n = parse_int_token(count_tok)
            .and_then(|n| u64::try_from(n).ok())
            .ok_or_else(|| {
                format!(
                    "line {ln}: invalid vertex count '{}' in face {i}",
                    show(count_tok)
                )
            })?;
        poly.clear();
        for k in 0..n {
            let tok = toks.next().ok_or_else(|| {
                format!("line {ln}: face {i} lists {k} vertex indices, expected {n}")
            })?;
            let idx = parse_int_token(tok).ok_or_else(|| {
                format!(
                    "line {ln}: expected an integer, found '{}' in face {i}",
                    show(tok)
                )
            })?;
            poly.push(vertex_index(idx, i, nv).map_err(|e| format!("line {ln}: {e}"))?);
        }
        // Anything after the indices (a colour) is ignored.
        fan_triangulate(&poly, &mut mesh.triangles);
    }
    Ok(mesh)
}

#[cfg(test)]
mod tests {
    use super::*;
    use flate2::write::GzEncoder;
    use flate2::Compression;
    use proptest::prelude::*;
    use std::io::Write;
    use std::path::PathBuf;

    const CUBE: &str = "# a unit cube\n\
OFF\n\
# counts follow\n\
8 6 12\n\
\n\
0 0 0\n\
1 0 0   # trailing comment\n\
1 1 0\n\
0 1 0\n\
0 0 1\n\
1 0 1\n\
1 1 1\n\
0 1 1\n\
4 0 3 2 1\n\
4 4 5 6 7 255 0 0\n\
4 0 1 5 4 0.5 0.5 0.5 1.0\n\
4 1 2 6 5\n\
4 2 3 7 6\n\
4 3 0 4 7\n";

    fn err_msg(bytes: &[u8], name: &str) -> String {
        match parse_off(bytes, name) {
            Ok(m) => panic!("expected an error, got {m:?}"),
            Err(e) => {
                let msg = e.to_string();
                assert!(msg.starts_with(&format!("{name}: ")), "{msg}");
                assert!(!msg.contains('\n'), "{msg}");
                msg
            }
        }
    }

    fn gzip(bytes: &[u8]) -> Vec<u8> {
        let mut enc = GzEncoder::new(Vec::new(), Compression::default());
        enc.write_all(bytes).unwrap();
        enc.finish().unwrap()
    }

    fn tmp_path(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("meshread-off-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn cube_with_comments_colours_and_quads() {
        let m = parse_off(CUBE.as_bytes(), "cube.off").unwrap();
        assert_eq!(m.positions.len(), 8);
        assert_eq!(m.positions[6], [1.0, 1.0, 1.0]);
        assert_eq!(m.normals, None);
        assert_eq!(m.triangles.len(), 12);
        assert_eq!(&m.triangles[..2], &[[0, 3, 2], [0, 2, 1]]);
        assert_eq!(&m.triangles[2..4], &[[4, 5, 6], [4, 6, 7]]);
        let crlf = CUBE.replace('\n', "\r\n");
        assert_eq!(parse_off(crlf.as_bytes(), "crlf.off").unwrap(), m);
    }

    #[test]
    fn counts_on_header_line_and_glued() {
        let want = parse_off(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n", "a.off").unwrap();
        assert_eq!(want.triangles, vec![[0, 1, 2]]);
        for src in [
            "OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
            "OFF3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
            "OFF 3 1 # comment\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
            "OFF\n3 1\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
            "OFF\n3\t1\t0\n0\t0\t0\n1 0 0\n0 1 0\n\n3 0 1 2",
            "\u{feff}OFF 3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
        ] {
            assert_eq!(parse_off(src.as_bytes(), "b.off").unwrap(), want, "{src:?}");
        }
    }

    #[test]
    fn variants_colours_and_normals() {
        let src = "COFF\n3 1 0\n0 0 0 255 0 0 255\n1 0 0 0 255 0 255\n0 1 0 0 0 255 255\n3 0 1 2\n";
        let m = parse_off(src.as_bytes(), "c.off").unwrap();
        assert_eq!(
            m.positions,
            vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
        );
        assert_eq!(m.normals, None);
        let src = "NOFF\n3 1 0\n0 0 0 0 0 1\n1 0 0 0 0 1\n0 1 0 0 1 0\n3 0 1 2\n";
        let m = parse_off(src.as_bytes(), "n.off").unwrap();
        assert_eq!(
            m.normals,
            Some(vec![[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]])
        );
        let src = "STCNOFF\n1 0 0\n1 2 3 0 0 1 1 1 1 1 0.5 0.5\n";
        let m = parse_off(src.as_bytes(), "stcn.off").unwrap();
        assert_eq!(m.positions, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(m.normals, Some(vec![[0.0, 0.0, 1.0]]));
    }

    #[test]
    fn small_faces_are_skipped_and_polygons_fanned() {
        let src = "OFF\n5 4 0\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n0.5 2 0\n\
                   0\n1 4\n2 0 1\n5 0 1 2 4 3\n";
        let m = parse_off(src.as_bytes(), "p.off").unwrap();
        assert_eq!(m.triangles, vec![[0, 1, 2], [0, 2, 4], [0, 4, 3]]);
    }

    #[test]
    fn non_finite_coordinates_are_kept() {
        let m = parse_off(b"OFF\n1 0 0\nNaN inf -infinity\n", "nf.off").unwrap();
        assert!(m.positions[0][0].is_nan());
        assert_eq!(m.positions[0][1], f32::INFINITY);
        assert_eq!(m.positions[0][2], f32::NEG_INFINITY);
    }

    #[test]
    fn gzip_files_are_detected_by_magic() {
        let gz = tmp_path("cube.off.gz");
        std::fs::write(&gz, gzip(CUBE.as_bytes())).unwrap();
        assert_eq!(load_off(&gz).unwrap().triangles.len(), 12);
        let disguised = tmp_path("cube.off");
        std::fs::write(&disguised, gzip(CUBE.as_bytes())).unwrap();
        assert_eq!(load_off(&disguised).unwrap().triangles.len(), 12);
        let plain = tmp_path("plain.off.gz");
        std::fs::write(&plain, CUBE).unwrap();
        assert_eq!(load_off(&plain).unwrap().triangles.len(), 12);
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let path = tmp_path("nope.off");
        let err = load_off(&path).unwrap_err();
        assert!(matches!(err, MeshError::Io { .. }));
        assert!(err.to_string().contains("nope.off"), "{err}");
    }

    #[test]
    fn header_errors() {
        let cases: &[(&str, &str)] = &[
            ("", "empty file"),
            ("# only a comment\n\n", "empty file"),
            (
                "PLY\n",
                "line 1: not an OFF file (expected 'OFF' header, found 'PLY')",
            ),
            ("3 1 0\n", "line 1: not an OFF file"),
            ("OFFX 1 0 0\n", "line 1: not an OFF file"),
            ("XOFF 1 0 0\n", "line 1: not an OFF file"),
            (
                "4OFF\n1 0 0\n1 2 3 4\n",
                "line 1: unsupported OFF variant '4OFF'",
            ),
            ("nOFF\n4\n1 0 0\n", "unsupported OFF variant"),
            ("OFF BINARY\n", "binary OFF is not supported"),
            (
                "OFF\n",
                "line 1: unexpected end of file before the counts line",
            ),
            ("OFF\nthree 1 0\n", "line 2: invalid vertex count 'three'"),
            ("OFF\n3\n", "line 2: counts line lacks the face count"),
            ("OFF -3 1 0\n", "line 1: invalid vertex count '-3'"),
            ("OFF\n99999999999 0 0\n", "exceed the supported"),
        ];
        for (src, want) in cases {
            let msg = err_msg(src.as_bytes(), "h.off");
            assert!(msg.contains(want), "{src:?}: {msg}");
        }
    }

    #[test]
    fn lying_counts_are_errors_not_allocations() {
        let msg = err_msg(b"OFF\n4000000000 1 0\n0 0 0\n1 1 1\n", "lie.off");
        assert!(
            msg.contains("line 4: unexpected end of file: expected 4000000000 vertices, found 2"),
            "{msg}"
        );
        let msg = err_msg(b"OFF\n1 4000000000 0\n0 0 0\n1 0\n", "lie.off");
        assert!(
            msg.contains("line 4: unexpected end of file: expected 4000000000 faces, found 1"),
            "{msg}"
        );
        let msg = err_msg(
            b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n4000000000 0 1 2\n",
            "lie.off",
        );
        assert!(
            msg.contains("line 6: face 0 lists 3 vertex indices, expected 4000000000"),
            "{msg}"
        );
    }

    #[test]
    fn truncated_files() {
        let full = CUBE.as_bytes();
        let msg = err_msg(&full[..60], "cut.off");
        assert!(
            msg.contains("unexpected end of file: expected 8 vertices"),
            "{msg}"
        );
        let cut = CUBE.rfind("4 3 0 4 7").unwrap();
        let msg = err_msg(&full[..cut], "cut.off");
        assert!(
            msg.contains("line 18: unexpected end of file: expected 6 faces, found 5"),
            "{msg}"
        );
        let msg = err_msg(&full[..cut + 5], "cut.off");
        assert!(
            msg.contains("line 19: face 5 lists 2 vertex indices, expected 4"),
            "{msg}"
        );
    }

    #[test]
    fn bad_tokens_report_the_line() {
        let msg = err_msg(b"OFF\n3 1 0\n0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n", "bad.off");
        assert!(
            msg.contains("line 4: expected a number, found 'x' in vertex 1"),
            "{msg}"
        );
        let msg = err_msg(b"OFF\n3 1 0\n0 0 0\n1 0\n0 1 0\n3 0 1 2\n", "bad.off");
        assert!(
            msg.contains("line 4: vertex 1 has fewer than 3 coordinates"),
            "{msg}"
        );
        let msg = err_msg(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 one 2\n", "bad.off");
        assert!(
            msg.contains("line 6: expected an integer, found 'one' in face 0"),
            "{msg}"
        );
        let msg = err_msg(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\nthree 0 1 2\n", "bad.off");
        assert!(
            msg.contains("line 6: invalid vertex count 'three' in face 0"),
            "{msg}"
        );
        let msg = err_msg(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n-3 0 1 2\n", "bad.off");
        assert!(
            msg.contains("line 6: invalid vertex count '-3' in face 0"),
            "{msg}"
        );
        let msg = err_msg(b"NOFF\n1 0 0\n0 0 0 1 1\n", "bad.off");
        assert!(
            msg.contains("line 3: vertex 0 has fewer than 6 coordinates"),
            "{msg}"
        );
    }

    #[test]
    fn index_out_of_range() {
        let msg = err_msg(
            b"OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 3 2\n",
            "oob.off",
        );
        assert!(
            msg.contains("line 7: face 1: vertex index 3 out of range (3 vertices)"),
            "{msg}"
        );
        let msg = err_msg(b"OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 -1 2\n", "oob.off");
        assert!(
            msg.contains("face 0: vertex index -1 out of range"),
            "{msg}"
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = parse_off(&bytes, "random.off");
        }

        #[test]
        fn random_text_after_header_never_panics(
            body in proptest::collection::vec(
                prop::sample::select(b"0123456789 -.e#\nOFFnaix".to_vec()), 0..256)
        ) {
            let mut bytes = b"OFF\n".to_vec();
            bytes.extend(body);
            let _ = parse_off(&bytes, "random.off");
        }

        #[test]
        fn mutated_files_never_panic(
            gz in any::<bool>(),
            edits in proptest::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 0..8),
            cut in any::<prop::sample::Index>(),
            truncate in any::<bool>(),
        ) {
            let mut bytes = if gz { gzip(CUBE.as_bytes()) } else { CUBE.as_bytes().to_vec() };
            for (at, b) in edits {
                let i = at.index(bytes.len());
                bytes[i] = b;
            }
            if truncate {
                bytes.truncate(cut.index(bytes.len() + 1));
            }
            if let Ok(m) = parse_off(&bytes, "mutated.off") {
                let n = m.positions.len() as u64;
                prop_assert!(m.triangles.iter().flatten().all(|&i| u64::from(i) < n));
            }
        }
    }

    /// The project's committed mesh assets (`assets/meshes`).
    fn assets_dir() -> Option<PathBuf> {
        Some(Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/meshes"))
    }

    #[test]
    fn real_bunny_and_armadillo() {
        let dir = assets_dir().expect("assets/meshes is committed");
        let bunny = load_off(&dir.join("bunny00.off")).unwrap();
        assert_eq!(bunny.positions.len(), 37_706);
        assert_eq!(bunny.triangles.len(), 75_408);
        let armadillo = load_off(&dir.join("armadillo.off")).unwrap();
        assert_eq!(armadillo.positions.len(), 26_002);
        assert_eq!(armadillo.triangles.len(), 52_000);
    }
}
