//! Provides Mitsuba 3's smooth BSDFs (`src/bsdfs/{conductor,dielectric,thindielectric,
//! plastic,null,mask}.cpp`): sampling and evaluation with Mitsuba's exact weights, lobe
//! probabilities and sidedness, in tessera's conventions (module docs of [`super`]: `wo`
//! towards the viewer, `eval` without the cosine).

use glam::Vec3;
use std::f32::consts::FRAC_1_PI;
use tessera_sdk::warp;

use super::conductor::fresnel_conductor_rgb;
use super::dielectric::{fresnel_dielectric, sample_dielectric};
use super::sanitize::{colour, ior, unit_interval, COS_EPSILON, ONE_MINUS_EPSILON};
use super::{make_sample, reflect_z, Bsdf, BsdfSample};

impl Bsdf {
    /// Mitsuba's smooth `plastic` with `specular_weight` computed from the colours' means
    /// (`mean(specular) / (mean(diffuse) + mean(specular))`, 0.5 when both are black).
    pub fn plastic(diffuse: Vec3, specular: Vec3, eta: f32, nonlinear: bool) -> Bsdf {
        Bsdf::Plastic {
            diffuse,
            specular,
            eta,
            nonlinear,
            specular_weight: plastic_specular_weight(mean(diffuse), mean(specular)),
        }
    }

    /// Mitsuba's `dielectric` of relative IOR `eta` with its tints: the thesis
    /// [`Bsdf::Dielectric`] when both are white, else [`Bsdf::TintedDielectric`].
    pub fn dielectric(eta: f32, reflectance: Vec3, transmittance: Vec3) -> Bsdf {
        if reflectance == Vec3::ONE && transmittance == Vec3::ONE {
            Bsdf::Dielectric { eta }
        } else {
            Bsdf::TintedDielectric {
                eta,
                reflectance,
                transmittance,
            }
        }
    }

    /// `sample` of the variants in this file.
    pub(super) fn sample_smooth(&self, wo: Vec3, u: [f32; 2], uc: f32) -> Option<BsdfSample> {
        match self {
            Bsdf::SmoothConductor { specular, eta, k } => {
                if wo.z <= COS_EPSILON {
                    return None;
                }
                let f = colour(*specular) * fresnel_conductor_rgb(wo.z, *eta, *k);
                make_sample(reflect_z(wo), f, 1.0, true)
            }
            Bsdf::TintedDielectric {
                eta,
                reflectance,
                transmittance,
            } => sample_dielectric(
                ior(*eta),
                wo,
                uc,
                colour(*reflectance),
                colour(*transmittance),
            ),
            Bsdf::ThinDielectric {
                eta,
                reflectance,
                transmittance,
            } => {
                if wo.z.abs() <= COS_EPSILON {
                    return None;
                }
                let r = thin_reflectance(wo.z.abs(), ior(*eta));
                if uc <= r {
                    make_sample(reflect_z(wo), colour(*reflectance), r, true)
                } else {
                    make_sample(-wo, colour(*transmittance), 1.0 - r, true)
                }
            }
            Bsdf::Plastic {
                specular,
                eta,
                specular_weight,
                ..
            } => {
                if wo.z <= COS_EPSILON {
                    return None;
                }
                let eta = ior(*eta);
                let f_i = fresnel(wo.z, eta);
                let p_specular = plastic_p_specular(f_i, *specular_weight);
                if uc < p_specular {
                    let w = colour(*specular) * (f_i / p_specular);
                    return make_sample(reflect_z(wo), w, p_specular, true);
                }
                self.finish(wo, warp::square_to_cosine_hemisphere(u))
            }
            Bsdf::Null => make_sample(-wo, Vec3::ONE, 1.0, true),
            Bsdf::Mask { opacity, nested } => {
                let opacity = unit_interval(*opacity);
                if uc >= opacity {
                    return make_sample(-wo, Vec3::ONE, 1.0 - opacity, true);
                }
                let uc = (uc / opacity).min(ONE_MINUS_EPSILON);
                let s = nested.sample(wo, u, uc)?;
                Some(BsdfSample {
                    pdf: s.pdf * opacity,
                    ..s
                })
            }
            _ => None,
        }
    }

    /// `(f, pdf)` of the non-delta lobes of the variants in this file, for `wo.z, wi.z > 0`.
    pub(super) fn eval_pdf_smooth(&self, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
        match self {
            Bsdf::Plastic {
                diffuse,
                eta,
                nonlinear,
                specular_weight,
                ..
            } => {
                let eta = ior(*eta);
                let d = colour(*diffuse);
                let f_i = fresnel(wo.z, eta);
                let f_o = fresnel(wi.z, eta);
                // Mitsuba's fit exceeds 1 for eta above ~3.9 (its plastic then turns
                // negative); clamped, every output stays finite and non-negative.
                let fdr = fresnel_diffuse_reflectance(1.0 / eta).clamp(0.0, 0.999);
                let internal = if *nonlinear {
                    Vec3::ONE - d * fdr
                } else {
                    Vec3::splat(1.0 - fdr)
                };
                let f = d / internal * (FRAC_1_PI / (eta * eta) * (1.0 - f_i) * (1.0 - f_o));
                let p_diffuse = 1.0 - plastic_p_specular(f_i, *specular_weight);
                (f, wi.z * FRAC_1_PI * p_diffuse)
            }
            Bsdf::Mask { opacity, nested } => {
                let opacity = unit_interval(*opacity);
                let (f, pdf) = nested.eval_pdf(wo, wi);
                (f * opacity, pdf * opacity)
            }
            _ => (Vec3::ZERO, 0.0),
        }
    }
}

/// Mean of the three channels (Mitsuba's `Texture::mean` of an RGB constant).
pub(crate) fn mean(c: Vec3) -> f32 {
    (c.x + c.y + c.z) / 3.0
}

/// Plastic's specular sampling weight from the means of its colours.
pub(crate) fn plastic_specular_weight(d_mean: f32, s_mean: f32) -> f32 {
    let w = s_mean / (d_mean + s_mean);
    if w.is_finite() {
        w.clamp(0.0, 1.0)
    } else {
        0.5
    }
}

/// Probability of plastic's specular lobe for Fresnel reflectance `f_i` and weight `sw`.
fn plastic_p_specular(f_i: f32, sw: f32) -> f32 {
    let s = f_i * sw;
    let d = (1.0 - f_i) * (1.0 - sw);
    if s + d > 0.0 {
        s / (s + d)
    } else {
        0.0
    }
}

/// Mitsuba's `fresnel(cos_theta_i, eta)` for `cos_theta_i > 0` (1 under total reflection).
fn fresnel(cos_i: f32, eta: f32) -> f32 {
    fresnel_dielectric(cos_i, eta).map_or(1.0, |(f, _)| f)
}

/// Reflectance of a thin slab: `R = 2F / (1 + F)` (the interreflections summed).
fn thin_reflectance(cos: f32, eta: f32) -> f32 {
    let f = fresnel(cos, eta);
    f * 2.0 / (1.0 + f)
}

/// Mitsuba's `fresnel_diffuse_reflectance(eta)` (`include/mitsuba/render/fresnel.h`): the
/// fits of Egan and Hilgeman (1973) for `eta < 1` and d'Eon and Irving (2011) otherwise.
pub(crate) fn fresnel_diffuse_reflectance(eta: f32) -> f32 {
    let inv_eta = 1.0 / eta;
    if eta < 1.0 {
        0.0636f32.mul_add(inv_eta, eta.mul_add(eta.mul_add(-1.4399, 0.7099), 0.6681))
    } else {
        // Horner in inv_eta: 0.919317 - 3.4793 x + 6.75335 x² - 7.80989 x³ + 4.98554 x⁴
        // - 1.36881 x⁵.
        let c = [0.919317f32, -3.4793, 6.75335, -7.80989, 4.98554, -1.36881];
        c.iter()
            .rev()
            .fold(0.0, |acc, &ci| acc.mul_add(inv_eta, ci))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::bsdf::named;
    use crate::scene::bsdf::tests::{
        check_sample as check_pure_sample, dir, directional_albedo, extreme_directions,
        finite_non_negative, rel_close, vec_rel_close,
    };
    use crate::test_rng::Rng;

    /// [`check_pure_sample`], except that a delta sample of a BSDF that also has a
    /// non-delta lobe (plastic's coating) may point where that lobe is non-zero.
    fn check_sample(b: &Bsdf, wo: Vec3, s: &BsdfSample) {
        if s.delta && !b.is_pure_delta() {
            assert!(
                finite_non_negative(s.weight) && s.weight.max_element() > 0.0,
                "{b:?} {s:?}"
            );
            assert!(s.pdf > 0.0 && s.pdf <= 1.0, "{b:?} {s:?}");
            assert!((s.wi.length() - 1.0).abs() < 1e-5, "{b:?} {s:?}");
        } else {
            check_pure_sample(b, wo, s);
        }
    }

    fn lambert(a: f32) -> Bsdf {
        Bsdf::Lambert {
            albedo: Vec3::splat(a),
        }
    }

    /// The new variants, with ordinary and degenerate parameters.
    fn smooth_materials() -> Vec<Bsdf> {
        let (au_eta, au_k) = named::conductor("Au").unwrap();
        let mut m = vec![
            Bsdf::SmoothConductor {
                specular: Vec3::ONE,
                eta: au_eta,
                k: au_k,
            },
            Bsdf::SmoothConductor {
                specular: Vec3::ONE,
                eta: Vec3::ZERO,
                k: Vec3::ONE,
            },
            Bsdf::SmoothConductor {
                specular: Vec3::new(f32::NAN, -1.0, f32::INFINITY),
                eta: Vec3::new(f32::NAN, 0.0, 1e9),
                k: Vec3::new(-1.0, f32::INFINITY, 0.0),
            },
            Bsdf::Null,
            Bsdf::Mask {
                opacity: 0.3,
                nested: Box::new(lambert(0.8)),
            },
            Bsdf::Mask {
                opacity: f32::NAN,
                nested: Box::new(Bsdf::plastic(Vec3::splat(0.5), Vec3::ONE, 1.5, false)),
            },
            Bsdf::Mask {
                opacity: 1.0,
                nested: Box::new(Bsdf::Dielectric { eta: 1.5 }),
            },
        ];
        for eta in [1.5, 1.0, 0.7, 1e-6, 1e6, f32::NAN, -1.0] {
            m.push(Bsdf::ThinDielectric {
                eta,
                reflectance: Vec3::new(1.0, 0.5, 0.0),
                transmittance: Vec3::ONE,
            });
            m.push(Bsdf::TintedDielectric {
                eta,
                reflectance: Vec3::splat(0.5),
                transmittance: Vec3::new(0.2, 0.9, f32::NAN),
            });
            for nonlinear in [false, true] {
                m.push(Bsdf::plastic(Vec3::splat(0.5), Vec3::ONE, eta, nonlinear));
                m.push(Bsdf::plastic(Vec3::ONE, Vec3::ZERO, eta, nonlinear));
            }
        }
        m.push(Bsdf::Plastic {
            diffuse: Vec3::ZERO,
            specular: Vec3::ZERO,
            eta: 1.5,
            nonlinear: false,
            specular_weight: f32::NAN,
        });
        m
    }

    /// Finite, non-negative eval/pdf and valid samples for every new variant at normal,
    /// grazing, back-facing and invalid directions and extreme random numbers.
    #[test]
    fn smooth_variants_are_finite_at_extremes_grazing_and_back_facing() {
        let us = [
            [0.0, 0.0],
            [0.5, 0.5],
            [ONE_MINUS_EPSILON, 0.999],
            [f32::NAN, 2.0],
        ];
        let ucs = [0.0, 0.3, 0.9999, 1.0, f32::NAN, -1.0];
        let dirs = extreme_directions();
        for b in smooth_materials() {
            assert!(finite_non_negative(b.albedo()), "{b:?}");
            for &wo in &dirs {
                for &wi in &dirs {
                    assert!(finite_non_negative(b.eval(wo, wi)), "{b:?} {wo} {wi}");
                    let p = b.pdf(wo, wi);
                    assert!(p.is_finite() && p >= 0.0, "{b:?} {wo} {wi} {p}");
                }
                for u in us {
                    for uc in ucs {
                        if let Some(s) = b.sample(wo, u, uc) {
                            check_sample(&b, wo, &s);
                        }
                    }
                }
            }
            // Reflecting lobes of one-sided BSDFs are black from behind.
            if !b.transmits() {
                assert_eq!(b.eval(dir(120.0, 0.0), dir(30.0, 0.0)), Vec3::ZERO);
                assert!(
                    b.sample(dir(120.0, 0.0), [0.3, 0.3], 0.3).is_none(),
                    "{b:?}"
                );
            }
        }
    }

    /// Non-delta samples carry `eval * cos / pdf` and the pdf of `pdf` (relative 1e-4); delta
    /// samples carry the lobe's weight: plastic's `F specular / p`, the conductor's
    /// `specular F`, the thin slab's tints, null's and the mask's pass-through 1.
    #[test]
    fn smooth_sample_weights_match_eval_over_pdf_and_delta_weights() {
        let mut rng = Rng::new(35);
        let plastic = Bsdf::plastic(Vec3::new(0.8, 0.3, 0.1), Vec3::splat(0.7), 1.6, true);
        let materials = [
            plastic.clone(),
            Bsdf::plastic(Vec3::splat(0.5), Vec3::ONE, 1.49, false),
            Bsdf::Mask {
                opacity: 0.4,
                nested: Box::new(plastic.clone()),
            },
            Bsdf::Mask {
                opacity: 0.6,
                nested: Box::new(lambert(0.7)),
            },
        ];
        for b in &materials {
            for theta in [0.0, 30.0, 60.0, 85.0, 89.9] {
                let wo = dir(theta, 40.0);
                for _ in 0..400 {
                    let Some(s) = b.sample(wo, rng.u2(), rng.f32()) else {
                        continue;
                    };
                    check_sample(b, wo, &s);
                    if s.delta {
                        continue;
                    }
                    let expected = b.eval(wo, s.wi) * s.wi.z / s.pdf;
                    assert!(vec_rel_close(s.weight, expected, 1e-4), "{b:?} {s:?}");
                    assert!(rel_close(b.pdf(wo, s.wi), s.pdf, 1e-4), "{b:?} {s:?}");
                }
            }
        }
        let wo = dir(35.0, 10.0);
        let f = fresnel(wo.z, 1.6);
        let Bsdf::Plastic {
            specular_weight, ..
        } = plastic
        else {
            unreachable!()
        };
        let p = plastic_p_specular(f, specular_weight);
        let s = plastic.sample(wo, [0.5, 0.5], 0.0).unwrap();
        assert!(s.delta && rel_close(s.pdf, p, 1e-6));
        assert!(
            vec_rel_close(s.weight, Vec3::splat(0.7 * f / p), 1e-5),
            "{s:?}"
        );
        let (eta, k) = named::conductor("Cu").unwrap();
        let cu = Bsdf::SmoothConductor {
            specular: Vec3::splat(0.5),
            eta,
            k,
        };
        let s = cu.sample(wo, [0.1, 0.2], 0.7).unwrap();
        let expected = 0.5 * super::super::conductor::fresnel_conductor_rgb(wo.z, eta, k);
        assert!(s.delta && s.pdf == 1.0 && vec_rel_close(s.weight, expected, 1e-6));
        assert_eq!(s.wi, reflect_z(wo));
        let thin = Bsdf::ThinDielectric {
            eta: 1.5,
            reflectance: Vec3::new(0.1, 0.2, 0.3),
            transmittance: Vec3::new(0.4, 0.5, 0.6),
        };
        let r = thin.sample(wo, [0.5; 2], 0.0).unwrap();
        assert_eq!((r.wi, r.weight), (reflect_z(wo), Vec3::new(0.1, 0.2, 0.3)));
        let t = thin.sample(wo, [0.5; 2], 0.999).unwrap();
        assert_eq!((t.wi, t.weight), (-wo, Vec3::new(0.4, 0.5, 0.6)));
        assert!(rel_close(r.pdf + t.pdf, 1.0, 1e-6));
        for wo in [wo, -wo, Vec3::new(1.0, 0.0, 0.0)] {
            let n = Bsdf::Null.sample(wo, [0.5; 2], 0.5).unwrap();
            assert_eq!(
                (n.wi, n.weight, n.pdf, n.delta),
                (-wo, Vec3::ONE, 1.0, true)
            );
        }
        let mask = &materials[3];
        let pass = mask.sample(wo, [0.5; 2], 0.6).unwrap();
        assert_eq!((pass.wi, pass.weight, pass.delta), (-wo, Vec3::ONE, true));
        assert!(rel_close(pass.pdf, 0.4, 1e-6));
        assert!(vec_rel_close(
            mask.eval(wo, dir(50.0, 0.0)),
            Vec3::splat(0.6 * 0.7 * FRAC_1_PI),
            1e-6
        ));
        // The tinted dielectric reflects and refracts as the thesis glass, times its tints.
        let glass = Bsdf::Dielectric { eta: 1.5 };
        let tinted = Bsdf::dielectric(1.5, Vec3::splat(0.5), Vec3::new(0.2, 0.4, 0.8));
        for uc in [0.01, 0.9] {
            let (a, b) = (
                glass.sample(wo, [0.5; 2], uc).unwrap(),
                tinted.sample(wo, [0.5; 2], uc).unwrap(),
            );
            let tint = if a.wi.z > 0.0 {
                Vec3::splat(0.5)
            } else {
                Vec3::new(0.2, 0.4, 0.8)
            };
            assert_eq!(
                (a.wi, a.pdf, a.radiance_scale),
                (b.wi, b.pdf, b.radiance_scale)
            );
            assert!(vec_rel_close(b.weight, a.weight * tint, 1e-6));
        }
        assert_eq!(Bsdf::dielectric(1.5, Vec3::ONE, Vec3::ONE), glass);
    }

    /// White furnace: no new BSDF returns more energy than arrives (directional albedo <= 1
    /// within 3 standard errors + 1e-4); the energy-conserving ones return exactly 1 (null,
    /// the `none` conductor, the white thin slab and glass: every sample weighs 1), and white
    /// linear plastic returns 1 within 1% (Mitsuba's internal scattering conserves energy up
    /// to its diffuse-Fresnel fits).
    #[test]
    fn smooth_white_furnace_at_most_one() {
        let mut rng = Rng::new(36);
        let cases: Vec<(Bsdf, Option<f64>, f64)> = vec![
            (Bsdf::Null, Some(1.0), 1e-6),
            (
                Bsdf::SmoothConductor {
                    specular: Vec3::ONE,
                    eta: Vec3::ZERO,
                    k: Vec3::ONE,
                },
                Some(1.0),
                1e-6,
            ),
            (
                Bsdf::ThinDielectric {
                    eta: 1.5,
                    reflectance: Vec3::ONE,
                    transmittance: Vec3::ONE,
                },
                Some(1.0),
                1e-6,
            ),
            (
                Bsdf::plastic(Vec3::ONE, Vec3::ONE, 1.49, false),
                Some(1.0),
                0.01,
            ),
            (Bsdf::plastic(Vec3::ONE, Vec3::ONE, 1.9, true), None, 0.0),
            (
                Bsdf::plastic(Vec3::splat(0.5), Vec3::ONE, 1.3, false),
                None,
                0.0,
            ),
            (
                Bsdf::Mask {
                    opacity: 0.5,
                    nested: Box::new(lambert(1.0)),
                },
                Some(1.0),
                0.01,
            ),
        ];
        for (b, exact, tol) in cases {
            for theta in [0.0, 30.0, 60.0, 80.0, 89.0] {
                let wo = dir(theta, 20.0);
                let (mean, err) = directional_albedo(&b, wo, 20_000, &mut rng);
                for c in 0..3 {
                    assert!(
                        mean[c] <= 1.0 + 3.0 * err[c] + 1e-4,
                        "{b:?} theta={theta}: {} +- {}",
                        mean[c],
                        err[c]
                    );
                    if let Some(x) = exact {
                        assert!(
                            (mean[c] - x).abs() <= tol + 3.0 * err[c],
                            "{b:?} theta={theta}: {} +- {} vs {x}",
                            mean[c],
                            err[c]
                        );
                    }
                }
            }
        }
    }

    /// A direction from Mitsuba's (theta, phi) in degrees, as the reference script builds it.
    fn md(theta: f32, phi: f32) -> Vec3 {
        dir(theta, phi)
    }

    /// Plastic against Mitsuba 3.9.1 (relative 1e-4): `eval` (Mitsuba's includes the cosine)
    /// and `pdf` at two direction pairs, and the specular sample's weight and pdf, for the
    /// default plastic and a coloured nonlinear one of int_ior 1.9. Constants from:
    ///
    /// ```text
    /// b = mi.load_dict({'type': 'plastic'})  # or diffuse_reflectance rgb [0.8, 0.3, 0.1],
    ///                                        # nonlinear True, int_ior 1.9
    /// si.wi = d(20, 0); b.eval(ctx, si, d(50, 180)); b.pdf(...)    # d(theta, phi) in degrees
    /// b.sample(ctx, si, 0.0, [0.5, 0.5])                           # the specular lobe
    /// ```
    /// (`/work/mi-venv/bin/python`, `mi.set_variant('scalar_rgb')`, `si.sh_frame` = +Z).
    #[test]
    fn plastic_matches_mitsuba() {
        let default = Bsdf::plastic(
            Vec3::splat(0.5),
            Vec3::ONE,
            named::dielectric_ior("polypropylene").unwrap() / named::dielectric_ior("air").unwrap(),
            false,
        );
        let coloured = Bsdf::plastic(
            Vec3::new(0.8, 0.3, 0.1),
            Vec3::ONE,
            1.9 / named::dielectric_ior("air").unwrap(),
            true,
        );
        type Case = ((f32, f32), (f32, f32), [f32; 3], f32);
        let check = |b: &Bsdf, cases: &[Case], spec: (f32, f32)| {
            for &(o, i, f_cos, pdf) in cases {
                let (wo, wi) = (md(o.0, o.1), md(i.0, i.1));
                let got = b.eval(wo, wi) * wi.z;
                assert!(
                    vec_rel_close(got, Vec3::from(f_cos), 1e-4),
                    "{got} vs {f_cos:?}"
                );
                assert!(
                    rel_close(b.pdf(wo, wi), pdf, 1e-4),
                    "{} vs {pdf}",
                    b.pdf(wo, wi)
                );
            }
            let s = b.sample(md(20.0, 0.0), [0.5, 0.5], 0.0).unwrap();
            assert!(s.delta);
            assert!(vec_rel_close(s.weight, Vec3::splat(spec.0), 1e-4), "{s:?}");
            assert!(rel_close(s.pdf, spec.1, 1e-4), "{s:?} vs {spec:?}");
        };
        check(
            &default,
            &[
                ((20.0, 0.0), (50.0, 180.0), [0.102_126_84; 3], 0.189_270_17),
                ((70.0, 30.0), (10.0, 90.0), [0.137_781_1; 3], 0.222_803_09),
            ],
            (0.519_467_3, 0.074_951_45),
        );
        check(
            &coloured,
            &[
                (
                    (20.0, 0.0),
                    (50.0, 180.0),
                    [0.093_094_76, 0.017_622_292, 0.004_902_899_7],
                    0.161_457_93,
                ),
                (
                    (70.0, 30.0),
                    (10.0, 90.0),
                    [0.124_922_13, 0.023_647_029, 0.006_579_111],
                    0.181_163_15,
                ),
            ],
            (0.457_943_38, 0.210_882_34),
        );
        // Mitsuba's `fresnel_diffuse_reflectance(1/1.49)` and `(1.49)`.
        assert!(rel_close(
            fresnel_diffuse_reflectance(1.0 / 1.49),
            0.590_732_5,
            1e-5
        ));
        assert!(rel_close(
            fresnel_diffuse_reflectance(1.49),
            0.090_299_96,
            1e-4
        ));
    }

    /// The smooth conductor and the thin dielectric against Mitsuba 3.9.1 (relative 1e-4):
    /// gold's reflected weight at 0, 60 and 85 degrees, `material = none` reflecting 1, and
    /// the thin slab's lobe probabilities at 30 degrees (int_ior bk7, ext_ior air). From
    /// `mi.load_dict({'type': 'conductor', 'material': 'Au'}).sample(ctx, si, 0.5, [0.5,
    /// 0.5])` with `si.wi = d(theta, 0)`, and `{'type': 'thindielectric'}` sampled with
    /// `sample1` 0 and 0.99.
    #[test]
    fn conductor_and_thin_dielectric_match_mitsuba() {
        let (eta, k) = named::conductor("Au").unwrap();
        let au = Bsdf::SmoothConductor {
            specular: Vec3::ONE,
            eta,
            k,
        };
        for (theta, want) in [
            (0.0, [0.966_679_3, 0.802_009_9, 0.324_121_48]),
            (60.0, [0.962_210_4, 0.804_370_8, 0.371_175_17]),
            (85.0, [0.976_087_2, 0.928_589_3, 0.746_859_1]),
        ] {
            let s = au.sample(md(theta, 0.0), [0.5, 0.5], 0.5).unwrap();
            assert!(
                vec_rel_close(s.weight, Vec3::from(want), 1e-4),
                "{theta}: {s:?}"
            );
        }
        let (eta, k) = named::conductor("none").unwrap();
        let mirror = Bsdf::SmoothConductor {
            specular: Vec3::ONE,
            eta,
            k,
        };
        let s = mirror.sample(md(40.0, 0.0), [0.5; 2], 0.5).unwrap();
        assert!(vec_rel_close(s.weight, Vec3::ONE, 1e-6), "{s:?}");
        let thin = Bsdf::ThinDielectric {
            eta: named::dielectric_ior("bk7").unwrap() / named::dielectric_ior("air").unwrap(),
            reflectance: Vec3::ONE,
            transmittance: Vec3::ONE,
        };
        let wo = md(30.0, 0.0);
        let r = thin.sample(wo, [0.5; 2], 0.0).unwrap();
        assert!(
            rel_close(r.pdf, 0.080_739_05, 1e-4) && r.wi == reflect_z(wo),
            "{r:?}"
        );
        let t = thin.sample(wo, [0.5; 2], 0.99).unwrap();
        assert!(rel_close(t.pdf, 0.919_261, 1e-4) && t.wi == -wo, "{t:?}");
        assert_eq!((r.weight, t.weight), (Vec3::ONE, Vec3::ONE));
    }

    /// Spot checks of the named tables: Mitsuba's gold, silver and aluminium (its `rgb`
    /// variants' values, exact to f32), the dielectric names (case-insensitive), numbers,
    /// and the errors for unknown names.
    #[test]
    fn named_tables_spot_checked() {
        let (eta, k) = named::conductor("Au").unwrap();
        assert_eq!(eta, Vec3::new(0.143_035_98, 0.375_307_08, 1.442_045_3));
        assert_eq!(k, Vec3::new(3.982_997, 2.385_556_5, 1.603_359_2));
        let (eta, k) = named::conductor("Ag").unwrap();
        assert_eq!(eta, Vec3::new(0.155_276_2, 0.116_727_956, 0.138_387_64));
        assert_eq!(k, Vec3::new(4.828_354_4, 3.122_222_4, 2.146_901_1));
        let (eta, _) = named::conductor("Al").unwrap();
        assert_eq!(eta.x, 1.657_500_9);
        assert_eq!(named::conductor("none"), Some((Vec3::ZERO, Vec3::ONE)));
        assert!(named::conductor("Unobtainium").is_none());
        assert!(named::conductor_names().contains("Cu, "));
        assert_eq!(named::dielectric_ior("bk7"), Some(1.5046));
        assert_eq!(named::dielectric_ior("BK7"), Some(1.5046));
        assert_eq!(named::dielectric_ior("diamond"), Some(2.419));
        assert_eq!(named::dielectric_ior("water ice"), Some(1.31));
        assert_eq!(named::parse_ior("1.33"), Ok(1.33));
        assert_eq!(named::parse_ior("vacuum"), Ok(1.0));
        let e = named::parse_ior("unobtainium").unwrap_err();
        assert!(
            e.contains("unknown IOR `unobtainium`") && e.contains("bk7"),
            "{e}"
        );
        assert!(named::parse_ior("-1").is_err());
        assert_eq!(named::CONDUCTORS.len(), 71);
    }

    /// The mask passes light through with frequency 1 - opacity (within 4 sigma) and else
    /// samples its nested BSDF with the pdf scaled by the opacity.
    #[test]
    fn mask_passes_through_with_probability_one_minus_opacity() {
        let mut rng = Rng::new(37);
        let opacity = 0.3f32;
        let m = Bsdf::Mask {
            opacity,
            nested: Box::new(lambert(0.5)),
        };
        let wo = dir(40.0, 0.0);
        let n = 20_000;
        let mut through = 0;
        for _ in 0..n {
            let s = m.sample(wo, rng.u2(), rng.f32()).unwrap();
            if s.delta {
                through += 1;
                assert_eq!(s.wi, -wo);
            } else {
                assert!(rel_close(s.pdf, opacity * s.wi.z * FRAC_1_PI, 1e-5));
            }
        }
        let p = 1.0 - f64::from(opacity);
        let freq = f64::from(through) / f64::from(n);
        assert!(
            (freq - p).abs() < 4.0 * (p * (1.0 - p) / f64::from(n)).sqrt(),
            "{freq}"
        );
    }
}
