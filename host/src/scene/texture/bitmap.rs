//! Provides Mitsuba 3's `bitmap` texture (`src/textures/bitmap.cpp`, drjit's `Texture`): an
//! image file looked up at the surface's uv, and the loader-side [`BitmapCache`] that decodes
//! each file once.
//!
//! Storage: linear `f32` per channel, 1 channel (greyscale) or 3 (RGB; alpha is dropped), so 4
//! or 12 bytes per texel. 8-bit and 16-bit PNG, JPEG and BMP are decoded with the `image` crate
//! and, unless `raw`, from sRGB to linear with the exact sRGB curve; EXR (tessera's reader,
//! `film::exr`) and Radiance HDR (the environment map's reader) are linear already.
//!
//! Lookup (Mitsuba's): `p = to_uv * uv`, no v flip here (Mitsuba flips v in its mesh loaders,
//! as tessera's do); row 0 is the image's top row, at v near 0. Nearest reads the texel
//! `floor(p * (w, h))`; bilinear blends the 4 texels around `p * (w, h) - 0.5` (texel centres
//! at half-integers). Integer texel coordinates are wrapped per axis: repeat (Euclidean
//! modulo), mirror (every other period reflected) or clamp.

use std::collections::HashMap;
use std::fmt;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use glam::{Affine2, Vec2, Vec3};

/// The most texels a bitmap may have (the EXR reader's limit, 2^28: 3 GiB as RGB `f32`).
pub const MAX_TEXELS: usize = crate::film::exr::MAX_TEXELS;

/// Mitsuba's luminance weights (`mitsuba/core/spectrum.h`, linear sRGB primaries).
const LUMINANCE: Vec3 = Vec3::new(0.212671, 0.715160, 0.072169);

/// A decoded image: linear texels, row-major, row 0 at the top.
#[derive(Clone, PartialEq)]
pub struct BitmapImage {
    /// The file it was read from, as shown in messages.
    pub name: String,
    /// Width in texels (at least 1).
    pub width: usize,
    /// Height in texels (at least 1).
    pub height: usize,
    /// 1 (greyscale, broadcast to RGB) or 3 (RGB).
    pub channels: usize,
    /// `width * height * channels` linear values.
    pub texels: Vec<f32>,
    /// Mitsuba's `mean`: the mean over texels of the value (1 channel) or its luminance.
    pub mean: f32,
}

impl fmt::Debug for BitmapImage {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "BitmapImage({}, {}x{}x{})",
            self.name, self.width, self.height, self.channels
        )
    }
}

impl BitmapImage {
    /// An image from linear texels (`channels` 1 or 3); an error if the sizes disagree, the
    /// image is empty or too large, or a texel is negative or not finite.
    pub fn from_texels(
        name: &str,
        width: usize,
        height: usize,
        channels: usize,
        texels: Vec<f32>,
    ) -> Result<BitmapImage, String> {
        if width == 0 || height == 0 {
            return Err(format!(
                "{name}: the image has zero size ({width}x{height})"
            ));
        }
        if width.saturating_mul(height) > MAX_TEXELS {
            return Err(format!(
                "{name}: the image is too large ({width}x{height}; at most {MAX_TEXELS} texels)"
            ));
        }
        if !matches!(channels, 1 | 3) || texels.len() != width * height * channels {
            return Err(format!(
                "{name}: {} values for {width}x{height}x{channels} texels",
                texels.len()
            ));
        }
        let bad = texels
            .iter()
            .filter(|v| !v.is_finite() || **v < 0.0)
            .count();
        if bad > 0 {
            return Err(format!(
                "{name}: {bad} texel values are negative or not finite"
            ));
        }
        let sum: f64 = if channels == 1 {
            texels.iter().map(|&v| f64::from(v)).sum()
        } else {
            texels
                .chunks_exact(3)
                .map(|c| f64::from(Vec3::from_slice(c).dot(LUMINANCE)))
                .sum()
        };
        let mean = (sum / (width * height) as f64) as f32;
        Ok(BitmapImage {
            name: name.to_string(),
            width,
            height,
            channels,
            texels,
            mean,
        })
    }

    /// Decodes the file `path` (PNG, JPEG, BMP, EXR or Radiance HDR, told by its first
    /// bytes); unless `raw`, 8- and 16-bit images are decoded from sRGB. The error is one line
    /// naming the file and the cause.
    pub fn load(path: &Path, raw: bool) -> Result<BitmapImage, String> {
        let name = path.display().to_string();
        let bytes = crate::scene::input::read_regular(path)
            .map_err(|e| format!("{name}: cannot read the texture: {e}"))?;
        Self::decode(&name, &bytes, raw)
    }

    /// Decodes an in-memory image file (see [`BitmapImage::load`]); `name` names it in errors.
    pub fn decode(name: &str, bytes: &[u8], raw: bool) -> Result<BitmapImage, String> {
        if bytes.is_empty() {
            return Err(format!("{name}: the texture file is empty"));
        }
        if bytes.starts_with(&[0x76, 0x2f, 0x31, 0x01]) {
            let img = crate::film::exr::decode_exr(bytes).map_err(|e| format!("{name}: {e}"))?;
            let texels = img.rgb.iter().flatten().copied().collect();
            return Self::from_texels(name, img.width, img.height, 3, texels);
        }
        if bytes.starts_with(b"#?") {
            let img =
                crate::scene::envmap::hdr::decode_hdr(bytes).map_err(|e| format!("{name}: {e}"))?;
            let texels = img.rgb.iter().flatten().copied().collect();
            return Self::from_texels(name, img.width, img.height, 3, texels);
        }
        Self::decode_ldr(name, bytes, raw)
    }

    /// PNG, JPEG or BMP through the `image` crate.
    fn decode_ldr(name: &str, bytes: &[u8], raw: bool) -> Result<BitmapImage, String> {
        use image::ImageDecoder;
        let reader = image::ImageReader::new(std::io::Cursor::new(bytes))
            .with_guessed_format()
            .map_err(|e| format!("{name}: {e}"))?;
        if reader.format().is_none() {
            return Err(format!(
                "{name}: not an image format tessera reads (PNG, JPEG, BMP, EXR, HDR)"
            ));
        }
        let decoder = reader
            .into_decoder()
            .map_err(|e| format!("{name}: cannot decode: {e}"))?;
        let (w, h) = decoder.dimensions();
        let (w, h) = (w as usize, h as usize);
        if w == 0 || h == 0 {
            return Err(format!("{name}: the image has zero size ({w}x{h})"));
        }
        if w.saturating_mul(h) > MAX_TEXELS {
            return Err(format!(
                "{name}: the image is too large ({w}x{h}; at most {MAX_TEXELS} texels)"
            ));
        }
        let colour = decoder.color_type().has_color();
        // The decoder is not trusted never to panic on hostile input.
        let img = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            image::DynamicImage::from_decoder(decoder)
        }))
        .map_err(|_| format!("{name}: cannot decode: the decoder panicked"))?
        .map_err(|e| format!("{name}: cannot decode: {e}"))?;
        let (channels, mut texels) = if colour {
            (3, img.into_rgb32f().into_raw())
        } else {
            (1, img.to_luma32f().into_raw())
        };
        if !raw {
            for v in &mut texels {
                *v = srgb_to_linear(*v);
            }
        }
        Self::from_texels(name, w, h, channels, texels)
    }

    /// The texel at wrapped integer coordinates, broadcast to RGB if greyscale.
    fn texel(&self, x: usize, y: usize) -> Vec3 {
        let i = (y * self.width + x) * self.channels;
        if self.channels == 1 {
            Vec3::splat(self.texels[i])
        } else {
            Vec3::from_slice(&self.texels[i..i + 3])
        }
    }
}

/// The sRGB transfer curve, encoded `[0, 1]` to linear (IEC 61966-2-1).
pub fn srgb_to_linear(c: f32) -> f32 {
    let c = f64::from(c);
    (if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }) as f32
}

/// Mitsuba's `filter_type`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Filter {
    /// `bilinear` (the default): the 4 texels around the point, weighted.
    Bilinear,
    /// `nearest`: the texel holding the point.
    Nearest,
}

impl Filter {
    /// From Mitsuba's name (`bilinear`, `nearest`).
    pub fn from_name(s: &str) -> Option<Filter> {
        match s {
            "bilinear" => Some(Filter::Bilinear),
            "nearest" => Some(Filter::Nearest),
            _ => None,
        }
    }
}

/// Mitsuba's `wrap_mode`: integer texel coordinates outside the image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wrap {
    /// `repeat` (the default): tiled.
    Repeat,
    /// `mirror`: tiled, every other tile reflected.
    Mirror,
    /// `clamp`: the edge texel.
    Clamp,
}

impl Wrap {
    /// From Mitsuba's name (`repeat`, `mirror`, `clamp`).
    pub fn from_name(s: &str) -> Option<Wrap> {
        match s {
            "repeat" => Some(Wrap::Repeat),
            "mirror" => Some(Wrap::Mirror),
            "clamp" => Some(Wrap::Clamp),
            _ => None,
        }
    }

    /// `pos` brought into `0..res` (drjit's `tex_wrap`).
    fn apply(self, pos: i64, res: usize) -> usize {
        let r = res as i64;
        let w = match self {
            Wrap::Clamp => pos.clamp(0, r - 1),
            Wrap::Repeat => pos.rem_euclid(r),
            Wrap::Mirror => {
                let m = pos.rem_euclid(r);
                if pos.div_euclid(r) & 1 == 0 {
                    m
                } else {
                    r - 1 - m
                }
            }
        };
        w as usize
    }
}

/// A bitmap texture: a shared image and how it is looked up.
#[derive(Debug, Clone, PartialEq)]
pub struct Bitmap {
    /// The decoded image (shared by every texture of the same file and `raw`).
    pub image: Arc<BitmapImage>,
    /// Nearest or bilinear.
    pub filter: Filter,
    /// Outside the image.
    pub wrap: Wrap,
    /// The 2D affine map applied to the surface's uv first (Mitsuba's `to_uv`).
    pub to_uv: Affine2,
}

impl Bitmap {
    /// Mitsuba's defaults (bilinear, repeat, identity `to_uv`) on `image`.
    pub fn new(image: Arc<BitmapImage>) -> Bitmap {
        Bitmap {
            image,
            filter: Filter::Bilinear,
            wrap: Wrap::Repeat,
            to_uv: Affine2::IDENTITY,
        }
    }

    /// The linear RGB colour at `uv` (Mitsuba's `eval`; greyscale broadcast).
    pub fn eval(&self, uv: Vec2) -> Vec3 {
        let img = &*self.image;
        let (w, h) = (img.width, img.height);
        let p = self.to_uv.transform_point2(uv);
        // `as i64` saturates (NaN to 0): never out of range after wrapping.
        match self.filter {
            Filter::Nearest => {
                let x = self.wrap.apply((p.x * w as f32).floor() as i64, w);
                let y = self.wrap.apply((p.y * h as f32).floor() as i64, h);
                img.texel(x, y)
            }
            Filter::Bilinear => {
                let px = p.x.mul_add(w as f32, -0.5);
                let py = p.y.mul_add(h as f32, -0.5);
                let (fx, fy) = (px.floor(), py.floor());
                let (ix, iy) = (fx as i64, fy as i64);
                let (w1x, w1y) = (px - fx, py - fy);
                let (w0x, w0y) = (1.0 - w1x, 1.0 - w1y);
                let (x0, x1) = (self.wrap.apply(ix, w), self.wrap.apply(ix + 1, w));
                let (y0, y1) = (self.wrap.apply(iy, h), self.wrap.apply(iy + 1, h));
                let mut out = Vec3::ZERO;
                for (x, y, weight) in [
                    (x0, y0, w0x * w0y),
                    (x1, y0, w1x * w0y),
                    (x0, y1, w0x * w1y),
                    (x1, y1, w1x * w1y),
                ] {
                    out = img.texel(x, y).mul_add(Vec3::splat(weight), out);
                }
                out
            }
        }
    }

    /// The scalar at `uv` (Mitsuba's `eval_1`): the value of a greyscale image, else the
    /// luminance of [`Bitmap::eval`].
    pub fn eval_1(&self, uv: Vec2) -> f32 {
        let c = self.eval(uv);
        if self.image.channels == 1 {
            c.x
        } else {
            c.dot(LUMINANCE)
        }
    }
}

/// Decoded images by (canonical path, `raw`): a loader's cache, so every texture of one file
/// shares one [`BitmapImage`].
#[derive(Debug, Default)]
pub struct BitmapCache {
    images: HashMap<(PathBuf, bool), Arc<BitmapImage>>,
}

impl BitmapCache {
    /// An empty cache.
    pub fn new() -> BitmapCache {
        BitmapCache::default()
    }

    /// The image of `path` decoded with `raw` (see [`BitmapImage::load`]), read once per
    /// cache; the error is one line naming the file and the cause.
    pub fn load(&mut self, path: &Path, raw: bool) -> Result<Arc<BitmapImage>, String> {
        let canonical = path
            .canonicalize()
            .map_err(|e| format!("{}: cannot open the texture: {e}", path.display()))?;
        if let Some(img) = self.images.get(&(canonical.clone(), raw)) {
            return Ok(img.clone());
        }
        let img = Arc::new(BitmapImage::load(path, raw)?);
        self.images.insert((canonical, raw), img.clone());
        Ok(img)
    }
}
