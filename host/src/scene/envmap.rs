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
//! counted, see [`EnvMap::non_finite_texels`]), negative components are
//! clamped to 0, values are multiplied by the intensity and capped at
//! `1e30`, and texels whose luminance is below `1e-30` times the mean
//! luminance are flushed to 0 so that every texel with non-zero radiance has
//! a pdf that is representable (non-zero) in `f32`.

use glam::Vec3;
use std::f64::consts::PI;
use std::io::Cursor;
use std::path::Path;

/// Largest texel component value kept after scaling by the intensity.
const MAX_TEXEL_VALUE: f32 = 1e30;
/// Texels darker than this fraction of the mean luminance are flushed to 0.
const FLUSH_RATIO: f64 = 1e-30;
/// Largest image (in texels) that [`EnvMap::load`] accepts (16384 x 16384).
const MAX_LOAD_TEXELS: usize = 1 << 28;
/// Largest `f64` strictly below 1.
const ONE_BELOW: f64 = 1.0 - f64::EPSILON / 2.0;
/// Magic number at the start of every OpenEXR file.
const EXR_MAGIC: [u8; 4] = [0x76, 0x2f, 0x31, 0x01];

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

/// Solid angle of one texel in row `j` of a `width x height` map.
fn texel_solid_angle(j: usize, width: usize, height: usize) -> f64 {
    let h = height as f64;
    let theta_c = (j as f64 + 0.5) * PI / h;
    // cos(theta_j) - cos(theta_{j+1}) = 2 sin(theta_c) sin(pi / (2 h))
    4.0 * PI / width as f64 * theta_c.sin() * (PI / (2.0 * h)).sin()
}

/// Picks the bin of `cdf` (`n + 1` entries, non-decreasing, `cdf[n] = 1`)
/// containing `u` in `[0, 1)`, skipping empty bins, and returns it with the
/// position of `u` inside the bin in `[0, 1]`.
fn sample_cdf(cdf: &[f64], u: f64) -> (usize, f64) {
    let n = cdf.len().saturating_sub(1);
    if n == 0 {
        return (0, 0.5);
    }
    // First index whose value is > u; cdf[0] = 0 <= u so it is >= 1.
    let idx = cdf.partition_point(|&c| c <= u);
    let bin = idx.saturating_sub(1).min(n - 1);
    let lo = cdf[bin];
    let width = cdf[bin + 1] - lo;
    let t = if width > 0.0 { (u - lo) / width } else { 0.5 };
    (bin, t.clamp(0.0, 1.0))
}

/// Turns a random number into an `f64` in `[0, 1)`; non-finite becomes 0.
fn unit_interval(x: f32) -> f64 {
    if x.is_finite() {
        f64::from(x).clamp(0.0, ONE_BELOW)
    } else {
        0.0
    }
}

impl EnvMap {
    /// Loads an OpenEXR environment map.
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
    /// cannot be read, is not an OpenEXR file, is truncated or corrupt, has
    /// no layer with R/G/B (or Y) channels (the message names the missing
    /// channels), has subsampled colour channels, has zero size, or is larger
    /// than 2^28 texels.
    pub fn load(path: &Path, intensity: f32, rotation_deg: f32) -> Result<EnvMap, EnvMapError> {
        let error = |message: String| EnvMapError {
            path: path.display().to_string(),
            message,
        };
        let bytes = std::fs::read(path).map_err(|e| error(format!("cannot read file: {e}")))?;
        // The decoder is not trusted to never panic on hostile input.
        let decoded = std::panic::catch_unwind(|| decode_exr(&bytes))
            .map_err(|_| error("the EXR decoder panicked: corrupt file".to_string()))?;
        let (width, height, texels) = decoded.map_err(error)?;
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
        };
        map.flush_tiny_texels();
        map.build_distribution();
        map
    }

    /// Sum over texels of `luminance * solid_angle`.
    fn total_power(&self) -> f64 {
        if self.width == 0 {
            return 0.0;
        }
        self.texels
            .chunks_exact(self.width)
            .enumerate()
            .map(|(j, row)| {
                let sum: f64 = row.iter().map(|&t| luminance(t)).sum();
                sum * texel_solid_angle(j, self.width, self.height)
            })
            .sum()
    }

    /// Zeroes texels so dim relative to the mean that their pdf would
    /// underflow `f32`.
    fn flush_tiny_texels(&mut self) {
        let mean_luminance = self.total_power() / (4.0 * PI);
        if mean_luminance > 0.0 {
            let threshold = mean_luminance * FLUSH_RATIO;
            for t in &mut self.texels {
                if luminance(*t) < threshold {
                    *t = Vec3::ZERO;
                }
            }
        }
    }

    /// Builds the marginal and conditional CDFs, the normalisation and the
    /// average radiance.
    fn build_distribution(&mut self) {
        let (w, h) = (self.width, self.height);
        if w == 0 || h == 0 {
            return;
        }
        let mut conditional = vec![0.0f64; h * (w + 1)];
        let mut marginal = vec![0.0f64; h + 1];
        let mut sum_rgb = [0.0f64; 3];
        for (j, (row, cdf)) in self
            .texels
            .chunks_exact(w)
            .zip(conditional.chunks_exact_mut(w + 1))
            .enumerate()
        {
            let mut acc = 0.0f64;
            let mut row_rgb = [0.0f64; 3];
            for (i, &t) in row.iter().enumerate() {
                acc += luminance(t);
                cdf[i + 1] = acc;
                row_rgb[0] += f64::from(t.x);
                row_rgb[1] += f64::from(t.y);
                row_rgb[2] += f64::from(t.z);
            }
            if acc > 0.0 {
                for c in cdf.iter_mut() {
                    *c /= acc;
                }
                cdf[w] = 1.0;
            }
            let d_omega = texel_solid_angle(j, w, h);
            marginal[j + 1] = marginal[j] + acc * d_omega;
            for (s, r) in sum_rgb.iter_mut().zip(row_rgb) {
                *s += r * d_omega;
            }
        }
        let total = marginal[h];
        if total > 0.0 && total.is_finite() {
            for m in marginal.iter_mut() {
                *m /= total;
            }
            marginal[h] = 1.0;
            self.inv_total_power = 1.0 / total;
        } else {
            marginal.iter_mut().for_each(|m| *m = 0.0);
            self.inv_total_power = 0.0;
        }
        let inv_sphere = 1.0 / (4.0 * PI);
        self.average = Vec3::new(
            (sum_rgb[0] * inv_sphere) as f32,
            (sum_rgb[1] * inv_sphere) as f32,
            (sum_rgb[2] * inv_sphere) as f32,
        );
        self.marginal_cdf = marginal;
        self.conditional_cdf = conditional;
    }

    /// Map-space `(u, v)` of a world direction, `u` in `[0, 1]` (1 only by
    /// rounding; callers wrap), `v` in `[0, 1]`. `None` for an empty map or
    /// a zero or non-finite direction.
    fn map_uv(&self, dir: Vec3) -> Option<(f64, f64)> {
        if self.width == 0 || self.height == 0 || !dir.is_finite() {
            return None;
        }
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
        Vec3::new((s * phi.sin()) as f32, y as f32, (-s * phi.cos()) as f32)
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
        let y = (v * h as f64 - 0.5).clamp(0.0, (h - 1) as f64);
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

    /// Importance-samples a direction with solid-angle density proportional
    /// to the luminance of the texel it falls in (texels are chosen in
    /// proportion to `luminance * sin(theta)`, then a point uniform in solid
    /// angle inside the texel).
    ///
    /// Returns `(unit direction, radiance_nearest(direction),
    /// pdf(direction))`. The returned pdf is always positive and finite, so
    /// `radiance / pdf` is an unbiased estimate of the integral of
    /// [`EnvMap::radiance_nearest`] over the sphere (see the module
    /// documentation). Components of `u` outside `[0, 1)` are clamped and
    /// non-finite ones treated as 0. Returns `None` if the map is black.
    pub fn sample(&self, u: [f32; 2]) -> Option<(Vec3, Vec3, f32)> {
        if self.inv_total_power <= 0.0 {
            return None;
        }
        let (w, h) = (self.width, self.height);
        let (j, tv) = sample_cdf(&self.marginal_cdf, unit_interval(u[0]));
        let j = j.min(h - 1);
        let row = self.conditional_cdf.get(j * (w + 1)..(j + 1) * (w + 1))?;
        let (i, tu) = sample_cdf(row, unit_interval(u[1]));
        let i = i.min(w - 1);

        let mut dir = self.texel_direction(i, j, tu, tv).normalize_or_zero();
        let mut texel = self.texel_of(dir);
        if texel != Some((i, j)) {
            // Rounding put the point on a texel boundary (or on a pole,
            // where the column is undefined): use the texel centre instead.
            dir = self.texel_direction(i, j, 0.5, 0.5).normalize_or_zero();
            texel = self.texel_of(dir);
        }
        // Radiance and pdf come from the texel that `dir` maps back to, so
        // they equal `radiance_nearest(dir)` and `pdf(dir)` exactly.
        let (i, j) = texel?;
        let radiance = self.texels[j * w + i];
        let pdf = (luminance(radiance) * self.inv_total_power) as f32;
        (pdf > 0.0 && pdf.is_finite()).then_some((dir, radiance, pdf))
    }

    /// Solid-angle pdf of [`EnvMap::sample`] producing `dir` (need not be
    /// normalised). Zero for zero or non-finite directions, for black texels
    /// and for a black map.
    pub fn pdf(&self, dir: Vec3) -> f32 {
        match self.texel_of(dir) {
            Some((i, j)) => {
                (luminance(self.texels[j * self.width + i]) * self.inv_total_power) as f32
            }
            None => 0.0,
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

/// Decodes an in-memory EXR file into `(width, height, rgb texels)`.
fn decode_exr(bytes: &[u8]) -> Result<(usize, usize, Vec<Vec3>), String> {
    use exr::prelude::*;

    if bytes.len() < EXR_MAGIC.len() || bytes[..EXR_MAGIC.len()] != EXR_MAGIC {
        return Err("not an OpenEXR file (bad magic number)".to_string());
    }
    let describe = |e: exr::error::Error| match e {
        // The exr crate reports every unexpected end of file this way.
        exr::error::Error::Invalid(m) if m == "reference to missing bytes" => {
            "truncated or corrupt EXR file: data ends before a referenced block".to_string()
        }
        exr::error::Error::Invalid(m) => format!("corrupt EXR file: {m}"),
        exr::error::Error::NotSupported(m) => format!("unsupported EXR file: {m}"),
        exr::error::Error::Io(io) => format!("I/O error while decoding EXR: {io}"),
        exr::error::Error::Aborted => "EXR decoding was aborted".to_string(),
    };
    let meta = MetaData::read_from_buffered(Cursor::new(bytes), false).map_err(describe)?;
    for header in meta.headers.iter() {
        let size = header.layer_size;
        if size
            .0
            .checked_mul(size.1)
            .is_none_or(|n| n > MAX_LOAD_TEXELS)
        {
            return Err(format!(
                "image too large ({}x{}; at most {MAX_LOAD_TEXELS} texels)",
                size.0, size.1
            ));
        }
    }

    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .all_layers()
        .all_attributes()
        // Sequential: a panic inside the decoder's thread pool would abort.
        .non_parallel()
        .from_buffered(Cursor::new(bytes))
        .map_err(describe)?;

    let find = |layer: &Layer<AnyChannels<FlatSamples>>, name: &str| {
        layer.channel_data.list.iter().position(|c| c.name.eq(name))
    };
    let mut chosen = None;
    for layer in image.layer_data.iter() {
        if let (Some(r), Some(g), Some(b)) = (find(layer, "R"), find(layer, "G"), find(layer, "B"))
        {
            chosen = Some((layer, [r, g, b]));
            break;
        }
    }
    if chosen.is_none() {
        chosen = image
            .layer_data
            .iter()
            .find_map(|layer| find(layer, "Y").map(|y| (layer, [y, y, y])));
    }
    let Some((layer, indices)) = chosen else {
        let Some(first) = image.layer_data.first() else {
            return Err("the file contains no layers".to_string());
        };
        let missing: Vec<&str> = ["R", "G", "B"]
            .into_iter()
            .filter(|n| find(first, n).is_none())
            .collect();
        let present: Vec<String> = first
            .channel_data
            .list
            .iter()
            .map(|c| c.name.to_string())
            .collect();
        return Err(format!(
            "no layer has R, G and B (or Y) channels: missing channel {} (channels present: {})",
            missing.join(", "),
            if present.is_empty() {
                "none".to_string()
            } else {
                present.join(", ")
            }
        ));
    };

    let (width, height) = (layer.size.0, layer.size.1);
    let count = width
        .checked_mul(height)
        .ok_or_else(|| format!("image too large ({width}x{height})"))?;
    if count == 0 {
        return Err(format!("image has zero size ({width}x{height})"));
    }
    let channels = &layer.channel_data.list;
    let mut planes = Vec::with_capacity(3);
    for &index in &indices {
        let channel = channels
            .get(index)
            .ok_or_else(|| "internal error: channel index out of range".to_string())?;
        if channel.sample_data.len() != count {
            return Err(format!(
                "channel {} has {} samples for a {width}x{height} image (subsampled channels are not supported)",
                channel.name,
                channel.sample_data.len()
            ));
        }
        planes.push(&channel.sample_data);
    }
    let [r, g, b] = planes.as_slice() else {
        return Err("internal error: expected three channel planes".to_string());
    };
    let texels = r
        .values_as_f32()
        .zip(g.values_as_f32())
        .zip(b.values_as_f32())
        .map(|((r, g), b)| Vec3::new(r, g, b))
        .collect();
    Ok((width, height, texels))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;
    use std::time::Instant;

    const MAP_NAMES: [&str; 5] = ["studio", "city", "sunset", "forest", "interior"];

    /// Small deterministic PRNG (splitmix64) so the tests need no extra crate.
    struct Rng(u64);

    impl Rng {
        fn next_u64(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }

        /// Uniform in `[0, 1)`.
        fn next_f32(&mut self) -> f32 {
            (self.next_u64() >> 40) as f32 / (1u64 << 24) as f32
        }
    }

    /// Uniform direction on the sphere from two numbers in `[0, 1)`.
    fn uniform_sphere(a: f64, b: f64) -> Vec3 {
        let z = 1.0 - 2.0 * a;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let phi = 2.0 * PI * b;
        Vec3::new((r * phi.cos()) as f32, z as f32, (r * phi.sin()) as f32)
    }

    /// Jittered-stratified uniform sphere directions (`nz * nphi` of them).
    fn stratified_sphere(nz: usize, nphi: usize, rng: &mut Rng) -> impl Iterator<Item = Vec3> + '_ {
        (0..nz * nphi).map(move |k| {
            let a = ((k / nphi) as f64 + f64::from(rng.next_f32())) / nz as f64;
            let b = ((k % nphi) as f64 + f64::from(rng.next_f32())) / nphi as f64;
            uniform_sphere(a, b)
        })
    }

    /// Direction of map coordinates `(u, v)` straight from the documented
    /// formula, independent of the implementation.
    fn documented_dir(u: f64, v: f64) -> Vec3 {
        let phi = 2.0 * PI * (u - 0.5);
        let theta = PI * v;
        Vec3::new(
            (theta.sin() * phi.sin()) as f32,
            theta.cos() as f32,
            (-theta.sin() * phi.cos()) as f32,
        )
    }

    fn random_map(w: usize, h: usize, seed: u64) -> EnvMap {
        let mut rng = Rng(seed);
        let texels = (0..w * h)
            .map(|_| {
                let s = rng.next_f32().powi(4) * 10.0;
                Vec3::new(s * rng.next_f32(), s * rng.next_f32(), s * rng.next_f32())
            })
            .collect();
        EnvMap::from_texels(w, h, texels, 1.0, 0.0)
    }

    fn single_texel_map(w: usize, h: usize, i: usize, j: usize, rotation_deg: f32) -> EnvMap {
        let mut texels = vec![Vec3::ZERO; w * h];
        texels[j * w + i] = Vec3::new(100.0, 50.0, 25.0);
        EnvMap::from_texels(w, h, texels, 1.0, rotation_deg)
    }

    /// The project's committed environment maps (`assets/envmaps`).
    fn asset_dir() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/envmaps")
    }

    fn load_map(name: &str) -> EnvMap {
        let path = asset_dir().join(format!("{name}.exr"));
        match EnvMap::load(&path, 1.0, 0.0) {
            Ok(map) => map,
            Err(e) => panic!("loading a real map failed: {e}"),
        }
    }

    fn temp_path(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("tessera_envmap_{}_{tag}.exr", std::process::id()))
    }

    fn write_exr(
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

    fn max_component(map: &EnvMap) -> f32 {
        map.texels
            .iter()
            .map(|t| t.max_element())
            .fold(0.0, f32::max)
    }

    // 1. Mapping ---------------------------------------------------------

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

    // 2. pdf normalisation -------------------------------------------------

    fn pdf_integral(map: &EnvMap, seed: u64) -> f64 {
        let mut rng = Rng(seed);
        let (nz, nphi) = (400, 500); // 200k stratified uniform directions
        let sum: f64 = stratified_sphere(nz, nphi, &mut rng)
            .map(|d| f64::from(map.pdf(d)))
            .sum();
        4.0 * PI * sum / (nz * nphi) as f64
    }

    #[test]
    fn pdf_integrates_to_one_random_map() {
        let map = random_map(128, 64, 7);
        let integral = pdf_integral(&map, 11);
        eprintln!("random map: integral of pdf {integral:.5}");
        assert!((integral - 1.0).abs() < 0.02, "integral {integral}");
    }

    #[test]
    fn pdf_integrates_to_one_studio() {
        let map = load_map("studio");
        let integral = pdf_integral(&map, 12);
        eprintln!("studio: integral of pdf {integral:.5}");
        assert!((integral - 1.0).abs() < 0.02, "integral {integral}");
    }

    // 3. sample / pdf consistency and unbiasedness -------------------------

    struct Estimate {
        mean: [f64; 3],
        variance: f64,
    }

    /// Mean per channel and variance of the channel sum of `values`.
    fn estimate(values: impl Iterator<Item = Vec3>) -> Estimate {
        let (mut n, mut sum, mut s1, mut s2) = (0.0f64, [0.0f64; 3], 0.0f64, 0.0f64);
        for v in values {
            n += 1.0;
            sum[0] += f64::from(v.x);
            sum[1] += f64::from(v.y);
            sum[2] += f64::from(v.z);
            let t = f64::from(v.x) + f64::from(v.y) + f64::from(v.z);
            s1 += t;
            s2 += t * t;
        }
        let mean = sum.map(|s| s / n);
        Estimate {
            mean,
            variance: s2 / n - (s1 / n) * (s1 / n),
        }
    }

    /// Checks every sample against `pdf`/`radiance_nearest` and returns the
    /// importance-sampled estimate of the sphere integral.
    fn importance_estimate(map: &EnvMap, n: usize, seed: u64) -> Estimate {
        let mut rng = Rng(seed);
        let mut values = Vec::with_capacity(n);
        for _ in 0..n {
            let u = [rng.next_f32(), rng.next_f32()];
            let Some((d, l, p)) = map.sample(u) else {
                panic!("a non-black map must produce samples");
            };
            assert!(p > 0.0 && p.is_finite(), "pdf {p} for u {u:?}");
            assert!((d.length() - 1.0).abs() < 1e-5);
            let q = map.pdf(d);
            assert!((q - p).abs() <= 1e-3 * p, "pdf mismatch {q} vs {p}");
            assert_eq!(map.radiance_nearest(d), l);
            assert!(l.is_finite() && l.min_element() >= 0.0);
            values.push(l / p);
        }
        estimate(values.into_iter())
    }

    fn assert_close(a: [f64; 3], b: [f64; 3], tolerance: f64, what: &str) {
        eprintln!("{what}: {a:.4?} vs {b:.4?}");
        for c in 0..3 {
            let rel = (a[c] - b[c]).abs() / b[c].abs().max(1e-12);
            assert!(
                rel < tolerance,
                "{what}: channel {c}: {} vs {} (rel {rel})",
                a[c],
                b[c]
            );
        }
    }

    #[test]
    fn sample_matches_pdf_random_map() {
        let map = random_map(96, 48, 3);
        let is = importance_estimate(&map, 100_000, 5);
        let exact = map.average() * (4.0 * PI) as f32;
        let exact = [exact.x, exact.y, exact.z].map(f64::from);
        assert_close(is.mean, exact, 0.02, "importance vs exact");
    }

    /// Integral of `radiance_nearest` over the sphere, estimated with
    /// `n` plain uniform directions; returns the estimate and its variance.
    fn plain_uniform_estimate(map: &EnvMap, n: usize, seed: u64) -> Estimate {
        let mut rng = Rng(seed);
        estimate((0..n).map(|_| {
            let d = uniform_sphere(f64::from(rng.next_f32()), f64::from(rng.next_f32()));
            map.radiance_nearest(d) * (4.0 * PI) as f32
        }))
    }

    fn exact_integral(map: &EnvMap) -> [f64; 3] {
        let e = map.average() * (4.0 * PI) as f32;
        [e.x, e.y, e.z].map(f64::from)
    }

    #[test]
    fn importance_sampling_matches_uniform_on_sunset() {
        let map = load_map("sunset");
        let is = importance_estimate(&map, 100_000, 31);
        // Stratified uniform reference (2M directions).
        let mut rng = Rng(32);
        let uniform_ref = estimate(
            stratified_sphere(1024, 2048, &mut rng)
                .map(|d| map.radiance_nearest(d) * (4.0 * PI) as f32),
        );
        assert_close(
            is.mean,
            uniform_ref.mean,
            0.02,
            "sunset: importance vs uniform",
        );
        assert_close(
            is.mean,
            exact_integral(&map),
            0.01,
            "sunset: importance vs exact",
        );
        let plain = plain_uniform_estimate(&map, 100_000, 33);
        eprintln!(
            "sunset: per-sample variance importance {:.4e}, uniform {:.4e}",
            is.variance, plain.variance
        );
        assert!(is.variance < plain.variance);
    }

    #[test]
    fn importance_sampling_is_unbiased_and_beats_uniform_on_city() {
        // City's sun: 5 texels carry 22% of the power. A uniform estimate is
        // too noisy for a 2% comparison even with millions of stratified
        // directions (seen: +-4% at 2M), so the reference is the exact
        // texel sum; sunset covers the comparison with a uniform estimate.
        let map = load_map("city");
        assert!(max_component(&map) > 10_000.0);
        let is = importance_estimate(&map, 100_000, 21);
        assert_close(
            is.mean,
            exact_integral(&map),
            0.01,
            "city: importance vs exact",
        );
        let plain = plain_uniform_estimate(&map, 100_000, 23);
        eprintln!(
            "city: per-sample variance importance {:.4e}, uniform {:.4e} (ratio {:.3e})",
            is.variance,
            plain.variance,
            plain.variance / is.variance
        );
        assert!(is.variance < plain.variance);
    }

    #[test]
    fn pdf_sums_to_one_over_texels_exactly() {
        for map in [random_map(128, 64, 7), load_map("studio"), load_map("city")] {
            let (w, h) = (map.width(), map.height());
            let mut sum = 0.0f64;
            for j in 0..h {
                let d_omega = texel_solid_angle(j, w, h);
                for i in 0..w {
                    let d = map.texel_direction(i, j, 0.5, 0.5);
                    sum += f64::from(map.pdf(d)) * d_omega;
                }
            }
            assert!((sum - 1.0).abs() < 1e-5, "sum {sum}");
        }
    }

    #[test]
    fn single_texel_map_samples_only_that_texel() {
        for &(i, j) in &[(5, 0), (0, 31), (63, 15), (31, 16)] {
            let map = single_texel_map(64, 32, i, j, 33.0);
            let mut rng = Rng(9);
            for _ in 0..2000 {
                let Some((d, l, p)) = map.sample([rng.next_f32(), rng.next_f32()]) else {
                    panic!("single-texel map must sample");
                };
                assert_eq!(l, Vec3::new(100.0, 50.0, 25.0), "texel ({i},{j}) dir {d}");
                assert!(p > 0.0 && (map.pdf(d) - p).abs() <= 1e-3 * p);
            }
            // E[L / p] is exact: the texel's radiance times its solid angle.
            let Some((_, l, p)) = map.sample([0.5, 0.5]) else {
                panic!("sample");
            };
            let expected = 100.0 * texel_solid_angle(j, 64, 32);
            assert!((f64::from(l.x / p) - expected).abs() < 1e-4 * expected);
        }
    }

    #[test]
    fn huge_dynamic_range_keeps_dim_texels_sampleable() {
        // A 1e20 "sun" next to texels ~1e-3: the dim texels keep a pdf > 0
        // (no f32 underflow) and the estimator stays finite.
        let (w, h) = (32, 16);
        let mut texels = vec![Vec3::splat(1e-3); w * h];
        texels[8 * w + 3] = Vec3::splat(1e20);
        let map = EnvMap::from_texels(w, h, texels, 1.0, 0.0);
        assert!(map.pdf(map.texel_direction(20, 2, 0.5, 0.5)) > 0.0);
        assert!(map.average().is_finite());
        let Some((_, l, p)) = map.sample([0.999, 0.999]) else {
            panic!("sample");
        };
        assert!((l / p).is_finite());
        // Texels below 1e-30 of the mean luminance are flushed to zero.
        let mut texels = vec![Vec3::splat(1e-38); w * h];
        texels[0] = Vec3::splat(1e30);
        let map = EnvMap::from_texels(w, h, texels, 1.0, 0.0);
        assert_eq!(
            map.radiance_nearest(map.texel_direction(20, 2, 0.5, 0.5)),
            Vec3::ZERO
        );
    }

    // 4. Real maps ------------------------------------------------------------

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

    // 5. Errors -----------------------------------------------------------------

    fn expect_error(path: &Path, cause: &str) -> String {
        let result = EnvMap::load(path, 1.0, 0.0);
        let Err(e) = result else {
            panic!("{} should fail to load", path.display());
        };
        let text = e.to_string();
        assert!(text.contains(&path.display().to_string()), "{text}");
        assert!(
            text.to_lowercase().contains(cause),
            "expected '{cause}' in: {text}"
        );
        assert!(!text.contains('\n'), "one line: {text}");
        text
    }

    #[test]
    fn missing_file_is_an_error() {
        let path = asset_dir().join("does_not_exist.exr");
        eprintln!("{}", expect_error(&path, "cannot read file"));
    }

    #[test]
    fn text_file_is_an_error() {
        let path = temp_path("text");
        std::fs::write(&path, "this is not an exr file\n").expect("write temp file");
        eprintln!("{}", expect_error(&path, "not an openexr file"));
        std::fs::write(&path, "").expect("write temp file");
        expect_error(&path, "not an openexr file");
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn truncated_file_is_an_error() {
        let bytes = std::fs::read(asset_dir().join("sunset.exr")).expect("read sunset.exr");
        let path = temp_path("cut");
        for len in [2000, 10, 300, bytes.len() / 2, bytes.len() - 1] {
            std::fs::write(&path, &bytes[..len]).expect("write temp file");
            let text = expect_error(&path, "truncated");
            eprintln!("{len} bytes: {text}");
        }
        // Corrupt (not truncated) data: flip bytes inside the pixel data.
        let mut corrupt = bytes.clone();
        for k in (bytes.len() / 3..bytes.len()).step_by(97) {
            corrupt[k] ^= 0x5a;
        }
        std::fs::write(&path, &corrupt).expect("write temp file");
        if let Ok(map) = EnvMap::load(&path, 1.0, 0.0) {
            // Some corruption is undetectable; then the result must be sane.
            assert!(map.average().is_finite());
        }
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn exr_without_rgb_is_an_error_naming_the_channels() {
        use exr::prelude::*;
        let path = temp_path("zonly");
        write_exr(
            &path,
            vec![AnyChannel::new("Z", FlatSamples::F32(vec![1.0; 8 * 4]))],
            (8, 4),
        );
        let text = expect_error(&path, "missing channel r, g, b");
        assert!(text.contains("Z"), "{text}");
        eprintln!("{text}");
        // R and G but no B names only B.
        write_exr(
            &path,
            vec![
                AnyChannel::new("R", FlatSamples::F32(vec![1.0; 8 * 4])),
                AnyChannel::new("G", FlatSamples::F32(vec![1.0; 8 * 4])),
            ],
            (8, 4),
        );
        expect_error(&path, "missing channel b ");
        let _ = std::fs::remove_file(&path);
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

    // 6. Poles, seam, degenerate directions and inputs ---------------------------

    fn awkward_directions() -> Vec<Vec3> {
        vec![
            Vec3::Y,
            -Vec3::Y,
            Vec3::new(0.0, 1.0, -0.0),
            Vec3::new(-0.0, -1.0, 0.0),
            Vec3::new(1e-30, 1.0, 0.0),
            Vec3::Z,
            Vec3::new(-0.0, 0.0, 1.0),
            Vec3::new(1e-7, 0.0, 1.0),
            Vec3::new(-1e-7, 0.3, 1.0),
            Vec3::new(-f32::MIN_POSITIVE, -0.5, 1.0),
            -Vec3::Z,
            Vec3::X,
            Vec3::ZERO,
            Vec3::new(-0.0, -0.0, -0.0),
            Vec3::NAN,
            Vec3::new(f32::NAN, 1.0, 0.0),
            Vec3::new(0.0, f32::INFINITY, 0.0),
            Vec3::new(f32::NEG_INFINITY, 0.0, 1.0),
            Vec3::new(1e-45, 0.0, 0.0),
            Vec3::new(1e-40, -1e-40, 1e-45),
            Vec3::new(3e38, 3e38, -3e38),
            Vec3::new(f32::MAX, f32::MAX, f32::MAX),
        ]
    }

    fn check_finite(map: &EnvMap, what: &str) {
        for d in awkward_directions() {
            let (r, n, p) = (map.radiance(d), map.radiance_nearest(d), map.pdf(d));
            assert!(
                r.is_finite() && r.min_element() >= 0.0,
                "{what} radiance {d}: {r}"
            );
            assert!(
                n.is_finite() && n.min_element() >= 0.0,
                "{what} nearest {d}: {n}"
            );
            assert!(p.is_finite() && p >= 0.0, "{what} pdf {d}: {p}");
            if !d.is_finite() || d.abs().max_element() == 0.0 {
                assert_eq!((r, n, p), (Vec3::ZERO, Vec3::ZERO, 0.0), "{what} {d}");
            }
            if n.max_element() > 0.0 {
                assert!(p > 0.0, "{what}: radiance {n} with pdf 0 at {d}");
            }
        }
        let awkward_u = [
            [0.0, 0.0],
            [1.0, 1.0],
            [ONE_BELOW as f32, 0.0],
            [1.0 - f32::EPSILON, 1.0 - f32::EPSILON],
            [f32::NAN, 0.5],
            [f32::INFINITY, f32::NEG_INFINITY],
            [-1.0, 2.0],
            [1e-30, 0.999_999_9],
        ];
        for u in awkward_u {
            if let Some((d, l, p)) = map.sample(u) {
                assert!(
                    d.is_finite() && (d.length() - 1.0).abs() < 1e-5,
                    "{what} {u:?}: {d}"
                );
                assert!(l.is_finite() && p.is_finite() && p > 0.0, "{what} {u:?}");
                assert!((map.pdf(d) - p).abs() <= 1e-3 * p, "{what} {u:?}");
            }
        }
    }

    #[test]
    fn poles_seam_and_degenerate_directions_are_finite() {
        check_finite(&random_map(64, 32, 17), "random");
        let mut rotated = random_map(64, 32, 18);
        rotated = EnvMap::from_texels(64, 32, std::mem::take(&mut rotated.texels), 3.0, 123.4);
        check_finite(&rotated, "rotated");
        // Only the pole rows are bright: sampling lands at the poles.
        let mut texels = vec![Vec3::ZERO; 64 * 32];
        texels[..64].iter_mut().for_each(|t| *t = Vec3::ONE);
        texels[31 * 64..]
            .iter_mut()
            .for_each(|t| *t = Vec3::splat(5.0));
        let poles = EnvMap::from_texels(64, 32, texels, 1.0, 0.0);
        check_finite(&poles, "poles");
        let mut rng = Rng(4);
        for _ in 0..5000 {
            let Some((d, l, _)) = poles.sample([rng.next_f32(), rng.next_f32()]) else {
                panic!("pole map must sample");
            };
            assert!(l.max_element() > 0.0 && d.y.abs() > 0.99);
        }
        check_finite(&EnvMap::from_texels(1, 1, vec![Vec3::ONE], 1.0, 0.0), "1x1");
        check_finite(
            &EnvMap::from_texels(1, 2, vec![Vec3::ONE, Vec3::ZERO], 1.0, 45.0),
            "1x2",
        );
        check_finite(&load_map("city"), "city");
    }

    #[test]
    fn black_empty_and_invalid_maps_are_harmless() {
        let black = EnvMap::from_texels(8, 4, vec![Vec3::ZERO; 32], 1.0, 0.0);
        assert!(black.sample([0.5, 0.5]).is_none());
        check_finite(&black, "black");
        let neg = EnvMap::from_texels(8, 4, vec![Vec3::splat(-1.0); 32], 1.0, 0.0);
        assert!(neg.sample([0.5, 0.5]).is_none());
        let mismatched = EnvMap::from_texels(8, 4, vec![Vec3::ONE; 31], 1.0, 0.0);
        assert_eq!((mismatched.width(), mismatched.height()), (0, 0));
        check_finite(&mismatched, "mismatched");
        let empty = EnvMap::from_texels(0, 4, Vec::new(), 1.0, 0.0);
        check_finite(&empty, "empty");
        let overflow = EnvMap::from_texels(usize::MAX, 3, Vec::new(), 1.0, 0.0);
        check_finite(&overflow, "overflow");
        let bad_params = EnvMap::from_texels(8, 4, vec![Vec3::ONE; 32], f32::NAN, f32::INFINITY);
        assert!(bad_params.sample([0.5, 0.5]).is_none());
        check_finite(&bad_params, "nan intensity");
        let mut texels = vec![Vec3::ONE; 32];
        texels[0] = Vec3::new(f32::NAN, 1.0, 1.0);
        texels[1] = Vec3::new(1.0, f32::INFINITY, 1.0);
        let counted = EnvMap::from_texels(8, 4, texels, f32::MAX, 0.0);
        assert_eq!(counted.non_finite_texels(), 2);
        assert!(counted.average().is_finite());
        check_finite(&counted, "max intensity");
    }
}
