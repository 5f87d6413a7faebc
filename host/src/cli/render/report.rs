//! Provides what `tessera render` reports: the header and summary lines, the progress bar,
//! the stats' context, and the one-line exit of a render that ran.

use serde_json::json;
use tessera_sdk::abi::AovMeaning;

use crate::chain;
use crate::cli::outputs::{Rescued, StatsContext};
use crate::cli::resume::Checkpointer;
use crate::cli::CliError;
use crate::engine::Engine;
use std::path::PathBuf;

/// What the stats JSON says of the render besides its outcome: the scene, the stages with
/// their versions and paths, every parameter and engine setting.
pub(super) fn stats_context(
    chain: &chain::Chain,
    engine: &Engine,
    (scene_name, triangles, setup_seconds): (&str, usize, f64),
    (width, height): (u32, u32),
    threads: usize,
    seed: u64,
    emits_null: bool,
) -> StatsContext {
    let chain_json: Vec<_> = [&chain.raygen, &chain.trace, &chain.shade]
        .iter()
        .map(|s| {
            json!({
                "stage": s.plugin.manifest.stage.cli_name(),
                "name": s.name(),
                "version": s.plugin.manifest.version.as_str(),
                "path": s.plugin.path.display().to_string(),
            })
        })
        .collect();
    let mut params = serde_json::Map::new();
    for s in [&chain.raygen, &chain.trace, &chain.shade] {
        for p in &s.params {
            let key = format!("{}.{}", s.plugin.manifest.stage.cli_name(), p.name);
            let v = match &p.value {
                // JSON has no infinity: an infinite value is written as `--set` takes it.
                tessera_sdk::abi::Value::Float(f) if !f.is_finite() => json!(f.to_string()),
                tessera_sdk::abi::Value::Float(f) => json!(f),
                tessera_sdk::abi::Value::Int(i) => json!(i),
                tessera_sdk::abi::Value::Bool(b) => json!(b),
                tessera_sdk::abi::Value::Text(t) => json!(t.as_str()),
            };
            params.insert(key, v);
        }
    }
    for (k, v) in crate::engine::keys::values(&engine.settings) {
        params.insert(k.into(), v);
    }
    StatsContext {
        scene_name: scene_name.to_string(),
        width,
        height,
        triangles,
        setup_seconds,
        chain: chain_json,
        params,
        integrator: engine.settings.integrator.name().to_string(),
        effects: engine
            .effects
            .names()
            .iter()
            .map(|n| n.to_string())
            .collect(),
        threads,
        seed,
        emits_null,
    }
}

/// The exit of a render whose outputs were written: interrupted (130), a stage failure (1),
/// an output or checkpoint that had to be rescued or failed (1), or success; one line saying
/// what the image holds and where everything went.
pub(super) fn final_result(
    outcome: &chain::RenderOutcome,
    rescued: &[Rescued],
    checkpointer: Option<&Checkpointer>,
    checkpoint_note: &str,
    checkpoint_failure: Option<&String>,
) -> Result<(), CliError> {
    let image = outcome.image_contents();
    let failures: Vec<String> = rescued
        .iter()
        .map(Rescued::describe)
        .chain(checkpoint_failure.cloned())
        .collect();
    if outcome.interrupted {
        let resume_hint = checkpointer
            .filter(|c| c.failure.is_none() && c.written > 0)
            .map_or_else(String::new, |c| {
                format!(" (continue with --resume {})", c.path.display())
            });
        let also = failures
            .iter()
            .filter(|f| Some(*f) != checkpoint_failure)
            .map(|f| format!("; {f}"))
            .collect::<String>();
        return Err(CliError {
            code: 130,
            message: format!(
                "interrupted: {image} written{checkpoint_note}, stats marked \
                 incomplete{resume_hint}{also}"
            ),
        });
    }
    if let Some(e) = &outcome.error {
        let also = rescued
            .iter()
            .map(|r| format!("; {}", r.describe()))
            .collect::<String>();
        return Err(CliError::runtime(format!(
            "{e} ({image} written{checkpoint_note}, stats marked incomplete{also})"
        )));
    }
    if !failures.is_empty() {
        return Err(CliError::runtime(format!(
            "{} (the render completed; stats marked incomplete)",
            failures.join("; ")
        )));
    }
    Ok(())
}

/// The line that says what is rendered (not with `--quiet`).
pub(super) fn print_header(
    engine: &Engine,
    scene_name: &str,
    triangles: usize,
    resumed: Option<&chain::Progress>,
) {
    let names = engine.effects.names();
    eprintln!(
        "tessera: {scene_name}: {triangles} triangles, {} lights, integrator {}, effects: {} \
         (max depth {}){}",
        engine.light_count(),
        engine.settings.integrator.name(),
        if names.is_empty() {
            "none".to_string()
        } else {
            names.join(", ")
        },
        engine.settings.max_depth,
        resumed.map_or_else(String::new, |p| format!(", resumed at frame {}", p.frames))
    );
}

/// The progress bar, hidden until a render has run for a second.
pub(super) fn progress_bar(frames: u32) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::hidden();
    bar.set_length(u64::from(frames));
    bar.set_style(
        indicatif::ProgressStyle::with_template(
            "{spinner} frame {pos}/{len} [{bar:30}] {elapsed_precise} eta {eta}",
        )
        .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar())
        .progress_chars("=> "),
    );
    bar
}

/// The summary line of a render that ran (not with `--quiet`).
pub(super) fn print_summary(
    outcome: &chain::RenderOutcome,
    ctx: &StatsContext,
    chain: &chain::Chain,
    written: &[PathBuf],
    checkpointer: Option<&Checkpointer>,
) {
    let secs = outcome.seconds.max(1e-9);
    eprintln!(
        "tessera: {} {}x{}, {} frames in {:.2} s ({:.2} Mrays/s primary, {:.2} Mrays/s \
         total), chain {}/{}/{}, {} threads{}{}{} -> {}{}",
        ctx.scene_name,
        ctx.width,
        ctx.height,
        outcome.frames,
        outcome.seconds,
        outcome.rays_primary as f64 / secs / 1e6,
        outcome.rays_total as f64 / secs / 1e6,
        chain.raygen.name(),
        chain.trace.name(),
        chain.shade.name(),
        ctx.threads,
        if outcome.converged { ", converged" } else { "" },
        crate::film::aov::find(&outcome.aovs, AovMeaning::ERROR_ESTIMATE).map_or(
            String::new(),
            |a| {
                let e = crate::film::aov::error_summary(a);
                format!(", estimated error mean {:.4} p99 {:.4}", e.mean, e.p99)
            }
        ),
        if outcome.nan_samples > 0 {
            format!(", {} non-finite samples dropped", outcome.nan_samples)
        } else {
            String::new()
        },
        written
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        checkpointer.map_or_else(String::new, |c| {
            if c.written > 0 {
                format!(
                    " (checkpoints: {} x {:.1} MB, {:.3} s writing, the render waited {:.3} s \
                     for periodic ones)",
                    c.written,
                    c.bytes as f64 / 1e6,
                    c.seconds,
                    c.blocked_seconds
                )
            } else {
                String::new()
            }
        })
    );
}
