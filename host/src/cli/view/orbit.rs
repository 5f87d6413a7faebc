//! Provides the viewer's camera moves: orbit about the look-at point, pan in the view plane and
//! zoom towards the look-at point, each a pure function of the camera and the input.

use glam::{Quat, Vec3};

use crate::scene::CameraDesc;

/// The camera orbited by `yaw` degrees about its up vector and `pitch` degrees about its right
/// vector, around the look-at point; the pitch stops short of the poles.
pub fn orbit(c: &CameraDesc, yaw: f32, pitch: f32) -> CameraDesc {
    let up = c.up.try_normalize().unwrap_or(Vec3::Y);
    let offset = c.position - c.look_at;
    let right = offset.cross(up).try_normalize().unwrap_or(Vec3::X);
    let yawed = Quat::from_axis_angle(up, yaw.to_radians()) * offset;
    let right = Quat::from_axis_angle(up, yaw.to_radians()) * right;
    let pitched = Quat::from_axis_angle(right, pitch.to_radians()) * yawed;
    // Keep at least 1 degree from the up axis, where the view would flip.
    let cos = pitched.normalize_or_zero().dot(up).abs();
    let offset = if cos < 0.9998 { pitched } else { yawed };
    CameraDesc {
        position: c.look_at + offset,
        ..*c
    }
}

/// The camera moved by `dx`, `dy` (fractions of the view's height) in its view plane; the
/// look-at point moves with it.
pub fn pan(c: &CameraDesc, dx: f32, dy: f32) -> CameraDesc {
    let offset = c.position - c.look_at;
    let dist = offset.length();
    let up = c.up.try_normalize().unwrap_or(Vec3::Y);
    let forward = (-offset).try_normalize().unwrap_or(Vec3::NEG_Z);
    let right = forward.cross(up).try_normalize().unwrap_or(Vec3::X);
    let true_up = right.cross(forward);
    let scale = 2.0 * dist * (c.fov_deg.to_radians() * 0.5).tan();
    let shift = (-dx * right + dy * true_up) * scale;
    CameraDesc {
        position: c.position + shift,
        look_at: c.look_at + shift,
        ..*c
    }
}

/// The camera moved towards the look-at point by the factor `factor` of its distance (> 1
/// moves away), never closer than 1e-3.
pub fn zoom(c: &CameraDesc, factor: f32) -> CameraDesc {
    let offset = c.position - c.look_at;
    let len = (offset.length() * factor).max(1e-3);
    CameraDesc {
        position: c.look_at + offset.normalize_or_zero() * len,
        ..*c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> CameraDesc {
        CameraDesc {
            position: Vec3::new(0.0, 0.0, 5.0),
            look_at: Vec3::ZERO,
            up: Vec3::Y,
            fov_deg: 40.0,
            sensor: None,
        }
    }

    #[test]
    fn orbit_keeps_the_distance_and_the_target() {
        let c = orbit(&cam(), 90.0, 0.0);
        assert!(
            (c.position - Vec3::new(5.0, 0.0, 0.0)).length() < 1e-4,
            "{c:?}"
        );
        let c = orbit(&cam(), 30.0, 20.0);
        assert!(((c.position - c.look_at).length() - 5.0).abs() < 1e-4);
        assert_eq!(c.look_at, Vec3::ZERO);
        // Pitching past the pole is refused (only the yaw applies).
        let c = orbit(&cam(), 0.0, 90.0);
        assert!((c.position - cam().position).length() < 1e-4);
    }

    #[test]
    fn pan_moves_eye_and_target_together_and_zoom_keeps_the_direction() {
        let c = pan(&cam(), 0.1, 0.0);
        assert!(c.position.x < 0.0 && (c.position - c.look_at - cam().position).length() < 1e-5);
        let z = zoom(&cam(), 0.5);
        assert!((z.position - Vec3::new(0.0, 0.0, 2.5)).length() < 1e-5);
        assert!(zoom(&cam(), 0.0).position.z >= 1e-3);
    }
}
