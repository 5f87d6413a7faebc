//! Provides the check that the host's layers depend one way (docs/architecture.md, "Layers of
//! the host"): `film -> scene -> engine -> chain -> cli`, each using only the layers before it,
//! and that no host code names a particular plugin.
//!
//! The check parses every source file the library compiles (following `mod` declarations from
//! `lib.rs`, so a file only a test module declares is not host code) with `syn`, drops every
//! `#[cfg(test)]` item wherever it sits (tests may name plugins, e.g. to load them), and
//! resolves each path that starts at `crate`, `self` or `super` against the module it is
//! written in: `use` trees with their nested groups, paths in expressions, types, patterns and
//! visibilities, and the tokens of macro calls and `macro_rules!` bodies (which `syn` leaves
//! unparsed). A path without such a prefix names a local item, an import (checked where it is
//! imported) or another crate; a glob import of the crate root is refused, since it would
//! bring every layer into scope under its bare name.

use std::path::{Path, PathBuf};

use proc_macro2::{Delimiter, Spacing, TokenStream, TokenTree};
use syn::punctuated::Punctuated;
use syn::visit::{self, Visit};
use syn::{Attribute, Meta, Token};

/// The layers in order; a module may use only those before it.
const LAYERS: &[&str] = &["film", "scene", "engine", "chain", "cli"];

/// The in-tree plugins (plugins/PLUGINS, the one list of them): their crate names, which host
/// code must not use (outside `ChainSpec::preset`, which builds the preset names from the
/// chain's name).
const PLUGINS: &str = include_str!("../../plugins/PLUGINS");

/// The plugins' private shared buffers, which host code must not name either.
const BUFFER_NAMES: &[&str] = &[
    "adaptive.mask",
    "adaptive.old_image",
    "adaptive.criterion",
    "variance.m2",
    "variance.mask",
];

/// Every name host code must not use: each in-tree plugin's package name, its crate name
/// (`-` as `_`) and the private buffer names.
fn forbidden_names() -> Vec<String> {
    let mut names = Vec::new();
    for line in PLUGINS.lines() {
        let line = line.split('#').next().unwrap_or_default().trim();
        if let Some(package) = line.split_whitespace().next() {
            names.push(package.to_string());
            names.push(package.replace('-', "_"));
        }
    }
    assert!(!names.is_empty(), "plugins/PLUGINS lists no plugin");
    names.extend(BUFFER_NAMES.iter().map(|n| n.to_string()));
    names
}

/// What one file breaks.
#[derive(Debug, Default)]
struct Findings {
    /// Paths into a layer after the file's own.
    layer: Vec<String>,
    /// Plugin names used in code.
    plugin: Vec<String>,
    /// Module paths of the (non-test) `mod name;` declarations, whose files come next.
    children: Vec<Vec<String>>,
    /// Module paths of the `#[cfg(test)] mod name;` declarations, whose files are not checked.
    test_children: Vec<Vec<String>>,
}

/// The module path of a source file relative to `src/`: `film/a/b.rs` is `film::a::b`,
/// `film/a/mod.rs` is `film::a`, `lib.rs` and `main.rs` are the crate root.
fn module_of(rel: &str) -> Vec<String> {
    let stem = rel.strip_suffix(".rs").expect("a .rs file");
    let mut parts: Vec<String> = stem.split('/').map(str::to_string).collect();
    if parts.last().is_some_and(|p| p == "mod") || matches!(stem, "lib" | "main") {
        parts.pop();
    }
    parts
}

/// Parses `text`, the source of `rel` (relative to `src/`), and checks it.
fn check_source(rel: &str, text: &str, names: &[String]) -> Result<Findings, syn::Error> {
    let file = syn::parse_file(text)?;
    let module = module_of(rel);
    let mut checker = Checker {
        file: rel.to_string(),
        layer: module
            .first()
            .and_then(|top| LAYERS.iter().position(|l| l == top)),
        module,
        names,
        out: Findings::default(),
    };
    if !test_only(&file.attrs) {
        checker.visit_file(&file);
    }
    Ok(checker.out)
}

/// Whether a `#[cfg(...)]` predicate holds only when compiling tests.
fn cfg_needs_test(meta: &Meta) -> bool {
    let nested = |l: &syn::MetaList| {
        l.parse_args_with(Punctuated::<Meta, Token![,]>::parse_terminated)
            .map(|p| p.into_iter().collect::<Vec<_>>())
            .unwrap_or_default()
    };
    match meta {
        Meta::Path(p) => p.is_ident("test"),
        Meta::List(l) if l.path.is_ident("all") => nested(l).iter().any(cfg_needs_test),
        Meta::List(l) if l.path.is_ident("any") => {
            let n = nested(l);
            !n.is_empty() && n.iter().all(cfg_needs_test)
        }
        _ => false,
    }
}

/// Whether `attrs` hold a `#[cfg]` that needs `test`.
fn test_only(attrs: &[Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("cfg") && a.parse_args::<Meta>().is_ok_and(|m| cfg_needs_test(&m))
    })
}

/// The attributes of an expression (`syn` keeps them per variant).
fn expr_attrs(e: &syn::Expr) -> &[Attribute] {
    use syn::Expr::*;
    match e {
        Array(x) => &x.attrs,
        Assign(x) => &x.attrs,
        Async(x) => &x.attrs,
        Await(x) => &x.attrs,
        Binary(x) => &x.attrs,
        Block(x) => &x.attrs,
        Break(x) => &x.attrs,
        Call(x) => &x.attrs,
        Cast(x) => &x.attrs,
        Closure(x) => &x.attrs,
        Const(x) => &x.attrs,
        Continue(x) => &x.attrs,
        Field(x) => &x.attrs,
        ForLoop(x) => &x.attrs,
        Group(x) => &x.attrs,
        If(x) => &x.attrs,
        Index(x) => &x.attrs,
        Infer(x) => &x.attrs,
        Let(x) => &x.attrs,
        Lit(x) => &x.attrs,
        Loop(x) => &x.attrs,
        Macro(x) => &x.attrs,
        Match(x) => &x.attrs,
        MethodCall(x) => &x.attrs,
        Paren(x) => &x.attrs,
        Path(x) => &x.attrs,
        Range(x) => &x.attrs,
        RawAddr(x) => &x.attrs,
        Reference(x) => &x.attrs,
        Repeat(x) => &x.attrs,
        Return(x) => &x.attrs,
        Struct(x) => &x.attrs,
        Try(x) => &x.attrs,
        TryBlock(x) => &x.attrs,
        Tuple(x) => &x.attrs,
        Unary(x) => &x.attrs,
        Unsafe(x) => &x.attrs,
        While(x) => &x.attrs,
        Yield(x) => &x.attrs,
        _ => &[],
    }
}

/// The attributes of an item.
fn item_attrs(item: &syn::Item) -> &[Attribute] {
    use syn::Item::*;
    match item {
        Const(x) => &x.attrs,
        Enum(x) => &x.attrs,
        ExternCrate(x) => &x.attrs,
        Fn(x) => &x.attrs,
        ForeignMod(x) => &x.attrs,
        Impl(x) => &x.attrs,
        Macro(x) => &x.attrs,
        Mod(x) => &x.attrs,
        Static(x) => &x.attrs,
        Struct(x) => &x.attrs,
        Trait(x) => &x.attrs,
        TraitAlias(x) => &x.attrs,
        Type(x) => &x.attrs,
        Union(x) => &x.attrs,
        Use(x) => &x.attrs,
        _ => &[],
    }
}

/// Walks one file, keeping the module it is in.
struct Checker<'a> {
    /// The file, relative to `src/`, for messages.
    file: String,
    /// The module being walked (the file's, plus the inline modules entered).
    module: Vec<String>,
    /// Index of the file's layer in [`LAYERS`]; `None` for the crate root.
    layer: Option<usize>,
    /// Names code must not use ([`forbidden_names`]).
    names: &'a [String],
    out: Findings,
}

impl Checker<'_> {
    /// Checks a path as written (`segments`, `shown` for the message) after resolving it.
    fn path(&mut self, segments: &[String], shown: &str) {
        let Some(own) = self.layer else { return };
        let Some(first) = segments.first() else {
            return;
        };
        let mut resolved = match first.as_str() {
            "crate" | "$crate" => Vec::new(),
            "self" | "super" => self.module.clone(),
            _ => return,
        };
        let mut rest = segments;
        if first == "crate" || first == "$crate" || first == "self" {
            rest = &rest[1..];
        }
        while rest.first().is_some_and(|s| s == "super") {
            if resolved.pop().is_none() {
                return; // past the crate root: not a path rustc accepts
            }
            rest = &rest[1..];
        }
        resolved.extend(rest.iter().filter(|s| *s != "self").cloned());
        match resolved.first() {
            Some(top) => {
                if let Some(i) = LAYERS.iter().position(|l| l == top) {
                    if i > own {
                        let full = format!("crate::{}", resolved.join("::"));
                        let is = if full == shown {
                            String::new()
                        } else {
                            format!(" is `{full}`")
                        };
                        self.out.layer.push(format!(
                            "{}: `{shown}`{is}: {} may not use {top}",
                            self.file, LAYERS[own]
                        ));
                    }
                }
            }
            None if shown.ends_with('*') => self.out.layer.push(format!(
                "{}: `{shown}` imports the crate root, every layer",
                self.file
            )),
            None => {}
        }
    }

    /// Checks a `use` tree below `prefix`.
    fn use_tree(&mut self, prefix: &mut Vec<String>, tree: &syn::UseTree) {
        match tree {
            syn::UseTree::Path(p) => {
                prefix.push(p.ident.to_string());
                self.use_tree(prefix, &p.tree);
                prefix.pop();
            }
            syn::UseTree::Name(syn::UseName { ident })
            | syn::UseTree::Rename(syn::UseRename { ident, .. }) => {
                prefix.push(ident.to_string());
                let shown = prefix.join("::");
                self.path(prefix, &shown);
                prefix.pop();
            }
            syn::UseTree::Glob(_) => {
                let shown = format!("{}::*", prefix.join("::"));
                self.path(prefix, &shown);
            }
            syn::UseTree::Group(g) => {
                for t in &g.items {
                    self.use_tree(prefix, t);
                }
            }
        }
    }

    /// Checks a name used in code (an identifier or a string's contents).
    fn name(&mut self, text: &str, what: &str) {
        for n in self.names {
            if text.contains(n.as_str()) {
                self.out
                    .plugin
                    .push(format!("{}: {what} {text:?} names `{n}`", self.file));
            }
        }
    }

    /// Checks the tokens of a macro call or definition: paths from `crate`, `$crate`, `self`
    /// and `super`, identifiers and string literals. A `#[cfg(test)]` in the tokens drops what
    /// follows up to the next `;` or `,`.
    fn tokens(&mut self, tokens: TokenStream) {
        let tts: Vec<TokenTree> = tokens.into_iter().collect();
        let is_colon2 = |j: usize| {
            matches!((tts.get(j), tts.get(j + 1)),
                (Some(TokenTree::Punct(a)), Some(TokenTree::Punct(b)))
                    if a.as_char() == ':' && a.spacing() == Spacing::Joint && b.as_char() == ':')
        };
        let mut i = 0;
        while i < tts.len() {
            match &tts[i] {
                TokenTree::Punct(p) if p.as_char() == '#' => {
                    if let Some(TokenTree::Group(g)) = tts.get(i + 1) {
                        let test = g.delimiter() == Delimiter::Bracket
                            && syn::parse2::<Meta>(g.stream()).is_ok_and(|m| match m {
                                Meta::List(l) if l.path.is_ident("cfg") => {
                                    l.parse_args::<Meta>().is_ok_and(|m| cfg_needs_test(&m))
                                }
                                _ => false,
                            });
                        if test {
                            i += 2;
                            while i < tts.len()
                                && !matches!(&tts[i], TokenTree::Punct(p) if matches!(p.as_char(), ';' | ','))
                            {
                                i += 1;
                            }
                            continue;
                        }
                    }
                }
                TokenTree::Group(g) => self.tokens(g.stream()),
                TokenTree::Literal(l) => match syn::Lit::new(l.clone()) {
                    syn::Lit::Str(s) => self.name(&s.value(), "string"),
                    syn::Lit::ByteStr(s) => {
                        self.name(&String::from_utf8_lossy(&s.value()), "string")
                    }
                    _ => {}
                },
                TokenTree::Ident(id) => {
                    let word = id.to_string();
                    self.name(&word, "identifier");
                    let after_path = i >= 2 && is_colon2(i - 2);
                    if matches!(word.as_str(), "crate" | "self" | "super") && !after_path {
                        let dollar = i >= 1
                            && matches!(&tts[i - 1], TokenTree::Punct(p) if p.as_char() == '$');
                        let mut segments = vec![if dollar {
                            format!("${word}")
                        } else {
                            word.clone()
                        }];
                        let mut j = i + 1;
                        while is_colon2(j) {
                            let Some(TokenTree::Ident(next)) = tts.get(j + 2) else {
                                break;
                            };
                            segments.push(next.to_string());
                            j += 3;
                        }
                        let shown = segments.join("::");
                        self.path(&segments, &shown);
                    }
                }
                _ => {}
            }
            i += 1;
        }
    }
}

impl<'ast> Visit<'ast> for Checker<'_> {
    fn visit_item(&mut self, item: &'ast syn::Item) {
        if !test_only(item_attrs(item)) {
            visit::visit_item(self, item);
        } else if let syn::Item::Mod(m @ syn::ItemMod { content: None, .. }) = item {
            let mut module = self.module.clone();
            module.push(m.ident.to_string());
            self.out.test_children.push(module);
        }
    }

    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        self.module.push(m.ident.to_string());
        if m.content.is_none() {
            if m.attrs.iter().any(|a| a.path().is_ident("path")) {
                self.out.layer.push(format!(
                    "{}: `mod {}` has a #[path], which this check cannot follow",
                    self.file, m.ident
                ));
            }
            self.out.children.push(self.module.clone());
        }
        visit::visit_item_mod(self, m);
        self.module.pop();
    }

    fn visit_item_use(&mut self, u: &'ast syn::ItemUse) {
        if u.leading_colon.is_none() {
            self.use_tree(&mut Vec::new(), &u.tree);
        }
        visit::visit_item_use(self, u);
    }

    fn visit_impl_item(&mut self, i: &'ast syn::ImplItem) {
        let attrs: &[Attribute] = match i {
            syn::ImplItem::Const(x) => &x.attrs,
            syn::ImplItem::Fn(x) => &x.attrs,
            syn::ImplItem::Type(x) => &x.attrs,
            syn::ImplItem::Macro(x) => &x.attrs,
            _ => &[],
        };
        if !test_only(attrs) {
            visit::visit_impl_item(self, i);
        }
    }

    fn visit_trait_item(&mut self, i: &'ast syn::TraitItem) {
        let attrs: &[Attribute] = match i {
            syn::TraitItem::Const(x) => &x.attrs,
            syn::TraitItem::Fn(x) => &x.attrs,
            syn::TraitItem::Type(x) => &x.attrs,
            syn::TraitItem::Macro(x) => &x.attrs,
            _ => &[],
        };
        if !test_only(attrs) {
            visit::visit_trait_item(self, i);
        }
    }

    fn visit_stmt(&mut self, s: &'ast syn::Stmt) {
        let attrs: &[Attribute] = match s {
            syn::Stmt::Local(x) => &x.attrs,
            syn::Stmt::Macro(x) => &x.attrs,
            syn::Stmt::Expr(e, _) => expr_attrs(e),
            syn::Stmt::Item(_) => &[],
        };
        if !test_only(attrs) {
            visit::visit_stmt(self, s);
        }
    }

    fn visit_expr(&mut self, e: &'ast syn::Expr) {
        if !test_only(expr_attrs(e)) {
            visit::visit_expr(self, e);
        }
    }

    fn visit_field(&mut self, f: &'ast syn::Field) {
        if !test_only(&f.attrs) {
            visit::visit_field(self, f);
        }
    }

    fn visit_field_value(&mut self, f: &'ast syn::FieldValue) {
        if !test_only(&f.attrs) {
            visit::visit_field_value(self, f);
        }
    }

    fn visit_variant(&mut self, v: &'ast syn::Variant) {
        if !test_only(&v.attrs) {
            visit::visit_variant(self, v);
        }
    }

    fn visit_arm(&mut self, a: &'ast syn::Arm) {
        if !test_only(&a.attrs) {
            visit::visit_arm(self, a);
        }
    }

    fn visit_attribute(&mut self, a: &'ast Attribute) {
        // Doc comments are prose, not code.
        if !a.path().is_ident("doc") {
            visit::visit_attribute(self, a);
        }
    }

    fn visit_path(&mut self, p: &'ast syn::Path) {
        if p.leading_colon.is_none() {
            let segments: Vec<String> = p.segments.iter().map(|s| s.ident.to_string()).collect();
            let shown = segments.join("::");
            self.path(&segments, &shown);
        }
        visit::visit_path(self, p);
    }

    fn visit_macro(&mut self, m: &'ast syn::Macro) {
        self.visit_path(&m.path);
        self.tokens(m.tokens.clone());
    }

    fn visit_ident(&mut self, i: &'ast proc_macro2::Ident) {
        self.name(&i.to_string(), "identifier");
    }

    fn visit_lit_str(&mut self, s: &'ast syn::LitStr) {
        self.name(&s.value(), "string");
    }

    fn visit_lit_byte_str(&mut self, s: &'ast syn::LitByteStr) {
        self.name(&String::from_utf8_lossy(&s.value()), "string");
    }
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

/// The file of module `module` (`a/b.rs` or `a/b/mod.rs` below `src/`).
fn file_of(module: &[String]) -> String {
    let base = module.join("/");
    let flat = format!("{base}.rs");
    if src().join(&flat).exists() {
        flat
    } else {
        format!("{base}/mod.rs")
    }
}

/// Checks every file of the crate rooted at `root` (relative to `src/`), following its
/// non-test `mod` declarations; returns the findings of all files (with the test-only files'
/// modules in `test_children`), and the files read.
fn check_crate(root: &str) -> (Findings, Vec<String>) {
    let names = forbidden_names();
    let mut all = Findings::default();
    let mut files = Vec::new();
    let mut queue = vec![root.to_string()];
    while let Some(rel) = queue.pop() {
        let path = src().join(&rel);
        let text = std::fs::read_to_string(&path)
            .unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
        let found = check_source(&rel, &text, &names)
            .unwrap_or_else(|e| panic!("parse {}: {e}", path.display()));
        all.layer.extend(found.layer);
        all.plugin.extend(found.plugin);
        all.test_children.extend(found.test_children);
        queue.extend(found.children.iter().map(|c| file_of(c)));
        files.push(rel);
    }
    (all, files)
}

#[test]
fn every_layer_uses_only_the_layers_before_it() {
    let (found, files) = check_crate("lib.rs");
    for layer in LAYERS {
        assert!(
            files.iter().any(|f| f.starts_with(&format!("{layer}/"))),
            "no sources in {layer}: {files:?}"
        );
    }
    assert!(found.layer.is_empty(), "{:#?}", found.layer);
}

/// Every source file is checked, or only a test declares it: nothing is skipped unseen.
#[test]
fn the_check_reads_every_file_but_the_tests() {
    fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
        for entry in std::fs::read_dir(dir).expect("read source dir").flatten() {
            let p = entry.path();
            if p.is_dir() {
                rust_files(&p, out);
            } else if p.extension().is_some_and(|e| e == "rs") {
                out.push(p);
            }
        }
    }
    let (lib, mut read) = check_crate("lib.rs");
    read.extend(check_crate("main.rs").1);
    let tests: Vec<String> = lib.test_children.iter().map(|m| file_of(m)).collect();
    let mut all = Vec::new();
    rust_files(&src(), &mut all);
    let unseen: Vec<String> = all
        .iter()
        .map(|p| {
            let rel = p.strip_prefix(src()).expect("below src");
            rel.to_string_lossy()
                .replace(std::path::MAIN_SEPARATOR, "/")
        })
        .filter(|rel| !read.contains(rel) && !tests.contains(rel))
        .collect();
    assert!(
        unseen.is_empty(),
        "files neither checked nor test-only: {unseen:?}"
    );
    assert!(tests.iter().any(|t| t == "layers.rs"), "{tests:?}");
}

#[test]
fn host_code_names_no_plugin() {
    let (lib, _) = check_crate("lib.rs");
    let (bin, _) = check_crate("main.rs");
    let found: Vec<_> = lib.plugin.into_iter().chain(bin.plugin).collect();
    assert!(found.is_empty(), "{found:#?}");
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer(rel: &str, text: &str) -> Vec<String> {
        check_source(rel, text, &forbidden_names()).unwrap().layer
    }

    fn plugin(rel: &str, text: &str) -> Vec<String> {
        check_source(rel, text, &forbidden_names()).unwrap().plugin
    }

    #[test]
    fn module_paths_follow_the_file_layout() {
        assert_eq!(module_of("film/a/b.rs"), ["film", "a", "b"]);
        assert_eq!(module_of("film/a/mod.rs"), ["film", "a"]);
        assert_eq!(module_of("lib.rs"), Vec::<String>::new());
    }

    #[test]
    fn a_use_group_into_a_later_layer_is_reported() {
        let v = layer("film/mod.rs", "use crate::{scene, cli::X};\n");
        assert_eq!(v.len(), 2, "{v:#?}");
        assert!(
            v[0].contains("`crate::scene`") && v[1].contains("`crate::cli::X`"),
            "{v:#?}"
        );
        let v = layer(
            "film/a.rs",
            "use crate::{engine::{self, Y as Z}, film::ok};\n",
        );
        assert_eq!(v.len(), 2, "{v:#?}");
    }

    #[test]
    fn super_paths_resolve_from_the_files_module() {
        // film/a/b.rs is film::a::b: two `super`s reach film, three the crate root.
        assert!(layer("film/a/b.rs", "use super::super::cli::X;\n").is_empty());
        let v = layer("film/a/b.rs", "use super::super::super::cli::X;\n");
        assert_eq!(v.len(), 1, "{v:#?}");
        assert!(v[0].contains("`crate::cli::X`"), "{v:#?}");
        let v = layer("film/a.rs", "fn f() { super::super::cli::run(); }\n");
        assert_eq!(v.len(), 1, "{v:#?}");
        // An inline module is one more level.
        let v = layer(
            "film/a/b.rs",
            "mod m { use super::super::super::super::cli; }\n",
        );
        assert_eq!(v.len(), 1, "{v:#?}");
        // The same file may reach back into an earlier layer.
        assert!(layer("scene/a/b.rs", "use super::super::super::film::F;\n").is_empty());
    }

    #[test]
    fn paths_in_code_types_and_macros_are_reported() {
        let text = "fn f(x: crate::engine::Engine) -> Vec<crate::chain::Chain> {\n\
                    let y = crate::cli::MAX;\n\
                    println!(\"{}\", crate::cli::NAME);\n\
                    todo!()\n}\n\
                    pub(in crate::film) struct S;\n\
                    macro_rules! m { () => { $crate::chain::go() } }\n";
        let v = layer("scene/x.rs", text);
        assert_eq!(v.len(), 5, "{v:#?}");
    }

    #[test]
    fn a_violation_after_a_mid_file_test_module_is_reported() {
        let text = "use crate::film::F;\n\
                    #[cfg(test)]\nmod tests {\n    use crate::cli::X;\n}\n\
                    fn late() -> crate::cli::Y { todo!() }\n";
        let v = layer("scene/x.rs", text);
        assert_eq!(v.len(), 1, "{v:#?}");
        assert!(v[0].contains("crate::cli::Y"), "{v:#?}");
    }

    #[test]
    fn test_only_code_is_not_checked() {
        let text = "struct S {\n    #[cfg(test)]\n    c: crate::cli::C,\n}\n\
                    impl S {\n    #[cfg(all(test, unix))]\n    fn t() { crate::cli::go(); }\n}\n\
                    fn f() {\n    #[cfg(test)]\n    let _x = \"stock-shade\";\n}\n\
                    macro_rules! m { ($e:expr) => { #[cfg(test)] crate::cli::count(); $e } }\n\
                    #[cfg(not(test))]\nfn kept() { crate::cli::go(); }\n";
        let v = layer("film/x.rs", text);
        assert_eq!(v.len(), 1, "{v:#?}");
        assert!(v[0].contains("crate::cli::go"), "{v:#?}");
        assert!(plugin("film/x.rs", text).is_empty());
        assert!(
            check_source("film/x.rs", "#![cfg(test)]\nuse crate::cli;\n", &[])
                .unwrap()
                .layer
                .is_empty()
        );
    }

    #[test]
    fn a_glob_of_the_crate_root_is_reported() {
        assert_eq!(layer("film/x.rs", "use super::super::*;\n").len(), 1);
        assert_eq!(layer("chain/x.rs", "use crate::cli::*;\n").len(), 1);
        assert!(layer("chain/x.rs", "use super::*;\n").is_empty());
    }

    #[test]
    fn plugin_names_in_code_are_reported_and_prose_is_not() {
        let text = "/// Loads stock-shade.\nfn f() {\n    // adaptive-raygen\n    \
                    let a = \"stock-shade\";\n    let b = adaptive_common::MASK;\n    \
                    println!(\"{}\", \"variance.m2\");\n}\n";
        let v = plugin("chain/x.rs", text);
        assert_eq!(v.len(), 3, "{v:#?}");
    }

    #[test]
    fn file_modules_are_followed_unless_test_only() {
        let f = check_source(
            "scene/mod.rs",
            "mod a;\n#[cfg(test)]\nmod tests;\nmod inline { mod b; }\n",
            &[],
        )
        .unwrap();
        assert_eq!(
            f.children,
            [vec!["scene", "a"], vec!["scene", "inline", "b"]]
        );
        assert_eq!(f.test_children, [vec!["scene", "tests"]]);
    }
}
