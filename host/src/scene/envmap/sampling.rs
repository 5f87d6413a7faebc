//! Provides the importance sampling of an [`EnvMap`]: texels are chosen by
//! marginal and conditional CDFs over `luminance * solid_angle` (built in
//! `f64`), then a direction uniform in solid angle inside the texel, with
//! the exact piecewise-constant pdf (see the parent module documentation).

use glam::Vec3;
use std::f64::consts::PI;

use super::{luminance, EnvMap, ONE_BELOW};

/// Texels darker than this fraction of the mean luminance are flushed to 0.
const FLUSH_RATIO: f64 = 1e-30;

/// Solid angle of one texel in row `j` of a `width x height` map.
fn texel_solid_angle(j: usize, width: usize, height: usize) -> f64 {
    let h = height as f64;
    let theta_c = (j as f64 + 0.5) * PI / h;
    // cos(theta_j) - cos(theta_{j+1}) = 2 sin(theta_c) sin(pi / (2 h))
    4.0 * PI / width as f64 * theta_c.sin() * (PI / (2.0 * h)).sin()
}

/// Picks the bin of `cdf` (`n + 1` entries, non-decreasing, `cdf[n] = 1`)
/// containing `u` in `[0, 1)`, skipping empty bins, and returns it with the
/// position of `u` inside the bin in `[0, 1]`.
fn sample_cdf(cdf: &[f64], u: f64) -> (usize, f64) {
    let n = cdf.len().saturating_sub(1);
    if n == 0 {
        return (0, 0.5);
    }
    // First index whose value is > u; cdf[0] = 0 <= u so it is >= 1.
    let idx = cdf.partition_point(|&c| c <= u);
    let bin = idx.saturating_sub(1).min(n - 1);
    let lo = cdf[bin];
    let width = cdf[bin + 1] - lo;
    let t = if width > 0.0 { (u - lo) / width } else { 0.5 };
    (bin, t.clamp(0.0, 1.0))
}

/// Turns a random number into an `f64` in `[0, 1)`; non-finite becomes 0.
fn unit_interval(x: f32) -> f64 {
    if x.is_finite() {
        f64::from(x).clamp(0.0, ONE_BELOW)
    } else {
        0.0
    }
}

impl EnvMap {
    /// Sum over texels of `luminance * solid_angle`.
    fn total_power(&self) -> f64 {
        if self.width == 0 {
            return 0.0;
        }
        self.texels
            .chunks_exact(self.width)
            .enumerate()
            .map(|(j, row)| {
                let sum: f64 = row.iter().map(|&t| luminance(t)).sum();
                sum * texel_solid_angle(j, self.width, self.height)
            })
            .sum()
    }

    /// Zeroes texels so dim relative to the mean that their pdf would
    /// underflow `f32`.
    pub(super) fn flush_tiny_texels(&mut self) {
        let mean_luminance = self.total_power() / (4.0 * PI);
        if mean_luminance > 0.0 {
            let threshold = mean_luminance * FLUSH_RATIO;
            for t in &mut self.texels {
                if luminance(*t) < threshold {
                    *t = Vec3::ZERO;
                }
            }
        }
    }

    /// Builds the marginal and conditional CDFs, the normalisation and the
    /// average radiance.
    pub(super) fn build_distribution(&mut self) {
        let (w, h) = (self.width, self.height);
        if w == 0 || h == 0 {
            return;
        }
        let mut conditional = vec![0.0f64; h * (w + 1)];
        let mut marginal = vec![0.0f64; h + 1];
        let mut sum_rgb = [0.0f64; 3];
        for (j, (row, cdf)) in self
            .texels
            .chunks_exact(w)
            .zip(conditional.chunks_exact_mut(w + 1))
            .enumerate()
        {
            let mut acc = 0.0f64;
            let mut row_rgb = [0.0f64; 3];
            for (i, &t) in row.iter().enumerate() {
                acc += luminance(t);
                cdf[i + 1] = acc;
                row_rgb[0] += f64::from(t.x);
                row_rgb[1] += f64::from(t.y);
                row_rgb[2] += f64::from(t.z);
            }
            if acc > 0.0 {
                for c in cdf.iter_mut() {
                    *c /= acc;
                }
                cdf[w] = 1.0;
            }
            let d_omega = texel_solid_angle(j, w, h);
            marginal[j + 1] = marginal[j] + acc * d_omega;
            for (s, r) in sum_rgb.iter_mut().zip(row_rgb) {
                *s += r * d_omega;
            }
        }
        let total = marginal[h];
        if total > 0.0 && total.is_finite() {
            for m in marginal.iter_mut() {
                *m /= total;
            }
            marginal[h] = 1.0;
            self.inv_total_power = 1.0 / total;
        } else {
            marginal.iter_mut().for_each(|m| *m = 0.0);
            self.inv_total_power = 0.0;
        }
        let inv_sphere = 1.0 / (4.0 * PI);
        self.average = Vec3::new(
            (sum_rgb[0] * inv_sphere) as f32,
            (sum_rgb[1] * inv_sphere) as f32,
            (sum_rgb[2] * inv_sphere) as f32,
        );
        self.marginal_cdf = marginal;
        self.conditional_cdf = conditional;
    }

    /// Importance-samples a direction with solid-angle density proportional
    /// to the luminance of the texel it falls in (texels are chosen in
    /// proportion to `luminance * sin(theta)`, then a point uniform in solid
    /// angle inside the texel).
    ///
    /// Returns `(unit direction, radiance_nearest(direction),
    /// pdf(direction))`. The returned pdf is always positive and finite, so
    /// `radiance / pdf` is an unbiased estimate of the integral of
    /// [`EnvMap::radiance_nearest`] over the sphere (see the module
    /// documentation). Components of `u` outside `[0, 1)` are clamped and
    /// non-finite ones treated as 0. Returns `None` if the map is black.
    pub fn sample(&self, u: [f32; 2]) -> Option<(Vec3, Vec3, f32)> {
        if self.inv_total_power <= 0.0 {
            return None;
        }
        let (w, h) = (self.width, self.height);
        let (j, tv) = sample_cdf(&self.marginal_cdf, unit_interval(u[0]));
        let j = j.min(h - 1);
        let row = self.conditional_cdf.get(j * (w + 1)..(j + 1) * (w + 1))?;
        let (i, tu) = sample_cdf(row, unit_interval(u[1]));
        let i = i.min(w - 1);

        let mut dir = self.texel_direction(i, j, tu, tv).normalize_or_zero();
        let mut texel = self.texel_of(dir);
        if texel != Some((i, j)) {
            // Rounding put the point on a texel boundary (or on a pole,
            // where the column is undefined): use the texel centre instead.
            dir = self.texel_direction(i, j, 0.5, 0.5).normalize_or_zero();
            texel = self.texel_of(dir);
        }
        // Radiance and pdf come from the texel that `dir` maps back to, so
        // they equal `radiance_nearest(dir)` and `pdf(dir)` exactly.
        let (i, j) = texel?;
        let radiance = self.texels[j * w + i];
        let pdf = (luminance(radiance) * self.inv_total_power) as f32;
        (pdf > 0.0 && pdf.is_finite()).then_some((dir, radiance, pdf))
    }

    /// Solid-angle pdf of [`EnvMap::sample`] producing `dir` (need not be
    /// normalised). Zero for zero or non-finite directions, for black texels
    /// and for a black map.
    pub fn pdf(&self, dir: Vec3) -> f32 {
        match self.texel_of(dir) {
            Some((i, j)) => {
                (luminance(self.texels[j * self.width + i]) * self.inv_total_power) as f32
            }
            None => 0.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::envmap::tests::{
        load_map, max_component, random_map, single_texel_map, stratified_sphere, uniform_sphere,
    };
    use crate::test_rng::Rng;

    fn pdf_integral(map: &EnvMap, seed: u64) -> f64 {
        let mut rng = Rng::new(seed);
        let (nz, nphi) = (400, 500); // 200k stratified uniform directions
        let sum: f64 = stratified_sphere(nz, nphi, &mut rng)
            .map(|d| f64::from(map.pdf(d)))
            .sum();
        4.0 * PI * sum / (nz * nphi) as f64
    }

    #[test]
    fn pdf_integrates_to_one_random_map() {
        let map = random_map(128, 64, 7);
        let integral = pdf_integral(&map, 11);
        eprintln!("random map: integral of pdf {integral:.5}");
        assert!((integral - 1.0).abs() < 0.02, "integral {integral}");
    }

    #[test]
    fn pdf_integrates_to_one_studio() {
        let map = load_map("studio");
        let integral = pdf_integral(&map, 12);
        eprintln!("studio: integral of pdf {integral:.5}");
        assert!((integral - 1.0).abs() < 0.02, "integral {integral}");
    }

    struct Estimate {
        mean: [f64; 3],
        variance: f64,
    }

    /// Mean per channel and variance of the channel sum of `values`.
    fn estimate(values: impl Iterator<Item = Vec3>) -> Estimate {
        let (mut n, mut sum, mut s1, mut s2) = (0.0f64, [0.0f64; 3], 0.0f64, 0.0f64);
        for v in values {
            n += 1.0;
            sum[0] += f64::from(v.x);
            sum[1] += f64::from(v.y);
            sum[2] += f64::from(v.z);
            let t = f64::from(v.x) + f64::from(v.y) + f64::from(v.z);
            s1 += t;
            s2 += t * t;
        }
        let mean = sum.map(|s| s / n);
        Estimate {
            mean,
            variance: s2 / n - (s1 / n) * (s1 / n),
        }
    }

    /// Checks every sample against `pdf`/`radiance_nearest` and returns the
    /// importance-sampled estimate of the sphere integral.
    fn importance_estimate(map: &EnvMap, n: usize, seed: u64) -> Estimate {
        let mut rng = Rng::new(seed);
        let mut values = Vec::with_capacity(n);
        for _ in 0..n {
            let u = [rng.f32(), rng.f32()];
            let Some((d, l, p)) = map.sample(u) else {
                panic!("a non-black map must produce samples");
            };
            assert!(p > 0.0 && p.is_finite(), "pdf {p} for u {u:?}");
            assert!((d.length() - 1.0).abs() < 1e-5);
            let q = map.pdf(d);
            assert!((q - p).abs() <= 1e-3 * p, "pdf mismatch {q} vs {p}");
            assert_eq!(map.radiance_nearest(d), l);
            assert!(l.is_finite() && l.min_element() >= 0.0);
            values.push(l / p);
        }
        estimate(values.into_iter())
    }

    fn assert_close(a: [f64; 3], b: [f64; 3], tolerance: f64, what: &str) {
        eprintln!("{what}: {a:.4?} vs {b:.4?}");
        for c in 0..3 {
            let rel = (a[c] - b[c]).abs() / b[c].abs().max(1e-12);
            assert!(
                rel < tolerance,
                "{what}: channel {c}: {} vs {} (rel {rel})",
                a[c],
                b[c]
            );
        }
    }

    #[test]
    fn sample_matches_pdf_random_map() {
        let map = random_map(96, 48, 3);
        let is = importance_estimate(&map, 100_000, 5);
        let exact = map.average() * (4.0 * PI) as f32;
        let exact = [exact.x, exact.y, exact.z].map(f64::from);
        assert_close(is.mean, exact, 0.02, "importance vs exact");
    }

    /// Integral of `radiance_nearest` over the sphere, estimated with
    /// `n` plain uniform directions; returns the estimate and its variance.
    fn plain_uniform_estimate(map: &EnvMap, n: usize, seed: u64) -> Estimate {
        let mut rng = Rng::new(seed);
        estimate((0..n).map(|_| {
            let d = uniform_sphere(f64::from(rng.f32()), f64::from(rng.f32()));
            map.radiance_nearest(d) * (4.0 * PI) as f32
        }))
    }

    fn exact_integral(map: &EnvMap) -> [f64; 3] {
        let e = map.average() * (4.0 * PI) as f32;
        [e.x, e.y, e.z].map(f64::from)
    }

    #[test]
    fn importance_sampling_matches_uniform_on_sunset() {
        let map = load_map("sunset");
        let is = importance_estimate(&map, 100_000, 31);
        // Stratified uniform reference (2M directions).
        let mut rng = Rng::new(32);
        let uniform_ref = estimate(
            stratified_sphere(1024, 2048, &mut rng)
                .map(|d| map.radiance_nearest(d) * (4.0 * PI) as f32),
        );
        assert_close(
            is.mean,
            uniform_ref.mean,
            0.02,
            "sunset: importance vs uniform",
        );
        assert_close(
            is.mean,
            exact_integral(&map),
            0.01,
            "sunset: importance vs exact",
        );
        let plain = plain_uniform_estimate(&map, 100_000, 33);
        eprintln!(
            "sunset: per-sample variance importance {:.4e}, uniform {:.4e}",
            is.variance, plain.variance
        );
        assert!(is.variance < plain.variance);
    }

    #[test]
    fn importance_sampling_is_unbiased_and_beats_uniform_on_city() {
        // City's sun: 5 texels carry 22% of the power. A uniform estimate is
        // too noisy for a 2% comparison even with millions of stratified
        // directions (seen: +-4% at 2M), so the reference is the exact
        // texel sum; sunset covers the comparison with a uniform estimate.
        let map = load_map("city");
        assert!(max_component(&map) > 10_000.0);
        let is = importance_estimate(&map, 100_000, 21);
        assert_close(
            is.mean,
            exact_integral(&map),
            0.01,
            "city: importance vs exact",
        );
        let plain = plain_uniform_estimate(&map, 100_000, 23);
        eprintln!(
            "city: per-sample variance importance {:.4e}, uniform {:.4e} (ratio {:.3e})",
            is.variance,
            plain.variance,
            plain.variance / is.variance
        );
        assert!(is.variance < plain.variance);
    }

    #[test]
    fn pdf_sums_to_one_over_texels_exactly() {
        for map in [random_map(128, 64, 7), load_map("studio"), load_map("city")] {
            let (w, h) = (map.width(), map.height());
            let mut sum = 0.0f64;
            for j in 0..h {
                let d_omega = texel_solid_angle(j, w, h);
                for i in 0..w {
                    let d = map.texel_direction(i, j, 0.5, 0.5);
                    sum += f64::from(map.pdf(d)) * d_omega;
                }
            }
            assert!((sum - 1.0).abs() < 1e-5, "sum {sum}");
        }
    }

    #[test]
    fn single_texel_map_samples_only_that_texel() {
        for &(i, j) in &[(5, 0), (0, 31), (63, 15), (31, 16)] {
            let map = single_texel_map(64, 32, i, j, 33.0);
            let mut rng = Rng::new(9);
            for _ in 0..2000 {
                let Some((d, l, p)) = map.sample([rng.f32(), rng.f32()]) else {
                    panic!("single-texel map must sample");
                };
                assert_eq!(l, Vec3::new(100.0, 50.0, 25.0), "texel ({i},{j}) dir {d}");
                assert!(p > 0.0 && (map.pdf(d) - p).abs() <= 1e-3 * p);
            }
            // E[L / p] is exact: the texel's radiance times its solid angle.
            let Some((_, l, p)) = map.sample([0.5, 0.5]) else {
                panic!("sample");
            };
            let expected = 100.0 * texel_solid_angle(j, 64, 32);
            assert!((f64::from(l.x / p) - expected).abs() < 1e-4 * expected);
        }
    }

    #[test]
    fn huge_dynamic_range_keeps_dim_texels_sampleable() {
        // A 1e20 "sun" next to texels ~1e-3: the dim texels keep a pdf > 0
        // (no f32 underflow) and the estimator stays finite.
        let (w, h) = (32, 16);
        let mut texels = vec![Vec3::splat(1e-3); w * h];
        texels[8 * w + 3] = Vec3::splat(1e20);
        let map = EnvMap::from_texels(w, h, texels, 1.0, 0.0);
        assert!(map.pdf(map.texel_direction(20, 2, 0.5, 0.5)) > 0.0);
        assert!(map.average().is_finite());
        let Some((_, l, p)) = map.sample([0.999, 0.999]) else {
            panic!("sample");
        };
        assert!((l / p).is_finite());
        // Texels below 1e-30 of the mean luminance are flushed to zero.
        let mut texels = vec![Vec3::splat(1e-38); w * h];
        texels[0] = Vec3::splat(1e30);
        let map = EnvMap::from_texels(w, h, texels, 1.0, 0.0);
        assert_eq!(
            map.radiance_nearest(map.texel_direction(20, 2, 0.5, 0.5)),
            Vec3::ZERO
        );
    }

    // Poles, seam, degenerate directions and inputs ---------------------------

    pub(super) fn awkward_directions() -> Vec<Vec3> {
        vec![
            Vec3::Y,
            -Vec3::Y,
            Vec3::new(0.0, 1.0, -0.0),
            Vec3::new(-0.0, -1.0, 0.0),
            Vec3::new(1e-30, 1.0, 0.0),
            Vec3::Z,
            Vec3::new(-0.0, 0.0, 1.0),
            Vec3::new(1e-7, 0.0, 1.0),
            Vec3::new(-1e-7, 0.3, 1.0),
            Vec3::new(-f32::MIN_POSITIVE, -0.5, 1.0),
            -Vec3::Z,
            Vec3::X,
            Vec3::ZERO,
            Vec3::new(-0.0, -0.0, -0.0),
            Vec3::NAN,
            Vec3::new(f32::NAN, 1.0, 0.0),
            Vec3::new(0.0, f32::INFINITY, 0.0),
            Vec3::new(f32::NEG_INFINITY, 0.0, 1.0),
            Vec3::new(1e-45, 0.0, 0.0),
            Vec3::new(1e-40, -1e-40, 1e-45),
            Vec3::new(3e38, 3e38, -3e38),
            Vec3::new(f32::MAX, f32::MAX, f32::MAX),
        ]
    }

    pub(super) fn check_finite(map: &EnvMap, what: &str) {
        for d in awkward_directions() {
            let (r, n, p) = (map.radiance(d), map.radiance_nearest(d), map.pdf(d));
            assert!(
                r.is_finite() && r.min_element() >= 0.0,
                "{what} radiance {d}: {r}"
            );
            assert!(
                n.is_finite() && n.min_element() >= 0.0,
                "{what} nearest {d}: {n}"
            );
            assert!(p.is_finite() && p >= 0.0, "{what} pdf {d}: {p}");
            if !d.is_finite() || d.abs().max_element() == 0.0 {
                assert_eq!((r, n, p), (Vec3::ZERO, Vec3::ZERO, 0.0), "{what} {d}");
            }
            if n.max_element() > 0.0 {
                assert!(p > 0.0, "{what}: radiance {n} with pdf 0 at {d}");
            }
        }
        let awkward_u = [
            [0.0, 0.0],
            [1.0, 1.0],
            [ONE_BELOW as f32, 0.0],
            [1.0 - f32::EPSILON, 1.0 - f32::EPSILON],
            [f32::NAN, 0.5],
            [f32::INFINITY, f32::NEG_INFINITY],
            [-1.0, 2.0],
            [1e-30, 0.999_999_9],
        ];
        for u in awkward_u {
            if let Some((d, l, p)) = map.sample(u) {
                assert!(
                    d.is_finite() && (d.length() - 1.0).abs() < 1e-5,
                    "{what} {u:?}: {d}"
                );
                assert!(l.is_finite() && p.is_finite() && p > 0.0, "{what} {u:?}");
                assert!((map.pdf(d) - p).abs() <= 1e-3 * p, "{what} {u:?}");
            }
        }
    }

    #[test]
    fn poles_seam_and_degenerate_directions_are_finite() {
        check_finite(&random_map(64, 32, 17), "random");
        let mut rotated = random_map(64, 32, 18);
        rotated = EnvMap::from_texels(64, 32, std::mem::take(&mut rotated.texels), 3.0, 123.4);
        check_finite(&rotated, "rotated");
        // Only the pole rows are bright: sampling lands at the poles.
        let mut texels = vec![Vec3::ZERO; 64 * 32];
        texels[..64].iter_mut().for_each(|t| *t = Vec3::ONE);
        texels[31 * 64..]
            .iter_mut()
            .for_each(|t| *t = Vec3::splat(5.0));
        let poles = EnvMap::from_texels(64, 32, texels, 1.0, 0.0);
        check_finite(&poles, "poles");
        let mut rng = Rng::new(4);
        for _ in 0..5000 {
            let Some((d, l, _)) = poles.sample([rng.f32(), rng.f32()]) else {
                panic!("pole map must sample");
            };
            assert!(l.max_element() > 0.0 && d.y.abs() > 0.99);
        }
        check_finite(&EnvMap::from_texels(1, 1, vec![Vec3::ONE], 1.0, 0.0), "1x1");
        check_finite(
            &EnvMap::from_texels(1, 2, vec![Vec3::ONE, Vec3::ZERO], 1.0, 45.0),
            "1x2",
        );
        check_finite(&load_map("city"), "city");
    }

    #[test]
    fn black_empty_and_invalid_maps_are_harmless() {
        let black = EnvMap::from_texels(8, 4, vec![Vec3::ZERO; 32], 1.0, 0.0);
        assert!(black.sample([0.5, 0.5]).is_none());
        check_finite(&black, "black");
        let neg = EnvMap::from_texels(8, 4, vec![Vec3::splat(-1.0); 32], 1.0, 0.0);
        assert!(neg.sample([0.5, 0.5]).is_none());
        let mismatched = EnvMap::from_texels(8, 4, vec![Vec3::ONE; 31], 1.0, 0.0);
        assert_eq!((mismatched.width(), mismatched.height()), (0, 0));
        check_finite(&mismatched, "mismatched");
        let empty = EnvMap::from_texels(0, 4, Vec::new(), 1.0, 0.0);
        check_finite(&empty, "empty");
        let overflow = EnvMap::from_texels(usize::MAX, 3, Vec::new(), 1.0, 0.0);
        check_finite(&overflow, "overflow");
        let bad_params = EnvMap::from_texels(8, 4, vec![Vec3::ONE; 32], f32::NAN, f32::INFINITY);
        assert!(bad_params.sample([0.5, 0.5]).is_none());
        check_finite(&bad_params, "nan intensity");
        let mut texels = vec![Vec3::ONE; 32];
        texels[0] = Vec3::new(f32::NAN, 1.0, 1.0);
        texels[1] = Vec3::new(1.0, f32::INFINITY, 1.0);
        let counted = EnvMap::from_texels(8, 4, texels, f32::MAX, 0.0);
        assert_eq!(counted.non_finite_texels(), 2);
        assert!(counted.average().is_finite());
        check_finite(&counted, "max intensity");
    }
}
