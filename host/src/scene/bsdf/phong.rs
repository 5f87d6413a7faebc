//! Provides the energy-conserving modified Phong lobe (Lafortune & Willems
//! 1994) with optional delta transparency: its constructor, lobe-selection
//! probabilities, evaluation and the power-cosine warp around the mirror
//! direction.

use glam::Vec3;
use std::f32::consts::FRAC_1_PI;
use tessera_sdk::warp;

use super::sanitize::{colour, exponent_param, unit_interval};
use super::{pow_cos, reflect_z, Bsdf, INV_TWO_PI};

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
}

/// Sanitised Phong parameters and lobe-selection probabilities.
pub(super) struct PhongLobes {
    pub(super) kd: Vec3,
    pub(super) ks: Vec3,
    pub(super) n: f32,
    pub(super) t: f32,
    /// Probability of the diffuse lobe among the two reflective lobes.
    pub(super) p_diffuse: f32,
    /// Whether the reflective part can scatter at all.
    pub(super) reflective: bool,
}

impl PhongLobes {
    pub(super) fn new(kd: Vec3, ks: Vec3, shininess: f32, transparency: f32) -> Self {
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
    pub(super) fn p_transmit(&self) -> f32 {
        if self.reflective {
            self.t
        } else if self.t > 0.0 {
            1.0
        } else {
            0.0
        }
    }

    /// `(f, pdf)` for `wo.z > 0`, `wi.z > 0`.
    pub(super) fn eval_pdf(&self, wo: Vec3, wi: Vec3) -> (Vec3, f32) {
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

/// Direction around unit `axis` (with `axis.z > 0`) with pdf
/// `(n+1)/(2pi) cos^n(angle to axis)`.
pub(super) fn sample_power_cosine(axis: Vec3, n: f32, u: [f32; 2]) -> Vec3 {
    let local = warp::square_to_power_cosine_hemisphere(u, n);
    let (t, b) = warp::orthonormal_basis(axis);
    t * local.x + b * local.y + axis * local.z
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::bsdf::tests::{dir, rel_close, vec_rel_close};
    use crate::scene::presets::preset;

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

    /// The first number of the 2D sample at the concentric map's inverse: the `u[0]` that
    /// `warp::square_to_cosine_hemisphere` turned into the local direction `w`.
    fn cosine_warp_u0(w: Vec3) -> f32 {
        let r = (w.x * w.x + w.y * w.y).sqrt();
        let dx = if w.x.abs() > w.y.abs() {
            r.copysign(w.x)
        } else {
            r.copysign(w.y) * (w.x / w.y).atan() * 4.0 / std::f32::consts::PI
        };
        (dx + 1.0) * 0.5
    }

    /// The diffuse or specular lobe is chosen with the first number of the 2D sample, which
    /// is then rescaled for the lobe (sample reuse), so each lobe's samples stay stratified:
    /// of the 256 points of a Sobol net, exactly p_diffuse * 256 go to the diffuse lobe, and
    /// their first numbers as the cosine warp received them (recovered by inverting it) fall
    /// one in each of that many equal intervals of [0, 1). A separate number for the choice
    /// gives each lobe a subset of the points that is not stratified (and, if independent, a
    /// binomial share of them). A shininess of 1e6 keeps every specular sample within 0.35
    /// degrees of the mirror direction (cos alpha = u^(1/(n+1)) for u >= 2^-24); 10 degrees
    /// above the horizon, the cosine lobe puts about 1.3e-5 of its samples within 0.5 degrees
    /// of it.
    #[test]
    fn stratified_samples_stay_stratified_within_each_phong_lobe() {
        let wo = dir(80.0, 30.0);
        let mirror = reflect_z(wo);
        for (kd, ks, diffuse) in [(0.4, 0.4, 128usize), (0.6, 0.2, 192), (0.1, 0.3, 64)] {
            let b = Bsdf::phong(Vec3::splat(kd), Vec3::splat(ks), 1e6, 0.0);
            for pixel in 0..6u32 {
                let mut per_interval = vec![0u32; diffuse];
                let mut specular = 0;
                for frame in 0..256u32 {
                    let u = tessera_sdk::sobol::sobol_2d(3, pixel, frame, 8);
                    let s = b.sample(wo, u, 0.5).expect("a reflection");
                    if s.wi.dot(mirror) > 0.5f32.to_radians().cos() {
                        specular += 1;
                    } else {
                        let u0 = cosine_warp_u0(s.wi);
                        per_interval[((u0 * diffuse as f32) as usize).min(diffuse - 1)] += 1;
                    }
                }
                assert_eq!(256 - specular, diffuse, "kd {kd}, ks {ks}, pixel {pixel}");
                assert!(
                    per_interval.iter().all(|&c| c == 1),
                    "kd {kd}, ks {ks}, pixel {pixel}: {per_interval:?}"
                );
            }
        }
    }

    /// Splitting equal steps of a number at p leaves equal steps on each side: 1024 steps
    /// split at 1/4 give 256 values below, one in each 256th of [0, 1) after rescaling, and
    /// 768 above, one in each 768th.
    #[test]
    fn split_unit_keeps_equal_steps_on_both_sides() {
        let (mut below, mut above) = (vec![0u32; 256], vec![0u32; 768]);
        for i in 0..1024u32 {
            let u = (i as f32 + 0.5) / 1024.0;
            let (r, low) = super::super::split_unit(u, 0.25);
            assert!((0.0..1.0).contains(&r), "{u} -> {r}");
            if low {
                below[(r * 256.0) as usize] += 1;
            } else {
                above[(r * 768.0) as usize] += 1;
            }
        }
        assert!(below.iter().chain(&above).all(|&c| c == 1));
        assert_eq!(super::super::split_unit(0.0, 0.0), (0.0, false));
        assert!(super::super::split_unit(0.9, 1.0).1);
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
        // u[0] = 0.5 would choose the specular lobe (p_diffuse = 0.5) at the rim of its warp
        // (u = 0 after rescaling: 90 degrees from the mirror direction, below the surface).
        let s = b.sample(wo, [0.25, 0.5], 0.31).expect("reflection");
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
}
