//! Provides the PLY header parser: the format line, the elements with their
//! counts and the scalar and list properties of each.

use crate::scene::mesh_io::show;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    pub(super) fn from_name(name: &[u8]) -> Option<Self> {
        Some(match name {
            b"char" | b"int8" => Scalar::I8,
            b"uchar" | b"uint8" => Scalar::U8,
            b"short" | b"int16" => Scalar::I16,
            b"ushort" | b"uint16" => Scalar::U16,
            b"int" | b"int32" => Scalar::I32,
            b"uint" | b"uint32" => Scalar::U32,
            b"float" | b"float32" => Scalar::F32,
            b"double" | b"float64" => Scalar::F64,
            _ => return None,
        })
    }

    pub(super) fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    pub(super) fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum PropKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
pub(super) struct Property {
    pub(super) name: String,
    pub(super) kind: PropKind,
}

#[derive(Debug)]
pub(super) struct Element {
    pub(super) name: String,
    pub(super) count: u64,
    pub(super) props: Vec<Property>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Format {
    Ascii,
    BinaryLe,
    BinaryBe,
}

#[derive(Debug)]
pub(super) struct Header {
    pub(super) format: Format,
    pub(super) elements: Vec<Element>,
    /// Byte offset of the first body byte.
    pub(super) body_start: usize,
    /// 1-based line number of the first body line.
    pub(super) body_line: usize,
}

pub(super) fn parse_header(data: &[u8]) -> Result<Header, String> {
    let mut pos = 0usize;
    let mut line_no = 0usize;
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    loop {
        let Some(rest) = data.get(pos..).filter(|r| !r.is_empty()) else {
            return Err(if line_no == 0 {
                "not a PLY file (empty)".to_owned()
            } else {
                format!("line {line_no}: unexpected end of file in header (no end_header line)")
            });
        };
        let (line, next) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (rest.split_at(i).0, pos + i + 1),
            None => (rest, data.len()),
        };
        pos = next;
        line_no += 1;
        let mut toks = line
            .split(|b| b.is_ascii_whitespace())
            .filter(|t| !t.is_empty());
        let keyword = toks.next();
        if line_no == 1 {
            if keyword != Some(b"ply".as_slice()) || toks.next().is_some() {
                return Err("not a PLY file (first line must be 'ply')".to_owned());
            }
            continue;
        }
        let Some(keyword) = keyword else {
            continue; // tolerate blank header lines
        };
        match keyword {
            b"comment" | b"obj_info" => {}
            b"format" => {
                let f = match toks.next() {
                    Some(b"ascii") => Format::Ascii,
                    Some(b"binary_little_endian") => Format::BinaryLe,
                    Some(b"binary_big_endian") => Format::BinaryBe,
                    Some(other) => {
                        return Err(format!(
                            "line {line_no}: unknown PLY format '{}'",
                            show(other)
                        ))
                    }
                    None => return Err(format!("line {line_no}: format line lacks a format")),
                };
                if format.replace(f).is_some() {
                    return Err(format!("line {line_no}: duplicate format line"));
                }
            }
            b"element" => {
                let (Some(name), Some(count)) = (toks.next(), toks.next()) else {
                    return Err(format!(
                        "line {line_no}: element line needs a name and a count"
                    ));
                };
                let count = std::str::from_utf8(count)
                    .ok()
                    .and_then(|s| s.parse::<u64>().ok())
                    .ok_or_else(|| {
                        format!(
                            "line {line_no}: invalid count '{}' for element '{}'",
                            show(count),
                            show(name)
                        )
                    })?;
                elements.push(Element {
                    name: show(name),
                    count,
                    props: Vec::new(),
                });
            }
            b"property" => {
                let Some(element) = elements.last_mut() else {
                    return Err(format!("line {line_no}: property before any element"));
                };
                let parse_type = |t: Option<&[u8]>| -> Result<Scalar, String> {
                    let t = t.ok_or_else(|| format!("line {line_no}: incomplete property line"))?;
                    Scalar::from_name(t).ok_or_else(|| {
                        format!("line {line_no}: unknown property type '{}'", show(t))
                    })
                };
                let first = toks.next();
                let kind = if first == Some(b"list".as_slice()) {
                    let count = parse_type(toks.next())?;
                    let item = parse_type(toks.next())?;
                    if !count.is_integer() {
                        return Err(format!(
                            "line {line_no}: list count type must be an integer type"
                        ));
                    }
                    PropKind::List { count, item }
                } else {
                    PropKind::Scalar(parse_type(first)?)
                };
                let name = toks
                    .next()
                    .ok_or_else(|| format!("line {line_no}: property line lacks a name"))?;
                element.props.push(Property {
                    name: show(name),
                    kind,
                });
            }
            b"end_header" => break,
            other => {
                return Err(format!(
                    "line {line_no}: unexpected header keyword '{}'",
                    show(other)
                ))
            }
        }
    }
    let format = format.ok_or_else(|| "header has no format line".to_owned())?;
    Ok(Header {
        format,
        elements,
        body_start: pos,
        body_line: line_no + 1,
    })
}

#[cfg(test)]
mod tests {
    use crate::scene::ply::tests::err_msg;

    #[test]
    fn header_errors() {
        let cases: &[(&str, &str)] = &[
            ("", "not a PLY file"),
            ("plyx\n", "not a PLY file"),
            ("OFF\n3 1 0\n", "not a PLY file"),
            (
                "ply\nformat ascii 1.0\nend_header\n",
                "header has no 'vertex' element",
            ),
            (
                "ply\nformat ascii 1.0\nelement face 0\nend_header\n",
                "header has no 'vertex' element",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float z\nend_header\n",
                "vertex element lacks property 'y'",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float y\nproperty float z\nend_header\n",
                "vertex element lacks property 'x'",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n",
                "vertex element lacks property 'z'",
            ),
            ("ply\nelement vertex 1\nend_header\n", "no format line"),
            ("ply\nformat utf16 1.0\n", "line 2: unknown PLY format 'utf16'"),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty int64 x\n",
                "line 4: unknown property type 'int64'",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex -1\n",
                "line 3: invalid count '-1' for element 'vertex'",
            ),
            ("ply\nformat ascii 1.0\nproperty float x\n", "line 3: property before any element"),
            ("ply\nformat ascii 1.0\nbogus\n", "line 3: unexpected header keyword 'bogus'"),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty list float int x\n",
                "list count type must be an integer",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 1\nproperty list uchar float x\n\
                 property float y\nproperty float z\nend_header\n",
                "vertex property 'x' is a list",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
                 property float z\nelement face 1\nproperty int vertex_indices\nend_header\n",
                "face property 'vertex_indices' must be a list",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
                 property float z\nelement face 1\nproperty list uchar float vertex_indices\nend_header\n",
                "integer index type",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
                 property float z\nelement face 1\nproperty list uchar int corners\nend_header\n",
                "face element has no 'vertex_indices'",
            ),
            (
                "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n\
                 property float z\nelement vertex 0\nend_header\n",
                "duplicate element 'vertex'",
            ),
        ];
        for (src, want) in cases {
            let msg = err_msg(src.as_bytes(), "h.ply");
            assert!(msg.contains(want), "{src:?}: {msg}");
        }
    }
}
