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
