//! Provides the pinhole camera and its conversion to the thesis's view-plane form (thesis 7.1).

use glam::Vec3;
use tessera_sdk::abi::CameraInfo;

use super::SceneError;

/// A pinhole camera as scenes describe it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraDesc {
    /// Eye position.
    pub position: Vec3,
    /// Point looked at.
    pub look_at: Vec3,
    /// Up vector (need not be orthogonal to the view direction, must not be parallel).
    pub up: Vec3,
    /// Vertical field of view in degrees, in (0, 180).
    pub fov_deg: f32,
}

impl Default for CameraDesc {
    fn default() -> Self {
        CameraDesc {
            position: Vec3::new(0.0, 0.0, 5.0),
            look_at: Vec3::ZERO,
            up: Vec3::Y,
            fov_deg: 40.0,
        }
    }
}

impl CameraDesc {
    /// The view-plane form of thesis 7.1 for an image of `width` x `height` pixels.
    ///
    /// Camera axes: z = -view direction, x = up x z, y = z x x (all normalised). The view plane
    /// lies at distance 1 along the view direction and spans the vertical field of view; the
    /// step vectors are v_X = x * plane_width / width and v_Y = -y * plane_height / height, and
    /// `top_left` is the plane's top-left corner.
    pub fn info(&self, width: u32, height: u32) -> Result<CameraInfo, SceneError> {
        if !(self.fov_deg > 0.0 && self.fov_deg < 180.0) {
            return Err(SceneError::Invalid(format!(
                "camera.fov: {} degrees is outside (0, 180)",
                self.fov_deg
            )));
        }
        if !(self.position.is_finite() && self.look_at.is_finite() && self.up.is_finite()) {
            return Err(SceneError::Invalid(
                "camera: non-finite position, look_at or up".into(),
            ));
        }
        let view = (self.look_at - self.position)
            .try_normalize()
            .ok_or_else(|| SceneError::Invalid("camera: look_at equals position".into()))?;
        let z = -view;
        let x = self.up.cross(z).try_normalize().ok_or_else(|| {
            SceneError::Invalid("camera.up: parallel to the view direction (or zero)".into())
        })?;
        let y = z.cross(x).normalize();
        let half_h = (self.fov_deg.to_radians() * 0.5).tan();
        let half_w = half_h * width as f32 / height as f32;
        let step_x = x * (2.0 * half_w / width as f32);
        let step_y = -y * (2.0 * half_h / height as f32);
        let top_left = self.position + view - x * half_w + y * half_h;
        Ok(CameraInfo {
            position: self.position.into(),
            top_left: top_left.into(),
            step_x: step_x.into(),
            step_y: step_y.into(),
        })
    }

    /// The camera orbited by `degrees` about its look-at point around its up vector (a zero
    /// up vector orbits around +y). `render --camera-change-at` moves the camera this way.
    #[must_use]
    pub fn orbit(&self, degrees: f32) -> CameraDesc {
        let rot = glam::Mat3::from_axis_angle(
            self.up.try_normalize().unwrap_or(Vec3::Y),
            degrees.to_radians(),
        );
        CameraDesc {
            position: self.look_at + rot * (self.position - self.look_at),
            ..*self
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orbit_turns_about_the_look_at_point_and_keeps_the_rest() {
        let cam = CameraDesc {
            position: Vec3::new(0.0, 1.0, 4.0),
            look_at: Vec3::new(0.0, 1.0, 0.0),
            up: Vec3::Y,
            fov_deg: 30.0,
        };
        let c = cam.orbit(90.0);
        assert!(
            (c.position - Vec3::new(4.0, 1.0, 0.0)).length() < 1e-5,
            "{c:?}"
        );
        assert_eq!(
            (c.look_at, c.up, c.fov_deg),
            (cam.look_at, cam.up, cam.fov_deg)
        );
        let back = (0..4).fold(cam, |c, _| c.orbit(90.0));
        assert!((back.position - cam.position).length() < 1e-5);
    }

    #[test]
    fn centre_ray_points_along_view_and_corners_span_the_fov() {
        let cam = CameraDesc {
            position: Vec3::new(1.0, 2.0, 3.0),
            look_at: Vec3::new(1.0, 2.0, -7.0),
            up: Vec3::Y,
            fov_deg: 90.0,
        };
        let info = cam.info(200, 100).unwrap();
        let (o, d) = info.primary_ray(100.0, 50.0);
        assert!((o - cam.position).length() < 1e-6);
        assert!((d.normalize() - Vec3::NEG_Z).length() < 1e-5, "{d}");
        // Top edge centre: 45 degrees up for a 90 degree vertical fov.
        let (_, top) = info.primary_ray(100.0, 0.0);
        assert!((top.normalize().dot(Vec3::Y) - 45f32.to_radians().sin()).abs() < 1e-5);
        // Pixel x grows to the right (+x), pixel y grows downwards.
        let (_, right) = info.primary_ray(200.0, 50.0);
        assert!(right.x > 0.0);
        let (_, bottom) = info.primary_ray(100.0, 100.0);
        assert!(bottom.y < 0.0);
    }

    #[test]
    fn bad_cameras_are_refused_with_the_key() {
        let mut cam = CameraDesc {
            up: Vec3::NEG_Z,
            ..Default::default()
        };
        let e = cam.info(10, 10).unwrap_err().to_string();
        assert!(e.contains("camera.up"), "{e}");
        cam = CameraDesc {
            fov_deg: 0.0,
            ..Default::default()
        };
        assert!(cam
            .info(10, 10)
            .unwrap_err()
            .to_string()
            .contains("camera.fov"));
        cam = CameraDesc {
            fov_deg: 180.0,
            ..Default::default()
        };
        assert!(cam
            .info(10, 10)
            .unwrap_err()
            .to_string()
            .contains("camera.fov"));
    }
}
