//! The adaptive sampler held to docs/architecture.md ("The adaptive sampler") through the real
//! plugins and the binary.

use std::path::Path;

use tessera_tests::*;

const PIXELS: u64 = 40 * 36;

/// A constant-colour scene (background only) with `lights` directional lights (they light
/// nothing: there is no geometry) written into `dir`.
fn constant_scene(dir: &Path, lights: u32) -> String {
    let mut text = std::fs::read_to_string(repo_root().join("tests/scenes/constant.toml")).unwrap();
    for _ in 0..lights {
        text.push_str("\n[[light]]\ntype = \"directional\"\ndirection = [0, -1, 0]\n");
    }
    let p = dir.join(format!("constant-{lights}.toml"));
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

fn render_stats(dir: &Path, args: &[&str]) -> serde_json::Value {
    let mut a = vec!["render", "--quiet", "--stats", "s.json", "--out", "r.exr"];
    a.extend_from_slice(args);
    let o = run_in(dir, &a);
    assert!(o.status.success(), "{}", stderr(&o));
    read_stats(&dir.join("s.json"))
}

/// The frame (frames completed) at which every pixel of a constant image is deactivated,
/// derived independently of the plugins from the rule of docs/architecture.md ("The adaptive
/// sampler").
fn predicted(n: u32, n_eps: i64, lights: u32) -> u32 {
    let gated = |f: u32| lights == 0 || f.is_multiple_of(lights);
    let (mut k, mut copied) = (0i64, false);
    for f in 0.. {
        if f == 0 || !gated(f) {
            continue;
        }
        if f == 1 {
            copied = true;
            continue;
        }
        // Evaluate: the distance is 0 once the old image holds the colour (else it is the
        // colour's length, far above epsilon); S(P) = f.
        if copied && f > n {
            k += 1;
        } else {
            k -= 1;
        }
        copied = true;
        if k > n_eps {
            return f;
        }
    }
    unreachable!()
}

#[test]
fn constant_scene_converges_exactly_at_the_predicted_frame() {
    let dir = tempfile::tempdir().unwrap();
    // Closed form for the headlight / L = 1: n_eps + 2 + 2 * max(0, n - 1).
    assert_eq!(predicted(5, 50, 0), 60);
    assert_eq!(predicted(5, 50, 1), 60);
    for (lights, n, n_eps) in [
        (0, 5, 50),
        (1, 5, 50),
        (2, 5, 50),
        (3, 5, 50),
        (0, 0, 0),
        (2, 3, 4),
    ] {
        let scene = constant_scene(dir.path(), lights);
        let (ns, es) = (format!("n={n}"), format!("n_eps={n_eps}"));
        let stats = render_stats(
            dir.path(),
            &[
                &scene,
                "--chain",
                "adaptive",
                "--until-converged",
                "--set",
                &ns,
                "--set",
                &es,
            ],
        );
        let expected = predicted(n, n_eps, lights);
        let active: Vec<u64> = stats["active_pixels"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_u64().unwrap())
            .collect();
        assert_eq!(stats["converged"], true);
        assert_eq!(
            active.len() as u32,
            expected + 1,
            "L={lights} n={n} n_eps={n_eps}"
        );
        assert!(active[..expected as usize].iter().all(|&a| a == PIXELS));
        assert_eq!(active[expected as usize], 0);
        // The pixels kept exactly `expected` samples each.
        let img = read_exr(&dir.path().join("r.exr")).unwrap();
        assert!(img.samples.unwrap().iter().all(|&s| s == expected));
        // 14.25 B/px plus the padding of edge tiles' mask words (40x36 is not a multiple of 32).
        let bpp = stats["adaptive_bytes_per_pixel"].as_f64().unwrap();
        assert!((14.25..=16.25).contains(&bpp), "{bpp} B/px");
    }
}

#[test]
fn null_pixels_keep_their_value_bit_identical_for_thousands_of_frames() {
    let dir = tempfile::tempdir().unwrap();
    let scene = constant_scene(dir.path(), 0);
    let a = run_in(
        dir.path(),
        &[
            "render", &scene, "--chain", "adaptive", "--frames", "61", "--out", "a.exr", "--quiet",
        ],
    );
    assert!(a.status.success());
    let b = run_in(
        dir.path(),
        &[
            "render", &scene, "--chain", "adaptive", "--frames", "3000", "--out", "b.exr",
            "--quiet",
        ],
    );
    assert!(b.status.success());
    let (a, b) = (
        read_exr(&dir.path().join("a.exr")).unwrap(),
        read_exr(&dir.path().join("b.exr")).unwrap(),
    );
    let bits = |i: &ExrImage| {
        i.rgb
            .iter()
            .flatten()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
    assert_eq!(a.samples, b.samples);
    // The colour is the background's exactly.
    assert!(a.rgb.iter().all(|p| *p == [0.25, 0.5, 0.75]));
}

#[test]
fn adaptive_render_is_bit_identical_for_one_and_two_threads() {
    let dir = tempfile::tempdir().unwrap();
    let scene = repo_root().join("tests/scenes/noisy.toml");
    let run = |t: &str, out: &str| {
        let o = run_in(
            dir.path(),
            &[
                "render",
                scene.to_str().unwrap(),
                "--chain",
                "adaptive",
                "--frames",
                "40",
                "--set",
                "epsilon=0.02",
                "--set",
                "n_eps=3",
                "--threads",
                t,
                "--out",
                out,
                "--quiet",
            ],
        );
        assert!(o.status.success(), "{}", stderr(&o));
        read_exr(&dir.path().join(out)).unwrap()
    };
    let (a, b) = (run("1", "a.exr"), run("2", "b.exr"));
    assert_eq!(a.samples, b.samples);
    assert!(
        a.samples.as_ref().unwrap().iter().any(|&s| s < 40),
        "some pixels must have stopped"
    );
    let bits = |i: &ExrImage| {
        i.rgb
            .iter()
            .flatten()
            .map(|v| v.to_bits())
            .collect::<Vec<_>>()
    };
    assert_eq!(bits(&a), bits(&b));
}

#[test]
fn parameter_extremes_behave_as_the_rule_says() {
    let dir = tempfile::tempdir().unwrap();
    let noisy = repo_root().join("tests/scenes/noisy.toml");
    let noisy = noisy.to_str().unwrap();
    // epsilon 0: d < 0 never holds, nothing converges, nothing fails.
    let s = render_stats(
        dir.path(),
        &[
            noisy,
            "--chain",
            "adaptive",
            "--frames",
            "80",
            "--set",
            "epsilon=0",
        ],
    );
    assert_eq!(s["converged"], false);
    assert_eq!(
        s["active_pixels"].as_array().unwrap().last().unwrap(),
        32 * 32
    );
    // A huge epsilon: every pixel converges after n and n_eps alone, like a constant image.
    let s = render_stats(
        dir.path(),
        &[
            noisy,
            "--chain",
            "adaptive",
            "--until-converged",
            "--set",
            "epsilon=1e30",
        ],
    );
    assert_eq!(
        s["frames"].as_u64().unwrap(),
        u64::from(predicted(5, 50, 1)) + 1
    );
    // n = 0 and n_eps = 0.
    let s = render_stats(
        dir.path(),
        &[
            noisy,
            "--chain",
            "adaptive",
            "--until-converged",
            "--set",
            "epsilon=1e30",
            "--set",
            "n=0",
            "--set",
            "n_eps=0",
        ],
    );
    assert_eq!(
        s["frames"].as_u64().unwrap(),
        u64::from(predicted(0, 0, 1)) + 1
    );
    // Out-of-range values are refused by the plugin, naming the key.
    for (set, key) in [
        ("n=-1", "n"),
        ("n_eps=40000", "n_eps"),
        ("epsilon=-1", "epsilon"),
    ] {
        let o = run_in(
            dir.path(),
            &["render", noisy, "--chain", "adaptive", "--set", set],
        );
        assert_one_line_error(&o, 2, &["adaptive-raygen", key]);
    }
}

#[test]
fn camera_change_resets_every_adaptive_buffer() {
    let dir = tempfile::tempdir().unwrap();
    let scene = constant_scene(dir.path(), 0);
    let s = render_stats(
        dir.path(),
        &[
            &scene,
            "--chain",
            "adaptive",
            "--until-converged",
            "--camera-change-at",
            "30",
        ],
    );
    assert_eq!(s["resets"], 1);
    let active: Vec<u64> = s["active_pixels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_u64().unwrap())
        .collect();
    // 30 frames before the change, then a fresh render converging after 60 frames.
    assert_eq!(active.len(), 30 + 61);
    assert!(
        active[..90].iter().all(|&a| a == PIXELS),
        "all pixels active again after the reset"
    );
    assert_eq!(active[90], 0);
    let img = read_exr(&dir.path().join("r.exr")).unwrap();
    assert!(
        img.samples.unwrap().iter().all(|&n| n == 60),
        "S(P) restarted at the change"
    );
}

#[test]
fn adaptive_raygen_with_a_stock_trace_or_shade_is_refused_before_the_first_frame() {
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(
        dir.path(),
        &["render", "--raygen", "adaptive-raygen", "--out", "x.exr"],
    );
    assert_one_line_error(
        &o,
        2,
        &[
            "adaptive-raygen",
            "trace `stock-trace` cannot handle NULL rays",
        ],
    );
    let o = run_in(
        dir.path(),
        &[
            "render",
            "--chain",
            "adaptive",
            "--shade",
            "stock-shade",
            "--out",
            "x.exr",
        ],
    );
    assert_one_line_error(&o, 2, &["shade `stock-shade` cannot handle NULL rays"]);
    assert!(!dir.path().join("x.exr").exists());
}

#[test]
fn adaptive_aovs_are_written_on_request() {
    let dir = tempfile::tempdir().unwrap();
    let scene = constant_scene(dir.path(), 0);
    let o = run_in(
        dir.path(),
        &[
            "render",
            &scene,
            "--chain",
            "adaptive",
            "--until-converged",
            "--quiet",
            "--out",
            "r.exr",
            "--mask",
            "mask.png",
            "--heatmap",
            "heat.png",
            "--diff",
            "diff.png",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["mask.png", "heat.png", "diff.png"] {
        let len = std::fs::metadata(dir.path().join(f)).unwrap().len();
        assert!(len > 50, "{f} is empty");
    }
    // Asking for the mask of a stock render is a clear error.
    let o = run_in(
        dir.path(),
        &[
            "render", &scene, "--frames", "2", "--mask", "m.png", "--quiet",
        ],
    );
    assert_one_line_error(&o, 2, &["--mask", "adaptive"]);
}

/// The channels of the first layer of an EXR, by name.
fn exr_channels(path: &Path) -> Vec<(String, Vec<f32>)> {
    use exr::prelude::*;
    let image = read_all_flat_layers_from_file(path).expect("read EXR");
    image.layer_data[0]
        .channel_data
        .list
        .iter()
        .map(|c| {
            let values = c.sample_data.values_as_f32().collect();
            (c.name.to_string(), values)
        })
        .collect()
}

#[test]
fn aovs_are_exr_layers_and_the_mask_counts_the_last_frames_rays() {
    let dir = tempfile::tempdir().unwrap();
    let scene = repo_root().join("tests/scenes/noisy.toml");
    let (w, h) = (48usize, 40usize);
    let s = render_stats(
        dir.path(),
        &[
            scene.to_str().unwrap(),
            "--chain",
            "adaptive",
            "--resolution",
            "48x40",
            "--frames",
            "30",
            "--set",
            "n_eps=3",
            "--set",
            "epsilon=0.002",
            "--aov",
            "all",
        ],
    );
    let channels = exr_channels(&dir.path().join("r.exr"));
    let names: Vec<&str> = channels.iter().map(|(n, _)| n.as_str()).collect();
    for n in [
        "R",
        "G",
        "B",
        "samples",
        "adaptive.mask.Y",
        "adaptive.criterion.Y",
        "adaptive.diff.R",
        "adaptive.diff.G",
        "adaptive.diff.B",
    ] {
        assert!(names.contains(&n), "{n} missing from {names:?}");
    }
    let get = |n: &str| &channels.iter().find(|(c, _)| c == n).unwrap().1;
    let mask = get("adaptive.mask.Y");
    assert_eq!(mask.len(), w * h);
    assert!(mask.iter().all(|&v| v == 0.0 || v == 1.0));
    // The mask after the last frame is the set of pixels that frame shot.
    let active = s["active_pixels"].as_array().unwrap();
    let last = active.last().unwrap().as_u64().unwrap();
    let ones = mask.iter().filter(|&&v| v == 1.0).count() as u64;
    assert_eq!(ones, last, "mask ones vs the last frame's primary rays");
    assert!(
        0 < last && last < (w * h) as u64,
        "a partly converged image makes the test meaningful: {last}"
    );
    // Only --aov all put them there: the same render without it has the four base channels.
    let s2 = render_stats(
        dir.path(),
        &[
            scene.to_str().unwrap(),
            "--chain",
            "adaptive",
            "--resolution",
            "48x40",
            "--frames",
            "2",
        ],
    );
    assert_eq!(s2["frames"], 2);
    assert_eq!(exr_channels(&dir.path().join("r.exr")).len(), 4);
    // Unknown AOVs and AOVs without an EXR are refused before any work.
    for (args, needle) in [
        (
            vec!["--aov", "adaptive.nope", "--out", "x.exr"],
            "adaptive.nope",
        ),
        (vec!["--aov", "adaptive.mask", "--png", "x.png"], "--out"),
    ] {
        let mut a = vec!["render", "--chain", "adaptive", "--quiet"];
        a.extend(args);
        let o = run_in(dir.path(), &a);
        assert_one_line_error(&o, 2, &["--aov", needle]);
        assert!(!dir.path().join("x.exr").exists() && !dir.path().join("x.png").exists());
    }
}

/// Bias guard (thesis 9.1.1): at convergence the adaptive image differs from a long stock
/// render by no more than the stock image's own noise at equal samples on the converged pixels,
/// and no pixel is left far darker than its neighbours.
#[test]
fn adaptive_image_is_not_biased_against_a_long_stock_render() {
    let dir = tempfile::tempdir().unwrap();
    let scene = repo_root().join("tests/scenes/noisy.toml");
    let scene = scene.to_str().unwrap();
    let render = |args: &[&str], out: &str| {
        let mut a = vec![
            "render", scene, "--quiet", "--out", out, "--stats", "s.json",
        ];
        a.extend_from_slice(args);
        let o = run_in(dir.path(), &a);
        assert!(o.status.success(), "{}", stderr(&o));
        (
            read_exr(&dir.path().join(out)).unwrap(),
            read_stats(&dir.path().join("s.json")),
        )
    };
    let (reference, _) = render(&["--frames", "2048", "--seed", "1"], "ref.exr");
    let (adaptive, stats) = render(
        &[
            "--chain",
            "adaptive",
            "--until-converged",
            "--set",
            "epsilon=0.002",
            "--set",
            "n_eps=10",
            "--seed",
            "2",
        ],
        "ad.exr",
    );
    assert_eq!(stats["converged"], true);
    let samples = adaptive.samples.clone().unwrap();
    let mean_spp = samples.iter().map(|&s| f64::from(s)).sum::<f64>() / samples.len() as f64;
    let equal = format!("{}", mean_spp.round() as u32);
    let (stock, _) = render(&["--frames", &equal, "--seed", "2"], "st.exr");
    let lum = |p: &[f32; 3]| f64::from(p[0] + p[1] + p[2]) / 3.0;
    let mse = |img: &ExrImage| {
        img.rgb
            .iter()
            .zip(&reference.rgb)
            .map(|(a, r)| (lum(a) - lum(r)).powi(2))
            .sum::<f64>()
            / img.rgb.len() as f64
    };
    let (e_adaptive, e_stock) = (mse(&adaptive), mse(&stock));
    eprintln!("bias guard: adaptive MSE {e_adaptive:.3e}, stock MSE {e_stock:.3e} at {mean_spp:.1} spp (stock {equal} frames)");
    // The adaptive error may exceed the equal-sample stock error by at most 50% (the pixels it
    // stopped early carry their own noise), never by the factor a biased sampler shows.
    assert!(
        e_adaptive <= 1.5 * e_stock + 1e-6,
        "adaptive MSE {e_adaptive:.3e} vs stock MSE {e_stock:.3e} at {mean_spp:.1} spp"
    );
    // Salt and pepper: no pixel much darker than the mean of its 8 neighbours where the
    // reference is smooth.
    let (w, h) = (adaptive.width, adaptive.height);
    let mut dark = 0;
    for y in 1..h - 1 {
        for x in 1..w - 1 {
            let at = |img: &ExrImage, x: usize, y: usize| lum(&img.rgb[y * w + x]);
            let nb = |img: &ExrImage| {
                let mut s = 0.0;
                for (dx, dy) in [
                    (-1i64, -1i64),
                    (0, -1),
                    (1, -1),
                    (-1, 0),
                    (1, 0),
                    (-1, 1),
                    (0, 1),
                    (1, 1),
                ] {
                    s += at(img, (x as i64 + dx) as usize, (y as i64 + dy) as usize);
                }
                s / 8.0
            };
            let smooth = (at(&reference, x, y) - nb(&reference)).abs() < 0.05 * nb(&reference);
            if smooth && at(&adaptive, x, y) < 0.5 * nb(&adaptive) {
                dark += 1;
            }
        }
    }
    assert_eq!(dark, 0, "{dark} salt-and-pepper pixels");
}
