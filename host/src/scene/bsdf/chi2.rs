//! Provides the chi-square goodness-of-fit harness of the BSDF tests (test-only),
//! as Mitsuba's `python/mitsuba/chi2.py` and pbrt-v3's `src/tests/bsdfs.cpp`:
//! draw `n` directions from a sampler, histogram them over a `(theta, phi)`
//! grid of the whole sphere, integrate the claimed pdf over every cell with
//! composite Simpson quadrature, pool the cells of expected count below 5
//! (Mitsuba's `math::chi2`), and compare with Pearson's statistic; the
//! p-value is tested against a significance Šidák-corrected for the number
//! of tests run.

use glam::Vec3;
use std::f64::consts::PI;

/// The grid of a chi-square test: `theta_bins x phi_bins` cells uniform in `theta`
/// in `[0, pi]` and `phi` in `[0, 2 pi)`, each integrated with `sub x sub` Simpson
/// intervals at first (`sub` even; refined adaptively); `theta_bins` even, so that the
/// horizon, where the one-sided lobes' pdf jumps, is a cell edge.
#[derive(Debug, Clone, Copy)]
pub(super) struct Grid {
    pub theta_bins: usize,
    pub phi_bins: usize,
    pub sub: usize,
}

/// The default: 10 x 20 big cells (the horizon is a cell edge), Simpson from 8 x 8
/// intervals per cell, refined where needed.
pub(super) const DEFAULT_GRID: Grid = Grid {
    theta_bins: 10,
    phi_bins: 20,
    sub: 8,
};

/// The outcome of one test.
#[derive(Debug, Clone)]
pub(super) struct Outcome {
    /// Pearson's statistic after pooling.
    pub chi2: f64,
    /// Degrees of freedom (pooled cells minus one).
    pub dof: usize,
    /// `P(X >= chi2)` for `X ~ chi²(dof)`.
    pub p_value: f64,
    /// Samples that fell in cells where the pdf integrates to 0.
    pub impossible: f64,
    /// The integral of the pdf over the sphere.
    pub pdf_integral: f64,
    /// The fraction of the `n` attempts that gave a direction.
    pub sampled_fraction: f64,
}

impl Outcome {
    /// True when the null hypothesis (the samples follow the pdf) is accepted at the
    /// Šidák-corrected level for `significance` over `test_count` tests, as Mitsuba.
    pub fn accepted(&self, significance: f64, test_count: usize) -> bool {
        let level = sidak(significance, test_count);
        self.dof >= 1 && self.impossible == 0.0 && self.p_value.is_finite() && self.p_value >= level
    }
}

/// The per-test significance that keeps the family-wise level `alpha` over `tests`
/// independent tests.
pub(super) fn sidak(alpha: f64, tests: usize) -> f64 {
    1.0 - (1.0 - alpha).powf(1.0 / tests.max(1) as f64)
}

/// The cell of direction `w`, `None` if `w` is not finite.
fn cell(grid: &Grid, w: Vec3) -> Option<usize> {
    if !w.is_finite() {
        return None;
    }
    let w = w.as_dvec3().normalize();
    let theta = w.z.clamp(-1.0, 1.0).acos();
    let phi = w.y.atan2(w.x).rem_euclid(2.0 * PI);
    let i = ((theta / PI * grid.theta_bins as f64) as usize).min(grid.theta_bins - 1);
    let j = ((phi / (2.0 * PI) * grid.phi_bins as f64) as usize).min(grid.phi_bins - 1);
    Some(i * grid.phi_bins + j)
}

/// Counts of `n` draws of `sample` per cell and the number of draws that gave a direction.
pub(super) fn histogram(
    grid: &Grid,
    n: usize,
    mut sample: impl FnMut() -> Option<Vec3>,
) -> (Vec<f64>, usize) {
    let mut bins = vec![0.0; grid.theta_bins * grid.phi_bins];
    let mut hits = 0;
    for _ in 0..n {
        if let Some(k) = sample().and_then(|w| cell(grid, w)) {
            bins[k] += 1.0;
            hits += 1;
        }
    }
    (bins, hits)
}

/// The integral of `pdf` (solid-angle density) over every cell: composite Simpson in
/// `(theta, phi)` with the Jacobian `sin theta`, starting from `sub x sub` intervals and
/// doubling them (up to 256) until two estimates of the expected count of `n` samples
/// agree to a twentieth of its standard deviation, so narrow lobes (alpha 0.05 at grazing
/// angles) are resolved where they are and nowhere else.
pub(super) fn integrate(grid: &Grid, n: usize, pdf: impl Fn(Vec3) -> f64) -> Vec<f64> {
    let n = n as f64;
    let dt = PI / grid.theta_bins as f64;
    let dp = 2.0 * PI / grid.phi_bins as f64;
    let mut out = vec![0.0; grid.theta_bins * grid.phi_bins];
    for i in 0..grid.theta_bins {
        for j in 0..grid.phi_bins {
            let cell = |sub: usize| simpson(&pdf, i as f64 * dt, dt, j as f64 * dp, dp, sub);
            let mut sub = grid.sub.max(2) & !1;
            let mut coarse = cell(sub);
            loop {
                let fine = cell(2 * sub);
                sub *= 2;
                let tolerance = 0.05 * (fine * n).max(1.0).sqrt() / n;
                if (fine - coarse).abs() <= tolerance || sub >= 256 {
                    out[i * grid.phi_bins + j] = fine;
                    break;
                }
                coarse = fine;
            }
        }
    }
    out
}

/// Composite Simpson of `pdf * sin theta` over `[t0, t0 + dt] x [p0, p0 + dp]`, `sub`
/// (even) intervals per side.
fn simpson(pdf: &impl Fn(Vec3) -> f64, t0: f64, dt: f64, p0: f64, dp: f64, sub: usize) -> f64 {
    let weight = |k: usize| {
        if k == 0 || k == sub {
            1.0
        } else if k % 2 == 1 {
            4.0
        } else {
            2.0
        }
    };
    let (ht, hp) = (dt / sub as f64, dp / sub as f64);
    let mut sum = 0.0;
    for a in 0..=sub {
        let theta = t0 + a as f64 * ht;
        let (st, ct) = theta.sin_cos();
        for b in 0..=sub {
            let phi = p0 + b as f64 * hp;
            let (sp, cp) = phi.sin_cos();
            let w = Vec3::new((st * cp) as f32, (st * sp) as f32, ct as f32);
            let p = pdf(w);
            if p.is_finite() && p > 0.0 {
                sum += weight(a) * weight(b) * p * st;
            }
        }
    }
    sum * ht * hp / 9.0
}

/// Pearson's statistic of `observed` against `expected` counts with Mitsuba's pooling
/// (cells sorted by expected count; those below `pool` merged until the merged count
/// exceeds it): `(chi2, dof)`.
pub(super) fn pearson(observed: &[f64], expected: &[f64], pool: f64) -> (f64, usize) {
    let mut order: Vec<usize> = (0..expected.len()).collect();
    order.sort_by(|&a, &b| expected[a].total_cmp(&expected[b]));
    let (mut chi2, mut cells) = (0.0, 0usize);
    let (mut pooled_obs, mut pooled_exp) = (0.0, 0.0);
    for &k in &order {
        let (o, e) = (observed[k], expected[k]);
        if e == 0.0 && o == 0.0 {
            continue;
        }
        if e < pool {
            pooled_obs += o;
            pooled_exp += e;
            if pooled_exp > pool {
                chi2 += (pooled_obs - pooled_exp) * (pooled_obs - pooled_exp) / pooled_exp;
                pooled_obs = 0.0;
                pooled_exp = 0.0;
                cells += 1;
            }
        } else {
            chi2 += (o - e) * (o - e) / e;
            cells += 1;
        }
    }
    (chi2, cells.saturating_sub(1))
}

/// Runs one test: `n` draws of `sample` against `pdf` over `grid`.
pub(super) fn run(
    grid: &Grid,
    n: usize,
    sample: impl FnMut() -> Option<Vec3>,
    pdf: impl Fn(Vec3) -> f64,
) -> Outcome {
    let (observed, hits) = histogram(grid, n, sample);
    let integrals = integrate(grid, n, pdf);
    let expected: Vec<f64> = integrals.iter().map(|p| p * n as f64).collect();
    let impossible = observed
        .iter()
        .zip(&expected)
        .filter(|(_, &e)| e == 0.0)
        .map(|(o, _)| *o)
        .sum();
    let (chi2, dof) = pearson(&observed, &expected, 5.0);
    Outcome {
        chi2,
        dof,
        p_value: chi2_survival(chi2, dof),
        impossible,
        pdf_integral: integrals.iter().sum(),
        sampled_fraction: hits as f64 / n as f64,
    }
}

/// `P(X >= x)` for `X ~ chi²(dof)`: the regularised upper incomplete gamma `Q(dof/2, x/2)`.
pub(super) fn chi2_survival(x: f64, dof: usize) -> f64 {
    if dof == 0 || !x.is_finite() {
        return if x.is_finite() { 1.0 } else { 0.0 };
    }
    gamma_q(dof as f64 / 2.0, x / 2.0)
}

/// `ln Gamma(x)` (Lanczos, g = 7, 9 terms; relative error ~1e-15).
fn ln_gamma(x: f64) -> f64 {
    const C: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    let x = x - 1.0;
    let mut a = C[0];
    let t = x + 7.5;
    for (i, c) in C.iter().enumerate().skip(1) {
        a += c / (x + i as f64);
    }
    0.5 * (2.0 * PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// The regularised upper incomplete gamma function (series below `a + 1`, Lentz's
/// continued fraction above; Numerical Recipes' `gammq`).
fn gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let gln = ln_gamma(a);
    if x < a + 1.0 {
        let (mut sum, mut del, mut ap) = (1.0 / a, 1.0 / a, a);
        for _ in 0..10_000 {
            ap += 1.0;
            del *= x / ap;
            sum += del;
            if del.abs() < sum.abs() * 1e-15 {
                break;
            }
        }
        (1.0 - sum * (-x + a * x.ln() - gln).exp()).clamp(0.0, 1.0)
    } else {
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let del = d * c;
            h *= del;
            if (del - 1.0).abs() < 1e-15 {
                break;
            }
        }
        ((-x + a * x.ln() - gln).exp() * h).clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::Rng;
    use tessera_sdk::warp;

    /// The survival function matches tabulated chi-square quantiles to 1e-4:
    /// `P(chi²(1) >= 3.841459) = 0.05`, `P(chi²(10) >= 23.209251) = 0.01`,
    /// `P(chi²(100) >= 124.342113) = 0.05`, `P(chi²(2) >= x) = exp(-x/2)`.
    #[test]
    fn chi2_survival_matches_tables() {
        for (x, dof, p) in [
            (3.841_459, 1, 0.05),
            (23.209_251, 10, 0.01),
            (124.342_113, 100, 0.05),
            (1.0, 2, (-0.5f64).exp()),
            (0.0, 5, 1.0),
        ] {
            let q = chi2_survival(x, dof);
            assert!((q - p).abs() < 1e-4, "chi2({dof}) >= {x}: {q} vs {p}");
        }
        assert!((sidak(0.01, 1) - 0.01).abs() < 1e-15);
        assert!(sidak(0.01, 100) < 0.01 / 99.0);
    }

    /// The harness accepts a correct sampler (cosine hemisphere against its pdf) and
    /// rejects a wrong one (cosine samples against the uniform-hemisphere pdf), at the
    /// plain 1 % level.
    #[test]
    fn harness_accepts_right_and_rejects_wrong_pdf() {
        let mut rng = Rng::new(3);
        let right = run(
            &DEFAULT_GRID,
            100_000,
            || Some(warp::square_to_cosine_hemisphere(rng.u2())),
            |w| f64::from(w.z.max(0.0)) / PI,
        );
        assert!(right.accepted(0.01, 1), "{right:?}");
        assert!((right.pdf_integral - 1.0).abs() < 1e-4, "{right:?}");
        let mut rng = Rng::new(3);
        let wrong = run(
            &DEFAULT_GRID,
            100_000,
            || Some(warp::square_to_cosine_hemisphere(rng.u2())),
            |w| if w.z > 0.0 { 0.5 / PI } else { 0.0 },
        );
        assert!(!wrong.accepted(0.01, 1), "{wrong:?}");
        assert!(wrong.chi2 > 10.0 * right.chi2, "{right:?} {wrong:?}");
    }
}
