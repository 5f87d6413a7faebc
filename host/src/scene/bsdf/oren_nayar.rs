//! Provides the qualitative Oren–Nayar rough-diffuse lobe (sigma in
//! radians); it is sampled cosine-weighted like Lambert.

use glam::Vec3;
use std::f32::consts::FRAC_1_PI;

/// Qualitative Oren–Nayar for `wo.z, wi.z > 0`.
pub(super) fn oren_nayar(albedo: Vec3, sigma: f32, wo: Vec3, wi: Vec3) -> Vec3 {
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

#[cfg(test)]
mod tests {
    use crate::scene::bsdf::Bsdf;
    use crate::test_rng::Rng;
    use glam::Vec3;
    use tessera_sdk::warp;

    /// Test 2: Oren–Nayar with sigma = 0 is bit-identical to Lambert.
    #[test]
    fn oren_nayar_sigma_zero_equals_lambert() {
        let albedo = Vec3::new(0.8, 0.4, 0.2);
        let on = Bsdf::OrenNayar { albedo, sigma: 0.0 };
        let lambert = Bsdf::Lambert { albedo };
        let mut rng = Rng::new(4);
        for _ in 0..2000 {
            let wo = warp::square_to_cosine_hemisphere(rng.u2());
            let wi = warp::square_to_uniform_sphere(rng.u2());
            assert_eq!(on.eval(wo, wi), lambert.eval(wo, wi));
            assert_eq!(on.pdf(wo, wi), lambert.pdf(wo, wi));
            let u = rng.u2();
            assert_eq!(on.sample(wo, u, 0.5), lambert.sample(wo, u, 0.5));
        }
    }
}
