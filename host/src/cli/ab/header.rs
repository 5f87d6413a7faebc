//! Provides the report's header: what ran. Every stage of every chain (plugin, version, the
//! sdk it was built against, its library file, and every parameter with the value used,
//! defaults included), the host keys, the machine and the tessera commit.

use super::experiment::Ctx;
use super::report::Report;
use crate::cli::CliError;
use tessera_sdk::abi::Value;

/// A parameter value as the command line writes it.
fn value_text(v: &Value) -> String {
    match v {
        Value::Float(f) => f.to_string(),
        Value::Int(i) => i.to_string(),
        Value::Bool(b) => b.to_string(),
        Value::Text(t) => t.as_str().to_string(),
    }
}

/// The CPU's model name (from /proc/cpuinfo; "unknown" elsewhere).
pub(super) fn cpu_model() -> String {
    std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|text| {
            text.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, m)| m.trim().to_string())
        })
        .unwrap_or_else(|| "unknown".to_string())
}

/// The commit of the checkout tessera was built from, with `-dirty` when it has changes;
/// `None` outside a git checkout.
pub(super) fn git_commit() -> Option<String> {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/..");
    let git = |args: &[&str]| {
        std::process::Command::new("git")
            .arg("-C")
            .arg(root)
            .args(args)
            .output()
            .ok()
            .filter(|o| o.status.success())
            .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
    };
    let commit = git(&["rev-parse", "--short=12", "HEAD"])?;
    let dirty =
        git(&["status", "--porcelain", "--untracked-files=no"]).is_some_and(|s| !s.is_empty());
    Some(if dirty {
        format!("{commit}-dirty")
    } else {
        commit
    })
}

/// Writes the header: the chains' stages and parameters, the host keys, the machine.
pub(super) fn header(rep: &mut Report, ctx: &Ctx, labels: &[String]) -> Result<(), CliError> {
    rep.heading("What ran");
    let mut rows = Vec::new();
    for label in labels {
        let chain = ctx.chains.build(label, &[])?;
        for (slot, kind) in chain.slots() {
            let params: Vec<String> = slot
                .params
                .iter()
                .map(|p| format!("{}={}", p.name, value_text(&p.value)))
                .collect();
            rows.push(vec![
                label.clone(),
                kind.cli_name().to_string(),
                format!("{} {}", slot.name(), slot.plugin.manifest.version),
                slot.plugin.sdk_version.clone(),
                slot.plugin.path.display().to_string(),
                if params.is_empty() {
                    "-".to_string()
                } else {
                    params.join(", ")
                },
            ]);
        }
    }
    rep.table(
        &[
            "chain",
            "stage",
            "plugin",
            "sdk",
            "file",
            "parameters (values used)",
        ],
        &rows,
    );
    let keys: Vec<String> = crate::engine::keys::values(&ctx.engine.settings)
        .into_iter()
        .map(|(k, v)| format!("{k}={}", v.as_str().map_or(v.to_string(), str::to_string)))
        .collect();
    let threads = std::thread::available_parallelism().map_or(0, |n| n.get());
    rep.para(&format!(
        "Host keys: {}. Machine: {}, {threads} hardware threads. tessera {} (commit {}).",
        keys.join(", "),
        cpu_model(),
        env!("CARGO_PKG_VERSION"),
        git_commit().unwrap_or_else(|| "unknown: not built from a git checkout".to_string())
    ));
    Ok(())
}
