//! End-to-end renders through the dynamically loaded stock plugins.

use tessera_tests::*;

/// Renders `args` into a temp dir and returns (dir, exr image, stats).
fn render(args: &[&str]) -> (tempfile::TempDir, ExrImage, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let mut full = vec!["render"];
    full.extend_from_slice(args);
    full.extend_from_slice(&[
        "--out", "r.exr", "--png", "r.png", "--stats", "s.json", "--quiet",
    ]);
    let o = run_in(dir.path(), &full);
    assert!(o.status.success(), "render failed: {}", stderr(&o));
    let img = read_exr(&dir.path().join("r.exr")).unwrap();
    let stats = read_stats(&dir.path().join("s.json"));
    (dir, img, stats)
}

#[test]
fn default_scene_renders_through_the_stock_plugins() {
    let frames = 4;
    let (dir, img, stats) = render(&["--resolution", "72x40", "--frames", "4"]);
    assert_eq!((img.width, img.height), (72, 40));
    // Not black: the mean luminance is well above zero, and every pixel is finite.
    assert!(img.rgb.iter().flatten().all(|v| v.is_finite()));
    let mean: f32 = img.rgb.iter().map(|p| p[0] + p[1] + p[2]).sum::<f32>() / (3.0 * 72.0 * 40.0);
    assert!(mean > 0.05, "image is (nearly) black: mean {mean}");
    // S(P) = frames everywhere (72x40 is not a multiple of 32: edge tiles included).
    let samples = img.samples.expect("samples channel");
    assert!(samples.iter().all(|&s| s == frames), "S(P) != {frames}");
    assert_eq!(stats["frames"], frames);
    assert_eq!(stats["rays_primary"], 72 * 40 * frames);
    assert_eq!(stats["nan_samples"], 0);
    assert_eq!(stats["complete"], true);
    for key in [
        "seconds",
        "rays_total",
        "converged",
        "active_pixels",
        "chain",
        "params",
        "effects",
        "threads",
        "seed",
        "adaptive_bytes_per_pixel",
    ] {
        assert!(stats.get(key).is_some(), "stats lacks `{key}`");
    }
    let chain: Vec<&str> = stats["chain"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert_eq!(chain, ["stock-raygen", "stock-trace", "stock-shade"]);
    // The plugins really were loaded from shared libraries.
    for c in stats["chain"].as_array().unwrap() {
        let path = c["path"].as_str().unwrap();
        assert!(path.ends_with(std::env::consts::DLL_SUFFIX), "{path}");
    }
    assert!(dir.path().join("r.png").is_file());
}

#[test]
fn render_is_bit_identical_for_one_and_two_threads() {
    let args = |t| {
        vec![
            "--resolution",
            "100x70",
            "--frames",
            "3",
            "--seed",
            "7",
            "--threads",
            t,
        ]
    };
    let (_d1, a, _) = render(&args("1"));
    let (_d2, b, _) = render(&args("2"));
    assert_eq!(a.samples, b.samples);
    let bits =
        |img: &ExrImage| -> Vec<u32> { img.rgb.iter().flatten().map(|v| v.to_bits()).collect() };
    assert_eq!(bits(&a), bits(&b), "thread count changed the image");
    // A different seed does change it (the test can fail).
    let (_d3, c, _) = render(&["--resolution", "100x70", "--frames", "3", "--seed", "8"]);
    assert_ne!(bits(&a), bits(&c));
}

#[test]
fn obj_file_renders_with_automatic_camera_and_headlight() {
    let obj = repo_root().join("assets/cornell/cornell_box.obj");
    let (_d, img, stats) = render(&[
        obj.to_str().unwrap(),
        "--resolution",
        "48x48",
        "--frames",
        "2",
    ]);
    assert!(stats["triangles"].as_u64().unwrap() > 10);
    let lit = img.rgb.iter().filter(|p| p[0] + p[1] + p[2] > 0.05).count();
    assert!(lit > 48 * 48 / 4, "only {lit} lit pixels");
}

#[test]
fn ply_and_off_meshes_render() {
    for mesh in [
        "assets/meshes/dragon_vrip_res4.ply.gz",
        "assets/meshes/armadillo.off",
    ] {
        let path = repo_root().join(mesh);
        let (_d, img, stats) = render(&[
            path.to_str().unwrap(),
            "--resolution",
            "40x40",
            "--frames",
            "1",
        ]);
        assert_eq!(stats["nan_samples"], 0);
        let bg = img.rgb[0];
        let differing = img
            .rgb
            .iter()
            .filter(|p| (p[0] - bg[0]).abs() > 0.02)
            .count();
        assert!(
            differing > 100,
            "{mesh}: the model covers only {differing} pixels"
        );
    }
}

#[test]
fn plugins_command_lists_the_stock_stages_with_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(dir.path(), &["plugins"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for name in ["stock-raygen", "stock-trace", "stock-shade"] {
        assert!(out.contains(name), "{name} missing: {out}");
    }
    assert!(out.contains("--set raygen.jitter=true"), "{out}");
    let md = run_in(dir.path(), &["plugins", "--markdown"]);
    let md = String::from_utf8_lossy(&md.stdout);
    assert!(
        md.contains("## stock-raygen") && md.contains("| `raygen.jitter` | bool | `true` |"),
        "{md}"
    );
}

#[test]
fn plugins_are_found_through_plugin_dir_and_env_path() {
    // Copy one plugin into a private directory under another file name; --plugin-dir and
    // TESSERA_PLUGIN_PATH must both find it by its manifest name.
    let dir = tempfile::tempdir().unwrap();
    let lib = plugin_lib("fixture-null-raygen");
    let copy = dir.path().join(format!(
        "{}my_plugin{}",
        std::env::consts::DLL_PREFIX,
        std::env::consts::DLL_SUFFIX
    ));
    std::fs::copy(&lib, &copy).unwrap();
    let o = run_in(
        dir.path(),
        &["plugins", "--plugin-dir", dir.path().to_str().unwrap()],
    );
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains(copy.to_str().unwrap()), "{out}");
    let o = std::process::Command::new(tessera_bin())
        .args(["plugins"])
        .env("TESSERA_PLUGIN_PATH", dir.path())
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains(copy.to_str().unwrap()));
}

#[test]
fn every_shipped_scene_renders_without_non_finite_samples() {
    let dir = repo_root().join("assets/scenes");
    let mut scenes: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    scenes.sort();
    assert_eq!(scenes.len(), 11, "ten thesis scenes and cornell-spheres");
    for scene in &scenes {
        let (_d, img, stats) = render(&[
            scene.to_str().unwrap(),
            "--resolution",
            "24x24",
            "--frames",
            "4",
        ]);
        let name = scene.display();
        assert_eq!(stats["nan_samples"], 0, "{name}");
        assert!(
            img.rgb.iter().flatten().all(|v| v.is_finite() && *v >= 0.0),
            "{name}"
        );
        assert!(!stats["effects"].as_array().unwrap().is_empty(), "{name}");
    }
}

#[test]
fn effects_can_be_switched_off_from_the_command_line() {
    let scene = repo_root().join("assets/scenes/materials.toml");
    let (_d, _img, on) = render(&[
        scene.to_str().unwrap(),
        "--resolution",
        "16x8",
        "--frames",
        "1",
    ]);
    let names = |s: &serde_json::Value| -> Vec<String> {
        s["effects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_str().unwrap().to_string())
            .collect()
    };
    assert_eq!(
        names(&on),
        [
            "shadows",
            "glossy",
            "mirror",
            "refraction",
            "environment",
            "area_lights",
            "indirect"
        ]
    );
    let (_d, _img, off) = render(&[
        scene.to_str().unwrap(),
        "--resolution",
        "16x8",
        "--frames",
        "1",
        "--set",
        "effects.glossy=false",
        "--set",
        "effects.refraction=false",
        "--set",
        "effects.environment=false",
    ]);
    assert_eq!(
        names(&off),
        ["shadows", "mirror", "area_lights", "indirect"]
    );
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(
        dir.path(),
        &[
            "render",
            scene.to_str().unwrap(),
            "--set",
            "effects.caustics=false",
        ],
    );
    assert_one_line_error(&o, 2, &["effects.caustics", "unknown effect"]);
}

/// The integrator is a host key: `--set integrator=whitted` ray traces (no indirect effect, a
/// dimmer image than the path tracer's on the default scene, whose walls light each other),
/// and the stats and params name it; an unknown integrator is refused before any work.
#[test]
fn integrator_is_chosen_with_set_and_named_in_the_stats() {
    let args = ["--resolution", "48x32", "--frames", "16"];
    let (_d, path_img, path_stats) = render(&args);
    let mut whitted_args = args.to_vec();
    whitted_args.extend_from_slice(&["--set", "integrator=whitted"]);
    let (_d, img, stats) = render(&whitted_args);
    assert_eq!(path_stats["integrator"], "path");
    assert_eq!(stats["integrator"], "whitted");
    assert_eq!(stats["params"]["integrator"], "whitted");
    let effects: Vec<&str> = stats["effects"]
        .as_array()
        .unwrap()
        .iter()
        .map(|e| e.as_str().unwrap())
        .collect();
    assert_eq!(effects, ["shadows"]);
    let mean = |img: &ExrImage| img.rgb.iter().map(|p| p[0] + p[1] + p[2]).sum::<f32>();
    // Indirect light is at least 5% of the default scene's image.
    assert!(
        mean(&img) < 0.95 * mean(&path_img),
        "ray traced {} vs path traced {}",
        mean(&img),
        mean(&path_img)
    );
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(
        dir.path(),
        &["render", "--set", "integrator=photons", "--out", "x.exr"],
    );
    assert_one_line_error(&o, 2, &["integrator", "photons", "whitted, path"]);
    assert!(!dir.path().join("x.exr").exists());
}

/// The samplers are host and stage keys: `engine.sampler` and `jitter_sampler` change the image
/// but not its mean (the default scene at 48x32, 64 frames: the means agree within 2%), the
/// stats name both, Sobol is the engine's default, and each render is bit-identical for one and
/// two threads; an unknown sampler (or a bad light setting) is refused before any work, naming
/// the key.
#[test]
fn samplers_are_chosen_with_set_named_in_the_stats_and_deterministic() {
    let base = ["--resolution", "48x32", "--frames", "64"];
    let (_d, sobol, stats) = render(&base);
    assert_eq!(stats["params"]["engine.sampler"], "sobol");
    assert_eq!(stats["params"]["raygen.jitter_sampler"], "independent");
    assert_eq!(stats["params"]["engine.lights"], "one");
    assert_eq!(stats["params"]["engine.solid_angle_min"], "0.0003");
    assert_eq!(stats["params"]["engine.area_spread_max"], "4");
    let mut ind = base.to_vec();
    ind.extend_from_slice(&["--set", "engine.sampler=independent"]);
    let (_d, indep, stats) = render(&ind);
    assert_eq!(stats["params"]["engine.sampler"], "independent");
    assert_ne!(sobol.rgb, indep.rgb);
    let mut ld = base.to_vec();
    ld.extend_from_slice(&[
        "--set",
        "jitter_sampler=sobol",
        "--set",
        "engine.lights=all",
    ]);
    let (_d, ld_img, stats) = render(&ld);
    assert_eq!(stats["params"]["raygen.jitter_sampler"], "sobol");
    assert_eq!(stats["params"]["engine.lights"], "all");
    let mut one_thread = ld.clone();
    one_thread.extend_from_slice(&["--threads", "1"]);
    let mut two_threads = ld.clone();
    two_threads.extend_from_slice(&["--threads", "2"]);
    let (_d, a, _) = render(&one_thread);
    let (_d, b, _) = render(&two_threads);
    assert_eq!(a.rgb, b.rgb, "thread count changed the image");
    assert_eq!(a.rgb, ld_img.rgb);
    let mean = |img: &ExrImage| {
        img.rgb
            .iter()
            .map(|p| f64::from(p[0] + p[1] + p[2]))
            .sum::<f64>()
            / img.rgb.len() as f64
    };
    for (name, img) in [
        ("independent", &indep),
        ("sobol jitter, all lights", &ld_img),
    ] {
        let r = mean(img) / mean(&sobol);
        assert!((r - 1.0).abs() < 0.02, "{name}: mean ratio {r}");
    }
    for (set, needles) in [
        (
            "engine.sampler=halton",
            &["engine.sampler", "halton", "independent, sobol"][..],
        ),
        (
            "jitter_sampler=halton",
            &["jitter_sampler", "halton", "independent, sobol"][..],
        ),
        (
            "engine.lights=some",
            &["engine.lights", "some", "one, all"][..],
        ),
        (
            "engine.solid_angle_min=0",
            &["engine.solid_angle_min", "0", "steradians >= 0.0003"][..],
        ),
        (
            "engine.area_spread_max=0.5",
            &["engine.area_spread_max", "0.5", "factor >= 1"][..],
        ),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let o = run_in(dir.path(), &["render", "--set", set, "--out", "x.exr"]);
        assert_one_line_error(&o, 2, needles);
        assert!(!dir.path().join("x.exr").exists());
    }
}
