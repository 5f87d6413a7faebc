//! Hard cases and faults: Ctrl-C, fireflies, a camera inside geometry, degenerate meshes, bad
//! environment maps and material libraries. Each bad input is a one-line error naming the file,
//! exit code 2, no partial output.

use std::path::Path;
use std::process::{Command, Stdio};

use tessera_tests::*;

fn write(dir: &Path, name: &str, text: &str) -> String {
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p.to_str().unwrap().to_string()
}

fn assets() -> String {
    repo_root().join("assets").to_str().unwrap().to_string()
}

#[test]
fn ctrl_c_writes_the_image_so_far_and_exits_130() {
    let dir = tempfile::tempdir().unwrap();
    let child = Command::new(tessera_bin())
        .args([
            "render",
            "--resolution",
            "96x64",
            "--frames",
            "1000000",
            "--out",
            "x.exr",
            "--png",
            "x.png",
            "--stats",
            "s.json",
            "--quiet",
        ])
        .current_dir(dir.path())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let status = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(status.success());
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("interrupted"), "{err}");
    let stats = read_stats(&dir.path().join("s.json"));
    assert_eq!(stats["interrupted"], true);
    assert_eq!(stats["complete"], false);
    let frames = stats["frames"].as_u64().unwrap();
    assert!(frames > 0);
    let img = read_exr(&dir.path().join("x.exr")).unwrap();
    assert!(
        img.samples.unwrap().iter().all(|&s| u64::from(s) == frames),
        "whole frames only"
    );
    // Written atomically: no temporary file is left.
    let names: Vec<String> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.contains(".tmp")), "{names:?}");
}

#[test]
fn a_sun_of_radiance_34000_and_a_tiny_bright_light_give_no_non_finite_samples() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(
        dir.path(),
        "sun.toml",
        &format!(
            r#"
[render]
resolution = [48, 32]
frames = 16
max_depth = 6
[camera]
position = [0, 1, 4]
look_at = [0, 0.4, 0]
[environment]
file = "{a}/envmaps/city.exr"
[[material]]
name = "spark"
type = "emissive"
emission = [1e8, 1e8, 1e8]
[[mesh]]
shape = "quad"
scale = 8
material = "grey"
[[mesh]]
shape = "sphere"
scale = 0.4
translate = [-0.5, 0.4, 0]
material = "phong"
[[mesh]]
shape = "sphere"
scale = 0.4
translate = [0.5, 0.4, 0]
material = "gold"
[[mesh]]
shape = "sphere"
scale = 0.001
translate = [0, 1.5, 0]
material = "spark"
"#,
            a = assets()
        ),
    );
    let o = run_in(
        dir.path(),
        &[
            "render", &scene, "--stats", "s.json", "--out", "x.exr", "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let stats = read_stats(&dir.path().join("s.json"));
    assert_eq!(stats["nan_samples"], 0);
    let img = read_exr(&dir.path().join("x.exr")).unwrap();
    assert!(img.rgb.iter().flatten().all(|v| v.is_finite() && *v >= 0.0));
}

#[test]
fn camera_inside_geometry_renders_without_nan() {
    let dir = tempfile::tempdir().unwrap();
    let scene = write(
        dir.path(),
        "inside.toml",
        &format!(
            r#"
[render]
resolution = [32, 32]
frames = 4
[camera]
position = [0, 0, 0]
look_at = [0, 0, -1]
[[mesh]]
file = "{a}/meshes/bunny00.off"
fit = 3
[[light]]
type = "point"
position = [0.01, 0.02, 0.0]
intensity = 1
"#,
            a = assets()
        ),
    );
    let o = run_in(
        dir.path(),
        &[
            "render", &scene, "--stats", "s.json", "--out", "x.exr", "--quiet",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(read_stats(&dir.path().join("s.json"))["nan_samples"], 0);
    let img = read_exr(&dir.path().join("x.exr")).unwrap();
    assert!(img.rgb.iter().flatten().all(|v| v.is_finite()));
}

#[test]
fn degenerate_triangles_are_dropped_and_counted() {
    let dir = tempfile::tempdir().unwrap();
    // Vertices: a good triangle, a zero-area one, one with a duplicate vertex, one with NaN,
    // one with inf, and zero / inverted normals.
    let ply = "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\n\
               property float z\nproperty float nx\nproperty float ny\nproperty float nz\n\
               element face 5\nproperty list uchar int vertex_indices\nend_header\n\
               0 0 0 0 0 1\n1 0 0 0 0 0\n0 1 0 0 0 -1\n2 0 0 0 0 1\n3 0 0 0 0 1\n\
               nan 0 0 0 0 1\ninf 1 0 0 0 1\n0 2 0 0 0 1\n\
               3 0 1 2\n3 0 1 3\n3 0 0 1\n3 5 1 2\n3 6 1 2\n";
    let mesh = write(dir.path(), "bad.ply", ply);
    let o = run_in(
        dir.path(),
        &[
            "render",
            &mesh,
            "--resolution",
            "24x24",
            "--frames",
            "2",
            "--stats",
            "s.json",
            "--out",
            "x.exr",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert!(
        err.contains("dropped 4 degenerate or non-finite triangles"),
        "{err}"
    );
    assert_eq!(read_stats(&dir.path().join("s.json"))["nan_samples"], 0);
    assert_eq!(read_stats(&dir.path().join("s.json"))["triangles"], 1);
}

#[test]
fn bad_environment_maps_are_one_line_errors() {
    let dir = tempfile::tempdir().unwrap();
    let real = repo_root().join("assets/envmaps/studio.exr");
    let bytes = std::fs::read(&real).unwrap();
    std::fs::write(dir.path().join("truncated.exr"), &bytes[..2000]).unwrap();
    std::fs::write(dir.path().join("text.exr"), "not an exr").unwrap();
    // An EXR without R, G, B channels.
    {
        use exr::prelude::*;
        let ch = AnyChannel::new("Z", FlatSamples::F32(vec![1.0; 16]));
        let layer = Layer::new(
            (4, 4),
            LayerAttributes::named("z"),
            Encoding::UNCOMPRESSED,
            AnyChannels::sort(vec![ch].into()),
        );
        Image::from_layer(layer)
            .write()
            .to_file(dir.path().join("depth.exr"))
            .unwrap();
    }
    for (file, cause) in [
        ("truncated.exr", "truncated"),
        ("text.exr", "not an OpenEXR file"),
        ("depth.exr", "missing channel"),
        ("absent.exr", "cannot read"),
    ] {
        let scene = write(
            dir.path(),
            "env.toml",
            &format!("[camera]\nposition = [0, 0, 5]\nlook_at = [0, 0, 0]\n[environment]\nfile = \"{file}\"\n"),
        );
        let o = run_in(dir.path(), &["render", &scene, "--out", "x.exr", "--quiet"]);
        assert_one_line_error(&o, 2, &["env.toml", "environment.file", file, cause]);
        assert!(!dir.path().join("x.exr").exists());
    }
}

#[test]
fn obj_with_a_missing_material_library_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let obj = write(
        dir.path(),
        "m.obj",
        "mtllib nowhere.mtl\nv 0 0 0\nv 1 0 0\nv 0 1 0\nusemtl a\nf 1 2 3\n",
    );
    let o = run_in(dir.path(), &["render", &obj, "--out", "x.exr", "--quiet"]);
    assert_one_line_error(&o, 2, &["m.obj", "material library"]);
}
