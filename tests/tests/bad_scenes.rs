//! Bad scenes fail in one line: a scene file's depth or frame count outside its range, a vector
//! key that is not finite, a directory or a missing path given as the scene, a mesh file with
//! no faces, a device or FIFO used as a scene or mesh, a PLY header declaring more than its file
//! holds. Each is refused by `tessera render` with exit code 2 and one stderr line naming the
//! file (and key) and the cause: never a silent clamp, a hang or an out-of-memory abort. An
//! environment map with non-finite texels still renders finite pixels.

use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use tessera::scene::MAX_DEPTH;
use tessera_tests::*;

fn tmp() -> tempfile::TempDir {
    tempfile::tempdir().unwrap()
}

fn write(dir: &Path, name: &str, text: &str) {
    std::fs::write(dir.join(name), text).unwrap();
}

/// `tessera render SCENE --quiet` in `cwd`, killed (and the test failed) if it has not ended
/// after a minute: a loader that blocks on a FIFO must fail the test, not hang the suite.
fn render_bounded(cwd: &Path, scene: &str) -> Output {
    let mut child = Command::new(tessera_bin())
        .args(["render", scene, "--resolution", "16x16", "--quiet"])
        .current_dir(cwd)
        .env_remove("TESSERA_PLUGIN_PATH")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run tessera");
    let deadline = Instant::now() + Duration::from_secs(60);
    while child.try_wait().expect("wait for tessera").is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            panic!("tessera render {scene} did not end: it blocked reading its input");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("tessera's output")
}

const CUBE: &str = "[[mesh]]\nshape = \"cube\"\n";

#[test]
fn depths_and_frame_counts_outside_their_range_are_errors_not_clamps() {
    let d = tmp();
    let range = format!("expected an integer 0..={MAX_DEPTH}");
    for depth in [
        (u64::from(MAX_DEPTH) + 1).to_string(),
        "4000000000".into(),
        "99999999999".into(),
    ] {
        write(
            d.path(),
            "s.toml",
            &format!("{CUBE}[render]\nmax_depth = {depth}\n"),
        );
        let o = render_bounded(d.path(), "s.toml");
        assert_one_line_error(&o, 2, &["s.toml", "`render.max_depth`", &range]);
    }
    write(d.path(), "s.toml", &format!("{CUBE}[render]\nframes = 0\n"));
    let o = render_bounded(d.path(), "s.toml");
    assert_one_line_error(
        &o,
        2,
        &["s.toml", "`render.frames`", "expected an integer >= 1"],
    );
}

#[test]
fn a_non_finite_scale_or_position_says_it_is_not_finite() {
    let d = tmp();
    for (text, key) in [
        (
            "[[mesh]]\nshape = \"cube\"\nscale = inf\n",
            "`mesh[0].scale`",
        ),
        (
            "[[mesh]]\nshape = \"cube\"\ntranslate = [0, nan, 0]\n",
            "`mesh[0].translate`",
        ),
        (
            "[[mesh]]\nshape = \"cube\"\n[camera]\nposition = [0, 0, -inf]\nlook_at = 0\n",
            "`camera.position`",
        ),
    ] {
        write(d.path(), "s.toml", text);
        let o = render_bounded(d.path(), "s.toml");
        assert_one_line_error(&o, 2, &["s.toml", key, "finite"]);
    }
}

#[test]
fn a_directory_or_a_missing_path_as_the_scene_says_so() {
    let d = tmp();
    std::fs::create_dir(d.path().join("some_dir")).unwrap();
    let o = render_bounded(d.path(), "some_dir/");
    assert_one_line_error(&o, 2, &["some_dir/: is a directory, not a scene file"]);
    for missing in ["nope.toml", "nope.obj", "nope.ply", "nope"] {
        let o = render_bounded(d.path(), missing);
        assert_one_line_error(&o, 2, &[&format!("{missing}: does not exist")]);
    }
}

#[test]
fn a_mesh_file_without_faces_as_the_scene_is_an_error() {
    let d = tmp();
    write(d.path(), "empty.obj", "# vertices only\nv 0 0 0\nv 1 0 0\n");
    let o = render_bounded(d.path(), "empty.obj");
    assert_one_line_error(&o, 2, &["empty.obj: no triangles (the file has no faces)"]);
}

#[cfg(unix)]
#[test]
fn a_link_to_a_device_as_the_scene_or_a_mesh_is_refused_before_reading() {
    let d = tmp();
    std::os::unix::fs::symlink("/dev/zero", d.path().join("zero.ply")).unwrap();
    let o = render_bounded(d.path(), "zero.ply");
    assert_one_line_error(
        &o,
        2,
        &["zero.ply: not a regular file (a character device)"],
    );
    write(d.path(), "s.toml", "[[mesh]]\nfile = \"zero.ply\"\n");
    let o = render_bounded(d.path(), "s.toml");
    assert_one_line_error(
        &o,
        2,
        &[
            "s.toml",
            "`mesh[0].file`",
            "not a regular file (a character device)",
        ],
    );
}

#[cfg(unix)]
#[test]
fn a_fifo_as_the_scene_or_a_mesh_is_refused_without_blocking() {
    let d = tmp();
    let made = Command::new("mkfifo")
        .arg(d.path().join("pipe.off"))
        .status()
        .expect("run mkfifo");
    assert!(made.success(), "mkfifo failed");
    let o = render_bounded(d.path(), "pipe.off");
    assert_one_line_error(&o, 2, &["pipe.off: not a regular file (a FIFO)"]);
    write(d.path(), "s.toml", "[[mesh]]\nfile = \"pipe.off\"\n");
    let o = render_bounded(d.path(), "s.toml");
    assert_one_line_error(
        &o,
        2,
        &["s.toml", "`mesh[0].file`", "not a regular file (a FIFO)"],
    );
}

#[test]
fn a_ply_header_declaring_more_vertices_than_its_file_holds_is_refused() {
    let d = tmp();
    let declared = 4_000_000_000u64;
    let mut bytes = format!(
        "ply\nformat binary_little_endian 1.0\nelement vertex {declared}\nproperty float x\n\
         property float y\nproperty float z\nend_header\n"
    )
    .into_bytes();
    bytes.resize(1024, 0);
    std::fs::write(d.path().join("big.ply"), &bytes).unwrap();
    let o = render_bounded(d.path(), "big.ply");
    assert_one_line_error(&o, 2, &["big.ply", &declared.to_string()]);
}

/// NaN and infinite texels are set to 0 by the loader, so the render's pixels stay finite.
#[test]
fn an_environment_map_with_non_finite_texels_renders_finite_pixels() {
    use exr::prelude::*;
    let d = tmp();
    let (w, h) = (16usize, 8usize);
    let mut y = vec![1.0f32; w * h];
    for (k, v) in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY]
        .into_iter()
        .enumerate()
    {
        y[k * 37 % (w * h)] = v;
    }
    let layer = Layer::new(
        (w, h),
        LayerAttributes::default(),
        Encoding::FAST_LOSSLESS,
        AnyChannels::sort(SmallVec::from_vec(vec![AnyChannel::new(
            "Y",
            FlatSamples::F32(y),
        )])),
    );
    Image::from_layer(layer)
        .write()
        .to_file(d.path().join("env.exr"))
        .unwrap();
    write(
        d.path(),
        "s.toml",
        &format!(
            "{CUBE}[camera]\nposition = [0, 1, 4]\nlook_at = [0, 0, 0]\n\
             [environment]\nfile = \"env.exr\"\n"
        ),
    );
    let o = run_in(
        d.path(),
        &[
            "render",
            "s.toml",
            "--resolution",
            "24x16",
            "--frames",
            "2",
            "--out",
            "x.exr",
            "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let img = read_exr(&d.path().join("x.exr")).unwrap();
    assert!(img.rgb.iter().flatten().all(|v| v.is_finite() && *v >= 0.0));
}
