//! Every shipped plugin's examples ([`tessera_sdk::prelude::ManifestBuilder::example`]) run:
//! each command line, at 32x32 pixels and 2 frames into a temporary EXR (its `--resolution`,
//! `--frames` and `--out` replaced or appended), exits 0. Examples are data, so a documented
//! command that stops working fails here (STYLE.md 10).

use tessera_tests::*;

/// The plugins tessera ships.
const SHIPPED: &[&str] = &[
    "stock-raygen",
    "stock-trace",
    "stock-shade",
    "adaptive-raygen",
    "adaptive-trace",
    "adaptive-shade",
    "variance-raygen",
    "variance-shade",
];

/// `command` (without `tessera`) made small: `--resolution 32x32 --frames 2 --out OUT --quiet`,
/// replacing flags of those names, and repository-relative paths made absolute.
fn small(command: &str, out: &str) -> Vec<String> {
    let mut words = command.split_whitespace();
    assert_eq!(
        words.next(),
        Some("tessera"),
        "`{command}` starts with tessera"
    );
    let mut args = Vec::new();
    let mut skip = false;
    for w in words {
        if std::mem::take(&mut skip) {
            continue;
        }
        if matches!(w, "--resolution" | "--frames" | "--out") {
            skip = true;
            continue;
        }
        if w == "--until-converged" || w == "--quiet" {
            continue;
        }
        if w.starts_with("assets/") {
            args.push(repo_root().join(w).display().to_string());
        } else {
            args.push(w.to_string());
        }
    }
    args.extend(
        [
            "--resolution",
            "32x32",
            "--frames",
            "2",
            "--out",
            out,
            "--quiet",
        ]
        .map(String::from),
    );
    args
}

#[test]
fn every_shipped_plugin_has_examples_and_each_one_runs() {
    let dir = tempfile::tempdir().unwrap();
    let mut ran = 0;
    for name in SHIPPED {
        let plugin = tessera::chain::loader::load(&plugin_lib(name)).unwrap();
        let n = plugin.examples.len();
        assert!((1..=3).contains(&n), "{name} has {n} examples");
        for (i, e) in plugin.examples.iter().enumerate() {
            assert!(!e.what.is_empty(), "{name} example {i} says what it shows");
            let out = dir.path().join(format!("{name}-{i}.exr"));
            let args = small(&e.command, out.to_str().unwrap());
            let args: Vec<&str> = args.iter().map(String::as_str).collect();
            let o = run_in(dir.path(), &args);
            assert!(
                o.status.success(),
                "{name}: `{}` failed: {}",
                e.command,
                stderr(&o)
            );
            assert!(out.is_file(), "{name}: `{}` wrote no image", e.command);
            ran += 1;
        }
    }
    assert!(ran >= SHIPPED.len());
}

#[test]
fn tessera_plugins_lists_the_examples() {
    let o = run_in(&repo_root(), &["plugins"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    let listed =
        "example: tessera render assets/scenes/cornell.toml --chain adaptive --set n_eps=20";
    assert!(text.contains(listed), "{text}");
}
