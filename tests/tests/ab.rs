//! `tessera ab --quick` end to end: the report's HTML is self-contained and every image in it
//! decodes (and loads in headless Chromium when it is installed, as `.ci/run` ensures), the
//! Markdown's images exist, the CSVs hold numbers, and the reference is cached.

use std::path::Path;
use std::process::Command;

use tessera_tests::*;

fn ab(report: &Path, cache: &Path) -> String {
    let scene = repo_root().join("tests/scenes/noisy.toml");
    let o = Command::new(tessera_bin())
        .args(["ab", scene.to_str().unwrap(), "--quick", "--report"])
        .arg(report)
        .env("XDG_CACHE_HOME", cache)
        .env_remove("TESSERA_PLUGIN_PATH")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::read_to_string(report.join("report.md")).unwrap()
}

/// The `src` of every `<img>` in `html`.
fn image_sources(html: &str) -> Vec<&str> {
    html.match_indices("<img ")
        .filter_map(|(i, _)| {
            let rest = &html[i..];
            let s = rest.find("src=\"")? + 5;
            let e = rest[s..].find('"')?;
            Some(&rest[s..s + e])
        })
        .collect()
}

fn decode_base64(s: &str) -> Vec<u8> {
    // A small decoder, so the test does not share the host's base64 code.
    let table = |c: u8| -> u32 {
        match c {
            b'A'..=b'Z' => u32::from(c - b'A'),
            b'a'..=b'z' => u32::from(c - b'a') + 26,
            b'0'..=b'9' => u32::from(c - b'0') + 52,
            b'+' => 62,
            b'/' => 63,
            _ => panic!("bad base64 byte {c}"),
        }
    };
    let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=').collect();
    let mut out = Vec::new();
    for chunk in bytes.chunks(4) {
        let mut v = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            v |= table(c) << (18 - 6 * i);
        }
        for i in 0..chunk.len().saturating_sub(1) {
            out.push((v >> (16 - 8 * i)) as u8);
        }
    }
    out
}

#[test]
fn quick_ab_report_is_complete_and_self_contained() {
    let report = tempfile::tempdir().unwrap();
    let cache = tempfile::tempdir().unwrap();
    let md = ab(report.path(), cache.path());
    assert!(md.contains("rendered 256 spp stock"), "{md}");
    for section in [
        "1. Frames vs time",
        "2. Accuracy vs time",
        "3. Equal primary rays",
        "4. Adaptive parameter sweep",
        "5. Adaptive runs",
    ] {
        assert!(md.contains(section), "missing section {section}");
    }
    // Every Markdown image exists and is not empty.
    let mut md_images = 0;
    for (i, _) in md.match_indices("](") {
        let rest = &md[i + 2..];
        let file = &rest[..rest.find(')').unwrap()];
        let len = std::fs::metadata(report.path().join(file))
            .map(|m| m.len())
            .unwrap_or(0);
        assert!(len > 100, "{file} missing or empty");
        md_images += 1;
    }
    assert!(md_images >= 13, "{md_images} images in report.md");
    // The HTML embeds every image as a data URI that decodes to a PNG or an SVG.
    let html = std::fs::read_to_string(report.path().join("report.html")).unwrap();
    let sources = image_sources(&html);
    assert_eq!(
        sources.len(),
        md_images,
        "HTML and Markdown show the same images"
    );
    let (mut png, mut svg) = (0, 0);
    for src in &sources {
        if let Some(b) = src.strip_prefix("data:image/png;base64,") {
            let bytes = decode_base64(b);
            assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
            png += 1;
        } else if let Some(b) = src.strip_prefix("data:image/svg+xml;base64,") {
            let text = String::from_utf8(decode_base64(b)).unwrap();
            assert!(text.starts_with("<svg") && text.trim_end().ends_with("</svg>"));
            assert!(
                text.contains("wall time (s)") || text.contains("frames"),
                "axes are labelled"
            );
            svg += 1;
        } else {
            panic!("image not embedded: {}", &src[..src.len().min(60)]);
        }
    }
    assert_eq!(svg, 3);
    assert!(png >= 10);
    assert!(
        !html.contains("src=\"http") && !html.contains("href=\"http"),
        "no network resources"
    );
    // CSVs: a header and numeric rows.
    for (file, cols) in [
        // Per chain the median time and its range over the repeats; per compared chain the
        // speed-up's median, range and whether it is within noise.
        ("frames_time.csv", 12),
        ("error_time.csv", 8),
        ("sweep.csv", 10),
        // A chain column since ab compares any number of chains (issue 11).
        ("active.csv", 5),
    ] {
        let text = std::fs::read_to_string(report.path().join(file)).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next().unwrap().split(',').count(),
            cols,
            "{file} header"
        );
        let rows: Vec<&str> = lines.collect();
        assert!(!rows.is_empty(), "{file} has no rows");
        for r in rows {
            assert_eq!(r.split(',').count(), cols, "{file}: {r}");
        }
    }
    // The reference is cached: a second run does not render it again.
    let again = tempfile::tempdir().unwrap();
    let md = ab(again.path(), cache.path());
    assert!(md.contains("reference: cached"), "{md}");

    // In a real browser every image must load.
    let chromium = Path::new("/usr/bin/chromium");
    if chromium.exists() {
        let probe = report.path().join("probe.html");
        let script = "<script>window.addEventListener('load',()=>{const b=[...document.images]\
            .filter(i=>!i.complete||i.naturalWidth===0).length;document.title='broken:'+b+\
            ' of '+document.images.length;});</script>";
        std::fs::write(&probe, html.replace("</body>", &format!("{script}</body>"))).unwrap();
        let profile = tempfile::tempdir().unwrap();
        let o = Command::new(chromium)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--virtual-time-budget=10000",
                "--dump-dom",
            ])
            .arg(format!("--user-data-dir={}", profile.path().display()))
            .arg(format!("file://{}", probe.display()))
            .output()
            .unwrap();
        let dom = String::from_utf8_lossy(&o.stdout);
        let expected = format!("broken:0 of {}", sources.len());
        assert!(
            dom.contains(&expected),
            "chromium: {}",
            &dom[..dom.len().min(300)]
        );
    } else {
        eprintln!(
            "note: /usr/bin/chromium not installed; checked the embedded images by decoding them"
        );
    }
}

/// Runs `tessera ab` on the noisy scene with a small, fast set of sections and `extra` flags.
fn ab_with(report: &Path, cache: &Path, extra: &[&str]) -> std::process::Output {
    let scene = repo_root().join("tests/scenes/noisy.toml");
    Command::new(tessera_bin())
        .args([
            "ab",
            scene.to_str().unwrap(),
            "--quick",
            "--sections",
            "times",
        ])
        .arg("--report")
        .arg(report)
        .args(extra)
        .env("XDG_CACHE_HOME", cache)
        .env_remove("TESSERA_PLUGIN_PATH")
        .output()
        .unwrap()
}

/// The "effects: ..." list of a report.
fn effects_line(md: &str) -> String {
    let i = md.find("effects: ").expect("report names the effects");
    md[i..].split('.').next().unwrap().to_string()
}

/// Host keys given to `ab --set` apply to the scene of both chains (they used to be dropped
/// silently), and the report names the integrator.
#[test]
fn ab_applies_host_keys_to_the_scene() {
    let dir = tempfile::tempdir().unwrap();
    let cache = dir.path().join("cache");
    let plain = dir.path().join("plain");
    let o = ab_with(&plain, &cache, &[]);
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(plain.join("report.md")).unwrap();
    assert!(md.contains("integrator path"), "{md}");
    assert!(effects_line(&md).contains("shadows"), "{md}");
    assert!(effects_line(&md).contains("indirect"), "{md}");

    let set = dir.path().join("set");
    let o = ab_with(
        &set,
        &cache,
        &[
            "--set",
            "effects.shadows=false",
            "--set",
            "integrator=whitted",
            "--set",
            "epsilon=0.01",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(set.join("report.md")).unwrap();
    assert!(md.contains("integrator whitted"), "{md}");
    let effects = effects_line(&md);
    assert!(!effects.contains("shadows"), "{effects}");
    assert!(
        !effects.contains("indirect"),
        "the ray tracer has no indirect bounce: {effects}"
    );
}

/// A key that neither the host nor either chain knows is refused before any work, naming it.
#[test]
fn ab_refuses_a_key_nobody_knows() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("report");
    let o = ab_with(
        &report,
        &dir.path().join("cache"),
        &["--set", "epsilonn=0.01"],
    );
    assert_one_line_error(&o, 2, &["epsilonn", "no such key"]);
    assert!(!report.exists(), "nothing is written for a bad key");
    let o = ab_with(
        &report,
        &dir.path().join("cache"),
        &["--set", "integrator=photon-mapping"],
    );
    assert_one_line_error(&o, 2, &["integrator", "photon-mapping"]);
    assert!(!report.exists());
}

/// A null A/B (stock against itself): the chains run interleaved in one process, so however
/// the machine drifts the speed-up is 1.00x up to the noise of the repeats. The bound is
/// generous (0.75x to 1.33x), since tests run beside each other; each speed-up's range over
/// the repeats is reported, and a ratio whose range holds 1.0 is marked "within noise".
#[test]
fn a_null_ab_gives_one_within_the_noise() {
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("null");
    let o = ab_with(
        &report,
        &dir.path().join("cache"),
        &[
            "--chains",
            "stock,stock",
            "--frames",
            "16,32",
            "--repeats",
            "5",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let csv = std::fs::read_to_string(report.join("frames_time.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).expect(name);
    let (m, lo, hi, noise) = (
        col("speed_up_stock-2"),
        col("speed_up_stock-2_min"),
        col("speed_up_stock-2_max"),
        col("speed_up_stock-2_within_noise"),
    );
    let mut rows = 0;
    for line in lines {
        let v: Vec<&str> = line.split(',').collect();
        let f = |i: usize| v[i].parse::<f64>().unwrap();
        assert!((0.75..=1.33).contains(&f(m)), "null speed-up {line}");
        assert!(f(lo) <= f(m) && f(m) <= f(hi), "{line}");
        let holds_one = f(lo) <= 1.0 && f(hi) >= 1.0;
        assert_eq!(v[noise], holds_one.to_string(), "{line}");
        rows += 1;
    }
    assert_eq!(rows, 2);
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    assert!(md.contains("median over 5 interleaved repeat(s)"), "{md}");
    // Neither chain is adaptive: the sweep is left out with one line saying why.
    let dir2 = dir.path().join("sweep");
    let o = Command::new(tessera_bin())
        .args([
            "ab",
            "default",
            "--quick",
            "--chains",
            "stock,stock",
            "--sections",
            "sweep",
        ])
        .arg("--report")
        .arg(&dir2)
        .env("XDG_CACHE_HOME", dir.path().join("cache"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", stderr(&o));
    let md = std::fs::read_to_string(dir2.join("report.md")).unwrap();
    assert!(!md.contains("## 4."), "{md}");
    assert!(md.contains("sweep: left out, as no chain declares"), "{md}");
}
