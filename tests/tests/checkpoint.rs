//! Checkpoint and resume through the binary: a render interrupted at frame k and resumed to N
//! frames is bit-identical to the uninterrupted N-frame render (EXR bytes, and stats apart from
//! timings) for the stock and the adaptive chain and 1 or 2 threads; checkpoints of another
//! render, truncated or corrupted checkpoints are refused with one line and exit 2; `kill -9`
//! during checkpoint writes never destroys the previous checkpoint.

use std::path::Path;
use std::process::{Command, Stdio};

use tessera_tests::*;

/// Frames of every full render: past the adaptive state machine's edges for the defaults
/// (n = 5, n_eps = 50: constant pixels are deactivated at frame 60).
const N: u32 = 64;

/// A 64x64 scene: a constant background, which the adaptive chain deactivates at frame 60, and a
/// lit sphere, which it keeps shooting, so the resumed state has both kinds of pixels.
fn scene(dir: &Path) -> String {
    let p = dir.join("ball.toml");
    std::fs::write(
        &p,
        r#"
[render]
resolution = [64, 64]
frames = 8

[camera]
position = [0, 0, 5]
look_at = [0, 0, 0]
fov = 30

[background]
color = [0.25, 0.5, 0.75]

[[mesh]]
shape = "sphere"
scale = 0.6

[[light]]
type = "directional"
direction = [-1, -1, -1]
"#,
    )
    .unwrap();
    p.to_str().unwrap().to_string()
}

fn run_ok(dir: &Path, args: &[&str]) {
    let mut a = vec!["render", "--quiet"];
    a.extend_from_slice(args);
    let o = run_in(dir, &a);
    assert!(o.status.success(), "{args:?}: {}", stderr(&o));
}

/// The stats without the keys that are timings (or name the thread count, which the
/// uninterrupted reference may differ in).
fn stats_without_timings(path: &Path) -> serde_json::Value {
    let mut s = read_stats(path);
    let m = s.as_object_mut().unwrap();
    for k in ["seconds", "setup_seconds", "threads"] {
        assert!(m.remove(k).is_some(), "stats lack `{k}`");
    }
    for c in m["chain"].as_array_mut().unwrap() {
        c.as_object_mut().unwrap().remove("path");
    }
    s
}

#[test]
fn resumed_renders_are_bit_identical_to_uninterrupted_ones() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scene(d);
    let frames = N.to_string();
    for chain in ["stock", "adaptive"] {
        let full = format!("{chain}-full.exr");
        let full_stats = format!("{chain}-full.json");
        run_ok(
            d,
            &[
                &scene,
                "--chain",
                chain,
                "--threads",
                "1",
                "--frames",
                &frames,
                "--out",
                &full,
                "--stats",
                &full_stats,
            ],
        );
        let reference = std::fs::read(d.join(&full)).unwrap();
        let reference_stats = stats_without_timings(&d.join(&full_stats));
        if chain == "adaptive" {
            // The state that must come back: some pixels were deactivated, some were not.
            let active = reference_stats["active_pixels"].as_array().unwrap();
            let last = active.last().unwrap().as_u64().unwrap();
            assert!(0 < last && last < 64 * 64, "last frame shot {last} pixels");
            assert_eq!(active[59].as_u64(), Some(64 * 64), "frame 59 shoots all");
            assert!(
                active[60].as_u64().unwrap() < 64 * 64,
                "frame 60 deactivates"
            );
        }
        for threads in ["1", "2"] {
            for k in [0u32, 1, 59, 60, 61] {
                let ckpt = format!("{chain}-{threads}-{k}.ckpt");
                let out = format!("{chain}-{threads}-{k}.exr");
                let stats = format!("{chain}-{threads}-{k}.json");
                let k_text = k.to_string();
                run_ok(
                    d,
                    &[
                        &scene,
                        "--chain",
                        chain,
                        "--threads",
                        threads,
                        "--frames",
                        &k_text,
                        "--checkpoint",
                        &ckpt,
                        "--out",
                        "part.exr",
                    ],
                );
                // The resume restores scene, chain and seed from the checkpoint.
                run_ok(
                    d,
                    &[
                        "--resume",
                        &ckpt,
                        "--threads",
                        threads,
                        "--frames",
                        &frames,
                        "--out",
                        &out,
                        "--stats",
                        &stats,
                    ],
                );
                let resumed = std::fs::read(d.join(&out)).unwrap();
                assert!(
                    resumed == reference,
                    "{chain}, {threads} threads, interrupted at frame {k}: the EXR differs"
                );
                assert_eq!(
                    stats_without_timings(&d.join(&stats)),
                    reference_stats,
                    "{chain}, {threads} threads, interrupted at frame {k}: stats differ"
                );
            }
        }
    }
}

#[test]
fn sigterm_writes_a_checkpoint_that_resumes_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scene(d);
    let child = Command::new(tessera_bin())
        .args([
            "render",
            &scene,
            "--frames",
            "100000",
            "--checkpoint",
            "c.ckpt",
            "--out",
            "x.exr",
            "--quiet",
        ])
        .current_dir(d)
        .env_remove("TESSERA_PLUGIN_PATH")
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let status = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert!(err.contains("--resume c.ckpt"), "{err}");
    let frames = read_exr(&d.join("x.exr")).unwrap().samples.unwrap()[0];
    assert!(frames > 0);
    // Resume to 2 more frames and compare with a render of that many frames from scratch.
    let target = (frames + 2).to_string();
    run_ok(
        d,
        &["--resume", "c.ckpt", "--frames", &target, "--out", "r.exr"],
    );
    run_ok(d, &[&scene, "--frames", &target, "--out", "f.exr"]);
    assert!(std::fs::read(d.join("r.exr")).unwrap() == std::fs::read(d.join("f.exr")).unwrap());
}

#[test]
fn checkpoints_of_another_render_are_refused_naming_the_difference() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scene(d);
    run_ok(
        d,
        &[
            &scene,
            "--chain",
            "adaptive",
            "--frames",
            "3",
            "--checkpoint",
            "c.ckpt",
            "--out",
            "a.exr",
        ],
    );
    let other = d.join("other.toml");
    std::fs::write(
        &other,
        std::fs::read_to_string(&scene)
            .unwrap()
            .replace("0.75]", "0.8]"),
    )
    .unwrap();
    let cases: [(&[&str], &[&str]); 6] = [
        (&["--chain", "stock"], &["raygen was `adaptive-raygen"]),
        (&[other.to_str().unwrap()], &["scene was"]),
        (&["--set", "n_eps=5"], &["raygen.n_eps was `50`, is `5`"]),
        (&["--seed", "3"], &["seed was `0`, is `3`"]),
        (
            &["--resolution", "32x32"],
            &["resolution was `64x64`, is `32x32`"],
        ),
        (&["--set", "engine.max_depth=2"], &["engine.max_depth"]),
    ];
    for (extra, needles) in cases {
        let mut a = vec!["render", "--quiet", "--resume", "c.ckpt", "--frames", "5"];
        a.extend_from_slice(extra);
        let o = run_in(d, &a);
        let mut n = vec!["--resume c.ckpt", "another render"];
        n.extend_from_slice(needles);
        assert_one_line_error(&o, 2, &n);
    }
    // Fewer frames than the checkpoint holds.
    let o = run_in(
        d,
        &["render", "--quiet", "--resume", "c.ckpt", "--frames", "2"],
    );
    assert_one_line_error(&o, 2, &["already holds 3 frames"]);
    // A changed scene file is another scene, even under the same name.
    std::fs::write(
        &scene,
        std::fs::read_to_string(&scene)
            .unwrap()
            .replace("0.6", "0.7"),
    )
    .unwrap();
    let o = run_in(
        d,
        &["render", "--quiet", "--resume", "c.ckpt", "--frames", "5"],
    );
    assert_one_line_error(&o, 2, &["scene was", "files hash"]);
}

#[test]
fn truncated_and_corrupted_checkpoints_are_refused_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scene(d);
    run_ok(
        d,
        &[
            &scene,
            "--frames",
            "2",
            "--checkpoint",
            "c.ckpt",
            "--out",
            "a.exr",
        ],
    );
    let good = std::fs::read(d.join("c.ckpt")).unwrap();
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x10;
    let cases: [(&str, Vec<u8>, &str); 4] = [
        ("truncated", good[..good.len() - 100].to_vec(), "truncated"),
        ("flipped", flipped, "checksum"),
        ("empty", Vec::new(), "not a tessera checkpoint"),
        (
            "text",
            b"hello, world\n".to_vec(),
            "not a tessera checkpoint",
        ),
    ];
    for (name, bytes, needle) in cases {
        let path = d.join(format!("{name}.ckpt"));
        std::fs::write(&path, bytes).unwrap();
        let arg = path.to_str().unwrap();
        let o = run_in(d, &["render", "--quiet", "--resume", arg, "--out", "b.exr"]);
        assert_one_line_error(&o, 2, &[arg, needle]);
        assert!(!d.join("b.exr").exists(), "{name}: nothing may be rendered");
    }
    let o = run_in(d, &["render", "--quiet", "--resume", "missing.ckpt"]);
    assert_one_line_error(&o, 2, &["--resume missing.ckpt"]);
}

#[test]
fn kill_9_during_checkpoint_writes_leaves_the_previous_checkpoint_intact() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scene(d);
    // 256x256 (a 1.8 MB checkpoint) with a checkpoint after every frame: writing takes a good
    // part of the time, so many kills land inside a write.
    run_ok(
        d,
        &[
            &scene,
            "--resolution",
            "256x256",
            "--set",
            "engine.max_depth=0",
            "--frames",
            "1",
            "--checkpoint",
            "c.ckpt",
            "--out",
            "a.exr",
        ],
    );
    let mut frames_seen = 1;
    let mut kills_inside_a_write = 0;
    // Kill times after the run's first checkpoint rename, spread over a few frames and
    // checkpoint writes (a write takes some 30 ms here, a direct-light frame less).
    let delays = [0u64, 3, 7, 11, 16, 20, 25, 31, 38, 44, 52, 61];
    let inode = |p: &Path| {
        use std::os::unix::fs::MetadataExt;
        std::fs::metadata(p).map(|m| m.ino()).ok()
    };
    for (i, delay) in delays.iter().enumerate() {
        let before = inode(&d.join("c.ckpt"));
        let child = Command::new(tessera_bin())
            .args([
                "render",
                "--quiet",
                "--resume",
                "c.ckpt",
                "--frames",
                "100000",
                "--checkpoint-every",
                "1f",
                "--out",
                "a.exr",
            ])
            .current_dir(d)
            .env_remove("TESSERA_PLUGIN_PATH")
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Wait until this run has replaced the checkpoint once (plugin loading comes first).
        let t0 = std::time::Instant::now();
        while inode(&d.join("c.ckpt")) == before && t0.elapsed().as_secs() < 20 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        std::thread::sleep(std::time::Duration::from_millis(*delay));
        let mut child = child;
        child.kill().unwrap(); // SIGKILL
        let _ = child.wait();
        // The checkpoint is whole: it reads back and resumes.
        let o = run_in(
            d,
            &[
                "render",
                "--resume",
                "c.ckpt",
                "--frames",
                "100000",
                "--time-limit",
                "0.001",
                "--out",
                "a.exr",
            ],
        );
        assert!(o.status.success(), "iteration {i}: {}", stderr(&o));
        let err = stderr(&o);
        let at: u32 = err
            .split("resumed at frame ")
            .nth(1)
            .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no resume frame in: {err}"));
        assert!(
            at >= frames_seen,
            "iteration {i}: went back from {frames_seen} to {at}"
        );
        frames_seen = at;
        let leftovers: Vec<String> = std::fs::read_dir(d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .filter(|n| n.contains(".tmp-"))
            .collect();
        // A killed writer may leave its temporary file; it never replaces the checkpoint.
        kills_inside_a_write += usize::from(!leftovers.is_empty());
        for l in leftovers {
            std::fs::remove_file(d.join(l)).unwrap();
        }
    }
    assert!(frames_seen > 1, "the renders made progress");
    eprintln!(
        "{kills_inside_a_write} of {} kills interrupted a checkpoint write",
        delays.len()
    );
}

#[test]
fn a_resume_after_a_camera_change_continues_the_new_epoch_exactly() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let scene = scene(d);
    let base = [
        scene.as_str(),
        "--chain",
        "adaptive",
        "--camera-change-at",
        "20",
        "--set",
        "n_eps=3",
    ];
    let mut full = base.to_vec();
    full.extend([
        "--frames",
        "30",
        "--out",
        "full.exr",
        "--stats",
        "full.json",
    ]);
    run_ok(d, &full);
    let reference = std::fs::read(d.join("full.exr")).unwrap();
    assert_eq!(read_stats(&d.join("full.json"))["resets"], 1);
    for k in ["19", "20", "21", "25"] {
        let mut part = base.to_vec();
        part.extend(["--frames", k, "--checkpoint", "c.ckpt", "--out", "p.exr"]);
        run_ok(d, &part);
        run_ok(
            d,
            &["--resume", "c.ckpt", "--frames", "30", "--out", "r.exr"],
        );
        assert!(
            std::fs::read(d.join("r.exr")).unwrap() == reference,
            "interrupted at frame {k}: the EXR differs"
        );
    }
}

/// The checkpoints a render wrote, from its summary line ("checkpoints: N x ...").
fn checkpoints_written(o: &std::process::Output) -> u32 {
    let err = stderr(o);
    err.split("checkpoints: ")
        .nth(1)
        .and_then(|r| r.split(" x ").next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no checkpoint count in: {err}"))
}

/// D2: `--checkpoint-every` is stored in the checkpoint, so `--resume` keeps the interval (not
/// the 60 s default); an explicit flag on resume overrides it.
#[test]
fn the_checkpoint_interval_is_kept_on_resume() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let s = scene(d);
    let render = |args: &[&str]| {
        let mut a = vec!["render"];
        a.extend_from_slice(args);
        let o = run_in(d, &a);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        o
    };
    let first = render(&[
        &s,
        "--frames",
        "2",
        "--checkpoint",
        "c.ckpt",
        "--checkpoint-every",
        "1f",
        "--out",
        "a.exr",
    ]);
    // Frames 1 and 2, and the final one.
    assert_eq!(checkpoints_written(&first), 3);
    let c = tessera::chain::checkpoint::read(&d.join("c.ckpt")).unwrap();
    assert!(
        c.settings
            .iter()
            .any(|(k, v)| k == "checkpoint-every" && v == "1f"),
        "{:?}",
        c.settings
    );
    // Resumed to 5 frames: frames 3, 4 and 5 (every frame, as stored), and the final one.
    let resumed = render(&["--resume", "c.ckpt", "--frames", "5", "--out", "b.exr"]);
    assert_eq!(checkpoints_written(&resumed), 4);
    // An explicit interval wins: every 2 frames from 6 to 8 is frames 6 and 8, and the final.
    let explicit = render(&[
        "--resume",
        "c.ckpt",
        "--frames",
        "8",
        "--checkpoint-every",
        "2f",
        "--out",
        "c.exr",
    ]);
    assert_eq!(checkpoints_written(&explicit), 3);
}

/// D4: with a stage that hangs in frame 2 and `--checkpoint-every 1f`, the checkpoint holds
/// both completed frames after the watchdog ended the process (a frame-based checkpoint waits
/// for the write in flight instead of skipping a frame, and the watchdog lets the last write
/// finish), and the render resumes from it.
#[test]
fn a_hang_leaves_the_checkpoint_of_every_completed_frame() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let lib = plugin_lib("fixture-hang-shade");
    let o = run_in(
        d,
        &[
            "render",
            "--resolution",
            "96x64",
            "--frames",
            "10",
            "--threads",
            "2",
            "--shade",
            lib.to_str().unwrap(),
            "--stage-timeout",
            "1",
            "--checkpoint",
            "c.ckpt",
            "--checkpoint-every",
            "1f",
            "--out",
            "x.exr",
            "--quiet",
        ],
    );
    assert_one_line_error(
        &o,
        1,
        &[
            "did not return",
            "image of the 2 completed frames",
            "checkpoint c.ckpt holds 2 frames",
        ],
    );
    let c = tessera::chain::checkpoint::read(&d.join("c.ckpt")).unwrap();
    assert_eq!(c.progress.frames, 2);
    let leftovers: Vec<String> = std::fs::read_dir(d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(".tmp-"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");
}
