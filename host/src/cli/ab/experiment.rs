//! Provides the runs an A/B report is made of: the compared chains with their `--set` values
//! routed once for all of them, one timed run of a chain with error checkpoints, and reading
//! the time to an error level off a run.

use crate::chain::{
    self, route_sets, Assignment, ChainSpec, LoadedChain, Registry, RenderLimits, RenderOutcome,
};
use crate::cli::CliError;
use crate::engine::Engine;
use crate::film::metrics::{errors, Errors};
use crate::film::Framebuffer;

/// One error measurement during a run.
#[derive(Debug, Clone, Copy)]
pub(super) struct Checkpoint {
    /// Frames done.
    pub frames: u32,
    /// Render seconds so far.
    pub seconds: f64,
    /// Samples in the framebuffer (primary rays that hit the image).
    pub rays: u64,
    /// Error against the reference.
    pub errors: Errors,
}

/// One run of one chain.
pub(super) struct Run {
    /// The chain preset.
    pub chain: String,
    /// Worker threads.
    pub threads: usize,
    /// Render seconds to reach each of `AbArgs::frames` (the median over the repeats).
    pub frame_times: Vec<(u32, f64)>,
    /// The same per repeat (empty for a single untimed run).
    pub repeat_times: Vec<Vec<(u32, f64)>>,
    /// Error measurements.
    pub checkpoints: Vec<Checkpoint>,
    /// (seconds, active fraction) per frame.
    pub active: Vec<(f64, f64)>,
    /// What the render did.
    pub outcome: RenderOutcome,
    /// The image.
    pub fb: Framebuffer,
}

impl Run {
    /// The run's name in plot legends.
    pub fn label(&self) -> String {
        format!("{} ({} thr)", self.chain, self.threads)
    }

    /// The last error measurement (zero errors if none).
    pub fn last_errors(&self) -> Errors {
        self.checkpoints
            .last()
            .map(|c| c.errors)
            .unwrap_or_default()
    }
}

/// Frames at which to measure error: powers of two and the timed counts, up to `last`.
pub(super) fn error_frames(last: u32, timed: &[u32]) -> Vec<u32> {
    let mut v: Vec<u32> = (0..32)
        .map(|k| 1u32 << k)
        .take_while(|&f| f <= last)
        .collect();
    v.extend(timed.iter().copied().filter(|&f| f <= last));
    v.push(last);
    v.sort_unstable();
    v.dedup();
    v
}

/// The chain preset `name`.
pub(super) fn preset(name: &str) -> Result<ChainSpec, CliError> {
    ChainSpec::preset(name).ok_or_else(|| {
        CliError::input(format!(
            "--chains {name}: unknown chain (known: {})",
            ChainSpec::PRESETS.join(", ")
        ))
    })
}

/// The compared chains, loaded once, and the `--set` values routed to them.
pub(super) struct Chains {
    /// (preset name, chain), each preset once.
    loaded: Vec<(String, LoadedChain)>,
    /// The stage values of every chain, layer after layer.
    assignments: Vec<Assignment>,
}

impl Chains {
    /// Loads the labelled chains `specs` (with `own`, each chain's own stage keys, in order)
    /// and routes the stage keys of each layer of `layers` (a later
    /// layer overrides an earlier one): every key must be a parameter of one of the chains,
    /// and each chain takes the keys it declares.
    pub fn load(
        registry: &Registry,
        specs: &[(String, ChainSpec)],
        layers: &[&[(String, String)]],
        own: &[Vec<(String, String)>],
    ) -> Result<Chains, CliError> {
        let mut loaded: Vec<(String, LoadedChain)> = Vec::new();
        for (label, spec) in specs {
            if loaded.iter().all(|(n, _)| n != label) {
                let chain = LoadedChain::load(registry, spec)
                    .map_err(|e| CliError::input(format!("chain {label}: {e}")))?
                    .labelled(label);
                loaded.push((label.clone(), chain));
            }
        }
        let refs: Vec<&LoadedChain> = loaded.iter().map(|(_, c)| c).collect();
        let mut assignments = Vec::new();
        for layer in layers {
            let routed =
                route_sets(&refs, layer, &crate::engine::keys::names()).map_err(CliError::input)?;
            assignments.extend(routed);
        }
        // Each chain's own keys last: they override the shared layers for that chain alone.
        for (index, sets) in own.iter().enumerate() {
            let Some((label, chain)) = loaded.get(index) else {
                continue;
            };
            let routed = route_sets(&[chain], sets, &[])
                .map_err(|e| CliError::input(format!("chain {label}: {e}")))?;
            assignments.extend(routed.into_iter().map(|a| Assignment { chain: index, ..a }));
        }
        Ok(Chains {
            loaded,
            assignments,
        })
    }

    /// Creates the stages of preset `name` with the routed values and then `extra` (keys of
    /// that chain, e.g. a sweep's parameters).
    pub fn build(&self, name: &str, extra: &[(String, String)]) -> Result<chain::Chain, CliError> {
        let (index, loaded) = self
            .loaded
            .iter()
            .enumerate()
            .find(|(_, (n, _))| n == name)
            .map(|(i, (_, c))| (i, c))
            .ok_or_else(|| CliError::input(format!("ab: chain {name} was not loaded")))?;
        let mut own: Vec<Assignment> = self
            .assignments
            .iter()
            .filter(|a| a.chain == index)
            .cloned()
            .collect();
        let routed = route_sets(&[loaded], extra, &[]).map_err(CliError::input)?;
        own.extend(routed.into_iter().map(|a| Assignment { chain: index, ..a }));
        loaded.create(index, &own).map_err(CliError::input)
    }
}

/// What the runs share: the scene, the chains, the reference and the image size.
pub(super) struct Ctx {
    /// The scene, with the host keys applied.
    pub engine: std::sync::Arc<Engine>,
    /// The chains.
    pub chains: Chains,
    /// The reference image (zeros when no section needs one).
    pub reference: Vec<[f32; 3]>,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
}

impl Ctx {
    /// The error of `fb` against the reference.
    pub fn errors_of(&self, fb: &Framebuffer) -> Errors {
        errors(
            fb.colors().iter().map(|c| [c[0], c[1], c[2]]),
            &self.reference,
        )
    }

    /// Renders chain `name` (with `extra` stage values) with render times at the frame counts
    /// `timed` and error checkpoints at `measure` (their cost excluded).
    pub fn run(
        &self,
        name: &str,
        extra: &[(String, String)],
        threads: usize,
        limits: RenderLimits,
        timed: &[u32],
        measure: &[u32],
    ) -> Result<Run, CliError> {
        let mut chain = self.chains.build(name, extra)?;
        let mut fb = Framebuffer::new(self.width, self.height);
        let mut frame_times = Vec::new();
        let mut checkpoints = Vec::new();
        let mut per_frame = Vec::new();
        let outcome = chain::render(
            &self.engine,
            &mut chain,
            &mut fb,
            threads,
            limits,
            |f, secs, fb| {
                per_frame.push(secs);
                if timed.contains(&f) {
                    frame_times.push((f, secs));
                }
                if measure.contains(&f) {
                    let rays = fb.sample_counts().iter().map(|&s| u64::from(s)).sum();
                    checkpoints.push(Checkpoint {
                        frames: f,
                        seconds: secs,
                        rays,
                        errors: self.errors_of(fb),
                    });
                }
            },
        )
        .map_err(CliError::runtime)?;
        if let Some(e) = &outcome.error {
            return Err(CliError::runtime(e));
        }
        let pixels = f64::from(self.width) * f64::from(self.height);
        let active = per_frame
            .iter()
            .zip(&outcome.active_pixels)
            .map(|(&t, &a)| (t, a as f64 / pixels))
            .collect();
        Ok(Run {
            chain: name.to_string(),
            threads,
            frame_times,
            repeat_times: Vec::new(),
            checkpoints,
            active,
            outcome,
            fb,
        })
    }
}

/// Time at which a run's error (MRSE) first drops to `level`, interpolated log-log between
/// checkpoints; `None` if it never does.
pub(super) fn time_to_error(run: &Run, level: f64) -> Option<f64> {
    let c = &run.checkpoints;
    for w in c.windows(2) {
        let (a, b) = (w[0], w[1]);
        if a.errors.mrse >= level && b.errors.mrse <= level && a.seconds > 0.0 {
            let t = (level.ln() - a.errors.mrse.ln()) / (b.errors.mrse.ln() - a.errors.mrse.ln());
            let t = if t.is_finite() { t } else { 1.0 };
            return Some((a.seconds.ln() + t * (b.seconds.ln() - a.seconds.ln())).exp());
        }
    }
    c.first()
        .filter(|f| f.errors.mrse <= level)
        .map(|f| f.seconds)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_frames_are_powers_of_two_the_timed_counts_and_the_last() {
        assert_eq!(error_frames(20, &[3, 16, 40]), [1, 2, 3, 4, 8, 16, 20]);
        assert_eq!(error_frames(1, &[]), [1]);
    }
}
