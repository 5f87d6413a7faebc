//! Provides the check that the host's layers depend one way (docs/architecture.md, "Layers of
//! the host"): `film -> scene -> engine -> chain -> cli`, each using only the layers before it,
//! and that no host code names a particular plugin.

use std::path::{Path, PathBuf};

/// The layers in order; a module may use only those before it.
const LAYERS: &[&str] = &["film", "scene", "engine", "chain", "cli"];

/// Names of the in-tree plugins and their private buffers, which host code must not use
/// (outside `ChainSpec::preset`, which builds the preset names from the chain's name).
const PLUGIN_NAMES: &[&str] = &[
    "stock-raygen",
    "stock-trace",
    "stock-shade",
    "adaptive-raygen",
    "adaptive-trace",
    "adaptive-shade",
    "adaptive_common",
    "adaptive-common",
    "adaptive.mask",
    "adaptive.old_image",
    "adaptive.criterion",
    "variance-raygen",
    "variance-shade",
    "variance_common",
    "variance-common",
    "variance.m2",
    "variance.mask",
];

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

/// The code of `path` without comments and without its `#[cfg(test)]` modules (tests may
/// name plugins, e.g. to load them).
fn code(path: &Path) -> String {
    let text = std::fs::read_to_string(path).expect("read source");
    let text = match text.find("#[cfg(test)]\nmod tests") {
        Some(i) => &text[..i],
        None => &text,
    };
    text.lines()
        .map(|l| l.split("//").next().unwrap_or_default())
        .collect::<Vec<_>>()
        .join("\n")
}

fn src() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("src")
}

#[test]
fn every_layer_uses_only_the_layers_before_it() {
    let mut violations = Vec::new();
    for (i, layer) in LAYERS.iter().enumerate() {
        let mut files = Vec::new();
        rust_files(&src().join(layer), &mut files);
        assert!(!files.is_empty(), "no sources in {layer}");
        for f in files {
            let code = code(&f);
            for later in &LAYERS[i + 1..] {
                if code.contains(&format!("crate::{later}")) {
                    violations.push(format!("{} uses crate::{later}", f.display()));
                }
            }
        }
    }
    assert!(violations.is_empty(), "{violations:#?}");
}

#[test]
fn host_code_names_no_plugin() {
    let mut files = Vec::new();
    rust_files(&src(), &mut files);
    let mut found = Vec::new();
    for f in files.iter().filter(|f| !f.ends_with("layers.rs")) {
        let code = code(f);
        for name in PLUGIN_NAMES {
            if code.contains(name) {
                found.push(format!("{} names `{name}`", f.display()));
            }
        }
    }
    assert!(found.is_empty(), "{found:#?}");
}
