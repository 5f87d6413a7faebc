//! Provides the helpers the PLY and OFF mesh readers share: file reading
//! with transparent gzip decompression, the `load`/`parse` entry points that
//! attach the file name to errors, vertex-index checks, fan triangulation,
//! integer tokens and token display for messages.

use std::io::Read;
use std::path::Path;

use super::mesh::{MeshData, MeshError};

/// Reads the mesh at `path` with `parse_plain` (a reader of uncompressed bytes whose errors are
/// one line without the file name); gzip-compressed files are detected by their magic bytes and
/// decompressed transparently.
pub(crate) fn load_with(
    path: &Path,
    parse_plain: fn(&[u8]) -> Result<MeshData, String>,
) -> Result<MeshData, MeshError> {
    let bytes = read_file(path)?;
    parse_with(&bytes, &path.display().to_string(), parse_plain)
}

/// Parses a mesh from `bytes` (plain or gzip-compressed) with `parse_plain`;
/// `path_for_errors` names the source in error messages.
pub(crate) fn parse_with(
    bytes: &[u8],
    path_for_errors: &str,
    parse_plain: fn(&[u8]) -> Result<MeshData, String>,
) -> Result<MeshData, MeshError> {
    let data = maybe_gunzip(bytes, path_for_errors)?;
    parse_plain(&data).map_err(|message| MeshError::parse(path_for_errors, message))
}

/// Vertex index `idx` of face `face` as a `u32`, if it names one of `vertex_count` vertices;
/// otherwise the message (without location) saying it is out of range.
pub(crate) fn vertex_index(idx: i64, face: u64, vertex_count: u64) -> Result<u32, String> {
    match u32::try_from(idx) {
        Ok(v) if u64::from(v) < vertex_count => Ok(v),
        _ => Err(format!(
            "face {face}: vertex index {idx} out of range ({vertex_count} vertices)"
        )),
    }
}

/// Largest decompressed size accepted from a gzip stream (guards against
/// decompression bombs).
pub(crate) const MAX_DECOMPRESSED_BYTES: u64 = 4 << 30;

/// Gzip magic bytes.
const GZIP_MAGIC: [u8; 2] = [0x1f, 0x8b];

/// Reads a whole regular file into memory, refusing directories, devices and FIFOs before
/// opening them (see [`super::input`]).
pub(crate) fn read_file(path: &Path) -> Result<Vec<u8>, MeshError> {
    super::input::read_regular(path).map_err(|source| MeshError::Io {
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

    /// The PLY and OFF readers refuse a symlink to `/dev/zero` (which would be read until
    /// memory runs out) before reading, naming the link and the kind of file; a symlink to a
    /// regular mesh file reads as the file does.
    #[cfg(unix)]
    #[test]
    fn links_to_devices_are_refused_and_links_to_files_are_read() {
        let dir = tempfile::tempdir().unwrap();
        let off = dir.path().join("tri.off");
        std::fs::write(&off, "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n").unwrap();
        let link = dir.path().join("link.off");
        std::os::unix::fs::symlink(&off, &link).unwrap();
        assert_eq!(
            crate::scene::off::load_off(&link).unwrap(),
            crate::scene::off::load_off(&off).unwrap()
        );
        for name in ["zero.ply", "zero.off"] {
            let zero = dir.path().join(name);
            std::os::unix::fs::symlink("/dev/zero", &zero).unwrap();
            let e = if name.ends_with(".ply") {
                crate::scene::ply::load_ply(&zero)
            } else {
                crate::scene::off::load_off(&zero)
            }
            .unwrap_err();
            assert!(matches!(e, MeshError::Io { .. }), "{e:?}");
            assert_eq!(
                e.to_string(),
                format!(
                    "{}: not a regular file (a character device)",
                    zero.display()
                )
            );
        }
    }

    #[test]
    fn vertex_indices_are_checked_against_the_count() {
        assert_eq!(vertex_index(2, 0, 3), Ok(2));
        assert_eq!(
            vertex_index(3, 1, 3),
            Err("face 1: vertex index 3 out of range (3 vertices)".to_string())
        );
        assert!(vertex_index(-1, 0, 3).is_err());
        assert!(vertex_index(i64::from(u32::MAX) + 1, 0, u64::MAX).is_err());
    }
}
