//! Every front end prepares its render through one `RenderJob` (host/src/chain/job.rs), so the
//! set-up steps that had drifted between `render`, `bench`, `ab`, `view` and `farm` agree: the
//! scene's `[render]` settings and `[render.set]` keys apply everywhere, a camera error names
//! the scene file everywhere, and the loader's warnings are printed.

use std::path::Path;

use tessera_tests::*;

/// A small scene whose `[render]` and `[render.set]` choose the Whitted integrator at depth 2.
fn scene(dir: &Path, camera: &str) -> String {
    let p = dir.join("whitted.toml");
    std::fs::write(
        &p,
        format!(
            r#"
[render]
resolution = [32, 32]
frames = 2
max_depth = 2
set = {{ integrator = "whitted" }}

[camera]
{camera}
fov = 40

[[mesh]]
shape = "sphere"

[[light]]
type = "directional"
direction = [-1, -1, -1]
"#
        ),
    )
    .unwrap();
    p.to_str().unwrap().to_string()
}

const CAMERA: &str = "position = [0, 0, 4]\nlook_at = [0, 0, 0]";

/// `bench --adaptive` took the scene's depth but not its `[render.set]`, and the throughput
/// bench took neither (`EngineSettings::default()`): both now run what `render` runs.
#[test]
fn bench_takes_the_scenes_render_settings() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(dir.path(), CAMERA);
    let o = run_in(
        dir.path(),
        &[
            "bench",
            &s,
            "--adaptive",
            "2",
            "--resolution",
            "32x32",
            "--threads",
            "1",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("integrator whitted"), "{out}");
    let o = run_in(
        dir.path(),
        &[
            "bench",
            &s,
            "--resolution",
            "32x32",
            "--threads",
            "1",
            "--frames",
            "1",
            "--repeats",
            "1",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    // The depth `render` runs this scene at (the engine's, after the integrator's rules).
    let r = run_in(dir.path(), &["render", &s, "--out", "x.exr"]);
    assert!(r.status.success(), "{}", stderr(&r));
    let err = stderr(&r);
    let depth = err
        .split("(max depth ")
        .nth(1)
        .and_then(|t| t.split(')').next())
        .unwrap_or_else(|| panic!("no depth in: {err}"));
    assert!(err.contains("integrator whitted"), "{err}");
    let want = format!("integrator whitted, max depth {depth},");
    assert!(out.contains(&want), "`{want}` missing from: {out}");
}

/// A camera that cannot be aimed is refused by every front end in one line naming the scene
/// file (`ab` used to drop it).
#[test]
fn a_camera_error_names_the_scene_everywhere() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(dir.path(), "position = [0, 0, 0]\nlook_at = [0, 0, 0]");
    for args in [
        vec!["render", s.as_str(), "--out", "x.exr"],
        vec!["ab", s.as_str(), "--quick", "--report", "rep"],
        vec!["bench", s.as_str(), "--resolution", "32x32"],
        vec!["farm", "slurm", s.as_str(), "--parts", "2", "--out", "job"],
    ] {
        let o = run_in(dir.path(), &args);
        assert_one_line_error(&o, 2, &["whitted.toml"]);
    }
}
