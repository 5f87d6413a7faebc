//! The variance chain (docs/variance-sampler.md) through the real plugins and the binary: its
//! per-pixel error estimate held against the true error from a long stock reference, the
//! neighbourhood rule (no salt and pepper), determinism across thread counts, a bias guard
//! against stock at equal mean samples per pixel, and the command line around it.
//!
//! Cost: one 48x48 reference of 1024 spp (2.4 M primary rays, shared by the tests of this
//! file), a few renders of ~100 k primary rays each and a `--quick` ab: about 20 s on two idle
//! cores.

use std::path::Path;
use std::sync::OnceLock;

use tessera_tests::*;

const W: usize = 48;
const H: usize = 48;
const RES: &str = "48x48";
/// The noise level of the tests: well above the reference's own error (about 0.0125 for a
/// pixel that stops at 64 spp against the reference's 1024: 0.05 * sqrt(64 / 1024), which adds
/// about 6 % to a stopped pixel's squared error).
const NOISE: f64 = 0.05;

fn scene() -> String {
    repo_root()
        .join("tests/scenes/noisy.toml")
        .to_str()
        .unwrap()
        .to_string()
}

/// The stock reference of the test scene (seed 1, independent of the renders' seed 0),
/// rendered once per test process.
fn reference() -> &'static Vec<[f32; 3]> {
    static REF: OnceLock<Vec<[f32; 3]>> = OnceLock::new();
    REF.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let (s, o) = (scene(), "ref.exr");
        let args = [
            "render",
            &s,
            "--quiet",
            "--resolution",
            RES,
            "--frames",
            "1024",
            "--seed",
            "1",
            "--out",
            o,
        ];
        let out = run_in(dir.path(), &args);
        assert!(out.status.success(), "{}", stderr(&out));
        read_exr(&dir.path().join(o)).unwrap().rgb
    })
}

/// The channels of the first layer of an EXR, by name.
fn exr_channels(path: &Path) -> Vec<(String, Vec<f32>)> {
    use exr::prelude::*;
    let image = read_all_flat_layers_from_file(path).expect("read EXR");
    image.layer_data[0]
        .channel_data
        .list
        .iter()
        .map(|c| (c.name.to_string(), c.sample_data.values_as_f32().collect()))
        .collect()
}

/// A finished variance render: colour, samples, the estimate and the mask per pixel, and the
/// stats.
struct Render {
    rgb: Vec<[f32; 3]>,
    samples: Vec<f32>,
    error: Vec<f32>,
    active: Vec<bool>,
    stats: serde_json::Value,
}

fn render(dir: &Path, extra: &[&str]) -> Render {
    let s = scene();
    let mut args = vec![
        "render",
        &s,
        "--quiet",
        "--resolution",
        RES,
        "--out",
        "v.exr",
        "--stats",
        "v.json",
        "--aov",
        "variance.error,variance.mask",
    ];
    args.extend_from_slice(extra);
    let o = run_in(dir, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let ch = exr_channels(&dir.join("v.exr"));
    let get = |n: &str| {
        ch.iter()
            .find(|(c, _)| c == n)
            .unwrap_or_else(|| panic!("{n} missing"))
            .1
            .clone()
    };
    let (r, g, b) = (get("R"), get("G"), get("B"));
    Render {
        rgb: (0..W * H).map(|i| [r[i], g[i], b[i]]).collect(),
        samples: get("samples"),
        error: get("variance.error.Y"),
        active: get("variance.mask.Y").iter().map(|&v| v > 0.5).collect(),
        stats: read_stats(&dir.join("v.json")),
    }
}

/// The true relative error of pixel `i` against the reference, in the estimate's units:
/// sqrt of the mean over channels of (v - r)^2 / (r + 0.01)^2.
fn true_error(v: [f32; 3], r: [f32; 3]) -> f64 {
    let mut s = 0.0;
    for c in 0..3 {
        let d = f64::from(v[c] - r[c]) / (f64::from(r[c]) + 0.01);
        s += d * d;
    }
    (s / 3.0).sqrt()
}

fn mrse(img: &[[f32; 3]], r: &[[f32; 3]]) -> f64 {
    img.iter()
        .zip(r)
        .map(|(&v, &r)| true_error(v, r).powi(2))
        .sum::<f64>()
        / img.len() as f64
}

fn rms(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x * x;
        n += 1;
    }
    (s / n.max(1) as f64).sqrt()
}

const NOISE_ARGS: &[&str] = &[
    "--chain",
    "variance",
    "--noise",
    "0.05",
    "--frames-cap",
    "4000",
];

/// The estimate is a sample variance, which assumes independent samples, so this test draws
/// them with `engine.sampler=independent`. With the default Sobol sequence the true error of
/// the stratified mean is lower than the estimate (ratio 0.66 measured here): the estimate is
/// then an upper bound and pixels stop later, never earlier.
#[test]
fn estimate_agrees_with_the_true_error_and_stopped_pixels_meet_the_threshold() {
    let dir = tempfile::tempdir().unwrap();
    let mut args = NOISE_ARGS.to_vec();
    args.extend(["--set", "engine.sampler=independent"]);
    let v = render(dir.path(), &args);
    let reference = reference();
    assert_eq!(v.stats["converged"], true, "{}", v.stats);
    let truth: Vec<f64> = (0..W * H)
        .map(|i| true_error(v.rgb[i], reference[i]))
        .collect();
    // The scene must make the test meaningful: pixels stop at different sample counts.
    let (lo, hi) = v
        .samples
        .iter()
        .fold((f32::MAX, 0f32), |(a, b), &s| (a.min(s), b.max(s)));
    assert!(hi >= 4.0 * lo, "samples per pixel {lo}..{hi}");

    // Agreement over the image: RMS of the estimate vs RMS of the true error, within 1.5x.
    let est = rms(v.error.iter().map(|&e| f64::from(e)));
    let tru = rms(truth.iter().copied());
    let ratio = tru / est;
    eprintln!("RMS true error {tru:.4}, RMS estimate {est:.4}, ratio {ratio:.3}");
    assert!(
        (1.0 / 1.5..=1.5).contains(&ratio),
        "true {tru:.4} vs estimated {est:.4} (ratio {ratio:.3})"
    );
    // ... and per 8x8 block (64 pixels: the RMS of one block spreads by about 1/sqrt(128)),
    // within 2x for at least 90 % of the blocks.
    let (mut ok, mut blocks) = (0, 0);
    for by in (0..H).step_by(8) {
        for bx in (0..W).step_by(8) {
            let idx = || (by..by + 8).flat_map(move |y| (bx..bx + 8).map(move |x| y * W + x));
            let e = rms(idx().map(|i| f64::from(v.error[i])));
            let t = rms(idx().map(|i| truth[i]));
            blocks += 1;
            if e < 1e-4 && t < 1e-3 || (0.5..=2.0).contains(&(t / e)) {
                ok += 1;
            }
        }
    }
    eprintln!("{ok} of {blocks} blocks agree within 2x");
    assert!(
        ok * 10 >= blocks * 9,
        "{ok} of {blocks} blocks agree within 2x"
    );

    // Every pixel stopped with an estimate below the threshold; their true error is at most
    // about the threshold (RMS within 1.25x; the reference's own error adds ~0.2x).
    assert!(
        v.active.iter().all(|&a| !a),
        "converged means no active pixel"
    );
    assert!(v.error.iter().all(|&e| f64::from(e) < NOISE * 1.01));
    let stopped_rms = rms(truth.iter().copied());
    eprintln!("RMS true error of the stopped pixels {stopped_rms:.4} (threshold {NOISE})");
    assert!(
        stopped_rms <= 1.25 * NOISE,
        "RMS true error of stopped pixels {stopped_rms:.4} vs threshold {NOISE}"
    );
    // The stats report the estimate's mean and 99th percentile next to `converged`.
    let e = &v.stats["error_estimate"];
    let mean = e["mean"].as_f64().unwrap();
    let p99 = e["p99"].as_f64().unwrap();
    let measured = v.error.iter().map(|&e| f64::from(e)).sum::<f64>() / (W * H) as f64;
    assert!((mean - measured).abs() < 1e-6, "{mean} vs {measured}");
    assert!(mean <= p99 && p99 < NOISE, "{e}");
}

#[test]
fn no_salt_and_pepper_where_the_reference_is_smooth() {
    let dir = tempfile::tempdir().unwrap();
    // A low minimum sample count makes early stops likely; the 3x3 rule must still keep every
    // stopped pixel close to its neighbours.
    let mut args = NOISE_ARGS.to_vec();
    args.extend(["--set", "min_samples=8", "--set", "interval=8"]);
    let v = render(dir.path(), &args);
    let reference = reference();
    let rel = |a: f32, b: f32| f64::from((a - b).abs()) / (f64::from(b) + 0.01);
    let lum = |c: [f32; 3]| (c[0] + c[1] + c[2]) / 3.0;
    let (mut checked, mut worst) = (0, 0.0f64);
    for y in 1..H - 1 {
        for x in 1..W - 1 {
            let i = y * W + x;
            let nbrs: Vec<usize> = [(-1i64, 0i64), (1, 0), (0, -1), (0, 1)]
                .iter()
                .map(|(dx, dy)| ((y as i64 + dy) as usize) * W + (x as i64 + dx) as usize)
                .collect();
            // Smooth: the reference's neighbours within 2 % of the pixel.
            let r = lum(reference[i]);
            if v.active[i] || nbrs.iter().any(|&j| rel(lum(reference[j]), r) > 0.02) {
                continue;
            }
            let mean_nbr = nbrs.iter().map(|&j| lum(v.rgb[j])).sum::<f32>() / 4.0;
            worst = worst.max(rel(lum(v.rgb[i]), mean_nbr));
            checked += 1;
        }
    }
    eprintln!("{checked} smooth stopped pixels, worst relative difference {worst:.4}");
    assert!(checked > 200, "{checked} smooth stopped pixels");
    // Each pixel and its neighbours carry an error of about the threshold; a pixel that stopped
    // on an underestimated variance (a missed bright path) is off by far more.
    assert!(
        worst < 5.0 * NOISE,
        "a stopped pixel differs from its neighbours by {worst:.3} (relative)"
    );
}

#[test]
fn bias_guard_mrse_not_worse_than_stock_at_equal_mean_spp() {
    let dir = tempfile::tempdir().unwrap();
    let v = render(dir.path(), NOISE_ARGS);
    let reference = reference();
    let rays = v.stats["rays_primary"].as_u64().unwrap();
    let spp = (rays as f64 / (W * H) as f64).round() as u32;
    let s = scene();
    let frames = spp.to_string();
    let o = run_in(
        dir.path(),
        &[
            "render",
            &s,
            "--quiet",
            "--resolution",
            RES,
            "--frames",
            &frames,
            "--out",
            "s.exr",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let stock = read_exr(&dir.path().join("s.exr")).unwrap().rgb;
    let (mv, ms) = (mrse(&v.rgb, reference), mrse(&stock, reference));
    eprintln!("at {spp} spp: variance MRSE {mv:.4e}, stock MRSE {ms:.4e}");
    // The two renders share the seed, so their noise is correlated; 10 % covers the rest.
    assert!(
        mv <= 1.1 * ms,
        "variance MRSE {mv:.3e} vs stock {ms:.3e} at {spp} spp"
    );
}

#[test]
fn bit_identical_for_any_thread_count() {
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: &str, out: &str| {
        let s = scene();
        let o = run_in(
            dir.path(),
            &[
                "render",
                &s,
                "--quiet",
                "--chain",
                "variance",
                "--noise",
                "0.08",
                "--set",
                "min_samples=8",
                "--set",
                "interval=4",
                "--frames",
                "200",
                "--threads",
                threads,
                "--out",
                out,
            ],
        );
        assert!(o.status.success(), "{}", stderr(&o));
        std::fs::read(dir.path().join(out)).unwrap()
    };
    let one = run("1", "1.exr");
    assert_eq!(one, run("3", "3.exr"), "1 vs 3 threads");
    let img = read_exr(&dir.path().join("1.exr")).unwrap();
    let s = img.samples.unwrap();
    assert!(
        s.iter().any(|&n| n < 200) && s.contains(&200),
        "some pixels stopped, some did not"
    );
}

#[test]
fn raygen_without_its_shade_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene();
    let o = run_in(
        dir.path(),
        &[
            "render",
            &s,
            "--quiet",
            "--chain",
            "variance",
            // The adaptive Shade handles NULL rays (so the host's check passes) but keeps
            // no moments.
            "--shade",
            "adaptive-shade",
            "--frames",
            "4",
        ],
    );
    assert!(!o.status.success());
    assert!(stderr(&o).contains("variance-shade"), "{}", stderr(&o));
}

#[test]
fn noise_flag_is_checked_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene();
    let o = run_in(
        dir.path(),
        &["render", &s, "--chain", "variance", "--noise", "-1"],
    );
    assert_one_line_error(&o, 2, &["--noise", "-1"]);
    // The stock chain has no threshold to set.
    let o = run_in(
        dir.path(),
        &["render", &s, "--noise", "0.1", "--png", "x.png"],
    );
    assert_one_line_error(&o, 2, &["threshold"]);
    assert!(!dir.path().join("x.png").exists());
}

#[test]
fn ab_compares_three_chains_side_by_side() {
    let report = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    let o = std::process::Command::new(tessera_bin())
        .args([
            "ab",
            &scene(),
            "--quick",
            "--chains",
            "stock,adaptive,variance",
            "--sections",
            "times,errors,equal-rays,aovs",
            "--set",
            "threshold=0.2",
            "--set",
            "min_samples=4",
            "--set",
            "interval=4",
            "--report",
        ])
        .arg(report.path())
        .env("XDG_CACHE_HOME", cache.path())
        .env_remove("TESSERA_PLUGIN_PATH")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(report.path().join("report.md")).unwrap();
    for needle in [
        "| stock (s) | adaptive (s) | variance (s) | speed-up adaptive | speed-up variance |",
        "speed-up adaptive vs stock | speed-up variance vs stock |",
        "variance: samples per pixel",
        "variance: active mask",
    ] {
        assert!(md.contains(needle), "{needle} missing from {md}");
    }
    let eq: String = std::fs::read_to_string(report.path().join("equal_rays.csv")).unwrap();
    for chain in ["stock,", "adaptive,", "variance,"] {
        assert!(eq.lines().any(|l| l.starts_with(chain)), "{eq}");
    }
    let levels = std::fs::read_to_string(report.path().join("error_levels.csv")).unwrap();
    // Four levels x three chains, after the header.
    assert_eq!(levels.lines().count(), 1 + 12, "{levels}");
    let active = std::fs::read_to_string(report.path().join("active.csv")).unwrap();
    assert!(active.lines().any(|l| l.starts_with("variance,")));
    assert!(active.lines().any(|l| l.starts_with("adaptive,")));
    // One chain alone is refused (a chain given twice is a null test now: tests/tests/chains.rs).
    let o = run_in(
        report.path(),
        &["ab", &scene(), "--quick", "--chains", "stock"],
    );
    assert_one_line_error(&o, 2, &["--chains", "two or more"]);
}

#[test]
fn resumed_render_is_bit_identical() {
    // The chain's state lives in host shared buffers, so a checkpoint carries it.
    let dir = tempfile::tempdir().unwrap();
    let s = scene();
    let common = [
        "--quiet",
        "--chain",
        "variance",
        "--set",
        "threshold=0.08",
        "--set",
        "min_samples=8",
        "--set",
        "interval=4",
    ];
    let run = |extra: &[&str]| {
        let mut args = vec!["render", s.as_str()];
        args.extend_from_slice(&common);
        args.extend_from_slice(extra);
        let o = run_in(dir.path(), &args);
        assert!(o.status.success(), "{}", stderr(&o));
    };
    run(&["--frames", "60", "--out", "full.exr"]);
    run(&[
        "--frames",
        "30",
        "--checkpoint",
        "ck.bin",
        "--out",
        "half.exr",
    ]);
    let o = run_in(
        dir.path(),
        &[
            "render",
            "--resume",
            "ck.bin",
            "--frames",
            "60",
            "--out",
            "resumed.exr",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let full = std::fs::read(dir.path().join("full.exr")).unwrap();
    assert_eq!(full, std::fs::read(dir.path().join("resumed.exr")).unwrap());
    let samples = read_exr(&dir.path().join("full.exr"))
        .unwrap()
        .samples
        .unwrap();
    assert!(samples.iter().any(|&n| n < 60), "some pixels stopped");
}
