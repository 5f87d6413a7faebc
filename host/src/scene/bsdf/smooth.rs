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
                let fdr = fresnel_diffuse_reflectance(1.0 / eta);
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
