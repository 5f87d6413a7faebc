//! Provides the byte sources of a PLY body: whitespace-separated ascii
//! tokens with line numbers, and fixed-size binary values of either
//! endianness, behind one [`Source`] trait.

use super::header::{PropKind, Property, Scalar};
use crate::scene::mesh_io::{parse_int_token, show};

/// Why a value could not be read.
pub(super) enum ReadErr {
    Eof,
    Invalid(String),
}

/// A stream of PLY property values, ascii or binary.
pub(super) trait Source {
    /// Reads a value of type `ty` as `f32`.
    fn read_f32(&mut self, ty: Scalar) -> Result<f32, ReadErr>;
    /// Reads an integer of type `ty`.
    fn read_int(&mut self, ty: Scalar) -> Result<i64, ReadErr>;
    /// Skips `n` values of type `ty`.
    fn skip(&mut self, ty: Scalar, n: u64) -> Result<(), ReadErr>;
    /// Bytes left in the body.
    fn remaining(&self) -> usize;
    /// Fewest bytes one instance of an element with `props` can occupy.
    fn min_record_bytes(&self, props: &[Property]) -> usize;
    /// Whether records of fixed-size properties occupy exactly
    /// `min_record_bytes` (true for binary bodies).
    fn fixed_size(&self) -> bool;
    /// Location prefix for messages, such as "line 12: ".
    fn prefix(&self) -> String;
    /// Location suffix for messages, such as " at byte 123".
    fn suffix(&self) -> String;
}

fn is_ws(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\n' | b'\r' | 0x0b | 0x0c)
}

/// Whitespace-separated tokens over the ascii body, with line tracking.
pub(super) struct Ascii<'a> {
    data: &'a [u8],
    pos: usize,
    /// Line at the scan position.
    line: usize,
    /// Line of the last token returned (what messages report).
    tok_line: usize,
}

impl<'a> Ascii<'a> {
    /// A source over the body `data`, whose first line is line `line` of the file.
    pub(super) fn new(data: &'a [u8], line: usize) -> Self {
        Ascii {
            data,
            pos: 0,
            line,
            tok_line: line,
        }
    }

    fn token(&mut self) -> Option<&'a [u8]> {
        let data = self.data;
        let mut p = self.pos;
        while let Some(&b) = data.get(p) {
            if b == b'\n' {
                self.line += 1;
            } else if !is_ws(b) {
                break;
            }
            p += 1;
        }
        let start = p;
        while let Some(&b) = data.get(p) {
            if is_ws(b) {
                break;
            }
            p += 1;
        }
        self.pos = p;
        if start == p {
            None
        } else {
            self.tok_line = self.line;
            data.get(start..p)
        }
    }
}

impl Source for Ascii<'_> {
    fn read_f32(&mut self, _ty: Scalar) -> Result<f32, ReadErr> {
        let tok = self.token().ok_or(ReadErr::Eof)?;
        std::str::from_utf8(tok)
            .ok()
            .and_then(|s| s.parse::<f32>().ok())
            .ok_or_else(|| ReadErr::Invalid(format!("expected a number, found '{}'", show(tok))))
    }

    fn read_int(&mut self, _ty: Scalar) -> Result<i64, ReadErr> {
        let tok = self.token().ok_or(ReadErr::Eof)?;
        parse_int_token(tok)
            .ok_or_else(|| ReadErr::Invalid(format!("expected an integer, found '{}'", show(tok))))
    }

    fn skip(&mut self, _ty: Scalar, n: u64) -> Result<(), ReadErr> {
        for _ in 0..n {
            self.token().ok_or(ReadErr::Eof)?;
        }
        Ok(())
    }

    fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    fn min_record_bytes(&self, props: &[Property]) -> usize {
        // Each value is at least one character plus a separator.
        2 * props.len()
    }

    fn fixed_size(&self) -> bool {
        false
    }

    fn prefix(&self) -> String {
        format!("line {}: ", self.tok_line)
    }

    fn suffix(&self) -> String {
        String::new()
    }
}

/// Binary body; `BE` selects big-endian.
pub(super) struct Binary<'a, const BE: bool> {
    data: &'a [u8],
    pos: usize,
    /// Offset of the body within the file, for messages.
    base: usize,
}

impl<'a, const BE: bool> Binary<'a, BE> {
    /// A source over the body `data`, which starts at byte `base` of the file.
    pub(super) fn new(data: &'a [u8], base: usize) -> Self {
        Binary { data, pos: 0, base }
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], ReadErr> {
        let end = self.pos.checked_add(N).ok_or(ReadErr::Eof)?;
        let bytes = self.data.get(self.pos..end).ok_or(ReadErr::Eof)?;
        let arr = <[u8; N]>::try_from(bytes).map_err(|_| ReadErr::Eof)?;
        self.pos = end;
        Ok(arr)
    }
}

macro_rules! read_as {
    ($self:ident, $t:ty, $n:literal) => {{
        let b = $self.take::<$n>()?;
        if BE {
            <$t>::from_be_bytes(b)
        } else {
            <$t>::from_le_bytes(b)
        }
    }};
}

impl<const BE: bool> Source for Binary<'_, BE> {
    fn read_f32(&mut self, ty: Scalar) -> Result<f32, ReadErr> {
        Ok(match ty {
            Scalar::I8 => f32::from(read_as!(self, i8, 1)),
            Scalar::U8 => f32::from(read_as!(self, u8, 1)),
            Scalar::I16 => f32::from(read_as!(self, i16, 2)),
            Scalar::U16 => f32::from(read_as!(self, u16, 2)),
            Scalar::I32 => read_as!(self, i32, 4) as f32,
            Scalar::U32 => read_as!(self, u32, 4) as f32,
            Scalar::F32 => read_as!(self, f32, 4),
            Scalar::F64 => read_as!(self, f64, 8) as f32,
        })
    }

    fn read_int(&mut self, ty: Scalar) -> Result<i64, ReadErr> {
        Ok(match ty {
            Scalar::I8 => i64::from(read_as!(self, i8, 1)),
            Scalar::U8 => i64::from(read_as!(self, u8, 1)),
            Scalar::I16 => i64::from(read_as!(self, i16, 2)),
            Scalar::U16 => i64::from(read_as!(self, u16, 2)),
            Scalar::I32 => i64::from(read_as!(self, i32, 4)),
            Scalar::U32 => i64::from(read_as!(self, u32, 4)),
            Scalar::F32 | Scalar::F64 => {
                // The header check keeps floats out of counts and indices;
                // stay total anyway.
                let f = if ty == Scalar::F32 {
                    f64::from(read_as!(self, f32, 4))
                } else {
                    read_as!(self, f64, 8)
                };
                if f.is_finite() && f.fract() == 0.0 && f.abs() < 9.223_372_036_854_775e18 {
                    f as i64
                } else {
                    return Err(ReadErr::Invalid(format!("expected an integer, found {f}")));
                }
            }
        })
    }

    fn skip(&mut self, ty: Scalar, n: u64) -> Result<(), ReadErr> {
        let bytes = usize::try_from(n)
            .ok()
            .and_then(|n| n.checked_mul(ty.size()))
            .ok_or(ReadErr::Eof)?;
        if bytes > self.remaining() {
            return Err(ReadErr::Eof);
        }
        self.pos += bytes;
        Ok(())
    }

    fn remaining(&self) -> usize {
        self.data.len().saturating_sub(self.pos)
    }

    fn min_record_bytes(&self, props: &[Property]) -> usize {
        props
            .iter()
            .map(|p| match p.kind {
                PropKind::Scalar(t) => t.size(),
                PropKind::List { count, .. } => count.size(),
            })
            .sum()
    }

    fn fixed_size(&self) -> bool {
        true
    }

    fn prefix(&self) -> String {
        String::new()
    }

    fn suffix(&self) -> String {
        format!(" at byte {}", self.base + self.pos)
    }
}

#[cfg(test)]
mod tests {
    use crate::scene::ply::parse_ply;
    use crate::scene::ply::tests::{binary_ply, err_msg, HEAD3};

    #[test]
    fn truncated_ascii_and_binary() {
        let src = format!("{HEAD3}0 0 0\n1 0 0\n0 1 0\n3 0 1");
        let msg = err_msg(src.as_bytes(), "cut.ply");
        assert!(
            msg.contains(
                "line 13: unexpected end of file in face 0 of 1 (property 'vertex_indices')"
            ),
            "{msg}"
        );
        let src = format!("{HEAD3}0 0 0\n1 0");
        let msg = err_msg(src.as_bytes(), "cut.ply");
        assert!(
            msg.contains("unexpected end of file in vertex 1 of 3 (property 'z')"),
            "{msg}"
        );
        let bin = binary_ply(false);
        for cut in [bin.len() - 1, bin.len() - 40, bin.len() - 100] {
            let msg = err_msg(&bin[..cut], "cut.ply");
            assert!(msg.contains("unexpected end of file"), "{msg}");
        }
        let msg = err_msg(b"ply\nformat ascii 1.0\nelement vertex 1\n", "head.ply");
        assert!(msg.contains("unexpected end of file in header"), "{msg}");
    }

    #[test]
    fn non_numeric_tokens_report_the_line() {
        let src = format!("{HEAD3}0 0 0\n1 zero 0\n0 1 0\n3 0 1 2\n");
        let msg = err_msg(src.as_bytes(), "nan.ply");
        assert!(
            msg.contains("line 11: expected a number, found 'zero' in property 'y' of vertex 1"),
            "{msg}"
        );
        let src = format!("{HEAD3}0 0 0\n1 0 0\n0 1 0\n3 0 1 two\n");
        let msg = err_msg(src.as_bytes(), "nan.ply");
        assert!(
            msg.contains("line 13: expected an integer, found 'two'"),
            "{msg}"
        );
        let src = format!("{HEAD3}0 0 0\n1 0 0\n0 1 0\n3 0 1 1.5\n");
        let msg = err_msg(src.as_bytes(), "nan.ply");
        assert!(
            msg.contains("line 13: expected an integer, found '1.5'"),
            "{msg}"
        );
        // Integral float spellings of indices are accepted.
        let src = format!("{HEAD3}0 0 0\n1 0 0\n0 1 0\n3.0 0 1 2e0\n");
        assert_eq!(
            parse_ply(src.as_bytes(), "f.ply").unwrap().triangles,
            vec![[0, 1, 2]]
        );
    }

    #[test]
    fn negative_list_count() {
        let src = format!("{HEAD3}0 0 0\n1 0 0\n0 1 0\n-3 0 1 2\n");
        let msg = err_msg(src.as_bytes(), "neg.ply");
        assert!(msg.contains("line 13: negative list count -3"), "{msg}");
    }
}
