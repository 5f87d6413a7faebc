//! Provides the timed runs of an A/B report, interleaved so that a shared machine's drift hits
//! every chain alike (docs/ab-method.md): per thread count and repeat, one [`Renderer`] per
//! chain, each with its own framebuffer and shared buffers, on one tile pool; they take turns
//! in blocks of frames (A's block 1, B's block 1, A's block 2, ...), the order rotating by one
//! chain every block and every repeat, so no chain always runs first or after the same one.
//! Each chain's time at a frame count is the median over the repeats; the report gives the
//! spread and the paired ratios (repeat by repeat) beside it.

use std::sync::Arc;

use super::experiment::{Checkpoint, Ctx, Run};
use super::progress::Bar;
use crate::chain::executor::tile_pool;
use crate::chain::{FrameBoundary, Renderer};
use crate::cli::CliError;

/// How the timed runs are repeated and interleaved.
#[derive(Debug, Clone, Copy)]
pub(super) struct Interleave {
    /// Repeats of the whole interleaved sequence (each from an empty framebuffer).
    pub repeats: u32,
    /// Frames per turn.
    pub block: u32,
}

impl Interleave {
    /// The default block for runs of `last` frames: a hundredth of the run, 1 to 10 frames
    /// (finer turns follow drift more closely; a turn costs a frame's start-up only).
    pub fn default_block(last: u32) -> u32 {
        (last / 100).clamp(1, 10)
    }
}

/// The median of `v` (the mean of the two middle values for an even count); NaN when empty.
pub(super) fn median(v: &[f64]) -> f64 {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| !x.is_nan()).collect();
    if s.is_empty() {
        return f64::NAN;
    }
    s.sort_by(f64::total_cmp);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    }
}

/// One chain's record within one repeat.
struct Track {
    /// Render seconds after each frame, over the whole run.
    secs: Vec<f64>,
    /// Render seconds so far.
    total: f64,
    /// Error measurements (first repeat only: the images are the same in every repeat).
    checkpoints: Vec<Checkpoint>,
}

/// The interleaved runs of `chains` at `threads` threads, each `last` frames long, repeated
/// `timing.repeats` times: one [`Run`] per chain, in `chains` order, whose times are the medians
/// over the repeats (per-repeat times in `Run::repeat_times`), with error checkpoints at the
/// frame counts `measure` and timed frame counts `timed`.
#[allow(clippy::too_many_arguments)]
pub(super) fn interleaved_runs(
    ctx: &Ctx,
    chains: &[String],
    threads: usize,
    last: u32,
    timed: &[u32],
    measure: &[u32],
    timing: Interleave,
    bar: &mut Bar,
) -> Result<Vec<Run>, CliError> {
    let pool = Arc::new(tile_pool(threads).map_err(CliError::input)?);
    let size = (ctx.width, ctx.height);
    let n = chains.len();
    let mut per_repeat: Vec<Vec<Vec<f64>>> = vec![Vec::new(); n];
    let mut first: Vec<Option<(Renderer, Vec<Checkpoint>)>> = (0..n).map(|_| None).collect();
    for repeat in 0..timing.repeats {
        let mut renderers = Vec::with_capacity(n);
        for name in chains {
            let chain = ctx.chains.build(name, &[])?;
            renderers.push(Renderer::on_pool(
                Arc::clone(&ctx.engine),
                chain,
                size,
                Arc::clone(&pool),
            ));
        }
        let mut tracks: Vec<Track> = (0..n)
            .map(|_| Track {
                secs: Vec::with_capacity(last as usize),
                total: 0.0,
                checkpoints: Vec::new(),
            })
            .collect();
        let mut done = 0;
        let mut turn = repeat as usize;
        while done < last {
            let frames = timing.block.min(last - done);
            for k in 0..n {
                let i = (turn + k) % n;
                let track = &mut tracks[i];
                let base = track.total;
                let keep_errors = repeat == 0;
                let outcome = renderers[i]
                    .step(frames, false, &[], |b: &FrameBoundary<'_>| {
                        track.secs.push(base + b.seconds);
                        if keep_errors && measure.contains(&b.progress.frames) {
                            let rays = b
                                .framebuffer
                                .sample_counts()
                                .iter()
                                .map(|&s| u64::from(s))
                                .sum();
                            track.checkpoints.push(Checkpoint {
                                frames: b.progress.frames,
                                seconds: base + b.seconds,
                                rays,
                                errors: ctx.errors_of(b.framebuffer),
                            });
                        }
                    })
                    .map_err(CliError::runtime)?;
                if let Some(e) = &outcome.error {
                    return Err(CliError::runtime(format!("chain {}: {e}", chains[i])));
                }
                track.total = base + outcome.seconds;
                bar.advance(u64::from(frames));
            }
            done += frames;
            turn += 1;
        }
        for (i, (track, renderer)) in tracks.into_iter().zip(renderers).enumerate() {
            per_repeat[i].push(track.secs);
            if repeat == 0 {
                first[i] = Some((renderer, track.checkpoints));
            }
        }
    }
    let pixels = f64::from(ctx.width) * f64::from(ctx.height);
    let mut runs = Vec::with_capacity(n);
    for (i, name) in chains.iter().enumerate() {
        let (mut renderer, mut checkpoints) = first[i].take().expect("one repeat at least");
        // The AOVs after the last frame, outside the timed steps.
        let aovs: Vec<_> = renderer
            .chain()
            .declared_aovs()
            .into_iter()
            .map(|(r, _)| r)
            .collect();
        let outcome = renderer
            .step(0, false, &aovs, |_| {})
            .map_err(CliError::runtime)?;
        let repeats = &per_repeat[i];
        let median_at = |f: u32| {
            let at: Vec<f64> = repeats
                .iter()
                .map(|s| s.get(f as usize - 1).copied().unwrap_or(f64::NAN))
                .collect();
            median(&at)
        };
        for c in &mut checkpoints {
            c.seconds = median_at(c.frames);
        }
        let frame_times = timed.iter().map(|&f| (f, median_at(f))).collect();
        let repeat_times = repeats
            .iter()
            .map(|s| {
                timed
                    .iter()
                    .map(|&f| (f, s.get(f as usize - 1).copied().unwrap_or(f64::NAN)))
                    .collect()
            })
            .collect();
        let progress = renderer.progress().clone();
        let active = (1..=last)
            .zip(&progress.active_pixels)
            .map(|(f, &a)| (median_at(f), a as f64 / pixels))
            .collect();
        let mut outcome = outcome;
        outcome.frames = progress.frames;
        outcome.seconds = median_at(last);
        outcome.rays_primary = progress.rays_primary;
        outcome.rays_total = progress.rays_primary + progress.rays_secondary;
        outcome.converged = progress.converged;
        outcome.active_pixels = progress.active_pixels.clone();
        runs.push(Run {
            chain: name.clone(),
            threads,
            frame_times,
            repeat_times,
            checkpoints,
            active,
            outcome,
            fb: renderer.into_framebuffer(),
        });
    }
    Ok(runs)
}

/// The median and range of the paired ratios `base / other` over the repeats (repeat r of the
/// baseline against repeat r of the other chain, which ran interleaved with it), at frame
/// count `frames`.
pub(super) fn paired_ratio(base: &Run, other: &Run, frames: u32) -> Option<(f64, f64, f64)> {
    let at = |r: &Vec<(u32, f64)>| r.iter().find(|(f, _)| *f == frames).map(|x| x.1);
    let ratios: Vec<f64> = base
        .repeat_times
        .iter()
        .zip(&other.repeat_times)
        .filter_map(|(a, b)| Some(at(a)? / at(b)?))
        .filter(|r| r.is_finite())
        .collect();
    if ratios.is_empty() {
        return None;
    }
    let lo = ratios.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = ratios.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    Some((median(&ratios), lo, hi))
}

/// Whether a speed-up's range over the repeats holds 1.0 (with one repeat there is no range,
/// and nothing can be said: `None`).
pub(super) fn within_noise(lo: f64, hi: f64, repeats: u32) -> Option<bool> {
    (repeats >= 2).then_some(lo <= 1.0 && hi >= 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_median_takes_the_middle_or_the_mean_of_the_two_middle_values() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0, 2.0, 3.0]), 2.5);
        assert!(median(&[]).is_nan());
    }

    #[test]
    fn a_range_holding_one_is_within_noise_and_one_repeat_says_nothing() {
        assert_eq!(within_noise(0.98, 1.02, 3), Some(true));
        assert_eq!(within_noise(1.01, 1.2, 3), Some(false));
        assert_eq!(within_noise(0.9, 0.99, 5), Some(false));
        assert_eq!(within_noise(0.9, 1.1, 1), None);
    }

    #[test]
    fn the_block_is_a_hundredth_of_the_run_between_one_and_ten_frames() {
        assert_eq!(Interleave::default_block(16), 1);
        assert_eq!(Interleave::default_block(300), 3);
        assert_eq!(Interleave::default_block(100_000), 10);
    }
}
