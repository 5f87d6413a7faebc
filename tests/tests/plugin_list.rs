//! plugins/PLUGINS is the one list of the in-tree plugins. Cargo files cannot include a list,
//! so these tests fail when one that must agree with it does not: the workspace's members, the
//! host's dependencies on the stages (which make cargo build their cdylibs), the directories
//! under plugins/, each plugin's own manifest, and the stages `ChainSpec::preset` chains use.

use std::collections::BTreeSet;

use tessera::chain::ChainSpec;
use tessera_tests::{in_tree_plugins, repo_root, stage_plugins};

fn manifest(rel: &str) -> toml::Table {
    let path = repo_root().join(rel);
    let text =
        std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("read {}: {e}", path.display()));
    text.parse()
        .unwrap_or_else(|e| panic!("parse {}: {e}", path.display()))
}

fn all_plugins() -> BTreeSet<&'static str> {
    in_tree_plugins().iter().map(|p| p.package).collect()
}

fn stages() -> BTreeSet<&'static str> {
    stage_plugins().into_iter().collect()
}

#[test]
fn plugins_list_has_no_repeats_and_both_kinds() {
    let list = in_tree_plugins();
    assert_eq!(all_plugins().len(), list.len(), "a repeated name: {list:?}");
    assert!(list.iter().any(|p| p.stage) && list.iter().any(|p| !p.stage));
}

#[test]
fn workspace_members_under_plugins_are_the_list() {
    let root = manifest("Cargo.toml");
    let members: BTreeSet<String> = root["workspace"]["members"]
        .as_array()
        .expect("workspace.members")
        .iter()
        .filter_map(|m| m.as_str()?.strip_prefix("plugins/").map(str::to_string))
        .collect();
    let listed: BTreeSet<String> = all_plugins().into_iter().map(String::from).collect();
    assert_eq!(
        members, listed,
        "Cargo.toml's members under plugins/ differ from plugins/PLUGINS"
    );
}

#[test]
fn the_host_depends_on_every_stage_and_nothing_else_under_plugins() {
    let host = manifest("host/Cargo.toml");
    let deps: BTreeSet<String> = host["dependencies"]
        .as_table()
        .expect("[dependencies]")
        .iter()
        .filter(|(_, d)| {
            d.get("path")
                .and_then(|p| p.as_str())
                .is_some_and(|p| p.starts_with("../plugins/"))
        })
        .map(|(name, d)| {
            let path = d["path"].as_str().unwrap();
            assert_eq!(
                path,
                format!("../plugins/{name}"),
                "host/Cargo.toml: {name}'s path"
            );
            name.clone()
        })
        .collect();
    let listed: BTreeSet<String> = stages().into_iter().map(String::from).collect();
    assert_eq!(
        deps, listed,
        "host/Cargo.toml's plugin dependencies differ from plugins/PLUGINS's stages"
    );
}

#[test]
fn every_directory_under_plugins_is_listed_with_its_kind() {
    let mut dirs = BTreeSet::new();
    for entry in std::fs::read_dir(repo_root().join("plugins")).unwrap() {
        let entry = entry.unwrap();
        if entry.path().join("Cargo.toml").exists() {
            dirs.insert(entry.file_name().to_string_lossy().into_owned());
        }
    }
    let listed: BTreeSet<String> = all_plugins().into_iter().map(String::from).collect();
    assert_eq!(dirs, listed, "plugins/*/ differ from plugins/PLUGINS");
    for p in in_tree_plugins() {
        let m = manifest(&format!("plugins/{}/Cargo.toml", p.package));
        assert_eq!(
            m["package"]["name"].as_str(),
            Some(p.package),
            "plugins/{}: package name",
            p.package
        );
        let cdylib = m
            .get("lib")
            .and_then(|l| l.get("crate-type"))
            .and_then(|t| t.as_array())
            .is_some_and(|t| t.iter().any(|t| t.as_str() == Some("cdylib")));
        assert_eq!(
            cdylib, p.stage,
            "plugins/{}: a stage is a cdylib, a common crate is not",
            p.package
        );
    }
}

#[test]
fn the_presets_use_exactly_the_listed_stages() {
    let mut used = BTreeSet::new();
    for name in ChainSpec::PRESETS {
        let spec = ChainSpec::preset(name).expect("a preset");
        for stage in [spec.raygen, spec.trace, spec.shade] {
            assert!(
                stages().contains(stage.as_str()),
                "preset {name}: {stage} is not a stage in plugins/PLUGINS"
            );
            used.insert(stage);
        }
    }
    let listed: BTreeSet<String> = stages().into_iter().map(String::from).collect();
    assert_eq!(used, listed, "a listed stage no preset uses");
}
