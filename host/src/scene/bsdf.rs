//! Provides the scattering functions (BSDFs) of tessera's thesis materials —
//! Lambert, energy-conserving modified Phong with optional transparency,
//! Oren–Nayar, perfect mirror, smooth dielectric and a Torrance–Sparrow
//! microfacet conductor — with evaluation, importance sampling, solid-angle
//! pdfs and the named presets of the thesis (section 9).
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

use glam::Vec3;
use std::f32::consts::{FRAC_1_PI, FRAC_PI_2, FRAC_PI_4, PI};

/// `1 / (2 pi)`.
const INV_TWO_PI: f32 = 0.5 * FRAC_1_PI;
/// Cosines at or below this are grazing: no scattering (keeps `1/cos` finite).
const COS_EPSILON: f32 = 1e-9;
/// Allowed deviation of `|w|²` from 1 for a direction to count as unit length.
const UNIT_TOLERANCE: f32 = 1e-3;
/// Largest Phong / Blinn exponent used; larger (or infinite) values are capped.
const MAX_EXPONENT: f32 = 1e6;
/// Smallest dielectric IOR used.
const MIN_IOR: f32 = 1e-3;
/// Largest dielectric IOR used.
const MAX_IOR: f32 = 1e3;
/// Largest conductor `eta` / `k` used (keeps the Fresnel terms finite).
const MAX_CONDUCTOR_PARAM: f32 = 1e4;
/// Largest `f32` below 1.
const ONE_MINUS_EPSILON: f32 = 1.0 - f32::EPSILON * 0.5;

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
}

impl Bsdf {
    /// Energy-conserving Phong constructor used by the presets.
    ///
    /// Negative or non-finite colour channels become 0. If the largest
    /// channel of `kd + ks` exceeds 1, both `kd` and `ks` are divided by it,
    /// so `kd + ks <= 1` per channel and the lobe never reflects more than it
    /// receives (the hue is kept). `shininess` is sanitised to `[0, 1e6]` and
    /// `transparency` clamped to `[0, 1]` (NaN becomes 0).
    pub fn phong(kd: Vec3, ks: Vec3, shininess: f32, transparency: f32) -> Self {
        let kd = colour(kd);
        let ks = colour(ks);
        let max_sum = (kd + ks).max_element();
        let (kd, ks) = if max_sum > 1.0 {
            (kd / max_sum, ks / max_sum)
        } else {
            (kd, ks)
        };
        Bsdf::Phong {
            kd,
            ks,
            shininess: exponent_param(shininess),
            transparency: unit_interval(transparency),
        }
    }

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

    /// Samples wi from two uniform numbers `u` and a third `uc` for lobe
    /// selection. None if no valid direction (e.g. wo below horizon for
    /// opaque materials, zero weight).
    ///
    /// Lambert / Oren–Nayar: cosine-weighted. Phong: delta transmission with
    /// probability t (probability 1 if the Phong lobe is black or `wo` is
    /// below the surface), else diffuse vs specular by the relative max
    /// channels of `kd` and `ks`; the specular lobe is sampled around the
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
                self.finish(wo, sample_cosine_hemisphere(u))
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
                // Reuse uc for the diffuse/specular choice.
                let uc = (uc - p_transmit) / (1.0 - p_transmit);
                let wi = if uc < lobes.p_diffuse {
                    sample_cosine_hemisphere(u)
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
            Bsdf::Dielectric { eta } => sample_dielectric(ior(eta), wo, uc),
            Bsdf::Conductor { exponent, .. } => {
                if wo.z <= COS_EPSILON {
                    return None;
                }
                let e = exponent_param(exponent);
                let cos_h = u[0].powf(1.0 / (e + 2.0));
                let sin_h = (1.0 - cos_h * cos_h).max(0.0).sqrt();
                let (sin_phi, cos_phi) = (2.0 * PI * u[1]).sin_cos();
                let h = Vec3::new(sin_h * cos_phi, sin_h * sin_phi, cos_h);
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
            _ => false,
        }
    }

    /// True if it can transmit (Dielectric, Phong with transparency > 0).
    pub fn transmits(&self) -> bool {
        match *self {
            Bsdf::Dielectric { .. } => true,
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

/// Named presets with the thesis's parameters (thesis section 9):
///
/// * `"phong"`: `Bsdf::phong(kd (0.5,0.2,0.7), ks (1,1,1), 64, 0)`; since
///   `kd + ks` peaks at 1.7 both are scaled by `1/1.7`.
/// * `"gold"`: Conductor, specular ("Glanzfarbe") 0.8, eta (0.16,0.4,1.6),
///   k (4.4,2.5,1.9), Blinn exponent 500.
/// * `"oren-nayar"` (also `"oren_nayar"`, `"orennayar"`): albedo
///   (0.8,0.4,0.4), sigma 80 degrees.
/// * `"glass"` / `"fresnel"`: Dielectric eta 1.4.
/// * `"mirror"`: reflectance (1,1,1).
/// * `"lambert"` / `"grey"` (also `"gray"`): albedo 0.8.
///
/// Names are matched case-insensitively; unknown names give `None`.
/// The preset names [`preset`] knows (without aliases).
pub const PRESETS: &[&str] = &[
    "lambert",
    "grey",
    "phong",
    "gold",
    "oren-nayar",
    "fresnel",
    "glass",
    "mirror",
];

impl Bsdf {
    /// Why the parameters are unusable, if they are (non-finite or out-of-range values from a
    /// scene file); `None` when they are fine.
    pub fn validate(&self) -> Option<String> {
        let colour = |name: &str, c: Vec3| {
            (!c.is_finite() || c.min_element() < 0.0)
                .then(|| format!("`{name}` must be finite and non-negative"))
        };
        match self {
            Bsdf::Lambert { albedo } => colour("color", *albedo),
            Bsdf::Phong {
                kd,
                ks,
                shininess,
                transparency,
            } => colour("diffuse", *kd)
                .or_else(|| colour("specular", *ks))
                .or_else(|| {
                    (!(*shininess >= 0.0 && *shininess <= 1e6))
                        .then(|| "`shininess` must be in 0..=1e6".to_string())
                })
                .or_else(|| {
                    (!(0.0..=1.0).contains(transparency))
                        .then(|| "`transparency` must be in 0..=1".to_string())
                }),
            Bsdf::OrenNayar { albedo, sigma } => colour("color", *albedo).or_else(|| {
                (!(0.0..=std::f32::consts::FRAC_PI_2 + 1e-6).contains(sigma))
                    .then(|| "`sigma` must be in 0..=90 degrees".to_string())
            }),
            Bsdf::Mirror { reflectance } => colour("reflectance", *reflectance),
            Bsdf::Dielectric { eta } => {
                (!(*eta > 0.0 && *eta <= 100.0)).then(|| "`ior` must be in (0, 100]".to_string())
            }
            Bsdf::Conductor {
                specular,
                eta,
                k,
                exponent,
            } => colour("specular", *specular)
                .or_else(|| colour("eta", *eta))
                .or_else(|| colour("k", *k))
                .or_else(|| {
                    (!(*exponent >= 0.0 && *exponent <= 1e6))
                        .then(|| "`exponent` must be in 0..=1e6".to_string())
                }),
        }
    }
}

/// A material of the thesis test set by name (see the list above).
pub fn preset(name: &str) -> Option<Bsdf> {
    let bsdf = match name.trim().to_ascii_lowercase().as_str() {
        "phong" => Bsdf::phong(Vec3::new(0.5, 0.2, 0.7), Vec3::ONE, 64.0, 0.0),
        "gold" => Bsdf::Conductor {
            specular: Vec3::splat(0.8),
            eta: Vec3::new(0.16, 0.4, 1.6),
            k: Vec3::new(4.4, 2.5, 1.9),
            exponent: 500.0,
        },
        "oren-nayar" | "oren_nayar" | "orennayar" => Bsdf::OrenNayar {
            albedo: Vec3::new(0.8, 0.4, 0.4),
            sigma: 80.0_f32.to_radians(),
        },
        "glass" | "fresnel" => Bsdf::Dielectric { eta: 1.4 },
        "mirror" => Bsdf::Mirror {
            reflectance: Vec3::ONE,
        },
        "lambert" | "grey" | "gray" => Bsdf::Lambert {
            albedo: Vec3::splat(0.8),
        },
        _ => return None,
    };
    Some(bsdf)
}

/// Sanitised Phong parameters and lobe-selection probabilities.
struct PhongLobes {
    kd: Vec3,
    ks: Vec3,
    n: f32,
    t: f32,
    /// Probability of the diffuse lobe among the two reflective lobes.
    p_diffuse: f32,
    /// Whether the reflective part can scatter at all.
    reflective: bool,
}

impl PhongLobes {
    fn new(kd: Vec3, ks: Vec3, shininess: f32, transparency: f32) -> Self {
        let kd = colour(kd);
        let ks = colour(ks);
        let t = unit_interval(transparency);
        let wd = kd.max_element();
        let ws = ks.max_element();
        let sum = wd + ws;
        PhongLobes {
            kd,
            ks,
            n: exponent_param(shininess),
            t,
            p_diffuse: if sum > 0.0 { wd / sum } else { 0.0 },
            reflective: t < 1.0 && sum > 0.0,
        }
    }

    /// Probability of choosing the delta transmission when `wo.z > 0`.
    fn p_transmit(&self) -> f32 {
        if self.reflective {
            self.t
        } else if self.t > 0.0 {
            1.0
        } else {
            0.0
        }
    }

    /// `(f, pdf)` for `wo.z > 0`, `wi.z > 0`.
    fn eval_pdf(&self, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
        if !self.reflective {
            return (Vec3::ZERO, 0.0);
        }
        // Symmetric in wo and wi (bit-exactly), hence reciprocal.
        let lobe = pow_cos(wi.dot(reflect_z(wo)), self.n);
        let keep = 1.0 - self.t;
        let f = keep * (self.kd * FRAC_1_PI + self.ks * ((self.n + 2.0) * INV_TWO_PI * lobe));
        let pdf = keep
            * (self.p_diffuse * wi.z * FRAC_1_PI
                + (1.0 - self.p_diffuse) * (self.n + 1.0) * INV_TWO_PI * lobe);
        (f, pdf)
    }
}

/// Qualitative Oren–Nayar for `wo.z, wi.z > 0`.
fn oren_nayar(albedo: Vec3, sigma: f32, wo: Vec3, wi: Vec3) -> Vec3 {
    let sigma = if sigma.is_finite() { sigma } else { 0.0 };
    let s2 = sigma * sigma;
    let a = 1.0 - s2 / (2.0 * (s2 + 0.33));
    let b = 0.45 * s2 / (s2 + 0.09);
    let cos_i = wi.z.min(1.0);
    let cos_o = wo.z.min(1.0);
    let sin_i = (1.0 - cos_i * cos_i).max(0.0).sqrt();
    let sin_o = (1.0 - cos_o * cos_o).max(0.0).sqrt();
    let sin_product = sin_i * sin_o;
    let cos_dphi = if sin_product > 1e-12 {
        ((wi.x * wo.x + wi.y * wo.y) / sin_product).clamp(0.0, 1.0)
    } else {
        0.0
    };
    // alpha = max(theta_i, theta_o), beta = min(theta_i, theta_o).
    let (sin_alpha, tan_beta) = if cos_i > cos_o {
        (sin_o, sin_i / cos_i)
    } else {
        (sin_i, sin_o / cos_o)
    };
    albedo * (FRAC_1_PI * (a + b * cos_dphi * sin_alpha * tan_beta))
}

/// Torrance–Sparrow conductor `(f, pdf)` for `wo.z, wi.z > 0`.
fn conductor_eval_pdf(
    specular: Vec3,
    eta: Vec3,
    k: Vec3,
    e: f32,
    wo: Vec3,
    wi: Vec3,
) -> (Vec3, f32) {
    let Some(h) = safe_normalize(wo + wi) else {
        return (Vec3::ZERO, 0.0);
    };
    let cos_h = h.z;
    // wo·h == wi·h mathematically; averaging keeps eval bit-exactly reciprocal.
    let wo_h = 0.5 * (wo.dot(h) + wi.dot(h));
    if cos_h <= 0.0 || wo_h <= COS_EPSILON {
        return (Vec3::ZERO, 0.0);
    }
    let d = (e + 2.0) * INV_TWO_PI * pow_cos(cos_h, e);
    let g = (2.0 * cos_h * wo.z.min(wi.z) / wo_h).min(1.0);
    let fresnel = fresnel_conductor_rgb(wo_h, eta, k);
    let f = specular * fresnel * (d * g / (4.0 * wo.z * wi.z));
    let pdf = d * cos_h / (4.0 * wo_h);
    (f, pdf)
}

/// Smooth dielectric sampling; `eta` already sanitised.
fn sample_dielectric(eta: f32, wo: Vec3, uc: f32) -> Option<BsdfSample> {
    if wo.z.abs() <= COS_EPSILON {
        return None;
    }
    let entering = wo.z > 0.0;
    // Relative IOR eta_t / eta_i of the interface as seen from wo's side.
    let eta_rel = if entering { eta } else { 1.0 / eta };
    let cos_o = wo.z.abs();
    match fresnel_dielectric(cos_o, eta_rel) {
        None => make_sample(reflect_z(wo), Vec3::ONE, 1.0, true),
        Some((fresnel, cos_t)) => {
            if uc < fresnel {
                make_sample(reflect_z(wo), Vec3::ONE, fresnel, true)
            } else {
                let normal = Vec3::new(0.0, 0.0, wo.z.signum());
                let wi = -wo / eta_rel + normal * (cos_o / eta_rel - cos_t);
                let wi = safe_normalize(wi)?;
                // (1-F)/(1-F) times the radiance scaling (eta_o/eta_i)².
                let scale = 1.0 / (eta_rel * eta_rel);
                make_sample(wi, Vec3::splat(scale), 1.0 - fresnel, true)
            }
        }
    }
}

/// Exact unpolarised dielectric Fresnel reflectance for light arriving with
/// cosine `cos_i` at an interface of relative IOR `eta = eta_t / eta_i`.
/// Returns `Some((F, cos_t))`, or `None` for total internal reflection.
fn fresnel_dielectric(cos_i: f32, eta: f32) -> Option<(f32, f32)> {
    let cos_i = if cos_i.is_nan() {
        0.0
    } else {
        cos_i.clamp(0.0, 1.0)
    };
    let eta2 = eta * eta;
    // cos²t = 1 - sin²i/eta², written to stay exact for eta = 1 at grazing.
    let cos2_t = (eta2 - 1.0 + cos_i * cos_i) / eta2;
    if cos2_t.is_nan() || cos2_t <= 0.0 {
        return None;
    }
    let cos_t = cos2_t.sqrt().min(1.0);
    let r_parallel = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let r_perpendicular = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    let fresnel = 0.5 * (r_parallel * r_parallel + r_perpendicular * r_perpendicular);
    Some((finite_clamp01(fresnel), cos_t))
}

/// Per-channel conductor Fresnel reflectance.
fn fresnel_conductor_rgb(cos_i: f32, eta: Vec3, k: Vec3) -> Vec3 {
    Vec3::new(
        fresnel_conductor(cos_i, eta.x, k.x),
        fresnel_conductor(cos_i, eta.y, k.y),
        fresnel_conductor(cos_i, eta.z, k.z),
    )
}

/// Exact unpolarised Fresnel reflectance of a conductor with complex IOR
/// `eta + i k` (relative to the outside medium), in `[0, 1]`.
fn fresnel_conductor(cos_i: f32, eta: f32, k: f32) -> f32 {
    let c = if cos_i.is_nan() {
        0.0
    } else {
        cos_i.clamp(0.0, 1.0)
    };
    let eta = conductor_param(eta);
    let k = conductor_param(k);
    let cos2 = c * c;
    let sin2 = 1.0 - cos2;
    let eta2 = eta * eta;
    let k2 = k * k;
    let t0 = eta2 - k2 - sin2;
    let a2_plus_b2 = (t0 * t0 + 4.0 * eta2 * k2).sqrt();
    let t1 = a2_plus_b2 + cos2;
    let a = (0.5 * (a2_plus_b2 + t0)).max(0.0).sqrt();
    let t2 = 2.0 * c * a;
    let rs = ratio_or_one(t1 - t2, t1 + t2);
    let t3 = cos2 * a2_plus_b2 + sin2 * sin2;
    let t4 = t2 * sin2;
    let rp = rs * ratio_or_one(t3 - t4, t3 + t4);
    finite_clamp01(0.5 * (rp + rs))
}

/// `num / den`, or 1 (full reflection) for a vanishing denominator.
fn ratio_or_one(num: f32, den: f32) -> f32 {
    if den > 1e-30 {
        num / den
    } else {
        1.0
    }
}

/// Cosine-weighted hemisphere direction (concentric disk mapping).
fn sample_cosine_hemisphere(u: [f32; 2]) -> Vec3 {
    let dx = 2.0 * u[0] - 1.0;
    let dy = 2.0 * u[1] - 1.0;
    let (r, phi) = if dx == 0.0 && dy == 0.0 {
        (0.0, 0.0)
    } else if dx.abs() > dy.abs() {
        (dx, FRAC_PI_4 * (dy / dx))
    } else {
        (dy, FRAC_PI_2 - FRAC_PI_4 * (dx / dy))
    };
    let (sin_phi, cos_phi) = phi.sin_cos();
    let x = r * cos_phi;
    let y = r * sin_phi;
    Vec3::new(x, y, (1.0 - x * x - y * y).max(0.0).sqrt())
}

/// Direction around unit `axis` with pdf `(n+1)/(2pi) cos^n(angle to axis)`.
fn sample_power_cosine(axis: Vec3, n: f32, u: [f32; 2]) -> Vec3 {
    let cos_a = u[0].powf(1.0 / (n + 1.0));
    let sin_a = (1.0 - cos_a * cos_a).max(0.0).sqrt();
    let (sin_phi, cos_phi) = (2.0 * PI * u[1]).sin_cos();
    let (t, b) = orthonormal_basis(axis);
    t * (sin_a * cos_phi) + b * (sin_a * sin_phi) + axis * cos_a
}

/// Two unit vectors completing unit `n` to an orthonormal basis
/// (Duff et al. 2017; no assertion on exact normalisation).
fn orthonormal_basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = if n.z >= 0.0 { 1.0 } else { -1.0 };
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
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
    })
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

/// Finite and unit length within [`UNIT_TOLERANCE`].
fn is_unit(w: Vec3) -> bool {
    w.is_finite() && (w.length_squared() - 1.0).abs() <= UNIT_TOLERANCE
}

/// Normalises `v`, or `None` if it is (nearly) zero or not finite.
fn safe_normalize(v: Vec3) -> Option<Vec3> {
    let len2 = v.length_squared();
    if len2.is_finite() && len2 > 1e-30 {
        Some(v / len2.sqrt())
    } else {
        None
    }
}

/// Non-negative finite value or 0.
fn non_negative(x: f32) -> f32 {
    if x.is_finite() && x > 0.0 {
        x
    } else {
        0.0
    }
}

/// Colour with every non-finite or negative channel replaced by 0.
fn colour(c: Vec3) -> Vec3 {
    Vec3::new(non_negative(c.x), non_negative(c.y), non_negative(c.z))
}

/// Phong / Blinn exponent in `[0, MAX_EXPONENT]` (`+inf` is capped).
fn exponent_param(e: f32) -> f32 {
    if e.is_nan() {
        0.0
    } else {
        e.clamp(0.0, MAX_EXPONENT)
    }
}

/// Conductor `eta` / `k` in `[0, MAX_CONDUCTOR_PARAM]`, NaN as 0.
fn conductor_param(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(0.0, MAX_CONDUCTOR_PARAM)
    }
}

/// Dielectric IOR in `[MIN_IOR, MAX_IOR]`; NaN or non-positive becomes 1.
fn ior(eta: f32) -> f32 {
    if eta.is_nan() || eta <= 0.0 {
        1.0
    } else {
        eta.clamp(MIN_IOR, MAX_IOR)
    }
}

/// Clamp to `[0, 1]`, NaN as 0.
fn unit_interval(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(0.0, 1.0)
    }
}

/// Clamp to `[0, 1]`, NaN as 1 (used for reflectances).
fn finite_clamp01(x: f32) -> f32 {
    if x.is_nan() {
        1.0
    } else {
        x.clamp(0.0, 1.0)
    }
}

/// Random number in `[0, 1)`, NaN as 0.
fn random_unit(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(0.0, ONE_MINUS_EPSILON)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI as PI64;

    /// SplitMix64: small deterministic generator for reproducible tests.
    struct Rng(u64);

    impl Rng {
        fn new(seed: u64) -> Self {
            Rng(seed)
        }

        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        }

        fn f32(&mut self) -> f32 {
            (self.next_u64() >> 40) as f32 * (1.0 / 16_777_216.0)
        }

        fn u2(&mut self) -> [f32; 2] {
            [self.f32(), self.f32()]
        }
    }

    /// Unit direction from polar angle theta and azimuth phi, in degrees.
    fn dir(theta_deg: f32, phi_deg: f32) -> Vec3 {
        let (st, ct) = theta_deg.to_radians().sin_cos();
        let (sp, cp) = phi_deg.to_radians().sin_cos();
        Vec3::new(st * cp, st * sp, ct)
    }

    fn rel_close(a: f32, b: f32, tol: f32) -> bool {
        (a - b).abs() <= tol * a.abs().max(b.abs()).max(1e-30)
    }

    fn vec_rel_close(a: Vec3, b: Vec3, tol: f32) -> bool {
        rel_close(a.x, b.x, tol) && rel_close(a.y, b.y, tol) && rel_close(a.z, b.z, tol)
    }

    fn finite_non_negative(v: Vec3) -> bool {
        v.is_finite() && v.min_element() >= 0.0
    }

    fn conductor(exponent: f32) -> Bsdf {
        // k large: F ~ 1 at every angle, a near-perfect white conductor.
        Bsdf::Conductor {
            specular: Vec3::ONE,
            eta: Vec3::ONE,
            k: Vec3::splat(1e3),
            exponent,
        }
    }

    fn oren_nayar_deg(sigma_deg: f32) -> Bsdf {
        Bsdf::OrenNayar {
            albedo: Vec3::ONE,
            sigma: sigma_deg.to_radians(),
        }
    }

    fn gold() -> Bsdf {
        preset("gold").expect("gold preset")
    }

    /// Every variant with extreme and degenerate parameters.
    fn extreme_materials() -> Vec<Bsdf> {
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
    fn extreme_directions() -> Vec<Vec3> {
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

    fn check_sample(b: &Bsdf, wo: Vec3, s: &BsdfSample) {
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
    fn unit_materials() -> Vec<Bsdf> {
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
    fn directional_albedo(b: &Bsdf, wo: Vec3, n: usize, rng: &mut Rng) -> ([f64; 3], [f64; 3]) {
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

    /// Test 2: Oren–Nayar with sigma = 0 is bit-identical to Lambert.
    #[test]
    fn oren_nayar_sigma_zero_equals_lambert() {
        let albedo = Vec3::new(0.8, 0.4, 0.2);
        let on = Bsdf::OrenNayar { albedo, sigma: 0.0 };
        let lambert = Bsdf::Lambert { albedo };
        let mut rng = Rng::new(4);
        for _ in 0..2000 {
            let wo = sample_cosine_hemisphere(rng.u2());
            let wi = uniform_sphere(rng.u2());
            assert_eq!(on.eval(wo, wi), lambert.eval(wo, wi));
            assert_eq!(on.pdf(wo, wi), lambert.pdf(wo, wi));
            let u = rng.u2();
            assert_eq!(on.sample(wo, u, 0.5), lambert.sample(wo, u, 0.5));
        }
    }

    fn uniform_sphere(u: [f32; 2]) -> Vec3 {
        let z = 1.0 - 2.0 * u[0];
        let r = (1.0 - z * z).max(0.0).sqrt();
        let (s, c) = (2.0 * PI * u[1]).sin_cos();
        Vec3::new(r * c, r * s, z)
    }

    const COS_BINS: usize = 8;
    const PHI_BINS: usize = 12;

    fn bin_of(w: Vec3) -> Option<usize> {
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
    struct PdfIntegrals {
        total: f64,
        cos_moment: f64,
        bins: Vec<f64>,
    }

    fn integrate_pdf(b: &Bsdf, wo: Vec3, nz: usize, nphi: usize, rng: &mut Rng) -> PdfIntegrals {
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
    struct SampleStats {
        n: usize,
        non_delta: usize,
        cos_sum: f64,
        bins: Vec<f64>,
    }

    fn sample_stats(b: &Bsdf, wo: Vec3, n: usize, rng: &mut Rng) -> SampleStats {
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
    fn strata(b: &Bsdf) -> (usize, usize) {
        match *b {
            Bsdf::Conductor { exponent, .. } if exponent > 100.0 => (192, 384),
            _ => (96, 192),
        }
    }

    /// (material, wo theta, expected integral of pdf when the sampler
    /// essentially never rejects — 1, or 1-t for transparent Phong).
    fn consistency_cases() -> Vec<(Bsdf, f32, Option<f64>)> {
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

    fn dielectric_sample(eta: f32, wo: Vec3, uc: f32) -> BsdfSample {
        Bsdf::Dielectric { eta }
            .sample(wo, [0.5, 0.5], uc)
            .expect("dielectric always scatters")
    }

    /// Test 5: reflection probability at normal incidence is ((eta-1)/(eta+1))².
    #[test]
    fn dielectric_normal_incidence_reflectance() {
        for eta in [1.4, 1.5, 2.4, 0.7, 1.0001] {
            let f0 = ((eta - 1.0) / (eta + 1.0)) * ((eta - 1.0) / (eta + 1.0));
            for wo in [Vec3::Z, -Vec3::Z] {
                // uc just below F reflects with pdf F, just above refracts.
                let r = dielectric_sample(eta, wo, f0 * 0.999);
                assert_eq!(r.wi, reflect_z(wo));
                // f32 cancellation limits the absolute accuracy to ~1e-12.
                assert!(
                    (r.pdf - f0).abs() <= 1e-5 * f0 + 1e-10,
                    "eta={eta}: {} vs {f0}",
                    r.pdf
                );
                assert!(vec_rel_close(r.weight, Vec3::ONE, 1e-6));
                let t = dielectric_sample(eta, wo, f0 * 1.001 + 1e-7);
                assert!(t.delta && (t.wi + wo).length() < 1e-6, "{t:?}");
                assert!(rel_close(t.pdf, 1.0 - f0, 1e-5));
            }
        }
        // Empirical frequency for the thesis glass.
        let f0 = (0.4_f64 / 2.4).powi(2);
        let mut rng = Rng::new(8);
        let n = 20_000;
        let reflected = (0..n)
            .filter(|_| dielectric_sample(1.4, Vec3::Z, rng.f32()).wi.z > 0.0)
            .count();
        let freq = reflected as f64 / n as f64;
        let sigma = (f0 * (1.0 - f0) / n as f64).sqrt();
        assert!((freq - f0).abs() < 4.0 * sigma, "{freq} vs {f0}");
    }

    /// Test 5: beyond the critical angle inside the medium, always reflect.
    #[test]
    fn dielectric_total_internal_reflection() {
        let eta: f32 = 1.4;
        let critical = (1.0 / eta).asin().to_degrees();
        for theta in [critical + 0.05, 50.0, 70.0, 89.0, 89.999] {
            let wo = dir(180.0 - theta, 40.0); // inside: wo.z < 0
            for uc in [0.0, 0.5, 0.999_999, 1.0] {
                let s = dielectric_sample(eta, wo, uc);
                assert!(s.delta);
                assert!((s.wi - reflect_z(wo)).length() < 1e-6, "{s:?}");
                assert_eq!(s.weight, Vec3::ONE);
                assert_eq!(s.pdf, 1.0);
            }
        }
        // eta < 1 means TIR happens on the outside.
        let s = dielectric_sample(0.7, dir(60.0, 0.0), 0.99);
        assert!(s.wi.z > 0.0);
    }

    /// Test 5: Snell's law, opposite azimuth, radiance scaling, eta = 1.
    #[test]
    fn dielectric_snell_law_and_radiance_scaling() {
        for eta in [1.4_f32, 1.0001, 0.7, 2.4] {
            for theta in [0.0, 10.0, 30.0, 40.0, 60.0, 80.0, 89.0] {
                for inside in [false, true] {
                    let wo = if inside {
                        dir(180.0 - theta, 25.0)
                    } else {
                        dir(theta, 25.0)
                    };
                    let (eta_o, eta_i) = if inside { (eta, 1.0) } else { (1.0, eta) };
                    let sin_o = theta.to_radians().sin();
                    if eta_o * sin_o >= eta_i {
                        continue; // TIR, tested separately
                    }
                    let s = dielectric_sample(eta, wo, ONE_MINUS_EPSILON);
                    assert!(s.wi.z * wo.z < 0.0, "eta={eta} theta={theta} {s:?}");
                    let sin_i = (s.wi.x * s.wi.x + s.wi.y * s.wi.y).sqrt();
                    assert!(
                        (eta_o * sin_o - eta_i * sin_i).abs() < 1e-5,
                        "snell eta={eta} theta={theta}: {} vs {}",
                        eta_o * sin_o,
                        eta_i * sin_i
                    );
                    // Transmitted azimuth is opposite to wo's.
                    if sin_o > 1e-3 {
                        let t = Vec3::new(wo.x, wo.y, 0.0).normalize();
                        let ti = Vec3::new(s.wi.x, s.wi.y, 0.0).normalize();
                        assert!((t + ti).length() < 1e-4);
                    }
                    let scale = (eta_o / eta_i) * (eta_o / eta_i);
                    assert!(vec_rel_close(s.weight, Vec3::splat(scale), 1e-5), "{s:?}");
                }
            }
        }
    }

    /// Test 5: an index-matched interface transmits straight through.
    #[test]
    fn dielectric_eta_one_is_transparent() {
        for wo in [Vec3::Z, dir(45.0, 10.0), dir(89.9, 0.0), dir(135.0, 70.0)] {
            for uc in [0.0, 0.5, ONE_MINUS_EPSILON] {
                let s = dielectric_sample(1.0, wo, uc);
                assert!((s.wi + wo).length() < 1e-6, "{wo:?} {s:?}");
                assert_eq!(s.weight, Vec3::ONE);
                assert_eq!(s.pdf, 1.0);
            }
        }
        let s = dielectric_sample(1.0, Vec3::new(1.0, 0.0, 1e-8), 0.3);
        assert!((s.wi + Vec3::new(1.0, 0.0, 1e-8)).length() < 1e-6, "{s:?}");
    }

    /// Test 6: conductor Fresnel of gold at normal incidence.
    #[test]
    fn conductor_fresnel_normal_incidence_matches_closed_form() {
        let Bsdf::Conductor { eta, k, .. } = gold() else {
            panic!("gold is a conductor");
        };
        let f = fresnel_conductor_rgb(1.0, eta, k);
        for c in 0..3 {
            let (n, kk) = (eta[c], k[c]);
            let closed = ((n - 1.0).powi(2) + kk * kk) / ((n + 1.0).powi(2) + kk * kk);
            assert!(
                (f[c] - closed).abs() < 1e-5,
                "channel {c}: {} vs {closed}",
                f[c]
            );
        }
        // k = 0 reduces to the dielectric Fresnel at every angle.
        for theta in [0.0_f32, 30.0, 60.0, 85.0] {
            let c = theta.to_radians().cos();
            let (fd, _) = fresnel_dielectric(c, 1.5).expect("no TIR");
            assert!((fresnel_conductor(c, 1.5, 0.0) - fd).abs() < 1e-5);
        }
        // Grazing incidence reflects everything.
        assert!((fresnel_conductor(0.0, 0.16, 4.4) - 1.0).abs() < 1e-6);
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

    #[test]
    fn phong_constructor_normalises_energy() {
        let Some(Bsdf::Phong {
            kd,
            ks,
            shininess,
            transparency,
        }) = preset("phong")
        else {
            panic!("phong preset");
        };
        assert!(((kd + ks).max_element() - 1.0).abs() < 1e-6);
        assert!(vec_rel_close(kd, Vec3::new(0.5, 0.2, 0.7) / 1.7, 1e-6));
        assert!(vec_rel_close(ks, Vec3::ONE / 1.7, 1e-6));
        assert_eq!((shininess, transparency), (64.0, 0.0));
        // Already conserving: unchanged.
        let b = Bsdf::phong(Vec3::splat(0.2), Vec3::splat(0.3), 5.0, 0.1);
        assert_eq!(
            b,
            Bsdf::Phong {
                kd: Vec3::splat(0.2),
                ks: Vec3::splat(0.3),
                shininess: 5.0,
                transparency: 0.1
            }
        );
    }

    /// Phong transparency: chosen with probability t, weight t/t = 1;
    /// from behind only the transmission exists (weight t, pdf 1).
    #[test]
    fn phong_transparency_weighting() {
        let b = Bsdf::phong(Vec3::splat(0.4), Vec3::splat(0.4), 20.0, 0.3);
        let wo = dir(40.0, 0.0);
        let s = b.sample(wo, [0.5, 0.5], 0.29).expect("transmission");
        assert!(s.delta && s.wi == -wo && s.weight == Vec3::ONE);
        assert!(rel_close(s.pdf, 0.3, 1e-6));
        let s = b.sample(wo, [0.5, 0.5], 0.31).expect("reflection");
        assert!(!s.delta && s.wi.z > 0.0);
        let s = b.sample(-wo, [0.5, 0.5], 0.9).expect("from behind");
        assert!(s.delta && s.wi == wo && vec_rel_close(s.weight, Vec3::splat(0.3), 1e-6));
        assert_eq!(s.pdf, 1.0);
        // Black lobe: always transmit, weight t.
        let b = Bsdf::phong(Vec3::ZERO, Vec3::ZERO, 20.0, 0.3);
        let s = b.sample(wo, [0.5, 0.5], 0.9).expect("transmission");
        assert!(s.delta && vec_rel_close(s.weight, Vec3::splat(0.3), 1e-6));
        assert!(b.is_pure_delta());
        // eval carries the (1-t) scale.
        let opaque = Bsdf::phong(Vec3::splat(0.4), Vec3::splat(0.4), 20.0, 0.0);
        let t = Bsdf::phong(Vec3::splat(0.4), Vec3::splat(0.4), 20.0, 0.3);
        let wi = dir(35.0, 180.0);
        assert!(vec_rel_close(
            t.eval(wo, wi),
            opaque.eval(wo, wi) * 0.7,
            1e-6
        ));
    }

    #[test]
    fn presets_and_predicates() {
        assert_eq!(
            preset("gold"),
            Some(Bsdf::Conductor {
                specular: Vec3::splat(0.8),
                eta: Vec3::new(0.16, 0.4, 1.6),
                k: Vec3::new(4.4, 2.5, 1.9),
                exponent: 500.0
            })
        );
        assert_eq!(preset("glass"), Some(Bsdf::Dielectric { eta: 1.4 }));
        assert_eq!(preset("fresnel"), preset("glass"));
        assert_eq!(preset("grey"), preset("lambert"));
        assert_eq!(
            preset("Mirror"),
            Some(Bsdf::Mirror {
                reflectance: Vec3::ONE
            })
        );
        let Some(Bsdf::OrenNayar { albedo, sigma }) = preset("oren-nayar") else {
            panic!("oren-nayar preset");
        };
        assert_eq!(albedo, Vec3::new(0.8, 0.4, 0.4));
        assert!((sigma - 80.0_f32.to_radians()).abs() < 1e-6);
        assert!(preset("unobtainium").is_none());

        let pure = |n: &str| preset(n).map(|b| b.is_pure_delta());
        assert_eq!(pure("mirror"), Some(true));
        assert_eq!(pure("glass"), Some(true));
        assert_eq!(pure("gold"), Some(false));
        assert_eq!(pure("phong"), Some(false));
        let glossy = |n: &str| preset(n).map(|b| b.is_glossy());
        assert_eq!(glossy("phong"), Some(true));
        assert_eq!(glossy("gold"), Some(true));
        assert_eq!(glossy("lambert"), Some(false));
        assert_eq!(glossy("mirror"), Some(false));
        assert!(!Bsdf::phong(Vec3::ONE, Vec3::ZERO, 10.0, 0.0).is_glossy());
        assert!(preset("glass").is_some_and(|b| b.transmits()));
        assert!(Bsdf::phong(Vec3::ONE, Vec3::ZERO, 10.0, 0.1).transmits());
        assert!(!preset("phong").is_some_and(|b| b.transmits()));
        assert!(Bsdf::phong(Vec3::ONE, Vec3::ZERO, 10.0, 1.0).is_pure_delta());

        // AOV colours.
        let gold_albedo = gold().albedo();
        assert!(
            gold_albedo.x > gold_albedo.z,
            "gold is yellow: {gold_albedo:?}"
        );
        assert_eq!(
            preset("lambert").map(|b| b.albedo()),
            Some(Vec3::splat(0.8))
        );
        assert_eq!(preset("glass").map(|b| b.albedo()), Some(Vec3::ONE));
    }
}
