//! Provides the rough microfacet BSDFs of Mitsuba 3 with its parameter names,
//! defaults and formulas: `roughconductor` (`src/bsdfs/roughconductor.cpp`),
//! `roughdielectric` (`roughdielectric.cpp`) and `roughplastic`
//! (`roughplastic.cpp`, with its precomputed tables of the rough interface's
//! external transmittance and internal reflectance).
//!
//! Mitsuba's `BSDF::eval` returns `f * |cos θ|` of the sampled direction and
//! names the viewer direction `si.wi`; here `eval` is `f` without the cosine,
//! `wo` is the viewer and `wi` the light (module documentation of [`super`]).
//! Transport is radiance transport: a refraction's weight carries
//! `(eta_o / eta_i)²`, as Mitsuba's `TransportMode::Radiance`.
//!
//! Sampled weights are `eval * |cos| / pdf` of the returned direction (through
//! `Bsdf::finish`). For `roughdielectric` with `sample_visible = false` this
//! differs from Mitsuba's weight, which leaves out the ratio `D(m) / D'(m)` of
//! the true to the widened sampling distribution (Walter's `1.2 - 0.2 sqrt|cos|`):
//! ours is the consistent one.

use glam::Vec3;
use std::f32::consts::FRAC_1_PI;

use super::conductor::fresnel_conductor_rgb;
use super::microfacet::{
    eval_reflectance, eval_transmittance, fresnel_signed, reflect, refract, MicrofacetDistribution,
    MicrofacetType,
};
use super::sanitize::{colour, ior, COS_EPSILON};
use super::{Bsdf, BsdfSample};
use tessera_sdk::warp;

/// Resolution of `roughplastic`'s transmittance table over `cos θ` (Mitsuba's
/// `MI_ROUGH_TRANSMITTANCE_RES`).
pub const ROUGH_TRANSMITTANCE_RES: usize = 64;

/// Mitsuba's `roughplastic`: a diffuse base under a rough dielectric coating
/// (isotropic roughness only, as Mitsuba). Build it with [`RoughPlastic::new`],
/// which precomputes the tables; the fields are for reading.
#[derive(Debug, Clone, PartialEq)]
pub struct RoughPlastic {
    /// The coating's distribution (`alpha_u == alpha_v`).
    pub distribution: MicrofacetDistribution,
    /// Relative IOR `int_ior / ext_ior`, sanitised (not 1).
    pub eta: f32,
    /// Reflectance of the diffuse base.
    pub diffuse_reflectance: Vec3,
    /// Scale of the specular (coating) reflection.
    pub specular_reflectance: Vec3,
    /// Account for the colour shift of internal scattering (`diff / (1 - diff R_i)`
    /// instead of `diff / (1 - R_i)`).
    pub nonlinear: bool,
    /// Probability weight of the specular lobe, `s_mean / (d_mean + s_mean)`.
    specular_sampling_weight: f32,
    /// Rough transmittance of the coating over `cos θ` in `[0, 1]`.
    external_transmittance: [f32; ROUGH_TRANSMITTANCE_RES],
    /// Hemispherical reflectance of the coating from inside.
    internal_reflectance: f32,
}

impl RoughPlastic {
    /// Mitsuba's `roughplastic` with distribution `kind`, roughness `alpha`, relative IOR
    /// `eta = int_ior / ext_ior` (Mitsuba's defaults: Beckmann, 0.1, 1.49 / 1.000277),
    /// `diffuse_reflectance` (0.5), `specular_reflectance` (1) and `nonlinear` (false).
    /// Precomputes Mitsuba's tables (`parameters_changed`): `64 * 32²` visible-normal
    /// samples for the transmittance and `64 * 128²` for the internal reflectance.
    pub fn new(
        kind: MicrofacetType,
        alpha: f32,
        sample_visible: bool,
        eta: f32,
        diffuse_reflectance: Vec3,
        specular_reflectance: Vec3,
        nonlinear: bool,
    ) -> RoughPlastic {
        let distribution = MicrofacetDistribution::new(kind, alpha, alpha, sample_visible);
        let mut eta = ior(eta);
        if eta == 1.0 {
            // An index-matched coating has no reflection; Mitsuba refuses it, and the
            // loader does too. Nudged so that every term stays finite.
            eta = 1.0 + 1e-4;
        }
        let diffuse_reflectance = colour(diffuse_reflectance);
        let specular_reflectance = colour(specular_reflectance);
        let mean = |c: Vec3| (c.x + c.y + c.z) / 3.0;
        let (d_mean, s_mean) = (mean(diffuse_reflectance), mean(specular_reflectance));
        let specular_sampling_weight = if d_mean + s_mean > 0.0 {
            s_mean / (d_mean + s_mean)
        } else {
            0.5
        };
        let table_distr =
            MicrofacetDistribution::new(kind, distribution.alpha_u, distribution.alpha_u, true);
        let wi: Vec<Vec3> = (0..ROUGH_TRANSMITTANCE_RES)
            .map(|j| {
                let mu = (j as f32 / (ROUGH_TRANSMITTANCE_RES - 1) as f32).max(1e-6);
                Vec3::new((1.0 - mu * mu).sqrt(), 0.0, mu)
            })
            .collect();
        let mut external_transmittance = [0.0; ROUGH_TRANSMITTANCE_RES];
        for (t, v) in
            external_transmittance
                .iter_mut()
                .zip(eval_transmittance(&table_distr, &wi, eta))
        {
            *t = v.clamp(0.0, 1.0);
        }
        let r = eval_reflectance(&table_distr, &wi, 1.0 / eta);
        let mean_r: f32 =
            r.iter().zip(&wi).map(|(r, w)| r * w.z).sum::<f32>() / ROUGH_TRANSMITTANCE_RES as f32;
        let internal_reflectance = (mean_r * 2.0).clamp(0.0, 1.0);
        RoughPlastic {
            distribution,
            eta,
            diffuse_reflectance,
            specular_reflectance,
            nonlinear,
            specular_sampling_weight,
            external_transmittance,
            internal_reflectance,
        }
    }

    /// The coating's transmittance at `cos θ` (linear interpolation in the table).
    fn transmittance(&self, cos_theta: f32) -> f32 {
        let size = ROUGH_TRANSMITTANCE_RES;
        let x = cos_theta.clamp(0.0, 1.0) * (size - 1) as f32;
        let index = (x as usize).min(size - 2);
        let (v0, v1) = (
            self.external_transmittance[index],
            self.external_transmittance[index + 1],
        );
        v0 + (v1 - v0) * (x - index as f32)
    }

    /// The probability of sampling the specular lobe from `wo`.
    fn specular_probability(&self, cos_o: f32) -> f32 {
        let t_o = self.transmittance(cos_o);
        let ps = (1.0 - t_o) * self.specular_sampling_weight;
        let pd = t_o * (1.0 - self.specular_sampling_weight);
        if ps + pd > 0.0 {
            ps / (ps + pd)
        } else {
            0.5
        }
    }

    /// `(f, pdf)` for `wo.z, wi.z > COS_EPSILON`.
    pub(super) fn eval_pdf(&self, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
        let distr = &self.distribution;
        let (cos_o, cos_i) = (wo.z, wi.z);
        let Some(h) = (wo + wi).try_normalize() else {
            return (Vec3::ZERO, 0.0);
        };
        let d = distr.eval(h);
        let g1_o = distr.smith_g1(wo, h);
        let p_spec = self.specular_probability(cos_o);
        let spec_pdf = if distr.sample_visible {
            d * g1_o / (4.0 * cos_o)
        } else {
            distr.pdf(wo, h) / (4.0 * wi.dot(h))
        };
        let pdf = p_spec * spec_pdf + (1.0 - p_spec) * warp::cosine_hemisphere_pdf(cos_i);
        let (f, _, _) = fresnel_signed(wo.dot(h), self.eta);
        let g = distr.smith_g1(wi, h) * g1_o;
        let spec = self.specular_reflectance * (f * d * g / (4.0 * cos_o * cos_i));
        let diff = self.diffuse_reflectance;
        let diff = if self.nonlinear {
            diff / (Vec3::ONE - diff * self.internal_reflectance)
        } else {
            diff / (1.0 - self.internal_reflectance)
        };
        let t = self.transmittance(cos_o) * self.transmittance(cos_i);
        let value = spec + diff * (FRAC_1_PI / (self.eta * self.eta) * t);
        (value, pdf)
    }

    /// A candidate direction: the specular lobe with its probability, chosen with `uc`,
    /// else cosine-weighted.
    pub(super) fn sample_direction(&self, wo: Vec3, u: [f32; 2], uc: f32) -> Option<Vec3> {
        if uc < self.specular_probability(wo.z) {
            let (m, pdf) = self.distribution.sample(wo, u);
            (pdf > 0.0).then(|| reflect(wo, m))
        } else {
            Some(warp::square_to_cosine_hemisphere(u))
        }
    }

    /// The diffuse colour of AOVs: the base's reflectance.
    pub(super) fn albedo(&self) -> Vec3 {
        self.diffuse_reflectance
    }
}

/// `(f, pdf)` of `roughconductor` for `wo.z, wi.z > COS_EPSILON`.
pub(super) fn conductor_eval_pdf(
    distr: &MicrofacetDistribution,
    eta: Vec3,
    k: Vec3,
    specular: Vec3,
    wo: Vec3,
    wi: Vec3,
) -> (Vec3, f32) {
    let Some(h) = (wo + wi).try_normalize() else {
        return (Vec3::ZERO, 0.0);
    };
    if !(wo.dot(h) > 0.0 && wi.dot(h) > 0.0) {
        return (Vec3::ZERO, 0.0);
    }
    let d = distr.eval(h);
    if d == 0.0 {
        return (Vec3::ZERO, 0.0);
    }
    let g1_o = distr.smith_g1(wo, h);
    let pdf = if distr.sample_visible {
        d * g1_o / (4.0 * wo.z)
    } else {
        distr.pdf(wo, h) / (4.0 * wi.dot(h))
    };
    let g = g1_o * distr.smith_g1(wi, h);
    let f = fresnel_conductor_rgb(wo.dot(h), eta, k);
    (colour(specular) * f * (d * g / (4.0 * wo.z * wi.z)), pdf)
}

/// A candidate direction of `roughconductor` (visible or all normals, reflected).
pub(super) fn conductor_sample_direction(
    distr: &MicrofacetDistribution,
    wo: Vec3,
    u: [f32; 2],
) -> Option<Vec3> {
    let (m, pdf) = distr.sample(wo, u);
    (pdf > 0.0).then(|| reflect(wo, m))
}

/// Walter's widening of the sampling roughness when not sampling visible normals.
fn dielectric_sampling(distr: &MicrofacetDistribution, cos_o: f32) -> MicrofacetDistribution {
    if distr.sample_visible {
        *distr
    } else {
        distr.scaled(1.2 - 0.2 * cos_o.abs().sqrt())
    }
}

/// `(f, pdf)` of `roughdielectric` (both sides; `wo.z < 0` is inside), radiance transport.
pub(super) fn dielectric_eval_pdf(
    distr: &MicrofacetDistribution,
    eta: f32,
    reflectance: Vec3,
    transmittance: Vec3,
    wo: Vec3,
    wi: Vec3,
) -> (Vec3, f32) {
    let eta = ior(eta);
    let (cos_o, cos_i) = (wo.z, wi.z);
    if cos_o.abs() <= COS_EPSILON || cos_i.abs() <= COS_EPSILON {
        return (Vec3::ZERO, 0.0);
    }
    let reflected = cos_o * cos_i > 0.0;
    let eta_rel = if cos_o > 0.0 { eta } else { 1.0 / eta };
    let Some(m) = (wo + wi * if reflected { 1.0 } else { eta_rel }).try_normalize() else {
        return (Vec3::ZERO, 0.0);
    };
    let m = if m.z < 0.0 { -m } else { m };
    let (o_m, i_m) = (wo.dot(m), wi.dot(m));
    // Micro- and macro-surface must agree on the side (as smith_g1 checks).
    if !(o_m * cos_o > 0.0 && i_m * cos_i > 0.0) {
        return (Vec3::ZERO, 0.0);
    }
    let d = distr.eval(m);
    let (f, _, _) = fresnel_signed(o_m, eta);
    let g = distr.g(wo, wi, m);
    let sample_distr = dielectric_sampling(distr, cos_o);
    let prob = sample_distr.pdf(wo * cos_o.signum(), m);
    if reflected {
        let value = colour(reflectance) * (f * d * g / (4.0 * cos_o.abs() * cos_i.abs()));
        (value, prob * f * (1.0 / (4.0 * i_m)).abs())
    } else {
        let denom = o_m + eta_rel * i_m;
        let denom2 = denom * denom;
        // Mitsuba's `(1/eta)² (1-F) D G eta² (o·m)(i·m) / (cos_o denom²)`: the radiance
        // scaling (1/eta)² cancels the eta² of the Jacobian.
        let value = colour(transmittance)
            * ((1.0 - f) * d * g * (o_m * i_m).abs() / (cos_o.abs() * cos_i.abs() * denom2));
        let dwh_dwi = eta_rel * eta_rel * i_m / denom2;
        (value, prob * (1.0 - f) * dwh_dwi.abs())
    }
}

/// A candidate direction of `roughdielectric` and whether it refracts: reflection with
/// probability `F(wo·m)`, chosen with `uc`.
pub(super) fn dielectric_sample_direction(
    distr: &MicrofacetDistribution,
    eta: f32,
    wo: Vec3,
    u: [f32; 2],
    uc: f32,
) -> Option<(Vec3, f32)> {
    let eta = ior(eta);
    let cos_o = wo.z;
    if cos_o.abs() <= COS_EPSILON {
        return None;
    }
    let sample_distr = dielectric_sampling(distr, cos_o);
    let (m, pdf) = sample_distr.sample(wo * cos_o.signum(), u);
    // A normal facing away from wo (possible when all normals are sampled) scatters nothing
    // (Mitsuba's G1(wo, m) = 0): the pdf leaves it out.
    if !(pdf > 0.0 && wo.dot(m) * cos_o > 0.0) {
        return None;
    }
    let (f, cos_t, eta_ti) = fresnel_signed(wo.dot(m), eta);
    if uc < f {
        let wi = reflect(wo, m);
        (wi.z * cos_o > 0.0).then_some((wi, 1.0))
    } else {
        let wi = refract(wo, m, cos_t, eta_ti);
        (wi.z * cos_o < 0.0).then_some((wi, eta_ti * eta_ti))
    }
}

impl Bsdf {
    /// The rough lobes' sample (a candidate direction, then `finish`), `None` for others.
    pub(super) fn sample_rough(&self, wo: Vec3, u: [f32; 2], uc: f32) -> Option<BsdfSample> {
        match self {
            Bsdf::RoughConductor { distribution, .. } => {
                if wo.z <= COS_EPSILON {
                    return None;
                }
                let wi = conductor_sample_direction(distribution, wo, u)?;
                self.finish(wo, wi)
            }
            Bsdf::RoughDielectric {
                distribution, eta, ..
            } => {
                let (wi, scale) = dielectric_sample_direction(distribution, *eta, wo, u, uc)?;
                self.finish(wo, wi).map(|s| BsdfSample {
                    radiance_scale: scale,
                    ..s
                })
            }
            Bsdf::RoughPlastic(p) => {
                if wo.z <= COS_EPSILON {
                    return None;
                }
                let wi = p.sample_direction(wo, u, uc)?;
                self.finish(wo, wi)
            }
            _ => None,
        }
    }
}
