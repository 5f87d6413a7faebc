//! ABI compatibility across sdk versions, with a plugin and a host built against tessera-sdk
//! 0.1.0 as released (`tests/old-layout`, its own workspace with the 0.1.0 sdk vendored).
//!
//! Until sdk 0.1.1 the two directions worked (0.1.1 only appended fields to prefix types). sdk
//! 0.2.0 changed `CameraInfo` (orthographic projection, near clip and pixel filter; a plain
//! `repr(C)` struct inside `FrameInfo`), an incompatible change (docs/abi-versioning.md), so
//! both directions now refuse the other side with the one-line version error instead of
//! running: a 0.1 plugin would read the camera at the wrong offsets. The 0.1.0 workspace still
//! builds and its own host still runs its own plugin, which keeps the probe honest.

use std::path::{Path, PathBuf};
use std::process::Command;

use tessera_tests::*;

/// Builds the 0.1.0 workspace once per test process; returns its library directory.
fn built() -> &'static Path {
    static BUILT: std::sync::OnceLock<PathBuf> = std::sync::OnceLock::new();
    BUILT.get_or_init(|| {
        let o = cargo_out_of_tree(&repo_root().join("tests/old-layout"), &["build", "--quiet"]);
        assert!(
            o.status.success(),
            "cargo build of tests/old-layout failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        out_of_tree_target().join("debug")
    })
}

fn v010_plugin() -> PathBuf {
    built().join(format!(
        "{}fixture_v010_raygen{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ))
}

/// The 0.1.0 host's verdict on `plugin`: `Ok(stdout line)` or `Err(stderr)`.
fn probe(plugin: &Path) -> Result<String, String> {
    let o = Command::new(built().join("v010-host-probe"))
        .arg(plugin)
        .output()
        .expect("run the probe");
    if o.status.success() {
        Ok(String::from_utf8_lossy(&o.stdout).trim().to_string())
    } else {
        Err(String::from_utf8_lossy(&o.stderr).trim().to_string())
    }
}

#[test]
fn current_host_refuses_a_010_plugin_with_the_version_error() {
    let e = tessera::chain::loader::load(&v010_plugin())
        .err()
        .expect("a 0.1.0 plugin is refused since sdk 0.2.0");
    let e = e.to_string();
    assert!(
        e.contains("fixture_v010_raygen")
            && e.contains("built against tessera-sdk 0.1.0")
            && e.contains("tessera-sdk 0.2.0"),
        "{e}"
    );
    assert_eq!(e.lines().count(), 1, "{e}");
    // The contrast: a current plugin loads.
    assert!(tessera::chain::loader::load(&plugin_lib("stock-raygen")).is_ok());
}

#[test]
fn rendering_with_a_010_plugin_fails_with_one_line_naming_it() {
    let dir = tempfile::tempdir().unwrap();
    let old = v010_plugin();
    let o = run_in(
        dir.path(),
        &[
            "render",
            "--frames",
            "1",
            "--resolution",
            "64x48",
            "--quiet",
            "--raygen",
            old.to_str().unwrap(),
            "--out",
            "old.exr",
        ],
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("fixture_v010_raygen") && err.contains("tessera-sdk 0.1.0"),
        "{err}"
    );
    assert!(!dir.path().join("old.exr").exists());
}

#[test]
fn a_010_host_refuses_current_plugins_and_still_runs_its_own() {
    let own = probe(&v010_plugin()).expect("the 0.1.0 host runs its own plugin");
    assert!(
        own.starts_with("ok fixture-v010-raygen RayGeneration live=1024 "),
        "{own}"
    );
    for lib in [
        "stock-raygen",
        "stock-trace",
        "stock-shade",
        "adaptive-shade",
    ] {
        // The probe prints only the first line of abi_stable's report (empty for a layout
        // mismatch), so the refusal itself is what is checked: exit code 1 naming the file.
        let path = plugin_lib(lib);
        let e = probe(&path).expect_err("refused by the 0.1.0 host");
        assert!(
            e.starts_with(&format!("error: {}:", path.display())),
            "{lib}: {e}"
        );
    }
}
