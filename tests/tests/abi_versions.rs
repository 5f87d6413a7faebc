//! ABI compatibility across sdk versions, with a plugin and a host built against tessera-sdk
//! 0.1.0 as released (`tests/old-layout`, its own workspace with the 0.1.0 sdk vendored): the
//! current host loads the 0.1.0 plugin, sees none of the fields 0.1.1 appended (no parameter
//! ranges, no AOVs) and renders it exactly like the stock RayGeneration; the 0.1.0 host loads
//! current plugins, which carry those fields, and gets the same rays.

use std::path::{Path, PathBuf};
use std::process::Command;

use tessera_sdk::abi_stable::std_types::{RSlice, RSliceMut};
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

fn probe(plugin: &Path) -> String {
    let o = Command::new(built().join("v010-host-probe"))
        .arg(plugin)
        .output()
        .expect("run the probe");
    assert!(
        o.status.success(),
        "the 0.1.0 host refused {}: {}",
        plugin.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    String::from_utf8_lossy(&o.stdout).trim().to_string()
}

#[test]
fn current_host_loads_a_010_plugin_without_the_appended_fields() {
    let old = tessera::chain::loader::load(&v010_plugin()).expect("the 0.1.0 plugin loads");
    assert_eq!(old.manifest.name.as_str(), "fixture-v010-raygen");
    assert_eq!(old.manifest.params.len(), 1, "the schema crossed the ABI");
    assert!(old.module.param_ranges().is_none() && old.module.aovs().is_none());
    assert!(old.ranges.is_empty() && old.aovs.is_empty());
    // The contrast: a current plugin has the appended fields.
    let new = tessera::chain::loader::load(&plugin_lib("adaptive-raygen")).unwrap();
    assert!(new.module.aovs().is_some());
    assert_eq!((new.ranges.len(), new.aovs.len()), (3, 3));

    // The appended trait method falls back to its default on the 0.1.0 stage object.
    let stage = (old.module.create())(RSlice::from_slice(&[tessera_sdk::abi::ParamValue {
        name: "unused".into(),
        value: tessera_sdk::abi::Value::Int(3),
    }]))
    .into_result()
    .expect("create");
    let scene = tessera::scene::builtin::default_scene();
    let settings = tessera::engine::EngineSettings::for_scene(&scene, 1);
    let engine = tessera::engine::Engine::new(scene, settings);
    let buffers = tessera::chain::services::SharedBuffers::default();
    let services = tessera::chain::services::HostServices::new(&engine, &buffers);
    let mut fb = tessera::film::Framebuffer::new(32, 32);
    let shared = fb.shared();
    let camera = engine.scene.camera.info(32, 32).unwrap();
    let ctx = tessera_sdk::abi::FrameContext {
        info: tessera::chain::frame_info(&engine, 0, 0, 32, 32, camera),
        framebuffer: shared.view(),
        engine: services.handle(),
    };
    let mut tile = tessera_sdk::abi::Tile::empty();
    tile.width = 32;
    tile.height = 32;
    let mut out = vec![0.0f32; 32 * 32];
    let r = stage.fill_aov(&ctx, 0, &tile, RSliceMut::from_mut_slice(&mut out));
    let e = r.into_result().expect_err("a 0.1.0 stage has no AOVs");
    assert!(e.to_string().contains("declares no AOVs"), "{e}");
}

#[test]
fn a_010_plugin_renders_exactly_like_the_stock_raygen() {
    let dir = tempfile::tempdir().unwrap();
    let old = v010_plugin();
    let common = [
        "render",
        "--frames",
        "3",
        "--resolution",
        "64x48",
        "--quiet",
    ];
    let o = run_in(
        dir.path(),
        &[
            &common[..],
            &["--raygen", old.to_str().unwrap(), "--out", "old.exr"],
        ]
        .concat(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = run_in(dir.path(), &[&common[..], &["--out", "new.exr"]].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    let (a, b) = (
        read_exr(&dir.path().join("old.exr")).unwrap(),
        read_exr(&dir.path().join("new.exr")).unwrap(),
    );
    assert_eq!(a.rgb, b.rgb, "bit-identical colours");
    assert_eq!(a.samples, b.samples);
    // `tessera plugins` lists it with its parameter and no range or AOV.
    let o = run_in(
        dir.path(),
        &[
            "plugins",
            "--plugin-dir",
            old.parent().unwrap().to_str().unwrap(),
        ],
    );
    let out = String::from_utf8_lossy(&o.stdout);
    let line = out
        .lines()
        .skip_while(|l| !l.starts_with("fixture-v010-raygen"))
        .nth(2)
        .unwrap_or_default();
    assert!(line.contains("--set raygen.unused=3 (int)"), "{out}");
    assert!(
        !stderr(&o).contains("fixture_v010_raygen"),
        "{}",
        stderr(&o)
    );
}

#[test]
fn a_010_host_loads_current_plugins_and_gets_the_same_rays() {
    let old = probe(&v010_plugin());
    let new = probe(&plugin_lib("stock-raygen"));
    assert!(
        old.starts_with("ok fixture-v010-raygen RayGeneration live=1024 "),
        "{old}"
    );
    assert!(
        new.starts_with("ok stock-raygen RayGeneration live=1024 "),
        "{new}"
    );
    let checksum = |s: &str| s.rsplit(' ').next().unwrap_or_default().to_string();
    assert_eq!(
        checksum(&old),
        checksum(&new),
        "same jitter in both sdk versions"
    );
    // Shade and Trace stages too (no rays: nothing to shade, but every call crosses the ABI).
    for lib in ["stock-trace", "stock-shade", "adaptive-shade"] {
        let line = probe(&plugin_lib(lib));
        assert!(line.starts_with(&format!("ok {lib} ")), "{line}");
    }
}
