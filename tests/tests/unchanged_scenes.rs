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

/// The hashes of main's renders at b2a6d9b, before the rough materials, made with main's
/// binary and the command line of `render_hash` (`tessera render SCENE --resolution 48x36
/// --frames 4 --threads 2 --out r.exr`, hashed as here). The shipped scenes and the default
/// scene cover Lambert, Phong, Oren-Nayar, mirror, glass, Torrance-Sparrow
/// gold, environment maps and area lights, with both integrators).
const MAIN_HASHES: &[(&str, u64)] = &[
    ("armadillo-gold-env", 0x180c396ef665a70f),
    ("armadillo-phong-white", 0x2add60672af2ff3f),
    ("bunny-diffuse-env", 0x1fe139d89e0a73a5),
    ("bunny-shadow", 0xedae14124d6b5066),
    ("cornell-spheres", 0xa0dd055f0fe560fe),
    ("cornell", 0xf42eedc8a9c8108c),
    ("default", 0x6c0ef0ace1e4e805),
    ("dragon-env", 0xf263937b0d4b86e0),
    ("dragon-phong-env", 0x576a1e9e6e6d0fd7),
    ("dragon-white", 0xe356208d5694a51d),
    ("materials", 0x438fc326a24cf7ca),
    ("menger", 0x571c5150f9c6cc61),
];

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
