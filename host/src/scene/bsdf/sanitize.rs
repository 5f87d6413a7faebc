//! Provides the sanitising rules of the BSDF inputs (directions, random
//! numbers, colours, exponents and IORs; see the conventions of
//! [`super`]) and the validation of parameters read from a scene file.

use glam::Vec3;

use super::Bsdf;

/// Cosines at or below this are grazing: no scattering (keeps `1/cos` finite).
pub(super) const COS_EPSILON: f32 = 1e-9;
/// Allowed deviation of `|w|²` from 1 for a direction to count as unit length.
pub(super) const UNIT_TOLERANCE: f32 = 1e-3;
/// Largest Phong / Blinn exponent used; larger (or infinite) values are capped.
pub(super) const MAX_EXPONENT: f32 = 1e6;
/// Smallest dielectric IOR used.
pub(super) const MIN_IOR: f32 = 1e-3;
/// Largest dielectric IOR used.
pub(super) const MAX_IOR: f32 = 1e3;
/// Largest conductor `eta` / `k` used (keeps the Fresnel terms finite).
pub(super) const MAX_CONDUCTOR_PARAM: f32 = 1e4;
/// Largest `f32` below 1.
pub(super) const ONE_MINUS_EPSILON: f32 = 1.0 - f32::EPSILON * 0.5;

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
            Bsdf::SmoothConductor { specular, eta, k } => colour("specular_reflectance", *specular)
                .or_else(|| colour("eta", *eta))
                .or_else(|| colour("k", *k)),
            Bsdf::TintedDielectric {
                eta,
                reflectance,
                transmittance,
            }
            | Bsdf::ThinDielectric {
                eta,
                reflectance,
                transmittance,
            } => relative_ior(*eta)
                .or_else(|| colour("specular_reflectance", *reflectance))
                .or_else(|| colour("specular_transmittance", *transmittance)),
            Bsdf::Plastic {
                diffuse,
                specular,
                eta,
                specular_weight,
                ..
            } => relative_ior(*eta)
                .or_else(|| colour("diffuse_reflectance", *diffuse))
                .or_else(|| colour("specular_reflectance", *specular))
                .or_else(|| {
                    (!(0.0..=1.0).contains(specular_weight))
                        .then(|| "the specular sampling weight must be in 0..=1".to_string())
                }),
            Bsdf::Null => None,
            Bsdf::Mask { opacity, nested } => (!(0.0..=1.0).contains(opacity))
                .then(|| "`opacity` must be in 0..=1".to_string())
                .or_else(|| nested.validate()),
        }
    }
}

/// Why a relative IOR (`int_ior / ext_ior`) is unusable, if it is.
fn relative_ior(eta: f32) -> Option<String> {
    (!(eta > 0.0 && eta <= 100.0))
        .then(|| "the relative IOR `int_ior / ext_ior` must be in (0, 100]".to_string())
}

/// Finite and unit length within [`UNIT_TOLERANCE`].
pub(super) fn is_unit(w: Vec3) -> bool {
    w.is_finite() && (w.length_squared() - 1.0).abs() <= UNIT_TOLERANCE
}

/// Normalises `v`, or `None` if it is (nearly) zero or not finite.
pub(super) fn safe_normalize(v: Vec3) -> Option<Vec3> {
    let len2 = v.length_squared();
    if len2.is_finite() && len2 > 1e-30 {
        Some(v / len2.sqrt())
    } else {
        None
    }
}

/// Non-negative finite value or 0.
pub(super) fn non_negative(x: f32) -> f32 {
    if x.is_finite() && x > 0.0 {
        x
    } else {
        0.0
    }
}

/// Colour with every non-finite or negative channel replaced by 0.
pub(super) fn colour(c: Vec3) -> Vec3 {
    Vec3::new(non_negative(c.x), non_negative(c.y), non_negative(c.z))
}

/// Phong / Blinn exponent in `[0, MAX_EXPONENT]` (`+inf` is capped).
pub(super) fn exponent_param(e: f32) -> f32 {
    if e.is_nan() {
        0.0
    } else {
        e.clamp(0.0, MAX_EXPONENT)
    }
}

/// Conductor `eta` / `k` in `[0, MAX_CONDUCTOR_PARAM]`, NaN as 0.
pub(super) fn conductor_param(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(0.0, MAX_CONDUCTOR_PARAM)
    }
}

/// Dielectric IOR in `[MIN_IOR, MAX_IOR]`; NaN or non-positive becomes 1.
pub(super) fn ior(eta: f32) -> f32 {
    if eta.is_nan() || eta <= 0.0 {
        1.0
    } else {
        eta.clamp(MIN_IOR, MAX_IOR)
    }
}

/// Clamp to `[0, 1]`, NaN as 0.
pub(super) fn unit_interval(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(0.0, 1.0)
    }
}

/// Clamp to `[0, 1]`, NaN as 1 (used for reflectances).
pub(super) fn finite_clamp01(x: f32) -> f32 {
    if x.is_nan() {
        1.0
    } else {
        x.clamp(0.0, 1.0)
    }
}

/// Random number in `[0, 1)`, NaN as 0.
pub(super) fn random_unit(x: f32) -> f32 {
    if x.is_nan() {
        0.0
    } else {
        x.clamp(0.0, ONE_MINUS_EPSILON)
    }
}
