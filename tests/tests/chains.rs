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
