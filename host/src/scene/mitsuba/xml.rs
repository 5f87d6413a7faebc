//! Provides the XML front end of the Mitsuba scene loader: the document (with `<default>`,
//! `$name` substitution, `<include>` and `<path>`) parsed into a tree of objects whose
//! properties remember whether the translation read them, so that a parameter nobody read is
//! an error (docs/mitsuba-scenes.md).

use std::cell::{Cell, RefCell};
use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::sync::Arc;

use glam::{DMat4, DVec3, DVec4};

use super::super::input::read_regular;
use super::super::SceneError;

/// Where an element starts: file, line, column (1-based).
#[derive(Debug, Clone)]
pub struct Loc {
    /// The file as the user named it (or as an include resolved it).
    pub file: Arc<str>,
    /// Line.
    pub line: u32,
    /// Column.
    pub col: u32,
}

impl fmt::Display for Loc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}:{}", self.file, self.line, self.col)
    }
}

/// An error `msg at file:line:col`.
pub fn err_at(loc: &Loc, msg: impl fmt::Display) -> SceneError {
    SceneError::Invalid(format!("{msg} at {loc}"))
}

/// A `<spectrum>` as written: one value, or wavelength:value pairs.
#[derive(Debug, Clone, PartialEq)]
pub enum Spectrum {
    /// The same value at every wavelength.
    Uniform(f64),
    /// (wavelength in nm, value), wavelengths increasing.
    List(Vec<(f64, f64)>),
}

/// The value of a property.
#[derive(Debug, Clone)]
pub enum Value {
    /// `<integer>`.
    Int(i64),
    /// `<float>`.
    Float(f64),
    /// `<boolean>`.
    Bool(bool),
    /// `<string>`.
    Str(String),
    /// `<rgb>`.
    Rgb(DVec3),
    /// `<spectrum>`.
    Spectrum(Spectrum),
    /// `<point>`.
    Point(DVec3),
    /// `<vector>`.
    Vector(DVec3),
    /// `<transform>`.
    Transform(DMat4),
    /// A nested object with a `name`.
    Object(Rc<Obj>),
    /// A `<ref>` with a `name`: the id, resolved when read (references may come before the
    /// object, as Mitsuba allows; the parser checks that every id exists).
    Ref(String),
}

/// The table of objects by id, shared by every object of a document.
pub type Ids = Rc<RefCell<HashMap<String, Rc<Obj>>>>;

/// An unnamed nested object or `<ref>`.
#[derive(Debug)]
enum Child {
    Obj(Rc<Obj>),
    Ref(String),
}

impl Value {
    /// The tag the value was written with.
    fn kind(&self) -> &'static str {
        match self {
            Value::Int(_) => "integer",
            Value::Float(_) => "float",
            Value::Bool(_) => "boolean",
            Value::Str(_) => "string",
            Value::Rgb(_) => "rgb",
            Value::Spectrum(_) => "spectrum",
            Value::Point(_) => "point",
            Value::Vector(_) => "vector",
            Value::Transform(_) => "transform",
            Value::Object(_) | Value::Ref(_) => "object",
        }
    }
}

/// A named property of an object.
#[derive(Debug)]
struct Prop {
    name: String,
    value: Value,
    loc: Loc,
    used: Cell<bool>,
}

/// An object: `<bsdf>`, `<shape>`, `<sensor>` ... with its `type`, properties and unnamed
/// nested objects. Every accessor marks what it reads; [`Obj::finish`] refuses the rest.
#[derive(Debug)]
pub struct Obj {
    /// The element's tag (`bsdf`, `shape`, ...; `scene` for the root).
    pub tag: String,
    /// Its `type` attribute.
    pub kind: String,
    /// Its `id` attribute.
    pub id: Option<String>,
    /// Where it starts.
    pub loc: Loc,
    props: Vec<Prop>,
    children: Vec<(Child, Cell<bool>)>,
    /// The parameter names the translation asked for (for the error listing them).
    asked: RefCell<Vec<&'static str>>,
    ids: Ids,
}

impl Obj {
    /// `tag type` for messages, e.g. "bsdf `diffuse`".
    pub fn what(&self) -> String {
        format!("{} `{}`", self.tag, self.kind)
    }

    /// An error about this object.
    pub fn err(&self, msg: impl fmt::Display) -> SceneError {
        err_at(&self.loc, msg)
    }

    /// The refusal of an unsupported type.
    pub fn unsupported(&self, why: &str) -> SceneError {
        let why = if why.is_empty() {
            String::new()
        } else {
            format!(" ({why})")
        };
        self.err(format!(
            "unsupported {} type `{}`{why}",
            self.tag, self.kind
        ))
    }

    /// The object a child stands for (every id exists: the parser checked).
    fn resolve(&self, c: &Child) -> Option<Rc<Obj>> {
        match c {
            Child::Obj(o) => Some(o.clone()),
            Child::Ref(id) => self.ids.borrow().get(id).cloned(),
        }
    }

    fn prop(&self, name: &'static str) -> Option<&Prop> {
        {
            let mut asked = self.asked.borrow_mut();
            if !asked.contains(&name) {
                asked.push(name);
            }
        }
        let p = self.props.iter().rev().find(|p| p.name == name)?;
        p.used.set(true);
        Some(p)
    }

    fn wrong(&self, p: &Prop, want: &str) -> SceneError {
        err_at(
            &p.loc,
            format!(
                "`{}` of {}: expected {want}, got {}",
                p.name,
                self.what(),
                p.value.kind()
            ),
        )
    }

    /// Where the property `name` is written (or the object, when it is not).
    pub fn loc_of(&self, name: &str) -> Loc {
        self.props
            .iter()
            .find(|p| p.name == name)
            .map_or_else(|| self.loc.clone(), |p| p.loc.clone())
    }

    /// A float (an integer is accepted too).
    pub fn float(&self, name: &'static str) -> Result<Option<f64>, SceneError> {
        match self.prop(name) {
            None => Ok(None),
            Some(p) => match p.value {
                Value::Float(v) => Ok(Some(v)),
                Value::Int(v) => Ok(Some(v as f64)),
                _ => Err(self.wrong(p, "a float")),
            },
        }
    }

    /// [`Obj::float`] with a default.
    pub fn float_or(&self, name: &'static str, default: f64) -> Result<f64, SceneError> {
        Ok(self.float(name)?.unwrap_or(default))
    }

    /// An integer.
    pub fn int(&self, name: &'static str) -> Result<Option<i64>, SceneError> {
        match self.prop(name) {
            None => Ok(None),
            Some(p) => match p.value {
                Value::Int(v) => Ok(Some(v)),
                _ => Err(self.wrong(p, "an integer")),
            },
        }
    }

    /// A boolean with a default.
    pub fn bool_or(&self, name: &'static str, default: bool) -> Result<bool, SceneError> {
        match self.prop(name) {
            None => Ok(default),
            Some(p) => match p.value {
                Value::Bool(v) => Ok(v),
                _ => Err(self.wrong(p, "a boolean")),
            },
        }
    }

    /// A string.
    pub fn string(&self, name: &'static str) -> Result<Option<String>, SceneError> {
        match self.prop(name) {
            None => Ok(None),
            Some(p) => match &p.value {
                Value::Str(v) => Ok(Some(v.clone())),
                _ => Err(self.wrong(p, "a string")),
            },
        }
    }

    /// A point (`<point>`; a `<vector>` is refused).
    pub fn point(&self, name: &'static str) -> Result<Option<DVec3>, SceneError> {
        match self.prop(name) {
            None => Ok(None),
            Some(p) => match p.value {
                Value::Point(v) => Ok(Some(v)),
                _ => Err(self.wrong(p, "a point")),
            },
        }
    }

    /// A vector (`<vector>`; a `<point>` is accepted too, as Mitsuba does).
    pub fn vector(&self, name: &'static str) -> Result<Option<DVec3>, SceneError> {
        match self.prop(name) {
            None => Ok(None),
            Some(p) => match p.value {
                Value::Vector(v) | Value::Point(v) => Ok(Some(v)),
                _ => Err(self.wrong(p, "a vector")),
            },
        }
    }

    /// A transform (identity when absent).
    pub fn transform(&self, name: &'static str) -> Result<DMat4, SceneError> {
        match self.prop(name) {
            None => Ok(DMat4::IDENTITY),
            Some(p) => match p.value {
                Value::Transform(m) => Ok(m),
                _ => Err(self.wrong(p, "a transform")),
            },
        }
    }

    /// A colour: `<rgb>`, `<spectrum>` or `<float>` (grey), converted as Mitsuba's rgb variants
    /// convert them for an emitter (`emitter`) or a reflectance. A nested texture is refused.
    pub fn color(&self, name: &'static str, emitter: bool) -> Result<Option<DVec3>, SceneError> {
        match self.prop(name) {
            None => Ok(None),
            Some(p) => match &self.value(p) {
                Value::Rgb(c) => Ok(Some(*c)),
                Value::Float(v) => Ok(Some(DVec3::splat(*v))),
                Value::Int(v) => Ok(Some(DVec3::splat(*v as f64))),
                Value::Spectrum(Spectrum::Uniform(v)) => {
                    // Mitsuba's rgb variants give an emitter's uniform spectrum the sRGB
                    // colour of a flat spectrum (D65 white is not flat): xyz_to_srgb(1, 1, 1).
                    if emitter {
                        let w = super::spectrum::xyz_to_srgb([1.0; 3]);
                        Ok(Some(DVec3::from(w) * *v))
                    } else {
                        Ok(Some(DVec3::splat(*v)))
                    }
                }
                Value::Spectrum(Spectrum::List(points)) => Ok(Some(DVec3::from(
                    super::spectrum::spectrum_to_srgb(points, emitter),
                ))),
                Value::Object(o) => Err(err_at(
                    &p.loc,
                    format!(
                        "`{name}` of {}: {} not supported here (only a constant colour)",
                        self.what(),
                        o.what()
                    ),
                )),
                _ => Err(self.wrong(p, "an rgb, spectrum or float")),
            },
        }
    }

    /// The texture given for parameter `name` (a nested `<texture>` or a `<ref>` to one),
    /// marked as read; `None` for a constant or nothing.
    pub fn texture_param(&self, name: &'static str) -> Option<Rc<Obj>> {
        {
            let mut asked = self.asked.borrow_mut();
            if !asked.contains(&name) {
                asked.push(name);
            }
        }
        let p = self.props.iter().rev().find(|p| p.name == name)?;
        match self.value(p) {
            Value::Object(o) if o.tag == "texture" => {
                p.used.set(true);
                Some(o)
            }
            _ => None,
        }
    }

    /// A property's value with a reference resolved.
    fn value(&self, p: &Prop) -> Value {
        match &p.value {
            Value::Ref(id) => match self.ids.borrow().get(id) {
                Some(o) => Value::Object(o.clone()),
                None => p.value.clone(),
            },
            v => v.clone(),
        }
    }

    /// The unnamed nested objects (and `<ref>`s) with tag `tag`, marked as read.
    /// Named ones count too (`<bsdf type="diffuse" name="bsdf">` inside a shape): Mitsuba finds
    /// a shape's bsdf and emitter by their type, whatever they are called. Textures are not
    /// looked up here, so a named texture stays a parameter.
    pub fn children(&self, tag: &str) -> Vec<Rc<Obj>> {
        let mut out: Vec<Rc<Obj>> = self
            .children
            .iter()
            .filter_map(|(c, used)| {
                let o = self.resolve(c)?;
                (o.tag == tag).then(|| {
                    used.set(true);
                    o
                })
            })
            .collect();
        if tag != "texture" {
            for p in &self.props {
                if let Value::Object(o) = self.value(p) {
                    if o.tag == tag {
                        p.used.set(true);
                        out.push(o);
                    }
                }
            }
        }
        out
    }

    /// At most one unnamed nested object with tag `tag`.
    pub fn child(&self, tag: &str) -> Result<Option<Rc<Obj>>, SceneError> {
        let mut c = self.children(tag);
        if c.len() > 1 {
            return Err(err_at(
                &c[1].loc,
                format!("{} takes at most one <{tag}>", self.what()),
            ));
        }
        Ok(c.pop())
    }

    /// Refuses every property and nested object the translation did not read: an unknown
    /// parameter names the accepted ones.
    pub fn finish(&self) -> Result<(), SceneError> {
        if let Some(p) = self.props.iter().find(|p| !p.used.get()) {
            let asked = self.asked.borrow();
            let accepted = if asked.is_empty() {
                "none".to_string()
            } else {
                asked.join(", ")
            };
            return Err(err_at(
                &p.loc,
                format!(
                    "unknown parameter `{}` of {} (accepted: {accepted})",
                    p.name,
                    self.what()
                ),
            ));
        }
        if let Some((c, _)) = self.children.iter().find(|(_, used)| !used.get()) {
            if let Some(c) = self.resolve(c) {
                return Err(err_at(
                    &c.loc,
                    format!("unexpected <{}> inside {}", c.tag, self.what()),
                ));
            }
        }
        Ok(())
    }
}

/// The parsed scene: its root object and the directories relative file names are searched in.
#[derive(Debug)]
pub struct Document {
    /// The `<scene>`.
    pub root: Rc<Obj>,
    /// `<path>` directories, latest first, then the scene file's directory.
    pub search: Vec<PathBuf>,
}

impl Document {
    /// The file `name` (a `filename` parameter of `obj`): absolute, or the first of the search
    /// directories holding it (the scene's directory when none does, so the error names it).
    pub fn resolve(&self, name: &str) -> PathBuf {
        let p = Path::new(name);
        if p.is_absolute() {
            return p.to_path_buf();
        }
        for dir in &self.search {
            let c = dir.join(p);
            if c.exists() {
                return c;
            }
        }
        self.search
            .last()
            .map_or_else(|| p.to_path_buf(), |d| d.join(p))
    }
}

/// Parser state shared across included files.
struct Parser {
    params: HashMap<String, String>,
    /// Names given with -D (a `<default>` does not override them).
    defined: Vec<String>,
    ids: Ids,
    /// `<ref>`s seen (id, where), checked once the whole document is read.
    refs: Vec<(String, Loc)>,
    /// Ids of the objects being parsed (a reference to one of them would be a cycle).
    open: Vec<String>,
    search: Vec<PathBuf>,
    /// Files being parsed (include cycle check), canonical.
    stack: Vec<PathBuf>,
}

/// Parses the scene file `path` with the `-D` definitions `defines`.
pub fn parse_file(path: &Path, defines: &[(String, String)]) -> Result<Document, SceneError> {
    let mut p = Parser {
        params: defines.iter().cloned().collect(),
        defined: defines.iter().map(|(k, _)| k.clone()).collect(),
        ids: Rc::new(RefCell::new(HashMap::new())),
        refs: Vec::new(),
        open: Vec::new(),
        search: vec![path.parent().unwrap_or(Path::new(".")).to_path_buf()],
        stack: Vec::new(),
    };
    let shown = path.display().to_string();
    let text = read_text(path, &shown)?;
    let mut root = Obj {
        tag: "scene".into(),
        kind: "scene".into(),
        id: None,
        loc: Loc {
            file: shown.as_str().into(),
            line: 1,
            col: 1,
        },
        props: Vec::new(),
        children: Vec::new(),
        asked: RefCell::new(Vec::new()),
        ids: p.ids.clone(),
    };
    p.stack
        .push(path.canonicalize().unwrap_or_else(|_| path.to_path_buf()));
    p.parse_text(&text, &shown, path, &mut root, true)?;
    for (id, loc) in &p.refs {
        if !p.ids.borrow().contains_key(id) {
            return Err(err_at(
                loc,
                format!("<ref id=\"{id}\">: no object has that id"),
            ));
        }
    }
    // The scene's own directory last: `<path>` directories come first, as Mitsuba prepends.
    let mut search: Vec<PathBuf> = p.search[1..].iter().rev().cloned().collect();
    search.push(p.search[0].clone());
    Ok(Document {
        root: Rc::new(root),
        search,
    })
}

/// The UTF-8 text of `path`, or an error naming `shown`.
fn read_text(path: &Path, shown: &str) -> Result<String, SceneError> {
    let bytes = read_regular(path).map_err(|e| SceneError::Invalid(format!("{shown}: {e}")))?;
    String::from_utf8(bytes).map_err(|_| SceneError::Invalid(format!("{shown}: not UTF-8 text")))
}

/// The tags that hold objects.
const OBJECT_TAGS: &[&str] = &[
    "bsdf",
    "emitter",
    "shape",
    "sensor",
    "film",
    "rfilter",
    "sampler",
    "integrator",
    "texture",
];

/// Tags of volumetric objects, refused.
const VOLUME_TAGS: &[&str] = &["medium", "phase", "volume"];

impl Parser {
    /// Parses one file's text into `parent` (the scene); returns its `version`.
    fn parse_text(
        &mut self,
        text: &str,
        shown: &str,
        path: &Path,
        parent: &mut Obj,
        top: bool,
    ) -> Result<String, SceneError> {
        let file: Arc<str> = shown.into();
        let options = roxmltree::ParsingOptions {
            allow_dtd: false,
            ..Default::default()
        };
        let doc = roxmltree::Document::parse_with_options(text, options).map_err(|e| {
            let pos = e.pos();
            err_at(
                &Loc {
                    file: file.clone(),
                    line: pos.row,
                    col: pos.col,
                },
                format!("malformed XML: {}", strip_position(&e.to_string())),
            )
        })?;
        let ctx = Ctx {
            doc: &doc,
            file,
            dir: path.parent().unwrap_or(Path::new(".")).to_path_buf(),
        };
        let root = doc.root_element();
        let loc = ctx.loc(root);
        if root.tag_name().name() != "scene" {
            return Err(err_at(
                &loc,
                format!(
                    "the root element is <{}>, expected <scene>",
                    root.tag_name().name()
                ),
            ));
        }
        ctx.check_attrs(root, &["version"])?;
        let version = match root.attribute("version") {
            Some(v) => self.subst(v, &ctx, root)?,
            None if top => return Err(err_at(&loc, "<scene> has no `version` attribute")),
            None => String::new(),
        };
        if !version.is_empty() {
            let major = version.split('.').next().unwrap_or("");
            if !matches!(major, "2" | "3") {
                return Err(err_at(
                    &loc,
                    format!("unsupported scene version `{version}` (supported: 2.x and 3.x)"),
                ));
            }
        }
        self.parse_children(root, &ctx, parent, true)?;
        Ok(version)
    }

    /// Replaces every `$name` in `s` by its value; an unknown name is an error.
    fn subst(
        &self,
        s: &str,
        ctx: &Ctx<'_, '_>,
        node: roxmltree::Node,
    ) -> Result<String, SceneError> {
        if !s.contains('$') {
            return Ok(s.to_string());
        }
        let mut out = String::with_capacity(s.len());
        let mut rest = s;
        while let Some(i) = rest.find('$') {
            out.push_str(&rest[..i]);
            let after = &rest[i + 1..];
            let end = after
                .find(|c: char| !(c.is_ascii_alphanumeric() || c == '_'))
                .unwrap_or(after.len());
            let name = &after[..end];
            if name.is_empty() {
                return Err(err_at(
                    &ctx.loc(node),
                    format!("`$` without a name in `{s}`"),
                ));
            }
            match self.params.get(name) {
                Some(v) => out.push_str(v),
                None => {
                    return Err(err_at(
                        &ctx.loc(node),
                        format!("`${name}` has no <default> and no -D {name}=..."),
                    ))
                }
            }
            rest = &after[end..];
        }
        out.push_str(rest);
        Ok(out)
    }

    /// The attribute `name` of `node` after substitution.
    fn attr(
        &self,
        node: roxmltree::Node,
        ctx: &Ctx<'_, '_>,
        name: &str,
    ) -> Result<Option<String>, SceneError> {
        node.attribute(name)
            .map(|v| self.subst(v, ctx, node))
            .transpose()
    }

    /// [`Parser::attr`], required.
    fn need(
        &self,
        node: roxmltree::Node,
        ctx: &Ctx<'_, '_>,
        name: &str,
    ) -> Result<String, SceneError> {
        self.attr(node, ctx, name)?.ok_or_else(|| {
            err_at(
                &ctx.loc(node),
                format!("<{}> needs a `{name}` attribute", node.tag_name().name()),
            )
        })
    }

    /// Parses the child elements of `node` into `obj`.
    fn parse_children(
        &mut self,
        node: roxmltree::Node,
        ctx: &Ctx<'_, '_>,
        obj: &mut Obj,
        is_scene: bool,
    ) -> Result<(), SceneError> {
        for child in node.children() {
            if child.is_text() {
                if child.text().is_some_and(|t| !t.trim().is_empty()) {
                    return Err(err_at(&ctx.loc(child), "unexpected text"));
                }
                continue;
            }
            if !child.is_element() {
                continue;
            }
            self.parse_element(child, ctx, obj, is_scene)?;
        }
        Ok(())
    }

    fn parse_element(
        &mut self,
        node: roxmltree::Node,
        ctx: &Ctx<'_, '_>,
        obj: &mut Obj,
        is_scene: bool,
    ) -> Result<(), SceneError> {
        let tag = node.tag_name().name();
        let loc = ctx.loc(node);
        if node.tag_name().namespace().is_some() {
            return Err(err_at(
                &loc,
                format!("unsupported element <{tag}> (a namespace)"),
            ));
        }
        let scene_only = |what: &str| {
            if is_scene {
                Ok(())
            } else {
                Err(err_at(
                    &loc,
                    format!("<{what}> must be a direct child of <scene>"),
                ))
            }
        };
        match tag {
            "default" => {
                scene_only(tag)?;
                ctx.check_attrs(node, &["name", "value"])?;
                let name = self.need(node, ctx, "name")?;
                let value = self.need(node, ctx, "value")?;
                if !self.defined.contains(&name) {
                    self.params.insert(name, value);
                }
                Ok(())
            }
            "path" => {
                scene_only(tag)?;
                ctx.check_attrs(node, &["value"])?;
                let v = self.need(node, ctx, "value")?;
                let p = Path::new(&v);
                self.search.push(if p.is_absolute() {
                    p.to_path_buf()
                } else {
                    ctx.dir.join(p)
                });
                Ok(())
            }
            "include" => {
                scene_only(tag)?;
                ctx.check_attrs(node, &["filename"])?;
                let name = self.need(node, ctx, "filename")?;
                let p = Path::new(&name);
                let path = if p.is_absolute() {
                    p.to_path_buf()
                } else {
                    let local = ctx.dir.join(p);
                    if local.exists() {
                        local
                    } else {
                        self.search
                            .iter()
                            .rev()
                            .map(|d| d.join(p))
                            .find(|c| c.exists())
                            .unwrap_or(local)
                    }
                };
                if !path.exists() {
                    return Err(err_at(
                        &loc,
                        format!("included file `{}` does not exist", path.display()),
                    ));
                }
                let canon = path.canonicalize().unwrap_or_else(|_| path.clone());
                if self.stack.contains(&canon) {
                    return Err(err_at(
                        &loc,
                        format!("include cycle: `{}` includes itself", path.display()),
                    ));
                }
                if self.stack.len() > 64 {
                    return Err(err_at(&loc, "includes nested deeper than 64"));
                }
                let shown = path.display().to_string();
                let text = read_text(&path, &shown).map_err(|e| err_at(&loc, e))?;
                self.stack.push(canon);
                self.parse_text(&text, &shown, &path, obj, false)?;
                self.stack.pop();
                Ok(())
            }
            "integer" | "float" | "boolean" | "string" | "rgb" | "spectrum" | "point"
            | "vector" => {
                let (name, value) = self.parse_value(node, ctx)?;
                self.add_prop(obj, name, value, loc, is_scene)
            }
            "transform" => {
                ctx.check_attrs(node, &["name"])?;
                let name = self.need(node, ctx, "name")?;
                let m = self.parse_transform(node, ctx)?;
                self.add_prop(obj, name, Value::Transform(m), loc, is_scene)
            }
            "ref" => {
                ctx.check_attrs(node, &["id", "name"])?;
                let id = self.need(node, ctx, "id")?;
                if self.open.contains(&id) {
                    return Err(err_at(
                        &loc,
                        format!("<ref id=\"{id}\"> inside the object it refers to (a cycle)"),
                    ));
                }
                self.refs.push((id.clone(), loc.clone()));
                match self.attr(node, ctx, "name")? {
                    Some(name) => self.add_prop(obj, name, Value::Ref(id), loc, is_scene),
                    None => {
                        if is_scene {
                            return Err(err_at(&loc, "<ref> directly inside <scene>"));
                        }
                        obj.children.push((Child::Ref(id), Cell::new(false)));
                        Ok(())
                    }
                }
            }
            t if VOLUME_TAGS.contains(&t) => Err(err_at(
                &loc,
                format!("unsupported element <{t}> (volumetric rendering is not supported)"),
            )),
            t if OBJECT_TAGS.contains(&t) => {
                ctx.check_attrs(node, &["type", "id", "name"])?;
                let kind = self.need(node, ctx, "type")?;
                let id = self.attr(node, ctx, "id")?;
                let name = self.attr(node, ctx, "name")?;
                let mut child = Obj {
                    tag: t.to_string(),
                    kind,
                    id: id.clone(),
                    loc: loc.clone(),
                    props: Vec::new(),
                    children: Vec::new(),
                    asked: RefCell::new(Vec::new()),
                    ids: self.ids.clone(),
                };
                if let Some(id) = &id {
                    self.open.push(id.clone());
                }
                let parsed = self.parse_children(node, ctx, &mut child, false);
                if id.is_some() {
                    self.open.pop();
                }
                parsed?;
                let child = Rc::new(child);
                if let Some(id) = id {
                    if self.ids.borrow().contains_key(&id) {
                        return Err(err_at(&loc, format!("id `{id}` is used twice")));
                    }
                    self.ids.borrow_mut().insert(id, child.clone());
                }
                match name {
                    Some(name) if !is_scene => {
                        self.add_prop(obj, name, Value::Object(child), loc, false)
                    }
                    _ => {
                        obj.children.push((Child::Obj(child), Cell::new(false)));
                        Ok(())
                    }
                }
            }
            "scene" => Err(err_at(&loc, "<scene> inside another element")),
            other => Err(err_at(&loc, format!("unsupported element <{other}>"))),
        }
    }

    fn add_prop(
        &self,
        obj: &mut Obj,
        name: String,
        value: Value,
        loc: Loc,
        is_scene: bool,
    ) -> Result<(), SceneError> {
        if is_scene {
            return Err(err_at(
                &loc,
                format!("property `{name}` directly inside <scene> (it belongs in an object)"),
            ));
        }
        if obj.props.iter().any(|p| p.name == name) {
            return Err(err_at(&loc, format!("property `{name}` given twice")));
        }
        obj.props.push(Prop {
            name,
            value,
            loc,
            used: Cell::new(false),
        });
        Ok(())
    }

    /// A value tag: its name and value.
    fn parse_value(
        &self,
        node: roxmltree::Node,
        ctx: &Ctx<'_, '_>,
    ) -> Result<(String, Value), SceneError> {
        let tag = node.tag_name().name();
        let loc = ctx.loc(node);
        let name = self.need(node, ctx, "name")?;
        if let Some(c) = node.children().find(|c| c.is_element()) {
            return Err(err_at(
                &ctx.loc(c),
                format!("<{}> inside <{tag}>", c.tag_name().name()),
            ));
        }
        if tag == "spectrum" && node.attribute("filename").is_some() {
            return Err(err_at(
                &loc,
                "unsupported <spectrum filename> (spectral data files are not supported)",
            ));
        }
        if (tag == "point" || tag == "vector")
            && node.attribute("value").is_none()
            && ["x", "y", "z"].iter().any(|a| node.attribute(*a).is_some())
        {
            ctx.check_attrs(node, &["name", "x", "y", "z"])?;
            let c = |a: &str| -> Result<f64, SceneError> {
                self.attr(node, ctx, a)?
                    .map_or(Ok(0.0), |v| parse_f64(&v, &loc))
            };
            let v = DVec3::new(c("x")?, c("y")?, c("z")?);
            return Ok((
                name,
                if tag == "point" {
                    Value::Point(v)
                } else {
                    Value::Vector(v)
                },
            ));
        }
        ctx.check_attrs(node, &["name", "value"])?;
        let text = self.need(node, ctx, "value")?;
        let value = match tag {
            "integer" => Value::Int(
                text.trim()
                    .parse()
                    .map_err(|_| err_at(&loc, format!("`{text}` is not an integer")))?,
            ),
            "float" => Value::Float(parse_f64(&text, &loc)?),
            "boolean" => Value::Bool(match text.trim() {
                "true" | "True" | "TRUE" | "1" => true,
                "false" | "False" | "FALSE" | "0" => false,
                _ => return Err(err_at(&loc, format!("`{text}` is not a boolean"))),
            }),
            "string" => Value::Str(text),
            "rgb" => {
                let v = parse_list(&text, &loc)?;
                match v.len() {
                    1 => Value::Rgb(DVec3::splat(v[0])),
                    3 => Value::Rgb(DVec3::new(v[0], v[1], v[2])),
                    n => return Err(err_at(&loc, format!("<rgb> needs 1 or 3 values, got {n}"))),
                }
            }
            "spectrum" => Value::Spectrum(parse_spectrum(&text, &loc)?),
            "point" | "vector" => {
                let v = parse_list(&text, &loc)?;
                let v = match v.len() {
                    1 => DVec3::splat(v[0]),
                    3 => DVec3::new(v[0], v[1], v[2]),
                    n => return Err(err_at(&loc, format!("<{tag}> needs 3 values, got {n}"))),
                };
                if tag == "point" {
                    Value::Point(v)
                } else {
                    Value::Vector(v)
                }
            }
            _ => unreachable!("parse_value is called for value tags only"),
        };
        Ok((name, value))
    }

    /// A `<transform>`: its operations applied in order, each left-multiplying.
    fn parse_transform(
        &self,
        node: roxmltree::Node,
        ctx: &Ctx<'_, '_>,
    ) -> Result<DMat4, SceneError> {
        let mut m = DMat4::IDENTITY;
        for op in node.children() {
            if op.is_text() && op.text().is_some_and(|t| !t.trim().is_empty()) {
                return Err(err_at(&ctx.loc(op), "unexpected text"));
            }
            if !op.is_element() {
                continue;
            }
            let loc = ctx.loc(op);
            let tag = op.tag_name().name();
            let f = |a: &str, default: f64| -> Result<f64, SceneError> {
                self.attr(op, ctx, a)?
                    .map_or(Ok(default), |v| parse_f64(&v, &loc))
            };
            let vec3 = |a: &str| -> Result<Option<DVec3>, SceneError> {
                match self.attr(op, ctx, a)? {
                    None => Ok(None),
                    Some(v) => {
                        let l = parse_list(&v, &loc)?;
                        match l.len() {
                            3 => Ok(Some(DVec3::new(l[0], l[1], l[2]))),
                            n => Err(err_at(
                                &loc,
                                format!("`{a}` of <{tag}> needs 3 values, got {n}"),
                            )),
                        }
                    }
                }
            };
            let t = match tag {
                "translate" => {
                    ctx.check_attrs(op, &["value", "x", "y", "z"])?;
                    let v = match vec3("value")? {
                        Some(v) => v,
                        None => DVec3::new(f("x", 0.0)?, f("y", 0.0)?, f("z", 0.0)?),
                    };
                    DMat4::from_translation(v)
                }
                "scale" => {
                    ctx.check_attrs(op, &["value", "x", "y", "z"])?;
                    let v = match self.attr(op, ctx, "value")? {
                        Some(v) => {
                            let l = parse_list(&v, &loc)?;
                            match l.len() {
                                1 => DVec3::splat(l[0]),
                                3 => DVec3::new(l[0], l[1], l[2]),
                                n => {
                                    return Err(err_at(
                                        &loc,
                                        format!("<scale value> needs 1 or 3 values, got {n}"),
                                    ))
                                }
                            }
                        }
                        None => DVec3::new(f("x", 1.0)?, f("y", 1.0)?, f("z", 1.0)?),
                    };
                    DMat4::from_scale(v)
                }
                "rotate" => {
                    ctx.check_attrs(op, &["value", "x", "y", "z", "angle"])?;
                    let axis = match vec3("value")? {
                        Some(v) => v,
                        None => DVec3::new(f("x", 0.0)?, f("y", 0.0)?, f("z", 0.0)?),
                    };
                    let axis = axis
                        .try_normalize()
                        .ok_or_else(|| err_at(&loc, "<rotate> needs a non-zero axis"))?;
                    let angle = f("angle", 0.0)?;
                    DMat4::from_axis_angle(axis, angle.to_radians())
                }
                "matrix" => {
                    ctx.check_attrs(op, &["value"])?;
                    let v = parse_list(&self.need(op, ctx, "value")?, &loc)?;
                    match v.len() {
                        // Row-major.
                        16 => DMat4::from_cols_array(&[
                            v[0], v[4], v[8], v[12], v[1], v[5], v[9], v[13], v[2], v[6], v[10],
                            v[14], v[3], v[7], v[11], v[15],
                        ]),
                        9 => DMat4::from_cols(
                            DVec4::new(v[0], v[3], v[6], 0.0),
                            DVec4::new(v[1], v[4], v[7], 0.0),
                            DVec4::new(v[2], v[5], v[8], 0.0),
                            DVec4::W,
                        ),
                        n => {
                            return Err(err_at(
                                &loc,
                                format!("<matrix> needs 16 or 9 values, got {n}"),
                            ))
                        }
                    }
                }
                "lookat" => {
                    ctx.check_attrs(op, &["origin", "target", "up"])?;
                    let need = |a: &str| -> Result<DVec3, SceneError> {
                        vec3(a)?.ok_or_else(|| err_at(&loc, format!("<lookat> needs `{a}`")))
                    };
                    let origin = need("origin")?;
                    let target = need("target")?;
                    let up = vec3("up")?.unwrap_or(DVec3::Y);
                    look_at(origin, target, up).ok_or_else(|| {
                        err_at(
                            &loc,
                            "<lookat>: target equals origin, or up is parallel to the view",
                        )
                    })?
                }
                other => {
                    return Err(err_at(
                        &loc,
                        format!("unsupported transform operation <{other}>"),
                    ))
                }
            };
            if !t.is_finite() {
                return Err(err_at(&loc, format!("<{tag}> is not finite")));
            }
            m = t * m;
        }
        Ok(m)
    }
}

/// Mitsuba's `Transform4f::look_at`: columns left = up x dir, up' = dir x left, dir, origin.
pub fn look_at(origin: DVec3, target: DVec3, up: DVec3) -> Option<DMat4> {
    let dir = (target - origin).try_normalize()?;
    let left = up.normalize_or_zero().cross(dir).try_normalize()?;
    let new_up = dir.cross(left);
    Some(DMat4::from_cols(
        left.extend(0.0),
        new_up.extend(0.0),
        dir.extend(0.0),
        origin.extend(1.0),
    ))
}

/// A roxmltree message without its trailing " at L:C" (the location is given in ours).
fn strip_position(msg: &str) -> &str {
    match msg.rfind(" at ") {
        Some(i) if msg[i + 4..].chars().all(|c| c.is_ascii_digit() || c == ':') => &msg[..i],
        _ => msg,
    }
}

/// A float as Mitsuba writes them.
fn parse_f64(s: &str, loc: &Loc) -> Result<f64, SceneError> {
    let t = s.trim();
    match t.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(err_at(loc, format!("`{s}` is not a finite float"))),
    }
}

/// Numbers separated by commas and/or white space.
fn parse_list(s: &str, loc: &Loc) -> Result<Vec<f64>, SceneError> {
    s.split(|c: char| c == ',' || c.is_whitespace())
        .filter(|t| !t.is_empty())
        .map(|t| parse_f64(t, loc))
        .collect()
}

/// `value` of a `<spectrum>`: one number, or `wavelength:value` pairs (increasing).
fn parse_spectrum(s: &str, loc: &Loc) -> Result<Spectrum, SceneError> {
    if !s.contains(':') {
        let v = parse_list(s, loc)?;
        return match v.len() {
            1 => Ok(Spectrum::Uniform(v[0])),
            n => Err(err_at(
                loc,
                format!("<spectrum> needs one value or wavelength:value pairs, got {n} values"),
            )),
        };
    }
    let mut points = Vec::new();
    for pair in s.split(',').map(str::trim).filter(|t| !t.is_empty()) {
        let (w, v) = pair
            .split_once(':')
            .ok_or_else(|| err_at(loc, format!("`{pair}` is not wavelength:value")))?;
        let (w, v) = (parse_f64(w, loc)?, parse_f64(v, loc)?);
        if points.last().is_some_and(|&(last, _)| w <= last) {
            return Err(err_at(loc, "<spectrum> wavelengths must increase"));
        }
        points.push((w, v));
    }
    if points.len() < 2 {
        return Err(err_at(
            loc,
            "<spectrum> needs at least two wavelength:value pairs",
        ));
    }
    Ok(Spectrum::List(points))
}

/// One file being parsed.
struct Ctx<'a, 'input> {
    doc: &'a roxmltree::Document<'input>,
    file: Arc<str>,
    dir: PathBuf,
}

impl Ctx<'_, '_> {
    fn loc(&self, node: roxmltree::Node) -> Loc {
        let pos = self.doc.text_pos_at(node.range().start);
        Loc {
            file: self.file.clone(),
            line: pos.row,
            col: pos.col,
        }
    }

    /// Refuses attributes other than `allowed`.
    fn check_attrs(&self, node: roxmltree::Node, allowed: &[&str]) -> Result<(), SceneError> {
        for a in node.attributes() {
            if !allowed.contains(&a.name()) || a.namespace().is_some() {
                return Err(err_at(
                    &self.loc(node),
                    format!(
                        "unknown attribute `{}` of <{}> (accepted: {})",
                        a.name(),
                        node.tag_name().name(),
                        allowed.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }
}
