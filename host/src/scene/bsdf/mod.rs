//! Provides the scattering functions (BSDFs) of tessera's thesis materials —
//! Lambert, energy-conserving modified Phong with optional transparency,
//! Oren–Nayar, perfect mirror, smooth dielectric and a Torrance–Sparrow
//! microfacet conductor — with evaluation, importance sampling, solid-angle
//! pdfs; the named presets of the thesis (section 9) are in
//! [`crate::scene::presets`].
//!
//! # Conventions
//!
//! * **Frame.** All directions are in the local shading frame: unit vectors,
//!   shading normal `+Z`, `cos_theta(w) = w.z`. `wo` points from the surface
//!   towards the viewer, `wi` from the surface towards the light.
//! * **Sidedness.** Every non-delta lobe is one-sided and reflective: `eval`,
//!   `pdf` and `sample` need `wo.z > 0` and `wi.z > 0` (cosines at or below
//!   `1e-9` count as grazing and scatter nothing). Callers wanting two-sided
//!   opaque surfaces flip the frame so that `wo.z > 0`. Only
//!   [`Bsdf::Dielectric`] and the delta transmission of a transparent
//!   [`Bsdf::Phong`] accept `wo.z < 0`.
//! * **Invalid input.** Directions that are not finite or not unit length
//!   (`|len² − 1| > 1e-3`) give zero from `eval`/`pdf` and `None` from
//!   `sample`. Random numbers are clamped to `[0, 1)`; NaN counts as 0.
//!   Non-finite or negative colours and exponents are treated as 0,
//!   exponents are capped at `1e6`, a NaN or non-positive dielectric IOR is
//!   treated as 1 (index-matched) and IORs are clamped to `[1e-3, 1e3]`.
//!   With these rules every output is finite and non-negative.
//! * **Delta lobes** (mirror, glass, Phong transparency) never appear in
//!   `eval`/`pdf`. A delta [`BsdfSample`] has `delta == true`, `pdf` equal to
//!   the discrete probability with which that lobe was chosen, and `weight`
//!   equal to the lobe's energy divided by that probability.
//! * **Refraction** uses radiance transport: the refracted weight is scaled
//!   by `(eta_o / eta_i)²`, the squared ratio of the IOR on `wo`'s side to the
//!   IOR on `wi`'s side (`1/eta²` when entering glass from outside, `eta²`
//!   when leaving it). Importance (adjoint) transport would omit the factor.
//!
//! # Layout
//!
//! This module holds the [`Bsdf`] type and its dispatch; each lobe lives in
//! its own file (`phong`, `oren_nayar`, `conductor`, `dielectric`),
//! the input sanitising and scene-file validation in `sanitize`, and the
//! warps come from [`tessera_sdk::warp`].

use glam::Vec3;
use std::f32::consts::FRAC_1_PI;
use tessera_sdk::warp;

mod conductor;
mod dielectric;
pub mod named;
mod oren_nayar;
mod phong;
mod sanitize;
mod smooth;
#[cfg(test)]
mod tests;

use conductor::{conductor_eval_pdf, fresnel_conductor_rgb};
use dielectric::sample_dielectric;
use oren_nayar::oren_nayar;
use phong::{sample_power_cosine, PhongLobes};
use sanitize::{
    colour, exponent_param, ior, is_unit, random_unit, safe_normalize, unit_interval, COS_EPSILON,
    ONE_MINUS_EPSILON,
};
pub(crate) use smooth::{mean as colour_mean, plastic_specular_weight};

/// `1 / (2 pi)`.
const INV_TWO_PI: f32 = 0.5 * FRAC_1_PI;

/// A material's scattering function (thesis materials).
///
/// Parameters are public and used as given, with the sanitising rules of the
/// module documentation; [`Bsdf::phong`] additionally makes Phong energy
/// conserving and should be preferred over building `Phong` by hand.
#[derive(Debug, Clone, PartialEq)]
pub enum Bsdf {
    /// Ideal diffuse reflector: `f = albedo / pi`.
    Lambert {
        /// Per-channel diffuse reflectance.
        albedo: Vec3,
    },
    /// Energy-conserving modified Phong (Lafortune & Willems 1994):
    /// `f = kd/pi + ks*(n+2)/(2pi)*max(0,cos alpha)^n`, alpha = angle between
    /// `wi` and the mirror direction of `wo`.
    ///
    /// `transparency` t in `[0,1]`: with weight t light passes straight
    /// through (delta transmission `wi = -wo`, weight `t*(1,1,1)`); the Phong
    /// lobe is scaled by `(1-t)`. It is energy conserving when
    /// `kd + ks <= 1` per channel, which [`Bsdf::phong`] enforces.
    Phong {
        /// Diffuse reflectance.
        kd: Vec3,
        /// Specular reflectance.
        ks: Vec3,
        /// Phong exponent `n`.
        shininess: f32,
        /// Fraction `t` of light passing straight through.
        transparency: f32,
    },
    /// Oren–Nayar (qualitative model, sigma in RADIANS, albedo per channel):
    /// `f = albedo/pi * (A + B max(0, cos(phi_i - phi_o)) sin(alpha) tan(beta))`
    /// with `A = 1 - s²/(2(s²+0.33))`, `B = 0.45 s²/(s²+0.09)`. `sigma = 0`
    /// is exactly Lambert.
    OrenNayar {
        /// Per-channel diffuse reflectance.
        albedo: Vec3,
        /// Standard deviation of the facet slope angle, in radians.
        sigma: f32,
    },
    /// Perfect mirror with per-channel reflectance.
    Mirror {
        /// Per-channel reflectance.
        reflectance: Vec3,
    },
    /// Smooth dielectric (glass): Fresnel reflection + refraction, total
    /// internal reflection. `eta` = IOR inside / outside. `wo.z < 0` means
    /// the ray is inside the medium.
    Dielectric {
        /// Relative index of refraction, inside over outside.
        eta: f32,
    },
    /// Torrance–Sparrow microfacet conductor: Blinn–Phong distribution
    /// `D = (e+2)/(2pi) cos^e(theta_h)`, conductor Fresnel with per-channel
    /// complex IOR `(eta, k)`, the classic Torrance–Sparrow V-cavity geometry
    /// term `G = min(1, 2 cos_h cos_o/(wo·h), 2 cos_h cos_i/(wo·h))`,
    /// `f = specular * D*G*F / (4 cos_o cos_i)`.
    Conductor {
        /// Per-channel scale of the specular lobe ("Glanzfarbe").
        specular: Vec3,
        /// Real part of the complex IOR, per channel.
        eta: Vec3,
        /// Imaginary part (extinction coefficient) of the complex IOR.
        k: Vec3,
        /// Blinn exponent `e`.
        exponent: f32,
    },
    // ---- Mitsuba 3's smooth BSDFs (issue 35, `smooth.rs`); keep this block together ----
    /// Mitsuba's smooth `conductor`: a delta reflection of weight
    /// `specular * F_conductor(cos_o, eta + i k)`, front side only. Named metals:
    /// [`named::conductor`]; `eta = 0, k = 1` is a perfect mirror (Mitsuba's `none`).
    SmoothConductor {
        /// Per-channel scale (`specular_reflectance`).
        specular: Vec3,
        /// Real part of the complex IOR relative to the outside, per channel.
        eta: Vec3,
        /// Extinction coefficient, per channel.
        k: Vec3,
    },
    /// Mitsuba's `dielectric` with `specular_reflectance` / `specular_transmittance` tints:
    /// [`Bsdf::Dielectric`]'s sampling (reflection with probability F), the reflected
    /// weight times `reflectance`, the refracted one times `transmittance`.
    /// [`Bsdf::dielectric`] builds a plain `Dielectric` when both tints are white.
    TintedDielectric {
        /// Relative IOR, inside over outside (`int_ior / ext_ior`).
        eta: f32,
        /// Tint of the reflection.
        reflectance: Vec3,
        /// Tint of the refraction.
        transmittance: Vec3,
    },
    /// Mitsuba's `thindielectric`: a thin slab, reflection with probability
    /// `R = 2F/(1+F)` (F of `|cos_o|`, `eta`), else straight transmission `wi = -wo`;
    /// weights `reflectance` and `transmittance`. Both sides alike.
    ThinDielectric {
        /// Relative IOR of the slab (`int_ior / ext_ior`).
        eta: f32,
        /// Tint of the reflection.
        reflectance: Vec3,
        /// Tint of the transmission.
        transmittance: Vec3,
    },
    /// Mitsuba's smooth `plastic`: a delta Fresnel reflection (times `specular`) over a
    /// diffuse base with Mitsuba's internal scattering,
    /// `f = diffuse / (1 - Fdr) * (1 - F(cos_o)) (1 - F(cos_i)) / (eta² pi)` with
    /// `Fdr = fresnel_diffuse_reflectance(1/eta)` (times `diffuse` when `nonlinear`). The
    /// specular lobe is chosen with probability `F sw / (F sw + (1-F)(1-sw))`. Front side
    /// only. Build it with [`Bsdf::plastic`], which computes `specular_weight`.
    Plastic {
        /// `diffuse_reflectance`.
        diffuse: Vec3,
        /// `specular_reflectance` (white by default).
        specular: Vec3,
        /// Relative IOR `int_ior / ext_ior`.
        eta: f32,
        /// Mitsuba's `nonlinear`: account for the diffuse colour in internal scattering.
        nonlinear: bool,
        /// `sw = mean(specular) / (mean(diffuse) + mean(specular))`, over the textures'
        /// means where a texture is bound (as Mitsuba's `m_specular_sampling_weight`).
        specular_weight: f32,
    },
    /// Mitsuba's `null`: light passes straight through (`wi = -wo`, weight 1, a delta
    /// lobe of probability 1); the path tracer counts it as a bounce, as Mitsuba's `path`.
    Null,
    /// Mitsuba's `mask`: with probability `1 - opacity` light passes straight through
    /// (weight 1), else it meets `nested`; `eval`/`pdf` are `opacity` times the nested ones.
    Mask {
        /// Opacity in `[0, 1]`.
        opacity: f32,
        /// The BSDF met with probability `opacity`.
        nested: Box<Bsdf>,
    },
    // ---- end of Mitsuba 3's smooth BSDFs ----
}

/// One direction drawn by [`Bsdf::sample`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BsdfSample {
    /// Sampled unit direction towards the light, local frame.
    pub wi: Vec3,
    /// `f(wo,wi)*|cos wi|/pdf` (the path throughput weight).
    pub weight: Vec3,
    /// Solid-angle pdf of `wi` (including the lobe-selection probability);
    /// for delta samples the discrete probability of the chosen delta lobe.
    pub pdf: f32,
    /// True for delta lobes (mirror, glass, Phong transparency): eval/pdf of
    /// such a wi are 0.
    pub delta: bool,
    /// The radiance scaling `(eta_i/eta_t)²` that `weight` carries across a refracting
    /// interface (1 otherwise). Russian roulette divides it out, as pbrt-v4's `etaScale` and
    /// Mitsuba's `eta`, so a path inside glass is not killed for a factor that the way out
    /// gives back.
    pub radiance_scale: f32,
}

impl Bsdf {
    /// f(wo, wi) without the cosine; 0 for delta parts or when wo/wi are not
    /// in valid hemispheres (both need `z > 0`) or are not unit vectors.
    pub fn eval(&self, wo: Vec3, wi: Vec3) -> Vec3 {
        if !is_unit(wo) || !is_unit(wi) {
            return Vec3::ZERO;
        }
        self.eval_pdf(wo, wi).0
    }

    /// Solid-angle pdf with which `sample` produces wi from wo (non-delta
    /// parts only, including the probability of choosing that lobe).
    ///
    /// Directions the sampler produces but rejects (below the horizon) are
    /// not counted, so the integral over the sphere equals the probability
    /// that `sample` returns a non-delta direction.
    pub fn pdf(&self, wo: Vec3, wi: Vec3) -> f32 {
        if !is_unit(wo) || !is_unit(wi) {
            return 0.0;
        }
        self.eval_pdf(wo, wi).1
    }

    /// Samples wi from two uniform numbers `u` and a third `uc` for the
    /// choice of a delta lobe. None if no valid direction (e.g. wo below
    /// horizon for opaque materials, zero weight).
    ///
    /// Lambert / Oren–Nayar: cosine-weighted. Phong: delta transmission with
    /// probability t, chosen with `uc` (probability 1 if the Phong lobe is
    /// black or `wo` is below the surface), else diffuse vs specular by the
    /// relative max channels of `kd` and `ks`, chosen with `u[0]` (then
    /// rescaled for the lobe: `split_unit`); the specular lobe is sampled around the
    /// mirror direction with pdf `(n+1)/(2pi) cos^n alpha`. Conductor: half
    /// vector from `D(h) cos(theta_h)`. Dielectric: reflection with
    /// probability F (exact Fresnel), else refraction; TIR always reflects.
    /// Non-delta weights are computed as `eval * |cos| / pdf` of the mixture.
    pub fn sample(&self, wo: Vec3, u: [f32; 2], uc: f32) -> Option<BsdfSample> {
        if !is_unit(wo) {
            return None;
        }
        let u = [random_unit(u[0]), random_unit(u[1])];
        let uc = random_unit(uc);
        match *self {
            Bsdf::Lambert { .. } | Bsdf::OrenNayar { .. } => {
                if wo.z <= COS_EPSILON {
                    return None;
                }
                self.finish(wo, warp::square_to_cosine_hemisphere(u))
            }
            Bsdf::Phong {
                kd,
                ks,
                shininess,
                transparency,
            } => {
                let lobes = PhongLobes::new(kd, ks, shininess, transparency);
                if wo.z < -COS_EPSILON {
                    // Seen from behind only the transmission exists.
                    return make_sample(-wo, Vec3::splat(lobes.t), 1.0, true);
                }
                if wo.z <= COS_EPSILON {
                    return None;
                }
                let p_transmit = lobes.p_transmit();
                if uc < p_transmit {
                    return make_sample(-wo, Vec3::splat(lobes.t / p_transmit), p_transmit, true);
                }
                // The diffuse or specular lobe is chosen with u[0], which is then rescaled
                // to [0, 1) within the lobe's share (sample reuse, as for a light's
                // triangle): a stratified 2D point set stays stratified over each lobe,
                // where a separate number would give each lobe a random subset of it.
                let (lobe_u, diffuse) = split_unit(u[0], lobes.p_diffuse);
                let u = [lobe_u, u[1]];
                let wi = if diffuse {
                    warp::square_to_cosine_hemisphere(u)
                } else {
                    sample_power_cosine(reflect_z(wo), lobes.n, u)
                };
                self.finish(wo, wi)
            }
            Bsdf::Mirror { reflectance } => {
                if wo.z <= COS_EPSILON {
                    return None;
                }
                make_sample(reflect_z(wo), colour(reflectance), 1.0, true)
            }
            Bsdf::Dielectric { eta } => sample_dielectric(ior(eta), wo, uc, Vec3::ONE, Vec3::ONE),
            Bsdf::SmoothConductor { .. }
            | Bsdf::TintedDielectric { .. }
            | Bsdf::ThinDielectric { .. }
            | Bsdf::Plastic { .. }
            | Bsdf::Null
            | Bsdf::Mask { .. } => self.sample_smooth(wo, u, uc),
            Bsdf::Conductor { exponent, .. } => {
                if wo.z <= COS_EPSILON {
                    return None;
                }
                let h = conductor::sample_half_vector(exponent_param(exponent), u);
                let wo_h = wo.dot(h);
                if wo_h <= 0.0 {
                    return None;
                }
                self.finish(wo, 2.0 * wo_h * h - wo)
            }
        }
    }

    /// True if every lobe is a delta (mirror, dielectric, fully transparent
    /// Phong or transparent Phong with a black lobe): next-event estimation
    /// is useless.
    pub fn is_pure_delta(&self) -> bool {
        match *self {
            Bsdf::Mirror { .. } | Bsdf::Dielectric { .. } => true,
            Bsdf::SmoothConductor { .. }
            | Bsdf::TintedDielectric { .. }
            | Bsdf::ThinDielectric { .. }
            | Bsdf::Null => true,
            Bsdf::Plastic { .. } => false,
            Bsdf::Mask { ref nested, .. } => nested.is_pure_delta(),
            Bsdf::Phong {
                kd,
                ks,
                shininess,
                transparency,
            } => {
                let lobes = PhongLobes::new(kd, ks, shininess, transparency);
                !lobes.reflective && lobes.t > 0.0
            }
            Bsdf::Lambert { .. } | Bsdf::OrenNayar { .. } | Bsdf::Conductor { .. } => false,
        }
    }

    /// True if the material has a glossy (non-diffuse, non-delta) lobe:
    /// Phong with ks>0 (and transparency < 1), Conductor.
    pub fn is_glossy(&self) -> bool {
        match *self {
            Bsdf::Phong {
                ks, transparency, ..
            } => colour(ks).max_element() > 0.0 && unit_interval(transparency) < 1.0,
            Bsdf::Conductor { .. } => true,
            Bsdf::Mask { ref nested, .. } => nested.is_glossy(),
            _ => false,
        }
    }

    /// True if it can transmit (Dielectric, Phong with transparency > 0, the tinted and thin
    /// dielectrics, null and mask).
    pub fn transmits(&self) -> bool {
        match *self {
            Bsdf::Dielectric { .. } => true,
            Bsdf::TintedDielectric { .. }
            | Bsdf::ThinDielectric { .. }
            | Bsdf::Null
            | Bsdf::Mask { .. } => true,
            Bsdf::Phong { transparency, .. } => unit_interval(transparency) > 0.0,
            _ => false,
        }
    }

    /// Diffuse-ish colour for AOVs: the per-channel fraction of light the
    /// surface scatters at normal incidence — Lambert / Oren–Nayar `albedo`,
    /// Phong `(1-t)(kd+ks) + t`, Mirror `reflectance`, Dielectric white,
    /// Conductor `specular * F(0°)` (so gold looks gold). Finite, `>= 0`.
    pub fn albedo(&self) -> Vec3 {
        match *self {
            Bsdf::Lambert { albedo } | Bsdf::OrenNayar { albedo, .. } => colour(albedo),
            Bsdf::Phong {
                kd,
                ks,
                shininess,
                transparency,
            } => {
                let lobes = PhongLobes::new(kd, ks, shininess, transparency);
                (1.0 - lobes.t) * (lobes.kd + lobes.ks) + Vec3::splat(lobes.t)
            }
            Bsdf::Mirror { reflectance } => colour(reflectance),
            Bsdf::Dielectric { .. } => Vec3::ONE,
            Bsdf::Conductor {
                specular, eta, k, ..
            } => colour(specular) * fresnel_conductor_rgb(1.0, eta, k),
            Bsdf::SmoothConductor { specular, eta, k } => {
                colour(specular) * fresnel_conductor_rgb(1.0, eta, k)
            }
            Bsdf::TintedDielectric { .. } | Bsdf::ThinDielectric { .. } | Bsdf::Null => Vec3::ONE,
            Bsdf::Plastic { diffuse, .. } => colour(diffuse),
            Bsdf::Mask { ref nested, .. } => nested.albedo(),
        }
    }

    /// True if it has a delta reflection that the `mirror` effect switches: a mirror,
    /// Mitsuba's smooth conductor and plastic's coating.
    pub fn reflects_specularly(&self) -> bool {
        match self {
            Bsdf::Mirror { .. } | Bsdf::SmoothConductor { .. } | Bsdf::Plastic { .. } => true,
            Bsdf::Mask { nested, .. } => nested.reflects_specularly(),
            _ => false,
        }
    }

    /// True if the BSDF tells the inside from the outside (a refracting interface): the
    /// kernels then give it a frame whose `+Z` is the outside (the triangle's front), with
    /// `wo.z < 0` inside, instead of one facing the viewer.
    pub fn has_inside(&self) -> bool {
        match self {
            Bsdf::Dielectric { .. } | Bsdf::TintedDielectric { .. } => true,
            Bsdf::Mask { nested, .. } => nested.has_inside(),
            _ => false,
        }
    }

    /// True if some lobe is a delta (mirror-like or pass-through) lobe: the ray tracer follows
    /// it as a chain.
    pub fn has_delta(&self) -> bool {
        match self {
            Bsdf::Plastic { .. } => true,
            Bsdf::Mask { .. } => true,
            Bsdf::Phong { .. } => self.transmits(),
            _ => self.is_pure_delta(),
        }
    }

    /// `(f, pdf)` of the non-delta lobes for unit `wo`, `wi`.
    fn eval_pdf(&self, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
        if wo.z <= COS_EPSILON || wi.z <= COS_EPSILON {
            return (Vec3::ZERO, 0.0);
        }
        let cosine_pdf = wi.z * FRAC_1_PI;
        match *self {
            Bsdf::Lambert { albedo } => (colour(albedo) * FRAC_1_PI, cosine_pdf),
            Bsdf::Phong {
                kd,
                ks,
                shininess,
                transparency,
            } => PhongLobes::new(kd, ks, shininess, transparency).eval_pdf(wo, wi),
            Bsdf::OrenNayar { albedo, sigma } => {
                (oren_nayar(colour(albedo), sigma, wo, wi), cosine_pdf)
            }
            Bsdf::Conductor {
                specular,
                eta,
                k,
                exponent,
            } => conductor_eval_pdf(colour(specular), eta, k, exponent_param(exponent), wo, wi),
            Bsdf::Mirror { .. } | Bsdf::Dielectric { .. } => (Vec3::ZERO, 0.0),
            Bsdf::SmoothConductor { .. }
            | Bsdf::TintedDielectric { .. }
            | Bsdf::ThinDielectric { .. }
            | Bsdf::Null => (Vec3::ZERO, 0.0),
            Bsdf::Plastic { .. } | Bsdf::Mask { .. } => self.eval_pdf_smooth(wo, wi),
        }
    }

    /// Turns a candidate non-delta direction into a sample whose weight and
    /// pdf are exactly those of `eval`/`pdf` for the same direction.
    fn finish(&self, wo: Vec3, wi: Vec3) -> Option<BsdfSample> {
        let wi = safe_normalize(wi)?;
        let (f, pdf) = self.eval_pdf(wo, wi);
        if !(pdf.is_finite() && pdf > 0.0) {
            return None;
        }
        make_sample(wi, f * (wi.z.abs() / pdf), pdf, false)
    }
}

/// Validates and packages a sample; `None` for non-finite or zero results.
fn make_sample(wi: Vec3, weight: Vec3, pdf: f32, delta: bool) -> Option<BsdfSample> {
    if !(wi.is_finite() && weight.is_finite() && pdf.is_finite() && pdf > 0.0) {
        return None;
    }
    let weight = weight.max(Vec3::ZERO);
    if weight.max_element() <= 0.0 {
        return None;
    }
    Some(BsdfSample {
        wi,
        weight,
        pdf,
        delta,
        radiance_scale: 1.0,
    })
}

/// Splits a number `u` in [0, 1) at the probability `p` in [0, 1]: whether `u < p`, and `u`
/// rescaled to [0, 1) within its side (sample reuse: a choice of a lobe that leaves the number
/// usable for the lobe's own sample). Equal steps of `u` on one side stay equal steps.
fn split_unit(u: f32, p: f32) -> (f32, bool) {
    if u < p {
        ((u / p).min(ONE_MINUS_EPSILON), true)
    } else {
        (((u - p) / (1.0 - p)).min(ONE_MINUS_EPSILON), false)
    }
}

/// Mirror direction of `w` about the normal `+Z`.
fn reflect_z(w: Vec3) -> Vec3 {
    Vec3::new(-w.x, -w.y, w.z)
}

/// `max(0, c)^e`, with `0^0 = 0` (the lobe is zero outside its hemisphere).
fn pow_cos(c: f32, e: f32) -> f32 {
    if c > 0.0 {
        c.min(1.0).powf(e)
    } else {
        0.0
    }
}
