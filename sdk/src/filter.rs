//! Provides filter importance sampling (pbrt-v4's `FilterSampler`, done analytically): the pixel
//! jitter `u` in `[0, 1)` becomes an offset from the pixel centre distributed as the pixel
//! filter ([`PixelFilterInfo`]), so that every sample has weight 1 and the running mean of a
//! pixel converges to Mitsuba's filtered image (the filter-weighted average of the radiance
//! around the pixel centre, `src/render/imageblock.cpp`).
//!
//! The filters are separable, so each axis is warped on its own by the inverse of the 1D
//! filter's cumulative distribution: the box exactly as before (`u - 0.5`), the tent in closed
//! form, the gaussian by a safeguarded Newton iteration on its closed-form (erf) CDF. Inverse-CDF
//! warps are monotonic, so stratified jitter (Sobol) stays stratified.

use crate::abi::{PixelFilterInfo, FILTER_BOX, FILTER_GAUSSIAN, FILTER_TENT};

impl PixelFilterInfo {
    /// The box filter (radius 0.5): uniform jitter inside the pixel.
    pub const BOX: PixelFilterInfo = PixelFilterInfo {
        kind: FILTER_BOX,
        radius: 0.5,
        stddev: 0.0,
    };

    /// The tent filter of radius `radius` (pixels, > 0).
    pub fn tent(radius: f32) -> PixelFilterInfo {
        PixelFilterInfo {
            kind: FILTER_TENT,
            radius,
            stddev: 0.0,
        }
    }

    /// Mitsuba's gaussian of standard deviation `stddev` (pixels, > 0), cut off at `4 stddev`.
    pub fn gaussian(stddev: f32) -> PixelFilterInfo {
        PixelFilterInfo {
            kind: FILTER_GAUSSIAN,
            radius: 4.0 * stddev,
            stddev,
        }
    }

    /// The 1D filter's value at offset `x` (pixels) from the pixel centre, unnormalised as
    /// Mitsuba's `eval` (the box: 1 on `[-0.5, 0.5)`; the tent: `1 - |x| / radius`; the
    /// gaussian: `exp(-x^2 / 2s^2) - exp(-r^2 / 2s^2)`), 0 outside the support. An unknown
    /// kind evaluates as the box.
    pub fn eval(&self, x: f32) -> f32 {
        match self.kind {
            FILTER_TENT => (1.0 - (x / self.radius).abs()).max(0.0),
            FILTER_GAUSSIAN => {
                if x.abs() >= self.radius {
                    return 0.0;
                }
                let k = -0.5 / (self.stddev * self.stddev);
                ((k * x * x).exp() - (k * self.radius * self.radius).exp()).max(0.0)
            }
            _ => {
                if (-0.5..0.5).contains(&x) {
                    1.0
                } else {
                    0.0
                }
            }
        }
    }

    /// The offset from the pixel centre (pixels) for the uniform number `u` in `[0, 1)`,
    /// distributed with density `eval(x) / integral(eval)`: the inverse of the filter's
    /// cumulative distribution at `u`. The box gives `u - 0.5`; an unknown kind warps as the box.
    pub fn sample_offset(&self, u: f32) -> f32 {
        match self.kind {
            FILTER_TENT => tent_offset(u, self.radius),
            FILTER_GAUSSIAN => gaussian_offset(u, self.stddev, self.radius),
            _ => u - 0.5,
        }
    }
}

/// Inverse CDF of the tent `max(0, 1 - |x| / r)` on `[-r, r]`.
fn tent_offset(u: f32, r: f32) -> f32 {
    if u < 0.5 {
        r * ((2.0 * u).sqrt() - 1.0)
    } else {
        r * (1.0 - (2.0 - 2.0 * u).max(0.0).sqrt())
    }
}

/// Inverse CDF of `exp(-x^2 / 2s^2) - exp(-r^2 / 2s^2)` on `[-r, r]`, in f64: Newton steps on
/// the closed-form CDF, kept inside a shrinking bracket (bisection when a step leaves it).
fn gaussian_offset(u: f32, stddev: f32, radius: f32) -> f32 {
    let (s, r, u) = (f64::from(stddev), f64::from(radius), f64::from(u));
    let a = std::f64::consts::FRAC_1_SQRT_2 / s;
    let scale = s * (std::f64::consts::PI / 2.0).sqrt();
    let c = (-0.5 * (r / s) * (r / s)).exp();
    // Unnormalised CDF from -r: scale * (erf(a x) + erf(a r)) - c (x + r).
    let erf_r = erf(a * r);
    let cdf = |x: f64| scale * (erf(a * x) + erf_r) - c * (x + r);
    let pdf = |x: f64| (-0.5 * (x / s) * (x / s)).exp() - c;
    let target = u * cdf(r);
    let (mut lo, mut hi) = (-r, r);
    let mut x = 0.0;
    for _ in 0..40 {
        let f = cdf(x) - target;
        if f.abs() <= 1e-12 * scale {
            break;
        }
        if f < 0.0 {
            lo = x;
        } else {
            hi = x;
        }
        let d = pdf(x);
        let mut next = if d > 0.0 { x - f / d } else { f64::NAN };
        if !(next > lo && next < hi) {
            next = 0.5 * (lo + hi);
        }
        if (next - x).abs() <= 1e-9 * r {
            x = next;
            break;
        }
        x = next;
    }
    x as f32
}

/// The error function, to about 1e-15 relative error for the arguments used here (|x| <= 3
/// for Mitsuba's gaussian, 4 stddev / sqrt(2) stddev = 2.83): its Maclaurin series below 2.5,
/// the continued fraction of erfc above.
fn erf(x: f64) -> f64 {
    let ax = x.abs();
    let v = if ax < 2.5 {
        // erf x = 2/sqrt(pi) * sum (-1)^n x^(2n+1) / (n! (2n+1))
        let x2 = ax * ax;
        let mut term = ax;
        let mut sum = ax;
        let mut n = 0.0;
        loop {
            n += 1.0;
            term *= -x2 / n;
            let t = term / (2.0 * n + 1.0);
            sum += t;
            if t.abs() <= 1e-17 * sum.abs() || n >= 120.0 {
                break;
            }
        }
        sum * std::f64::consts::FRAC_2_SQRT_PI
    } else {
        // erfc x = exp(-x^2)/sqrt(pi) * 1/(x + 1/2/(x + 1/(x + 3/2/(x + ...)))), evaluated
        // from the tail (60 levels converge far beyond f64 for x >= 2.5).
        let mut f = ax;
        for k in (1..60).rev() {
            f = ax + (k as f64 * 0.5) / f;
        }
        1.0 - (-ax * ax).exp() / (std::f64::consts::PI.sqrt() * f)
    };
    v.copysign(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Chi-square statistic of `n` warped samples (independent hashed uniforms) in `bins` equal bins over `[-r, r]` against the filter's integral over each bin.
    fn chi_square(f: PixelFilterInfo, bins: usize, n: u32) -> f64 {
        let r = f64::from(f.radius);
        let mut counts = vec![0u32; bins];
        for i in 0..n {
            let u = crate::sampler::sample_1d(7, i, 0, 0);
            let x = f64::from(f.sample_offset(u));
            assert!(x.abs() <= r, "offset {x} outside the support {r}");
            let b = (((x + r) / (2.0 * r)) * bins as f64) as usize;
            counts[b.min(bins - 1)] += 1;
        }
        // Expected mass per bin by midpoint quadrature of eval (fine steps).
        let steps = 2000;
        let mut mass = vec![0.0f64; bins];
        for k in 0..steps * bins {
            let x = -r + (k as f64 + 0.5) * (2.0 * r) / (steps * bins) as f64;
            mass[k / steps] += f64::from(f.eval(x as f32));
        }
        let total: f64 = mass.iter().sum();
        counts
            .iter()
            .zip(&mass)
            .map(|(&c, &m)| {
                let e = m / total * f64::from(n);
                (f64::from(c) - e).powi(2) / e
            })
            .sum()
    }

    #[test]
    fn filter_warps_have_the_filters_histogram() {
        // 8 bins: 7 degrees of freedom; the 99.9% quantile of chi-square(7) is 24.3.
        for f in [
            PixelFilterInfo::BOX,
            PixelFilterInfo::tent(1.0),
            PixelFilterInfo::tent(1.7),
            PixelFilterInfo::gaussian(0.5),
            PixelFilterInfo::gaussian(0.3),
        ] {
            let chi2 = chi_square(f, 8, 200_000);
            assert!(chi2 < 24.3, "{f:?}: chi-square {chi2} over 8 bins");
        }
    }

    #[test]
    fn box_warp_is_the_old_uniform_jitter_bit_for_bit() {
        for i in 0..1000 {
            let u = crate::sampler::sample_1d(1, i, 0, 0);
            assert_eq!(
                PixelFilterInfo::BOX.sample_offset(u).to_bits(),
                (u - 0.5).to_bits()
            );
        }
    }

    #[test]
    fn warps_are_monotonic_and_symmetric() {
        for f in [PixelFilterInfo::tent(1.0), PixelFilterInfo::gaussian(0.5)] {
            let mut last = f32::NEG_INFINITY;
            for i in 0..=1000 {
                let u = i as f32 / 1001.0;
                let x = f.sample_offset(u);
                assert!(x >= last, "{f:?} not monotonic at u={u}");
                last = x;
                let mirrored = f.sample_offset(1.0 - u);
                assert!(
                    (x + mirrored).abs() < 1e-5,
                    "{f:?} asymmetric at u={u}: {x} {mirrored}"
                );
            }
            assert!(f.sample_offset(0.5).abs() < 1e-6);
        }
    }

    #[test]
    fn erf_matches_known_values() {
        // erf(0.5), erf(1), erf(2), erf(3) to 15 digits (Abramowitz-Stegun table 7.1).
        for (x, v) in [
            (0.5, 0.520_499_877_813_047),
            (1.0, 0.842_700_792_949_715),
            (2.0, 0.995_322_265_018_953),
            (3.0, 0.999_977_909_503_001),
        ] {
            assert!((erf(x) - v).abs() < 1e-13, "erf({x}) = {}", erf(x));
            assert!((erf(-x) + v).abs() < 1e-13);
        }
    }

    fn frame(camera: crate::abi::CameraInfo, frame: u32) -> crate::abi::FrameInfo {
        crate::abi::FrameInfo {
            frame,
            epoch: 0,
            seed: 42,
            width: 32,
            height: 32,
            tiles_x: 1,
            tiles_y: 1,
            light_count: 0,
            light: crate::abi::HEADLIGHT,
            camera,
        }
    }

    #[test]
    fn sample_mean_of_a_step_edge_is_the_analytically_filtered_edge() {
        // An orthographic camera whose ray origin is the pixel-plane point itself, looking at
        // a step edge: radiance 1 where x >= 10.3, else 0. Pixel x's expected value is the
        // filter's mass beyond the edge seen from its centre, 1 - F(10.3 - (x + 0.5)).
        let edge = 10.3f32;
        for filter in [
            PixelFilterInfo::BOX,
            PixelFilterInfo::tent(1.5),
            PixelFilterInfo::gaussian(0.5),
        ] {
            let camera = crate::abi::CameraInfo {
                step_x: crate::abi::Vec3f {
                    x: 1.0,
                    y: 0.0,
                    z: 0.0,
                },
                step_y: crate::abi::Vec3f {
                    x: 0.0,
                    y: 1.0,
                    z: 0.0,
                },
                projection: crate::abi::PROJECTION_ORTHOGRAPHIC,
                direction: crate::abi::Vec3f {
                    x: 0.0,
                    y: 0.0,
                    z: -1.0,
                },
                filter,
                ..Default::default()
            };
            let n = 4096;
            for x in 6..16u32 {
                let hits = (0..n)
                    .filter(|&f| frame(camera, f).jittered_primary_ray(x, 3).0.x >= edge)
                    .count();
                let mean = hits as f64 / f64::from(n);
                // F by midpoint quadrature of eval over [-r, r].
                let r = f64::from(filter.radius);
                let steps = 20_000;
                let (mut below, mut total) = (0.0, 0.0);
                for k in 0..steps {
                    let t = -r + (f64::from(k) + 0.5) * 2.0 * r / f64::from(steps);
                    let w = f64::from(filter.eval(t as f32));
                    total += w;
                    if f64::from(x) + 0.5 + t >= f64::from(edge) {
                        below += w;
                    }
                }
                let expected = below / total;
                // Binomial standard deviation <= 0.5 / sqrt(4096) = 0.0078: 4 sigma.
                assert!(
                    (mean - expected).abs() < 0.032,
                    "{filter:?} pixel {x}: sample mean {mean}, filtered edge {expected}"
                );
            }
        }
    }

    #[test]
    fn pinhole_box_rays_are_bit_identical_to_the_sdk_0_1_formula() {
        // sdk 0.1: origin = position, direction = top_left + (x + jx) step_x + (y + jy) step_y
        // - position, with the independent jitter dimensions.
        let camera = crate::abi::CameraInfo {
            position: crate::abi::Vec3f {
                x: 0.3,
                y: 1.9,
                z: 6.0,
            },
            top_left: crate::abi::Vec3f {
                x: -0.7,
                y: 2.4,
                z: 5.1,
            },
            step_x: crate::abi::Vec3f {
                x: 0.0061,
                y: 0.0,
                z: -0.0002,
            },
            step_y: crate::abi::Vec3f {
                x: 0.0001,
                y: -0.0059,
                z: 0.0013,
            },
            ..Default::default()
        };
        for f in 0..4 {
            let info = frame(camera, f);
            for y in 0..32 {
                for x in 0..32 {
                    use crate::sampler::{DIM_JITTER_X, DIM_JITTER_Y};
                    let pixel = y * info.width + x;
                    let jx = crate::sampler::sample_1d(info.seed, pixel, f, DIM_JITTER_X);
                    let jy = crate::sampler::sample_1d(info.seed, pixel, f, DIM_JITTER_Y);
                    let p = glam::Vec3::from(camera.position);
                    let raster = glam::Vec3::from(camera.top_left)
                        + (x as f32 + jx) * glam::Vec3::from(camera.step_x)
                        + (y as f32 + jy) * glam::Vec3::from(camera.step_y);
                    let (o, d) = info.jittered_primary_ray(x, y);
                    let bits = |v: glam::Vec3| v.to_array().map(f32::to_bits);
                    assert_eq!(
                        (bits(o), bits(d)),
                        (bits(p), bits(raster - p)),
                        "pixel {x},{y}"
                    );
                }
            }
        }
    }
}
