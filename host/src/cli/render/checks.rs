//! Provides the checks of `tessera render` before any work: the settings a checkpoint to resume
//! holds, flags that make no sense together, every output path, the stop rules, and the state
//! a render starts from.

use super::RenderArgs;
use crate::chain::{self, checkpoint, Renderer};
use crate::cli::outputs;
use crate::cli::resume;
use crate::cli::CliError;
use std::path::PathBuf;

/// Fills the settings a checkpoint to resume holds and `--noise` implies into `args`, and
/// refuses flags that make no sense together; returns the checkpoint and the checkpoint path.
pub(super) fn resolve(
    args: &mut RenderArgs,
) -> Result<(Option<checkpoint::Checkpoint>, Option<PathBuf>), CliError> {
    // A checkpoint to resume is read (and its checksum checked) first: its settings fill in
    // what the command line left out, before anything else is decided.
    let resumed = match &args.resume {
        Some(p) => Some(checkpoint::read(p).map_err(|e| CliError::input(format!("--resume {e}")))?),
        None => None,
    };
    if let Some(c) = &resumed {
        resume::apply_settings(args, &c.settings)?;
    }
    if let Some(n) = args.noise.take() {
        if !(n > 0.0 && n.is_finite()) {
            return Err(CliError::input(format!(
                "--noise {n}: expected a relative error > 0, e.g. 0.01"
            )));
        }
        args.set.push(("threshold".into(), n.to_string()));
        args.until_converged |= args.frames.is_none();
    }
    let checkpoint_path = args.checkpoint.clone().or_else(|| args.resume.clone());
    if checkpoint_path.is_none() && args.explicit.iter().any(|e| e == "checkpoint_every") {
        return Err(CliError::input(
            "--checkpoint-every: there is no checkpoint to write; add --checkpoint FILE",
        ));
    }
    if args.frames == Some(0) && checkpoint_path.is_none() {
        return Err(CliError::input(
            "--frames 0: expected a frame count >= 1 (nothing would be rendered; 0 is only for \
             writing a render's starting state with --checkpoint)",
        ));
    }
    chain::check_repeats(&args.set).map_err(CliError::input)?;
    Ok((resumed, checkpoint_path))
}

/// Checks every output (the plan's and the checkpoint) and `--stage-timeout`; returns the
/// timeout.
pub(super) fn check_outputs(
    args: &RenderArgs,
    plan: &[outputs::Output],
    checkpoint_path: Option<&std::path::Path>,
) -> Result<Option<std::time::Duration>, CliError> {
    outputs::check_all(plan)?;
    if let Some(p) = checkpoint_path {
        let flag = if args.checkpoint.is_some() {
            "--checkpoint"
        } else {
            "--resume"
        };
        let bad = |cause: String| CliError::input(format!("{flag} {}: {cause}", p.display()));
        outputs::check_path(p).map_err(bad)?;
        if let Some(o) = plan.iter().find(|o| outputs::same_file(&o.path, p)) {
            return Err(bad(format!("also given as {}", o.flag)));
        }
    }
    Ok(match args.stage_timeout {
        None => None,
        Some(t) if t > 0.0 && t.is_finite() && t < 1e9 => {
            Some(std::time::Duration::from_secs_f64(t))
        }
        Some(t) => {
            return Err(CliError::input(format!(
                "--stage-timeout {t}: expected seconds > 0"
            )))
        }
    })
}

/// Refuses a render that would not end (`--until-converged` with a raygen that never
/// deactivates pixels and no time limit) and a bad `--time-limit`.
pub(super) fn check_stopping(
    args: &RenderArgs,
    chain: &chain::Chain,
    emits_null: bool,
) -> Result<(), CliError> {
    if args.until_converged && !emits_null && args.time_limit.is_none() {
        return Err(CliError::input(format!(
            "--until-converged: raygen `{}` never deactivates pixels, so the render would not \
             end; add --time-limit or use --frames",
            chain.raygen.name()
        )));
    }
    if let Some(t) = args.time_limit {
        if !(t > 0.0 && t.is_finite()) {
            return Err(CliError::input(format!(
                "--time-limit {t}: expected seconds > 0"
            )));
        }
    }
    Ok(())
}

/// Puts a checkpoint's state (framebuffer, shared buffers, progress) into `renderer`, after
/// its identity was checked against this render's; returns where it resumes.
pub(super) fn restore(
    resumed: Option<checkpoint::Checkpoint>,
    args: &RenderArgs,
    identity: &[(String, String)],
    frames: u32,
    renderer: &mut Renderer,
) -> Result<Option<chain::Progress>, CliError> {
    let Some(c) = resumed else {
        return Ok(None);
    };
    let path = args.resume.clone().unwrap_or_default();
    resume::check_identity(&path, &c.identity, identity)?;
    let bad = |m: String| CliError::input(format!("--resume {}: {m}", path.display()));
    if c.progress.frames > frames {
        return Err(bad(format!(
            "the checkpoint already holds {} frames, more than the {frames} asked for",
            c.progress.frames
        )));
    }
    let progress = c.progress.clone();
    renderer.resume(c).map_err(bad)?;
    Ok(Some(progress))
}
