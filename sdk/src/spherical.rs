//! Provides solid-angle sampling of triangles: the spherical triangle a triangle subtends seen
//! from a point, its solid angle, and uniform directions inside it (Arvo, "Stratified Sampling
//! of Spherical Triangles", SIGGRAPH 1995; the formulation of pbrt-v4's
//! `SampleSphericalTriangle`).
//!
//! Sampling an area light by solid angle instead of by area removes the 1/r² of the area pdf,
//! which dominates the noise of surfaces close to a light. [`SphericalTriangle`] holds the
//! corners and the solid angle, so a light sample that needs both (the pdf and the direction)
//! computes them once. Callers fall back to area sampling outside [`MIN_SOLID_ANGLE`,
//! `MAX_SOLID_ANGLE`], as pbrt-v4 does.
//!
//! Precision. Everything but one dot product runs in f32, and the quantities that are small for a small spherical
//! triangle are computed without subtracting nearly equal numbers:
//! - the triple product a · (b × c) of the unit corners is (v0 - p) · (e1 × e2) / (|v0 - p|
//!   |v1 - p| |v2 - p|), from the triangle's own edges e1, e2 (the dot product in f64, as it
//!   cancels where the triangle is seen edge-on);
//! - the edge-plane normals a × b and a × c come from a and the edges, and the unit vector
//!   in the plane (a, c) perpendicular to a is (a × c) × a;
//! - the arcs of the sample are computed as 1 - cos, in closed forms of the half angle of the
//!   sub-triangle's area, and 1 - cos of the arc between unit vectors x, y as |x - y|² / 2.
//!
//! The direct formulas in f32 lose the solid angle and the sample to cancellation as the
//! triangle shrinks (relative errors of eps / Ω); these keep both within a few hundred ulps
//! of a double-precision evaluation down to [`MIN_SOLID_ANGLE`]
//! (`f32_matches_double_precision_down_to_the_smallest_solid_angle`), at a third of its cost.

use glam::{Vec3, Vec3A};

/// Below this solid angle (steradians) the spherical triangle is too thin to sample stably:
/// sample by area instead (pbrt-v4's `MinSphericalSampleArea`).
pub const MIN_SOLID_ANGLE: f32 = 3e-4;
/// Above this solid angle (steradians) the point is almost on the triangle: sample by area
/// instead (pbrt-v4's `MaxSphericalSampleArea`).
pub const MAX_SOLID_ANGLE: f32 = 6.22;

/// The spherical triangle that triangle `tri` subtends seen from a point: its corners as unit
/// vectors and its solid angle, computed once for both the pdf and the sample.
#[derive(Clone, Copy, Debug)]
pub struct SphericalTriangle {
    /// Unit vectors a, b, c from the point to the vertices.
    corners: [Vec3A; 3],
    /// The edges v1 - v0 and v2 - v0 divided by |v1 - p| and |v2 - p|: a × b and a × c are
    /// a × these, without the cancellation of crossing two nearly parallel unit vectors.
    edges: [Vec3A; 2],
    /// |a · (b × c)|, which the sample reuses for the angle at a.
    det: f32,
    solid_angle: f32,
}

impl SphericalTriangle {
    /// The spherical triangle of `tri` seen from `p`; `None` if `p` lies on a vertex.
    #[inline]
    #[must_use]
    pub fn new(tri: &[Vec3; 3], p: Vec3) -> Option<Self> {
        let v = tri.map(Vec3A::from);
        let d = v.map(|v| v - Vec3A::from(p));
        let len = Vec3A::from(d.map(Vec3A::length_squared)).sqrt();
        if !(len.cmpgt(Vec3A::ZERO).all() && len.is_finite()) {
            return None;
        }
        let inv = len.recip().to_array();
        let [a, b, c] = [d[0] * inv[0], d[1] * inv[1], d[2] * inv[2]];
        // The sample starts at the corner opposite the most nearly antipodal pair (the point
        // near an edge's line, between its ends), whose edge planes are ill-defined in f32.
        let [i, j, k] = first_corner([a.dot(b), b.dot(c), c.dot(a)]);
        let corners = [[a, b, c][i], [a, b, c][j], [a, b, c][k]];
        // a · (b × c) = (v0 - p) · (e1 × e2) / (|v0 - p| |v1 - p| |v2 - p|). The dot product
        // cancels where the point is near the triangle's plane (seen edge-on), so it runs in
        // f64 (no square root or division there: a few multiplications).
        let [v0, v1, v2] = tri.map(Vec3::as_dvec3);
        let volume = (v0 - p.as_dvec3()).dot((v1 - v0).cross(v2 - v0)) as f32;
        let det = (volume * (inv[0] * inv[1] * inv[2])).abs();
        // Van Oosterom and Strackee: tan(Ω/2) = |a·(b×c)| / (1 + a·b + b·c + c·a). With s the
        // sum of the nearly antipodal pair (b, c), the denominator is s · (s / 2 + a), which
        // does not cancel as b · c goes to -1.
        let s = corners[1] + corners[2];
        let solid_angle = 2.0 * atan2_upper(det, s.dot(s * 0.5 + corners[0]));
        if !solid_angle.is_finite() {
            return None;
        }
        Some(SphericalTriangle {
            corners,
            edges: [(v[j] - v[i]) * inv[j], (v[k] - v[i]) * inv[k]],
            det,
            solid_angle,
        })
    }

    /// Solid angle in steradians.
    #[inline]
    #[must_use]
    pub fn solid_angle(&self) -> f32 {
        self.solid_angle
    }

    /// A unit direction uniformly distributed over the spherical triangle (density
    /// 1 / [`SphericalTriangle::solid_angle`]) for `u` in [0, 1)²; `None` if it is degenerate
    /// (then sample by area).
    ///
    /// Arvo's method: first the sub-triangle (a, b, c') of area u0 Ω with c' on the arc from a
    /// to c, then a point on the arc from b to c'. Only the sine and cosine of the angle at a
    /// are needed, and they come from the edge planes' normals directly; the area is the solid
    /// angle (Girard's theorem), so the sample costs one sine and cosine (polynomials) and
    /// no inverse trigonometry.
    #[must_use]
    pub fn sample(&self, u: [f32; 2]) -> Option<Vec3> {
        let [a, b, _] = self.corners;
        let area = self.solid_angle;
        if area.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
            return None;
        }
        // The angle alpha at a lies between the planes (a, b) and (a, c), whose normals are
        // a × b and a × c: its cosine is their normalised dot product, and its sine is
        // |(a × b) × (a × c)| / (|a × b| |a × c|) = |a · (b × c)| / (|a × b| |a × c|).
        let (ab, ac) = (a.cross(self.edges[0]), a.cross(self.edges[1]));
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
        // c' lies on the arc from a to c where the sub-triangle (a, b, c') has area x = u0 Ω.
        // Arvo's cos(a, c') is a quotient of differences that cancel for small x; simplified
        // with h = x / 2 and m = 1 - a · b, its complement is
        //   1 - cos(a, c') = 2 sin²h (2 - m) / (m sin alpha sin(alpha - x) + 2 sin²h),
        // whose terms keep their precision however small the triangle.
        let (sin_h, cos_h) = sin_cos_half_turn(0.5 * u[0] * area);
        let sin2_h = sin_h * sin_h;
        let (sin_x, cos_x) = (2.0 * sin_h * cos_h, 1.0 - 2.0 * sin2_h);
        let sin_amx = sin_alpha * cos_x - cos_alpha * sin_x;
        let m = one_minus_cos(a, b);
        let denom = m * sin_alpha * sin_amx + 2.0 * sin2_h;
        let omc = if denom > 0.0 {
            (2.0 * sin2_h * (2.0 - m) / denom).clamp(0.0, 2.0)
        } else {
            0.0
        };
        let (cos_bp, sin_bp) = (1.0 - omc, (omc * (2.0 - omc)).sqrt());
        // The unit vector in the plane (a, c) perpendicular to a: (a × c) × a / |a × c|.
        let c_perp = ac.cross(a) * (1.0 / len_ac);
        let cp = a * cos_bp + c_perp * sin_bp;
        // Then a point on the arc from b to c', uniform in the sub-triangle's area:
        // 1 - cos theta = u1 (1 - b · c').
        let one_minus = u[1] * one_minus_cos(cp, b);
        let cos_theta = 1.0 - one_minus;
        let sin_theta = (one_minus * (2.0 - one_minus)).max(0.0).sqrt();
        let w = match (cp - b * cp.dot(b)).try_normalize() {
            Some(perp) => b * cos_theta + perp * sin_theta,
            None => b,
        };
        w.try_normalize().map(Vec3::from)
    }
}

/// atan2(y, x) for y >= 0 (the upper half plane, where the solid angle's lies), within
/// 4e-7 rad: Cephes' `atanf` polynomial on [0, tan(π/8)] after the usual reductions, about
/// a third of the instructions of the library's `atan2f`.
#[inline]
fn atan2_upper(y: f32, x: f32) -> f32 {
    use std::f32::consts::{FRAC_PI_2, FRAC_PI_4, PI};
    let ax = x.abs();
    let (num, den) = if y > ax { (ax, y) } else { (y, ax) };
    if den.is_nan() || den <= 0.0 {
        return if x < 0.0 { PI } else { 0.0 };
    }
    let t = num / den;
    let (r, base) = if t > 0.414_213_57 {
        ((t - 1.0) / (t + 1.0), FRAC_PI_4)
    } else {
        (t, 0.0)
    };
    let z = r * r;
    let poly = ((8.053_744_5e-2 * z - 1.387_768_6e-1) * z + 1.997_771_1e-1) * z - 3.333_295e-1;
    let a = base + (poly * z * r + r);
    let a = if y > ax { FRAC_PI_2 - a } else { a };
    if x < 0.0 {
        PI - a
    } else {
        a
    }
}

/// (sin h, cos h) for h in [0, π] (the half area of a sub-triangle), within 2e-7: Taylor
/// polynomials on [0, π/2] and the reflection h -> π - h above, instead of the library's
/// general `sincosf` call.
#[inline]
fn sin_cos_half_turn(h: f32) -> (f32, f32) {
    use std::f32::consts::{FRAC_PI_2, PI};
    let (x, sign) = if h > FRAC_PI_2 {
        (PI - h, -1.0)
    } else {
        (h, 1.0)
    };
    // Horner form with the factorials' reciprocals as constants: a division by a constant
    // is not turned into a multiplication (it would round differently).
    const S: [f32; 5] = [
        -1.0 / 6.0,
        1.0 / 120.0,
        -1.0 / 5040.0,
        1.0 / 362_880.0,
        -1.0 / 39_916_800.0,
    ];
    const C: [f32; 6] = [
        -0.5,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
        1.0 / 479_001_600.0,
    ];
    let z = x * x;
    let sin = x + x * z * (S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * S[4]))));
    let cos = 1.0 + z * (C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5])))));
    (sin, sign * cos)
}

/// The order of the corners a sample starts from, given the dot products (a · b, b · c,
/// c · a) of the corners: the pair of smallest dot product becomes the sample's (b, c).
#[inline]
fn first_corner(dots: [f32; 3]) -> [usize; 3] {
    let [ab, bc, ca] = dots;
    if ab < bc && ab < ca {
        [2, 0, 1]
    } else if ca < bc {
        [1, 2, 0]
    } else {
        [0, 1, 2]
    }
}

/// 1 - x · y of unit vectors x, y, as |x - y|² / 2: accurate when they are nearly parallel.
#[inline]
fn one_minus_cos(x: Vec3A, y: Vec3A) -> f32 {
    0.5 * (x - y).length_squared()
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

    /// The double-precision evaluation of the direct formulas (the implementation before the
    /// f32 one): the reference of `f32_matches_double_precision_down_to_the_smallest_solid_angle`.
    fn reference(tri: &[Vec3; 3], p: Vec3, u: [f32; 2]) -> Option<(f64, glam::DVec3)> {
        use glam::DVec3;
        let p = p.as_dvec3();
        let mut corners = [DVec3::ZERO; 3];
        for (o, v) in corners.iter_mut().zip(tri) {
            *o = (v.as_dvec3() - p).try_normalize()?;
        }
        let [a, b, c] = corners;
        let det = a.dot(b.cross(c)).abs();
        let area = 2.0 * det.atan2(1.0 + a.dot(b) + b.dot(c) + c.dot(a));
        let (ab, ac) = (a.cross(b), a.cross(c));
        let (len_ab, len_ac) = (ab.length(), ac.length());
        let inv = 1.0 / (len_ab * len_ac);
        let cos_alpha = (ab.dot(ac) * inv).clamp(-1.0, 1.0);
        let sin_alpha = (det * inv).min(1.0);
        let (s, c0) = (f64::from(u[0]) * area).sin_cos();
        let (sin_ap, cos_ap) = (-s, -c0);
        let sin_phi = sin_ap * cos_alpha - cos_ap * sin_alpha;
        let cos_phi = cos_ap * cos_alpha + sin_ap * sin_alpha;
        let k1 = cos_phi + cos_alpha;
        let k2 = sin_phi - sin_alpha * a.dot(b);
        let denom = (k2 * sin_phi + k1 * cos_phi) * sin_alpha;
        let cos_bp = ((k2 + (k2 * cos_phi - k1 * sin_phi) * cos_alpha) / denom).clamp(-1.0, 1.0);
        let sin_bp = (1.0 - cos_bp * cos_bp).max(0.0).sqrt();
        let c_perp = (c - a * c.dot(a)) * (1.0 / len_ac);
        let cp = a * cos_bp + c_perp * sin_bp;
        let cos_theta = 1.0 - f64::from(u[1]) * (1.0 - cp.dot(b));
        let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
        let w = b * cos_theta + (cp - b * cp.dot(b)).try_normalize()? * sin_theta;
        Some((area, w.normalize()))
    }

    /// The f32 solid angle and samples agree with the double-precision evaluation on random
    /// triangles seen from random points, with solid angles from [`MIN_SOLID_ANGLE`] (far,
    /// small triangles) to nearly 2π: the solid angle within 2e-5 relative, and each sample
    /// within 5e-5 of the triangle's angular size (the square root of its solid angle).
    #[test]
    fn f32_matches_double_precision_down_to_the_smallest_solid_angle() {
        let mut state = 3u64;
        let rnd = |state: &mut u64| lcg(state) * 2.0 - 1.0;
        let (mut worst_area, mut worst_dir, mut smallest) = (0.0f64, 0.0f64, f64::INFINITY);
        for i in 0..20_000 {
            // Triangles of size ~1 near the origin, seen from 0.05 to 60 units away.
            let tri = [0; 3].map(|_| Vec3::new(rnd(&mut state), rnd(&mut state), rnd(&mut state)));
            let dist = 0.05 * 1200f32.powf(lcg(&mut state));
            let dir = Vec3::new(rnd(&mut state), rnd(&mut state), rnd(&mut state));
            let dir = dir.normalize_or(Vec3::X);
            let p = dir * dist;
            let Some(st) = SphericalTriangle::new(&tri, p) else {
                continue;
            };
            if !(MIN_SOLID_ANGLE..=MAX_SOLID_ANGLE).contains(&st.solid_angle()) {
                continue;
            }
            let u = [lcg(&mut state), lcg(&mut state)];
            // The same corner first as the f32 sample.
            let c = tri.map(|v| (v - p).normalize());
            let [ci, cj, ck] = first_corner([c[0].dot(c[1]), c[1].dot(c[2]), c[2].dot(c[0])]);
            let (area, w64) = reference(&[tri[ci], tri[cj], tri[ck]], p, u).expect("a triangle");
            let err = (f64::from(st.solid_angle()) / area - 1.0).abs();
            assert!(
                err < 2e-5,
                "case {i}: solid angle {} vs {area}",
                st.solid_angle()
            );
            let w = st.sample(u).expect("a proper triangle").as_dvec3();
            let dev = (w - w64).length() / area.sqrt();
            assert!(
                dev < 5e-5,
                "case {i}: sample {w} vs {w64}, solid angle {area}"
            );
            worst_area = worst_area.max(err);
            worst_dir = worst_dir.max(dev);
            smallest = smallest.min(area);
        }
        assert!(
            smallest < 2.0 * f64::from(MIN_SOLID_ANGLE),
            "smallest case {smallest}"
        );
        eprintln!("worst relative solid angle {worst_area:e}, worst sample {worst_dir:e}");
    }

    /// The polynomial atan2 and sin/cos agree with the f64 library functions: atan2 within
    /// 4e-7 rad (under two ulps of π) over the upper half plane, sin and cos within 2e-7 (two
    /// ulps near 1) on [0, π].
    #[test]
    fn fast_trigonometry_matches_the_library() {
        let mut worst = (0.0f64, 0.0f64);
        for i in 0..=20_000 {
            let phi = std::f64::consts::PI * f64::from(i) / 20_000.0;
            for r in [1e-6, 0.3, 1.0, 7.0] {
                let (y, x) = ((r * phi.sin()) as f32, (r * phi.cos()) as f32);
                let exact = f64::from(y).atan2(f64::from(x));
                let err = (f64::from(atan2_upper(y, x)) - exact).abs();
                assert!(err < 4e-7, "atan2({y}, {x}) off by {err}");
                worst.0 = worst.0.max(err);
            }
            let h = phi as f32;
            let (s, c) = sin_cos_half_turn(h);
            let (es, ec) = f64::from(h).sin_cos();
            let err = (f64::from(s) - es).abs().max((f64::from(c) - ec).abs());
            assert!(err < 2e-7, "sin_cos({h}) off by {err}");
            worst.1 = worst.1.max(err);
        }
        assert_eq!(atan2_upper(0.0, -1.0), std::f32::consts::PI);
        assert_eq!(atan2_upper(0.0, 0.0), 0.0);
        eprintln!("worst atan2 {:e}, sin_cos {:e}", worst.0, worst.1);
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
