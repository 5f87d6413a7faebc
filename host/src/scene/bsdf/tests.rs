//! Provides the tests every lobe must pass through the [`Bsdf`] dispatch
//! (finite output at extremes, energy, pdf consistency, histograms,
//! reciprocity) and the material tables and helpers the lobe tests share.

use super::sanitize::{is_unit, ONE_MINUS_EPSILON};
use super::*;
use crate::scene::presets::preset;
use crate::test_rng::Rng;
use std::f32::consts::PI;
use std::f64::consts::PI as PI64;
use tessera_sdk::warp::orthonormal_basis;
use tessera_sdk::warp::square_to_uniform_sphere as uniform_sphere;

/// Unit direction from polar angle theta and azimuth phi, in degrees.
pub(super) fn dir(theta_deg: f32, phi_deg: f32) -> Vec3 {
    let (st, ct) = theta_deg.to_radians().sin_cos();
    let (sp, cp) = phi_deg.to_radians().sin_cos();
    Vec3::new(st * cp, st * sp, ct)
}

pub(super) fn rel_close(a: f32, b: f32, tol: f32) -> bool {
    (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-30)
}

pub(super) fn vec_rel_close(a: Vec3, b: Vec3, tol: f32) -> bool {
    rel_close(a.x, b.x, tol) && rel_close(a.y, b.y, tol) && rel_close(a.z, b.z, tol)
}

pub(super) fn finite_non_negative(v: Vec3) -> bool {
    v.is_finite() && v.min_element() >= 0.0
}

pub(super) fn conductor(exponent: f32) -> Bsdf {
    // k large: F ~ 1 at every angle, a near-perfect white conductor.
    Bsdf::Conductor {
        specular: Vec3::ONE,
        eta: Vec3::ONE,
        k: Vec3::splat(1e3),
        exponent,
    }
}

pub(super) fn oren_nayar_deg(sigma_deg: f32) -> Bsdf {
    Bsdf::OrenNayar {
        albedo: Vec3::ONE,
        sigma: sigma_deg.to_radians(),
    }
}

pub(super) fn gold() -> Bsdf {
    preset("gold").expect("gold preset")
}

/// Every variant with extreme and degenerate parameters.
pub(super) fn extreme_materials() -> Vec<Bsdf> {
    let mut m = vec![
        Bsdf::Lambert {
            albedo: Vec3::splat(0.8),
        },
        Bsdf::Lambert { albedo: Vec3::ZERO },
        Bsdf::Lambert {
            albedo: Vec3::new(f32::NAN, f32::INFINITY, -1.0),
        },
        Bsdf::OrenNayar {
            albedo: Vec3::ZERO,
            sigma: 0.5,
        },
        Bsdf::OrenNayar {
            albedo: Vec3::ONE,
            sigma: f32::NAN,
        },
        Bsdf::Mirror {
            reflectance: Vec3::ONE,
        },
        Bsdf::Mirror {
            reflectance: Vec3::ZERO,
        },
        Bsdf::Phong {
            kd: Vec3::ONE,
            ks: Vec3::ONE,
            shininess: 64.0,
            transparency: 0.0,
        },
        Bsdf::Phong {
            kd: Vec3::splat(0.5),
            ks: Vec3::splat(0.5),
            shininess: f32::NAN,
            transparency: f32::NAN,
        },
        Bsdf::Phong {
            kd: Vec3::ZERO,
            ks: Vec3::ZERO,
            shininess: 10.0,
            transparency: 0.5,
        },
        Bsdf::Phong {
            kd: Vec3::splat(0.5),
            ks: Vec3::splat(0.5),
            shininess: f32::INFINITY,
            transparency: 2.0,
        },
        Bsdf::Conductor {
            specular: Vec3::splat(0.8),
            eta: Vec3::splat(1.5),
            k: Vec3::ZERO,
            exponent: 100.0,
        },
        Bsdf::Conductor {
            specular: Vec3::ONE,
            eta: Vec3::ONE,
            k: Vec3::ZERO,
            exponent: 20.0,
        },
        Bsdf::Conductor {
            specular: Vec3::ONE,
            eta: Vec3::new(0.0, f32::NAN, f32::INFINITY),
            k: Vec3::new(0.0, f32::INFINITY, -1.0),
            exponent: 0.0,
        },
        Bsdf::Conductor {
            specular: Vec3::ONE,
            eta: Vec3::splat(0.2),
            k: Vec3::ZERO,
            exponent: f32::INFINITY,
        },
    ];
    for name in ["phong", "gold", "oren-nayar", "glass", "mirror", "lambert"] {
        m.push(preset(name).expect("preset"));
    }
    for n in [0.0, 1.0, 10_000.0] {
        for t in [0.0, 0.5, 1.0] {
            m.push(Bsdf::phong(Vec3::splat(0.5), Vec3::splat(0.5), n, t));
        }
    }
    for sigma in [0.0, 90.0] {
        m.push(oren_nayar_deg(sigma));
    }
    for eta in [
        1.0,
        1.0001,
        0.9999,
        0.7,
        1.4,
        1e-6,
        1e6,
        0.0,
        -1.0,
        f32::NAN,
    ] {
        m.push(Bsdf::Dielectric { eta });
    }
    for e in [0.0, 1.0, 500.0, 10_000.0, 1e9] {
        m.push(conductor(e));
        m.push(Bsdf::Conductor {
            specular: Vec3::splat(0.8),
            eta: Vec3::new(0.16, 0.4, 1.6),
            k: Vec3::ZERO,
            exponent: e,
        });
    }
    m
}

/// Directions covering normal, grazing, below-horizon, TIR and invalid cases.
pub(super) fn extreme_directions() -> Vec<Vec3> {
    let critical = (1.0_f32 / 1.4).asin().to_degrees();
    let mut d = vec![
        Vec3::Z,
        -Vec3::Z,
        Vec3::new(1.0, 0.0, 1e-8),
        Vec3::new(-1.0, 0.0, 1e-8),
        Vec3::new(0.0, 1.0, 1e-8),
        Vec3::new(1.0, 0.0, -1e-8),
        Vec3::new(1.0, 0.0, 1e-20),
        Vec3::new(-1.0, 0.0, 1e-20),
        Vec3::X,
        -Vec3::Y,
        Vec3::new(f32::NAN, 0.0, 1.0),
        Vec3::new(0.0, 0.0, f32::INFINITY),
        Vec3::ZERO,
        Vec3::new(2.0, 0.0, 0.0),
        Vec3::new(0.0, 0.0, 0.5),
        Vec3::new(0.0, 0.0, 1.0005),
    ];
    for (theta, phi) in [
        (1e-3, 0.0),
        (30.0, 0.0),
        (30.0, 180.0),
        (60.0, 45.0),
        (89.99, 90.0),
        (90.0 - 1e-4, 0.0),
        (120.0, 10.0),
        (150.0, 200.0),
        (180.0 - critical - 0.01, 0.0),
        (180.0 - critical + 0.01, 0.0),
        (179.0, 0.0),
    ] {
        d.push(dir(theta, phi));
    }
    d
}

pub(super) fn check_sample(b: &Bsdf, wo: Vec3, s: &BsdfSample) {
    let ctx = || format!("{b:?} wo={wo:?} s={s:?}");
    assert!(finite_non_negative(s.weight), "{}", ctx());
    assert!(s.weight.max_element() > 0.0, "{}", ctx());
    assert!(s.pdf.is_finite() && s.pdf > 0.0, "{}", ctx());
    assert!(is_unit(s.wi), "{}", ctx());
    assert!((s.wi.length() - 1.0).abs() < 1e-5, "{}", ctx());
    if s.delta {
        assert!(s.pdf <= 1.0, "{}", ctx());
        assert_eq!(b.eval(wo, s.wi), Vec3::ZERO, "{}", ctx());
        assert_eq!(b.pdf(wo, s.wi), 0.0, "{}", ctx());
    } else {
        assert!(s.wi.z > 0.0 && wo.z > 0.0, "{}", ctx());
    }
}

/// Test 1: finite and non-negative at every extreme, for every variant.
#[test]
fn every_variant_is_finite_and_non_negative_at_extremes() {
    let us = [
        [0.0, 0.0],
        [1.0, 1.0],
        [0.5, 0.5],
        [ONE_MINUS_EPSILON, 0.0],
        [1e-7, 0.999],
        [f32::NAN, 0.3],
        [0.3, f32::INFINITY],
        [-1.0, 2.0],
    ];
    let ucs = [0.0, 0.5, 0.9999, 1.0, f32::NAN, -1.0];
    let dirs = extreme_directions();
    let mut rng = Rng::new(1);
    let mut extra = Vec::new();
    for _ in 0..16 {
        extra.push(rng.u2());
    }
    for b in extreme_materials() {
        assert!(finite_non_negative(b.albedo()), "{b:?}");
        for &wo in &dirs {
            for &wi in &dirs {
                let f = b.eval(wo, wi);
                let p = b.pdf(wo, wi);
                assert!(finite_non_negative(f), "{b:?} {wo:?} {wi:?} f={f:?}");
                assert!(p.is_finite() && p >= 0.0, "{b:?} {wo:?} {wi:?} p={p}");
            }
            for u in us.iter().chain(extra.iter()) {
                for &uc in &ucs {
                    if let Some(s) = b.sample(wo, *u, uc) {
                        assert!(is_unit(wo), "{b:?} sampled from invalid wo {wo:?}");
                        check_sample(&b, wo, &s);
                    }
                }
            }
        }
    }
}

/// Non-normalised or NaN directions give zero / None for every variant.
#[test]
fn invalid_directions_give_zero_or_none() {
    let bad = [
        Vec3::ZERO,
        Vec3::new(0.0, 0.0, 2.0),
        Vec3::new(0.3, 0.3, 0.3),
        Vec3::new(f32::NAN, f32::NAN, f32::NAN),
        Vec3::new(0.0, 0.0, f32::NEG_INFINITY),
    ];
    for b in extreme_materials() {
        for &w in &bad {
            assert_eq!(b.eval(w, Vec3::Z), Vec3::ZERO);
            assert_eq!(b.eval(Vec3::Z, w), Vec3::ZERO);
            assert_eq!(b.pdf(w, Vec3::Z), 0.0);
            assert_eq!(b.pdf(Vec3::Z, w), 0.0);
            assert!(b.sample(w, [0.3, 0.6], 0.2).is_none());
        }
        // Below the horizon opaque lobes are zero.
        assert_eq!(b.eval(dir(30.0, 0.0), dir(120.0, 0.0)), Vec3::ZERO);
        assert_eq!(b.pdf(dir(120.0, 0.0), dir(30.0, 0.0)), 0.0);
    }
    for b in [preset("lambert"), preset("gold"), preset("mirror")]
        .into_iter()
        .flatten()
    {
        assert!(b.sample(dir(100.0, 0.0), [0.3, 0.6], 0.2).is_none());
        assert!(b.sample(Vec3::X, [0.3, 0.6], 0.2).is_none());
    }
}

/// Materials for the energy tests with unit albedo / reflectance.
pub(super) fn unit_materials() -> Vec<Bsdf> {
    let mut m = vec![Bsdf::Lambert { albedo: Vec3::ONE }];
    for sigma in [0.0, 30.0, 80.0, 90.0] {
        m.push(oren_nayar_deg(sigma));
    }
    for n in [1.0, 10.0, 64.0, 1000.0] {
        m.push(Bsdf::phong(Vec3::splat(0.5), Vec3::splat(0.5), n, 0.0));
    }
    m.push(Bsdf::phong(Vec3::ZERO, Vec3::ONE, 64.0, 0.0));
    m.push(Bsdf::phong(Vec3::ONE, Vec3::ZERO, 64.0, 0.0));
    m.push(Bsdf::phong(Vec3::splat(0.5), Vec3::splat(0.5), 10.0, 0.5));
    m.push(preset("phong").expect("phong"));
    for e in [1.0, 10.0, 500.0, 10_000.0] {
        m.push(conductor(e));
    }
    m
}

/// Mean and standard error of the sampled throughput, per channel
/// (delta transmission included: it is energy too).
pub(super) fn directional_albedo(
    b: &Bsdf,
    wo: Vec3,
    n: usize,
    rng: &mut Rng,
) -> ([f64; 3], [f64; 3]) {
    let mut sum = [0.0f64; 3];
    let mut sum2 = [0.0f64; 3];
    for _ in 0..n {
        if let Some(s) = b.sample(wo, rng.u2(), rng.f32()) {
            for c in 0..3 {
                let w = f64::from(s.weight[c]);
                sum[c] += w;
                sum2[c] += w * w;
            }
        }
    }
    let nf = n as f64;
    let mut mean = [0.0; 3];
    let mut err = [0.0; 3];
    for c in 0..3 {
        mean[c] = sum[c] / nf;
        err[c] = ((sum2[c] / nf - mean[c] * mean[c]).max(0.0) / nf).sqrt();
    }
    (mean, err)
}

/// Test 2: white furnace, the directional albedo never exceeds 1.
#[test]
fn white_furnace_directional_albedo_at_most_one() {
    let mut rng = Rng::new(2);
    for b in unit_materials() {
        for theta in [0.0, 30.0, 60.0, 80.0, 89.0, 89.9] {
            let wo = dir(theta, 20.0);
            let (mean, err) = directional_albedo(&b, wo, 10_000, &mut rng);
            for c in 0..3 {
                assert!(
                    mean[c] <= 1.0 + 3.0 * err[c] + 1e-5,
                    "{b:?} theta={theta} albedo={} err={}",
                    mean[c],
                    err[c]
                );
            }
        }
    }
}

/// Test 2: Lambert with albedo 1 reflects everything (within 1%), and a
/// Phong lobe with kd+ks = 1 does too at normal incidence.
#[test]
fn lambert_and_normal_incidence_phong_conserve_energy_exactly() {
    let mut rng = Rng::new(3);
    let lambert = Bsdf::Lambert { albedo: Vec3::ONE };
    for theta in [0.0, 45.0, 85.0] {
        let (mean, _) = directional_albedo(&lambert, dir(theta, 0.0), 20_000, &mut rng);
        assert!((mean[0] - 1.0).abs() < 0.01, "lambert {theta}: {}", mean[0]);
    }
    for n in [1.0, 64.0] {
        let b = Bsdf::phong(Vec3::splat(0.5), Vec3::splat(0.5), n, 0.0);
        let (mean, err) = directional_albedo(&b, Vec3::Z, 20_000, &mut rng);
        assert!(
            (mean[0] - 1.0).abs() <= 3.0 * err[0] + 1e-4,
            "phong n={n}: {} +- {}",
            mean[0],
            err[0]
        );
    }
}

pub(super) const COS_BINS: usize = 8;
pub(super) const PHI_BINS: usize = 12;

pub(super) fn bin_of(w: Vec3) -> Option<usize> {
    if w.z <= 0.0 {
        return None;
    }
    let ci = ((w.z * COS_BINS as f32) as usize).min(COS_BINS - 1);
    let phi = w.y.atan2(w.x).rem_euclid(2.0 * PI);
    let pi = ((phi / (2.0 * PI) * PHI_BINS as f32) as usize).min(PHI_BINS - 1);
    Some(ci * PHI_BINS + pi)
}

/// Integrals of pdf, of cos(theta_i)*pdf and of pdf per bin over the
/// sphere, by jittered-stratified uniform sphere sampling. The strata's
/// pole is perpendicular to the mirror direction of `wo`, so narrow
/// lobes fall on the finely resolved equator.
pub(super) struct PdfIntegrals {
    total: f64,
    cos_moment: f64,
    bins: Vec<f64>,
}

pub(super) fn integrate_pdf(
    b: &Bsdf,
    wo: Vec3,
    nz: usize,
    nphi: usize,
    rng: &mut Rng,
) -> PdfIntegrals {
    let peak = reflect_z(wo);
    let (pole, e1) = orthonormal_basis(peak);
    let cell = 4.0 * PI64 / (nz * nphi) as f64;
    let mut out = PdfIntegrals {
        total: 0.0,
        cos_moment: 0.0,
        bins: vec![0.0; COS_BINS * PHI_BINS],
    };
    for i in 0..nz {
        for j in 0..nphi {
            let z = 1.0 - 2.0 * (i as f32 + rng.f32()) / nz as f32;
            let r = (1.0 - z * z).max(0.0).sqrt();
            let phi = 2.0 * PI * (j as f32 + rng.f32()) / nphi as f32;
            let (s, c) = phi.sin_cos();
            let w = e1 * (r * c) + peak * (r * s) + pole * z;
            let p = f64::from(b.pdf(wo, w)) * cell;
            if p > 0.0 {
                out.total += p;
                out.cos_moment += p * f64::from(w.z);
                if let Some(k) = bin_of(w) {
                    out.bins[k] += p;
                }
            }
        }
    }
    out
}

/// Counts of non-delta samples, their cos(theta_i) sum and histogram.
pub(super) struct SampleStats {
    n: usize,
    non_delta: usize,
    cos_sum: f64,
    bins: Vec<f64>,
}

pub(super) fn sample_stats(b: &Bsdf, wo: Vec3, n: usize, rng: &mut Rng) -> SampleStats {
    let mut out = SampleStats {
        n,
        non_delta: 0,
        cos_sum: 0.0,
        bins: vec![0.0; COS_BINS * PHI_BINS],
    };
    for _ in 0..n {
        let Some(s) = b.sample(wo, rng.u2(), rng.f32()) else {
            continue;
        };
        if s.delta {
            continue;
        }
        out.non_delta += 1;
        out.cos_sum += f64::from(s.wi.z);
        if let Some(k) = bin_of(s.wi) {
            out.bins[k] += 1.0;
        }
    }
    out
}

/// Quadrature resolution: finer for the narrow exponent-500 gold lobe.
pub(super) fn strata(b: &Bsdf) -> (usize, usize) {
    match *b {
        Bsdf::Conductor { exponent, .. } if exponent > 100.0 => (192, 384),
        _ => (96, 192),
    }
}

/// (material, wo theta, expected integral of pdf when the sampler
/// essentially never rejects — 1, or 1-t for transparent Phong).
pub(super) fn consistency_cases() -> Vec<(Bsdf, f32, Option<f64>)> {
    let mut cases = Vec::new();
    for theta in [0.0, 30.0, 60.0, 85.0] {
        cases.push((preset("lambert").expect("lambert"), theta, Some(1.0)));
        cases.push((oren_nayar_deg(80.0), theta, Some(1.0)));
        cases.push((oren_nayar_deg(30.0), theta, Some(1.0)));
        let near_normal = theta <= 30.0;
        let full = |t: f64| if near_normal { Some(1.0 - t) } else { None };
        cases.push((preset("phong").expect("phong"), theta, full(0.0)));
        cases.push((
            Bsdf::phong(Vec3::splat(0.3), Vec3::splat(0.6), 10.0, 0.0),
            theta,
            full(0.0),
        ));
        cases.push((
            Bsdf::phong(Vec3::splat(0.3), Vec3::splat(0.6), 10.0, 0.5),
            theta,
            full(0.5),
        ));
        cases.push((
            Bsdf::phong(Vec3::ZERO, Vec3::ONE, 1.0, 0.0),
            theta,
            (theta == 0.0).then_some(1.0),
        ));
        if theta < 85.0 {
            // At 85° the squeezed gold lobe needs ~1M strata; (b) covers it.
            cases.push((gold(), theta, full(0.0)));
        }
        cases.push((conductor(10.0), theta, (theta == 0.0).then_some(1.0)));
        cases.push((conductor(1.0), theta, None));
    }
    cases
}

/// Test 3a: the pdf integrates to the probability that `sample` returns
/// a non-delta direction, and to 1 (1-t) where nothing is rejected.
#[test]
fn pdf_integrates_to_sampling_probability() {
    let mut rng = Rng::new(5);
    for (b, theta, full) in consistency_cases() {
        let wo = dir(theta, 30.0);
        let (nz, nphi) = strata(&b);
        let integral = integrate_pdf(&b, wo, nz, nphi, &mut rng).total;
        let stats = sample_stats(&b, wo, 10_000, &mut rng);
        let accepted = stats.non_delta as f64 / stats.n as f64;
        assert!(
            (integral - accepted).abs() < 0.03,
            "{b:?} theta={theta}: integral {integral} vs accepted {accepted}"
        );
        if let Some(expected) = full {
            assert!(
                (integral - expected).abs() < 0.03 * expected,
                "{b:?} theta={theta}: integral {integral} vs {expected}"
            );
        }
    }
}

/// Test 3b: sample weights and pdfs agree with `eval` and `pdf`.
#[test]
fn sample_weight_and_pdf_match_eval_and_pdf() {
    let mut rng = Rng::new(6);
    let mut materials: Vec<Bsdf> = consistency_cases().into_iter().map(|c| c.0).collect();
    materials.push(conductor(10_000.0));
    materials.push(Bsdf::phong(
        Vec3::splat(0.1),
        Vec3::splat(0.9),
        10_000.0,
        0.2,
    ));
    for b in materials {
        for theta in [0.0, 30.0, 60.0, 85.0, 89.9] {
            let wo = dir(theta, 70.0);
            for _ in 0..500 {
                let Some(s) = b.sample(wo, rng.u2(), rng.f32()) else {
                    continue;
                };
                check_sample(&b, wo, &s);
                if s.delta {
                    continue;
                }
                let f = b.eval(wo, s.wi);
                let expected = f * s.wi.z.abs() / s.pdf;
                assert!(
                    vec_rel_close(s.weight, expected, 1e-3),
                    "{b:?} {s:?} expected weight {expected:?}"
                );
                assert!(
                    rel_close(b.pdf(wo, s.wi), s.pdf, 1e-3),
                    "{b:?} {s:?} pdf {}",
                    b.pdf(wo, s.wi)
                );
            }
        }
    }
}

/// Test 4: reciprocity of the non-delta materials.
#[test]
fn reciprocity() {
    let materials = [
        preset("lambert").expect("lambert"),
        preset("phong").expect("phong"),
        Bsdf::phong(Vec3::splat(0.2), Vec3::splat(0.7), 1000.0, 0.3),
        preset("oren-nayar").expect("oren-nayar"),
        oren_nayar_deg(90.0),
        gold(),
        conductor(10.0),
    ];
    let mut rng = Rng::new(7);
    for b in &materials {
        for _ in 0..2000 {
            let upper = |w: Vec3| Vec3::new(w.x, w.y, w.z.abs());
            let wo = upper(uniform_sphere(rng.u2()));
            let wi = upper(uniform_sphere(rng.u2()));
            let a = b.eval(wo, wi);
            let c = b.eval(wi, wo);
            assert!(
                vec_rel_close(a, c, 1e-4),
                "{b:?} {wo:?} {wi:?}: {a:?} vs {c:?}"
            );
        }
    }
}
/// Test 7: sample histograms over (cos theta, phi) agree with the pdf
/// integrated per bin (chi-square), and so does the mean cos(theta_i).
#[test]
fn sample_histogram_matches_pdf() {
    let materials = [
        Bsdf::phong(Vec3::splat(0.3), Vec3::splat(0.6), 10.0, 0.0),
        Bsdf::phong(Vec3::ZERO, Vec3::ONE, 10.0, 0.25),
        Bsdf::Conductor {
            specular: Vec3::splat(0.8),
            eta: Vec3::new(0.16, 0.4, 1.6),
            k: Vec3::new(4.4, 2.5, 1.9),
            exponent: 10.0,
        },
        preset("oren-nayar").expect("oren-nayar"),
    ];
    let mut rng = Rng::new(9);
    for b in &materials {
        for theta in [0.0, 45.0, 75.0] {
            let wo = dir(theta, 0.0);
            let q = integrate_pdf(b, wo, 96, 192, &mut rng);
            let s = sample_stats(b, wo, 20_000, &mut rng);
            let n = s.n as f64;
            // Mean cos(theta_i) of samples vs pdf-weighted mean.
            let mean_sampled = s.cos_sum / s.non_delta as f64;
            let mean_pdf = q.cos_moment / q.total;
            assert!(
                (mean_sampled - mean_pdf).abs() < 0.02 * mean_pdf,
                "{b:?} theta={theta}: mean cos {mean_sampled} vs {mean_pdf}"
            );
            // Chi-square over bins (small bins pooled), plus the
            // "rejected or delta" category.
            let mut chi2 = 0.0;
            let mut dof = 0usize;
            let (mut pooled_obs, mut pooled_exp) = (0.0, 0.0);
            for (obs, p) in s.bins.iter().zip(q.bins.iter()) {
                let exp = n * p;
                if exp < 20.0 {
                    pooled_obs += obs;
                    pooled_exp += exp;
                } else {
                    chi2 += (obs - exp).powi(2) / exp;
                    dof += 1;
                }
            }
            pooled_obs += n - s.bins.iter().sum::<f64>();
            pooled_exp += n - n * q.bins.iter().sum::<f64>();
            if pooled_exp >= 20.0 {
                chi2 += (pooled_obs - pooled_exp).powi(2) / pooled_exp;
                dof += 1;
            }
            let dof = dof.saturating_sub(1).max(1) as f64;
            let limit = dof + 6.0 * (2.0 * dof).sqrt();
            assert!(
                chi2 < limit,
                "{b:?} theta={theta}: chi2 {chi2} dof {dof} limit {limit}"
            );
        }
    }
}
