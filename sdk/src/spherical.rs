//! Provides solid-angle sampling of triangles: the spherical triangle a triangle subtends seen
//! from a point, its solid angle, and uniform directions inside it (Arvo, "Stratified Sampling
//! of Spherical Triangles", SIGGRAPH 1995; the formulation of pbrt-v4's
//! `SampleSphericalTriangle`).
//!
//! Sampling an area light by solid angle instead of by area removes the 1/r² of the area pdf,
//! which dominates the noise of surfaces close to a light. [`SphericalTriangle`] holds the
//! corners and the solid angle, so a light sample that needs both (the pdf and the direction)
//! computes them once. Everything is computed in f64: the f32 formulation loses the triangle's
//! area for small solid angles. Callers fall back to area sampling outside
//! [`MIN_SOLID_ANGLE`, `MAX_SOLID_ANGLE`], as pbrt-v4 does.

use glam::{DVec3, Vec3};

/// Below this solid angle (steradians) the spherical triangle is too thin to sample stably:
/// sample by area instead (pbrt-v4's `MinSphericalSampleArea`).
pub const MIN_SOLID_ANGLE: f32 = 3e-4;
/// Above this solid angle (steradians) the point is almost on the triangle: sample by area
/// instead (pbrt-v4's `MaxSphericalSampleArea`).
pub const MAX_SOLID_ANGLE: f32 = 6.22;

/// Unit vectors from `p` to the three vertices, or `None` if `p` is on a vertex.
#[inline]
fn corners(tri: &[Vec3; 3], p: Vec3) -> Option<[DVec3; 3]> {
    let p = p.as_dvec3();
    let mut out = [DVec3::ZERO; 3];
    for (o, v) in out.iter_mut().zip(tri) {
        *o = (v.as_dvec3() - p).try_normalize()?;
    }
    Some(out)
}

/// The spherical triangle that triangle `tri` subtends seen from a point: its corners as unit
/// vectors and its solid angle, computed once for both the pdf and the sample.
#[derive(Clone, Copy, Debug)]
pub struct SphericalTriangle {
    corners: [DVec3; 3],
    /// |a · (b × c)| of the corners, which the sample reuses for the angle at a.
    det: f64,
    solid_angle: f64,
}

impl SphericalTriangle {
    /// The spherical triangle of `tri` seen from `p`; `None` if `p` lies on a vertex.
    #[inline]
    #[must_use]
    pub fn new(tri: &[Vec3; 3], p: Vec3) -> Option<Self> {
        let [a, b, c] = corners(tri, p)?;
        // Van Oosterom and Strackee: tan(Ω/2) = |a·(b×c)| / (1 + a·b + b·c + c·a).
        let det = a.dot(b.cross(c)).abs();
        let denom = 1.0 + a.dot(b) + b.dot(c) + c.dot(a);
        Some(SphericalTriangle {
            corners: [a, b, c],
            det,
            solid_angle: 2.0 * det.atan2(denom),
        })
    }

    /// Solid angle in steradians.
    #[inline]
    #[must_use]
    pub fn solid_angle(&self) -> f32 {
        self.solid_angle as f32
    }

    /// A unit direction uniformly distributed over the spherical triangle (density
    /// 1 / [`SphericalTriangle::solid_angle`]) for `u` in [0, 1)²; `None` if it is degenerate
    /// (then sample by area).
    ///
    /// Arvo's method: first the sub-triangle (a, b, c') of area u0 Ω with c' on the arc from a
    /// to c, then a point on the arc from b to c'. Only the sine and cosine of the angle at a
    /// are needed, and they come from the edge planes' normals directly; the area is the solid
    /// angle (Girard's theorem), so the sample costs one `sin_cos` and no inverse
    /// trigonometry.
    #[must_use]
    pub fn sample(&self, u: [f32; 2]) -> Option<Vec3> {
        let [a, b, c] = self.corners;
        let area = self.solid_angle;
        if area.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        // The angle at a lies between the planes (a, b) and (a, c), whose normals are a × b and
        // a × c: its cosine is their normalised dot product, and its sine is
        // |(a × b) × (a × c)| / (|a × b| |a × c|) = |a · (b × c)| / (|a × b| |a × c|), the triple
        // product the solid angle already needed.
        let (ab, ac) = (a.cross(b), a.cross(c));
        let (len_ab, len_ac) = (ab.length(), ac.length());
        if !(len_ab > 0.0 && len_ac > 0.0) {
            return None;
        }
        let inv = 1.0 / (len_ab * len_ac);
        let cos_alpha = (ab.dot(ac) * inv).clamp(-1.0, 1.0);
        let sin_alpha = (self.det * inv).min(1.0);
        if sin_alpha <= 0.0 {
            return None;
        }
        // The sub-triangle's area is u0 Ω; sin and cos of (π + u0 Ω) are minus those of u0 Ω.
        let (s, c0) = (f64::from(u[0]) * area).sin_cos();
        let (sin_ap, cos_ap) = (-s, -c0);
        let sin_phi = sin_ap * cos_alpha - cos_ap * sin_alpha;
        let cos_phi = cos_ap * cos_alpha + sin_ap * sin_alpha;
        let k1 = cos_phi + cos_alpha;
        let k2 = sin_phi - sin_alpha * a.dot(b);
        let denom = (k2 * sin_phi + k1 * cos_phi) * sin_alpha;
        let cos_bp = if denom != 0.0 {
            ((k2 + (k2 * cos_phi - k1 * sin_phi) * cos_alpha) / denom).clamp(-1.0, 1.0)
        } else {
            1.0
        };
        let sin_bp = (1.0 - cos_bp * cos_bp).max(0.0).sqrt();
        // The unit vector in the plane (a, c) perpendicular to a: c minus its part along a,
        // whose length is sin(a, c) = |a × c|.
        let c_perp = (c - a * c.dot(a)) * (1.0 / len_ac);
        let cp = a * cos_bp + c_perp * sin_bp;
        // Then a point on the arc from b to c', uniform in the sub-triangle's area.
        let cos_theta = 1.0 - f64::from(u[1]) * (1.0 - cp.dot(b));
        let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
        let cp_perp = (cp - b * cp.dot(b)).try_normalize();
        let w = match cp_perp {
            Some(perp) => b * cos_theta + perp * sin_theta,
            None => b,
        };
        // w is unit up to rounding; the last renormalisation runs in f32, the output's precision.
        w.as_vec3().try_normalize()
    }
}

/// Solid angle (steradians) of triangle `tri` seen from `p`, by Van Oosterom and Strackee's
/// formula tan(Ω/2) = |a·(b×c)| / (1 + a·b + b·c + c·a); 0 if `p` lies on a vertex.
#[inline]
#[must_use]
pub fn triangle_solid_angle(tri: &[Vec3; 3], p: Vec3) -> f32 {
    SphericalTriangle::new(tri, p).map_or(0.0, |s| s.solid_angle())
}

/// A unit direction from `p`, uniformly distributed over the solid angle of triangle `tri`
/// (density 1 / [`triangle_solid_angle`]), for `u` in [0, 1)²; `None` for a degenerate
/// spherical triangle (then sample by area). Callers that also need the solid angle build
/// a [`SphericalTriangle`] once instead.
#[must_use]
pub fn square_to_spherical_triangle(tri: &[Vec3; 3], p: Vec3, u: [f32; 2]) -> Option<Vec3> {
    SphericalTriangle::new(tri, p)?.sample(u)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lcg(state: &mut u64) -> f32 {
        *state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (*state >> 40) as f32 / (1u64 << 24) as f32
    }

    /// Ray-triangle test (Möller-Trumbore), to see which triangle a direction points into.
    fn hits(tri: &[Vec3; 3], p: Vec3, d: Vec3) -> bool {
        let (e1, e2) = (tri[1] - tri[0], tri[2] - tri[0]);
        let pv = d.cross(e2);
        let det = e1.dot(pv);
        if det.abs() < 1e-12 {
            return false;
        }
        let s = p - tri[0];
        let u = s.dot(pv) / det;
        let q = s.cross(e1);
        let v = d.dot(q) / det;
        let t = e2.dot(q) / det;
        u >= -1e-6 && v >= -1e-6 && u + v <= 1.0 + 1e-6 && t > 0.0
    }

    /// The solid angle matches known values: an octant triangle seen from the origin is 4pi/8,
    /// and a small far triangle is area * cos / r² (within 0.1%).
    #[test]
    fn solid_angle_matches_known_values() {
        let octant = [Vec3::X, Vec3::Y, Vec3::Z];
        let sa = triangle_solid_angle(&octant, Vec3::ZERO);
        assert!((sa - std::f32::consts::PI / 2.0).abs() < 1e-5, "{sa}");
        let small = [
            Vec3::new(0.0, 0.0, 100.0),
            Vec3::new(1.0, 0.0, 100.0),
            Vec3::new(0.0, 1.0, 100.0),
        ];
        let expect = 0.5 / (100.0f32 * 100.0);
        let sa = triangle_solid_angle(&small, Vec3::ZERO);
        assert!((sa / expect - 1.0).abs() < 1e-3, "{sa} vs {expect}");
    }

    /// Every sample points into the triangle, and the samples are uniform in solid angle:
    /// split at its edge midpoints, each of the four sub-triangles receives the fraction
    /// Ω_sub / Ω of 200,000 samples within 5 binomial standard deviations.
    #[test]
    fn samples_are_inside_and_uniform_in_solid_angle() {
        let cases = [
            ([Vec3::X, Vec3::Y, Vec3::Z], Vec3::ZERO),
            (
                [
                    Vec3::new(-1.0, 2.0, -0.5),
                    Vec3::new(1.5, 2.0, -0.3),
                    Vec3::new(0.2, 2.5, 1.0),
                ],
                Vec3::new(0.1, 0.0, 0.2),
            ),
            (
                [
                    Vec3::new(0.0, 0.1, 0.0),
                    Vec3::new(5.0, 0.1, 0.0),
                    Vec3::new(0.0, 0.1, 5.0),
                ],
                Vec3::new(0.3, 0.0, 0.3),
            ),
        ];
        let mut state = 7u64;
        for (tri, p) in cases {
            let m = [
                (tri[0] + tri[1]) * 0.5,
                (tri[1] + tri[2]) * 0.5,
                (tri[2] + tri[0]) * 0.5,
            ];
            let subs = [
                [tri[0], m[0], m[2]],
                [m[0], tri[1], m[1]],
                [m[2], m[1], tri[2]],
                [m[0], m[1], m[2]],
            ];
            let total = triangle_solid_angle(&tri, p);
            let n = 200_000;
            let mut counts = [0u32; 4];
            for _ in 0..n {
                let u = [lcg(&mut state), lcg(&mut state)];
                let w = square_to_spherical_triangle(&tri, p, u).expect("a proper triangle");
                assert!(hits(&tri, p, w), "{w} misses the triangle");
                if let Some(k) = subs.iter().position(|s| hits(s, p, w)) {
                    counts[k] += 1;
                }
            }
            for (k, s) in subs.iter().enumerate() {
                let expect = triangle_solid_angle(s, p) / total;
                let got = counts[k] as f32 / n as f32;
                let sigma = (expect * (1.0 - expect) / n as f32).sqrt();
                assert!(
                    (got - expect).abs() < 5.0 * sigma + 1e-4,
                    "sub-triangle {k}: {got} of the samples, expected {expect} (sigma {sigma})"
                );
            }
        }
    }

    /// Integrating a smooth function over the triangle by solid-angle samples agrees with area
    /// samples (the area pdf converted to solid angle): the irradiance from a unit-radiance
    /// triangle, within 1% (each estimate has well under 0.3% standard error).
    #[test]
    fn irradiance_agrees_with_area_sampling() {
        let tri = [
            Vec3::new(-1.0, 1.0, -1.0),
            Vec3::new(1.0, 1.0, -1.0),
            Vec3::new(0.0, 1.0, 1.5),
        ];
        let p = Vec3::new(0.2, 0.0, 0.1);
        let n = Vec3::Y;
        let sa = triangle_solid_angle(&tri, p);
        let mut state = 11u64;
        let count = 100_000;
        let (mut by_angle, mut by_area) = (0.0f64, 0.0f64);
        let area = (tri[1] - tri[0]).cross(tri[2] - tri[0]).length() * 0.5;
        let ln = (tri[1] - tri[0]).cross(tri[2] - tri[0]).normalize();
        for _ in 0..count {
            let u = [lcg(&mut state), lcg(&mut state)];
            let w = square_to_spherical_triangle(&tri, p, u).unwrap();
            by_angle += f64::from(w.dot(n).max(0.0) * sa);
            let b = crate::warp::square_to_uniform_triangle([lcg(&mut state), lcg(&mut state)]);
            let q = tri[0] + (tri[1] - tri[0]) * b.x + (tri[2] - tri[0]) * b.y;
            let d = q - p;
            let wi = d.normalize();
            by_area += f64::from(wi.dot(n).max(0.0) * wi.dot(ln).abs() * area / d.length_squared());
        }
        let (a, b) = (by_angle / count as f64, by_area / count as f64);
        assert!((a / b - 1.0).abs() < 0.01, "solid angle {a} vs area {b}");
    }
}
