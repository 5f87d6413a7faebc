//! Checks that the thesis's scenes render bit-identically to what they rendered before
//! Mitsuba's emitters and integrators were added (the new paths are opt-in).

use glam::Vec3;

use super::keys::apply_host_keys;
use super::{Engine, EngineSettings};

/// FNV-1a over the radiance bits of a 16x12 image of pixel-centre rays, frames 0 and 1, of
/// scene `spec` with its own settings (and `[render.set]`), seed 1.
fn image_hash(spec: &str) -> u64 {
    let scene = crate::scene::load(spec).unwrap();
    let mut settings = EngineSettings::for_scene(&scene, 1);
    let mut overrides = scene.effect_overrides;
    apply_host_keys(&scene.render_set, &mut settings, &mut overrides).unwrap();
    let mut scene = scene;
    scene.effect_overrides = overrides;
    let engine = Engine::new(scene, settings);
    let (w, h) = (16u32, 12u32);
    let cam = engine.scene.camera.info(w, h).unwrap();
    let mut hash = 0xcbf2_9ce4_8422_2325u64;
    for frame in 0..2u32 {
        for y in 0..h {
            for x in 0..w {
                let (o, d) = cam.primary_ray(x as f32 + 0.5, y as f32 + 0.5);
                let hit = engine.accel().closest(o, d, f32::INFINITY);
                let light = engine.light_for_frame(frame);
                let (l, _): (Vec3, u64) = (engine.kernel)(&engine, y * w + x, frame, light, d, hit);
                for c in l.to_array() {
                    for b in c.to_bits().to_le_bytes() {
                        hash = (hash ^ u64::from(b)).wrapping_mul(0x100_0000_01b3);
                    }
                }
            }
        }
    }
    hash
}

/// The default scene and every scene in assets/scenes render bit-identically to main before
/// the Mitsuba lights (the hashes were taken there, with this same function).
#[test]
fn thesis_scenes_render_as_before_the_mitsuba_lights() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes");
    let mut got = vec![("default".to_string(), image_hash("default"))];
    let mut files: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    for f in files {
        let name = f.file_name().unwrap().to_string_lossy().into_owned();
        got.push((name, image_hash(f.to_str().unwrap())));
    }
    let text: String = got.iter().map(|(n, h)| format!("{n} {h:016x}\n")).collect();
    if let Some(out) = std::env::var_os("TESSERA_IDENTICAL_OUT") {
        std::fs::write(out, &text).unwrap();
    }
    assert_eq!(
        text, EXPECTED,
        "a thesis scene renders differently from main: new features must be opt-in"
    );
}

/// The hashes on main at b2a6d9b (before this branch), by this file's `image_hash`
/// (`TESSERA_IDENTICAL_OUT=FILE` writes them).
const EXPECTED: &str = "\
default 9b1d7db09ee5fd37\n\
armadillo-gold-env.toml c04f61a3acf24386\n\
armadillo-phong-white.toml c4f060e8708214c1\n\
bunny-diffuse-env.toml 1ef6f9f42c165491\n\
bunny-shadow.toml bc4985808ab62135\n\
cornell-spheres.toml 422b635442a50238\n\
cornell.toml c7150849f7c57003\n\
dragon-env.toml ff0fc9416774a497\n\
dragon-phong-env.toml 759cc9734c6e6b11\n\
dragon-white.toml 026177e7d6f472b1\n\
materials.toml 2f43a1d6f1c0378f\n\
menger.toml 4f5bd2a115fb55b9\n\
";
