//! Provides the images stages declare as AOVs (arbitrary output variables) and the PNG views
//! of the well-known ones: the active mask, the difference against an earlier estimate scaled
//! by 100 (thesis Abb. 34), and the host's own heatmap of the per-pixel sample count S(P).
//! Which stage made an AOV and how it keeps its data is the stage's business: the host knows
//! only what the declaration says (name, channels, meaning).

use std::path::Path;

use tessera_sdk::abi::AovMeaning;

use super::output::{write_png_rgb, OutputError};
use super::Framebuffer;

/// One AOV of a finished render, filled by the stage that declared it.
#[derive(Debug, Clone, PartialEq)]
pub struct AovImage {
    /// Layer name, e.g. `adaptive.mask`.
    pub name: String,
    /// The plugin that filled it.
    pub plugin: String,
    /// What the values mean.
    pub meaning: AovMeaning,
    /// Channel names (one per channel).
    pub channels: Vec<String>,
    /// `width * height * channels` values, row-major, channels interleaved.
    pub data: Vec<f32>,
}

impl AovImage {
    /// Channel `c` of pixel `i`.
    #[inline]
    pub fn value(&self, i: usize, c: usize) -> f32 {
        self.data[i * self.channels.len() + c]
    }
}

/// The channel names of an AOV with `channels` channels that does not name them: `Y` for one,
/// `X`/`Y` for two, `R`/`G`/`B` for three and `R`/`G`/`B`/`A` for four, so that EXR viewers
/// such as tev show `layer.Y` or `layer.R`... as a layer.
pub fn default_channel_names(channels: u32) -> Vec<String> {
    let names: &[&str] = match channels {
        1 => &["Y"],
        2 => &["X", "Y"],
        3 => &["R", "G", "B"],
        _ => &["R", "G", "B", "A"],
    };
    names.iter().map(|s| s.to_string()).collect()
}

/// The first AOV with `meaning`, if any.
pub fn find(aovs: &[AovImage], meaning: AovMeaning) -> Option<&AovImage> {
    aovs.iter().find(|a| a.meaning == meaning)
}

/// Mean and 99th percentile of an error-estimate AOV ([`AovMeaning::ERROR_ESTIMATE`]) over
/// the pixels that have an estimate (a finite value), and how many have none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorSummary {
    /// Mean estimate (0 when no pixel has one).
    pub mean: f64,
    /// 99th percentile (nearest rank).
    pub p99: f64,
    /// Pixels without an estimate.
    pub without: usize,
}

/// The [`ErrorSummary`] of channel 0 of `aov`.
pub fn error_summary(aov: &AovImage) -> ErrorSummary {
    let n = aov.data.len() / aov.channels.len().max(1);
    let mut v: Vec<f64> = (0..n)
        .map(|i| f64::from(aov.value(i, 0)))
        .filter(|e| e.is_finite())
        .collect();
    let without = n - v.len();
    if v.is_empty() {
        return ErrorSummary {
            mean: 0.0,
            p99: 0.0,
            without,
        };
    }
    v.sort_unstable_by(f64::total_cmp);
    let rank = ((0.99 * v.len() as f64).ceil() as usize).clamp(1, v.len());
    ErrorSummary {
        mean: v.iter().sum::<f64>() / v.len() as f64,
        p99: v[rank - 1],
        without,
    }
}

/// A false-colour ramp (blue, cyan, green, yellow, red) for t in [0, 1], as linear values for
/// the sRGB PNG writer.
pub fn heat(t: f32) -> [f32; 3] {
    let t = if t.is_nan() { 0.0 } else { t.clamp(0.0, 1.0) } * 4.0;
    let stops = [
        [0.0, 0.0, 1.0],
        [0.0, 1.0, 1.0],
        [0.0, 1.0, 0.0],
        [1.0, 1.0, 0.0],
        [1.0, 0.0, 0.0],
    ];
    let i = (t.floor() as usize).min(3);
    let f = t - i as f32;
    let (a, b) = (stops[i], stops[i + 1]);
    [0, 1, 2].map(|c| (a[c] + (b[c] - a[c]) * f).powf(2.2))
}

/// Writes the S(P) heatmap (blue = fewest, red = most samples).
pub fn write_heatmap(path: &Path, fb: &Framebuffer) -> Result<(), OutputError> {
    let max = fb.sample_counts().iter().copied().max().unwrap_or(0).max(1) as f32;
    let px = fb.sample_counts().iter().map(|&s| heat(s as f32 / max));
    write_png_rgb(path, fb.width(), fb.height(), px)
}

/// The active mask: true = still shot, from an [`AovMeaning::ACTIVE_MASK`] AOV.
pub fn active_mask(aovs: &[AovImage]) -> Option<Vec<bool>> {
    let mask = find(aovs, AovMeaning::ACTIVE_MASK)?;
    let n = mask.data.len() / mask.channels.len().max(1);
    Some((0..n).map(|i| mask.value(i, 0) > 0.5).collect())
}

/// Writes the active mask (white = still shot, black = converged); false without an
/// active-mask AOV.
pub fn write_mask(path: &Path, fb: &Framebuffer, aovs: &[AovImage]) -> Result<bool, OutputError> {
    let Some(mask) = active_mask(aovs) else {
        return Ok(false);
    };
    let px = mask.iter().map(|&a| if a { [1.0; 3] } else { [0.0; 3] });
    write_png_rgb(path, fb.width(), fb.height(), px)?;
    Ok(true)
}

/// Writes a difference AOV x 100 (thesis Abb. 34); false without one.
pub fn write_diff(path: &Path, fb: &Framebuffer, aovs: &[AovImage]) -> Result<bool, OutputError> {
    let Some(diff) = find(aovs, AovMeaning::DIFFERENCE) else {
        return Ok(false);
    };
    let c = diff.channels.len();
    let px = (0..fb.colors().len()).map(|i| [0, 1, 2].map(|k| diff.value(i, k.min(c - 1)) * 100.0));
    write_png_rgb(path, fb.width(), fb.height(), px)?;
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn error_summary_skips_pixels_without_an_estimate() {
        let mut data: Vec<f32> = (1..=200).map(|i| i as f32).collect();
        data.push(f32::INFINITY);
        let a = AovImage {
            name: "e".into(),
            plugin: "p".into(),
            meaning: AovMeaning::ERROR_ESTIMATE,
            channels: vec!["Y".into()],
            data,
        };
        let s = error_summary(&a);
        assert_eq!(s.without, 1);
        assert!((s.mean - 100.5).abs() < 1e-9, "{s:?}");
        // Nearest rank: the 198th of 200 values.
        assert_eq!(s.p99, 198.0);
    }
}
