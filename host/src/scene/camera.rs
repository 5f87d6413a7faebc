//! Provides the scene camera: the thesis's pinhole (thesis 7.1) as TOML scenes give it, and
//! Mitsuba 3's `perspective` and `orthographic` sensors with their film window (`hdrfilm`'s size
//! and crop) and pixel filter ([`SensorSpec`], [`CameraDesc::from_sensor`]), converted to the
//! view-plane form the stages use ([`CameraInfo`], docs/architecture.md, "The frame").

use glam::{Mat4, Vec3};
use tessera_sdk::abi::{CameraInfo, PixelFilterInfo, PROJECTION_ORTHOGRAPHIC};

use super::SceneError;

/// A camera as scenes describe it: the thesis's pinhole, or a Mitsuba sensor when `sensor` is
/// set.
///
/// The viewer's moves (orbit, pan, zoom) change `position`, `look_at` and `up`; a sensor camera
/// keeps the rest of its description in `sensor` and follows them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraDesc {
    /// Eye position.
    pub position: Vec3,
    /// Point looked at.
    pub look_at: Vec3,
    /// Up vector (need not be orthogonal to the view direction, must not be parallel).
    pub up: Vec3,
    /// Vertical field of view in degrees, in (0, 180). For a perspective sensor the vertical
    /// field of view of its full film (converted from Mitsuba's `fov` and `fov_axis`); unused by
    /// an orthographic sensor.
    pub fov_deg: f32,
    /// What a Mitsuba sensor adds to the pinhole; `None` for the thesis's camera (TOML scenes,
    /// the default scene), which renders exactly as before sensors existed.
    pub sensor: Option<SensorCamera>,
}

/// The field of view axis of Mitsuba's `perspective` sensor (`fov_axis`): which extent of the
/// film `fov` spans.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FovAxis {
    /// The film's width (Mitsuba's default).
    X,
    /// The film's height.
    Y,
    /// The film's diagonal.
    Diagonal,
    /// The smaller of width and height.
    Smaller,
    /// The larger of width and height.
    Larger,
}

/// How a Mitsuba sensor projects.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Projection {
    /// `perspective`: a pinhole with field of view `fov_deg` (degrees) along `fov_axis`.
    Perspective {
        /// Mitsuba's `fov`.
        fov_deg: f32,
        /// Mitsuba's `fov_axis`.
        fov_axis: FovAxis,
    },
    /// `orthographic`: parallel rays; camera space `[-1, 1]` along x (and `[-1/aspect, 1/aspect]`
    /// along y) spans the film, scaled by `to_world`'s scale.
    Orthographic,
}

/// A pixel (reconstruction) filter, Mitsuba's `rfilter` (`src/rfilters/`). Stages importance
/// sample it (tessera-sdk's `filter` module), so every sample has weight 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PixelFilter {
    /// `box`: radius 0.5, uniform jitter inside the pixel (TOML scenes' filter).
    Box,
    /// `tent` of `radius` pixels (Mitsuba's default radius: 1).
    Tent {
        /// Support radius in pixels (> 0).
        radius: f32,
    },
    /// `gaussian` of standard deviation `stddev` pixels, cut off at 4 `stddev`.
    Gaussian {
        /// Standard deviation in pixels (> 0; Mitsuba's default 0.5).
        stddev: f32,
    },
}

impl PixelFilter {
    /// Mitsuba's filter when a film has no `<rfilter>`: the gaussian of stddev 0.5.
    pub const MITSUBA_DEFAULT: PixelFilter = PixelFilter::Gaussian { stddev: 0.5 };

    /// The filter as the ABI carries it; an error naming the key for a bad radius or stddev.
    pub fn info(&self) -> Result<PixelFilterInfo, SceneError> {
        match *self {
            PixelFilter::Box => Ok(PixelFilterInfo::BOX),
            PixelFilter::Tent { radius } if radius > 0.0 && radius.is_finite() => {
                Ok(PixelFilterInfo::tent(radius))
            }
            PixelFilter::Tent { radius } => Err(SceneError::Invalid(format!(
                "rfilter.radius: {radius} is not a positive number of pixels"
            ))),
            PixelFilter::Gaussian { stddev } if stddev > 0.0 && stddev.is_finite() => {
                Ok(PixelFilterInfo::gaussian(stddev))
            }
            PixelFilter::Gaussian { stddev } => Err(SceneError::Invalid(format!(
                "rfilter.stddev: {stddev} is not a positive number of pixels"
            ))),
        }
    }
}

/// A Mitsuba 3 sensor with its film, as the scene loader fills it from `<sensor>`, `<film
/// type="hdrfilm">` and `<rfilter>`; [`SensorSpec::default`] holds Mitsuba's defaults.
///
/// Semantics are Mitsuba's (`src/sensors/perspective.cpp`, `orthographic.cpp`,
/// `src/render/sensor.cpp`, `src/films/hdrfilm.cpp`): the camera looks along +z of `to_world`,
/// the image's left edge is camera +x and its top edge camera +y (a `look_at` transform puts
/// `up` at the top and the image's right to the right).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorSpec {
    /// Projection and its parameters.
    pub projection: Projection,
    /// Camera to world (`to_world`): affine, columns orthogonal; no scale for a perspective
    /// sensor (Mitsuba refuses it), any positive scale for an orthographic one.
    pub to_world: Mat4,
    /// `near_clip` (default 0.01): hits nearer than this depth along the view axis are skipped
    /// (the rays start on the near plane).
    pub near_clip: f32,
    /// `far_clip` (default 1e4). Geometry beyond it would be clipped; tessera does not clip and
    /// refuses a far clip that cuts the scene ([`CameraDesc::check_far_clip`]).
    pub far_clip: f32,
    /// `principal_point_offset_x` / `_y` of the perspective sensor, in units of the film's
    /// width / height (default 0).
    pub principal_point: [f32; 2],
    /// The film's `width` and `height` in pixels (hdrfilm's default 768 x 576).
    pub film: (u32, u32),
    /// The crop window `(crop_offset_x, crop_offset_y)`, `(crop_width, crop_height)`: the
    /// rendered image is this window of the full film, with the camera unchanged.
    pub crop: Option<([u32; 2], [u32; 2])>,
    /// The film's `rfilter` (Mitsuba's default: [`PixelFilter::MITSUBA_DEFAULT`]).
    pub filter: PixelFilter,
}

impl Default for SensorSpec {
    /// Mitsuba's defaults: a perspective sensor at the origin looking along +z, `fov` from the
    /// default 50 mm focal length ([`fov_from_focal_length`], along the diagonal), near and far
    /// clip 0.01 and 1e4, a 768 x 576 hdrfilm without crop, the gaussian filter.
    fn default() -> Self {
        SensorSpec {
            projection: Projection::Perspective {
                fov_deg: fov_from_focal_length(50.0),
                fov_axis: FovAxis::Diagonal,
            },
            to_world: Mat4::IDENTITY,
            near_clip: 1e-2,
            far_clip: 1e4,
            principal_point: [0.0, 0.0],
            film: (768, 576),
            crop: None,
            filter: PixelFilter::MITSUBA_DEFAULT,
        }
    }
}

/// The diagonal field of view in degrees of Mitsuba's `focal_length` in mm (a 36 x 24 mm
/// sensor, `src/render/sensor.cpp`); use it with [`FovAxis::Diagonal`].
pub fn fov_from_focal_length(mm: f32) -> f32 {
    let diagonal = f64::from(36 * 36 + 24 * 24).sqrt();
    (2.0 * (diagonal / (2.0 * f64::from(mm))).atan()).to_degrees() as f32
}

impl SensorSpec {
    /// The rendered image's size: the crop window's, or the film's without one.
    pub fn image_size(&self) -> (u32, u32) {
        match self.crop {
            Some((_, [w, h])) => (w, h),
            None => self.film,
        }
    }
}

/// What a Mitsuba sensor adds to the pinhole's position, look-at point, up vector and vertical
/// field of view (which [`CameraDesc`] keeps); built by [`CameraDesc::from_sensor`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorCamera {
    /// Orthographic rather than perspective.
    pub orthographic: bool,
    /// Lengths of `to_world`'s x, y and z columns (1 for a perspective sensor).
    pub scale: Vec3,
    /// `to_world` mirrors (negative determinant): the image's left edge is camera -x.
    pub mirrored: bool,
    /// `near_clip` (camera-space depth).
    pub near_clip: f32,
    /// `far_clip` (camera-space depth).
    pub far_clip: f32,
    /// Principal point offset in units of the film.
    pub principal_point: [f32; 2],
    /// Full film size in pixels.
    pub film: (u32, u32),
    /// Crop window offset in pixels of the film.
    pub crop_offset: [u32; 2],
    /// Crop window size in pixels (the film's without a crop).
    pub crop_size: [u32; 2],
    /// The pixel filter.
    pub filter: PixelFilterInfo,
}

impl Default for CameraDesc {
    fn default() -> Self {
        CameraDesc {
            position: Vec3::new(0.0, 0.0, 5.0),
            look_at: Vec3::ZERO,
            up: Vec3::Y,
            fov_deg: 40.0,
            sensor: None,
        }
    }
}

impl CameraDesc {
    /// The view-plane form of thesis 7.1 for an image of `width` x `height` pixels.
    ///
    /// Camera axes: z = -view direction, x = up x z, y = z x x (all normalised). The view plane
    /// lies at distance 1 along the view direction and spans the vertical field of view; the
    /// step vectors are v_X = x * plane_width / width and v_Y = -y * plane_height / height, and
    /// `top_left` is the plane's top-left corner. A sensor camera follows Mitsuba instead
    /// ([`CameraDesc::from_sensor`]).
    pub fn info(&self, width: u32, height: u32) -> Result<CameraInfo, SceneError> {
        if let Some(sensor) = &self.sensor {
            return self.sensor_info(sensor, width, height);
        }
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
            ..CameraInfo::default()
        })
    }

    /// The camera of a Mitsuba sensor: position `to_world`'s translation, looking along its +z
    /// column with its +y column up; the rest in [`CameraDesc::sensor`]. Refuses (one line
    /// naming the key) what Mitsuba refuses (scale in a perspective `to_world`, a field of view
    /// outside (0, 180), `near_clip <= 0` or `>= far_clip`, a crop window outside the film) and
    /// what tessera cannot render (a projective or shearing `to_world`, a principal point offset
    /// on an orthographic sensor).
    pub fn from_sensor(s: &SensorSpec) -> Result<CameraDesc, SceneError> {
        let bad = |m: String| Err(SceneError::Invalid(m));
        let (fw, fh) = s.film;
        if fw == 0 || fh == 0 {
            return bad(format!(
                "film: width and height must be positive, got {fw}x{fh}"
            ));
        }
        let (crop_offset, crop_size) = s.crop.unwrap_or(([0, 0], [fw, fh]));
        if crop_size[0] == 0
            || crop_size[1] == 0
            || u64::from(crop_offset[0]) + u64::from(crop_size[0]) > u64::from(fw)
            || u64::from(crop_offset[1]) + u64::from(crop_size[1]) > u64::from(fh)
        {
            return bad(format!(
                "film.crop: the window {}x{} at ({}, {}) does not lie inside the {fw}x{fh} film",
                crop_size[0], crop_size[1], crop_offset[0], crop_offset[1]
            ));
        }
        let filter = s.filter.info()?;
        let m = s.to_world;
        if !m.is_finite() {
            return bad("sensor.to_world: not finite".into());
        }
        if (m.row(3) - glam::Vec4::W).abs().max_element() > 1e-6 {
            return bad("sensor.to_world: a projective transform, not a camera placement".into());
        }
        let (x, y, z) = (
            m.x_axis.truncate(),
            m.y_axis.truncate(),
            m.z_axis.truncate(),
        );
        let scale = Vec3::new(x.length(), y.length(), z.length());
        if scale.min_element() <= 1e-12 {
            return bad("sensor.to_world: degenerate (an axis has zero length)".into());
        }
        let (xn, yn, zn) = (x / scale.x, y / scale.y, z / scale.z);
        if xn.dot(yn).abs() > 1e-3 || xn.dot(zn).abs() > 1e-3 || yn.dot(zn).abs() > 1e-3 {
            return bad("sensor.to_world: shears the camera (its axes are not orthogonal)".into());
        }
        if s.near_clip.is_nan() || s.near_clip <= 0.0 {
            return bad(format!(
                "sensor.near_clip: {} must be greater than zero",
                s.near_clip
            ));
        }
        if s.far_clip.is_nan() || s.near_clip >= s.far_clip {
            return bad(format!(
                "sensor.near_clip: {} must be smaller than far_clip ({})",
                s.near_clip, s.far_clip
            ));
        }
        if !(s.principal_point[0].is_finite() && s.principal_point[1].is_finite()) {
            return bad("sensor.principal_point_offset: not finite".into());
        }
        let aspect = f64::from(fw) / f64::from(fh);
        let (orthographic, fov_deg) = match s.projection {
            Projection::Perspective { fov_deg, fov_axis } => {
                // Mitsuba's `has_scale`: a squared column norm more than 1e-3 from 1.
                if (scale * scale - Vec3::ONE).abs().max_element() > 1e-3 {
                    return bad(
                        "sensor.to_world: scale factors are not allowed in a perspective \
                         sensor's transform (Mitsuba refuses them)"
                            .into(),
                    );
                }
                let x_fov = x_fov_deg(f64::from(fov_deg), fov_axis, aspect);
                if !(x_fov > 0.0 && x_fov < 180.0) {
                    return bad(format!(
                        "sensor.fov: the horizontal field of view ({x_fov} degrees from fov \
                         {fov_deg} along {fov_axis:?}) must lie in (0, 180)"
                    ));
                }
                let half_tan = (0.5 * x_fov.to_radians()).tan() / aspect;
                (false, (2.0 * half_tan.atan()).to_degrees() as f32)
            }
            Projection::Orthographic => {
                if s.principal_point != [0.0, 0.0] {
                    return bad(
                        "sensor.principal_point_offset: the orthographic sensor has no \
                         principal point"
                            .into(),
                    );
                }
                (true, 40.0)
            }
        };
        let position = m.w_axis.truncate();
        Ok(CameraDesc {
            position,
            look_at: position + zn,
            up: yn,
            fov_deg,
            sensor: Some(SensorCamera {
                orthographic,
                scale: if orthographic { scale } else { Vec3::ONE },
                mirrored: xn.dot(yn.cross(zn)) < 0.0,
                near_clip: s.near_clip,
                far_clip: s.far_clip,
                principal_point: s.principal_point,
                film: s.film,
                crop_offset,
                crop_size,
                filter,
            }),
        })
    }

    /// Mitsuba's rays for an image of `width` x `height` pixels: the sensor's crop window
    /// (normally exactly that size; another size samples the same window more or less finely).
    /// Film coordinates `u = (crop_x + px * crop_w / width) / film_w + principal_x` (and so for
    /// v) in `[0, 1]` map to camera space `x = t (1 - 2u)`, `y = t (1 - 2v) / aspect` at depth 1
    /// with `t` the tangent of half the horizontal field of view (perspective), or to `x = 1 -
    /// 2u`, `y = (1 - 2v) / aspect` at depth `near_clip` scaled by `to_world` (orthographic).
    fn sensor_info(
        &self,
        s: &SensorCamera,
        width: u32,
        height: u32,
    ) -> Result<CameraInfo, SceneError> {
        if width == 0 || height == 0 {
            return Err(SceneError::Invalid(format!(
                "camera: an image of {width}x{height} pixels"
            )));
        }
        if !(self.position.is_finite() && self.look_at.is_finite() && self.up.is_finite()) {
            return Err(SceneError::Invalid(
                "camera: non-finite position, look_at or up".into(),
            ));
        }
        let forward = (self.look_at - self.position)
            .try_normalize()
            .ok_or_else(|| SceneError::Invalid("camera: look_at equals position".into()))?;
        let left = self.up.cross(forward).try_normalize().ok_or_else(|| {
            SceneError::Invalid("camera.up: parallel to the view direction (or zero)".into())
        })?;
        let up = forward.cross(left);
        // Camera +x: the image's left edge (Mitsuba's look_at), or its right one if mirrored.
        let cam_x = if s.mirrored { -left } else { left };
        let (fw, fh) = (s.film.0 as f32, s.film.1 as f32);
        let aspect = fw / fh;
        let du = s.crop_size[0] as f32 / width as f32 / fw;
        let dv = s.crop_size[1] as f32 / height as f32 / fh;
        let u0 = s.crop_offset[0] as f32 / fw + s.principal_point[0];
        let v0 = s.crop_offset[1] as f32 / fh + s.principal_point[1];
        let filter = s.filter;
        if s.orthographic {
            let (x, y, z) = (cam_x * s.scale.x, up * s.scale.y, forward * s.scale.z);
            let top_left = self.position
                + x * (1.0 - 2.0 * u0)
                + y * ((1.0 - 2.0 * v0) / aspect)
                + z * s.near_clip;
            return Ok(CameraInfo {
                position: self.position.into(),
                top_left: top_left.into(),
                step_x: (x * (-2.0 * du)).into(),
                step_y: (y * (-2.0 * dv / aspect)).into(),
                projection: PROJECTION_ORTHOGRAPHIC,
                direction: forward.into(),
                near_clip: 0.0,
                filter,
            });
        }
        if !(self.fov_deg > 0.0 && self.fov_deg < 180.0) {
            return Err(SceneError::Invalid(format!(
                "camera.fov: {} degrees is outside (0, 180)",
                self.fov_deg
            )));
        }
        let ty = (self.fov_deg.to_radians() * 0.5).tan();
        let tx = ty * aspect;
        let top_left = self.position
            + forward
            + cam_x * (tx * (1.0 - 2.0 * u0))
            + up * (ty * (1.0 - 2.0 * v0));
        Ok(CameraInfo {
            position: self.position.into(),
            top_left: top_left.into(),
            step_x: (cam_x * (-2.0 * tx * du)).into(),
            step_y: (up * (-2.0 * ty * dv)).into(),
            near_clip: s.near_clip,
            filter,
            ..CameraInfo::default()
        })
    }

    /// Refuses a sensor whose `far_clip` would cut geometry inside the scene bounds `(lo, hi)`
    /// (Mitsuba ends camera rays at that depth; tessera's rays have no end): an error naming
    /// `sensor.far_clip` and the depth it would need. The pinhole has no far clip.
    pub fn check_far_clip(&self, (lo, hi): (Vec3, Vec3)) -> Result<(), SceneError> {
        let Some(s) = &self.sensor else {
            return Ok(());
        };
        if !(lo.cmple(hi).all()) {
            return Ok(());
        }
        let forward = (self.look_at - self.position).normalize_or_zero();
        let deepest = (0..8)
            .map(|i| {
                let c = Vec3::new(
                    if i & 1 == 0 { lo.x } else { hi.x },
                    if i & 2 == 0 { lo.y } else { hi.y },
                    if i & 4 == 0 { lo.z } else { hi.z },
                );
                (c - self.position).dot(forward)
            })
            .fold(f32::NEG_INFINITY, f32::max);
        let limit = if s.orthographic {
            s.near_clip * s.scale.z + (s.far_clip - s.near_clip)
        } else {
            s.far_clip
        };
        if deepest > limit {
            return Err(SceneError::Invalid(format!(
                "sensor.far_clip: {} would cut the scene (its bounds reach depth {deepest}); \
                 tessera does not clip camera rays, so raise far_clip above that",
                s.far_clip
            )));
        }
        Ok(())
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

/// Mitsuba's `parse_fov`: the horizontal field of view (degrees) for `fov` along `axis` on a
/// film of aspect `aspect` (width / height).
fn x_fov_deg(fov: f64, axis: FovAxis, aspect: f64) -> f64 {
    let axis = match axis {
        FovAxis::Smaller if aspect > 1.0 => FovAxis::Y,
        FovAxis::Smaller => FovAxis::X,
        FovAxis::Larger if aspect > 1.0 => FovAxis::X,
        FovAxis::Larger => FovAxis::Y,
        a => a,
    };
    match axis {
        FovAxis::Y => (2.0 * ((0.5 * fov.to_radians()).tan() * aspect).atan()).to_degrees(),
        FovAxis::Diagonal => {
            let diagonal = 2.0 * (0.5 * fov.to_radians()).tan();
            let width = diagonal / (1.0 + 1.0 / (aspect * aspect)).sqrt();
            (2.0 * (width * 0.5).atan()).to_degrees()
        }
        _ => fov,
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
            sensor: None,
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
            sensor: None,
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

    /// (case, [sx, sy], origin, unit direction).
    type MitsubaRay = (&'static str, [f32; 2], [f32; 3], [f32; 3]);

    /// Rays of Mitsuba 3.9.1's `sensor.sample_ray` (scalar_rgb) at pixel-plane points (sx, sy)
    /// of the rendered image (position sample `(sx / width, sy / height)`): (case, [sx, sy],
    /// origin, unit direction). Printed by `python scripts/mitsuba_camera_rays.py` (with
    /// Mitsuba 3.9.1 installed), which builds each case's sensor with `mi.load_dict` (the same
    /// parameters as [`mitsuba_case`]) and prints `ray.o`, `ray.d` of `s.sample_ray(0, 0.5, mi.Point2f(sx / w, sy / h),
    /// mi.Point2f(0.5, 0.5))`.
    const MITSUBA_RAYS: &[MitsubaRay] = &[
        (
            "x",
            [0.0, 0.0],
            [0.99279225, 1.9985211, 2.9914753],
            [-0.64006716, -0.13132809, -0.7570119],
        ),
        (
            "x",
            [64.0, 48.0],
            [1.0014935, 1.9929074, 2.991382],
            [0.13262302, -0.62983805, -0.7653205],
        ),
        (
            "x",
            [32.0, 24.0],
            [0.99714285, 1.9957143, 2.9914286],
            [-0.28571436, -0.42857143, -0.8571429],
        ),
        (
            "x",
            [10.25, 7.5],
            [0.9941825, 1.997644, 2.9914505],
            [-0.54850703, -0.22213897, -0.8060983],
        ),
        (
            "y",
            [0.0, 0.0],
            [0.99134207, 1.9994568, 2.9914908],
            [-0.7124995, -0.04470739, -0.7002468],
        ),
        (
            "y",
            [64.0, 48.0],
            [1.0029436, 1.9919719, 2.9913661],
            [0.24224623, -0.66067255, -0.710513],
        ),
        (
            "y",
            [32.0, 24.0],
            [0.99714285, 1.9957143, 2.9914286],
            [-0.28571436, -0.42857143, -0.8571429],
        ),
        (
            "y",
            [10.25, 7.5],
            [0.9931957, 1.9982872, 2.9914577],
            [-0.61552304, -0.15494032, -0.7727387],
        ),
        (
            "diagonal",
            [0.0, 0.0],
            [0.99366236, 1.9979597, 2.991466],
            [-0.5855201, -0.18849385, -0.7884392],
        ),
        (
            "diagonal",
            [64.0, 48.0],
            [1.0006233, 1.9934688, 2.9913912],
            [0.057588834, -0.603403, -0.7953544],
        ),
        (
            "diagonal",
            [32.0, 24.0],
            [0.99714285, 1.9957143, 2.9914286],
            [-0.28571433, -0.42857143, -0.8571429],
        ),
        (
            "diagonal",
            [10.25, 7.5],
            [0.9947746, 1.9972581, 2.991446],
            [-0.50283384, -0.26385403, -0.8231278],
        ),
        (
            "smaller",
            [0.0, 0.0],
            [0.9924648, 2.0007043, 2.990493],
            [-0.62010473, 0.057953503, -0.7823755],
        ),
        (
            "smaller",
            [48.0, 64.0],
            [1.0018209, 1.9907243, 2.9923642],
            [0.14985149, -0.7633334, -0.62838435],
        ),
        (
            "smaller",
            [24.0, 32.0],
            [0.99714285, 1.9957143, 2.9914286],
            [-0.28571436, -0.4285714, -0.8571429],
        ),
        (
            "smaller",
            [10.25, 7.5],
            [0.9943185, 1.9995347, 2.99046],
            [-0.51122457, -0.04186722, -0.85842687],
        ),
        (
            "larger",
            [0.0, 0.0],
            [0.9936343, 1.9994568, 2.990727],
            [-0.5652907, -0.04824315, -0.8234799],
        ),
        (
            "larger",
            [48.0, 64.0],
            [1.0006514, 1.9919719, 2.9921303],
            [0.057846554, -0.71292305, -0.6988525],
        ),
        (
            "larger",
            [24.0, 32.0],
            [0.99714285, 1.9957143, 2.9914286],
            [-0.28571433, -0.42857143, -0.8571429],
        ),
        (
            "larger",
            [10.25, 7.5],
            [0.99502456, 1.9985796, 2.990702],
            [-0.4675836, -0.13348708, -0.87381166],
        ),
        (
            "principal",
            [0.0, 0.0],
            [0.99353606, 1.9988018, 2.991087],
            [-0.5836443, -0.108187586, -0.8047702],
        ),
        (
            "principal",
            [64.0, 48.0],
            [1.0022373, 1.9931881, 2.9909935],
            [0.19434407, -0.5917244, -0.7823636],
        ),
        (
            "principal",
            [32.0, 24.0],
            [0.99788666, 1.9959949, 2.9910402],
            [-0.21051078, -0.39894462, -0.8924845],
        ),
        (
            "principal",
            [10.25, 7.5],
            [0.99492633, 1.9979247, 2.9910622],
            [-0.48390275, -0.19793507, -0.8524435],
        ),
        (
            "crop",
            [0.0, 0.0],
            [0.9938448, 1.9980533, 2.9913585],
            [-0.5706264, -0.18047044, -0.8011342],
        ),
        (
            "crop",
            [32.0, 24.0],
            [0.9981954, 1.9952465, 2.9913116],
            [-0.17926049, -0.47219798, -0.863073],
        ),
        (
            "crop",
            [16.0, 12.0],
            [0.99602014, 1.9966499, 2.991335],
            [-0.39378762, -0.3314745, -0.85735416],
        ),
        (
            "crop",
            [10.25, 7.5],
            [0.9952351, 1.9971762, 2.9913335],
            [-0.463278, -0.27455115, -0.84261215],
        ),
        (
            "near",
            [0.0, 0.0],
            [-0.4415488, 1.704225, 1.2950702],
            [-0.6400672, -0.13132812, -0.75701195],
        ),
        (
            "near",
            [64.0, 48.0],
            [1.2986914, 0.5814893, 1.276358],
            [0.13262302, -0.629838, -0.7653204],
        ),
        (
            "near",
            [32.0, 24.0],
            [0.42857128, 1.1428571, 1.2857141],
            [-0.28571436, -0.42857143, -0.8571429],
        ),
        (
            "near",
            [10.25, 7.5],
            [-0.1634963, 1.5287975, 1.2900999],
            [-0.5485071, -0.222139, -0.8060983],
        ),
        (
            "ortho",
            [0.0, 0.0],
            [-1.3451576, 3.8186069, 2.2890823],
            [-0.28571427, -0.4285714, -0.8571428],
        ),
        (
            "ortho",
            [64.0, 48.0],
            [3.0594428, -0.24717832, 2.8537748],
            [-0.28571427, -0.4285714, -0.8571428],
        ),
        (
            "ortho",
            [32.0, 24.0],
            [0.8571426, 1.7857145, 2.5714285],
            [-0.28571427, -0.4285714, -0.8571428],
        ),
        (
            "ortho",
            [10.25, 7.5],
            [-0.6421156, 3.1833282, 2.3723743],
            [-0.28571427, -0.4285714, -0.8571428],
        ),
    ];

    /// The sensors of [`MITSUBA_RAYS`]: a 64x48 film (48x64 for `smaller` / `larger`), fov 45,
    /// `look_at(origin=[1,2,3], target=[0,0.5,0], up=[0,1,0])`, default clips unless noted.
    fn mitsuba_case(name: &str) -> SensorSpec {
        // Mitsuba's `look_at(origin=[1,2,3], target=[0,0.5,0], up=[0,1,0])`: columns left =
        // up x dir, up' = dir x left, dir, origin.
        let origin = Vec3::new(1.0, 2.0, 3.0);
        let dir = (Vec3::new(0.0, 0.5, 0.0) - origin).normalize();
        let left = Vec3::Y.cross(dir).normalize();
        let look = Mat4::from_cols(
            left.extend(0.0),
            dir.cross(left).extend(0.0),
            dir.extend(0.0),
            origin.extend(1.0),
        );
        let persp = |axis| Projection::Perspective {
            fov_deg: 45.0,
            fov_axis: axis,
        };
        let base = SensorSpec {
            projection: persp(FovAxis::X),
            to_world: look,
            film: (64, 48),
            ..SensorSpec::default()
        };
        match name {
            "x" => base,
            "y" => SensorSpec {
                projection: persp(FovAxis::Y),
                ..base
            },
            "diagonal" => SensorSpec {
                projection: persp(FovAxis::Diagonal),
                ..base
            },
            "smaller" => SensorSpec {
                projection: persp(FovAxis::Smaller),
                film: (48, 64),
                ..base
            },
            "larger" => SensorSpec {
                projection: persp(FovAxis::Larger),
                film: (48, 64),
                ..base
            },
            "principal" => SensorSpec {
                principal_point: [0.1, -0.05],
                ..base
            },
            "crop" => SensorSpec {
                crop: Some(([8, 4], [32, 24])),
                ..base
            },
            "near" => SensorSpec {
                near_clip: 2.0,
                ..base
            },
            "ortho" => SensorSpec {
                projection: Projection::Orthographic,
                near_clip: 0.5,
                to_world: look * Mat4::from_scale(Vec3::new(2.0, 3.0, 1.0)),
                ..base
            },
            _ => unreachable!("{name}"),
        }
    }

    #[test]
    fn sensor_rays_match_mitsuba_for_every_fov_axis_ortho_principal_point_crop_and_near_clip() {
        // Tolerance: 1e-5 on unit directions and 1e-5 (relative to a scene of size ~3) on
        // origins; Mitsuba computes in f32 through 4x4 matrices, we through the view plane.
        for &(name, [sx, sy], o, d) in MITSUBA_RAYS {
            let spec = mitsuba_case(name);
            let (w, h) = spec.image_size();
            let info = CameraDesc::from_sensor(&spec).unwrap().info(w, h).unwrap();
            let (origin, dir) = info.primary_ray(sx, sy);
            let dir = dir.normalize();
            let (o, d) = (Vec3::from(o), Vec3::from(d));
            assert!(
                (origin - o).abs().max_element() < 1e-5 * 3.0,
                "{name} at ({sx}, {sy}): origin {origin} vs Mitsuba {o}"
            );
            assert!(
                (dir - d).abs().max_element() < 1e-5,
                "{name} at ({sx}, {sy}): direction {dir} vs Mitsuba {d}"
            );
        }
    }

    #[test]
    fn sensor_image_size_is_the_crop_and_the_default_film_is_768x576() {
        let spec = SensorSpec::default();
        assert_eq!(spec.image_size(), (768, 576));
        assert_eq!(mitsuba_case("crop").image_size(), (32, 24));
        assert!(matches!(spec.filter, PixelFilter::Gaussian { stddev } if stddev == 0.5));
        // 50 mm on a 36x24 mm sensor: 2 atan(43.27 / 100) = 46.793 degrees diagonal.
        assert!((fov_from_focal_length(50.0) - 46.793).abs() < 1e-3);
    }

    #[test]
    fn bad_sensors_are_refused_with_the_key() {
        let base = mitsuba_case("x");
        let cases = [
            (
                SensorSpec {
                    near_clip: 0.0,
                    ..base
                },
                "sensor.near_clip",
            ),
            (
                SensorSpec {
                    far_clip: 0.001,
                    ..base
                },
                "sensor.near_clip",
            ),
            (
                SensorSpec {
                    to_world: base.to_world * Mat4::from_scale(Vec3::splat(2.0)),
                    ..base
                },
                "scale factors",
            ),
            (
                SensorSpec {
                    projection: Projection::Perspective {
                        fov_deg: 180.0,
                        fov_axis: FovAxis::X,
                    },
                    ..base
                },
                "sensor.fov",
            ),
            (
                SensorSpec {
                    crop: Some(([40, 0], [32, 24])),
                    ..base
                },
                "film.crop",
            ),
            (
                SensorSpec {
                    filter: PixelFilter::Tent { radius: -1.0 },
                    ..base
                },
                "rfilter.radius",
            ),
            (
                SensorSpec {
                    to_world: Mat4::from_cols_array(&[
                        1.0, 0.0, 0.0, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0,
                        1.0,
                    ]),
                    ..base
                },
                "shears",
            ),
            (
                SensorSpec {
                    projection: Projection::Orthographic,
                    principal_point: [0.1, 0.0],
                    ..base
                },
                "principal_point",
            ),
        ];
        for (spec, key) in cases {
            let e = CameraDesc::from_sensor(&spec).unwrap_err().to_string();
            assert!(e.contains(key), "{key}: {e}");
            assert!(!e.contains('\n'), "one line: {e}");
        }
    }

    #[test]
    fn far_clip_cutting_the_scene_is_refused_and_a_far_one_accepted() {
        let cam = CameraDesc::from_sensor(&SensorSpec {
            far_clip: 6.0,
            ..mitsuba_case("x")
        })
        .unwrap();
        // The camera at (1, 2, 3) sees the box [-1, 1]^3 at depths up to 5.29 (its corner
        // (-1, -1, -1)), the box [-10, 10]^3 up to 19.4.
        let near_box = (Vec3::splat(-1.0), Vec3::splat(1.0));
        assert!(cam.check_far_clip(near_box).is_ok());
        let far_box = (Vec3::splat(-10.0), Vec3::splat(10.0));
        let e = cam.check_far_clip(far_box).unwrap_err().to_string();
        assert!(e.contains("sensor.far_clip"), "{e}");
        // The pinhole has no far clip.
        assert!(CameraDesc::default().check_far_clip(far_box).is_ok());
    }

    #[test]
    fn a_sensor_camera_follows_the_viewers_orbit() {
        let cam = CameraDesc::from_sensor(&mitsuba_case("x")).unwrap();
        let moved = cam.orbit(30.0);
        let (a, b) = (cam.info(64, 48).unwrap(), moved.info(64, 48).unwrap());
        assert_ne!(a.top_left, b.top_left, "the view changed");
        assert_eq!((a.step_x == b.step_x, a.filter), (false, b.filter));
    }
}
