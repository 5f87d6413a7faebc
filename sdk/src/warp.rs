//! Provides the sample warps shared by the host and the stages: maps from uniform numbers in
//! `[0, 1)²` to points and directions with known densities, in the manner of Mitsuba's
//! `core/warp.h`.
//!
//! Every `square_to_*` warp has a `*_pdf` companion giving its density with respect to the
//! measure of the target domain (area for disks and triangles, solid angle for directions).
//! Directions are in a local frame with the pole along `+Z`; [`orthonormal_basis`] gives the two
//! vectors that complete a world-space normal to such a frame.
//!
//! The host's shading kernels and the stock stages all draw their cosine-weighted bounces from
//! [`square_to_cosine_hemisphere`], so the kernel specialised for Lambert scenes and the
//! all-effects kernel follow the same directions for the same random numbers.

use glam::{Vec2, Vec3};
use std::f32::consts::{FRAC_1_PI, FRAC_PI_4, PI};

/// `1 / (2 pi)`: the density of the uniform hemisphere.
const INV_TWO_PI: f32 = 0.5 * FRAC_1_PI;
/// `1 / (4 pi)`: the density of the uniform sphere.
const INV_FOUR_PI: f32 = 0.25 * FRAC_1_PI;

/// Two unit vectors `(t, b)` completing unit `n` to a right-handed orthonormal basis
/// `(t, b, n)`, without branches (Duff et al. 2017, "Building an Orthonormal Basis, Revisited").
///
/// `n` must be unit length; the result is as accurate as `n` is normalised. Continuous except
/// across `n.z = 0` with the sign of zero deciding (`-0.0` counts as negative).
#[inline]
#[must_use]
pub fn orthonormal_basis(n: Vec3) -> (Vec3, Vec3) {
    let sign = 1f32.copysign(n.z);
    let a = -1.0 / (sign + n.z);
    let b = n.x * n.y * a;
    (
        Vec3::new(1.0 + sign * n.x * n.x * a, sign * b, -sign * n.x),
        Vec3::new(b, sign + n.y * n.y * a, -n.y),
    )
}

/// A point of the unit disk from `u` by Shirley and Chiu's concentric map, which keeps
/// strata compact and areas proportional (density `1 / pi`, see [`concentric_disk_pdf`]).
#[inline]
#[must_use]
pub fn square_to_concentric_disk(u: [f32; 2]) -> Vec2 {
    let dx = 2.0 * u[0] - 1.0;
    let dy = 2.0 * u[1] - 1.0;
    if dx == 0.0 && dy == 0.0 {
        return Vec2::ZERO;
    }
    // The angle is pi/4 (dy / dx), or pi/2 - pi/4 (dx / dy), whose sine and cosine are the
    // cosine and sine of pi/4 (dx / dy): either way the sine and cosine of an angle within
    // pi/4 of zero.
    if dx.abs() > dy.abs() {
        let (sin, cos) = sin_cos_quarter_turn(FRAC_PI_4 * (dy / dx));
        Vec2::new(dx * cos, dx * sin)
    } else {
        let (sin, cos) = sin_cos_quarter_turn(FRAC_PI_4 * (dx / dy));
        Vec2::new(dy * sin, dy * cos)
    }
}

/// (sin x, cos x) for |x| <= pi/4, within 1.2e-7 of the exact values: Taylor polynomials in
/// Horner form with the factorials' reciprocals as constants (their remainders there are
/// below 2e-9), instead of the library's general `sincosf` call with its range reduction.
#[inline]
fn sin_cos_quarter_turn(x: f32) -> (f32, f32) {
    const S: [f32; 4] = [-1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362_880.0];
    const C: [f32; 5] = [
        -0.5,
        1.0 / 24.0,
        -1.0 / 720.0,
        1.0 / 40_320.0,
        -1.0 / 3_628_800.0,
    ];
    let z = x * x;
    let sin = x + x * z * (S[0] + z * (S[1] + z * (S[2] + z * S[3])));
    let cos = 1.0 + z * (C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * C[4]))));
    (sin, cos)
}

/// Area density of [`square_to_concentric_disk`] at `p`: `1 / pi` inside the unit disk, 0
/// outside.
#[inline]
#[must_use]
pub fn concentric_disk_pdf(p: Vec2) -> f32 {
    if p.length_squared() <= 1.0 {
        FRAC_1_PI
    } else {
        0.0
    }
}

/// A cosine-weighted direction of the `+Z` hemisphere (Malley's method on the concentric
/// disk); density [`cosine_hemisphere_pdf`]. The result is unit length up to rounding.
#[inline]
#[must_use]
pub fn square_to_cosine_hemisphere(u: [f32; 2]) -> Vec3 {
    let p = square_to_concentric_disk(u);
    Vec3::new(p.x, p.y, (1.0 - p.x * p.x - p.y * p.y).max(0.0).sqrt())
}

/// Solid-angle density of [`square_to_cosine_hemisphere`] for a direction whose cosine to
/// `+Z` is `cos_theta`: `max(0, cos_theta) / pi`.
#[inline]
#[must_use]
pub fn cosine_hemisphere_pdf(cos_theta: f32) -> f32 {
    cos_theta.max(0.0) * FRAC_1_PI
}

/// A direction of the `+Z` hemisphere distributed as `cos^exponent` of its angle to `+Z`
/// (the Phong lobe's warp); density [`power_cosine_hemisphere_pdf`]. `exponent >= 0`.
#[inline]
#[must_use]
pub fn square_to_power_cosine_hemisphere(u: [f32; 2], exponent: f32) -> Vec3 {
    let cos_theta = u[0].powf(1.0 / (exponent + 1.0));
    let sin_theta = (1.0 - cos_theta * cos_theta).max(0.0).sqrt();
    let (sin_phi, cos_phi) = (2.0 * PI * u[1]).sin_cos();
    Vec3::new(sin_theta * cos_phi, sin_theta * sin_phi, cos_theta)
}

/// Solid-angle density of [`square_to_power_cosine_hemisphere`]:
/// `(exponent + 1) / (2 pi) * max(0, cos_theta)^exponent`.
#[inline]
#[must_use]
pub fn power_cosine_hemisphere_pdf(cos_theta: f32, exponent: f32) -> f32 {
    if cos_theta > 0.0 {
        (exponent + 1.0) * INV_TWO_PI * cos_theta.min(1.0).powf(exponent)
    } else {
        0.0
    }
}

/// A uniformly distributed direction of the unit sphere; density [`uniform_sphere_pdf`].
#[inline]
#[must_use]
pub fn square_to_uniform_sphere(u: [f32; 2]) -> Vec3 {
    let z = 1.0 - 2.0 * u[0];
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (sin_phi, cos_phi) = (2.0 * PI * u[1]).sin_cos();
    Vec3::new(r * cos_phi, r * sin_phi, z)
}

/// Solid-angle density of [`square_to_uniform_sphere`]: `1 / (4 pi)`.
#[inline]
#[must_use]
pub fn uniform_sphere_pdf() -> f32 {
    INV_FOUR_PI
}

/// A uniformly distributed direction of the `+Z` hemisphere; density
/// [`uniform_hemisphere_pdf`].
#[inline]
#[must_use]
pub fn square_to_uniform_hemisphere(u: [f32; 2]) -> Vec3 {
    square_to_uniform_cone(u, 0.0)
}

/// Solid-angle density of [`square_to_uniform_hemisphere`]: `1 / (2 pi)`.
#[inline]
#[must_use]
pub fn uniform_hemisphere_pdf() -> f32 {
    INV_TWO_PI
}

/// A uniformly distributed direction of the cone of directions within angle
/// `acos(cos_max)` of `+Z`; density [`uniform_cone_pdf`]. `cos_max` in `[-1, 1]`.
#[inline]
#[must_use]
pub fn square_to_uniform_cone(u: [f32; 2], cos_max: f32) -> Vec3 {
    let z = 1.0 - u[0] * (1.0 - cos_max);
    let r = (1.0 - z * z).max(0.0).sqrt();
    let (sin_phi, cos_phi) = (2.0 * PI * u[1]).sin_cos();
    Vec3::new(r * cos_phi, r * sin_phi, z)
}

/// Solid-angle density of [`square_to_uniform_cone`]: `1 / (2 pi (1 - cos_max))`, or 0 for an
/// empty cone.
#[inline]
#[must_use]
pub fn uniform_cone_pdf(cos_max: f32) -> f32 {
    let solid_angle = 2.0 * PI * (1.0 - cos_max);
    if solid_angle > 0.0 {
        1.0 / solid_angle
    } else {
        0.0
    }
}

/// Barycentric coordinates `(b1, b2)` of a uniformly distributed point of a triangle, by
/// folding the unit square along its diagonal: the point is `p0 + b1 (p1 - p0) + b2 (p2 - p0)`.
/// Density [`uniform_triangle_pdf`] in the `(b1, b2)` plane.
#[inline]
#[must_use]
pub fn square_to_uniform_triangle(u: [f32; 2]) -> Vec2 {
    if u[0] + u[1] > 1.0 {
        Vec2::new(1.0 - u[0], 1.0 - u[1])
    } else {
        Vec2::new(u[0], u[1])
    }
}

/// Density of [`square_to_uniform_triangle`] at `b`: 2 inside the triangle
/// `b1, b2 >= 0, b1 + b2 <= 1`, 0 outside.
#[inline]
#[must_use]
pub fn uniform_triangle_pdf(b: Vec2) -> f32 {
    if b.x >= 0.0 && b.y >= 0.0 && b.x + b.y <= 1.0 {
        2.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The polynomial sine and cosine agree with the f64 library functions within 1.2e-7
    /// (one ulp near 1) on [-pi/4, pi/4], and the concentric map built on them agrees with
    /// the library's sine and cosine of its angle within 2.5e-7.
    #[test]
    fn quarter_turn_sin_cos_matches_the_library() {
        let mut worst = 0.0f64;
        for i in -20_000..=20_000 {
            let x = FRAC_PI_4 * i as f32 / 20_000.0;
            let (s, c) = sin_cos_quarter_turn(x);
            let (es, ec) = f64::from(x).sin_cos();
            let err = (f64::from(s) - es).abs().max((f64::from(c) - ec).abs());
            assert!(err < 1.2e-7, "sin_cos({x}) off by {err}");
            worst = worst.max(err);
        }
        for u in grid(200) {
            let p = square_to_concentric_disk(u);
            let (dx, dy) = (2.0 * f64::from(u[0]) - 1.0, 2.0 * f64::from(u[1]) - 1.0);
            let (r, phi) = if dx.abs() > dy.abs() {
                (dx, std::f64::consts::FRAC_PI_4 * (dy / dx))
            } else {
                (
                    dy,
                    std::f64::consts::FRAC_PI_2 - std::f64::consts::FRAC_PI_4 * (dx / dy),
                )
            };
            let e = (r * phi.cos(), r * phi.sin());
            let err = (f64::from(p.x) - e.0)
                .abs()
                .max((f64::from(p.y) - e.1).abs());
            assert!(err < 2.5e-7, "{u:?}: {p} vs {e:?}");
        }
        eprintln!("worst sin_cos {worst:e}");
    }

    /// A jittered-stratified grid of `n * n` points of `[0, 1)²`, deterministic.
    fn grid(n: usize) -> impl Iterator<Item = [f32; 2]> {
        let mut state = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1);
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut points = Vec::with_capacity(n * n);
        for i in 0..n {
            for j in 0..n {
                let a = (i as f32 + next()) / n as f32;
                let b = (j as f32 + next()) / n as f32;
                points.push([a.min(0.999_999_9), b.min(0.999_999_9)]);
            }
        }
        points.into_iter()
    }

    /// A direction density under test.
    type DirectionPdf = Box<dyn Fn(Vec3) -> f32>;

    /// The integral over the sphere of a direction density, by midpoint quadrature in
    /// `(cos theta, phi)` (which is area preserving: each cell has solid angle `4 pi / n²`).
    fn sphere_integral(pdf: impl Fn(Vec3) -> f32, n: usize) -> f64 {
        let cell = 4.0 * std::f64::consts::PI / (n * n) as f64;
        let mut sum = 0.0;
        for i in 0..n {
            for j in 0..n {
                let w = square_to_uniform_sphere([
                    (i as f32 + 0.5) / n as f32,
                    (j as f32 + 0.5) / n as f32,
                ]);
                sum += f64::from(pdf(w)) * cell;
            }
        }
        sum
    }

    #[test]
    fn basis_is_orthonormal_and_right_handed() {
        for u in grid(32) {
            let n = square_to_uniform_sphere(u);
            let (t, b) = orthonormal_basis(n);
            for v in [t, b] {
                assert!((v.length() - 1.0).abs() < 1e-5, "{n} {v}");
                assert!(v.dot(n).abs() < 1e-5, "{n} {v}");
            }
            assert!(t.dot(b).abs() < 1e-5, "{n}");
            assert!((t.cross(b) - n).length() < 1e-4, "{n}");
        }
        for n in [
            Vec3::Z,
            -Vec3::Z,
            Vec3::X,
            Vec3::new(0.0, 0.0, -0.0) + Vec3::Y,
        ] {
            let (t, b) = orthonormal_basis(n);
            assert!(t.dot(n).abs() < 1e-6 && b.dot(n).abs() < 1e-6 && t.dot(b).abs() < 1e-6);
        }
    }

    #[test]
    fn concentric_disk_stays_inside_and_is_uniform() {
        let mut quadrants = [0usize; 4];
        let mut inner = 0usize;
        let n = 64;
        for u in grid(n) {
            let p = square_to_concentric_disk(u);
            assert!(p.length() <= 1.0 + 1e-6, "{u:?} -> {p}");
            assert_eq!(concentric_disk_pdf(p), FRAC_1_PI);
            quadrants[usize::from(p.x < 0.0) * 2 + usize::from(p.y < 0.0)] += 1;
            inner += usize::from(p.length_squared() < 0.25);
        }
        let total = (n * n) as f64;
        for q in quadrants {
            assert!((q as f64 / total - 0.25).abs() < 0.01, "{quadrants:?}");
        }
        // The disk of radius 1/2 holds a quarter of the area.
        assert!((inner as f64 / total - 0.25).abs() < 0.01, "{inner}");
        assert_eq!(concentric_disk_pdf(Vec2::new(1.0, 0.1)), 0.0);
        assert_eq!(square_to_concentric_disk([0.5, 0.5]), Vec2::ZERO);
    }

    #[test]
    fn hemisphere_and_cone_warps_stay_in_their_domain() {
        for u in grid(48) {
            let c = square_to_cosine_hemisphere(u);
            assert!((c.length() - 1.0).abs() < 1e-5 && c.z >= 0.0, "{u:?} {c}");
            let p = square_to_power_cosine_hemisphere(u, 20.0);
            assert!((p.length() - 1.0).abs() < 1e-5 && p.z >= 0.0, "{u:?} {p}");
            let h = square_to_uniform_hemisphere(u);
            assert!((h.length() - 1.0).abs() < 1e-5 && h.z >= 0.0, "{u:?} {h}");
            let s = square_to_uniform_sphere(u);
            assert!((s.length() - 1.0).abs() < 1e-5, "{u:?} {s}");
            let cone = square_to_uniform_cone(u, 0.8);
            assert!(
                (cone.length() - 1.0).abs() < 1e-5 && cone.z >= 0.8 - 1e-6,
                "{cone}"
            );
            let t = square_to_uniform_triangle(u);
            assert!(uniform_triangle_pdf(t) == 2.0, "{u:?} {t}");
        }
    }

    #[test]
    fn direction_pdfs_integrate_to_one() {
        let n = 512;
        let cases: [(&str, DirectionPdf); 6] = [
            ("cosine", Box::new(|w: Vec3| cosine_hemisphere_pdf(w.z))),
            (
                "power 1",
                Box::new(|w: Vec3| power_cosine_hemisphere_pdf(w.z, 1.0)),
            ),
            (
                "power 30",
                Box::new(|w: Vec3| power_cosine_hemisphere_pdf(w.z, 30.0)),
            ),
            ("sphere", Box::new(|_| uniform_sphere_pdf())),
            (
                "hemisphere",
                Box::new(|w: Vec3| {
                    if w.z >= 0.0 {
                        uniform_hemisphere_pdf()
                    } else {
                        0.0
                    }
                }),
            ),
            (
                "cone",
                Box::new(|w: Vec3| {
                    if w.z >= 0.5 {
                        uniform_cone_pdf(0.5)
                    } else {
                        0.0
                    }
                }),
            ),
        ];
        for (name, pdf) in cases {
            let integral = sphere_integral(pdf, n);
            assert!((integral - 1.0).abs() < 5e-3, "{name}: {integral}");
        }
        // The disk and triangle densities, by quadrature over their bounding squares.
        let m = 400;
        let (mut disk, mut tri) = (0.0f64, 0.0f64);
        for i in 0..m {
            for j in 0..m {
                let (x, y) = ((i as f32 + 0.5) / m as f32, (j as f32 + 0.5) / m as f32);
                disk += f64::from(concentric_disk_pdf(Vec2::new(2.0 * x - 1.0, 2.0 * y - 1.0)))
                    * 4.0
                    / (m * m) as f64;
                tri += f64::from(uniform_triangle_pdf(Vec2::new(x, y))) / (m * m) as f64;
            }
        }
        assert!((disk - 1.0).abs() < 5e-3, "disk {disk}");
        assert!((tri - 1.0).abs() < 5e-3, "triangle {tri}");
        assert_eq!(uniform_cone_pdf(1.0), 0.0);
    }

    /// The samples follow the pdf: the mean of `cos theta` and the fraction inside a polar cap
    /// agree with the pdf's moments (computed in closed form).
    #[test]
    fn samples_follow_their_pdfs() {
        let n = 128;
        let total = (n * n) as f64;
        let check = |name: &str, warp: &dyn Fn([f32; 2]) -> Vec3, mean_cos: f64, cap: f64| {
            let (mut sum, mut inside) = (0.0f64, 0usize);
            for u in grid(n) {
                let w = warp(u);
                sum += f64::from(w.z);
                inside += usize::from(w.z > 0.5);
            }
            assert!(
                (sum / total - mean_cos).abs() < 2e-3,
                "{name} mean cos {}",
                sum / total
            );
            let frac = inside as f64 / total;
            assert!((frac - cap).abs() < 3e-3, "{name} cap {frac} vs {cap}");
        };
        // Cosine: E[cos] = 2/3, P(cos > 1/2) = 1 - 1/4.
        check("cosine", &square_to_cosine_hemisphere, 2.0 / 3.0, 0.75);
        // cos^e: E[cos] = (e+1)/(e+2), P(cos > c) = 1 - c^(e+1).
        let e = 4.0f32;
        check(
            "power",
            &|u| square_to_power_cosine_hemisphere(u, e),
            (f64::from(e) + 1.0) / (f64::from(e) + 2.0),
            1.0 - 0.5f64.powf(f64::from(e) + 1.0),
        );
        check("hemisphere", &square_to_uniform_hemisphere, 0.5, 0.5);
        check("sphere", &square_to_uniform_sphere, 0.0, 0.25);
        check("cone", &|u| square_to_uniform_cone(u, 0.0), 0.5, 0.5);
    }

    /// The power-cosine warp with exponent 1 is a cosine-weighted warp: its pdf equals the
    /// cosine pdf everywhere (the two maps differ, the densities do not).
    #[test]
    fn pdfs_agree_where_the_distributions_agree() {
        for u in grid(16) {
            let w = square_to_uniform_sphere(u);
            let a = power_cosine_hemisphere_pdf(w.z, 1.0);
            let b = cosine_hemisphere_pdf(w.z);
            assert!((a - b).abs() < 1e-6, "{w}: {a} vs {b}");
            let h = if w.z >= 0.0 {
                uniform_hemisphere_pdf()
            } else {
                0.0
            };
            let p0 = power_cosine_hemisphere_pdf(w.z, 0.0);
            assert!(w.z <= 0.0 || (h - p0).abs() < 1e-6, "{w}: {h} vs {p0}");
        }
    }
}
