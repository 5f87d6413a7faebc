//! Third-party stage development: the out-of-tree example plugins build against the sdk alone,
//! pass their own unit tests and render mixed into the stock chain; plugins built against
//! another sdk version are refused with a clear error; `docs/plugins.md` matches the manifests;
//! the test fixtures stay out of tessera's workspace build.

use std::path::{Path, PathBuf};
use std::process::Command;

use tessera_sdk::abi_stable::library::RootModule;
use tessera_tests::*;

fn cargo_build(manifest_dir: &Path) {
    let o = cargo_out_of_tree(manifest_dir, &["build", "--quiet"]);
    assert!(
        o.status.success(),
        "cargo build in {} failed: {}",
        manifest_dir.display(),
        stderr(&o)
    );
}

fn ext_lib(name: &str) -> PathBuf {
    out_of_tree_target().join("debug").join(lib_file_name(name))
}

#[test]
fn example_plugins_build_out_of_tree_and_render_in_a_mixed_chain() {
    let example = repo_root().join("examples/third-party-plugin");
    cargo_build(&example);
    let raygen = ext_lib("example-stratified-raygen");
    let shade = ext_lib("example-ao-shade");
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(
        dir.path(),
        &[
            "render",
            "--resolution",
            "64x48",
            "--frames",
            "4",
            "--quiet",
            "--raygen",
            raygen.to_str().unwrap(),
            "--shade",
            shade.to_str().unwrap(),
            "--out",
            "ao.exr",
            "--stats",
            "s.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let stats = read_stats(&dir.path().join("s.json"));
    let names: Vec<&str> = stats["chain"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        [
            "example-stratified-raygen",
            "stock-trace",
            "example-ao-shade"
        ]
    );
    let img = read_exr(&dir.path().join("ao.exr")).unwrap();
    assert!(img
        .rgb
        .iter()
        .flatten()
        .all(|v| v.is_finite() && (0.0..=1.0).contains(v)));
    // Ambient occlusion: misses are white, the floor under the objects is darker.
    let min = img.rgb.iter().map(|p| p[0]).fold(f32::INFINITY, f32::min);
    let max = img.rgb.iter().map(|p| p[0]).fold(0.0f32, f32::max);
    assert!(max > 0.9 && min < 0.6, "AO range {min}..{max}");
    assert!(img.samples.unwrap().iter().all(|&s| s == 4));
}

/// A third-party chain A/B'd against stock through `--chains`: the report's header names every
/// stage of both chains with its plugin, library file and sdk version, and every parameter with
/// the value used, a default and a `--set` value alike.
#[test]
fn a_third_party_chain_is_ab_compared_and_the_header_says_what_ran() {
    let example = repo_root().join("examples/third-party-plugin");
    cargo_build(&example);
    let shade = ext_lib("example-ao-shade");
    let dir = tempfile::tempdir().unwrap();
    // A chain file: `--chains` splits its list at commas, and a path holds slashes.
    std::fs::write(
        dir.path().join("ao.toml"),
        format!("[chain]\nshade = \"{}\"\n", shade.display()),
    )
    .unwrap();
    let chain = "ao=ao.toml";
    let o = run_in(
        dir.path(),
        &[
            "ab",
            "default",
            "--quick",
            "--sections",
            "times",
            "--chains",
            &format!("stock,{chain}"),
            "--set",
            "ao.radius=0.5",
            "--report",
            "r",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(dir.path().join("r/report.md")).unwrap();
    let header = &md[md.find("## What ran").expect("a header")..];
    let header = &header[..header.find("\n## 1.").unwrap_or(header.len())];
    let row = |chain: &str, stage: &str| {
        header
            .lines()
            .find(|l| l.starts_with(&format!("| {chain} | {stage} |")))
            .unwrap_or_else(|| panic!("no row for {chain} {stage}: {header}"))
            .to_string()
    };
    let ao = row("ao", "shade");
    assert!(ao.contains("example-ao-shade"), "{ao}");
    assert!(
        ao.contains(shade.to_str().unwrap()),
        "the library file: {ao}"
    );
    assert!(ao.contains("radius=0.5"), "the --set value: {ao}");
    assert!(
        ao.contains("samples=1") && ao.contains("mode=ao"),
        "the defaults: {ao}"
    );
    assert!(
        ao.contains(&format!("| {} |", tessera_sdk_version())),
        "sdk version: {ao}"
    );
    assert!(row("ao", "trace").contains("stock-trace"));
    assert!(row("stock", "shade").contains("stock-shade"));
    assert!(row("stock", "raygen").contains("jitter=true"));
    for needle in [
        "Host keys: integrator=",
        "Machine: ",
        "hardware threads",
        "commit ",
    ] {
        assert!(header.contains(needle), "{needle}: {header}");
    }
}

/// The sdk version the example plugins are built against: this repository's.
fn tessera_sdk_version() -> String {
    let toml = std::fs::read_to_string(repo_root().join("sdk/Cargo.toml")).unwrap();
    toml.lines()
        .find_map(|l| l.strip_prefix("version = "))
        .map(|v| v.trim_matches('"').to_string())
        .expect("sdk/Cargo.toml has a version")
}

/// Builds a tiny RayGeneration against a copy of the sdk whose version is `version`.
fn plugin_against_sdk_version(version: &str) -> PathBuf {
    let root = out_of_tree_target().join(format!("drift-{version}"));
    let sdk = root.join("sdk");
    std::fs::create_dir_all(sdk.join("src")).unwrap();
    // Every source file of the sdk, so a new module needs no change here.
    for entry in std::fs::read_dir(repo_root().join("sdk/src")).unwrap() {
        let path = entry.unwrap().path();
        if path.extension().is_some_and(|e| e == "rs") {
            std::fs::copy(&path, sdk.join("src").join(path.file_name().unwrap())).unwrap();
        }
    }
    std::fs::write(
        sdk.join("Cargo.toml"),
        format!(
            "[package]\nname = \"tessera-sdk\"\nversion = \"{version}\"\nedition = \"2021\"\n\n\
             [dependencies]\nabi_stable = \"=0.11.3\"\nglam = \"=0.34.3\"\n\n\
             [features]\ntesting = []\n"
        ),
    )
    .unwrap();
    let plugin = root.join("plugin");
    std::fs::create_dir_all(plugin.join("src")).unwrap();
    std::fs::write(
        plugin.join("Cargo.toml"),
        "[package]\nname = \"drift-raygen\"\nversion = \"0.1.0\"\nedition = \"2021\"\n\n\
         [workspace]\n\n[lib]\ncrate-type = [\"cdylib\"]\n\n\
         [dependencies]\ntessera-sdk = { path = \"../sdk\" }\n",
    )
    .unwrap();
    std::fs::write(
        plugin.join("src/lib.rs"),
        r#"use tessera_sdk::prelude::*;
struct R;
impl TileStage for R {
    fn process_tile(&self, _: &FrameContext, _: &mut Tile) -> Result<(), PluginError> { Ok(()) }
}
fn manifest() -> PluginManifest {
    ManifestBuilder::new("drift-raygen", "0.1.0", StageKind::RayGeneration).build()
}
fn create(_: &Params<'_>) -> Result<R, PluginError> { Ok(R) }
tessera_sdk::export_stage!(manifest: manifest, create: create);
"#,
    )
    .unwrap();
    // Start from the workspace's lock file so the copied sdk resolves the same versions.
    let lock = repo_root().join("Cargo.lock");
    std::fs::copy(lock, plugin.join("Cargo.lock")).unwrap();
    cargo_build(&plugin);
    ext_lib("drift-raygen")
}

#[test]
fn plugins_built_against_an_incompatible_sdk_are_refused_in_both_directions() {
    // The sdk's version, which the host reports (the tests crate has its own).
    let host_version = <tessera_sdk::abi::StageModule_Ref as RootModule>::VERSION_STRINGS
        .version
        .as_str();
    // A newer and an older semver-incompatible sdk than this host's 0.2.x.
    for version in ["0.3.0", "0.1.1"] {
        let lib = plugin_against_sdk_version(version);
        let dir = tempfile::tempdir().unwrap();
        let o = run_in(
            dir.path(),
            &[
                "render",
                "--resolution",
                "8x8",
                "--frames",
                "1",
                "--raygen",
                lib.to_str().unwrap(),
            ],
        );
        assert_one_line_error(
            &o,
            2,
            &[
                lib.to_str().unwrap(),
                &format!("built against tessera-sdk {version}"),
                &format!("tessera-sdk {host_version}"),
            ],
        );
    }
}

#[test]
fn docs_plugins_md_is_generated_from_the_manifests() {
    // A directory holding only the binary and the shipped plugins, so test fixtures are not
    // discovered next to the executable.
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join(tessera_bin().file_name().unwrap());
    std::fs::copy(tessera_bin(), &bin).unwrap();
    for p in stage_plugins() {
        let lib = plugin_lib(p);
        std::fs::copy(&lib, dir.path().join(lib.file_name().unwrap())).unwrap();
    }
    let o = Command::new(&bin)
        .args(["plugins", "--markdown"])
        .env_remove("TESSERA_PLUGIN_PATH")
        .output()
        .unwrap();
    assert!(o.status.success());
    let generated = String::from_utf8(o.stdout).unwrap();
    let committed = std::fs::read_to_string(repo_root().join("docs/plugins.md")).unwrap();
    assert!(
        generated == committed,
        "docs/plugins.md is stale; regenerate it with `tessera plugins --markdown > docs/plugins.md` \
         (from a directory with only the shipped plugins)"
    );
}

/// Sum of N over the `test result: ok. N passed` lines of cargo test's output, and how many such
/// lines had N > 0.
fn passed(stdout: &str) -> (u32, usize) {
    let counts: Vec<u32> = stdout
        .lines()
        .filter_map(|l| l.trim().strip_prefix("test result: ok. "))
        .filter_map(|rest| rest.split(' ').next()?.parse().ok())
        .collect();
    (
        counts.iter().sum(),
        counts.iter().filter(|&&n| n > 0).count(),
    )
}

#[test]
fn example_plugins_unit_tests_pass() {
    // `cargo test --workspace` does not reach the example workspace; run its tests here.
    let example = repo_root().join("examples/third-party-plugin");
    let o = cargo_out_of_tree(&example, &["test"]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "cargo test in {} failed:\n{stdout}\n{}",
        example.display(),
        stderr(&o)
    );
    let (total, binaries) = passed(&stdout);
    // Both crates' unit tests ran.
    assert!(
        total > 0 && binaries >= 2,
        "{total} tests passed in {binaries} binaries:\n{stdout}"
    );
}

#[test]
fn passed_counts_only_successful_result_lines() {
    let out = "running 8 tests\ntest result: ok. 8 passed; 0 failed; 0 ignored\n\
               test result: ok. 0 passed; 0 failed\ntest result: FAILED. 3 passed; 1 failed\n\
               test result: ok. 10 passed; 0 failed\n";
    assert_eq!(passed(out), (18, 2));
}

/// Names of the packages of the workspace whose root is `dir` (`cargo metadata --no-deps`).
fn workspace_packages(dir: &Path) -> Vec<String> {
    let cargo = std::env::var_os("CARGO").unwrap_or_else(|| "cargo".into());
    let o = Command::new(cargo)
        .args([
            "metadata",
            "--no-deps",
            "--offline",
            "--format-version",
            "1",
        ])
        .current_dir(dir)
        .output()
        .expect("run cargo metadata");
    assert!(o.status.success(), "cargo metadata: {}", stderr(&o));
    let meta: serde_json::Value = serde_json::from_slice(&o.stdout).expect("metadata JSON");
    meta["packages"]
        .as_array()
        .expect("packages")
        .iter()
        .map(|p| p["name"].as_str().expect("name").to_string())
        .collect()
}

#[test]
fn the_workspace_build_contains_no_test_fixture() {
    // `cargo build --workspace` builds exactly these packages; a fixture among them would land
    // beside the real plugins and be listed by `tessera plugins`.
    let root = workspace_packages(&repo_root());
    assert!(root.iter().any(|p| p == "stock-shade"), "{root:?}");
    let leaked: Vec<&String> = root.iter().filter(|p| p.starts_with("fixture-")).collect();
    assert!(
        leaked.is_empty(),
        "fixtures in the root workspace: {leaked:?}"
    );
    let fixtures = workspace_packages(&repo_root().join("tests/fixtures"));
    // Seven since nan-shade (NaN or no samples, for the stage-fault tests) joined.
    assert_eq!(fixtures.len(), 7, "{fixtures:?}");
    assert!(
        fixtures.iter().all(|p| p.starts_with("fixture-")),
        "{fixtures:?}"
    );
}
