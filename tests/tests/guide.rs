//! The plugin guide (docs/writing-a-stage-plugin.md) stays true: its smallest plugin is the
//! sdk's crate-level example, which `cargo test` compiles as a doctest (with a hidden
//! `tile.pixel(pack, lane)` inside the loop, so the E0502 borrow trap the guide once had cannot
//! come back), and its `Cargo.toml` optimises like the example crates, so a newcomer's A/B
//! measures their stage and not an unoptimised build.

use tessera_tests::*;

/// The fenced block of `lang` that follows the first line containing `after` in `text`.
fn block_after<'a>(text: &'a str, after: &str, lang: &str) -> &'a str {
    let start = text.find(after).unwrap_or_else(|| panic!("no `{after}`"));
    let fence = format!("```{lang}\n");
    let open = start + text[start..].find(&fence).expect("a code block") + fence.len();
    let close = open + text[open..].find("```").expect("closed");
    &text[open..close]
}

#[test]
fn the_guides_smallest_plugin_is_the_compiled_sdk_example_and_its_crate_optimises() {
    let guide =
        std::fs::read_to_string(repo_root().join("docs/writing-a-stage-plugin.md")).unwrap();
    let code = block_after(&guide, "## 3. The smallest plugin", "rust");
    let sdk = std::fs::read_to_string(repo_root().join("sdk/src/lib.rs")).unwrap();
    // The crate docs' example, without the `//! ` prefix and rustdoc's hidden `# ` lines.
    let doc: String = sdk
        .lines()
        .filter_map(|l| l.strip_prefix("//!"))
        .map(|l| l.strip_prefix(' ').unwrap_or(l))
        .collect::<Vec<_>>()
        .join("\n");
    let example = block_after(&doc, "A complete Shade stage", "");
    let visible: String = example
        .lines()
        .filter(|l| !l.trim_start().starts_with("# ") && l.trim() != "#")
        .map(|l| format!("{l}\n"))
        .collect();
    assert_eq!(
        code, visible,
        "the guide's section 3 and sdk/src/lib.rs's example differ"
    );
    assert!(
        example.contains("tile.pixel(pack, lane)") && !code.contains("let sample = &mut"),
        "the example proves the loop leaves `tile` free"
    );
    let manifest = block_after(&guide, "Edit its `Cargo.toml`", "toml");
    let example_manifest =
        std::fs::read_to_string(repo_root().join("examples/third-party-plugin/Cargo.toml"))
            .unwrap();
    for needle in ["[profile.dev]", "opt-level = 3"] {
        assert!(
            manifest.contains(needle),
            "the guide's Cargo.toml lacks {needle}"
        );
        assert!(
            example_manifest.contains(needle),
            "the example's lacks {needle}"
        );
    }
}
