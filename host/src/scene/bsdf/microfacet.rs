//! Provides the microfacet distribution of the rough BSDFs: Mitsuba 3's
//! `MicrofacetDistribution` (`include/mitsuba/render/microfacet.h`) with its
//! formulas — Beckmann and GGX (Trowbridge–Reitz), isotropic or anisotropic
//! (`alpha_u` along the tangent `+X`, `alpha_v` along the bitangent `+Y`),
//! Smith's separable shadowing-masking, sampling of all normals `D(m) cos(m)`
//! or of the visible normals `D_wi(m)` (Heitz 2018, "Sampling the GGX
//! Distribution of Visible Normals"; for Beckmann the numerical inversion of
//! Jakob's Mitsuba), and Mitsuba's quadratures of a rough interface's
//! reflectance and transmittance (used by `roughplastic`).
//!
//! Directions are in the local frame of the module documentation of
//! [`super`]; `m` is a microfacet normal (`m.z > 0`).

use glam::{Vec2, Vec3};
use std::f32::consts::PI;
use tessera_sdk::warp;

/// The smallest roughness used: Mitsuba clamps `alpha` to `1e-4` so that the
/// distribution stays a function (use the smooth BSDF for a mirror).
pub const MIN_ALPHA: f32 = 1e-4;
/// The largest roughness used (a finite bound keeps every term finite).
pub const MAX_ALPHA: f32 = 1e4;

/// The shape of the microfacet normal distribution.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MicrofacetType {
    /// Beckmann: Gaussian slopes, `D = exp(-tan²θ/α²) / (π α² cos⁴θ)`
    /// (Mitsuba's default).
    Beckmann,
    /// GGX / Trowbridge–Reitz: `D = 1 / (π α² cos⁴θ (1 + tan²θ/α²)²)`, with
    /// longer tails.
    Ggx,
}

impl MicrofacetType {
    /// Parses Mitsuba's `distribution` value (`"beckmann"` or `"ggx"`, any case).
    pub fn parse(name: &str) -> Option<MicrofacetType> {
        match name.to_ascii_lowercase().as_str() {
            "beckmann" => Some(MicrofacetType::Beckmann),
            "ggx" => Some(MicrofacetType::Ggx),
            _ => None,
        }
    }
}

/// A microfacet distribution (Mitsuba's `MicrofacetDistribution`).
///
/// Build it with [`MicrofacetDistribution::new`], which clamps the
/// roughnesses to `[MIN_ALPHA, MAX_ALPHA]` (NaN as `MIN_ALPHA`) as Mitsuba's
/// `configure()`; the fields are public for reading and for tests, and every
/// method sanitises them again, so a hand-built value is safe too.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MicrofacetDistribution {
    /// Beckmann or GGX.
    pub kind: MicrofacetType,
    /// Roughness (RMS slope for Beckmann) along the tangent `+X`.
    pub alpha_u: f32,
    /// Roughness along the bitangent `+Y`.
    pub alpha_v: f32,
    /// Sample the visible normals (Heitz 2018) rather than `D(m) cos(m)`.
    pub sample_visible: bool,
}

/// Roughness in `[MIN_ALPHA, MAX_ALPHA]`, NaN as `MIN_ALPHA`.
fn alpha_param(a: f32) -> f32 {
    if a.is_nan() {
        MIN_ALPHA
    } else {
        a.clamp(MIN_ALPHA, MAX_ALPHA)
    }
}

impl MicrofacetDistribution {
    /// A distribution with roughnesses clamped to `[MIN_ALPHA, MAX_ALPHA]`.
    pub fn new(
        kind: MicrofacetType,
        alpha_u: f32,
        alpha_v: f32,
        sample_visible: bool,
    ) -> MicrofacetDistribution {
        MicrofacetDistribution {
            kind,
            alpha_u: alpha_param(alpha_u),
            alpha_v: alpha_param(alpha_v),
            sample_visible,
        }
    }

    /// True when `alpha_u == alpha_v`.
    pub fn is_isotropic(&self) -> bool {
        self.alpha_u == self.alpha_v
    }

    /// The roughnesses, sanitised.
    fn alphas(&self) -> (f32, f32) {
        (alpha_param(self.alpha_u), alpha_param(self.alpha_v))
    }

    /// Both roughnesses multiplied by `s` (Walter's widening trick), clamped again.
    pub fn scaled(&self, s: f32) -> MicrofacetDistribution {
        let (au, av) = self.alphas();
        MicrofacetDistribution::new(self.kind, au * s, av * s, self.sample_visible)
    }

    /// The normal distribution `D(m)` (per unit projected area: `∫ D(m) cos θ_m dm = 1`);
    /// 0 where `D(m) cos θ_m <= 1e-20`, as Mitsuba.
    pub fn eval(&self, m: Vec3) -> f32 {
        let (au, av) = self.alphas();
        let cos_theta = m.z;
        let cos_theta_2 = cos_theta * cos_theta;
        let result = match self.kind {
            MicrofacetType::Beckmann => {
                let e = ((m.x / au).powi(2) + (m.y / av).powi(2)) / cos_theta_2;
                (-e).exp() / (PI * au * av * cos_theta_2 * cos_theta_2)
            }
            MicrofacetType::Ggx => {
                let s = (m.x / au).powi(2) + (m.y / av).powi(2) + m.z * m.z;
                1.0 / (PI * au * av * s * s)
            }
        };
        if result * cos_theta > 1e-20 && result.is_finite() {
            result
        } else {
            0.0
        }
    }

    /// The density of `m` as [`MicrofacetDistribution::sample`] draws it from `wi`
    /// (`D_wi(m) = G1(wi, m) |wi·m| D(m) / cos θ_wi` for visible normals, else `D(m) cos θ_m`).
    pub fn pdf(&self, wi: Vec3, m: Vec3) -> f32 {
        let d = self.eval(m);
        if self.sample_visible {
            d * self.smith_g1(wi, m) * wi.dot(m).abs() / wi.z
        } else {
            d * m.z
        }
    }

    /// A microfacet normal for `wi` (`wi.z > 0`) from two uniform numbers, and its pdf.
    pub fn sample(&self, wi: Vec3, u: [f32; 2]) -> (Vec3, f32) {
        let (au, av) = self.alphas();
        if !self.sample_visible {
            let (sin_phi, cos_phi, alpha_2) = if self.is_isotropic() {
                let (s, c) = (2.0 * PI * u[1]).sin_cos();
                (s, c, au * au)
            } else {
                let ratio = av / au;
                let tmp = ratio * (2.0 * PI * u[1]).tan();
                let cos_phi = (1.0 / (tmp * tmp + 1.0).sqrt()).copysign((u[1] - 0.5).abs() - 0.25);
                let sin_phi = cos_phi * tmp;
                let alpha_2 = 1.0 / ((cos_phi / au).powi(2) + (sin_phi / av).powi(2));
                (sin_phi, cos_phi, alpha_2)
            };
            let (cos_theta, pdf) = match self.kind {
                MicrofacetType::Beckmann => {
                    let cos_theta = 1.0 / (1.0 - alpha_2 * (1.0 - u[0]).ln()).sqrt();
                    let cos_theta_3 = (cos_theta * cos_theta * cos_theta).max(1e-20);
                    (cos_theta, (1.0 - u[0]) / (PI * au * av * cos_theta_3))
                }
                MicrofacetType::Ggx => {
                    let tan_theta_m_2 = alpha_2 * u[0] / (1.0 - u[0]);
                    let cos_theta = 1.0 / (1.0 + tan_theta_m_2).sqrt();
                    let temp = 1.0 + tan_theta_m_2 / alpha_2;
                    let cos_theta_3 = (cos_theta * cos_theta * cos_theta).max(1e-20);
                    (cos_theta, 1.0 / (PI * au * av * cos_theta_3 * temp * temp))
                }
            };
            let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
            let m = Vec3::new(cos_phi * sin_theta, sin_phi * sin_theta, cos_theta);
            return (m, pdf);
        }
        // Step 1: stretch wi.
        let wi_p = Vec3::new(au * wi.x, av * wi.y, wi.z).normalize_or_zero();
        let (sin_phi, cos_phi) = sincos_phi(wi_p);
        // Step 2: sample the slopes of the alpha = 1 distribution seen from wi_p.
        let slope = self.sample_visible_11(wi_p.z, u);
        // Step 3: rotate and unstretch.
        let slope = Vec2::new(
            (cos_phi * slope.x - sin_phi * slope.y) * au,
            (sin_phi * slope.x + cos_phi * slope.y) * av,
        );
        // Step 4: the normal and its pdf.
        let m = Vec3::new(-slope.x, -slope.y, 1.0).normalize_or_zero();
        let pdf = self.eval(m) * self.smith_g1(wi, m) * wi.dot(m).abs() / wi.z;
        (m, pdf)
    }

    /// Smith's separable shadowing-masking `G1(wi, m) G1(wo, m)`.
    pub fn g(&self, wi: Vec3, wo: Vec3, m: Vec3) -> f32 {
        self.smith_g1(wi, m) * self.smith_g1(wo, m)
    }

    /// Smith's masking of `m` seen from `v` (Beckmann: Walter's rational
    /// approximation, < 0.35 % error, as Mitsuba); 0 when `v` sees the back of `m`.
    pub fn smith_g1(&self, v: Vec3, m: Vec3) -> f32 {
        let (au, av) = self.alphas();
        let xy_alpha_2 = (au * v.x).powi(2) + (av * v.y).powi(2);
        let tan_theta_alpha_2 = xy_alpha_2 / (v.z * v.z);
        let mut result = match self.kind {
            MicrofacetType::Beckmann => {
                let a = 1.0 / tan_theta_alpha_2.sqrt();
                let a_sqr = a * a;
                if a >= 1.6 {
                    1.0
                } else {
                    (3.535 * a + 2.181 * a_sqr) / (1.0 + 2.276 * a + 2.577 * a_sqr)
                }
            }
            MicrofacetType::Ggx => 2.0 / (1.0 + (1.0 + tan_theta_alpha_2).sqrt()),
        };
        if xy_alpha_2 == 0.0 {
            result = 1.0;
        }
        let side = v.dot(m) * v.z;
        if side.is_nan() || side <= 0.0 || !result.is_finite() {
            result = 0.0;
        }
        result
    }

    /// Slopes of the visible normals of the `alpha = 1` distribution seen at
    /// `cos_theta_i` (Mitsuba's `sample_visible_11`).
    fn sample_visible_11(&self, cos_theta_i: f32, u: [f32; 2]) -> Vec2 {
        match self.kind {
            MicrofacetType::Beckmann => {
                let tan_theta_i = (1.0 - cos_theta_i * cos_theta_i).max(0.0).sqrt() / cos_theta_i;
                let cot_theta_i = 1.0 / tan_theta_i;
                // The search interval, parameterised in the erf() domain.
                let maxval = erf(cot_theta_i);
                let u = [u[0].clamp(1e-6, 1.0 - 1e-6), u[1].clamp(1e-6, 1.0 - 1e-6)];
                // The analytic solution for theta_i = pi/2 as the first guess.
                let mut x = maxval - (maxval + 1.0) * erf((-u[0].ln()).sqrt());
                let inv_sqrt_pi = 1.0 / PI.sqrt();
                let ux = u[0]
                    * (1.0
                        + maxval
                        + inv_sqrt_pi * tan_theta_i * (-cot_theta_i * cot_theta_i).exp());
                for _ in 0..3 {
                    let slope = erfinv(x);
                    let value = 1.0 + x + inv_sqrt_pi * tan_theta_i * (-slope * slope).exp() - ux;
                    let derivative = 1.0 - slope * tan_theta_i;
                    x -= value / derivative;
                }
                Vec2::new(erfinv(x), erfinv(2.0 * u[1] - 1.0))
            }
            MicrofacetType::Ggx => {
                let mut p = warp::square_to_concentric_disk(u);
                let s = 0.5 * (1.0 + cos_theta_i);
                let lo = (1.0 - p.x * p.x).max(0.0).sqrt();
                p.y = lo + (p.y - lo) * s;
                let (x, y) = (p.x, p.y);
                let z = (1.0 - p.length_squared()).max(0.0).sqrt();
                let sin_theta_i = (1.0 - cos_theta_i * cos_theta_i).max(0.0).sqrt();
                let norm = 1.0 / (sin_theta_i * y + cos_theta_i * z);
                Vec2::new(cos_theta_i * y - sin_theta_i * z, x) * norm
            }
        }
    }
}

/// `(sin φ, cos φ)` of `v`, `(0, 1)` near the pole (Mitsuba's `Frame3f::sincos_phi`).
fn sincos_phi(v: Vec3) -> (f32, f32) {
    let sin_theta_2 = v.x * v.x + v.y * v.y;
    if sin_theta_2.abs() <= 4.0 * f32::EPSILON {
        return (0.0, 1.0);
    }
    let inv = 1.0 / sin_theta_2.sqrt();
    ((v.y * inv).clamp(-1.0, 1.0), (v.x * inv).clamp(-1.0, 1.0))
}

/// The error function (Abramowitz & Stegun 7.1.26 in `f64`, absolute error < 1.5e-7).
pub(super) fn erf(x: f32) -> f32 {
    let x = f64::from(x);
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let poly = t
        * (0.254_829_592
            + t * (-0.284_496_736
                + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let y = 1.0 - poly * (-x * x).exp();
    (y.copysign(x)) as f32
}

/// The inverse error function on `(-1, 1)` (Giles 2010, single precision).
pub(super) fn erfinv(x: f32) -> f32 {
    let x = f64::from(x.clamp(-1.0 + 1e-7, 1.0 - 1e-7));
    let mut w = -((1.0 - x) * (1.0 + x)).ln();
    let p = if w < 5.0 {
        w -= 2.5;
        let mut p = 2.810_226_36e-08;
        for c in [
            3.432_739_39e-07,
            -3.523_387_7e-06,
            -4.391_506_54e-06,
            0.000_218_580_87,
            -0.001_253_725_03,
            -0.004_177_681_64,
            0.246_640_727,
            1.501_409_41,
        ] {
            p = c + p * w;
        }
        p
    } else {
        w = w.sqrt() - 3.0;
        let mut p = -0.000_200_214_257;
        for c in [
            0.000_100_950_558,
            0.001_349_343_22,
            -0.003_673_428_44,
            0.005_739_507_73,
            -0.007_622_461_3,
            0.009_438_870_47,
            1.001_674_06,
            2.832_976_82,
        ] {
            p = c + p * w;
        }
        p
    };
    (p * x) as f32
}

/// Gauss–Legendre nodes and weights on `[-1, 1]` (Newton on `P_n`, in `f64`).
fn gauss_legendre(n: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(n);
    for i in 0..n {
        // Tricomi's initial guess, then Newton.
        let mut x = (std::f64::consts::PI * (i as f64 + 0.75) / (n as f64 + 0.5)).cos();
        let mut dp = 1.0;
        for _ in 0..100 {
            let (mut p0, mut p1) = (1.0, x);
            for k in 2..=n {
                let p2 = ((2 * k - 1) as f64 * x * p1 - (k - 1) as f64 * p0) / k as f64;
                p0 = p1;
                p1 = p2;
            }
            dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
            let dx = p1 / dp;
            x -= dx;
            if dx.abs() < 1e-15 {
                break;
            }
        }
        out.push((x, 2.0 / ((1.0 - x * x) * dp * dp)));
    }
    out
}

/// Mitsuba's Fresnel of a dielectric interface `eta = eta_int / eta_ext` for a
/// signed cosine (negative: from inside): `(F, cos_theta_t signed, eta_ti)` with
/// `eta_ti = eta_i / eta_t` of the crossing; TIR gives `F = 1`.
pub(super) fn fresnel_signed(cos_theta_i: f32, eta: f32) -> (f32, f32, f32) {
    let outside = cos_theta_i >= 0.0;
    let eta_it = if outside { eta } else { 1.0 / eta };
    let eta_ti = 1.0 / eta_it;
    match super::dielectric::fresnel_dielectric(cos_theta_i.abs(), eta_it) {
        Some((f, cos_t)) => (f, if outside { -cos_t } else { cos_t }, eta_ti),
        None => (1.0, 0.0, eta_ti),
    }
}

/// `wi` reflected about `m`.
pub(super) fn reflect(wi: Vec3, m: Vec3) -> Vec3 {
    2.0 * wi.dot(m) * m - wi
}

/// `wi` refracted at `m` (Mitsuba's `refract(wi, m, cos_theta_t, eta_ti)`).
pub(super) fn refract(wi: Vec3, m: Vec3, cos_theta_t: f32, eta_ti: f32) -> Vec3 {
    m * (wi.dot(m) * eta_ti + cos_theta_t) - wi * eta_ti
}

/// Mitsuba's `eval_reflectance`: the albedo of a rough dielectric interface's
/// reflection (`F G1`, visible normals) for each `wi`, by Gauss–Legendre quadrature
/// over the sample square (32² nodes for `eta > 1`, else 128²).
pub(super) fn eval_reflectance(distr: &MicrofacetDistribution, wi: &[Vec3], eta: f32) -> Vec<f32> {
    interface_albedo(distr, wi, eta, false)
}

/// Mitsuba's `eval_transmittance`: as [`eval_reflectance`] for the transmission
/// `(1 - F) G1`.
pub(super) fn eval_transmittance(
    distr: &MicrofacetDistribution,
    wi: &[Vec3],
    eta: f32,
) -> Vec<f32> {
    interface_albedo(distr, wi, eta, true)
}

fn interface_albedo(
    distr: &MicrofacetDistribution,
    wi: &[Vec3],
    eta: f32,
    transmit: bool,
) -> Vec<f32> {
    let distr = MicrofacetDistribution {
        sample_visible: true,
        ..*distr
    };
    let res = if eta > 1.0 { 32 } else { 128 };
    let gl = gauss_legendre(res);
    wi.iter()
        .map(|&w| {
            let mut sum = 0.0f64;
            for &(ny, wy) in &gl {
                for &(nx, wx) in &gl {
                    let node = [(nx * 0.5 + 0.5) as f32, (ny * 0.5 + 0.5) as f32];
                    let (m, _) = distr.sample(w, node);
                    let (f, cos_t, eta_ti) = fresnel_signed(w.dot(m), eta);
                    let v = if transmit {
                        let wo = refract(w, m, cos_t, eta_ti);
                        if wo.z * w.z >= 0.0 {
                            0.0
                        } else {
                            distr.smith_g1(wo, m) * (1.0 - f)
                        }
                    } else {
                        let wo = reflect(w, m);
                        if wo.z <= 0.0 || w.z <= 0.0 {
                            0.0
                        } else {
                            distr.smith_g1(wo, m) * f
                        }
                    };
                    if v.is_finite() {
                        sum += f64::from(v) * wx * wy * 0.25;
                    }
                }
            }
            sum as f32
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::bsdf::tests::dir;

    /// Both distributions are normalised: `∫ D(m) cos θ_m dm = 1` within 1e-3, and the
    /// visible-normal density integrates to 1 (`∫ D_wi(m) dm`, the Smith identity) within
    /// 1e-2 (Beckmann's G1 is an approximation of 0.35 %).
    #[test]
    fn distributions_are_normalised() {
        let n = 400;
        for kind in [MicrofacetType::Beckmann, MicrofacetType::Ggx] {
            for (au, av) in [(0.1, 0.1), (0.5, 0.5), (0.2, 0.6), (1.0, 0.3)] {
                for visible in [false, true] {
                    let d = MicrofacetDistribution::new(kind, au, av, visible);
                    let wi = dir(50.0, 30.0);
                    let (mut proj, mut vis) = (0.0f64, 0.0f64);
                    // Midpoint rule in (cos^2-warped theta, phi) over the hemisphere.
                    for i in 0..n {
                        let t = (i as f64 + 0.5) / n as f64;
                        let theta = t * t * std::f64::consts::FRAC_PI_2;
                        let dtheta = 2.0 * t / n as f64 * std::f64::consts::FRAC_PI_2;
                        for j in 0..(2 * n) {
                            let phi =
                                (j as f64 + 0.5) / (2 * n) as f64 * 2.0 * std::f64::consts::PI;
                            let dphi = std::f64::consts::PI / n as f64;
                            let m = Vec3::new(
                                (theta.sin() * phi.cos()) as f32,
                                (theta.sin() * phi.sin()) as f32,
                                theta.cos() as f32,
                            );
                            let da = theta.sin() * dtheta * dphi;
                            proj += f64::from(d.eval(m) * m.z) * da;
                            vis += f64::from(d.pdf(wi, m)) * da;
                        }
                    }
                    let tol_vis = if visible { 1e-2 } else { 1e-3 };
                    assert!((proj - 1.0).abs() < 1e-3, "{kind:?} {au} {av}: {proj}");
                    assert!(
                        (vis - 1.0).abs() < tol_vis,
                        "{kind:?} {au} {av} {visible}: {vis}"
                    );
                }
            }
        }
    }

    /// erfinv inverts erf to 2e-6 absolute over (-0.9999, 0.9999).
    #[test]
    fn erfinv_inverts_erf() {
        for i in -999..=999 {
            let y = i as f32 / 1000.0 * 0.9999;
            let x = erfinv(y);
            assert!((erf(x) - y).abs() < 2e-6, "{y}: erf(erfinv) = {}", erf(x));
        }
    }

    /// Gauss–Legendre with 32 nodes integrates x^62 exactly (to 1e-12).
    #[test]
    fn gauss_legendre_is_exact_for_polynomials() {
        let gl = gauss_legendre(32);
        let sum: f64 = gl.iter().map(|&(x, w)| w * x.powi(62)).sum();
        assert!((sum - 2.0 / 63.0).abs() < 1e-12, "{sum}");
        let w: f64 = gl.iter().map(|&(_, w)| w).sum();
        assert!((w - 2.0).abs() < 1e-12);
    }

    /// The sampled normal's pdf is the pdf method's, to 1e-3 relative.
    #[test]
    fn sample_pdf_matches_pdf() {
        for kind in [MicrofacetType::Beckmann, MicrofacetType::Ggx] {
            for visible in [false, true] {
                let d = MicrofacetDistribution::new(kind, 0.3, 0.7, visible);
                let wi = dir(60.0, 100.0);
                for k in 0..100 {
                    let u = [(k % 10) as f32 / 10.0 + 0.05, (k / 10) as f32 / 10.0 + 0.05];
                    let (m, pdf) = d.sample(wi, u);
                    let p = d.pdf(wi, m);
                    assert!(
                        (pdf - p).abs() <= 1e-3 * p.max(pdf),
                        "{kind:?} {visible} {u:?}: {pdf} vs {p}"
                    );
                }
            }
        }
    }
}
