//! Provides the adaptive sampler's extra images: the active mask, a heatmap of the per-pixel
//! sample count S(P), and the difference between the image and the old image scaled by 100
//! (thesis Abb. 34). The adaptive buffers come from the render's shared-buffer snapshot; their
//! layout is `adaptive_common`'s.

use std::path::Path;

use super::output::{write_png_rgb, OutputError};
use super::Framebuffer;

/// The shared-buffer snapshot of a render: (name, bytes) and the frame count of the last epoch.
#[derive(Debug, Clone, Copy)]
pub struct Snapshot<'a> {
    /// Buffers by name.
    pub buffers: &'a [(String, Vec<u8>)],
    /// Frames of the last epoch.
    pub epoch_frames: u32,
}

impl Snapshot<'_> {
    fn get(&self, name: &str) -> Option<&[u8]> {
        self.buffers
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, b)| b.as_slice())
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

/// The active mask of the last frame: true = still shot. `None` without adaptive buffers.
pub fn active_mask(fb: &Framebuffer, snap: Snapshot<'_>) -> Option<Vec<bool>> {
    let mask = snap.get(adaptive_common::MASK)?;
    let (w, h) = (fb.width(), fb.height());
    let tiles_x = w.div_ceil(tessera_sdk::abi::TILE_SIZE);
    let tiles = (tiles_x * h.div_ceil(tessera_sdk::abi::TILE_SIZE)) as usize;
    let words = adaptive_common::mask_words(tiles);
    let copy = adaptive_common::mask_copy_written(snap.epoch_frames.saturating_sub(1));
    let word = |i: usize| {
        let o = (copy * words + i) * 4;
        mask.get(o..o + 4)
            .map_or(0, |b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    };
    Some(
        (0..h)
            .flat_map(|y| (0..w).map(move |x| (x, y)))
            .map(|(x, y)| {
                let (i, bit) = adaptive_common::mask_position(x, y, tiles_x);
                word(i) >> bit & 1 == 0
            })
            .collect(),
    )
}

/// Writes the active mask (white = still shot, black = converged); false without adaptive
/// buffers.
pub fn write_mask(path: &Path, fb: &Framebuffer, snap: Snapshot<'_>) -> Result<bool, OutputError> {
    let Some(mask) = active_mask(fb, snap) else {
        return Ok(false);
    };
    let px = mask.iter().map(|&a| if a { [1.0; 3] } else { [0.0; 3] });
    write_png_rgb(path, fb.width(), fb.height(), px)?;
    Ok(true)
}

/// Writes |image - old image| x 100; false without adaptive buffers.
pub fn write_diff(path: &Path, fb: &Framebuffer, snap: Snapshot<'_>) -> Result<bool, OutputError> {
    let Some(old) = snap.get(adaptive_common::OLD_IMAGE) else {
        return Ok(false);
    };
    let px = fb.colors().iter().enumerate().map(|(i, c)| {
        [0, 1, 2].map(|k| {
            let o = (i * 3 + k) * 4;
            let v = old
                .get(o..o + 4)
                .map_or(0.0, |b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]));
            (c[k] - v).abs() * 100.0
        })
    });
    write_png_rgb(path, fb.width(), fb.height(), px)?;
    Ok(true)
}
