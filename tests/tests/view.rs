//! `tessera view` under a real X server (Xvfb, installed by `.ci/run`): the window appears
//! (found by xdotool) and quits on a real key press; its pixels after N frames are exactly the
//! image `render --frames N` makes; a drag restarts the render (new epoch, all pixels active);
//! the HUD's frame counter advances; the A|B split shows A's image left and B's right, two
//! different images. Without a display the viewer fails in one line.
//!
//! Without `xvfb-run` and `xdotool` the X server test prints `SKIPPED` and why and returns;
//! with `TESSERA_REQUIRE_XVFB=1` (set by `.ci/run`, which installs them) their absence is a
//! failure instead.

use std::path::Path;
use std::process::Command;

use tessera_tests::*;

/// 0RGB of a linear colour, as the viewer shows it.
fn to_0rgb(c: [f32; 3]) -> u32 {
    use tessera::film::output::srgb8;
    u32::from(srgb8(c[0])) << 16 | u32::from(srgb8(c[1])) << 8 | u32::from(srgb8(c[2]))
}

fn shot(dir: &Path, name: &str) -> serde_json::Value {
    let p = dir.join(format!("{name}.png.json"));
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&text).unwrap()
}

fn pixels(v: &serde_json::Value) -> Vec<u32> {
    v["pixels"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_u64().unwrap() as u32)
        .collect()
}

#[test]
fn view_without_a_display_fails_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(tessera_bin())
        .args(["view", "--resolution", "32x32"])
        .current_dir(dir.path())
        .env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .output()
        .unwrap();
    assert_one_line_error(&o, 2, &["no display", "xvfb-run"]);
}

#[test]
fn view_under_xvfb_converges_resets_on_a_drag_and_splits_a_and_b() {
    if !(Path::new("/usr/bin/xvfb-run").exists() && Path::new("/usr/bin/xdotool").exists()) {
        let why = "this test needs Debian's xvfb and xdotool (.ci/run installs them)";
        assert!(
            std::env::var_os("TESSERA_REQUIRE_XVFB").is_none(),
            "TESSERA_REQUIRE_XVFB is set but {why}"
        );
        use std::io::Write;
        let _ = writeln!(
            std::io::stderr(),
            "\nSKIPPED view test (view_under_xvfb_...): {why}\n"
        );
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = repo_root().join("tests/scenes/noisy.toml");
    let scene = scene.to_str().unwrap();
    let (w, h) = (128usize, 96usize);
    let script = "until:6;shot:a.png;key:s;orbit:40,0;until:2;shot:b.png;key:b;key:b;\
                  until:24;shot:c.png;key:b;shot:d.png;key:b;shot:e.png;\
                  key:m;until:24;shot:m.png;key:i;key:b;key:c;until:3;shot:f.png;\
                  key:e;until:2;shot:g.png";
    // The viewer in the background; xdotool finds its window and quits it with a real key.
    let driver = format!(
        "{bin} view {scene} --resolution {w}x{h} --chain stock --ab adaptive \
         --set-b n_eps=3 --set-b epsilon=0.002 --threads 2 &\n\
         pid=$!\n\
         for i in $(seq 600); do [ -f g.png.json ] && break; sleep 0.1; done\n\
         wid=$(xdotool search --sync --name 'tessera view' | head -1)\n\
         echo \"window $wid\"\n\
         xdotool windowfocus --sync $wid key q\n\
         wait $pid\n\
         echo \"viewer exit $?\"\n",
        bin = tessera_bin().display()
    );
    let o = Command::new("xvfb-run")
        .args(["-a", "-s", "-screen 0 640x480x24", "sh", "-c", &driver])
        .current_dir(dir.path())
        .env("TESSERA_VIEW_SCRIPT", script)
        .env_remove("TESSERA_PLUGIN_PATH")
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("window ") && out.contains("viewer exit 0"),
        "{out}{}",
        stderr(&o)
    );

    // After 6 frames the window shows exactly `render --frames 6`, below the HUD.
    let a = shot(dir.path(), "a");
    assert_eq!(a["a"]["frames"], 6);
    assert!(
        a["hud"][0]
            .as_str()
            .unwrap()
            .starts_with("A frame 6 epoch 0"),
        "{}",
        a["hud"]
    );
    let r = run_in(
        dir.path(),
        &[
            "render",
            scene,
            "--resolution",
            "128x96",
            "--frames",
            "6",
            "--quiet",
            "--out",
            "r.exr",
        ],
    );
    assert!(r.status.success(), "{}", stderr(&r));
    let img = read_exr(&dir.path().join("r.exr")).unwrap();
    let band = 40; // three HUD lines
    let shown = pixels(&a);
    let mut distinct = std::collections::HashSet::new();
    for (i, (&p, &c)) in shown.iter().zip(&img.rgb).enumerate().skip(band * w) {
        assert_eq!(p, to_0rgb(c), "pixel {i}");
        distinct.insert(p);
    }
    assert!(
        distinct.len() > 50,
        "the scene, not a flat fill: {}",
        distinct.len()
    );
    // The `s` key saved what was shown: the same EXR as `render`.
    let saved = read_exr(&dir.path().join("view-a.exr")).unwrap();
    assert_eq!(saved.rgb, img.rgb);
    assert_eq!(saved.samples, img.samples);

    // The drag restarted both sides: a new epoch, every pixel of the adaptive side active.
    let b = shot(dir.path(), "b");
    assert_eq!(
        (b["a"]["epoch"].as_u64(), b["a"]["frames"].as_u64()),
        (Some(1), Some(2))
    );
    assert_eq!(b["b"]["epoch"], 1);
    assert_eq!(b["b"]["active"], 1.0);
    assert!(
        b["hud"][0]
            .as_str()
            .unwrap()
            .starts_with("A frame 2 epoch 1"),
        "{}",
        b["hud"]
    );

    // The HUD's counter advanced; the split shows A left, B right, and they differ.
    let (c, d, e) = (
        shot(dir.path(), "c"),
        shot(dir.path(), "d"),
        shot(dir.path(), "e"),
    );
    assert_eq!(
        (c["view"].as_str(), d["view"].as_str()),
        (Some("Split"), Some("A"))
    );
    assert_eq!(e["view"], "B");
    assert_eq!(c["a"]["frames"], 24);
    assert!(c["hud"][0]
        .as_str()
        .unwrap()
        .starts_with("A frame 24 epoch 1"));
    let b_active = c["b"]["active"].as_f64().unwrap();
    assert!(b_active < 1.0, "side B deactivated pixels: {b_active}");
    let (pc, pd, pe) = (pixels(&c), pixels(&d), pixels(&e));
    let band = 60; // five HUD lines in the split view
    let mut differ = 0;
    for y in band..h {
        for x in 0..w {
            let i = y * w + x;
            match x.cmp(&(w / 2)) {
                std::cmp::Ordering::Less => assert_eq!(pc[i], pd[i], "left half is A at {x},{y}"),
                std::cmp::Ordering::Greater => {
                    assert_eq!(pc[i], pe[i], "right half is B at {x},{y}")
                }
                std::cmp::Ordering::Equal => {}
            }
            differ += usize::from(pd[i] != pe[i]);
        }
    }
    assert!(differ > 0, "A and B show the same image");

    // `m` shows side B's active mask: black and white only, and its white share is B's
    // active fraction.
    let m = shot(dir.path(), "m");
    assert_eq!(m["view"], "B");
    let pm = pixels(&m);
    let below: Vec<u32> = pm[40 * w..].to_vec();
    assert!(below.iter().all(|&p| p == 0 || p == 0xffffff));
    let white = pm.iter().skip(40 * w).filter(|&&p| p == 0xffffff).count();
    assert!(
        white > 0 && white < below.len(),
        "{white} of {}",
        below.len()
    );

    // `c` switches A to the next chain and `e` halves its epsilon: each restarts the render.
    let (f, g) = (shot(dir.path(), "f"), shot(dir.path(), "g"));
    let chain = f["a"]["chain"].as_str().unwrap();
    assert!(chain.starts_with("adaptive-raygen"), "{chain}");
    assert_eq!(
        (f["a"]["epoch"].as_u64(), f["a"]["frames"].as_u64()),
        (Some(2), Some(3))
    );
    assert!(f["a"]["params"]
        .as_str()
        .unwrap()
        .contains("epsilon=0.0001"));
    assert!(
        g["a"]["params"]
            .as_str()
            .unwrap()
            .contains("epsilon=0.00005"),
        "{}",
        g["a"]
    );
    assert_eq!(
        (g["a"]["epoch"].as_u64(), g["a"]["frames"].as_u64()),
        (Some(3), Some(2))
    );
}
