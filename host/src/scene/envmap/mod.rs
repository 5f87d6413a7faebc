//! Provides [`EnvMap`], a latitude-longitude (equirectangular) HDR environment
//! map with bilinear and nearest-texel radiance lookups and luminance-based
//! importance sampling for next-event estimation.
//!
//! # Conventions
//!
//! * World space is Y up. A direction `d` maps to image coordinates
//!   `u = 0.5 + atan2(d.x, -d.z) / (2 pi)` (wrapping at the seam, where
//!   `atan2 = ±pi`, i.e. the `+Z` direction) and `v = acos(d.y / |d|) / pi`.
//!   `v = 0` is straight up (`+Y`, the top row of the image), `u = 0.5` is
//!   `-Z`, `u = 0.75` is `+X`. Internally `v` is computed as
//!   `atan2(sqrt(d.x^2 + d.z^2), d.y) / pi`, which is the same angle but stays
//!   accurate near the poles and does not need a normalised `d`.
//! * `rotation` turns the map about `+Y`; positive angles are
//!   counter-clockwise seen from above (right-handed), so with a rotation of
//!   90 degrees the content that was in direction `+X` appears in direction
//!   `-Z`.
//! * Texel `(i, j)` (column `i`, row `j`, row-major, row 0 at the top) covers
//!   `u` in `[i / W, (i + 1) / W)` and `v` in `[j / H, (j + 1) / H)`.
//!
//! # Sampling and unbiasedness
//!
//! [`EnvMap::sample`] picks a texel with probability proportional to
//! `luminance * solid_angle(texel)` (the solid angle of a texel is exactly
//! proportional to `sin(theta)` at its row centre) and then a direction
//! uniformly, in solid angle, inside that texel. The solid-angle density is
//! therefore piecewise constant per texel and equals
//! `luminance(texel) / sum(luminance * solid_angle)`, which is what
//! [`EnvMap::pdf`] returns.
//!
//! The radiance returned by `sample` is [`EnvMap::radiance_nearest`] of the
//! returned direction (the piecewise-constant texel value), and the returned
//! pdf is [`EnvMap::pdf`] of that direction. Because the density is exact and
//! non-zero wherever `radiance_nearest` is non-zero, the estimator
//! `radiance_nearest(d) / pdf(d)` is an unbiased estimate of the integral of
//! `radiance_nearest` over the sphere (with uniform, continuous `u`); its
//! luminance is even constant (zero variance). Do not pair `pdf` with the
//! bilinear [`EnvMap::radiance`] for NEE: bilinear filtering spreads light
//! into black texels whose pdf is 0, so that part would never be sampled
//! (bias). For MIS, evaluate escaped rays with `radiance_nearest` as well so
//! that both strategies estimate the same function; `radiance` is meant for
//! what the camera sees directly.
//!
//! CDFs are built and stored in `f64`, so very bright suns (tens of
//! thousands) next to dim texels neither overflow nor lose the dim texels.
//! The remaining resolution limit is that of the `f32` random numbers: a
//! texel whose CDF interval is narrower than the spacing of `f32` values
//! (about `6e-8` near 1) may be unreachable.
//!
//! # Robustness
//!
//! No method panics. Zero, non-finite, tiny or huge directions are handled:
//! zero and non-finite directions give zero radiance and zero pdf. Texel
//! values are sanitised on construction: non-finite texels become 0 (and are
//! counted, see [`EnvMap::non_finite_texels`]; a scene file reports the count
//! as a warning), negative components are clamped to 0 (without a warning:
//! lossy compression such as DWAB leaves small negative ringing in most real
//! maps, every committed one included), values are multiplied by the
//! intensity and capped at `1e30`, and texels whose luminance is below
//! `1e-30` times the mean luminance are flushed to 0 so that every texel with
//! non-zero radiance has a pdf that is representable (non-zero) in `f32`.
//! Files that are not regular (a directory, a device, a FIFO) are refused
//! before they are opened.
//!
//! The map, its construction and its lookups live here; the sampling
//! distribution (CDFs, [`EnvMap::sample`], [`EnvMap::pdf`]) is in
//! `sampling`. Files are read by [`crate::film::exr`].

use glam::Vec3;
use std::f64::consts::PI;
use std::path::Path;

use crate::film::exr::read_exr;

pub(crate) mod hdr;
mod sampling;

/// Largest texel component value kept after scaling by the intensity.
const MAX_TEXEL_VALUE: f32 = 1e30;
/// Largest `f64` strictly below 1.
const ONE_BELOW: f64 = 1.0 - f64::EPSILON / 2.0;

/// Error returned by [`EnvMap::load`]; displays as one line naming the file
/// and the cause.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct EnvMapError {
    /// The path that was being loaded, as given.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

/// A lat-long environment map, Y up.
///
/// Direction `d` maps to `u = 0.5 + atan2(d.x, -d.z) / (2 pi)` (wrapping) and
/// `v = acos(clamp(d.y)) / pi` (for normalised `d`; `v = 0` is straight up,
/// the top row of the image). `rotation` (radians) turns the map about `+Y`
/// (positive = counter-clockwise seen from above); `intensity` scales
/// radiance. See the module documentation for the sampling contract.
#[derive(Clone)]
pub struct EnvMap {
    width: usize,
    height: usize,
    /// Row-major texels, clamped to `>= 0`, already multiplied by intensity.
    texels: Vec<Vec3>,
    /// Rotation about +Y in radians.
    rotation: f32,
    /// `rotation / (2 pi)` reduced to `[0, 1)`: `u_map = u_world + rot_u`.
    rot_u: f64,
    /// Marginal CDF over rows, `height + 1` entries, `[0] = 0`, `[height] = 1`
    /// (all zero for a black map).
    marginal_cdf: Vec<f64>,
    /// Conditional CDFs over columns, `width + 1` entries per row.
    conditional_cdf: Vec<f64>,
    /// `1 / sum(luminance * solid_angle)`, or 0 for a black map.
    inv_total_power: f64,
    /// Solid-angle weighted mean radiance of the texels.
    average: Vec3,
    /// Number of input texels that had a non-finite component.
    non_finite: usize,
    /// World to map space (orthonormal) for a map in Mitsuba's frame
    /// ([`EnvMap::with_mitsuba_to_world`]); `None`: world space is map space.
    to_local: Option<glam::Mat3>,
    /// Mitsuba's row placement for [`EnvMap::radiance`]: row `j`'s centre at
    /// `v = j / (H - 1)` (the first and last rows on the poles) instead of
    /// `(j + 0.5) / H`.
    mitsuba_rows: bool,
}

impl std::fmt::Debug for EnvMap {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("EnvMap")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("rotation", &self.rotation)
            .field("average", &self.average)
            .field("non_finite_texels", &self.non_finite)
            .finish_non_exhaustive()
    }
}

/// Rec. 709 luminance in `f64` (strictly positive for any non-negative,
/// non-zero colour).
fn luminance(c: Vec3) -> f64 {
    0.2126 * f64::from(c.x) + 0.7152 * f64::from(c.y) + 0.0722 * f64::from(c.z)
}

impl EnvMap {
    /// Loads an OpenEXR environment map, or a Radiance RGBE one (`.hdr`, `.pic`: flat or
    /// run-length-encoded scanlines, the standard `-Y H +X W` orientation).
    ///
    /// Uses the first layer that has `R`, `G` and `B` channels (any sample
    /// type); if no layer has them, the first layer with a `Y` channel is
    /// used with Y replicated to RGB. The data window is used as the image.
    /// Texels are sanitised as described in the module documentation
    /// (negative values from lossy compression are clamped to 0; non-finite
    /// texels are set to 0 and counted in [`EnvMap::non_finite_texels`]).
    /// `intensity` scales radiance (non-finite or negative gives a black
    /// map) and `rotation_deg` turns the map about `+Y` (counter-clockwise
    /// seen from above).
    ///
    /// # Errors
    ///
    /// Returns an [`EnvMapError`] naming the file and the cause when the file
    /// cannot be read or is not a regular file (a directory, a device, a
    /// FIFO), is not an OpenEXR file, is truncated or corrupt, has no layer
    /// with R/G/B (or Y) channels (the message names the missing channels),
    /// has subsampled colour channels, has zero size, or is larger than 2^28
    /// texels ([`crate::film::exr::MAX_TEXELS`]).
    pub fn load(path: &Path, intensity: f32, rotation_deg: f32) -> Result<EnvMap, EnvMapError> {
        // A device or FIFO would be read forever or block; refused before it is opened.
        if let Some(why) = crate::scene::input::refusal(path) {
            return Err(EnvMapError {
                path: path.display().to_string(),
                message: format!("cannot read file: {why}"),
            });
        }
        let ext = path
            .extension()
            .map(|e| e.to_string_lossy().to_ascii_lowercase());
        let (width, height, rgb) = if matches!(ext.as_deref(), Some("hdr" | "pic")) {
            let fail = |message: String| EnvMapError {
                path: path.display().to_string(),
                message,
            };
            let bytes = std::fs::read(path).map_err(|e| fail(format!("cannot read file: {e}")))?;
            let image = hdr::decode_hdr(&bytes).map_err(fail)?;
            (image.width, image.height, image.rgb)
        } else {
            let image = read_exr(path).map_err(|e| EnvMapError {
                path: e.path,
                message: e.message,
            })?;
            (image.width, image.height, image.rgb)
        };
        let texels = rgb.into_iter().map(Vec3::from_array).collect();
        Ok(Self::from_texels(
            width,
            height,
            texels,
            intensity,
            rotation_deg,
        ))
    }

    /// Builds a map from raw row-major texels (row 0 at the top), with the
    /// same sanitising as [`EnvMap::load`].
    ///
    /// If `texels.len() != width * height` (or the product overflows), the
    /// result is an empty black map with `width() == height() == 0`, for
    /// which every lookup returns zero and `sample` returns `None`.
    pub fn from_texels(
        width: usize,
        height: usize,
        texels: Vec<Vec3>,
        intensity: f32,
        rotation_deg: f32,
    ) -> EnvMap {
        let (width, height, mut texels) = match width.checked_mul(height) {
            Some(n) if n == texels.len() && n > 0 => (width, height, texels),
            _ => (0, 0, Vec::new()),
        };
        let intensity = if intensity.is_finite() && intensity > 0.0 {
            intensity
        } else {
            0.0
        };
        let rotation = if rotation_deg.is_finite() {
            rotation_deg.to_radians()
        } else {
            0.0
        };
        let turns = f64::from(rotation) / (2.0 * PI);
        let rot_u = (turns - turns.floor()).clamp(0.0, ONE_BELOW);

        let mut non_finite = 0;
        for t in &mut texels {
            *t = if t.is_finite() {
                (t.max(Vec3::ZERO) * intensity).min(Vec3::splat(MAX_TEXEL_VALUE))
            } else {
                non_finite += 1;
                Vec3::ZERO
            };
        }

        let mut map = EnvMap {
            width,
            height,
            texels,
            rotation,
            rot_u,
            marginal_cdf: Vec::new(),
            conditional_cdf: Vec::new(),
            inv_total_power: 0.0,
            average: Vec3::ZERO,
            non_finite,
            to_local: None,
            mitsuba_rows: false,
        };
        map.flush_tiny_texels();
        map.build_distribution();
        map
    }

    /// The map in Mitsuba 3's `envmap` convention (`src/emitters/envmap.cpp`): a
    /// direction `d` of the map's local frame (`to_world` maps it to world
    /// space; +Y up) has `u = atan2(d.x, -d.z) / (2 pi)` (wrapped; texel
    /// centres at `(i + 0.5) / W`, as here) and `v = acos(d.y) / pi`, and the
    /// bilinear lookup puts row `j` at `v = j / (H - 1)`. So `-Z` (local) is
    /// the left edge of the image, `+X` a quarter across. `to_world` must be a
    /// rotation (orthonormal columns within 1e-3, a reflection allowed); the
    /// error says why not. Only the bilinear lookup takes Mitsuba's rows; the
    /// sampled (nearest-texel) function keeps this map's texel layout, which
    /// differs by under half a texel in `v`.
    pub fn with_mitsuba_to_world(mut self, to_world: glam::Mat3) -> Result<EnvMap, String> {
        let cols = [to_world.x_axis, to_world.y_axis, to_world.z_axis];
        for (i, a) in cols.iter().enumerate() {
            if !a.is_finite() || (a.length() - 1.0).abs() > 1e-3 {
                return Err(format!(
                    "envmap to_world is not a rotation (axis {i} has length {})",
                    a.length()
                ));
            }
            for b in &cols[i + 1..] {
                if a.dot(*b).abs() > 1e-3 {
                    return Err("envmap to_world is not a rotation (its axes are not \
                                orthogonal)"
                        .into());
                }
            }
        }
        // Mitsuba's u is this map's u - 1/2: turn the local frame half a turn
        // about +Y (x, z -> -x, -z) after taking world directions to it.
        let flip = glam::Mat3::from_diagonal(Vec3::new(-1.0, 1.0, -1.0));
        self.to_local = Some(flip * to_world.transpose());
        self.mitsuba_rows = true;
        Ok(self)
    }

    /// Map-space `(u, v)` of a world direction, `u` in `[0, 1]` (1 only by
    /// rounding; callers wrap), `v` in `[0, 1]`. `None` for an empty map or
    /// a zero or non-finite direction.
    fn map_uv(&self, dir: Vec3) -> Option<(f64, f64)> {
        if self.width == 0 || self.height == 0 || !dir.is_finite() {
            return None;
        }
        let dir = match &self.to_local {
            Some(m) => *m * dir,
            None => dir,
        };
        let scale = dir.abs().max_element();
        if scale <= 0.0 {
            return None;
        }
        // Division (not multiplication by the reciprocal) keeps denormal
        // directions finite.
        let x = f64::from(dir.x / scale);
        let y = f64::from(dir.y / scale);
        let z = f64::from(dir.z / scale);
        let u = 0.5 + x.atan2(-z) / (2.0 * PI) + self.rot_u;
        let u = u - u.floor();
        // Components are in [-1, 1], so the f64 squares neither overflow
        // nor underflow to a wrong angle.
        let v = (x * x + z * z).sqrt().atan2(y) / PI;
        Some((u, v.clamp(0.0, 1.0)))
    }

    /// Texel `(column, row)` containing a world direction.
    fn texel_of(&self, dir: Vec3) -> Option<(usize, usize)> {
        let (u, v) = self.map_uv(dir)?;
        let i = ((u * self.width as f64) as usize) % self.width;
        let j = ((v * self.height as f64) as usize).min(self.height - 1);
        Some((i, j))
    }

    /// World direction of the point at fractional position `(tu, tv)`
    /// (each in `[0, 1]`, uniform in solid angle) inside texel `(i, j)`.
    fn texel_direction(&self, i: usize, j: usize, tu: f64, tv: f64) -> Vec3 {
        let (w, h) = (self.width as f64, self.height as f64);
        let u_world = (i as f64 + tu) / w - self.rot_u;
        let phi = 2.0 * PI * (u_world - 0.5);
        let z0 = (j as f64 * PI / h).cos();
        let z1 = ((j as f64 + 1.0) * PI / h).cos();
        let y = z0 + (z1 - z0) * tv;
        let s = (1.0 - y * y).max(0.0).sqrt();
        let local = Vec3::new((s * phi.sin()) as f32, y as f32, (-s * phi.cos()) as f32);
        match &self.to_local {
            Some(m) => m.transpose() * local,
            None => local,
        }
    }

    /// Radiance arriving from direction `dir` (need not be normalised; zero
    /// or non-finite `dir` gives `Vec3::ZERO`), bilinearly filtered between
    /// texel centres, wrapping horizontally and clamping at the poles.
    pub fn radiance(&self, dir: Vec3) -> Vec3 {
        let Some((u, v)) = self.map_uv(dir) else {
            return Vec3::ZERO;
        };
        let (w, h) = (self.width, self.height);
        let x = u * w as f64 - 0.5;
        let x0 = x.floor();
        let fx = (x - x0) as f32;
        // x0 is in [-1, w - 1]; rem_euclid wraps -1 to the last column.
        let i0 = ((x0 as i64).rem_euclid(w as i64)) as usize;
        let i1 = (i0 + 1) % w;
        let y = if self.mitsuba_rows {
            v * (h - 1) as f64
        } else {
            v * h as f64 - 0.5
        }
        .clamp(0.0, (h - 1) as f64);
        let y0 = y.floor();
        let fy = (y - y0) as f32;
        let j0 = (y0 as usize).min(h - 1);
        let j1 = (j0 + 1).min(h - 1);
        let t = |i: usize, j: usize| self.texels[j * w + i];
        let top = t(i0, j0) * (1.0 - fx) + t(i1, j0) * fx;
        let bottom = t(i0, j1) * (1.0 - fx) + t(i1, j1) * fx;
        top * (1.0 - fy) + bottom * fy
    }

    /// Radiance of the texel containing `dir` (nearest texel, same mapping
    /// as [`EnvMap::radiance`]); this is the piecewise-constant function that
    /// [`EnvMap::sample`] and [`EnvMap::pdf`] are consistent with. Zero or
    /// non-finite `dir` gives `Vec3::ZERO`.
    pub fn radiance_nearest(&self, dir: Vec3) -> Vec3 {
        match self.texel_of(dir) {
            Some((i, j)) => self.texels[j * self.width + i],
            None => Vec3::ZERO,
        }
    }

    /// Mean radiance over the sphere, solid-angle weighted (the integral of
    /// [`EnvMap::radiance_nearest`] over the sphere divided by `4 pi`).
    pub fn average(&self) -> Vec3 {
        self.average
    }

    /// Width of the map in texels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height of the map in texels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Number of input texels that had a non-finite component and were set
    /// to zero.
    pub fn non_finite_texels(&self) -> usize {
        self.non_finite
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_rng::Rng;
    use std::path::PathBuf;
    use std::time::Instant;

    pub(super) const MAP_NAMES: [&str; 5] = ["studio", "city", "sunset", "forest", "interior"];

    /// Uniform direction on the sphere from two numbers in `[0, 1)`.
    pub(super) fn uniform_sphere(a: f64, b: f64) -> Vec3 {
        let z = 1.0 - 2.0 * a;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = 2.0 * PI * b;
        Vec3::new((r * phi.cos()) as f32, z as f32, (r * phi.sin()) as f32)
    }

    /// Jittered-stratified uniform sphere directions (`nz * nphi` of them).
    pub(super) fn stratified_sphere(
        nz: usize,
        nphi: usize,
        rng: &mut Rng,
    ) -> impl Iterator<Item = Vec3> + '_ {
        (0..nz * nphi).map(move |k| {
            let a = ((k / nphi) as f64 + f64::from(rng.f32())) / nz as f64;
            let b = ((k % nphi) as f64 + f64::from(rng.f32())) / nphi as f64;
            uniform_sphere(a, b)
        })
    }

    /// Direction of map coordinates `(u, v)` straight from the documented
    /// formula, independent of the implementation.
    pub(super) fn documented_dir(u: f64, v: f64) -> Vec3 {
        let phi = 2.0 * PI * (u - 0.5);
        let theta = PI * v;
        Vec3::new(
            (theta.sin() * phi.sin()) as f32,
            theta.cos() as f32,
            (-theta.sin() * phi.cos()) as f32,
        )
    }

    pub(super) fn random_map(w: usize, h: usize, seed: u64) -> EnvMap {
        let mut rng = Rng::new(seed);
        let texels = (0..w * h)
            .map(|_| {
                let s = rng.f32().powi(4) * 10.0;
                Vec3::new(s * rng.f32(), s * rng.f32(), s * rng.f32())
            })
            .collect();
        EnvMap::from_texels(w, h, texels, 1.0, 0.0)
    }

    pub(super) fn single_texel_map(
        w: usize,
        h: usize,
        i: usize,
        j: usize,
        rotation_deg: f32,
    ) -> EnvMap {
        let mut texels = vec![Vec3::ZERO; w * h];
        texels[j * w + i] = Vec3::new(100.0, 50.0, 25.0);
        EnvMap::from_texels(w, h, texels, 1.0, rotation_deg)
    }

    /// The project's committed environment maps (`assets/envmaps`).
    pub(super) fn asset_dir() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/envmaps")
    }

    pub(super) fn load_map(name: &str) -> EnvMap {
        let path = asset_dir().join(format!("{name}.exr"));
        match EnvMap::load(&path, 1.0, 0.0) {
            Ok(map) => map,
            Err(e) => panic!("loading a real map failed: {e}"),
        }
    }

    pub(super) fn temp_path(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("tessera_envmap_{}_{tag}.exr", std::process::id()))
    }

    pub(super) fn write_exr(
        path: &Path,
        channels: Vec<exr::prelude::AnyChannel<exr::prelude::FlatSamples>>,
        size: (usize, usize),
    ) {
        use exr::prelude::*;
        let layer = Layer::new(
            size,
            LayerAttributes::default(),
            Encoding::FAST_LOSSLESS,
            AnyChannels::sort(SmallVec::from_vec(channels)),
        );
        Image::from_layer(layer)
            .write()
            .to_file(path)
            .expect("writing a test EXR");
    }

    pub(super) fn max_component(map: &EnvMap) -> f32 {
        map.texels
            .iter()
            .map(|t| t.max_element())
            .fold(0.0, f32::max)
    }

    #[test]
    fn row0_centre_texel_points_up() {
        let map = random_map(64, 32, 1);
        let d = map.texel_direction(32, 0, 0.5, 0.5);
        // Within the first row, i.e. within pi / 32 of +Y.
        assert!(
            d.y > (PI / 32.0).cos() as f32,
            "row 0 centre should be near +Y, got {d}"
        );
        assert_eq!(map.texel_of(Vec3::Y).map(|t| t.1), Some(0));
        assert_eq!(map.texel_of(-Vec3::Y).map(|t| t.1), Some(31));
        // The image centre looks along -Z, u = 0.75 along +X.
        assert!(documented_dir(0.5, 0.5).abs_diff_eq(-Vec3::Z, 1e-6));
        assert!(documented_dir(0.75, 0.5).abs_diff_eq(Vec3::X, 1e-6));
    }

    #[test]
    fn single_bright_texel_is_found_in_its_direction() {
        let (w, h) = (64, 32);
        for &(i, j) in &[(16, 16), (0, 5), (63, 30), (40, 0), (7, 31)] {
            let map = single_texel_map(w, h, i, j, 0.0);
            let d = documented_dir((i as f64 + 0.5) / w as f64, (j as f64 + 0.5) / h as f64);
            assert_eq!(map.texel_of(d), Some((i, j)));
            assert_eq!(map.radiance_nearest(d), Vec3::new(100.0, 50.0, 25.0));
            // Bilinear at a texel centre is the texel value.
            assert!(map
                .radiance(d)
                .abs_diff_eq(Vec3::new(100.0, 50.0, 25.0), 1e-2));
            // Not normalised input works the same.
            assert_eq!(map.radiance_nearest(d * 123.0), map.radiance_nearest(d));
            assert_eq!(map.radiance_nearest(-d), Vec3::ZERO);
        }
    }

    #[test]
    fn rotation_turns_counter_clockwise_seen_from_above() {
        // Odd sizes put +X and -Z inside texels (not on boundaries).
        let (w, h) = (63, 31);
        let unrotated = EnvMap::from_texels(w, h, vec![Vec3::ZERO; w * h], 1.0, 0.0);
        let Some((i, j)) = unrotated.texel_of(Vec3::X) else {
            panic!("+X must map to a texel");
        };
        let bright = Vec3::new(100.0, 50.0, 25.0);
        let map0 = single_texel_map(w, h, i, j, 0.0);
        assert_eq!(map0.radiance_nearest(Vec3::X), bright);
        assert_eq!(map0.radiance_nearest(-Vec3::Z), Vec3::ZERO);

        // +90 degrees: counter-clockwise from above moves +X to -Z.
        let map90 = single_texel_map(w, h, i, j, 90.0);
        assert_eq!(map90.radiance_nearest(-Vec3::Z), bright);
        assert_eq!(map90.radiance_nearest(Vec3::X), Vec3::ZERO);
        assert!(map90.radiance(-Vec3::Z).max_element() > 10.0);
        // Same as glam's right-handed rotation about +Y.
        let rotated = glam::Quat::from_rotation_y(std::f32::consts::FRAC_PI_2) * Vec3::X;
        assert!(rotated.abs_diff_eq(-Vec3::Z, 1e-6));
        // And for an arbitrary direction and angle.
        let d = Vec3::new(0.3, 0.4, 0.8).normalize();
        let k = map0.texel_of(d).unwrap_or_default();
        let map37 = single_texel_map(w, h, k.0, k.1, 37.0);
        let q = glam::Quat::from_rotation_y(37f32.to_radians());
        assert_eq!(map37.radiance_nearest(q * d), bright);
        // -90 degrees moves +X to +Z (across the seam).
        let map_neg = single_texel_map(w, h, i, j, -90.0);
        assert_eq!(map_neg.radiance_nearest(Vec3::Z), bright);
        // Rotation is periodic.
        let map450 = single_texel_map(w, h, i, j, 450.0);
        assert_eq!(map450.radiance_nearest(-Vec3::Z), bright);
    }

    #[test]
    fn constant_map_has_exact_average_and_uniform_pdf() {
        let map = EnvMap::from_texels(37, 19, vec![Vec3::splat(2.5); 37 * 19], 2.0, 10.0);
        assert!(
            map.average().abs_diff_eq(Vec3::splat(5.0), 1e-5),
            "{}",
            map.average()
        );
        let uniform = (1.0 / (4.0 * PI)) as f32;
        for d in [Vec3::Y, -Vec3::Y, Vec3::X, Vec3::new(0.1, -0.7, 0.2)] {
            assert!((map.pdf(d) - uniform).abs() < 1e-6 * uniform.max(1.0));
        }
    }

    #[test]
    fn bilinear_is_continuous_across_the_seam() {
        let (w, h) = (16, 8);
        let texels = (0..w * h).map(|k| Vec3::splat((k % w) as f32)).collect();
        let map = EnvMap::from_texels(w, h, texels, 1.0, 0.0);
        let left = map.radiance(Vec3::new(-1e-4, 0.0, 1.0));
        let right = map.radiance(Vec3::new(1e-4, 0.0, 1.0));
        let at = map.radiance(Vec3::Z);
        // At the seam the filter blends column w-1 (value 15) and column 0.
        assert!(
            (left - right).abs().max_element() < 0.05,
            "{left} vs {right}"
        );
        assert!((at.x - 7.5).abs() < 1e-3, "{at}");
    }

    #[test]
    fn loads_all_real_maps() {
        for name in MAP_NAMES {
            let start = Instant::now();
            let map = load_map(name);
            let elapsed = start.elapsed();
            assert_eq!((map.width(), map.height()), (1024, 512), "{name}");
            assert!(
                map.texels
                    .iter()
                    .all(|t| t.is_finite() && t.min_element() >= 0.0),
                "{name}"
            );
            let avg = map.average();
            assert!(
                avg.is_finite() && avg.min_element() > 0.0,
                "{name}: average {avg}"
            );
            let max = max_component(&map);
            eprintln!(
                "{name}: loaded in {elapsed:?}, average {avg}, max {max}, non-finite {}",
                map.non_finite_texels()
            );
            match name {
                // Suns, clamped to 32000 before DWAB compression.
                "city" | "interior" => assert!(max > 10_000.0, "{name}: max {max}"),
                // The unclamped sunset sun peaks at 6520 (R).
                "sunset" => assert!(max > 1_000.0, "{name}: max {max}"),
                _ => {}
            }
            assert!(map.sample([0.3, 0.7]).is_some());
        }
    }

    #[test]
    fn intensity_and_rotation_apply_to_loaded_maps() {
        let path = asset_dir().join("studio.exr");
        let (Ok(base), Ok(scaled)) = (
            EnvMap::load(&path, 1.0, 0.0),
            EnvMap::load(&path, 2.5, 90.0),
        ) else {
            panic!("loading studio");
        };
        assert!(
            (scaled.average() - base.average() * 2.5)
                .abs()
                .max_element()
                < 1e-4 * base.average().max_element()
        );
        let d = Vec3::new(0.2, 0.5, -0.8);
        let q = glam::Quat::from_rotation_y(std::f32::consts::FRAC_PI_2);
        let (a, b) = (base.radiance(d) * 2.5, scaled.radiance(q * d));
        assert!(
            (a - b).abs().max_element() <= 1e-3 * a.max_element().max(1.0),
            "{a} vs {b}"
        );
    }

    #[test]
    fn y_only_and_mixed_sample_types_load() {
        use exr::prelude::*;
        let path = temp_path("yonly");
        let mut y = vec![0.5f32; 8 * 4];
        y[3] = f32::NAN;
        y[4] = f32::INFINITY;
        y[5] = -2.0;
        write_exr(
            &path,
            vec![AnyChannel::new("Y", FlatSamples::F32(y))],
            (8, 4),
        );
        let Ok(map) = EnvMap::load(&path, 2.0, 0.0) else {
            panic!("Y-only file should load");
        };
        assert_eq!(
            (map.width(), map.height(), map.non_finite_texels()),
            (8, 4, 2)
        );
        assert_eq!(map.texels[0], Vec3::splat(1.0));
        assert_eq!(map.texels[3], Vec3::ZERO);
        assert_eq!(map.texels[5], Vec3::ZERO);

        write_exr(
            &path,
            vec![
                AnyChannel::new("R", FlatSamples::F16(vec![f16::from_f32(1.5); 6 * 3])),
                AnyChannel::new("G", FlatSamples::F32(vec![2.5; 6 * 3])),
                AnyChannel::new("B", FlatSamples::U32(vec![3; 6 * 3])),
                AnyChannel::new("A", FlatSamples::F32(vec![1.0; 6 * 3])),
            ],
            (6, 3),
        );
        let Ok(map) = EnvMap::load(&path, 1.0, 0.0) else {
            panic!("mixed sample types should load");
        };
        assert_eq!((map.width(), map.height()), (6, 3));
        assert_eq!(map.texels[7], Vec3::new(1.5, 2.5, 3.0));
        let _ = std::fs::remove_file(&path);
    }

    /// Read errors come from [`crate::film::exr`] as one line naming the file; a corrupt
    /// file that still decodes gives a sane map.
    #[test]
    fn load_errors_name_the_file_and_corrupt_maps_stay_sane() {
        let path = asset_dir().join("does_not_exist.exr");
        let Err(e) = EnvMap::load(&path, 1.0, 0.0) else {
            panic!("a missing file should fail to load");
        };
        let text = e.to_string();
        assert!(text.contains(&path.display().to_string()), "{text}");
        assert!(
            text.contains("cannot read file") && !text.contains('\n'),
            "{text}"
        );
        let bytes = std::fs::read(asset_dir().join("sunset.exr")).expect("read sunset.exr");
        let mut corrupt = bytes.clone();
        for k in (bytes.len() / 3..bytes.len()).step_by(97) {
            corrupt[k] ^= 0x5a;
        }
        let path = temp_path("corrupt");
        std::fs::write(&path, &corrupt).expect("write temp file");
        if let Ok(map) = EnvMap::load(&path, 1.0, 0.0) {
            // Some corruption is undetectable; then the result must be sane.
            assert!(map.average().is_finite());
        }
        let _ = std::fs::remove_file(&path);
    }

    /// Mitsuba's lat-long convention ([`EnvMap::with_mitsuba_to_world`]) against Mitsuba
    /// 3.9.1: an 8x4 map whose texel (column i, row j) is (i + 1, j + 1, 0.5), seen along
    /// axes and a diagonal, without and with `to_world` = a 90-degree rotation about +X, gives
    /// Mitsuba's red (the column, so u and its direction) and green (the row) within 0.03
    /// (Mitsuba's values are 16x16-pixel means of a 2-degree camera, hence the tolerance).
    /// Made with `scalar_rgb`, `path`, a `perspective` sensor (fov 2) at the origin looking
    /// along each direction (up +Y, or +Z when looking along Y), `envmap` of that map,
    /// 16 spp, `np.array(mi.render(...)).mean((0, 1))`.
    #[test]
    fn the_mitsuba_frame_matches_a_mitsuba_render() {
        let texels = (0..4)
            .flat_map(|j| (0..8).map(move |i| Vec3::new(i as f32 + 1.0, j as f32 + 1.0, 0.5)))
            .collect();
        let map = EnvMap::from_texels(8, 4, texels, 1.0, 0.0);
        let d1 = Vec3::new(1.0, 0.3, 1.0);
        let cases: [(bool, Vec3, Option<f32>, f32); 12] = [
            (false, Vec3::X, Some(2.5), 2.5),
            (false, -Vec3::X, Some(6.5), 2.5),
            (false, Vec3::Z, Some(4.5), 2.5),
            (false, Vec3::Y, None, 1.0128),
            (false, -Vec3::Y, None, 3.9872),
            (false, d1, Some(3.5), 2.3004),
            (true, Vec3::X, Some(2.5), 2.5),
            (true, -Vec3::X, Some(6.5), 2.5),
            (true, Vec3::Z, None, 1.0128),
            (true, -Vec3::Z, None, 3.9872),
            (true, Vec3::Y, Some(4.5), 2.5),
            (true, d1, Some(2.1289), 1.7706),
        ];
        let plain = map
            .clone()
            .with_mitsuba_to_world(glam::Mat3::IDENTITY)
            .unwrap();
        let turned = map
            .with_mitsuba_to_world(glam::Mat3::from_rotation_x(std::f32::consts::FRAC_PI_2))
            .unwrap();
        for (rotated, d, red, green) in cases {
            let m = if rotated { &turned } else { &plain };
            let got = m.radiance(d);
            if let Some(red) = red {
                assert!((got.x - red).abs() < 0.03, "{rotated} {d}: red {}", got.x);
            }
            assert!(
                (got.y - green).abs() < 0.03,
                "{rotated} {d}: green {}",
                got.y
            );
        }
        let skew = glam::Mat3::from_cols(Vec3::X, Vec3::new(0.5, 1.0, 0.0), Vec3::Z);
        assert!(plain.with_mitsuba_to_world(skew).is_err());
    }

    /// A map in Mitsuba's frame is still sampled exactly: over 2,000 samples of a random
    /// map under a rotation, each sample's direction maps back to a texel whose nearest
    /// radiance and pdf are what the sample reports (within 1e-6 relative).
    #[test]
    fn a_rotated_mitsuba_map_samples_consistently() {
        let map = random_map(16, 8, 3)
            .with_mitsuba_to_world(glam::Mat3::from_euler(glam::EulerRot::XYZ, 0.3, 1.1, -0.4))
            .unwrap();
        let mut rng = Rng::new(4);
        for _ in 0..2000 {
            let Some((d, l, pdf)) = map.sample(rng.u2()) else {
                continue;
            };
            assert_eq!(map.radiance_nearest(d), l);
            assert!((map.pdf(d) / pdf - 1.0).abs() < 1e-6);
        }
    }

    /// `.hdr` files load through [`EnvMap::load`] with the scale applied: a 2x1 map of
    /// RGBE (128, 128, 128, 129) = 1.00390625 scaled by 3 has that times 3 as its average
    /// (within 1e-5); a corrupt one is an error naming the file.
    #[test]
    fn radiance_hdr_maps_load_with_their_scale() {
        let dir = std::env::temp_dir().join(format!("tessera-hdr-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("sky.hdr");
        let mut bytes = b"#?RADIANCE\nFORMAT=32-bit_rle_rgbe\n\n-Y 1 +X 2\n".to_vec();
        bytes.extend_from_slice(&[128, 128, 128, 129, 128, 128, 128, 129]);
        std::fs::write(&good, &bytes).unwrap();
        let map = EnvMap::load(&good, 3.0, 0.0).unwrap();
        assert!(
            (map.average().x - 3.0 * (128.5f32 / 128.0)).abs() < 1e-5,
            "{:?}",
            map.average()
        );
        let bad = dir.join("bad.hdr");
        std::fs::write(&bad, &bytes[..bytes.len() - 3]).unwrap();
        let e = EnvMap::load(&bad, 1.0, 0.0).unwrap_err().to_string();
        assert!(e.contains("bad.hdr") && e.contains("truncated"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
