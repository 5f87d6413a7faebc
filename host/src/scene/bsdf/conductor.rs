//! Provides the Torrance–Sparrow microfacet conductor: Blinn–Phong
//! distribution, V-cavity geometry term, exact conductor Fresnel and the
//! half-vector warp.

use glam::Vec3;
use tessera_sdk::warp;

use super::sanitize::{conductor_param, finite_clamp01, safe_normalize, COS_EPSILON};
use super::{pow_cos, INV_TWO_PI};

/// Torrance–Sparrow conductor `(f, pdf)` for `wo.z, wi.z > 0`.
pub(super) fn conductor_eval_pdf(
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

/// Half vector drawn from `D(h) cos(theta_h)` for Blinn exponent `e`, i.e. a
/// `cos^(e+1)` warp about the normal.
pub(super) fn sample_half_vector(e: f32, u: [f32; 2]) -> Vec3 {
    warp::square_to_power_cosine_hemisphere(u, e + 1.0)
}

/// Per-channel conductor Fresnel reflectance.
pub(super) fn fresnel_conductor_rgb(cos_i: f32, eta: Vec3, k: Vec3) -> Vec3 {
    Vec3::new(
        fresnel_conductor(cos_i, eta.x, k.x),
        fresnel_conductor(cos_i, eta.y, k.y),
        fresnel_conductor(cos_i, eta.z, k.z),
    )
}

/// Exact unpolarised Fresnel reflectance of a conductor with complex IOR
/// `eta + i k` (relative to the outside medium), in `[0, 1]`.
pub(super) fn fresnel_conductor(cos_i: f32, eta: f32, k: f32) -> f32 {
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
pub(super) fn ratio_or_one(num: f32, den: f32) -> f32 {
    if den > 1e-30 {
        num / den
    } else {
        1.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::bsdf::dielectric::fresnel_dielectric;
    use crate::scene::bsdf::tests::gold;
    use crate::scene::bsdf::Bsdf;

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
}
