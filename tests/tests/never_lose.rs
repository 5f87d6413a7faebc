//! Never lose a render, at the edges: every output path is checked before frame 0 (one line
//! naming the flag, path and cause, exit 2, nothing rendered or written); a write that fails at
//! the end anyway goes to a rescue path; an engine service that panics and a stage that never
//! returns are reported with the tile, and the image so far is kept.

use std::path::Path;

use tessera_tests::*;

fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    v.sort();
    v
}

#[test]
fn a_bad_output_path_is_refused_before_frame_0() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("file"), "").unwrap();
    std::fs::create_dir(d.join("sub")).unwrap();
    let cases: [(&str, &str, &str); 11] = [
        ("--out", "/nonexistent_dir/x.exr", "does not exist"),
        ("--out", "x.png", "writes OpenEXR, not .png"),
        ("--png", "p.exr", "writes PNG, not .exr"),
        ("--png", "nope/x.png", "does not exist"),
        ("--stats", "file/s.json", "not a directory"),
        ("--mask", "sub", "is a directory"),
        ("--heatmap", "/nonexistent_dir/h.png", "does not exist"),
        ("--diff", "/nonexistent_dir/d.png", "does not exist"),
        ("--checkpoint", "/nonexistent_dir/c.ckpt", "does not exist"),
        ("--checkpoint", "sub", "is a directory"),
        ("--png", "./r.exr", "also given as --out"),
    ];
    for (flag, path, cause) in cases {
        // 100000 frames: if the check came after the render, the test would not end.
        let mut args = vec![
            "render",
            "--chain",
            "adaptive",
            "--resolution",
            "64x64",
            "--frames",
            "100000",
            "--quiet",
            flag,
            path,
        ];
        if flag != "--out" {
            args.extend(["--out", "r.exr"]);
        }
        let o = run_in(d, &args);
        assert_one_line_error(&o, 2, &[flag, path, cause]);
        assert_eq!(
            names(d),
            ["file", "sub"],
            "{flag} {path}: something was written"
        );
    }
    // A read-only directory, unless we are root (root writes anyway).
    let ro = d.join("ro");
    std::fs::create_dir(&ro).unwrap();
    let mut perm = std::fs::metadata(&ro).unwrap().permissions();
    std::os::unix::fs::PermissionsExt::set_mode(&mut perm, 0o555);
    std::fs::set_permissions(&ro, perm).unwrap();
    if std::fs::write(ro.join("probe"), "").is_err() {
        let o = run_in(
            d,
            &[
                "render", "--frames", "100000", "--out", "ro/x.exr", "--quiet",
            ],
        );
        assert_one_line_error(&o, 2, &["--out ro/x.exr", "not writable"]);
    }
    // `tessera ab --report` with a missing parent.
    let o = run_in(
        d,
        &[
            "ab",
            "default",
            "--quick",
            "--report",
            "/nonexistent_dir/report",
        ],
    );
    assert_one_line_error(
        &o,
        2,
        &["--report /nonexistent_dir/report", "does not exist"],
    );
}

#[test]
fn a_write_failing_after_the_check_goes_to_a_rescue_path() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = std::process::Command::new(tessera_bin())
        .args([
            "render",
            "--resolution",
            "40x30",
            "--frames",
            "3",
            "--out",
            "x.exr",
            "--png",
            "x.png",
            "--stats",
            "s.json",
            "--quiet",
        ])
        .current_dir(d)
        .env_remove("TESSERA_PLUGIN_PATH")
        .env("TESSERA_TEST_FAIL_WRITE", "out")
        .output()
        .unwrap();
    let rescue = "tessera-rescue-";
    assert_one_line_error(
        &o,
        1,
        &["--out", "x.exr", "injected write failure", "written to"],
    );
    let err = stderr(&o);
    let path = err
        .split("written to ")
        .nth(1)
        .and_then(|r| r.split(" instead").next())
        .unwrap_or_else(|| panic!("no rescue path in: {err}"));
    assert!(path.contains(rescue), "{path}");
    // The rescued image is the render: every pixel has 3 samples.
    let img = read_exr(Path::new(path)).unwrap();
    assert_eq!((img.width, img.height), (40, 30));
    assert!(img.samples.unwrap().iter().all(|&s| s == 3));
    assert!(!d.join("x.exr").exists());
    // The other outputs went where they were asked to.
    assert!(d.join("x.png").exists() && d.join("s.json").exists());
}

#[test]
fn a_panicking_engine_service_is_reported_with_its_tile_and_the_image_is_kept() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = std::process::Command::new(tessera_bin())
        .args([
            "render",
            "--resolution",
            "64x64",
            "--frames",
            "4",
            "--out",
            "x.exr",
            "--stats",
            "s.json",
            "--quiet",
        ])
        .current_dir(d)
        .env_remove("TESSERA_PLUGIN_PATH")
        .env("TESSERA_TEST_PANIC_SERVICE", "trace@3")
        .output()
        .unwrap();
    assert_one_line_error(
        &o,
        1,
        &[
            "engine service `trace` panicked on tile 3 (pixels 32,32)",
            "injected fault",
            "services.rs",
            "frame 0",
        ],
    );
    let stats = read_stats(&d.join("s.json"));
    assert_eq!(stats["complete"], false);
    assert!(stats["error"].as_str().unwrap().contains("tile 3"));
    // The panic came in frame 0: the image is kept, and is the one of zero complete frames
    // plus the tiles merged before the render stopped, never a torn pixel.
    let img = read_exr(&d.join("x.exr")).unwrap();
    assert!(img.samples.unwrap().iter().all(|&s| s <= 1));
}

#[test]
fn a_stage_that_never_returns_is_reported_and_the_image_so_far_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let lib = plugin_lib("fixture-hang-shade");
    let t = std::time::Instant::now();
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
            "--out",
            "x.exr",
            "--stats",
            "s.json",
            "--quiet",
        ],
    );
    assert!(
        t.elapsed().as_secs() < 30,
        "the watchdog took {:?}",
        t.elapsed()
    );
    assert_one_line_error(
        &o,
        1,
        &[
            "fixture-hang-shade (shade)",
            "did not return from process_tile on tile 1 (pixels 32,0) in frame 2",
            "--stage-timeout 1 s",
            "x.exr",
        ],
    );
    // Frames 0 and 1 completed; tiles of frame 2 other than the hung one may have merged.
    let img = read_exr(&d.join("x.exr")).unwrap();
    let samples = img.samples.unwrap();
    assert!(samples.iter().all(|&s| s == 2 || s == 3), "{samples:?}");
    assert!(
        img.rgb.iter().all(|p| *p == [0.5; 3]),
        "the fixture shades grey"
    );
    let stats = read_stats(&d.join("s.json"));
    assert_eq!(stats["frames"], 2);
    assert_eq!(stats["complete"], false);
    // Without --stage-timeout there is no watchdog; a bad value is refused before work.
    let o = run_in(d, &["render", "--stage-timeout", "0", "--out", "y.exr"]);
    assert_one_line_error(&o, 2, &["--stage-timeout 0"]);
}

/// Makes a FIFO at `path`.
fn mkfifo(path: &Path) {
    let ok = std::process::Command::new("mkfifo")
        .arg(path)
        .status()
        .is_ok_and(|s| s.success());
    assert!(ok, "mkfifo {}", path.display());
}

/// A thread that reads the FIFO `path` to its end, as `cat path > copy` would.
fn drain(path: &Path) -> std::thread::JoinHandle<Vec<u8>> {
    let path = path.to_path_buf();
    std::thread::spawn(move || std::fs::read(path).unwrap())
}

fn kind(path: &Path) -> std::fs::FileType {
    std::fs::symlink_metadata(path).unwrap().file_type()
}

/// D1: a FIFO given as `--out`, `--stats` or `--checkpoint` is written in place and stays a
/// FIFO (the reader gets the whole file); a symlinked output keeps its link and its target is
/// written, with no temporary file left beside either. Only files in a temporary directory.
#[test]
fn an_output_that_is_a_fifo_or_a_symlink_stays_what_it_is() {
    use std::os::unix::fs::FileTypeExt;
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (exr, json, ckpt) = (d.join("f.exr"), d.join("fifo.json"), d.join("fifo.ckpt"));
    for p in [&exr, &json, &ckpt] {
        mkfifo(p);
    }
    let readers = [drain(&exr), drain(&json), drain(&ckpt)];
    let o = run_in(
        d,
        &[
            "render",
            "--resolution",
            "64x64",
            "--frames",
            "2",
            "--out",
            "f.exr",
            "--stats",
            "fifo.json",
            "--checkpoint",
            "fifo.ckpt",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let [exr_bytes, json_bytes, ckpt_bytes] = readers.map(|r| r.join().unwrap());
    for p in [&exr, &json, &ckpt] {
        assert!(kind(p).is_fifo(), "{} is no longer a FIFO", p.display());
    }
    let copy = d.join("copy.exr");
    std::fs::write(&copy, exr_bytes).unwrap();
    let img = read_exr(&copy).unwrap();
    assert_eq!((img.width, img.height), (64, 64));
    assert!(img.samples.unwrap().iter().all(|&s| s == 2));
    let stats: serde_json::Value = serde_json::from_slice(&json_bytes).unwrap();
    assert_eq!(stats["frames"], 2);
    assert_eq!(stats["complete"], true);
    let c = tessera::chain::checkpoint::parse(&ckpt_bytes).unwrap();
    assert_eq!(c.progress.frames, 2);

    // A symlink to a file in another directory: the link stays, the target is the image.
    std::fs::create_dir(d.join("real")).unwrap();
    std::fs::write(d.join("real/target.exr"), "old").unwrap();
    std::os::unix::fs::symlink("real/target.exr", d.join("link.exr")).unwrap();
    let o = run_in(
        d,
        &[
            "render",
            "--resolution",
            "64x64",
            "--frames",
            "2",
            "--out",
            "link.exr",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(kind(&d.join("link.exr")).is_symlink());
    let img = read_exr(&d.join("real/target.exr")).unwrap();
    assert_eq!((img.width, img.height), (64, 64));
    assert_eq!(names(&d.join("real")), ["target.exr"]);
    // A symlink to a directory is refused before frame 0, naming where it leads.
    std::os::unix::fs::symlink("real", d.join("dirlink.exr")).unwrap();
    let o = run_in(
        d,
        &[
            "render",
            "--frames",
            "100000",
            "--out",
            "dirlink.exr",
            "--quiet",
        ],
    );
    assert_one_line_error(&o, 2, &["--out dirlink.exr", "which is a directory"]);
}

/// D5 and D6: when the final checkpoint cannot be written (a full disk, injected here after the
/// checks passed), it goes to a rescue path that `--resume` takes, the error line names it
/// beside the rescued image, and the stats say the render's outputs are not complete.
#[test]
fn a_failed_final_checkpoint_is_rescued_and_the_stats_record_every_failure() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let render = |fail: &str| {
        std::process::Command::new(tessera_bin())
            .args([
                "render",
                "--resolution",
                "40x30",
                "--frames",
                "3",
                "--out",
                "x.exr",
                "--stats",
                "s.json",
                "--checkpoint",
                "c.ckpt",
                "--quiet",
            ])
            .current_dir(d)
            .env_remove("TESSERA_PLUGIN_PATH")
            .env("TESSERA_TEST_FAIL_WRITE", fail)
            .output()
            .unwrap()
    };
    let o = render("out,checkpoint");
    assert_one_line_error(
        &o,
        1,
        &[
            "--out x.exr",
            "--checkpoint c.ckpt",
            "injected write failure",
        ],
    );
    let err = stderr(&o);
    let rescued: Vec<&str> = err
        .split("written to ")
        .skip(1)
        .filter_map(|r| r.split(" instead").next())
        .collect();
    assert_eq!(rescued.len(), 2, "two rescue paths in: {err}");
    let ckpt = rescued
        .iter()
        .find(|p| p.ends_with("c.ckpt"))
        .unwrap_or_else(|| panic!("no rescued checkpoint in: {err}"));
    assert!(err.contains(&format!("--resume {ckpt}")), "{err}");
    let c = tessera::chain::checkpoint::read(Path::new(ckpt)).unwrap();
    assert_eq!(c.progress.frames, 3);
    assert!(!d.join("c.ckpt").exists());
    let stats = read_stats(&d.join("s.json"));
    assert_eq!(stats["complete"], false);
    assert_eq!(stats["frames"], 3);
    let failures = stats["write_failures"].as_array().unwrap();
    assert_eq!(failures.len(), 2, "{failures:?}");
    assert!(stats["error"].as_str().unwrap().contains("c.ckpt"));
    for p in rescued {
        std::fs::remove_file(p).unwrap();
    }

    // The checkpoint alone failing is an error too, and so recorded.
    let o = render("checkpoint");
    assert_one_line_error(&o, 1, &["--checkpoint c.ckpt", "the render completed"]);
    let stats = read_stats(&d.join("s.json"));
    assert_eq!(stats["complete"], false);
    assert!(d.join("x.exr").exists());
    // Without failures the stats are complete and list none.
    let o = render("");
    assert!(o.status.success(), "{}", stderr(&o));
    let stats = read_stats(&d.join("s.json"));
    assert_eq!(stats["complete"], true);
    assert_eq!(stats["write_failures"], serde_json::json!([]));
    let rescue_files = names(d)
        .into_iter()
        .filter(|n| n.starts_with("tessera-rescue-"))
        .collect::<Vec<_>>();
    for n in rescue_files {
        std::fs::remove_file(d.join(n)).unwrap();
    }
}

/// D7: a temporary file left by a writer killed mid-write (`kill -9`; here a file named as a
/// dead process's would be) is removed by the next render writing the same file; a live
/// process's is kept.
#[test]
fn a_killed_writers_temporary_file_is_removed_by_the_next_render() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let mut child = std::process::Command::new("true").spawn().unwrap();
    let dead = child.id();
    child.wait().unwrap();
    // The bare-PID form is the one of earlier versions; the live one is init's.
    let stale = [format!(".c.ckpt.tmp-{dead}"), format!(".x.exr.tmp-{dead}")];
    for n in &stale {
        std::fs::write(d.join(n), "partial").unwrap();
    }
    std::fs::write(d.join(".c.ckpt.tmp-1"), "a live writer's").unwrap();
    let o = run_in(
        d,
        &[
            "render",
            "--resolution",
            "40x30",
            "--frames",
            "2",
            "--out",
            "x.exr",
            "--checkpoint",
            "c.ckpt",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(names(d), [".c.ckpt.tmp-1", "c.ckpt", "x.exr"]);
}
