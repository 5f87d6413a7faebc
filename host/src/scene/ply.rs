//! Provides a reader for PLY triangle meshes: ascii, binary little-endian and
//! binary big-endian bodies, optionally gzip-compressed (`.ply.gz`).
//!
//! Vertex positions come from the `x`, `y`, `z` properties of the `vertex`
//! element (any scalar type), normals from `nx`, `ny`, `nz` when all three are
//! present, and polygons from the `vertex_indices` (or `vertex_index`) list of
//! the `face` element, fan-triangulated. Every other property and element is
//! skipped. Malformed input yields a [`MeshError`], never a panic, and
//! allocations are bounded by what the input could actually hold.

use std::path::Path;

use super::mesh::{
    fan_triangulate, maybe_gunzip, parse_int_token, read_file, show, MeshData, MeshError,
};

/// Reads a PLY mesh from `path`; gzip-compressed files are detected by their
/// magic bytes and decompressed transparently.
pub fn load_ply(path: &Path) -> Result<MeshData, MeshError> {
    let bytes = read_file(path)?;
    parse_ply(&bytes, &path.display().to_string())
}

/// Parses a PLY mesh from `bytes` (plain or gzip-compressed);
/// `path_for_errors` names the source in error messages.
pub fn parse_ply(bytes: &[u8], path_for_errors: &str) -> Result<MeshData, MeshError> {
    let data = maybe_gunzip(bytes, path_for_errors)?;
    parse_plain(&data).map_err(|message| MeshError::parse(path_for_errors, message))
}

fn parse_plain(data: &[u8]) -> Result<MeshData, String> {
    let header = parse_header(data)?;
    let body = data.get(header.body_start..).unwrap_or_default();
    match header.format {
        Format::Ascii => parse_body(
            &mut Ascii {
                data: body,
                pos: 0,
                line: header.body_line,
                tok_line: header.body_line,
            },
            &header,
        ),
        Format::BinaryLe => parse_body(
            &mut Binary::<false> {
                data: body,
                pos: 0,
                base: header.body_start,
            },
            &header,
        ),
        Format::BinaryBe => parse_body(
            &mut Binary::<true> {
                data: body,
                pos: 0,
                base: header.body_start,
            },
            &header,
        ),
    }
}

// ---------------------------------------------------------------------------
// Header
// ---------------------------------------------------------------------------

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Scalar {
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
    fn from_name(name: &[u8]) -> Option<Self> {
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

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum PropKind {
    Scalar(Scalar),
    List { count: Scalar, item: Scalar },
}

#[derive(Debug)]
struct Property {
    name: String,
    kind: PropKind,
}

#[derive(Debug)]
struct Element {
    name: String,
    count: u64,
    props: Vec<Property>,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Format {
    Ascii,
    BinaryLe,
    BinaryBe,
}

#[derive(Debug)]
struct Header {
    format: Format,
    elements: Vec<Element>,
    /// Byte offset of the first body byte.
    body_start: usize,
    /// 1-based line number of the first body line.
    body_line: usize,
}

fn parse_header(data: &[u8]) -> Result<Header, String> {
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

// ---------------------------------------------------------------------------
// Body sources
// ---------------------------------------------------------------------------

/// Why a value could not be read.
enum ReadErr {
    Eof,
    Invalid(String),
}

/// A stream of PLY property values, ascii or binary.
trait Source {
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
struct Ascii<'a> {
    data: &'a [u8],
    pos: usize,
    /// Line at the scan position.
    line: usize,
    /// Line of the last token returned (what messages report).
    tok_line: usize,
}

impl<'a> Ascii<'a> {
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
struct Binary<'a, const BE: bool> {
    data: &'a [u8],
    pos: usize,
    /// Offset of the body within the file, for messages.
    base: usize,
}

impl<const BE: bool> Binary<'_, BE> {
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

// ---------------------------------------------------------------------------
// Body
// ---------------------------------------------------------------------------

/// What to do with one property value.
#[derive(Clone, Copy, Debug)]
enum Action {
    Skip(Scalar),
    SkipList {
        count: Scalar,
        item: Scalar,
    },
    /// Store into slot 0..6 (x, y, z, nx, ny, nz).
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

fn vertex_plan(el: &Element) -> Result<(Vec<Action>, bool), String> {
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
    Ok((plan, normals))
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
    positions: &mut Vec<[f32; 3]>,
) -> Result<(), String> {
    check_fixed_fits(src, el)?;
    let cap = bounded_capacity(src, el);
    positions.reserve(cap);
    let mut normals = normals;
    if let Some(n) = normals.as_deref_mut() {
        n.reserve(cap);
    }
    for i in 0..el.count {
        let mut v = [0f32; 6];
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
                match u32::try_from(idx) {
                    Ok(v) if u64::from(v) < vertex_count => poly.push(v),
                    _ => {
                        return Err(format!(
                        "{}face {i}: vertex index {idx} out of range ({vertex_count} vertices){}",
                        src.prefix(),
                        src.suffix()
                    ))
                    }
                }
            }
        }
        fan_triangulate(&poly, triangles);
    }
    Ok(())
}

fn parse_body<S: Source>(src: &mut S, header: &Header) -> Result<MeshData, String> {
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
    let (vplan, has_normals) = vertex_plan(vertex)?;
    let fplan = match face_el.and_then(|i| header.elements.get(i)) {
        Some(el) => face_plan(el)?,
        None => Vec::new(),
    };

    let mut mesh = MeshData::default();
    let mut normals = has_normals.then(Vec::new);
    for (i, el) in header.elements.iter().enumerate() {
        if i == vertex_idx {
            read_vertices(src, el, &vplan, normals.as_mut(), &mut mesh.positions)?;
        } else if Some(i) == face_el {
            read_faces(src, el, &fplan, vertex.count, &mut mesh.triangles)?;
        } else {
            skip_element(src, el)?;
        }
    }
    mesh.normals = normals;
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

    const ASCII: &str = "ply\r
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

    fn tmp_path(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("meshread-ply-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    fn err_msg(bytes: &[u8], name: &str) -> String {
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

    fn gzip(bytes: &[u8]) -> Vec<u8> {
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
    fn partial_normals_are_ignored() {
        let src = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                   property float z\nproperty float nx\nproperty float ny\nend_header\n1 2 3 4 5\n";
        let m = parse_ply(src.as_bytes(), "p.ply").unwrap();
        assert_eq!(m.positions, vec![[1.0, 2.0, 3.0]]);
        assert_eq!(m.normals, None);
        assert!(m.triangles.is_empty());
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
    fn binary_ply(big_endian: bool) -> Vec<u8> {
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

    fn check_binary_mesh(m: &MeshData) {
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

    #[test]
    fn corrupt_gzip_is_an_error() {
        let mut gz = gzip(ASCII.as_bytes());
        gz.truncate(gz.len() / 2);
        let msg = err_msg(&gz, "cut.ply.gz");
        assert!(msg.contains("invalid gzip data"), "{msg}");
    }

    const HEAD3: &str = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n\
                         property float y\nproperty float z\nelement face 1\n\
                         property list uchar int vertex_indices\nend_header\n";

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

    #[test]
    fn point_cloud_without_faces() {
        let src = "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n\
                   property float z\nend_header\n1 2 3\n4 5 6\n";
        let m = parse_ply(src.as_bytes(), "pc.ply").unwrap();
        assert_eq!(m.positions.len(), 2);
        assert!(m.triangles.is_empty());
    }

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
    fn assets_dir() -> Option<PathBuf> {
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
