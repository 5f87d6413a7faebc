//! Provides geometric helpers for stages that shoot their own rays: moving a ray origin off the
//! surface it starts on.

use glam::Vec3;

/// Moves a ray origin off the surface along the geometric normal `n` so the new ray cannot hit
/// the surface it starts on, by an amount that scales with the magnitude of `p`: Wächter and
/// Binder's integer offset ("A Fast and Robust Method for Avoiding Self-Intersection", Ray
/// Tracing Gems ch. 6) covers the error of the hit point per component, and an extra offset of
/// 2e-6 |p|_max along `n` covers the error of the next intersection test, whose coordinates are
/// relative to the origin (at scale 1e5 a plane through y = 0 otherwise shows acne).
///
/// `n` is the unit geometric normal on the side the new ray leaves to (for a ray through the
/// surface, the negated normal). The engine's own bounces and shadow rays use this function.
#[must_use]
#[inline]
pub fn offset_ray_origin(p: Vec3, n: Vec3) -> Vec3 {
    wachter_binder(p, n) + n * (p.abs().max_element() * 2e-6)
}

#[inline]
fn wachter_binder(p: Vec3, n: Vec3) -> Vec3 {
    const ORIGIN: f32 = 1.0 / 32.0;
    const FLOAT_SCALE: f32 = 1.0 / 65536.0;
    const INT_SCALE: f32 = 256.0;
    let of_i = (n * INT_SCALE).as_ivec3();
    let shift = |p: f32, o: i32| -> f32 {
        let bits = p.to_bits() as i32;
        f32::from_bits(if p < 0.0 { bits - o } else { bits + o } as u32)
    };
    let p_i = Vec3::new(shift(p.x, of_i.x), shift(p.y, of_i.y), shift(p.z, of_i.z));
    let pick = |p: f32, pi: f32, n: f32| {
        if p.abs() < ORIGIN {
            p + FLOAT_SCALE * n
        } else {
            pi
        }
    };
    Vec3::new(
        pick(p.x, p_i.x, n.x),
        pick(p.y, p_i.y, n.y),
        pick(p.z, p_i.z, n.z),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn offset_moves_to_the_normal_side_at_every_scale() {
        for scale in [1e-4f32, 1.0, 1e5] {
            for p in [Vec3::new(0.3, -0.7, 0.1) * scale, Vec3::ZERO] {
                let n = Vec3::new(0.2, 0.9, -0.3).normalize();
                let q = offset_ray_origin(p, n);
                assert!((q - p).dot(n) > 0.0, "scale {scale}: {p} -> {q}");
                assert!((q - p).length() < 1e-3 * scale.max(1.0));
            }
        }
    }
}
