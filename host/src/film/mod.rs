//! Provides the host-owned framebuffer (docs/architecture.md, "The framebuffer") and the image outputs.
//!
//! Each pixel holds the running mean colour (RGBA f32) and its sample count S(P), the thesis's
//! *Zählbild*. Merging a sample s does `S += 1` and updates the mean to the sum of the samples
//! divided by S: the sum is kept in f64 beside the f32 mean, so the mean is the correctly rounded
//! value of the exact average (no drift over 10^5 or more samples, where an f32 update
//! `c += (s - c) / S` drifts by about 1e-5 relative). A lane without a sample leaves its pixel
//! untouched, bit for bit, and a non-finite sample is counted, never merged.

pub mod aov;
pub mod exr;
pub mod metrics;
pub mod output;
pub mod part;
pub mod write;

use tessera_sdk::abi::{FramebufferView, Tile, LANES, PACKS_PER_TILE};
use tessera_sdk::prelude::lane_pixel;

/// Largest image the host accepts (64 Mpx): the command line checks a size against it before
/// anything is allocated, and a checkpoint's header before its payload is read.
pub const MAX_PIXELS: u64 = 1 << 26;

/// Running means and sample counts of every pixel.
pub struct Framebuffer {
    width: u32,
    height: u32,
    color: Vec<[f32; 4]>,
    samples: Vec<u32>,
    sums: Vec<[f64; 3]>,
}

/// Counts of one tile merge.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct MergeCounts {
    /// Samples merged.
    pub merged: u64,
    /// Non-finite samples refused.
    pub non_finite: u64,
}

impl Framebuffer {
    /// A black framebuffer with no samples. The caller checks the size (see
    /// [`MAX_PIXELS`]) before allocating.
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        Framebuffer {
            width,
            height,
            color: vec![[0.0, 0.0, 0.0, 1.0]; n],
            samples: vec![0; n],
            sums: vec![[0.0; 3]; n],
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }

    /// Running mean colours, row-major.
    pub fn colors(&self) -> &[[f32; 4]] {
        &self.color
    }

    /// Sample counts S(P), row-major.
    pub fn sample_counts(&self) -> &[u32] {
        &self.samples
    }

    /// The exact f64 sums of every pixel's samples, row-major (what a checkpoint stores).
    pub fn sums(&self) -> &[[f64; 3]] {
        &self.sums
    }

    /// A framebuffer from stored sums and counts (a checkpoint). The means are recomputed the
    /// way a merge computes them, so they are bit-identical to the framebuffer that was saved.
    /// `None` if the lengths do not match `width` x `height`.
    pub fn from_sums(
        width: u32,
        height: u32,
        sums: Vec<[f64; 3]>,
        samples: Vec<u32>,
    ) -> Option<Self> {
        let n = width as usize * height as usize;
        if sums.len() != n || samples.len() != n {
            return None;
        }
        let color = sums
            .iter()
            .zip(&samples)
            .map(|(s, &count)| {
                if count == 0 {
                    [0.0, 0.0, 0.0, 1.0]
                } else {
                    let n = f64::from(count);
                    [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32, 1.0]
                }
            })
            .collect();
        Some(Framebuffer {
            width,
            height,
            color,
            samples,
            sums,
        })
    }

    /// Merges one sample into a pixel (see the module docs).
    #[inline(always)]
    fn merge_one(color: &mut [f32; 4], count: &mut u32, sum: &mut [f64; 3], s: [f32; 3]) {
        *count += 1;
        let n = f64::from(*count);
        for c in 0..3 {
            sum[c] += f64::from(s[c]);
            color[c] = (sum[c] / n) as f32;
        }
    }

    /// A handle that lets worker threads merge distinct tiles concurrently.
    pub fn shared(&mut self) -> SharedFramebuffer<'_> {
        SharedFramebuffer {
            color: self.color.as_mut_ptr(),
            samples: self.samples.as_mut_ptr(),
            sums: self.sums.as_mut_ptr(),
            width: self.width,
            height: self.height,
            _marker: std::marker::PhantomData,
        }
    }

    /// Sets one pixel's mean colour and sample count (for tests and tools that build a
    /// framebuffer state by hand).
    ///
    /// # Panics
    /// If (x, y) lies outside the image.
    pub fn set_pixel(&mut self, x: u32, y: u32, rgb: [f32; 3], samples: u32) {
        assert!(x < self.width && y < self.height, "pixel outside the image");
        let i = (y * self.width + x) as usize;
        self.color[i] = [rgb[0], rgb[1], rgb[2], 1.0];
        self.samples[i] = samples;
        self.sums[i] = rgb.map(|c| f64::from(c) * f64::from(samples));
    }

    /// Sets every pixel back to black with no samples.
    pub fn clear(&mut self) {
        self.color.fill([0.0, 0.0, 0.0, 1.0]);
        self.samples.fill(0);
        self.sums.fill([0.0; 3]);
    }
}

/// Concurrent access to a [`Framebuffer`] for the duration of a frame.
///
/// Soundness rests on the frame schedule: each tile is processed by exactly one thread per frame,
/// and a tile's merge writes only that tile's pixels.
pub struct SharedFramebuffer<'a> {
    color: *mut [f32; 4],
    samples: *mut u32,
    sums: *mut [f64; 3],
    width: u32,
    height: u32,
    _marker: std::marker::PhantomData<&'a mut Framebuffer>,
}

// SAFETY: see the type docs: concurrent users touch disjoint pixels.
unsafe impl Send for SharedFramebuffer<'_> {}
unsafe impl Sync for SharedFramebuffer<'_> {}

/// The framebuffer's pixel pointers without a lifetime, for the stage watchdog's last-resort
/// copy of the image so far while the render thread is blocked in a hung frame.
#[derive(Debug, Clone, Copy)]
pub struct RawFramebuffer {
    color: *const [f32; 4],
    samples: *const u32,
    sums: *const [f64; 3],
    width: u32,
    height: u32,
}

// SAFETY: only read through `copy`, whose contract excludes concurrent writers.
unsafe impl Send for RawFramebuffer {}

impl RawFramebuffer {
    /// A copy of the pixels.
    ///
    /// # Safety
    /// The framebuffer must still be alive, and no thread may write it during the call.
    pub unsafe fn copy(&self) -> Framebuffer {
        let n = self.width as usize * self.height as usize;
        // SAFETY: the pointers cover n pixels of a live framebuffer (caller's contract).
        unsafe {
            Framebuffer {
                width: self.width,
                height: self.height,
                color: std::slice::from_raw_parts(self.color, n).to_vec(),
                samples: std::slice::from_raw_parts(self.samples, n).to_vec(),
                sums: std::slice::from_raw_parts(self.sums, n).to_vec(),
            }
        }
    }
}

impl SharedFramebuffer<'_> {
    /// The pointers without the lifetime (see [`RawFramebuffer`]).
    pub fn raw(&self) -> RawFramebuffer {
        RawFramebuffer {
            color: self.color,
            samples: self.samples,
            sums: self.sums,
            width: self.width,
            height: self.height,
        }
    }

    /// The read-only view passed to stages.
    pub fn view(&self) -> FramebufferView {
        FramebufferView {
            color: self.color,
            samples: self.samples,
            width: self.width,
            height: self.height,
        }
    }

    /// Merges the samples of `tile` into its pixels.
    ///
    /// # Safety
    /// No other thread may access this tile's pixels during the call.
    pub unsafe fn merge_tile(&self, tile: &Tile) -> MergeCounts {
        let mut counts = MergeCounts::default();
        for pack in 0..PACKS_PER_TILE {
            let s = &tile.samples[pack];
            let live = s.has_sample & tile.inside_mask(pack);
            if live == 0 {
                continue;
            }
            for lane in 0..LANES {
                if live & (1 << lane) == 0 {
                    continue;
                }
                let rgb = [s.color[0][lane], s.color[1][lane], s.color[2][lane]];
                if !rgb.iter().all(|c| c.is_finite()) {
                    counts.non_finite += 1;
                    continue;
                }
                let (x, y) = lane_pixel(tile.x0, tile.y0, pack, lane);
                let i = (y * self.width + x) as usize;
                // SAFETY: (x, y) is inside the image (inside_mask) and owned by this tile.
                unsafe {
                    Framebuffer::merge_one(
                        &mut *self.color.add(i),
                        &mut *self.samples.add(i),
                        &mut *self.sums.add(i),
                        rgb,
                    );
                }
                counts.merged += 1;
            }
        }
        counts
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn constant_sample_mean_is_exact_after_many_merges() {
        let (mut c, mut n, mut sum) = ([0.0f32, 0.0, 0.0, 1.0], 0u32, [0.0f64; 3]);
        let s = [0.123_456_79f32, 7.5, 1e-3];
        for _ in 0..100_000 {
            Framebuffer::merge_one(&mut c, &mut n, &mut sum, s);
        }
        assert_eq!(n, 100_000);
        assert_eq!([c[0], c[1], c[2]], s);
    }

    #[test]
    fn running_mean_of_a_long_noisy_run_stays_within_1e6_of_an_f64_reference() {
        let (mut c, mut n, mut sum) = ([0.0f32, 0.0, 0.0, 1.0], 0u32, [0.0f64; 3]);
        let mut reference = [0.0f64; 3];
        let runs = 1_000_000u32;
        for i in 0..runs {
            // Noisy samples over four orders of magnitude, like a path tracer's.
            let u = tessera_sdk::sampler::sample_1d(5, i, 0, 0);
            let s = [u * 10.0, u * u, (1.0 - u) * 0.01];
            Framebuffer::merge_one(&mut c, &mut n, &mut sum, s);
            for k in 0..3 {
                reference[k] += f64::from(s[k]);
            }
        }
        for k in 0..3 {
            let r = reference[k] / f64::from(runs);
            let rel = (f64::from(c[k]) - r).abs() / r;
            assert!(
                rel < 1e-6,
                "channel {k}: {} vs {r} ({rel:e} relative)",
                c[k]
            );
        }
    }

    #[test]
    fn a_framebuffer_rebuilt_from_its_sums_is_bit_identical() {
        let mut fb = Framebuffer::new(5, 3);
        for round in 0..7u32 {
            let mut tile = Tile::empty();
            tile.width = 5;
            tile.height = 3;
            for lane in 0..4 {
                let u = tessera_sdk::sampler::sample_1d(1, round, lane, 0);
                tile.samples[lane as usize % 2]
                    .set(lane as usize, glam::Vec3::new(u, u * u, 3.0 * u));
            }
            let shared = fb.shared();
            // SAFETY: single thread.
            unsafe { shared.merge_tile(&tile) };
        }
        let back = Framebuffer::from_sums(5, 3, fb.sums().to_vec(), fb.sample_counts().to_vec())
            .expect("matching lengths");
        let bits = |f: &Framebuffer| -> Vec<u32> {
            f.colors().iter().flatten().map(|c| c.to_bits()).collect()
        };
        assert_eq!(bits(&back), bits(&fb));
        assert_eq!(back.sample_counts(), fb.sample_counts());
        assert!(
            Framebuffer::from_sums(5, 2, fb.sums().to_vec(), fb.sample_counts().to_vec()).is_none()
        );
    }

    #[test]
    fn tile_merge_skips_lanes_without_samples_and_non_finite_samples() {
        let mut fb = Framebuffer::new(40, 40);
        let mut tile = Tile::empty();
        tile.width = 32;
        tile.height = 32;
        tile.samples[0].set(0, glam::Vec3::ONE);
        tile.samples[0].set(1, glam::Vec3::new(f32::NAN, 0.0, 0.0));
        let shared = fb.shared();
        // SAFETY: single thread.
        let counts = unsafe { shared.merge_tile(&tile) };
        assert_eq!(
            counts,
            MergeCounts {
                merged: 1,
                non_finite: 1
            }
        );
        assert_eq!(fb.sample_counts()[0], 1);
        assert_eq!(fb.sample_counts()[1], 0);
        assert_eq!(fb.colors()[1], [0.0, 0.0, 0.0, 1.0]);
        assert_eq!(fb.colors()[0][..3], [1.0, 1.0, 1.0]);
    }
}
