//! Provides the in-memory triangle mesh produced by the file readers, the
//! readers' error type, and the helpers they share (file reading with
//! transparent gzip decompression, fan triangulation, token display).

use std::io::Read;
use std::path::Path;

/// A triangle mesh as read from a file, before transforms.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MeshData {
    pub positions: Vec<[f32; 3]>,
    /// Per-vertex normals, same length as positions, when the file has them.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Triangles (polygons fan-triangulated), indices into positions.
    pub triangles: Vec<[u32; 3]>,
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
}

/// Error returned by the mesh file readers.
#[derive(Debug, thiserror::Error)]
pub enum MeshError {
    /// The file's content is malformed; `message` names the cause and, where
    /// known, the line ("line 12: ...").
    #[error("{path}: {message}")]
    Parse { path: String, message: String },
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        path: String,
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

/// Largest decompressed size accepted from a gzip stream (guards against
/// decompression bombs).
pub(crate) const MAX_DECOMPRESSED_BYTES: u64 = 4 << 30;

/// Gzip magic bytes.
const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// Reads a whole file into memory.
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, MeshError> {
    std::fs::read(path).map_err(|source| MeshError::Io {
        path: path.display().to_string(),
        source,
    })
}

/// Returns `bytes` unchanged, or their decompressed content when they start
/// with the gzip magic bytes (concatenated gzip members are supported).
pub(crate) fn maybe_gunzip<'a>(
    bytes: &'a [u8],
    path: &str,
) -> Result<std::borrow::Cow<'a, [u8]>, MeshError> {
    if !bytes.starts_with(&GZIP_MAGIC) {
        return Ok(std::borrow::Cow::Borrowed(bytes));
    }
    // ISIZE (last four bytes) is the uncompressed size modulo 2^32 of the
    // last member; use it only as a bounded reservation hint (deflate cannot
    // expand more than ~1032:1).
    let hint = bytes
        .len()
        .checked_sub(4)
        .and_then(|start| bytes.get(start..))
        .and_then(|tail| <[u8; 4]>::try_from(tail).ok())
        .map_or(0, |t| u32::from_le_bytes(t) as usize)
        .min(bytes.len().saturating_mul(1032))
        .min(1 << 30);
    let mut out = Vec::with_capacity(hint);
    let mut decoder = flate2::read::MultiGzDecoder::new(bytes).take(MAX_DECOMPRESSED_BYTES + 1);
    decoder
        .read_to_end(&mut out)
        .map_err(|e| MeshError::parse(path, format!("invalid gzip data: {e}")))?;
    if out.len() as u64 > MAX_DECOMPRESSED_BYTES {
        return Err(MeshError::parse(
            path,
            format!("gzip data decompresses to more than {MAX_DECOMPRESSED_BYTES} bytes"),
        ));
    }
    Ok(std::borrow::Cow::Owned(out))
}

/// Printable, single-line, length-limited rendering of an input token for
/// error messages.
pub(crate) fn show(token: &[u8]) -> String {
    const MAX: usize = 40;
    let shown = token.get(..MAX).unwrap_or(token);
    let mut s = shown.escape_ascii().to_string();
    if token.len() > MAX {
        s.push_str("...");
    }
    s
}

/// Appends the fan triangulation of polygon `poly` to `out`; polygons with
/// fewer than three vertices add nothing.
pub(crate) fn fan_triangulate(poly: &[u32], out: &mut Vec<[u32; 3]>) {
    if let Some((&first, rest)) = poly.split_first() {
        for pair in rest.windows(2) {
            out.push([first, pair[0], pair[1]]);
        }
    }
}

/// Parses a decimal integer; also accepts an integral float spelling such
/// as "3.0" or "1e2".
pub(crate) fn parse_int_token(tok: &[u8]) -> Option<i64> {
    let (neg, digits) = match tok.split_first() {
        Some((b'-', rest)) => (true, rest),
        Some((b'+', rest)) => (false, rest),
        _ => (false, tok),
    };
    if !digits.is_empty() && digits.len() <= 18 && digits.iter().all(u8::is_ascii_digit) {
        let v = digits
            .iter()
            .fold(0i64, |acc, &d| acc * 10 + i64::from(d - b'0'));
        return Some(if neg { -v } else { v });
    }
    let f = std::str::from_utf8(tok).ok()?.parse::<f64>().ok()?;
    // 2^63 bounds keep the cast exact.
    (f.is_finite() && f.fract() == 0.0 && f.abs() < 9.223_372_036_854_775e18).then_some(f as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fan_triangulation() {
        let mut out = Vec::new();
        fan_triangulate(&[], &mut out);
        fan_triangulate(&[1], &mut out);
        fan_triangulate(&[1, 2], &mut out);
        assert!(out.is_empty());
        fan_triangulate(&[0, 1, 2, 3, 4], &mut out);
        assert_eq!(out, vec![[0, 1, 2], [0, 2, 3], [0, 3, 4]]);
    }

    #[test]
    fn show_escapes_and_truncates() {
        assert_eq!(show(b"abc"), "abc");
        assert_eq!(show(b"a\nb\xff"), "a\\nb\\xff");
        let long = vec![b'x'; 100];
        assert_eq!(show(&long).len(), 43);
    }

    #[test]
    fn gunzip_passthrough_and_errors() {
        let plain = b"ply\n";
        assert!(matches!(
            maybe_gunzip(plain, "p").unwrap(),
            std::borrow::Cow::Borrowed(_)
        ));
        let err = maybe_gunzip(&[0x1f, 0x8b, 0, 0], "bad.gz").unwrap_err();
        let msg = err.to_string();
        assert!(msg.starts_with("bad.gz: invalid gzip data"), "{msg}");
    }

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
