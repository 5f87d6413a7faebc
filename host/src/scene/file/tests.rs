//! Provides the tests of the TOML scene format: unknown keys and bad values are errors naming
//! the key and the file, every shipped scene loads, and mutated files never panic.

use super::*;

fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

fn error_of(text: &str) -> String {
    let dir = tempfile::tempdir().unwrap();
    let p = write(dir.path(), "s.toml", text);
    match load(&p) {
        Ok(_) => panic!("accepted: {text}"),
        Err(e) => {
            let e = e.to_string();
            assert!(e.contains("s.toml"), "error does not name the file: {e}");
            assert_eq!(e.lines().count(), 1, "{e}");
            e
        }
    }
}

const CUBE: &str = "[[mesh]]\nshape = \"cube\"\n";

#[test]
fn unknown_keys_are_errors_naming_key_and_file() {
    let e = error_of(&format!("colour = 1\n{CUBE}"));
    assert!(e.contains("`colour`"), "{e}");
    let e = error_of("[[mesh]]\nshape = \"cube\"\ncolour = 1\n");
    assert!(
        e.contains("`mesh[0].colour`") && e.contains("accepted here"),
        "{e}"
    );
    let e = error_of(&format!(
        "{CUBE}[camera]\nposition = [0, 0, 5]\nlook_at = [0, 0, 0]\nfov_y = 3\n"
    ));
    assert!(e.contains("`camera.fov_y`"), "{e}");
    let e = error_of(&format!("{CUBE}[effects]\nshadow = false\n"));
    assert!(e.contains("`effects.shadow`"), "{e}");
}

#[test]
fn bad_values_are_errors_naming_the_key() {
    for (text, key) in [
        (
            format!("{CUBE}[[material]]\nname = \"m\"\ntype = \"velvet\"\n"),
            "material[0].type",
        ),
        (
            format!("{CUBE}[[light]]\ntype = \"spot\"\n"),
            "light[0].type",
        ),
        (
            format!("{CUBE}[[light]]\ntype = \"point\"\n"),
            "light[0].position",
        ),
        (
            format!("{CUBE}[render]\nresolution = [0, 10]\n"),
            "render.resolution",
        ),
        (
            format!("{CUBE}[render]\nresolution = [1000000, 1000000]\n"),
            "render.resolution",
        ),
        (
            "[[mesh]]\nshape = \"cube\"\nmaterial = \"nope\"\n".into(),
            "mesh[0].material",
        ),
        (
            "[[mesh]]\nshape = \"menger\"\nlevel = 9\n".into(),
            "mesh[0].level",
        ),
        (
            "[[mesh]]\nshape = \"cube\"\nscale = -1\n".into(),
            "mesh[0].scale",
        ),
        (
            format!("{CUBE}[[material]]\nname = \"g\"\ntype = \"fresnel\"\nior = -2\n"),
            "material[0]",
        ),
        (
            format!("{CUBE}[[material]]\nname = \"p\"\ntype = \"phong\"\ntransparency = 2\n"),
            "material[0]",
        ),
        (
            format!("{CUBE}[environment]\nfile = \"missing.exr\"\n"),
            "missing.exr",
        ),
        ("[[mesh]]\nfile = \"missing.ply\"\n".into(), "missing.ply"),
    ] {
        let e = error_of(&text);
        assert!(e.contains(key), "`{key}` not in: {e}");
    }
    let e = error_of("[[mesh]\nshape = 1");
    assert!(e.contains("line 1"), "{e}");
}

#[test]
fn materials_transforms_and_lights_are_read() {
    let dir = tempfile::tempdir().unwrap();
    let p = write(
        dir.path(),
        "s.toml",
        r#"
headlight = false
[render]
resolution = [64, 32]
frames = 7
max_depth = 2
set = { "raygen.jitter" = false }
[camera]
position = [0, 0, 5]
direction = [0, 0, -1]
fov = 30
[[material]]
name = "p"
type = "phong"
diffuse = [0.5, 0.2, 0.7]
[[material]]
name = "lamp"
type = "emissive"
emission = [2, 2, 2]
[[mesh]]
shape = "cube"
material = "p"
translate = [1, 2, 3]
scale = 2
[[mesh]]
shape = "quad"
material = "lamp"
translate = [0, 3, 0]
[[mesh]]
shape = "sphere"
material = "gold"
[[light]]
type = "directional"
direction = [0, -1, 0]
irradiance = 3
[effects]
refraction = false
"#,
    );
    let s = load(&p).unwrap();
    assert_eq!(s.resolution, (64, 32));
    assert_eq!(s.frames, 7);
    assert_eq!(s.max_depth, 2);
    assert!(!s.headlight);
    assert_eq!(
        s.render_set,
        vec![("raygen.jitter".to_string(), "false".to_string())]
    );
    assert_eq!(s.effect_overrides.refraction, Some(false));
    assert_eq!(s.camera.fov_deg, 30.0);
    // The cube was scaled by 2 and moved to (1, 2, 3).
    let (lo, hi) = {
        let cube: Vec<_> = s.triangles.iter().take(12).flatten().copied().collect();
        (
            cube.iter().fold(Vec3::splat(f32::MAX), |a, b| a.min(*b)),
            cube.iter().fold(Vec3::splat(f32::MIN), |a, b| a.max(*b)),
        )
    };
    assert!((lo - Vec3::new(0.0, 1.0, 2.0)).length() < 1e-5, "{lo}");
    assert!((hi - Vec3::new(2.0, 3.0, 4.0)).length() < 1e-5, "{hi}");
    // One directional light and one area light (the emissive quad).
    assert!(matches!(s.lights[0], Light::Directional { .. }));
    assert!(matches!(&s.lights[1], Light::Area { triangles, .. } if triangles.len() == 2));
    assert_eq!(s.lights.len(), 2);
    assert!(s
        .materials
        .iter()
        .any(|m| m.name == "gold" && m.bsdf.is_glossy()));
}

proptest::proptest! {
    #![proptest_config(proptest::prelude::ProptestConfig::with_cases(64))]
    /// Random byte mutations and truncations of real scene files: an error or a valid
    /// scene, never a panic.
    #[test]
    fn mutated_scene_files_never_panic(
        which in 0usize..3,
        edits in proptest::collection::vec((0usize..4096, proptest::prelude::any::<u8>()), 0..8),
        cut in 0usize..4096,
    ) {
        let names = ["bunny-shadow.toml", "cornell.toml", "menger.toml"];
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes").join(names[which]);
        let mut bytes = std::fs::read(&path).unwrap();
        for (at, b) in edits {
            if !bytes.is_empty() {
                let i = at % bytes.len();
                bytes[i] = b;
            }
        }
        bytes.truncate(cut.max(1));
        let text = String::from_utf8_lossy(&bytes);
        let _ = parse(&text, &path);
    }
}

#[test]
fn every_shipped_scene_loads() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            let s = load(&p).unwrap_or_else(|e| panic!("{e}"));
            assert!(!s.triangles.is_empty());
            // Shipped scenes load cleanly (their maps' small negative components from lossy
            // compression are clamped without a warning).
            assert_eq!(s.warnings, Vec::<String>::new(), "{}", p.display());
            assert!(
                s.camera.info(s.resolution.0, s.resolution.1).is_ok(),
                "{}",
                p.display()
            );
            n += 1;
        }
    }
    // The thesis's test set (ten scenes) and the glass-and-mirror Cornell box of the sampler
    // comparison (bench/sampling.py).
    assert_eq!(n, 11, "ten thesis scenes and cornell-spheres");
}

/// The thesis's scenes are ray traced as RenderGin was; the others are path traced. Each
/// scan is smooth-shaded (it has a normal per triangle corner).
#[test]
fn thesis_scenes_are_ray_traced_and_smooth() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes");
    for (name, integrator) in [
        ("dragon-white", super::super::Integrator::Whitted),
        ("dragon-env", super::super::Integrator::Whitted),
        ("dragon-phong-env", super::super::Integrator::Whitted),
        ("armadillo-gold-env", super::super::Integrator::Whitted),
        ("armadillo-phong-white", super::super::Integrator::Whitted),
        ("bunny-diffuse-env", super::super::Integrator::Whitted),
        ("bunny-shadow", super::super::Integrator::Whitted),
        ("cornell", super::super::Integrator::Path),
        ("materials", super::super::Integrator::Path),
        ("menger", super::super::Integrator::Path),
    ] {
        let p = dir.join(format!("{name}.toml"));
        let text = std::fs::read_to_string(&p).unwrap();
        let s = parse(&text, &p).unwrap();
        assert_eq!(s.integrator, integrator, "{name}");
        if integrator == super::super::Integrator::Whitted {
            assert!(
                text.contains("Abb."),
                "{name} names the thesis figure it stands for"
            );
            assert_eq!(
                s.normals.len(),
                s.triangles.len(),
                "{name} is smooth-shaded"
            );
        }
    }
}

#[test]
fn integrator_smooth_and_crease_keys_are_checked() {
    let dir = tempfile::tempdir().unwrap();
    let mesh = write(
        dir.path(),
        "ico.off",
        "OFF\n4 4 0\n0 0 0\n1 0 0\n0 1 0\n0 0 1\n3 0 2 1\n3 0 1 3\n3 0 3 2\n3 1 2 3\n",
    );
    let scene = |extra: &str, mesh_extra: &str| {
        format!(
            "[render]\n{extra}\n[[mesh]]\nfile = \"{}\"\n{mesh_extra}\n",
            mesh.display()
        )
    };
    let load_text = |t: String| parse(&t, &dir.path().join("s.toml"));
    let s = load_text(scene("integrator = \"whitted\"", "")).unwrap();
    assert_eq!(s.integrator, super::super::Integrator::Whitted);
    // A tetrahedron's edges (109.5 degrees between face normals) stay sharp at the default
    // 60 degrees and are smoothed at 180.
    assert_eq!(s.normals.len(), 4);
    let flat = |s: &Scene| {
        s.normals.iter().zip(&s.triangles).all(|(n, t)| {
            n.iter()
                .all(|v| (*v - super::super::face_normal(t)).length() < 1e-5)
        })
    };
    assert!(flat(&s), "sharp at the default crease angle");
    let s = load_text(scene("", "crease_angle = 180")).unwrap();
    assert!(!flat(&s), "smoothed at 180 degrees");
    assert_eq!(s.integrator, super::super::Integrator::Path, "the default");
    let s = load_text(scene("", "smooth = false\ncrease_angle = 180")).unwrap();
    assert!(s.normals.is_empty(), "smooth = false renders facets");
    let e = error_of(&format!("[render]\nintegrator = \"photons\"\n{CUBE}"));
    assert!(
        e.contains("`render.integrator`") && e.contains("whitted, path"),
        "{e}"
    );
    let e = error_of(&format!("{CUBE}crease_angle = 200\n"));
    assert!(e.contains("crease_angle"), "{e}");
}

#[test]
fn cornell_box_obj_keeps_its_objects_and_maps_its_materials() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes/cornell.toml");
    let s = load(&p).unwrap();
    let area: Vec<_> = s
        .lights
        .iter()
        .filter_map(|l| match l {
            Light::Area { emission, cdf, .. } => Some((*emission, *cdf.last().unwrap())),
            _ => None,
        })
        .collect();
    assert_eq!(area.len(), 1, "one area light");
    assert_eq!(area[0].0, Vec3::new(18.4, 14.0, 6.8));
    // The light quad is 130 x 105.
    assert!((area[0].1 - 130.0 * 105.0).abs() < 1.0, "{}", area[0].1);
    let red = s
        .materials
        .iter()
        .find(|m| m.name == "cornell-red")
        .unwrap();
    assert_eq!(red.albedo(), Vec3::new(0.63, 0.065, 0.05));
}

/// Pairs of triangles of `tris` that lie in one plane and overlap with positive area (two
/// surfaces at the same place: which one a ray hits depends on rounding, and renderers that
/// break the tie differently disagree). Triangles are grouped by their plane; within a
/// group, a separating-axis test on the six edge normals with a tolerance, so triangles that
/// only share an edge or a vertex do not count.
fn overlapping_coplanar_pairs(tris: &[[glam::Vec3; 3]]) -> usize {
    use std::collections::HashMap;
    let mut planes: HashMap<(i64, i64, i64, i64), Vec<usize>> = HashMap::new();
    for (i, t) in tris.iter().enumerate() {
        let Some(mut n) = (t[1] - t[0]).cross(t[2] - t[0]).try_normalize() else {
            continue;
        };
        // One key for both orientations.
        if n.x < 0.0 || (n.x == 0.0 && (n.y < 0.0 || (n.y == 0.0 && n.z < 0.0))) {
            n = -n;
        }
        let d = n.dot(t[0]);
        let q = |x: f32, s: f32| (x * s).round() as i64;
        let key = (q(n.x, 1e4), q(n.y, 1e4), q(n.z, 1e4), q(d, 1e2));
        planes.entry(key).or_default().push(i);
    }
    let overlap = |a: &[glam::Vec3; 3], b: &[glam::Vec3; 3]| {
        let n = (a[1] - a[0]).cross(a[2] - a[0]).normalize();
        let scale = (a[1] - a[0]).length().max((b[1] - b[0]).length());
        let eps = 1e-4 * scale;
        for t in [a, b] {
            for k in 0..3 {
                let axis = n.cross(t[(k + 1) % 3] - t[k]);
                let Some(axis) = axis.try_normalize() else {
                    continue;
                };
                let span = |t: &[glam::Vec3; 3]| {
                    let p = t.map(|v| axis.dot(v));
                    (p[0].min(p[1]).min(p[2]), p[0].max(p[1]).max(p[2]))
                };
                let ((a0, a1), (b0, b1)) = (span(a), span(b));
                if a1.min(b1) - a0.max(b0) <= eps {
                    return false;
                }
            }
        }
        true
    };
    let mut pairs = 0;
    for group in planes.values() {
        for (k, &i) in group.iter().enumerate() {
            for &j in &group[k + 1..] {
                if overlap(&tris[i], &tris[j]) {
                    pairs += 1;
                }
            }
        }
    }
    pairs
}

/// The overlap check finds a coplanar overlap and ignores shared edges (a square as two
/// triangles; the square's other diagonal half, flipped, overlaps both).
#[test]
fn overlap_check_finds_coplanar_overlaps_only() {
    use glam::Vec3;
    let (a, b, c, d) = (Vec3::ZERO, Vec3::X, Vec3::new(1.0, 1.0, 0.0), Vec3::Y);
    let square = vec![[a, b, c], [a, c, d]];
    assert_eq!(overlapping_coplanar_pairs(&square), 0);
    let mut twice = square.clone();
    twice.push([a, d, b]);
    assert_eq!(overlapping_coplanar_pairs(&twice), 2);
    let mut apart = square;
    apart.push([a + Vec3::Z, b + Vec3::Z, c + Vec3::Z]);
    assert_eq!(overlapping_coplanar_pairs(&apart), 0);
}

/// No modelled scene puts two surfaces at one place. The empty Cornell box once kept the
/// blocks' footprints on its floor: Mitsuba shaded them black from above (one-sided diffuse)
/// where tessera showed the floor, and the two renderers disagreed by 2% on the mean.
/// (`cornell.toml` keeps the original OBJ, whose footprints lie under its blocks, and the
/// Menger sponge is a union of cubes whose shared faces coincide: both pairs are inside
/// solids, where no ray from outside reaches them.)
#[test]
fn modelled_scenes_have_no_coplanar_overlaps() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../assets/scenes");
    for name in ["cornell-spheres", "materials"] {
        let s = load(&dir.join(format!("{name}.toml"))).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(overlapping_coplanar_pairs(&s.triangles), 0, "{name}");
    }
}

/// `max_depth` outside `0..=MAX_DEPTH` (by one, beyond `u32`, negative) or not an integer is
/// an error with the range `--set engine.max_depth` states, not a silent clamp; both ends of
/// the range load. `frames = 0` is an error too, and a `u32` key out of range states the type's
/// range rather than "non-negative".
#[test]
fn depths_and_frame_counts_outside_their_range_are_errors() {
    let max = super::super::MAX_DEPTH;
    let want = format!("expected an integer 0..={max}");
    for bad in [
        (u64::from(max) + 1).to_string(),
        "4000000000".to_string(),
        "99999999999".to_string(),
        "-1".to_string(),
        "2.5".to_string(),
        "\"5\"".to_string(),
    ] {
        let e = error_of(&format!("{CUBE}[render]\nmax_depth = {bad}\n"));
        assert!(
            e.contains("`render.max_depth`") && e.contains(&want),
            "{bad}: {e}"
        );
    }
    for ok in [0, max] {
        let dir = tempfile::tempdir().unwrap();
        let p = write(
            dir.path(),
            "s.toml",
            &format!("{CUBE}[render]\nmax_depth = {ok}\n"),
        );
        assert_eq!(load(&p).unwrap().max_depth, ok);
    }
    let e = error_of(&format!("{CUBE}[render]\nframes = 0\n"));
    assert!(
        e.contains("`render.frames`") && e.contains("expected an integer >= 1"),
        "{e}"
    );
    let e = error_of("[[mesh]]\nshape = \"menger\"\nlevel = 99999999999\n");
    assert!(
        e.contains("`mesh[0].level`")
            && e.contains(&format!("expected an integer 0..={}", u32::MAX)),
        "{e}"
    );
}

/// A vector key given `inf`, `nan` or a number beyond 1e30, alone or as a component, says the
/// number is not finite (and names the key) rather than that the value has the wrong shape.
#[test]
fn non_finite_numbers_in_vector_keys_say_so() {
    let cam = "[camera]\nposition = [0, 0, 5]\nlook_at = [0, 0, 0]\n";
    let tables = [
        (
            "[[mesh]]\nshape = \"cube\"\n",
            "mesh[0]",
            ["scale", "rotate", "translate"],
        ),
        (cam, "camera", ["position", "look_at", "up"]),
        (
            "[[light]]\ntype = \"point\"\nposition = [0, 1, 0]\n",
            "light[0]",
            ["position", "intensity", "intensity"],
        ),
        (
            "[[material]]\nname = \"m\"\ntype = \"lambert\"\n",
            "material[0]",
            ["color", "emission", "ambient"],
        ),
        ("[background]\n", "background", ["color", "color", "color"]),
    ];
    for (table, prefix, keys) in tables {
        for key in keys {
            for value in ["inf", "-inf", "nan", "1e40", "[1, inf, 0]", "[0, 0, nan]"] {
                // The key replaces the table's own value of it, if it has one.
                let body: String = table
                    .lines()
                    .filter(|l| !l.starts_with(&format!("{key} =")))
                    .map(|l| format!("{l}\n"))
                    .collect();
                // The rest of a valid scene: a mesh and a camera, unless the table is one.
                let extra = match prefix {
                    "camera" => CUBE.to_string(),
                    "mesh[0]" => cam.to_string(),
                    _ => format!("{CUBE}{cam}"),
                };
                let e = error_of(&format!("{extra}{body}{key} = {value}\n"));
                assert!(
                    e.contains(&format!("`{prefix}.{key}`")) && e.contains("finite"),
                    "{key} = {value}: {e}"
                );
                assert!(!e.contains("expected [x, y, z]"), "{key} = {value}: {e}");
            }
        }
    }
    // A value of the wrong shape still says what shape is expected.
    let e = error_of("[[mesh]]\nshape = \"cube\"\nscale = \"big\"\n");
    assert!(e.contains("expected [x, y, z] or a number"), "{e}");
}

/// A mesh file of a scene that adds no triangles (no faces at all, or only degenerate ones)
/// loads with a warning naming the scene, the key and the file; shapes and meshes with
/// triangles add none.
#[test]
fn mesh_files_that_add_no_triangles_are_warnings() {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "empty.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\n");
    write(
        dir.path(),
        "empty.ply",
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
         property float z\nelement face 0\nproperty list uchar int vertex_indices\n\
         end_header\n0 0 0\n",
    );
    write(dir.path(), "empty.off", "OFF\n1 0 0\n0 0 0\n");
    write(
        dir.path(),
        "flat.off",
        "OFF\n3 1 0\n0 0 0\n1 0 0\n2 0 0\n3 0 1 2\n",
    );
    write(
        dir.path(),
        "tri.off",
        "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
    );
    for (file, why) in [
        ("empty.obj", "the file has no faces"),
        ("empty.ply", "the file has no faces"),
        ("empty.off", "the file has no faces"),
        ("flat.off", "all 1 are degenerate or non-finite"),
    ] {
        let p = write(
            dir.path(),
            "s.toml",
            &format!("{CUBE}[[mesh]]\nfile = \"{file}\"\n"),
        );
        let s = load(&p).unwrap();
        assert_eq!(s.warnings.len(), 1, "{file}: {:?}", s.warnings);
        let w = &s.warnings[0];
        assert!(
            w.contains("s.toml") && w.contains("`mesh[1].file`") && w.contains(file),
            "{w}"
        );
        assert!(w.contains(&format!("adds no triangles ({why})")), "{w}");
    }
    let p = write(
        dir.path(),
        "s.toml",
        &format!("{CUBE}[[mesh]]\nfile = \"tri.off\"\n"),
    );
    assert_eq!(load(&p).unwrap().warnings, Vec::<String>::new());
}

/// An environment map with NaN and infinite texels loads as a finite map with those texels
/// black, and the scene carries one warning naming the map and how many texels were set to 0.
#[test]
fn non_finite_environment_texels_are_zeroed_and_reported() {
    use exr::prelude::*;
    let dir = tempfile::tempdir().unwrap();
    let (w, h) = (8usize, 4usize);
    let mut r = vec![0.5f32; w * h];
    let bad = [3usize, 9, 17];
    r[bad[0]] = f32::NAN;
    r[bad[1]] = f32::INFINITY;
    r[bad[2]] = f32::NEG_INFINITY;
    let channels = SmallVec::from_vec(vec![
        AnyChannel::new("R", FlatSamples::F32(r)),
        AnyChannel::new("G", FlatSamples::F32(vec![0.5; w * h])),
        AnyChannel::new("B", FlatSamples::F32(vec![0.5; w * h])),
    ]);
    let layer = Layer::new(
        (w, h),
        LayerAttributes::default(),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(channels),
    );
    let env = dir.path().join("env.exr");
    Image::from_layer(layer).write().to_file(&env).unwrap();
    let p = write(
        dir.path(),
        "s.toml",
        &format!("{CUBE}[environment]\nfile = \"env.exr\"\n"),
    );
    let s = load(&p).unwrap();
    assert_eq!(
        s.warnings,
        vec![format!(
            "{}: {} non-finite texels set to 0",
            env.display(),
            bad.len()
        )]
    );
    let map = s.environment.expect("the scene has its map");
    assert!(map.average().is_finite(), "{}", map.average());
    for j in 0..h {
        for i in 0..w {
            // The direction of texel (i, j)'s centre (module docs of `envmap`).
            let (u, v) = ((i as f32 + 0.5) / w as f32, (j as f32 + 0.5) / h as f32);
            let (phi, theta) = (std::f32::consts::TAU * (u - 0.5), std::f32::consts::PI * v);
            let d = Vec3::new(
                theta.sin() * phi.sin(),
                theta.cos(),
                -theta.sin() * phi.cos(),
            );
            let l = map.radiance_nearest(d);
            assert!(
                l.is_finite() && l.min_element() >= 0.0,
                "texel {i},{j}: {l}"
            );
            if bad.contains(&(j * w + i)) {
                assert_eq!(l, Vec3::ZERO, "texel {i},{j}");
            }
            assert!(map.pdf(d).is_finite());
        }
    }
}

/// Mitsuba's materials by name in a TOML scene: plastic, the smooth conductor by `material`,
/// the thin dielectric with named IORs, a dielectric with `int_ior`/`ext_ior`, null, a mask,
/// `two_sided = false`, and a checkerboard texture table for a colour; bad names and keys are
/// one-line errors naming the key.
#[test]
fn mitsuba_materials_and_checkerboard_load_by_name() {
    let dir = tempfile::tempdir().unwrap();
    let text = format!(
        "{CUBE}material = \"p\"\n[[mesh]]\nshape = \"quad\"\nmaterial = \"p\"\n\
         [[material]]\nname = \"p\"\ntype = \"plastic\"\nnonlinear = true\nint_ior = 1.6\n\
         two_sided = false\n\
         diffuse_reflectance = {{ type = \"checkerboard\", color0 = [0.9, 0.1, 0.1], \
         to_uv = {{ scale = [4, 4] }} }}\n\
         [[material]]\nname = \"au\"\ntype = \"conductor\"\nmaterial = \"Au\"\n\
         [[material]]\nname = \"thin\"\ntype = \"thindielectric\"\nint_ior = \"water\"\n\
         ext_ior = \"vacuum\"\n\
         [[material]]\nname = \"glass\"\ntype = \"dielectric\"\nint_ior = \"diamond\"\n\
         specular_transmittance = [0.5, 0.5, 1.0]\n\
         [[material]]\nname = \"nothing\"\ntype = \"null\"\n\
         [[material]]\nname = \"leaf\"\ntype = \"mask\"\nopacity = 0.25\n\
         nested = {{ type = \"lambert\", color = 0.3 }}\n"
    );
    let p = write(dir.path(), "m.toml", &text);
    let scene = load(&p).unwrap();
    let m = |n: &str| scene.materials.iter().find(|m| m.name == n).unwrap();
    // The quad shape has Mitsuba's rectangle uvs (the cube none: (0, 0)).
    assert_eq!(scene.uvs.len(), scene.triangles.len());
    let uv = |u, v| glam::Vec2::new(u, v);
    let n = scene.uvs.len();
    assert_eq!(scene.uvs[n - 2], [uv(0.0, 0.0), uv(0.0, 1.0), uv(1.0, 1.0)]);
    assert_eq!(scene.triangles[n - 2][1], Vec3::new(-0.5, 0.0, 0.5));
    let p = m("p");
    assert!(!p.two_sided);
    assert!(
        matches!(p.bsdf, Bsdf::Plastic { nonlinear: true, eta, .. } if (eta - 1.6 / 1.000277).abs() < 1e-6)
    );
    assert_eq!(p.textures.len(), 1);
    let at = p.at(glam::Vec2::new(0.05, 0.05)).bsdf;
    assert!(matches!(at, Bsdf::Plastic { diffuse, .. } if diffuse == Vec3::new(0.9, 0.1, 0.1)));
    let at = p.at(glam::Vec2::new(0.2, 0.05)).bsdf;
    assert!(matches!(at, Bsdf::Plastic { diffuse, .. } if diffuse == Vec3::splat(0.2)));
    let (eta, k) = crate::scene::bsdf::named::conductor("Au").unwrap();
    assert_eq!(
        m("au").bsdf,
        Bsdf::SmoothConductor {
            specular: Vec3::ONE,
            eta,
            k
        }
    );
    assert!(m("au").two_sided);
    assert!(matches!(m("thin").bsdf, Bsdf::ThinDielectric { eta, .. } if eta == 1.333));
    assert!(
        matches!(m("glass").bsdf, Bsdf::TintedDielectric { eta, transmittance, .. }
            if (eta - 2.419 / 1.000277).abs() < 1e-6 && transmittance == Vec3::new(0.5, 0.5, 1.0))
    );
    assert_eq!(m("nothing").bsdf, Bsdf::Null);
    assert!(matches!(&m("leaf").bsdf, Bsdf::Mask { opacity, nested }
        if *opacity == 0.25 && **nested == Bsdf::Lambert { albedo: Vec3::splat(0.3) }));
    for (body, want) in [
        (
            "type = \"conductor\"\nmaterial = \"Xx\"",
            "unknown conductor `Xx`",
        ),
        ("type = \"conductor\"\nexponent = 10", "torrance-sparrow"),
        (
            "type = \"plastic\"\nint_ior = \"unobtainium\"",
            "unknown IOR",
        ),
        (
            "type = \"plastic\"\ndiffuse_reflectance = { type = \"wood\" }",
            "unknown texture type",
        ),
        (
            "type = \"lambert\"\ncolor = { type = \"checkerboard\", colour0 = 1 }",
            "unknown key `material[0].color.colour0`",
        ),
        ("type = \"mask\"", "`material[0].nested`"),
        (
            "type = \"dielectric\"\nior = 1.5\nint_ior = 1.4",
            "either `ior`",
        ),
        (
            "type = \"lambert\"\ntwo_sided = 1",
            "`material[0].two_sided`",
        ),
    ] {
        let e = error_of(&format!("{CUBE}[[material]]\nname = \"x\"\n{body}\n"));
        assert!(e.contains(want), "{body}: {e}");
    }
}

/// A bitmap colour table (docs/scene-format.md): the file relative to the scene, `filter`,
/// `wrap`, `raw`, `to_uv`; two materials of one file share one decoded image, and a bad
/// `wrap`, an unknown key and a missing file are one-line errors naming the key.
#[test]
fn bitmap_colour_tables_load_relative_to_the_scene_and_share_the_image() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("tex")).unwrap();
    // 2x1 greyscale, 0 and 255.
    image::save_buffer_with_format(
        dir.path().join("tex/t.png"),
        &[0, 255],
        2,
        1,
        image::ExtendedColorType::L8,
        image::ImageFormat::Png,
    )
    .unwrap();
    let scene = |a: &str| {
        format!(
            "{CUBE}material = \"a\"\n[[mesh]]\nshape = \"quad\"\nmaterial = \"b\"\n\
             [[material]]\nname = \"a\"\ntype = \"lambert\"\n\
             color = {{ texture = \"tex/t.png\", raw = true{a} }}\n\
             [[material]]\nname = \"b\"\ntype = \"plastic\"\n\
             diffuse_reflectance = {{ texture = \"tex/t.png\", raw = true, filter = \"nearest\", \
             wrap = \"clamp\", to_uv = {{ scale = [0.5, 1] }} }}\n"
        )
    };
    let p = write(dir.path(), "s.toml", &scene(""));
    let s = load(&p).unwrap();
    let m = |n: &str| s.materials.iter().find(|m| m.name == n).unwrap();
    let tex = |n: &str| m(n).textures[0].texture.clone();
    let (Texture::Bitmap(a), Texture::Bitmap(b)) = (&*tex("a"), &*tex("b")) else {
        panic!("not bitmaps")
    };
    assert!(std::sync::Arc::ptr_eq(&a.image, &b.image));
    let uv = glam::Vec2::new;
    // Bilinear halfway between the texel centres: 0.5 (1e-6).
    assert!(
        (tex("a").eval(uv(0.5, 0.5)) - Vec3::splat(0.5))
            .abs()
            .max_element()
            < 1e-6
    );
    // Nearest under u * 0.5: u 1.2 -> 0.6, texel 1; u 3 -> 1.5, clamped to texel 1.
    assert_eq!(tex("b").eval(uv(1.2, 0.5)), Vec3::ONE);
    assert_eq!(tex("b").eval(uv(0.8, 0.5)), Vec3::ZERO);
    assert_eq!(tex("b").eval(uv(3.0, 0.5)), Vec3::ONE);
    for (extra, want) in [
        (
            ", wrap = \"tile\"",
            "`tile`: expected repeat, mirror or clamp",
        ),
        (", gamma = 2", "gamma"),
    ] {
        let p = write(dir.path(), "s.toml", &scene(extra));
        let e = load(&p).unwrap_err().to_string();
        assert!(
            e.contains(want) && e.contains("s.toml") && !e.contains('\n'),
            "{e}"
        );
    }
    let p = write(
        dir.path(),
        "s.toml",
        &scene("").replacen("tex/t.png", "tex/gone.png", 1),
    );
    let e = load(&p).unwrap_err().to_string();
    assert!(
        e.contains("gone.png") && e.contains("cannot open") && e.contains("texture"),
        "{e}"
    );
    assert!(!e.contains('\n'), "{e}");
}
