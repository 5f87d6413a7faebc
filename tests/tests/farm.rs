//! Split renders and their merge through the binary (docs/farm.md): sample-range parts of a
//! stock render merge into the single render (bit-identical for one part, within 1 f32 ulp per
//! channel otherwise, sample counts exact) for N = 1, 2, 3 uneven ranges in any argument
//! order; region parts paste bit-identically; adaptive region parts with their one-tile halo
//! match the single render up to the stated residual; mismatched parts and bad split input are
//! refused with one line naming the file or flag, exit 2, nothing written; and the job `farm
//! slurm` writes runs by hand (no Slurm needed), survives a SIGTERM'd part through `--resume`,
//! and merges into the single render. The real Slurm run is tests/tests/slurm.rs.
//!
//! Cost: about 40 small renders (80x70 and 96x96, at most 40 frames, debug build), ~20 s.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use tessera::film::part::read_part_exr;
use tessera_tests::*;

fn render(dir: &Path, args: &[&str]) {
    let mut a = vec!["render", "--quiet"];
    a.extend_from_slice(args);
    let o = run_in(dir, &a);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

fn merge(dir: &Path, parts: &[&str], out: &str) {
    let mut a = vec!["merge", "--quiet"];
    a.extend_from_slice(parts);
    a.extend(["--out", out]);
    let o = run_in(dir, &a);
    assert!(o.status.success(), "merge {parts:?}: {}", stderr(&o));
}

/// The most f32 ulps any colour channel of `a` differs from `b` by, and how many pixels
/// differ at all; sample counts must be equal.
fn compare(a: &Path, b: &Path) -> (u32, usize) {
    let (x, y) = (read_exr(a).unwrap(), read_exr(b).unwrap());
    assert_eq!((x.width, x.height), (y.width, y.height));
    assert_eq!(x.samples, y.samples, "sample counts of {a:?} and {b:?}");
    let mut worst = 0;
    let mut differing = 0;
    for (p, q) in x.rgb.iter().zip(&y.rgb) {
        let d = (0..3)
            .map(|c| (p[c].to_bits() as i64 - q[c].to_bits() as i64).unsigned_abs() as u32)
            .max()
            .unwrap();
        worst = worst.max(d);
        differing += usize::from(d > 0);
    }
    (worst, differing)
}

const STOCK: &[&str] = &["--resolution", "80x70", "--seed", "3", "--frames", "7"];

#[test]
fn sample_range_parts_merge_into_the_single_render() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut full = STOCK.to_vec();
    full.extend(["--out", "full.exr"]);
    render(d, &full);
    // N = 1, 2 and 3 parts with uneven ranges.
    let splits: [&[(u32, u32)]; 3] = [&[(0, 7)], &[(0, 3), (3, 7)], &[(0, 1), (1, 5), (5, 7)]];
    for ranges in splits {
        let n = ranges.len();
        let mut files = Vec::new();
        for (a, b) in ranges {
            let (range, file) = (format!("{a}..{b}"), format!("p{n}_{a}.exr"));
            let mut args = STOCK.to_vec();
            args.extend(["--frame-range", &range, "--out", &file]);
            render(d, &args);
            files.push(file);
        }
        // The argument order does not matter: ranges are added in frame order.
        files.reverse();
        let parts: Vec<&str> = files.iter().map(String::as_str).collect();
        let out = format!("merged{n}.exr");
        merge(d, &parts, &out);
        let (ulps, differing) = compare(&d.join(&out), &d.join("full.exr"));
        eprintln!("{n} parts: {differing} of 5600 pixels differ, by at most {ulps} ulp");
        if n == 1 {
            assert_eq!(ulps, 0, "one part is the single render, bit for bit");
        }
        assert!(ulps <= 1, "{n} parts: {ulps} ulps (bound: 1)");
        // The merged file is a part of the whole range: it merges no further with its parts.
        let m = read_part_exr(&d.join(&out)).unwrap();
        assert_eq!(m.meta.frames, [0, 7]);
        assert_eq!(
            m.counts.iter().map(|&c| u64::from(c)).sum::<u64>(),
            80 * 70 * 7
        );
    }
    // Stats carry the part's identity and range.
    let mut args = STOCK.to_vec();
    args.extend([
        "--frame-range",
        "1..5",
        "--out",
        "s.exr",
        "--stats",
        "s.json",
    ]);
    render(d, &args);
    let s = read_stats(&d.join("s.json"));
    assert_eq!(s["part"]["frame_range"], serde_json::json!([1, 5]));
    assert_eq!(s["part"]["render_frames"], 7);
    assert_eq!(s["part"]["identity"]["seed"], "3");
    assert_eq!(s["part"]["identity"]["resolution"], "80x70");
    assert_eq!(s["frames"], 5, "frames counts up to the range's end");
    assert_eq!(
        s["active_pixels"].as_array().map(Vec::len),
        Some(4),
        "one active-pixel count per rendered frame"
    );
    // Merge stats and PNG.
    let o = run_in(
        d,
        &[
            "merge", "p3_0.exr", "p3_1.exr", "p3_5.exr", "--out", "m.exr", "--png", "m.png",
            "--stats", "m.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let m = read_stats(&d.join("m.json"));
    assert_eq!(
        (m["parts"].as_u64(), m["frames"].as_u64()),
        (Some(3), Some(7))
    );
    assert_eq!(m["samples"], 80 * 70 * 7);
    assert!(d.join("m.png").is_file());
}

#[test]
fn region_parts_of_a_stock_render_paste_bit_identically() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut full = STOCK.to_vec();
    full.extend(["--out", "full.exr"]);
    render(d, &full);
    // Three bands (the last one cut at the image border), the middle one itself split into
    // two frame ranges.
    let parts: [(&str, Option<&str>, &str); 4] = [
        ("0,0,80,32", None, "a.exr"),
        ("0,32,80,64", Some("0..4"), "b1.exr"),
        ("0,32,80,64", Some("4..7"), "b2.exr"),
        ("0,64,80,70", None, "c.exr"),
    ];
    for (region, range, file) in parts {
        let mut args = STOCK.to_vec();
        args.extend(["--region", region, "--out", file]);
        if let Some(r) = range {
            args.extend(["--frame-range", r]);
        }
        render(d, &args);
    }
    merge(d, &["c.exr", "b2.exr", "a.exr", "b1.exr"], "m.exr");
    let (ulps, differing) = compare(&d.join("m.exr"), &d.join("full.exr"));
    eprintln!("regions: {differing} pixels differ, by at most {ulps} ulp");
    assert!(ulps <= 1);
    // Regions alone are pasted: bit for bit.
    render(d, &{
        let mut a = STOCK.to_vec();
        a.extend(["--region", "0,32,80,64", "--out", "b.exr"]);
        a
    });
    merge(d, &["a.exr", "b.exr", "c.exr"], "m2.exr");
    assert_eq!(compare(&d.join("m2.exr"), &d.join("full.exr")), (0, 0));
    // A part holds only its region: the data window.
    let b = read_part_exr(&d.join("b.exr")).unwrap();
    assert_eq!((b.meta.region, b.counts.len()), ([0, 32, 80, 64], 80 * 32));
}

/// The ball scene: a constant background, which the adaptive chain with n_eps = 10 deactivates
/// from frame 20 on, around a lit sphere it keeps shooting, so region borders cross both.
fn ball(dir: &Path) -> String {
    let p = dir.join("ball.toml");
    std::fs::write(
        &p,
        r#"
[render]
resolution = [96, 96]
frames = 40

[camera]
position = [0, 0, 5]
look_at = [0, 0, 0]
fov = 30

[background]
color = [0.25, 0.5, 0.75]

[[mesh]]
shape = "sphere"
scale = 0.8

[[light]]
type = "directional"
direction = [-1, -1, -1]
"#,
    )
    .unwrap();
    p.to_str().unwrap().to_string()
}

/// The residual of adaptive region parts against the single render: the stated difference is
/// none with the default one-tile halo (the guard's state crosses a tile border only through
/// chains of active pixels, one pixel per evaluated frame, and then must cross the whole halo
/// tile), while without a halo the border pixels see never-rendered neighbours as active and
/// differ.
#[test]
fn adaptive_region_parts_with_a_halo_match_the_single_render() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = ball(d);
    let common = ["--chain", "adaptive", "--set", "raygen.n_eps=10"];
    let mut full = vec![scene.as_str()];
    full.extend(common);
    full.extend(["--out", "full.exr", "--stats", "full.json"]);
    render(d, &full);
    let active = read_stats(&d.join("full.json"))["active_pixels"].clone();
    let last = active.as_array().unwrap().last().unwrap().as_u64().unwrap();
    assert!(
        last > 0 && last < 96 * 96 / 2,
        "the test needs converged and active pixels at the end: {active}"
    );
    let bands = ["0,0,96,32", "0,32,96,64", "0,64,96,96"];
    for (halo, expect_exact) in [(None, true), (Some("0"), false)] {
        let mut files = Vec::new();
        for (i, band) in bands.iter().enumerate() {
            let file = format!("r{i}_{}.exr", halo.unwrap_or("default"));
            let mut a = vec![scene.as_str()];
            a.extend(common);
            a.extend(["--region", band, "--out", &file]);
            if let Some(h) = halo {
                a.extend(["--region-halo", h]);
            }
            render(d, &a);
            files.push(file);
        }
        let out = format!("m_{}.exr", halo.unwrap_or("default"));
        let parts: Vec<&str> = files.iter().map(String::as_str).collect();
        merge(d, &parts, &out);
        let (x, y) = (
            read_exr(&d.join(&out)).unwrap(),
            read_exr(&d.join("full.exr")).unwrap(),
        );
        let differing = (0..x.rgb.len())
            .filter(|&i| {
                x.rgb[i] != y.rgb[i]
                    || x.samples.as_ref().unwrap()[i] != y.samples.as_ref().unwrap()[i]
            })
            .count();
        eprintln!("adaptive regions, halo {halo:?}: {differing} of 9216 pixels differ");
        if expect_exact {
            assert_eq!(differing, 0, "with the one-tile halo");
        } else {
            assert!(
                differing > 0,
                "without a halo the borders must differ (else the halo is not tested)"
            );
        }
    }
    // A frame range of an adaptive render is refused: its state is sequential in frames.
    let o = run_in(
        d,
        &[
            "render",
            &scene,
            "--chain",
            "adaptive",
            "--frame-range",
            "0..20",
            "--out",
            "x.exr",
        ],
    );
    assert_one_line_error(
        &o,
        2,
        &["--frame-range 0..20", "adaptive-raygen", "--region"],
    );
}

/// Writes the parts `p_0` (frames 0..3) and `p_1` (3..7) of STOCK into `d`.
fn two_parts(d: &Path) {
    for (range, file) in [("0..3", "p_0.exr"), ("3..7", "p_1.exr")] {
        let mut a = STOCK.to_vec();
        a.extend(["--frame-range", range, "--out", file]);
        render(d, &a);
    }
}

#[test]
fn mismatched_parts_are_refused_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    two_parts(d);
    let other = |args: &[&str], file: &str| {
        let mut a = vec!["--frames", "7", "--out", file];
        a.extend_from_slice(args);
        render(d, &a);
    };
    other(
        &[
            "--resolution",
            "80x70",
            "--seed",
            "4",
            "--frame-range",
            "3..7",
        ],
        "seed.exr",
    );
    other(
        &[
            "--resolution",
            "64x70",
            "--seed",
            "3",
            "--frame-range",
            "3..7",
        ],
        "res.exr",
    );
    other(
        &[
            "--resolution",
            "80x70",
            "--seed",
            "3",
            "--chain",
            "adaptive",
            "--region",
            "0,0,80,70",
        ],
        "chain.exr",
    );
    let ball = ball(d);
    other(
        &[
            ball.as_str(),
            "--resolution",
            "80x70",
            "--seed",
            "3",
            "--frame-range",
            "3..7",
        ],
        "scene.exr",
    );
    other(
        &[
            "--resolution",
            "80x70",
            "--seed",
            "3",
            "--frame-range",
            "2..7",
        ],
        "overlap.exr",
    );
    other(
        &[
            "--resolution",
            "80x70",
            "--seed",
            "3",
            "--frame-range",
            "4..7",
        ],
        "gap.exr",
    );
    other(
        &[
            "--resolution",
            "80x70",
            "--seed",
            "3",
            "--region",
            "0,0,80,32",
        ],
        "top.exr",
    );
    other(
        &[
            "--resolution",
            "80x70",
            "--seed",
            "3",
            "--region",
            "0,0,80,64",
            "--frame-range",
            "0..7",
        ],
        "big.exr",
    );
    render(d, &{
        let mut a = STOCK.to_vec();
        a.extend(["--out", "plain.exr"]);
        a
    });
    std::fs::write(d.join("text.exr"), "not an exr").unwrap();
    let cases: [(&[&str], &[&str]); 11] = [
        (
            &["p_0.exr", "seed.exr"],
            &["seed.exr", "seed is `4`, not `3`"],
        ),
        (
            &["p_0.exr", "res.exr"],
            &["res.exr", "resolution is `64x70`"],
        ),
        (
            &["p_0.exr", "chain.exr"],
            &["chain.exr", "raygen is `adaptive-raygen"],
        ),
        (
            &["p_0.exr", "scene.exr"],
            &["scene.exr", "scene is `", "files hash"],
        ),
        (
            &["p_0.exr", "overlap.exr"],
            &["overlap.exr", "frames 2..7 overlap", "p_0.exr"],
        ),
        (
            &["p_0.exr", "gap.exr"],
            &["missing range", "frames 3..4", "gap.exr"],
        ),
        (
            &["p_0.exr"],
            &["missing range", "frames 3..7", "p_0.exr", "7 frames"],
        ),
        (&["top.exr"], &["missing region", "pixel 0,32"]),
        (
            &["big.exr", "top.exr"],
            &["top.exr", "overlaps region 0,0,80,64", "big.exr"],
        ),
        (&["p_0.exr", "plain.exr"], &["plain.exr", "not a part"]),
        (&["p_0.exr", "text.exr"], &["text.exr"]),
    ];
    for (parts, needles) in cases {
        let mut a = vec!["merge"];
        a.extend_from_slice(parts);
        a.extend(["--out", "out.exr"]);
        let o = run_in(d, &a);
        assert_one_line_error(&o, 2, needles);
        assert!(
            !d.join("out.exr").exists(),
            "{parts:?}: an output was written"
        );
    }
    // Outputs are checked before the parts are read.
    for (flag, path, cause) in [
        ("--out", "/nonexistent_dir/m.exr", "does not exist"),
        ("--png", "nope/m.png", "does not exist"),
        ("--out", "p_0.exr", "is also a part"),
    ] {
        let mut a = vec!["merge", "p_0.exr", "p_1.exr", "--out", "ok.exr"];
        if flag == "--out" {
            a[4] = path;
        } else {
            a.extend([flag, path]);
        }
        let o = run_in(d, &a);
        assert_one_line_error(&o, 2, &[flag, path, cause]);
    }
    merge(d, &["p_1.exr", "p_0.exr"], "ok.exr");
}

#[test]
fn bad_split_input_is_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases: [(&[&str], &[&str]); 9] = [
        (
            &["--frame-range", "5..3"],
            &["--frame-range", "5..3", "empty"],
        ),
        (&["--frame-range", "abc"], &["--frame-range", "abc"]),
        (
            &["--frame-range", "0..200000"],
            &["--frame-range 0..200000", "100000 frames"],
        ),
        (
            &["--region", "0,0,33,32"],
            &["--region 0,0,33,32", "tile-aligned"],
        ),
        (
            &["--region", "0,0,64,128"],
            &["--region 0,0,64,128", "outside the 64x64 image"],
        ),
        (&["--region", "0,0,64"], &["--region", "X0,Y0,X1,Y1"]),
        (
            &["--region-halo", "1"],
            &["--region-halo", "needs --region"],
        ),
        (
            &["--frame-range", "0..10", "--camera-change-at", "5"],
            &["--camera-change-at"],
        ),
        (
            &["--chain", "adaptive", "--frame-range", "0..10"],
            &["--frame-range 0..10", "adaptive-raygen"],
        ),
    ];
    for (extra, needles) in cases {
        // 100000 frames: if the check came after the render, the test would not end.
        let mut a = vec![
            "render",
            "--resolution",
            "64x64",
            "--frames",
            "100000",
            "--out",
            "x.exr",
        ];
        a.extend_from_slice(extra);
        let o = run_in(d, &a);
        assert_one_line_error(&o, 2, needles);
        assert!(
            std::fs::read_dir(d).unwrap().next().is_none(),
            "{extra:?}: something written"
        );
    }
}

/// `farm slurm` with 3 parts: the scripts, and running them by hand as Slurm would.
fn farm(d: &Path, job: &str, extra: &[&str]) -> PathBuf {
    let mut a = vec!["farm", "slurm", "default", "--parts", "3"];
    a.extend_from_slice(extra);
    a.extend(["--out", job]);
    let o = run_in(d, &a);
    assert!(o.status.success(), "farm slurm: {}", stderr(&o));
    d.join(job)
}

fn run_task(job: &Path, id: u32) -> std::process::Output {
    Command::new("bash")
        .arg(job.join("part.sbatch"))
        .env("SLURM_ARRAY_TASK_ID", id.to_string())
        .env("SLURM_CPUS_PER_TASK", "1")
        .env_remove("TESSERA_PLUGIN_PATH")
        .output()
        .unwrap()
}

#[test]
fn farm_slurm_writes_a_job_whose_parts_and_merge_give_the_single_render() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // Render options before and after the farm's own, including one the farm has too.
    let job = farm(
        d,
        "job",
        &[
            "--resolution",
            "80x70",
            "--seed",
            "3",
            "--cpus-per-task",
            "1",
            "--frames",
            "40",
            "--checkpoint-every",
            "1f",
        ],
    );
    let part = std::fs::read_to_string(job.join("part.sbatch")).unwrap();
    for needle in [
        "#SBATCH --array=0-2",
        "#SBATCH --cpus-per-task=1",
        "#SBATCH --requeue",
        "--frame-range 0..13",
        "--frame-range 13..26",
        "--frame-range 26..40",
        "default --resolution 80x70 --seed 3 --frames 40 --checkpoint-every 1f",
        "--resume",
    ] {
        assert!(
            part.contains(needle),
            "`{needle}` missing from part.sbatch:\n{part}"
        );
    }
    let submit = std::fs::read_to_string(job.join("submit.sh")).unwrap();
    assert!(
        submit.contains("--dependency=afterok:\"$ARRAY\""),
        "{submit}"
    );
    let readme = std::fs::read_to_string(job.join("README.md")).unwrap();
    assert!(
        readme.contains("submit.sh") && readme.contains("squeue"),
        "{readme}"
    );

    // Task 1 is preempted: SIGTERM once its first checkpoint is written; it stops with 130
    // and its requeued run resumes from the checkpoint.
    let ckpt = job.join("parts/part-001.ckpt");
    let mut child = Command::new("bash")
        .arg(job.join("part.sbatch"))
        .env("SLURM_ARRAY_TASK_ID", "1")
        .env("SLURM_CPUS_PER_TASK", "1")
        .env_remove("TESSERA_PLUGIN_PATH")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let t = std::time::Instant::now();
    while !ckpt.exists() && t.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    // `exec` in the script: the child is tessera itself.
    let _ = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status();
    let status = child.wait().unwrap();
    let preempted = status.code() == Some(130);
    eprintln!("task 1 after SIGTERM: {status:?}");
    for id in 0..3 {
        let o = run_task(&job, id);
        assert!(o.status.success(), "task {id}: {}", stderr(&o));
    }
    if preempted {
        let s = read_stats(&job.join("parts/part-001.json"));
        assert_eq!(s["part"]["frame_range"], serde_json::json!([13, 26]));
    }
    let o = Command::new("bash")
        .arg(job.join("merge.sbatch"))
        .output()
        .unwrap();
    assert!(o.status.success(), "merge: {}", stderr(&o));
    render(
        d,
        &[
            "--resolution",
            "80x70",
            "--seed",
            "3",
            "--frames",
            "40",
            "--out",
            "full.exr",
        ],
    );
    let (ulps, differing) = compare(&job.join("merged.exr"), &d.join("full.exr"));
    eprintln!(
        "farm job: {differing} pixels differ, by at most {ulps} ulp (preempted: {preempted})"
    );
    assert!(ulps <= 1);

    // Regions of the adaptive chain by default; bad farm input is one line, exit 2.
    let job = farm(d, "job2", &["--chain", "adaptive", "--resolution", "80x70"]);
    let part = std::fs::read_to_string(job.join("part.sbatch")).unwrap();
    assert!(
        part.contains("--region 0,0,80,32") && part.contains("--region 0,64,80,70"),
        "{part}"
    );
    for (extra, needles) in [
        (
            &["--out", "job3", "--png", "x.png"][..],
            &["--png", "farm sets it"][..],
        ),
        (
            &["--out", "job3", "--split", "frames", "--chain", "adaptive"],
            &["--frame-range", "adaptive-raygen"],
        ),
        (
            &[
                "--out",
                "job3",
                "--split",
                "regions",
                "--resolution",
                "64x64",
            ],
            &["--parts 3", "2 rows"],
        ),
        (
            &["--out", "/nonexistent_dir/job"],
            &["--out", "does not exist"],
        ),
        (
            &["--out", "job", "--frames", "40"],
            &["--out job", "earlier job"],
        ),
        (&["--out", "job3", "--bogus"], &["--bogus"]),
    ] {
        let mut a = vec!["farm", "slurm", "default", "--parts", "3"];
        a.extend_from_slice(extra);
        let o = run_in(d, &a);
        assert_one_line_error(&o, 2, needles);
        assert!(!d.join("job3").exists(), "{extra:?}: a job was written");
    }
}
