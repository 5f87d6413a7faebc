//! Provides the proof of the rough microfacet lobes (`rough`, `microfacet`): chi-square
//! goodness-of-fit of every sampler against its pdf over a grid of incident directions and
//! roughnesses (the harness `chi2`), weights against eval and pdf, the pdf's integral, white
//! furnaces, reciprocity, finiteness at extremes, and eval/pdf against Mitsuba 3.9.1.

use super::chi2::{self, Grid, DEFAULT_GRID};
use super::microfacet::{reflect, MicrofacetDistribution, MicrofacetType};
use super::sanitize::is_unit;
use super::tests::{dir, finite_non_negative};
use super::{Bsdf, RoughPlastic};
use crate::test_rng::Rng;
use glam::Vec3;

use MicrofacetType::{Beckmann, Ggx};

fn conductor(kind: MicrofacetType, au: f32, av: f32, visible: bool) -> Bsdf {
    Bsdf::RoughConductor {
        distribution: MicrofacetDistribution::new(kind, au, av, visible),
        eta: Vec3::ZERO,
        k: Vec3::ONE,
        specular_reflectance: Vec3::ONE,
    }
}

fn dielectric(kind: MicrofacetType, au: f32, av: f32, visible: bool, eta: f32) -> Bsdf {
    Bsdf::RoughDielectric {
        distribution: MicrofacetDistribution::new(kind, au, av, visible),
        eta,
        specular_reflectance: Vec3::ONE,
        specular_transmittance: Vec3::ONE,
    }
}

fn plastic(kind: MicrofacetType, alpha: f32, visible: bool) -> RoughPlastic {
    RoughPlastic::new(
        kind,
        alpha,
        visible,
        1.5,
        Vec3::splat(0.5),
        Vec3::ONE,
        false,
    )
}

/// The same plastic (tables depend only on kind, alpha and eta) with `sample_visible` set.
fn with_visible(p: &RoughPlastic, visible: bool) -> Bsdf {
    let mut p = p.clone();
    p.distribution.sample_visible = visible;
    Bsdf::RoughPlastic(Box::new(p))
}

/// Roughnesses of the chi-square grid: very smooth, medium, very rough, anisotropic both ways.
const ALPHAS: [(f32, f32); 5] = [
    (0.05, 0.05),
    (0.3, 0.3),
    (1.0, 1.0),
    (0.1, 0.5),
    (0.6, 0.15),
];

/// Every configuration of the chi-square suite: (label, bsdf, wo).
fn chi2_cases() -> Vec<(String, Bsdf, Vec3)> {
    let mut cases = Vec::new();
    let outside = [0.0, 35.0, 70.0, 87.0];
    for kind in [Beckmann, Ggx] {
        for (au, av) in ALPHAS {
            for visible in [true, false] {
                for theta in outside {
                    let wo = dir(theta, 40.0);
                    let label = format!("{kind:?} a=({au},{av}) visible={visible} theta={theta}");
                    cases.push((
                        format!("roughconductor {label}"),
                        conductor(kind, au, av, visible),
                        wo,
                    ));
                }
                // roughdielectric from both sides (inside: wo.z < 0; beyond the critical
                // angle of 41.8 degrees, total internal reflection).
                for theta in [10.0, 60.0, 85.0, 170.0, 140.0, 100.0] {
                    let wo = dir(theta, 40.0);
                    let label = format!("{kind:?} a=({au},{av}) visible={visible} theta={theta}");
                    cases.push((
                        format!("roughdielectric {label}"),
                        dielectric(kind, au, av, visible, 1.5),
                        wo,
                    ));
                }
            }
        }
        for alpha in [0.05, 0.3, 1.0] {
            let p = plastic(kind, alpha, true);
            for visible in [true, false] {
                for theta in [0.0, 50.0, 85.0] {
                    cases.push((
                        format!("roughplastic {kind:?} a={alpha} visible={visible} theta={theta}"),
                        with_visible(&p, visible),
                        dir(theta, 40.0),
                    ));
                }
            }
        }
    }
    cases
}

/// One chi-square test of `sampler`'s sample against `target`'s pdf (the same BSDF, unless
/// the harness itself is tested).
fn chi2_of(sampler: &Bsdf, target: &Bsdf, wo: Vec3, seed: u64, grid: &Grid) -> chi2::Outcome {
    let mut rng = Rng::new(seed);
    chi2::run(
        grid,
        100_000,
        || {
            sampler
                .sample(wo, rng.u2(), rng.f32())
                .filter(|s| !s.delta)
                .map(|s| s.wi)
        },
        |w| f64::from(target.pdf(wo, w)),
    )
}

/// Chi-square goodness of fit of every rough lobe's sampling against its own pdf: GGX and
/// Beckmann, alpha 0.05 to 1, isotropic and anisotropic, visible normals on and off,
/// roughdielectric from both sides; 10^5 samples in 10 x 20 cells each, Šidák-corrected 1 %
/// over all configurations. The cases run on two threads (about 300 cases).
#[test]
fn chi2_sampling_matches_pdf_for_every_rough_lobe() {
    let cases = chi2_cases();
    let count = cases.len();
    let failures: Vec<String> = std::thread::scope(|scope| {
        let (a, b) = cases.split_at(count / 2);
        let run = |part: &[(String, Bsdf, Vec3)], offset: usize| {
            part.iter()
                .enumerate()
                .filter_map(|(i, (label, bsdf, wo))| {
                    let o = chi2_of(bsdf, bsdf, *wo, 1000 + (offset + i) as u64, &DEFAULT_GRID);
                    (!o.accepted(0.01, count)).then(|| format!("{label}: {o:?}"))
                })
                .collect::<Vec<_>>()
        };
        let h = scope.spawn(move || run(b, count / 2));
        let mut f = run(a, 0);
        f.extend(h.join().expect("chi2 thread"));
        f
    });
    assert!(
        failures.is_empty(),
        "{} of {count} rejected:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

/// The harness can fail: GGX sampling tested against the Beckmann pdf (alpha 0.3), visible
/// normals against the all-normals pdf, and a dielectric of eta 1.5 against eta 1.33 are
/// rejected at the plain 1 % level, while each sampler against its own pdf is accepted
/// (1 % Šidák-corrected over the six tests here).
#[test]
fn chi2_rejects_a_wrong_pdf() {
    let wo = dir(50.0, 40.0);
    for (label, sampler, target) in [
        (
            "ggx sampling, beckmann pdf",
            conductor(Ggx, 0.3, 0.3, true),
            conductor(Beckmann, 0.3, 0.3, true),
        ),
        (
            "visible sampling, all-normals pdf",
            conductor(Ggx, 0.5, 0.5, true),
            conductor(Ggx, 0.5, 0.5, false),
        ),
        (
            "eta 1.5 sampling, eta 1.33 pdf",
            dielectric(Beckmann, 0.3, 0.3, true, 1.5),
            dielectric(Beckmann, 0.3, 0.3, true, 1.33),
        ),
    ] {
        let o = chi2_of(&sampler, &target, wo, 7, &DEFAULT_GRID);
        let right = chi2_of(&sampler, &sampler, wo, 7, &DEFAULT_GRID);
        eprintln!(
            "{label}: wrong pdf chi2 {:.1} (dof {}, p {:.3e}); right pdf chi2 {:.1} (dof {}, p {:.3})",
            o.chi2, o.dof, o.p_value, right.chi2, right.dof, right.p_value
        );
        assert!(!o.accepted(0.01, 1), "{label} was accepted: {o:?}");
        assert!(
            right.accepted(0.01, 6),
            "{label}: the right pdf was rejected: {right:?}"
        );
    }
}

/// Materials of the consistency tests (coloured, so channels differ).
fn consistency_materials() -> Vec<Bsdf> {
    let mut m = Vec::new();
    for kind in [Beckmann, Ggx] {
        for (au, av) in [(0.2, 0.2), (0.7, 0.7), (0.1, 0.5)] {
            for visible in [true, false] {
                m.push(Bsdf::RoughConductor {
                    distribution: MicrofacetDistribution::new(kind, au, av, visible),
                    eta: Vec3::new(0.2, 0.4, 1.4),
                    k: Vec3::new(3.5, 2.4, 1.8),
                    specular_reflectance: Vec3::new(0.9, 0.8, 0.7),
                });
                m.push(Bsdf::RoughDielectric {
                    distribution: MicrofacetDistribution::new(kind, au, av, visible),
                    eta: 1.5,
                    specular_reflectance: Vec3::new(1.0, 0.9, 0.8),
                    specular_transmittance: Vec3::new(0.7, 0.8, 1.0),
                });
            }
        }
        let p = RoughPlastic::new(
            kind,
            0.3,
            true,
            1.6,
            Vec3::new(0.2, 0.5, 0.8),
            Vec3::new(1.0, 0.9, 0.9),
            true,
        );
        m.push(with_visible(&p, true));
        m.push(with_visible(&p, false));
    }
    m
}

/// Every sample's weight is `eval * |cos| / pdf` and its pdf is `pdf()` (1e-4 relative); for
/// the visible-normal samplers the weight also equals Mitsuba's closed form (1e-3 relative):
/// `F(wo·m) G1(wi, m)` for roughconductor, `G1(wi, m)` times the radiance scaling
/// `(eta_o/eta_i)²` of a refraction for roughdielectric (lobe chosen with probability F).
#[test]
fn sampled_weight_is_eval_cos_over_pdf() {
    let mut rng = Rng::new(11);
    for b in consistency_materials() {
        for theta in [5.0, 40.0, 75.0, 120.0, 170.0] {
            let wo = dir(theta, 30.0);
            for _ in 0..2000 {
                let Some(s) = b.sample(wo, rng.u2(), rng.f32()) else {
                    continue;
                };
                let (f, pdf) = (b.eval(wo, s.wi), b.pdf(wo, s.wi));
                let expect = f * s.wi.z.abs() / pdf;
                let ctx = || format!("{b:?} wo={wo:?} {s:?}");
                assert!(!s.delta && is_unit(s.wi), "{}", ctx());
                assert!((s.pdf - pdf).abs() <= 1e-4 * pdf, "{}: pdf {pdf}", ctx());
                assert!(
                    (s.weight - expect).abs().max_element() <= 1e-4 * expect.max_element(),
                    "{}: expected {expect:?}",
                    ctx()
                );
                let closed = match &b {
                    Bsdf::RoughConductor {
                        distribution: d,
                        eta,
                        k,
                        specular_reflectance,
                    } if d.sample_visible => {
                        let m = (wo + s.wi).normalize();
                        let fr = super::conductor::fresnel_conductor_rgb(wo.dot(m), *eta, *k);
                        Some(*specular_reflectance * fr * d.smith_g1(s.wi, m))
                    }
                    Bsdf::RoughDielectric {
                        distribution: d,
                        eta,
                        specular_reflectance,
                        specular_transmittance,
                    } if d.sample_visible => {
                        let reflected = wo.z * s.wi.z > 0.0;
                        let eta_rel = if wo.z > 0.0 { *eta } else { 1.0 / eta };
                        let m = (wo + s.wi * if reflected { 1.0 } else { eta_rel }).normalize();
                        let m = m * m.z.signum();
                        let g1 = d.smith_g1(s.wi, m);
                        Some(if reflected {
                            *specular_reflectance * g1
                        } else {
                            *specular_transmittance * g1 / (eta_rel * eta_rel)
                        })
                    }
                    _ => None,
                };
                if let Some(c) = closed {
                    assert!(
                        (s.weight - c).abs().max_element() <= 1e-3 * c.max_element() + 1e-6,
                        "{}: Mitsuba's weight {c:?}",
                        ctx()
                    );
                }
            }
        }
    }
}

/// The pdf integrates (Simpson over 20 x 40 cells) to the fraction of draws that give a
/// direction, within 2e-3 + 4 binomial sigma, and never to more than 1 + 2e-3 (directions
/// the sampler rejects, below the horizon, are not in the pdf).
#[test]
fn pdf_integrates_to_the_sampled_fraction() {
    let grid = Grid {
        theta_bins: 20,
        phi_bins: 40,
        sub: 16,
    };
    for b in consistency_materials() {
        for theta in [0.0, 45.0, 80.0, 135.0] {
            let wo = dir(theta, 30.0);
            let o = chi2_of(&b, &b, wo, 5, &grid);
            let sigma = (o.sampled_fraction * (1.0 - o.sampled_fraction) / 1e5).sqrt();
            let ctx = format!("{b:?} theta={theta}: {o:?}");
            assert!(o.pdf_integral <= 1.0 + 2e-3, "{ctx}");
            assert!(
                (o.pdf_integral - o.sampled_fraction).abs() <= 2e-3 + 4.0 * sigma,
                "{ctx}"
            );
        }
    }
}

/// Monte Carlo directional albedo of `b` from `wo` (the mean sample weight, per channel,
/// with the refraction's radiance scaling divided out) and its standard error (max channel).
fn albedo(b: &Bsdf, wo: Vec3, n: usize, rng: &mut Rng) -> (Vec3, f32) {
    let (mut sum, mut sum2) = (Vec3::ZERO, 0.0f64);
    for _ in 0..n {
        if let Some(s) = b.sample(wo, rng.u2(), rng.f32()) {
            let w = s.weight / s.radiance_scale;
            sum += w;
            sum2 += f64::from(w.max_element()).powi(2);
        }
    }
    let mean = sum / n as f32;
    let var = (sum2 / n as f64 - f64::from(mean.max_element()).powi(2)).max(0.0);
    (mean, (var / n as f64).sqrt() as f32)
}

/// White furnace. What holds exactly: with reflectances 1 and a lossless Fresnel (Mitsuba's
/// default conductor eta 0, k 1 has F = 1; a dielectric's reflection + transmission sum to
/// 1 at every microfacet) the albedo is `E[G1(wi, m)]` over the sampled normals, the energy
/// single-scattering Smith microfacets lose: at most 1 everywhere (within 4 sigma + 1e-3),
/// above 0.98 for alpha = 0.05 up to 60 degrees, and falling with roughness and grazing
/// angle (GGX alpha 1 at 80 degrees keeps less than 0.8). Roughplastic (white base, no
/// specular tint) also stays at most 1 + 1e-3: Mitsuba's internal-scattering factor
/// `1 / (1 - R_i)` restores what its coating's tables account for.
#[test]
fn white_furnace_albedo_at_most_one() {
    let mut rng = Rng::new(21);
    let n = 20_000;
    for kind in [Beckmann, Ggx] {
        for (au, av) in ALPHAS {
            for visible in [true, false] {
                let mats = [
                    conductor(kind, au, av, visible),
                    dielectric(kind, au, av, visible, 1.5),
                ];
                for b in &mats {
                    for theta in [0.0, 30.0, 60.0, 80.0, 89.0, 120.0, 175.0] {
                        if theta > 90.0 && matches!(b, Bsdf::RoughConductor { .. }) {
                            continue;
                        }
                        let wo = dir(theta, 20.0);
                        let (a, se) = albedo(b, wo, n, &mut rng);
                        let ctx = format!("{b:?} theta={theta}: {a:?} +- {se}");
                        assert!(a.max_element() <= 1.0 + 1e-3 + 4.0 * se, "{ctx}");
                        if au.max(av) <= 0.05 && theta <= 60.0 {
                            assert!(a.min_element() >= 0.98 - 4.0 * se, "{ctx}");
                        }
                    }
                }
            }
        }
    }
    let rough = conductor(Ggx, 1.0, 1.0, true);
    let (a, se) = albedo(&rough, dir(80.0, 0.0), n, &mut rng);
    assert!(
        a.max_element() < 0.8 + 4.0 * se,
        "Smith loses energy: {a:?}"
    );
    for kind in [Beckmann, Ggx] {
        for alpha in [0.05, 0.3, 1.0] {
            let p = RoughPlastic::new(kind, alpha, true, 1.5, Vec3::ONE, Vec3::ONE, false);
            let b = Bsdf::RoughPlastic(Box::new(p));
            for theta in [0.0, 45.0, 80.0] {
                let (a, se) = albedo(&b, dir(theta, 0.0), n, &mut rng);
                assert!(
                    a.max_element() <= 1.0 + 1e-3 + 4.0 * se,
                    "{b:?} {theta}: {a:?}"
                );
            }
        }
    }
}

/// Reciprocity: `f(wo, wi) = f(wi, wo)` for roughconductor and roughplastic (1e-3
/// relative + 1e-6 absolute: the f32 rounding of the half vector at grazing angles and of
/// Beckmann's far tail); for roughdielectric's reflection too, and its transmission in radiance form
/// obeys `f(wo, wi) / eta_o² = f(wi, wo) / eta_i²` (eta on each direction's side).
#[test]
fn reciprocity() {
    let mut rng = Rng::new(31);
    for b in consistency_materials() {
        for _ in 0..2000 {
            let wo = tessera_sdk::warp::square_to_uniform_sphere(rng.u2());
            let wi = tessera_sdk::warp::square_to_uniform_sphere(rng.u2());
            let (f1, f2) = (b.eval(wo, wi), b.eval(wi, wo));
            let (f1, f2) = match &b {
                Bsdf::RoughDielectric { eta, .. } if wo.z * wi.z < 0.0 => {
                    let side = |w: Vec3| if w.z > 0.0 { 1.0 } else { *eta };
                    (f1 / side(wo).powi(2), f2 / side(wi).powi(2))
                }
                _ => (f1, f2),
            };
            assert!(
                (f1 - f2).abs().max_element()
                    <= 1e-3 * f1.max_element().max(f2.max_element()) + 1e-6,
                "{:?} wo={wo:?} wi={wi:?}: {f1:?} vs {f2:?}",
                std::mem::discriminant(&b)
            );
        }
    }
}

/// No NaN or infinity, and nothing negative, at grazing angles, horizontal and back-facing
/// directions, alpha -> 0 (1e-4 and 0, clamped to 1e-4), huge or NaN alpha, NaN or
/// infinite colours and IORs, extreme random numbers.
#[test]
fn finite_at_grazing_tiny_alpha_and_back_facing() {
    let mut mats = Vec::new();
    for kind in [Beckmann, Ggx] {
        for (au, av) in [
            (1e-4, 1e-4),
            (0.0, 0.0),
            (1e-4, 0.5),
            (f32::NAN, 0.3),
            (1e4, 1e4),
            (0.05, 0.05),
        ] {
            for visible in [true, false] {
                mats.push(conductor(kind, au, av, visible));
                mats.push(dielectric(kind, au, av, visible, 1.5));
                mats.push(dielectric(kind, au, av, visible, 0.0));
                mats.push(dielectric(kind, au, av, visible, f32::NAN));
                mats.push(dielectric(kind, au, av, visible, 1.0));
            }
        }
        mats.push(Bsdf::RoughConductor {
            distribution: MicrofacetDistribution::new(kind, 0.3, 0.3, true),
            eta: Vec3::new(f32::NAN, f32::INFINITY, -1.0),
            k: Vec3::new(f32::INFINITY, -1.0, f32::NAN),
            specular_reflectance: Vec3::new(f32::NAN, f32::INFINITY, -1.0),
        });
        for alpha in [1e-4, 1.0] {
            let p = RoughPlastic::new(
                kind,
                alpha,
                true,
                f32::NAN,
                Vec3::new(f32::NAN, 2.0, -1.0),
                Vec3::splat(f32::INFINITY),
                true,
            );
            mats.push(with_visible(&p, true));
            mats.push(with_visible(&p, false));
        }
    }
    let dirs: Vec<Vec3> = [
        0.0, 1e-3, 30.0, 89.0, 89.99, 89.9999, 90.0, 90.0001, 90.01, 91.0, 150.0, 179.999, 180.0,
    ]
    .iter()
    .flat_map(|&t| [0.0, 45.0, 90.0, 200.0].map(|p| dir(t, p)))
    .chain([
        Vec3::new(1.0, 0.0, 1e-8),
        Vec3::new(0.0, 1.0, -1e-8),
        Vec3::X,
    ])
    .collect();
    let us = [
        [0.0, 0.0],
        [1.0, 1.0],
        [0.5, 0.5],
        [0.999_999, 1e-7],
        [f32::NAN, 0.3],
        [0.25, 0.75],
    ];
    let mut rng = Rng::new(41);
    for b in &mats {
        for &wo in &dirs {
            for &wi in &dirs {
                let (f, p) = (b.eval(wo, wi), b.pdf(wo, wi));
                assert!(
                    finite_non_negative(f) && p.is_finite() && p >= 0.0,
                    "{b:?} {wo:?} {wi:?}"
                );
            }
            let random = (0..50).map(|_| (rng.u2(), rng.f32()));
            for (u, uc) in us.iter().map(|&u| (u, 0.5)).chain(random) {
                if let Some(s) = b.sample(wo, u, uc) {
                    let ctx = format!("{b:?} wo={wo:?} {s:?}");
                    assert!(finite_non_negative(s.weight), "{ctx}");
                    assert!(s.pdf.is_finite() && s.pdf > 0.0 && is_unit(s.wi), "{ctx}");
                    assert!(
                        s.radiance_scale.is_finite() && s.radiance_scale > 0.0,
                        "{ctx}"
                    );
                    if !matches!(b, Bsdf::RoughDielectric { .. }) {
                        assert!(s.wi.z > 0.0 && wo.z > 0.0, "{ctx}");
                    }
                }
            }
        }
    }
}

/// One reference value: (case, wo, wi, Mitsuba's eval * |cos wi|, Mitsuba's pdf).
type Reference = (&'static str, [f32; 3], [f32; 3], [f32; 3], f32);

/// eval and pdf of Mitsuba 3.9.1 (`scripts/mitsuba_rough_reference.py`, scalar_rgb) at five
/// direction pairs per BSDF (plus transmission and inside pairs for roughdielectric): (case,
/// Mitsuba's si.wi = our wo, Mitsuba's wo = our wi, Mitsuba's eval = f * |cos wi|, pdf).
#[rustfmt::skip]
#[allow(clippy::excessive_precision)] // Mitsuba's values as printed, to the last digit.
const MITSUBA_REFERENCE: &[Reference] = &[
    ("conductor_beckmann", [5.000000000e-01, 0.000000000e+00, 8.660253882e-01], [-6.427876353e-01, 7.871878196e-17, 7.660444379e-01], [8.062142134e-01, 6.033547521e-01, 2.537503242e-01], 9.521480203e-01),
    ("conductor_beckmann", [8.137976527e-01, 2.961981297e-01, 5.000000000e-01], [-6.634139419e-01, -3.830222189e-01, 6.427876353e-01], [1.207997322e+00, 9.079515934e-01, 4.017574787e-01], 1.432147980e+00),
    ("conductor_beckmann", [1.063288400e-17, 1.736481786e-01, 9.848077297e-01], [-5.939117447e-02, -3.368240893e-01, 9.396926165e-01], [7.063707113e-01, 5.286406875e-01, 2.204891443e-01], 8.335893750e-01),
    ("conductor_beckmann", [6.644630432e-01, 6.644630432e-01, 3.420201540e-01], [-5.825634003e-01, -6.942720413e-01, 4.226182699e-01], [1.915094614e+00, 1.468159080e+00, 7.191104293e-01], 2.279379368e+00),
    ("conductor_beckmann", [6.963642240e-01, 1.227878034e-01, 7.071067691e-01], [-8.682408929e-02, 4.924038649e-01, 8.660253882e-01], [6.202349812e-02, 4.641558230e-02, 1.940386184e-02], 7.321009040e-02),
    ("conductor_ggx_aniso", [5.000000000e-01, 0.000000000e+00, 8.660253882e-01], [-6.427876353e-01, 7.871878196e-17, 7.660444379e-01], [7.464476228e-01, 7.464476228e-01, 7.464476228e-01], 7.477592230e-01),
    ("conductor_ggx_aniso", [8.137976527e-01, 2.961981297e-01, 5.000000000e-01], [-6.634139419e-01, -3.830222189e-01, 6.427876353e-01], [5.241735578e-01, 5.241735578e-01, 5.241735578e-01], 5.328699350e-01),
    ("conductor_ggx_aniso", [1.063288400e-17, 1.736481786e-01, 9.848077297e-01], [-5.939117447e-02, -3.368240893e-01, 9.396926165e-01], [1.569366455e+00, 1.569366455e+00, 1.569366455e+00], 1.577406168e+00),
    ("conductor_ggx_aniso", [6.644630432e-01, 6.644630432e-01, 3.420201540e-01], [-5.825634003e-01, -6.942720413e-01, 4.226182699e-01], [1.020644069e+00, 1.020644069e+00, 1.020644069e+00], 1.125000954e+00),
    ("conductor_ggx_aniso", [6.963642240e-01, 1.227878034e-01, 7.071067691e-01], [-8.682408929e-02, 4.924038649e-01, 8.660253882e-01], [1.632193476e-02, 1.632193476e-02, 1.632193476e-02], 1.653073914e-02),
    ("conductor_ggx_all_normals", [5.000000000e-01, 0.000000000e+00, 8.660253882e-01], [-6.427876353e-01, 7.871878196e-17, 7.660444379e-01], [8.605960608e-01, 8.605960608e-01, 8.605960608e-01], 9.273698330e-01),
    ("conductor_ggx_all_normals", [8.137976527e-01, 2.961981297e-01, 5.000000000e-01], [-6.634139419e-01, -3.830222189e-01, 6.427876353e-01], [1.069214344e+00, 1.069214344e+00, 1.069214344e+00], 1.002693653e+00),
    ("conductor_ggx_all_normals", [1.063288400e-17, 1.736481786e-01, 9.848077297e-01], [-5.939117447e-02, -3.368240893e-01, 9.396926165e-01], [7.645860314e-01, 7.645860314e-01, 7.645860314e-01], 7.790414095e-01),
    ("conductor_ggx_all_normals", [6.644630432e-01, 6.644630432e-01, 3.420201540e-01], [-5.825634003e-01, -6.942720413e-01, 4.226182699e-01], [1.612240434e+00, 1.612240434e+00, 1.612240434e+00], 1.788976669e+00),
    ("conductor_ggx_all_normals", [6.963642240e-01, 1.227878034e-01, 7.071067691e-01], [-8.682408929e-02, 4.924038649e-01, 8.660253882e-01], [1.081129909e-01, 1.081129909e-01, 1.081129909e-01], 7.679647952e-02),
    ("dielectric_beckmann", [5.000000000e-01, 0.000000000e+00, 8.660253882e-01], [-6.427876353e-01, 7.871878196e-17, 7.660444379e-01], [8.294129372e-02, 8.294129372e-02, 8.294129372e-02], 8.294129372e-02),
    ("dielectric_beckmann", [8.137976527e-01, 2.961981297e-01, 5.000000000e-01], [-6.634139419e-01, -3.830222189e-01, 6.427876353e-01], [1.608925015e-01, 1.608925015e-01, 1.608925015e-01], 1.608925015e-01),
    ("dielectric_beckmann", [1.063288400e-17, 1.736481786e-01, 9.848077297e-01], [-5.939117447e-02, -3.368240893e-01, 9.396926165e-01], [6.713514030e-02, 6.713514030e-02, 6.713514030e-02], 6.713514030e-02),
    ("dielectric_beckmann", [6.644630432e-01, 6.644630432e-01, 3.420201540e-01], [-5.825634003e-01, -6.942720413e-01, 4.226182699e-01], [6.101729870e-01, 6.101729870e-01, 6.101729870e-01], 6.101731062e-01),
    ("dielectric_beckmann", [6.963642240e-01, 1.227878034e-01, 7.071067691e-01], [-8.682408929e-02, 4.924038649e-01, 8.660253882e-01], [9.993072308e-05, 9.993072308e-05, 9.993072308e-05], 9.993072308e-05),
    ("dielectric_beckmann", [5.000000000e-01, 0.000000000e+00, 8.660253882e-01], [-3.368240893e-01, 5.939117447e-02, -9.396926165e-01], [1.260431194e+01, 1.260431194e+01, 1.260431194e+01], 2.835969925e+01),
    ("dielectric_beckmann", [7.198463082e-01, 2.620026171e-01, 6.427876353e-01], [-5.648625493e-01, -9.960050136e-02, -8.191520572e-01], [2.884877443e+00, 2.884877443e+00, 2.884877443e+00], 6.490973473e+00),
    ("dielectric_beckmann", [2.961981297e-01, 1.710100770e-01, -9.396926165e-01], [-4.698463082e-01, -1.710100770e-01, 8.660253882e-01], [2.613644791e+01, 2.613644791e+01, 2.613644791e+01], 1.161620140e+01),
    ("dielectric_beckmann", [5.000000000e-01, 0.000000000e+00, -8.660253882e-01], [-6.427876353e-01, 7.871878196e-17, -7.660444379e-01], [1.659252793e-01, 1.659252793e-01, 1.659252793e-01], 1.659252793e-01),
    ("dielectric_ggx_aniso_all_normals", [5.000000000e-01, 0.000000000e+00, 8.660253882e-01], [-6.427876353e-01, 7.871878196e-17, 7.660444379e-01], [2.209950425e-02, 2.209950425e-02, 2.209950425e-02], 2.324583009e-02),
    ("dielectric_ggx_aniso_all_normals", [8.137976527e-01, 2.961981297e-01, 5.000000000e-01], [-6.634139419e-01, -3.830222189e-01, 6.427876353e-01], [2.921698615e-02, 2.921698615e-02, 2.921698615e-02], 2.637852915e-02),
    ("dielectric_ggx_aniso_all_normals", [1.063288400e-17, 1.736481786e-01, 9.848077297e-01], [-5.939117447e-02, -3.368240893e-01, 9.396926165e-01], [3.972967714e-02, 3.972967714e-02, 3.972967714e-02], 4.039106891e-02),
    ("dielectric_ggx_aniso_all_normals", [6.644630432e-01, 6.644630432e-01, 3.420201540e-01], [-5.825634003e-01, -6.942720413e-01, 4.226182699e-01], [1.551090330e-01, 1.551090330e-01, 1.551090330e-01], 1.589652747e-01),
    ("dielectric_ggx_aniso_all_normals", [6.963642240e-01, 1.227878034e-01, 7.071067691e-01], [-8.682408929e-02, 4.924038649e-01, 8.660253882e-01], [4.145063867e-04, 4.145063867e-04, 4.145063867e-04], 3.053774999e-04),
    ("dielectric_ggx_aniso_all_normals", [5.000000000e-01, 0.000000000e+00, 8.660253882e-01], [-3.368240893e-01, 5.939117447e-02, -9.396926165e-01], [4.824692249e+00, 3.752538443e+00, 2.680384636e+00], 1.041189766e+01),
    ("dielectric_ggx_aniso_all_normals", [7.198463082e-01, 2.620026171e-01, 6.427876353e-01], [-5.648625493e-01, -9.960050136e-02, -8.191520572e-01], [6.156590462e+00, 4.788459301e+00, 3.420328140e+00], 1.285915947e+01),
    ("dielectric_ggx_aniso_all_normals", [2.961981297e-01, 1.710100770e-01, -9.396926165e-01], [-4.698463082e-01, -1.710100770e-01, 8.660253882e-01], [3.238906622e+00, 2.519149542e+00, 1.799392581e+00], 2.130843163e+00),
    ("dielectric_ggx_aniso_all_normals", [5.000000000e-01, 0.000000000e+00, -8.660253882e-01], [-6.427876353e-01, 7.871878196e-17, -7.660444379e-01], [3.268345445e-02, 3.268345445e-02, 3.268345445e-02], 3.437878191e-02),
    ("plastic_default", [5.000000000e-01, 0.000000000e+00, 8.660253882e-01], [-6.427876353e-01, 7.871878196e-17, 7.660444379e-01], [2.993109822e-01, 2.993109822e-01, 2.993109822e-01], 5.621407628e-01),
    ("plastic_default", [8.137976527e-01, 2.961981297e-01, 5.000000000e-01], [-6.634139419e-01, -3.830222189e-01, 6.427876353e-01], [2.043105215e-01, 2.043105215e-01, 2.043105215e-01], 4.423064590e-01),
    ("plastic_default", [1.063288400e-17, 1.736481786e-01, 9.848077297e-01], [-5.939117447e-02, -3.368240893e-01, 9.396926165e-01], [2.873758078e-01, 2.873758078e-01, 2.873758078e-01], 5.480131507e-01),
    ("plastic_default", [6.644630432e-01, 6.644630432e-01, 3.420201540e-01], [-5.825634003e-01, -6.942720413e-01, 4.226182699e-01], [9.607275128e-01, 9.607275128e-01, 9.607275128e-01], 1.983173370e+00),
    ("plastic_default", [6.963642240e-01, 1.227878034e-01, 7.071067691e-01], [-8.682408929e-02, 4.924038649e-01, 8.660253882e-01], [1.331923455e-01, 1.331923455e-01, 1.331923455e-01], 2.496220917e-01),
    ("plastic_ggx_nonlinear", [5.000000000e-01, 0.000000000e+00, 8.660253882e-01], [-6.427876353e-01, 7.871878196e-17, 7.660444379e-01], [6.679922342e-02, 1.021526381e-01, 1.533884853e-01], 3.244907558e-01),
    ("plastic_ggx_nonlinear", [8.137976527e-01, 2.961981297e-01, 5.000000000e-01], [-6.634139419e-01, -3.830222189e-01, 6.427876353e-01], [1.038280651e-01, 1.310864538e-01, 1.705905944e-01], 4.070191085e-01),
    ("plastic_ggx_nonlinear", [1.063288400e-17, 1.736481786e-01, 9.848077297e-01], [-5.939117447e-02, -3.368240893e-01, 9.396926165e-01], [6.346258521e-02, 1.078753397e-01, 1.722403914e-01], 3.529481590e-01),
    ("plastic_ggx_nonlinear", [6.644630432e-01, 6.644630432e-01, 3.420201540e-01], [-5.825634003e-01, -6.942720413e-01, 4.226182699e-01], [2.635183334e-01, 2.794001400e-01, 3.024168015e-01], 6.264511943e-01),
    ("plastic_ggx_nonlinear", [6.963642240e-01, 1.227878034e-01, 7.071067691e-01], [-8.682408929e-02, 4.924038649e-01, 8.660253882e-01], [2.609547786e-02, 6.573190540e-02, 1.231748909e-01], 2.493093461e-01),
];

/// The BSDF of a case of `scripts/mitsuba_rough_reference.py`, with the same parameters.
fn mitsuba_case(name: &str) -> Bsdf {
    match name {
        "conductor_beckmann" => Bsdf::RoughConductor {
            distribution: MicrofacetDistribution::new(Beckmann, 0.3, 0.3, true),
            eta: Vec3::new(0.2, 0.4, 1.4),
            k: Vec3::new(3.5, 2.4, 1.8),
            specular_reflectance: Vec3::new(0.9, 0.8, 0.7),
        },
        "conductor_ggx_aniso" => conductor(Ggx, 0.1, 0.4, true),
        "conductor_ggx_all_normals" => conductor(Ggx, 0.3, 0.3, false),
        "dielectric_beckmann" => dielectric(Beckmann, 0.2, 0.2, true, 1.5),
        "dielectric_ggx_aniso_all_normals" => Bsdf::RoughDielectric {
            distribution: MicrofacetDistribution::new(Ggx, 0.1, 0.3, false),
            eta: 1.33,
            specular_reflectance: Vec3::ONE,
            specular_transmittance: Vec3::new(0.9, 0.7, 0.5),
        },
        "plastic_default" => Bsdf::RoughPlastic(Box::new(RoughPlastic::new(
            Beckmann,
            0.1,
            true,
            1.49 / 1.000_277,
            Vec3::splat(0.5),
            Vec3::ONE,
            false,
        ))),
        "plastic_ggx_nonlinear" => Bsdf::RoughPlastic(Box::new(RoughPlastic::new(
            Ggx,
            0.3,
            true,
            1.6,
            Vec3::new(0.2, 0.5, 0.8),
            Vec3::ONE,
            true,
        ))),
        _ => panic!("unknown case {name}"),
    }
}

/// eval and pdf match Mitsuba 3.9.1 to 1e-4 relative at every reference pair.
#[test]
fn eval_and_pdf_match_mitsuba() {
    let mut cache: Vec<(&str, Bsdf)> = Vec::new();
    for &(name, wo, wi, f_mi, pdf_mi) in MITSUBA_REFERENCE {
        if !cache.iter().any(|(n, _)| *n == name) {
            cache.push((name, mitsuba_case(name)));
        }
        let b = &cache.iter().find(|(n, _)| *n == name).expect("cached").1;
        let (wo, wi) = (Vec3::from(wo), Vec3::from(wi));
        let f = b.eval(wo, wi) * wi.z.abs();
        let pdf = b.pdf(wo, wi);
        let f_mi = Vec3::from(f_mi);
        assert!(
            (f - f_mi).abs().max_element() <= 1e-4 * f_mi.max_element(),
            "{name} wo={wo:?} wi={wi:?}: eval*cos {f:?} vs Mitsuba {f_mi:?}"
        );
        assert!(
            (pdf - pdf_mi).abs() <= 1e-4 * pdf_mi,
            "{name} wo={wo:?} wi={wi:?}: pdf {pdf} vs Mitsuba {pdf_mi}"
        );
    }
}

/// A sampled microfacet normal reflects `wo` into the sampled direction (the conductor's
/// sample is a reflection about a normal of the upper hemisphere).
#[test]
fn conductor_samples_are_reflections() {
    let b = conductor(Ggx, 0.3, 0.3, true);
    let Bsdf::RoughConductor { distribution, .. } = &b else {
        unreachable!()
    };
    let wo = dir(40.0, 10.0);
    let (m, _) = distribution.sample(wo, [0.3, 0.6]);
    let s = b.sample(wo, [0.3, 0.6], 0.5).expect("a sample");
    assert!((s.wi - reflect(wo, m)).length() < 1e-5, "{s:?} vs {m:?}");
    assert!(m.z > 0.0);
}
