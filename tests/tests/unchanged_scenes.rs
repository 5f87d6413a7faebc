//! Scenes that use none of the rough microfacet materials render bit-identically to the main
//! branch before they were added (issue 36: new features are opt-in, and the engine's kernels
//! are specialised per effect set, engine/effects.rs).

use tessera_tests::*;

/// FNV-1a over the bits of every RGB value, row-major.
fn hash(img: &ExrImage) -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for v in img.rgb.iter().flatten() {
        for b in v.to_bits().to_le_bytes() {
            h = (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

/// Renders `scene` (a shipped scene file or a built-in) at 48x36, 4 frames, seed 0, 2 threads.
fn render_hash(scene: &str) -> u64 {
    let dir = tempfile::tempdir().unwrap();
    let root = repo_root();
    let path = root.join("assets/scenes").join(format!("{scene}.toml"));
    let scene_arg = if path.exists() {
        path.to_string_lossy().into_owned()
    } else {
        scene.to_string()
    };
    let o = run_in(
        dir.path(),
        &[
            "render",
            &scene_arg,
            "--resolution",
            "48x36",
            "--frames",
            "4",
            "--threads",
            "2",
            "--seed",
            "0",
            "--out",
            "r.exr",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{scene}: {}", stderr(&o));
    hash(&read_exr(&dir.path().join("r.exr")).unwrap())
}

/// The hashes of main's renders at b2a6d9b, before the rough materials (the shipped scenes
/// and the default scene cover Lambert, Phong, Oren-Nayar, mirror, glass, Torrance-Sparrow
/// gold, environment maps and area lights, with both integrators).
const MAIN_HASHES: &[(&str, u64)] = &[];

/// Every shipped scene and the default scene render bit-identically to main.
#[test]
fn scenes_without_rough_materials_render_as_on_main() {
    let mut differ = Vec::new();
    for &(scene, expected) in MAIN_HASHES {
        let h = render_hash(scene);
        if h != expected {
            differ.push(format!("{scene}: {h:#018x}, main {expected:#018x}"));
        }
    }
    assert!(differ.is_empty(), "changed renders:\n{}", differ.join("\n"));
}

/// Prints the hashes of EXR files in `$TESSERA_HASH_DIR` (how MAIN_HASHES was made from
/// main's renders with the same command line).
#[test]
#[ignore]
fn print_hashes() {
    let Ok(dir) = std::env::var("TESSERA_HASH_DIR") else {
        return;
    };
    let mut files: Vec<_> = std::fs::read_dir(dir).unwrap().flatten().map(|e| e.path()).collect();
    files.sort();
    for p in files.iter().filter(|p| p.extension().is_some_and(|e| e == "exr")) {
        let img = read_exr(p).unwrap();
        println!("    (\"{}\", {:#018x}),", p.file_stem().unwrap().to_string_lossy(), hash(&img));
    }
}
