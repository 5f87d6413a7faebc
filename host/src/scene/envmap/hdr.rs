//! Provides a reader for Radiance RGBE (`.hdr`, `.pic`) images, the other format Mitsuba's
//! `envmap` takes: the header (`#?RADIANCE` or `#?RGBE`, `FORMAT=32-bit_rle_rgbe`), the
//! standard orientation `-Y H +X W`, and scanlines flat or run-length encoded ("new" RLE).
//! Old-style RLE and the XYZE format are refused with a message saying so.

/// A decoded image: width, height and row-major linear RGB, row 0 at the top.
pub(crate) struct HdrImage {
    pub width: usize,
    pub height: usize,
    pub rgb: Vec<[f32; 3]>,
}

/// Decodes `bytes`; the error is the cause (the caller names the file).
pub(crate) fn decode_hdr(bytes: &[u8]) -> Result<HdrImage, String> {
    let mut pos = 0;
    let mut line = || -> Option<&[u8]> {
        let rest = bytes.get(pos..)?;
        let end = rest.iter().position(|&b| b == b'\n')?;
        pos += end + 1;
        Some(&rest[..end])
    };
    let magic = line().ok_or("not a Radiance HDR file (no header)")?;
    if !(magic.starts_with(b"#?RADIANCE") || magic.starts_with(b"#?RGBE")) {
        return Err("not a Radiance HDR file (no #?RADIANCE or #?RGBE line)".into());
    }
    loop {
        let l = line().ok_or("truncated header")?;
        if l.is_empty() {
            break;
        }
        if let Some(f) = l.strip_prefix(b"FORMAT=") {
            if f != b"32-bit_rle_rgbe" {
                return Err(format!(
                    "unsupported FORMAT={} (only 32-bit_rle_rgbe)",
                    String::from_utf8_lossy(f)
                ));
            }
        }
    }
    let res = line().ok_or("no resolution line")?;
    let res = String::from_utf8_lossy(res);
    let parts: Vec<&str> = res.split_whitespace().collect();
    let (height, width) = match parts.as_slice() {
        ["-Y", h, "+X", w] => (h.parse::<usize>().ok(), w.parse::<usize>().ok()),
        _ => {
            return Err(format!(
                "unsupported resolution line {res:?} (only \"-Y H +X W\")"
            ))
        }
    };
    let (Some(height), Some(width)) = (height, width) else {
        return Err(format!("bad resolution line {res:?}"));
    };
    let n = width
        .checked_mul(height)
        .filter(|&n| n > 0 && n <= crate::film::exr::MAX_TEXELS)
        .ok_or_else(|| format!("bad image size {width}x{height}"))?;
    let data = &bytes[pos..];
    let mut at = 0usize;
    let mut rgbe = vec![[0u8; 4]; n];
    let short = || "truncated pixel data".to_string();
    for y in 0..height {
        let row = &mut rgbe[y * width..(y + 1) * width];
        let head = data.get(at..at + 4).ok_or_else(short)?;
        let rle = (8..=0x7fff).contains(&width) && head[0] == 2 && head[1] == 2 && head[2] < 128;
        if !rle {
            if head[0] == 1 && head[1] == 1 && head[2] == 1 {
                return Err("old-style run-length encoding is not supported".into());
            }
            for px in row.iter_mut() {
                let p = data.get(at..at + 4).ok_or_else(short)?;
                px.copy_from_slice(p);
                at += 4;
            }
            continue;
        }
        if (usize::from(head[2]) << 8 | usize::from(head[3])) != width {
            return Err(format!("scanline {y}: wrong run-length width"));
        }
        at += 4;
        for c in 0..4 {
            let mut x = 0;
            while x < width {
                let count = *data.get(at).ok_or_else(short)?;
                at += 1;
                if count > 128 {
                    let run = usize::from(count - 128);
                    let v = *data.get(at).ok_or_else(short)?;
                    at += 1;
                    if x + run > width {
                        return Err(format!("scanline {y}: run past the end of the line"));
                    }
                    for px in &mut row[x..x + run] {
                        px[c] = v;
                    }
                    x += run;
                } else {
                    let run = usize::from(count);
                    if run == 0 || x + run > width {
                        return Err(format!("scanline {y}: bad run length"));
                    }
                    let src = data.get(at..at + run).ok_or_else(short)?;
                    for (px, &v) in row[x..x + run].iter_mut().zip(src) {
                        px[c] = v;
                    }
                    at += run;
                    x += run;
                }
            }
        }
    }
    let rgb = rgbe
        .into_iter()
        .map(|[r, g, b, e]| {
            if e == 0 {
                [0.0; 3]
            } else {
                // (mantissa + 0.5) / 256 * 2^(e - 128), as Radiance's colr_color.
                let f = 2f32.powi(i32::from(e) - 136);
                [r, g, b].map(|m| (f32::from(m) + 0.5) * f)
            }
        })
        .collect();
    Ok(HdrImage { width, height, rgb })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Encodes one value per pixel as RGBE (exact for these values: mantissas < 256 with
    /// the +0.5 rounding of the decoder taken off).
    fn rgbe(v: [f32; 3]) -> [u8; 4] {
        let m = v[0].max(v[1]).max(v[2]);
        if m < 1e-32 {
            return [0; 4];
        }
        let e = m.log2().floor() as i32 + 1;
        let f = 2f32.powi(8 - e);
        let q = v.map(|c| (c * f - 0.5).round().clamp(0.0, 255.0) as u8);
        [q[0], q[1], q[2], (e + 128) as u8]
    }

    fn header(w: usize, h: usize) -> Vec<u8> {
        format!("#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y {h} +X {w}\n").into_bytes()
    }

    /// A flat and a run-length-encoded file of the same 9x2 image decode to the same texels,
    /// each within the RGBE quantisation (1/256 relative) of the original, row 0 first.
    #[test]
    fn flat_and_run_length_files_decode_alike() {
        let (w, h) = (9, 2);
        let img: Vec<[f32; 3]> = (0..w * h)
            .map(|i| {
                [
                    1.0 + i as f32,
                    0.25 * (i % 3) as f32,
                    if i < 5 { 7.0 } else { 0.5 },
                ]
            })
            .collect();
        let px: Vec<[u8; 4]> = img.iter().map(|&v| rgbe(v)).collect();
        let mut flat = header(w, h);
        for p in &px {
            flat.extend_from_slice(p);
        }
        let mut rle = header(w, h);
        for y in 0..h {
            rle.extend_from_slice(&[2, 2, 0, w as u8]);
            for c in 0..4 {
                let row: Vec<u8> = px[y * w..(y + 1) * w].iter().map(|p| p[c]).collect();
                // A literal run of the first 4, then the rest as one literal run.
                rle.push(4);
                rle.extend_from_slice(&row[..4]);
                rle.push((w - 4) as u8);
                rle.extend_from_slice(&row[4..]);
            }
        }
        let a = decode_hdr(&flat).unwrap();
        let b = decode_hdr(&rle).unwrap();
        assert_eq!((a.width, a.height), (w, h));
        assert_eq!(a.rgb, b.rgb);
        for (got, want) in a.rgb.iter().zip(&img) {
            for c in 0..3 {
                assert!(
                    (got[c] - want[c]).abs() <= want[0].max(want[1]).max(want[2]) / 256.0,
                    "{got:?} vs {want:?}"
                );
            }
        }
        // A run (count > 128) repeats one value.
        let mut runs = header(8, 1);
        runs.extend_from_slice(&[2, 2, 0, 8]);
        for v in [128u8, 64, 32, 129] {
            runs.extend_from_slice(&[128 + 8, v]);
        }
        let r = decode_hdr(&runs).unwrap();
        let want = (128.5 / 256.0) * 2.0;
        assert!(r.rgb.iter().all(|p| (p[0] - want).abs() < 1e-6));
    }

    /// Bad files are one-line errors saying what is wrong, never a panic: no magic, XYZE,
    /// a flipped orientation, truncated data.
    #[test]
    fn bad_files_say_why() {
        for (bytes, what) in [
            (b"P6\n".to_vec(), "not a Radiance"),
            (
                b"#?RADIANCE\nFORMAT=32-bit_rle_xyze\n\n-Y 1 +X 1\n\0\0\0\0".to_vec(),
                "FORMAT",
            ),
            (b"#?RADIANCE\n\n+Y 1 +X 1\n\0\0\0\0".to_vec(), "resolution"),
            (b"#?RADIANCE\n\n-Y 2 +X 2\n\0\0\0".to_vec(), "truncated"),
        ] {
            let e = decode_hdr(&bytes).err().unwrap();
            assert!(e.contains(what) && !e.contains('\n'), "{e}");
        }
    }
}
