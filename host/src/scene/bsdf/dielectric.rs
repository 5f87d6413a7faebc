//! Provides the smooth dielectric (glass): exact Fresnel reflection,
//! refraction with radiance scaling, and total internal reflection.

use glam::Vec3;

use super::sanitize::{finite_clamp01, safe_normalize, COS_EPSILON};
use super::{make_sample, reflect_z, BsdfSample};

/// Smooth dielectric sampling; `eta` already sanitised. The reflected weight is multiplied by
/// `reflectance`, the refracted one by `transmittance` (Mitsuba's `specular_reflectance` and
/// `specular_transmittance`; white for the thesis glass, where the product is exact).
pub(super) fn sample_dielectric(
    eta: f32,
    wo: Vec3,
    uc: f32,
    reflectance: Vec3,
    transmittance: Vec3,
) -> Option<BsdfSample> {
    if wo.z.abs() <= COS_EPSILON {
        return None;
    }
    let entering = wo.z > 0.0;
    // Relative IOR eta_t / eta_i of the interface as seen from wo's side.
    let eta_rel = if entering { eta } else { 1.0 / eta };
    let cos_o = wo.z.abs();
    match fresnel_dielectric(cos_o, eta_rel) {
        None => make_sample(reflect_z(wo), reflectance, 1.0, true),
        Some((fresnel, cos_t)) => {
            if uc < fresnel {
                make_sample(reflect_z(wo), reflectance, fresnel, true)
            } else {
                let normal = Vec3::new(0.0, 0.0, wo.z.signum());
                let wi = -wo / eta_rel + normal * (cos_o / eta_rel - cos_t);
                let wi = safe_normalize(wi)?;
                // (1-F)/(1-F) times the radiance scaling (eta_o/eta_i)².
                let scale = 1.0 / (eta_rel * eta_rel);
                make_sample(wi, transmittance * scale, 1.0 - fresnel, true).map(|s| BsdfSample {
                    radiance_scale: scale,
                    ..s
                })
            }
        }
    }
}

/// Exact unpolarised dielectric Fresnel reflectance for light arriving with
/// cosine `cos_i` at an interface of relative IOR `eta = eta_t / eta_i`.
/// Returns `Some((F, cos_t))`, or `None` for total internal reflection.
pub(super) fn fresnel_dielectric(cos_i: f32, eta: f32) -> Option<(f32, f32)> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::bsdf::sanitize::ONE_MINUS_EPSILON;
    use crate::scene::bsdf::tests::{dir, rel_close, vec_rel_close};
    use crate::scene::bsdf::Bsdf;
    use crate::test_rng::Rng;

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
}
