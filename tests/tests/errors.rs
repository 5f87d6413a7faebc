//! Loader, chain and input errors: each is one line naming the file or key and the cause, with
//! exit code 2 (bad input) or 1 (runtime failure), and never a panic or an abort.

use tessera_tests::*;

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn small() -> Vec<&'static str> {
    vec![
        "render",
        "--resolution",
        "64x64",
        "--frames",
        "2",
        "--quiet",
    ]
}

#[test]
fn missing_plugin_file() {
    let d = tmp();
    let mut a = small();
    a.extend(["--shade", "/nonexistent/libnothing.so"]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(&o, 2, &["/nonexistent/libnothing.so", "no such file"]);
}

#[test]
fn file_that_is_not_a_library() {
    let d = tmp();
    let fake = d.path().join("libfake.so");
    std::fs::write(&fake, "this is text, not ELF").unwrap();
    let mut a = small();
    a.extend(["--trace", fake.to_str().unwrap()]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(&o, 2, &[fake.to_str().unwrap(), "not a loadable library"]);
}

#[test]
fn library_without_root_module() {
    let d = tmp();
    let lib = plugin_lib("fixture-no-root");
    let mut a = small();
    a.extend(["--raygen", lib.to_str().unwrap()]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(&o, 2, &[lib.to_str().unwrap(), "not a tessera plugin"]);
}

#[test]
fn plugin_of_the_wrong_stage() {
    let d = tmp();
    let mut a = small();
    a.extend(["--shade", "stock-trace"]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(&o, 2, &["stock-trace", "Trace stage", "shade slot"]);
}

#[test]
fn plugin_with_another_abi_version() {
    let d = tmp();
    let lib = plugin_lib("fixture-old-abi-raygen");
    let mut a = small();
    a.extend(["--raygen", lib.to_str().unwrap()]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(
        &o,
        2,
        &[lib.to_str().unwrap(), "ABI version 999", "ABI version 1"],
    );
}

#[test]
fn unknown_plugin_name_lists_the_available_ones() {
    let d = tmp();
    let mut a = small();
    a.extend(["--raygen", "no-such-raygen"]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(&o, 2, &["no-such-raygen", "stock-raygen"]);
}

#[test]
fn library_file_name_not_in_the_working_directory_says_neither_was_found() {
    // `--shade libfoo.so` without a path: no such file here, and no plugin called that.
    let d = tmp();
    let mut a = small();
    a.extend(["--shade", "libfoo.so"]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(
        &o,
        2,
        &[
            "libfoo.so",
            "looked for a file and a plugin name, found neither",
            "no such file in",
            "no shade plugin of that name",
        ],
    );
    // The file exists once we are in its directory: then it is loaded as a path.
    std::fs::write(d.path().join("libfoo.so"), "not a library").unwrap();
    let o = run_in(d.path(), &a);
    assert_one_line_error(&o, 2, &["libfoo.so", "not a loadable library"]);
}

#[test]
fn null_ray_raygen_before_a_stock_trace_is_refused_before_the_first_frame() {
    let d = tmp();
    let lib = plugin_lib("fixture-null-raygen");
    let mut a = small();
    a.extend(["--raygen", lib.to_str().unwrap(), "--out", "x.exr"]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(
        &o,
        2,
        &[
            "emits NULL rays",
            "trace `stock-trace` cannot handle NULL rays",
        ],
    );
    assert!(!d.path().join("x.exr").exists(), "no frame may run");
}

#[test]
fn panicking_stage_stops_cleanly_and_keeps_the_image_so_far() {
    let d = tmp();
    let lib = plugin_lib("fixture-panic-shade");
    let mut a = small();
    a.truncate(3); // drop "--frames 2"
    a.extend([
        "--quiet",
        "--shade",
        lib.to_str().unwrap(),
        "--frames",
        "3",
        "--out",
        "x.exr",
        "--stats",
        "s.json",
    ]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(
        &o,
        1,
        &[
            "fixture-panic-shade",
            "(shade)",
            "tile 1",
            "panicked at",
            "lib.rs:",
            "fixture panic on purpose",
        ],
    );
    let stats = read_stats(&d.path().join("s.json"));
    assert_eq!(stats["complete"], false);
    assert_eq!(stats["frames"], 1);
    let img = read_exr(&d.path().join("x.exr")).unwrap();
    // Frame 0 completed everywhere; frame 1 merged at most the tiles finished before the panic.
    let s = img.samples.unwrap();
    assert!(s.iter().all(|&n| n == 1 || n == 2));
    assert!(
        s.iter().filter(|&&n| n == 1).count() >= 32 * 32,
        "tile 1 must not be merged"
    );
}

#[test]
fn stage_returning_an_error_stops_cleanly() {
    let d = tmp();
    let lib = plugin_lib("fixture-error-shade");
    let mut a = small();
    a.extend(["--shade", lib.to_str().unwrap(), "--out", "x.exr"]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(
        &o,
        1,
        &["fixture-error-shade", "tile 2", "fixture error on purpose"],
    );
    assert!(d.path().join("x.exr").is_file());
}

#[test]
fn constructor_refusing_a_parameter_names_it() {
    let d = tmp();
    let lib = plugin_lib("fixture-error-shade");
    let mut a = small();
    a.extend(["--shade", lib.to_str().unwrap(), "--set", "shade.level=-3"]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(
        &o,
        2,
        &["fixture-error-shade", "level", "must not be negative"],
    );
}

#[test]
fn unknown_set_key_names_the_key_and_the_accepted_ones() {
    let d = tmp();
    let mut a = small();
    a.extend(["--set", "raygen.jiter=false"]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(
        &o,
        2,
        &[
            "raygen.jiter",
            "unknown key",
            "raygen.jitter",
            "engine.max_depth",
        ],
    );
    let mut a = small();
    a.extend(["--set", "raygen.jitter=maybe"]);
    let o = run_in(d.path(), &a);
    assert_one_line_error(&o, 2, &["raygen.jitter=maybe", "true or false"]);
}

/// A `--set` key given twice, or two spellings of one stage parameter, is refused before any
/// work: render, ab and bench alike.
#[test]
fn repeated_set_key_is_refused_before_any_work() {
    let d = tmp();
    for (sets, needles) in [
        (
            ["raygen.jitter=false", "raygen.jitter=true"],
            &["raygen.jitter", "given twice"][..],
        ),
        (
            ["jitter=false", "stock-raygen.jitter=true"],
            &["stock-raygen.jitter", "raygen.jitter", "--set jitter"][..],
        ),
        (
            ["integrator=whitted", "integrator=path"],
            &["integrator", "given twice"][..],
        ),
    ] {
        let mut a = small();
        a.extend(["--out", "x.exr", "--set", sets[0], "--set", sets[1]]);
        let o = run_in(d.path(), &a);
        assert_one_line_error(&o, 2, needles);
        assert!(!d.path().join("x.exr").exists(), "nothing is rendered");
    }
    let report = d.path().join("report");
    let o = run_in(
        d.path(),
        &[
            "ab",
            "default",
            "--quick",
            "--report",
            report.to_str().unwrap(),
            "--set",
            "epsilon=0.1",
            "--set",
            "raygen.epsilon=0.2",
        ],
    );
    assert_one_line_error(&o, 2, &["raygen.epsilon", "--set epsilon"]);
    assert!(!report.exists(), "no report for a repeated key");
    let o = run_in(
        d.path(),
        &["bench", "--adaptive", "1", "--set", "n=3", "--set", "n=4"],
    );
    assert_one_line_error(&o, 2, &["--set n", "given twice"]);
}

#[test]
fn bad_cli_values() {
    let d = tmp();
    for (args, needle) in [
        (vec!["render", "--threads", "0"], "--threads"),
        (vec!["render", "--resolution", "0x10"], "at least 1"),
        (vec!["render", "--resolution", "1000000x1000000"], "refused"),
        (vec!["render", "--frames", "ten"], "--frames"),
        (vec!["render", "--chain", "fancy"], "fancy"),
        (vec!["render", "no_such_scene.obj"], "no_such_scene.obj"),
        (vec!["render", "scene.xyz"], "scene.xyz"),
        (vec!["render", "--until-converged"], "--until-converged"),
        (vec!["frobnicate"], "frobnicate"),
    ] {
        let o = run_in(d.path(), &args);
        assert_one_line_error(&o, 2, &[needle]);
    }
}

#[test]
fn malformed_mesh_files_are_one_line_errors() {
    let d = tmp();
    let cases = [
        ("bad.obj", "v 1 2 3\nf 1 2 7\n"),
        ("empty.ply", ""),
        (
            "trunc.ply",
            "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n",
        ),
        ("bad.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n"),
    ];
    for (name, text) in cases {
        std::fs::write(d.path().join(name), text).unwrap();
        let o = run_in(d.path(), &["render", name, "--quiet", "--out", "x.exr"]);
        assert_one_line_error(&o, 2, &[name]);
        assert!(!d.path().join("x.exr").exists());
    }
}

#[test]
fn help_works_everywhere() {
    let d = tmp();
    for args in [
        vec!["--help"],
        vec!["render", "--help"],
        vec!["plugins", "--help"],
        vec!["bench", "--help"],
    ] {
        let o = run_in(d.path(), &args);
        assert!(o.status.success());
        assert!(String::from_utf8_lossy(&o.stdout).contains("Usage"));
    }
}

/// D3: after a stage fails inside a frame, the message and the stats say exactly what the image
/// holds: the completed frames plus the failed frame's tiles that merged, as the EXR's sample
/// counts show.
#[test]
fn a_failed_frame_states_the_tiles_its_image_holds() {
    let d = tmp();
    let lib = plugin_lib("fixture-panic-shade");
    let o = run_in(
        d.path(),
        &[
            "render",
            "--resolution",
            "128x128",
            "--frames",
            "6",
            "--threads",
            "2",
            "--shade",
            lib.to_str().unwrap(),
            "--out",
            "x.exr",
            "--stats",
            "s.json",
            "--quiet",
        ],
    );
    assert_one_line_error(
        &o,
        1,
        &[
            "panicked at",
            "image of the 1 completed frame plus ",
            " of 16 tiles of frame 1",
        ],
    );
    let err = stderr(&o);
    let merged: u64 = err
        .split("completed frame plus ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no tile count in: {err}"));
    let stats = read_stats(&d.path().join("s.json"));
    assert_eq!(stats["frames"], 1);
    assert_eq!(stats["partial_frame"]["tiles_merged"], merged);
    assert_eq!(stats["partial_frame"]["tiles"], 16);
    assert_eq!(stats["partial_frame"]["frame"], 1);
    let samples = read_exr(&d.path().join("x.exr")).unwrap().samples.unwrap();
    let twice = samples.iter().filter(|&&s| s == 2).count() as u64;
    assert_eq!(
        twice,
        merged * 32 * 32,
        "pixels with the failed frame's sample"
    );
    assert!(samples.iter().all(|&s| s == 1 || s == 2));
}

/// D9, D10 and D11 at the command line: missing arguments are named; a zero or negative frame
/// count, a checkpoint interval without a checkpoint and a missing plugin directory are refused
/// before any work, each in one line naming the flag.
#[test]
fn flags_that_were_silently_accepted_or_cut_short_are_one_whole_line() {
    let d = tmp();
    for (args, needles) in [
        (vec!["merge", "a.exr"], vec!["required", "--out <FILE.exr>"]),
        (
            vec!["merge", "--out", "x.exr"],
            vec!["required", "<PART.exr>"],
        ),
        (vec!["farm", "slurm"], vec!["required", "<SCENE>"]),
        (
            vec!["render", "--frames", "0"],
            vec!["--frames", "frame count"],
        ),
        (
            vec!["render", "--frames", "-5"],
            vec!["--frames", "`-5`", "frame count"],
        ),
        (
            vec!["ab", "--frames", "0,10"],
            vec!["--frames", "frame count"],
        ),
        (
            vec!["render", "--checkpoint-every", "5"],
            vec!["--checkpoint-every", "--checkpoint FILE"],
        ),
        (
            vec!["render", "--plugin-dir", "/nonexistent"],
            vec!["--plugin-dir", "/nonexistent", "does not exist"],
        ),
        (
            vec!["plugins", "--plugin-dir", "/nonexistent"],
            vec!["--plugin-dir", "does not exist"],
        ),
    ] {
        let o = run_in(d.path(), &args);
        assert_one_line_error(&o, 2, &needles);
        assert!(
            std::fs::read_dir(d.path()).unwrap().next().is_none(),
            "{args:?} wrote something"
        );
    }
}

/// Stage faults a user must see: a Shade whose samples are all NaN stops after its first frame
/// with one line naming the stage (it used to finish with exit 0 and a black image), unless
/// `--max-nonfinite` allows it; a rare NaN of a sound stage does not stop the render; a Shade
/// that never calls `sample.set` gets a warning naming it.
#[test]
fn a_shade_of_nan_stops_and_a_shade_that_sets_nothing_is_named() {
    let lib = plugin_lib("fixture-nan-shade");
    let lib = lib.to_str().unwrap();
    let dir = tempfile::tempdir().unwrap();
    let render = |extra: &[&str]| {
        let mut a = vec![
            "render",
            "default",
            "--resolution",
            "64x64",
            "--frames",
            "4",
            "--shade",
            lib,
            "--out",
            "x.exr",
            "--stats",
            "s.json",
            "--quiet",
        ];
        a.extend_from_slice(extra);
        run_in(dir.path(), &a)
    };
    let o = render(&[]);
    assert_one_line_error(
        &o,
        1,
        &[
            "fixture-nan-shade (shade)",
            "4096 non-finite samples",
            "--max-nonfinite 2048",
        ],
    );
    let o = render(&["--max-nonfinite", "100000"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        read_stats(&dir.path().join("s.json"))["nan_samples"],
        4 * 4096
    );
    let o = render(&["--set", "mode=rare"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read_stats(&dir.path().join("s.json"))["nan_samples"], 4);
    let o = render(&["--set", "mode=none"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let warning = stderr(&o);
    assert!(
        warning.contains("warning: fixture-nan-shade (shade) set no sample in frame 0")
            && warning.contains("sample.set"),
        "{warning}"
    );
    assert_eq!(
        warning.matches("set no sample").count(),
        1,
        "once: {warning}"
    );
}
