//! Provides the helpers of tessera's end-to-end tests: the `tessera` binary and the plugin
//! libraries, built with the same profile as the tests (`cargo test` alone never builds a cdylib
//! for a test to load), the fixture plugins of `tests/fixtures` (a workspace of their own, built
//! into the out-of-tree target directory), plus small readers for the outputs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::OnceLock;

pub use tessera::film::exr::{read_exr, ExrImage};

/// plugins/PLUGINS, the one list of the in-tree plugins: a package name and its kind (`stage`
/// or `common`) a line, `#` comments.
const PLUGINS: &str = include_str!("../../plugins/PLUGINS");

/// One line of plugins/PLUGINS.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct InTreePlugin {
    /// The package name, also its directory under `plugins/`.
    pub package: &'static str,
    /// A stage (cdylib loaded at run time) rather than an rlib its chain's stages share.
    pub stage: bool,
}

/// The in-tree plugins, in the order plugins/PLUGINS lists them.
pub fn in_tree_plugins() -> Vec<InTreePlugin> {
    PLUGINS
        .lines()
        .map(|l| l.split('#').next().unwrap_or_default().trim())
        .filter(|l| !l.is_empty())
        .map(|l| {
            let mut words = l.split_whitespace();
            let package = words.next().expect("a package name");
            let stage = match words.next() {
                Some("stage") => true,
                Some("common") => false,
                other => panic!("plugins/PLUGINS: `{l}`: kind {other:?}, not stage or common"),
            };
            assert!(
                words.next().is_none(),
                "plugins/PLUGINS: `{l}`: two words a line"
            );
            InTreePlugin { package, stage }
        })
        .collect()
}

/// The in-tree stage plugins (the libraries the host loads), in plugins/PLUGINS's order.
pub fn stage_plugins() -> Vec<&'static str> {
    in_tree_plugins()
        .into_iter()
        .filter(|p| p.stage)
        .map(|p| p.package)
        .collect()
}

/// `target/<profile>` of the running test binary.
pub fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    // target/<profile>/deps/<test>-<hash>
    exe.parent()
        .and_then(Path::parent)
        .expect("test binary lives in target/<profile>/deps")
        .to_path_buf()
}

/// Target directory of every build outside tessera's workspace (the example plugins, the
/// fixtures, sdk-version drift plugins): `target/third-party`, so the sdk and its dependencies
/// compile once for all of them. Their libraries land in its `debug/`.
pub fn out_of_tree_target() -> PathBuf {
    profile_dir()
        .parent()
        .expect("target dir")
        .join("third-party")
}

/// Runs `cargo ARGS --target-dir <out_of_tree_target()>` in `manifest_dir`, which holds a
/// workspace of its own, and returns its output (stdout and stderr captured).
pub fn cargo_out_of_tree(manifest_dir: &Path, args: &[&str]) -> Output {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    Command::new(cargo)
        .args(args)
        .arg("--target-dir")
        .arg(out_of_tree_target())
        .current_dir(manifest_dir)
        .env_remove("CARGO_TARGET_DIR")
        .output()
        .expect("run cargo")
}

/// Builds the fixture plugins of `tests/fixtures` once per test process; returns the directory
/// of their libraries.
fn ensure_fixtures_built() -> &'static PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    BUILT.get_or_init(|| {
        let o = cargo_out_of_tree(&repo_root().join("tests/fixtures"), &["build", "--quiet"]);
        assert!(
            o.status.success(),
            "cargo build of tests/fixtures failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        out_of_tree_target().join("debug")
    })
}

/// Builds the binary and every plugin once per test process (a no-op when up to date).
fn ensure_built() -> &'static PathBuf {
    static BUILT: OnceLock<PathBuf> = OnceLock::new();
    BUILT.get_or_init(|| {
        let dir = profile_dir();
        let profile = dir
            .file_name()
            .and_then(|n| n.to_str())
            .expect("profile dir name")
            .to_string();
        let target_dir = dir.parent().expect("target dir").to_path_buf();
        let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
        let mut cmd = Command::new(cargo);
        cmd.arg("build")
            .arg("--quiet")
            .arg("--target-dir")
            .arg(&target_dir)
            .current_dir(env!("CARGO_MANIFEST_DIR"));
        // `debug` is the dev profile's directory; other profiles use their own names.
        match profile.as_str() {
            "debug" => {}
            "release" => {
                cmd.arg("--release");
            }
            other => {
                cmd.arg("--profile").arg(other);
            }
        }
        // The binary and every stage plugin: the artifacts the tests load.
        for p in std::iter::once("tessera").chain(stage_plugins()) {
            cmd.arg("-p").arg(p);
        }
        let status = cmd.status().expect("run cargo build");
        assert!(status.success(), "cargo build of the plugins failed");
        dir
    })
}

/// The `tessera` binary, built.
pub fn tessera_bin() -> PathBuf {
    ensure_built().join(format!("tessera{}", std::env::consts::EXE_SUFFIX))
}

/// File name of the library cargo builds for cdylib package `crate_name`.
pub fn lib_file_name(crate_name: &str) -> String {
    format!(
        "{}{}{}",
        std::env::consts::DLL_PREFIX,
        crate_name.replace('-', "_"),
        std::env::consts::DLL_SUFFIX
    )
}

/// Path of the built plugin library of crate `crate_name` (e.g. `stock-shade`, or a fixture
/// such as `fixture-panic-shade`, which comes from the fixtures' own build).
pub fn plugin_lib(crate_name: &str) -> PathBuf {
    let dir = if crate_name.starts_with("fixture-") {
        ensure_fixtures_built()
    } else {
        ensure_built()
    };
    dir.join(lib_file_name(crate_name))
}

/// The repository root.
pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ is inside the repository")
        .to_path_buf()
}

/// Runs `tessera` with `args` in `cwd`, without TESSERA_PLUGIN_PATH from the environment.
pub fn run_in(cwd: &Path, args: &[&str]) -> Output {
    Command::new(tessera_bin())
        .args(args)
        .current_dir(cwd)
        .env_remove("TESSERA_PLUGIN_PATH")
        .output()
        .expect("run tessera")
}

/// stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts the failure contract: exit code `code`, exactly one non-empty stderr line that
/// contains every `needle`, no panic message, no backtrace.
pub fn assert_one_line_error(o: &Output, code: i32, needles: &[&str]) {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(code), "exit code; stderr: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "expected one error line, got: {err}");
    assert!(
        !err.contains("panicked at") || needles.iter().any(|n| n.contains("panicked")),
        "panic message leaked: {err}"
    );
    assert!(
        !err.contains("RUST_BACKTRACE"),
        "backtrace hint leaked: {err}"
    );
    for n in needles {
        assert!(err.contains(n), "`{n}` missing from: {err}");
    }
}

/// Reads a stats JSON.
pub fn read_stats(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).expect("stats file")).expect("stats JSON")
}
