//! Any chain, in every front end (`ChainSpec::parse`): a preset, `RAYGEN/TRACE/SHADE` plugin
//! names, `raygen=LIB,trace=LIB,shade=LIB` (names or library paths) and a chain file name the
//! same stages and render the same image bit for bit; `tessera ab` compares any chains under
//! labels, and a chain compared with itself (a null test) is allowed.

use std::path::Path;

use tessera_tests::*;

fn render(dir: &Path, chain: &str, out: &str) -> Vec<u8> {
    let o = run_in(
        dir,
        &[
            "render",
            "--resolution",
            "48x32",
            "--frames",
            "4",
            "--chain",
            chain,
            "--out",
            out,
            "--quiet",
        ],
    );
    assert!(o.status.success(), "--chain {chain}: {}", stderr(&o));
    std::fs::read(dir.join(out)).unwrap()
}

#[test]
fn every_chain_syntax_renders_the_same_stages() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let stock = render(d, "stock", "a.exr");
    let shade = plugin_lib("stock-shade");
    std::fs::write(
        d.join("mine.toml"),
        format!(
            "[chain]\nraygen = \"stock-raygen\"\nshade = \"{}\"\n",
            shade.display()
        ),
    )
    .unwrap();
    for (i, chain) in [
        "stock-raygen/stock-trace/stock-shade".to_string(),
        format!("raygen=stock-raygen,shade={}", shade.display()),
        "mine.toml".to_string(),
    ]
    .iter()
    .enumerate()
    {
        let img = render(d, chain, &format!("b{i}.exr"));
        assert!(img == stock, "--chain {chain} rendered another image");
    }
    let o = run_in(d, &["render", "--chain", "fancy", "--out", "x.exr"]);
    assert_one_line_error(
        &o,
        2,
        &["--chain fancy", "unknown chain", "RAYGEN/TRACE/SHADE"],
    );
}

#[test]
fn ab_compares_any_chains_under_labels_and_a_chain_with_itself() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let ab = |args: &[&str], report: &str| {
        let mut a = vec!["ab", "default", "--quick", "--report", report];
        a.extend_from_slice(args);
        let o = run_in(d, &a);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        std::fs::read_to_string(d.join(report).join("report.md")).unwrap()
    };
    let null = ab(&["--chains", "stock,stock"], "null");
    assert!(null.contains("stock vs stock-2"), "{null}");
    let mine = ab(
        &[
            "--chains",
            "stock,mine=stock-raygen/stock-trace/stock-shade",
        ],
        "mine",
    );
    assert!(mine.contains("stock vs mine"), "{mine}");
    let keyed = ab(&["--a", "raygen=stock-raygen", "--b", "adaptive"], "keyed");
    assert!(keyed.contains("a vs adaptive"), "{keyed}");
    let o = run_in(
        d,
        &[
            "ab",
            "default",
            "--quick",
            "--chains",
            "stock,my chain=stock",
        ],
    );
    assert_one_line_error(&o, 2, &["--chains", "my chain", "label"]);
}

/// A plugin asked for by name whose library does not load says why (here another ABI
/// version), not "found neither"; a name found nowhere suggests `--plugin-dir`.
#[test]
fn a_plugin_name_that_does_not_load_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let lib = plugin_lib("fixture-old-abi-raygen");
    let fixtures = lib.parent().unwrap().to_str().unwrap().to_string();
    let o = run_in(
        dir.path(),
        &[
            "render",
            "--raygen",
            "fixture-old-abi-raygen",
            "--plugin-dir",
            &fixtures,
            "--out",
            "x.exr",
        ],
    );
    assert_one_line_error(
        &o,
        2,
        &["fixture-old-abi-raygen", "does not load", "ABI version 999"],
    );
    let o = run_in(
        dir.path(),
        &["render", "--shade", "no-such-shade", "--out", "x.exr"],
    );
    assert_one_line_error(&o, 2, &["found neither", "--plugin-dir"]);
}

/// After a stage failure, no summary line of rays per second is printed beside the error
/// (it used to say "0 frames in 0.00 s (2.62 Mrays/s ...)").
#[test]
fn a_failed_render_prints_no_throughput_line() {
    let dir = tempfile::tempdir().unwrap();
    let lib = plugin_lib("fixture-panic-shade");
    let o = run_in(
        dir.path(),
        &[
            "render",
            "--resolution",
            "64x64",
            "--frames",
            "3",
            "--shade",
            lib.to_str().unwrap(),
            "--out",
            "x.exr",
        ],
    );
    assert_eq!(o.status.code(), Some(1));
    let err = stderr(&o);
    assert!(err.contains("fixture panic on purpose"), "{err}");
    assert!(!err.contains("Mrays/s"), "{err}");
}

/// The last active fraction of chain `label` in an ab report's active.csv.
fn last_active(report: &Path, label: &str) -> f64 {
    let csv = std::fs::read_to_string(report.join("active.csv")).unwrap();
    csv.lines()
        .rfind(|l| l.starts_with(&format!("{label},")))
        .and_then(|l| l.rsplit(',').next())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no {label} row in {csv}"))
}

/// `--set-b` (and `--set LABEL.KEY=VALUE`) give one chain its own parameters: the same chain
/// twice, B with a loose criterion, deactivates pixels that A still shoots; A alone keeps the
/// defaults. A host key given to one chain is refused (it applies to every chain's scene).
#[test]
fn one_chain_gets_its_own_parameters() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    for (report, own) in [
        ("b", vec!["--set-b", "n_eps=3", "--set-b", "epsilon=0.01"]),
        (
            "label",
            vec![
                "--set",
                "adaptive-2.n_eps=3",
                "--set",
                "adaptive-2.epsilon=0.01",
            ],
        ),
    ] {
        let mut a = vec![
            "ab", "default", "--quick", "--a", "adaptive", "--b", "adaptive", "--report", report,
        ];
        a.extend(own);
        let o = run_in(d, &a);
        assert!(o.status.success(), "{report}: {}", stderr(&o));
        let (first, second) = (
            last_active(&d.join(report), "adaptive"),
            last_active(&d.join(report), "adaptive-2"),
        );
        assert_eq!(first, 1.0, "{report}: A must keep every pixel active");
        assert!(second < 0.99, "{report}: B active fraction {second}");
    }
    let o = run_in(
        d,
        &[
            "ab",
            "default",
            "--quick",
            "--a",
            "adaptive",
            "--b",
            "stock",
            "--set-a",
            "engine.max_depth=2",
        ],
    );
    assert_one_line_error(
        &o,
        2,
        &[
            "engine.max_depth",
            "every chain",
            "--set engine.max_depth=2",
        ],
    );
}

/// A `--plugin-dir` library whose plugin name is a shipped plugin's is a warning naming both
/// paths (it is the one that loads); the shipped library itself (the same file) is not.
#[test]
fn a_user_plugin_shadowing_a_shipped_one_is_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let shipped = plugin_lib("stock-shade");
    std::fs::create_dir(d.join("mine")).unwrap();
    let copy = d.join("mine").join(shipped.file_name().unwrap());
    std::fs::copy(&shipped, &copy).unwrap();
    let render = |dir: &str| {
        run_in(
            d,
            &[
                "render",
                "--resolution",
                "32x32",
                "--frames",
                "1",
                "--plugin-dir",
                dir,
                "--out",
                "x.exr",
            ],
        )
    };
    let o = render("mine");
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let warning = err
        .lines()
        .find(|l| l.starts_with("warning: plugin `stock-shade`"))
        .unwrap_or_else(|| panic!("no shadowing warning in: {err}"));
    assert!(
        warning.contains(
            &Path::new("mine")
                .join(shipped.file_name().unwrap())
                .display()
                .to_string()
        ) && warning.contains("shadows the shipped"),
        "{warning}"
    );
    let own = shipped.parent().unwrap().to_str().unwrap().to_string();
    let err = stderr(&render(&own));
    assert!(!err.contains("shadows the shipped"), "{err}");
}

/// `tessera plugins NAME` shows that plugin alone; an unknown name is one line that lists the
/// known ones.
#[test]
fn plugins_name_shows_one_plugin() {
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(dir.path(), &["plugins", "adaptive-raygen"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.starts_with("adaptive-raygen "), "{out}");
    assert!(!out.contains("stock-shade"), "{out}");
    let o = run_in(dir.path(), &["plugins", "no-such-plugin"]);
    assert_one_line_error(
        &o,
        2,
        &["no-such-plugin", "no plugin of that name", "stock-shade"],
    );
}

/// `inf` is one value everywhere: a float parameter takes `--set KEY=inf` (within its declared
/// range), and the stats write it back as `"inf"` (JSON has no infinity; it used to be `null`),
/// the spelling `--set` takes and a default displays.
#[test]
fn an_infinite_parameter_is_taken_and_written_as_inf() {
    let dir = tempfile::tempdir().unwrap();
    let o = run_in(
        dir.path(),
        &[
            "render",
            "default",
            "--chain",
            "adaptive",
            "--resolution",
            "32x32",
            "--frames",
            "2",
            "--set",
            "epsilon=inf",
            "--quiet",
            "--out",
            "x.exr",
            "--stats",
            "s.json",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let stats = read_stats(&dir.path().join("s.json"));
    assert_eq!(
        stats["params"]["raygen.epsilon"], "inf",
        "{}",
        stats["params"]
    );
    let o = run_in(
        dir.path(),
        &[
            "render",
            "default",
            "--chain",
            "adaptive",
            "--frames",
            "1",
            "--set",
            "epsilon=nan",
            "--out",
            "y.exr",
        ],
    );
    assert_one_line_error(&o, 2, &["epsilon", "not NaN"]);
}
