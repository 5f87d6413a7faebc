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

#[cfg(test)]
mod tests {
    use super::*;

    /// Writes a `w`x`h` 8-bit PNG of `channels` (1, 3 or 4) into `dir`.
    fn png(dir: &Path, name: &str, w: u32, h: u32, channels: usize, data: &[u8]) -> PathBuf {
        let p = dir.join(name);
        let kind = match channels {
            1 => image::ExtendedColorType::L8,
            3 => image::ExtendedColorType::Rgb8,
            _ => image::ExtendedColorType::Rgba8,
        };
        image::save_buffer_with_format(&p, data, w, h, kind, image::ImageFormat::Png).unwrap();
        p
    }

    /// A raw 2x2 greyscale image: texels 0, 0.2 (top row), 0.4, 1.0 (bottom row).
    fn grey2x2(dir: &Path) -> Arc<BitmapImage> {
        let p = png(dir, "g.png", 2, 2, 1, &[0, 51, 102, 255]);
        Arc::new(BitmapImage::load(&p, true).unwrap())
    }

    fn close(a: Vec3, b: Vec3, tol: f32) -> bool {
        (a - b).abs().max_element() <= tol
    }

    /// Against Mitsuba 3.9.1 (`scalar_rgb`), tolerance 1e-5: a 3x2 8-bit sRGB PNG, bilinear
    /// under each wrap mode, nearest, `raw`, a `to_uv`, `eval_1` (luminance) and the mean. The
    /// values come from (`/work/mi-venv/bin/python`):
    ///
    /// ```text
    /// import numpy as np, mitsuba as mi; mi.set_variant('scalar_rgb')
    /// px = np.array([[[255,0,0],[0,128,0],[10,20,250]],[[64,64,64],[200,100,50],[0,0,0]]],
    ///               dtype=np.uint8)
    /// mi.Bitmap(px, pixel_format=mi.Bitmap.PixelFormat.RGB).write('t.png')
    /// t = mi.load_dict({'type': 'bitmap', 'filename': 't.png', **params})
    /// si = mi.SurfaceInteraction3f(); si.uv = mi.Point2f(u, v); t.eval(si)  # or t.eval_1(si)
    /// # to_uv: mi.ScalarTransform4f().translate([0.1, 0.2, 0]) @ mi.ScalarTransform4f().scale([2, 3, 1])
    /// ```
    #[test]
    fn bitmap_matches_mitsuba() {
        let dir = tempfile::tempdir().unwrap();
        let data = [
            255, 0, 0, 0, 128, 0, 10, 20, 250, 64, 64, 64, 200, 100, 50, 0, 0, 0,
        ];
        let p = png(dir.path(), "t.png", 3, 2, 3, &data);
        let mut cache = BitmapCache::new();
        let img = cache.load(&p, false).unwrap();
        let raw = cache.load(&p, true).unwrap();
        let tex = |image: &Arc<BitmapImage>, filter, wrap, to_uv| Bitmap {
            image: image.clone(),
            filter,
            wrap,
            to_uv,
        };
        let id = Affine2::IDENTITY;
        use Filter::*;
        use Wrap::*;
        #[rustfmt::skip]
        let cases: [(Bitmap, (f32, f32), [f64; 3]); 14] = [
            (tex(&img, Bilinear, Repeat, id), (0.1, 0.2), [0.7246478796005249, 0.00536072812974453, 0.17617672681808472]),
            (tex(&img, Bilinear, Repeat, id), (0.5, 0.5), [0.28879037499427795, 0.17164909839630127, 0.015947997570037842]),
            (tex(&img, Bilinear, Repeat, id), (0.9, 0.8), [0.029471298679709435, 0.009788122028112411, 0.08570638298988342]),
            (tex(&img, Bilinear, Repeat, id), (-0.3, 1.4), [0.07058451324701309, 0.07867153733968735, 0.4053362309932709]),
            (tex(&img, Bilinear, Repeat, id), (1.2, -0.1), [0.34273043274879456, 0.04769621789455414, 0.034532465040683746]),
            (tex(&img, Bilinear, Mirror, id), (-0.3, 1.4), [0.3632557690143585, 0.08311900496482849, 0.030464045703411102]),
            (tex(&img, Bilinear, Mirror, id), (1.2, -0.1), [0.0027317425701767206, 0.027881929650902748, 0.8603758215904236]),
            (tex(&img, Bilinear, Clamp, id), (-0.3, 1.4), [0.05126944184303284, 0.05126944184303284, 0.05126944184303284]),
            (tex(&img, Bilinear, Clamp, id), (1.2, -0.1), [0.0030352699104696512, 0.0069953990168869495, 0.9559732675552368]),
            (tex(&img, Nearest, Repeat, id), (0.5, 0.3), [0.0, 0.21586041152477264, 0.0]),
            (tex(&img, Nearest, Repeat, id), (0.95, 0.9), [0.0, 0.0, 0.0]),
            (tex(&img, Nearest, Repeat, id), (-0.1, 0.6), [0.0, 0.0, 0.0]),
            (tex(&raw, Bilinear, Repeat, id), (0.4, 0.6), [0.5270196795463562, 0.35027453303337097, 0.148784339427948]),
            (
                tex(&img, Bilinear, Repeat, Affine2::from_scale_angle_translation(Vec2::new(2.0, 3.0), 0.0, Vec2::new(0.1, 0.2))),
                (0.3, 0.1),
                [0.11642669141292572, 0.07075823098421097, 0.293171226978302],
            ),
        ];
        for (t, (u, v), want) in &cases {
            let got = t.eval(Vec2::new(*u, *v)).as_dvec3();
            let err = (got - glam::DVec3::from(*want)).abs().max_element();
            assert!(err <= 1e-5, "{t:?} at ({u}, {v}): {got} vs {want:?}");
        }
        let b = Bitmap::new(img.clone());
        assert!((f64::from(b.eval_1(Vec2::new(0.4, 0.6))) - 0.16830042004585266).abs() < 1e-5);
        assert!((f64::from(img.mean) - 0.11820501834154129).abs() < 1e-5);
    }

    /// Bilinear and nearest lookups on a raw 2x2 image against hand-computed values (exact
    /// to 1e-6): texel centres at (0.25, 0.25) etc., the centre the mean of the four.
    #[test]
    fn bilinear_and_nearest_lookups_are_the_hand_computed_ones() {
        let dir = tempfile::tempdir().unwrap();
        let img = grey2x2(dir.path());
        let (t00, t10, t01, t11) = (0.0, 51.0 / 255.0, 102.0 / 255.0, 1.0);
        let mut b = Bitmap::new(img);
        let at = |b: &Bitmap, u, v| b.eval(Vec2::new(u, v));
        for (uv, want) in [
            ((0.25, 0.25), t00),
            ((0.75, 0.25), t10),
            ((0.25, 0.75), t01),
            ((0.5, 0.5), (t00 + t10 + t01 + t11) / 4.0),
            // p = (0.25, 0): a quarter of the way to the right neighbour.
            ((0.375, 0.25), 0.75 * t00 + 0.25 * t10),
            // p = (0.5, 0.25) between the columns, a quarter down.
            (
                (0.5, 0.375),
                0.75 * (t00 + t10) / 2.0 + 0.25 * (t01 + t11) / 2.0,
            ),
        ] {
            let got = at(&b, uv.0, uv.1);
            assert!(close(got, Vec3::splat(want), 1e-6), "{uv:?}: {got}");
        }
        b.filter = Filter::Nearest;
        for (uv, want) in [
            ((0.1, 0.1), t00),
            ((0.6, 0.4), t10),
            ((0.4, 0.6), t01),
            ((0.99, 0.99), t11),
        ] {
            assert_eq!(at(&b, uv.0, uv.1), Vec3::splat(want), "{uv:?}");
        }
    }

    /// Each wrap mode on texel columns -2, -1, 2 (nearest; row 0: texels 0 and 0.2) and on
    /// bilinear at the left edge.
    #[test]
    fn wrap_modes_repeat_mirror_and_clamp() {
        let dir = tempfile::tempdir().unwrap();
        let img = grey2x2(dir.path());
        let t10 = 51.0 / 255.0;
        let mut b = Bitmap::new(img);
        b.filter = Filter::Nearest;
        // u -0.75, -0.25, 1.25: columns -2, -1, 2.
        for (wrap, want) in [
            (Wrap::Repeat, [0.0, t10, 0.0]),
            (Wrap::Mirror, [t10, 0.0, t10]),
            (Wrap::Clamp, [0.0, 0.0, t10]),
        ] {
            b.wrap = wrap;
            for (u, w) in [-0.75, -0.25, 1.25].into_iter().zip(want) {
                assert_eq!(b.eval(Vec2::new(u, 0.25)), Vec3::splat(w), "{wrap:?} u {u}");
            }
        }
        // Bilinear at u = 0: half of column -1, half of column 0.
        b.filter = Filter::Bilinear;
        for (wrap, want) in [
            (Wrap::Repeat, 0.5 * t10),
            (Wrap::Mirror, 0.0),
            (Wrap::Clamp, 0.0),
        ] {
            b.wrap = wrap;
            let got = b.eval(Vec2::new(0.0, 0.25));
            assert!(close(got, Vec3::splat(want), 1e-6), "{wrap:?}: {got}");
        }
    }

    /// 8-bit images are sRGB-decoded unless `raw` (128 -> 0.2158605, raw 128/255; 1e-6), grey
    /// broadcasts to RGB, alpha is dropped, and `to_uv` applies before the lookup.
    #[test]
    fn srgb_decoding_raw_greyscale_alpha_and_to_uv() {
        let dir = tempfile::tempdir().unwrap();
        let p = png(dir.path(), "one.png", 1, 1, 1, &[128]);
        let srgb = BitmapImage::load(&p, false).unwrap();
        let raw = BitmapImage::load(&p, true).unwrap();
        assert_eq!(srgb.channels, 1);
        let want = ((128.0 / 255.0 + 0.055) / 1.055f64).powf(2.4) as f32;
        assert!((want - 0.2158605).abs() < 1e-6);
        assert!((srgb.texels[0] - want).abs() < 1e-6);
        assert!((raw.texels[0] - 128.0 / 255.0).abs() < 1e-6);
        let b = Bitmap::new(Arc::new(srgb));
        assert!(close(b.eval(Vec2::new(0.3, 0.7)), Vec3::splat(want), 1e-6));
        let p = png(dir.path(), "a.png", 1, 1, 4, &[255, 0, 51, 0]);
        let rgba = BitmapImage::load(&p, true).unwrap();
        assert_eq!(rgba.channels, 3);
        assert!(close(
            Vec3::from_slice(&rgba.texels),
            Vec3::new(1.0, 0.0, 0.2),
            1e-6
        ));
        let mut b = Bitmap::new(grey2x2(dir.path()));
        b.filter = Filter::Nearest;
        // (1.5, 0.5) scaled by 0.5: (0.75, 0.25), texel (1, 0) = 0.2.
        b.to_uv = Affine2::from_scale(Vec2::splat(0.5));
        assert_eq!(b.eval(Vec2::new(1.5, 0.5)), Vec3::splat(51.0 / 255.0));
        // Shifted by (0, 0.5): row 1, texel (1, 1) = 1.
        b.to_uv = Affine2::from_scale_angle_translation(Vec2::splat(0.5), 0.0, Vec2::new(0.0, 0.5));
        assert_eq!(b.eval(Vec2::new(1.5, 0.5)), Vec3::ONE);
    }

    /// The cache decodes a file once per `raw`: the same path spelled two ways gives one `Arc`.
    #[test]
    fn the_cache_shares_one_image_per_file_and_raw() {
        let dir = tempfile::tempdir().unwrap();
        let p = png(dir.path(), "s.png", 1, 1, 1, &[7]);
        let mut cache = BitmapCache::new();
        let a = cache.load(&p, false).unwrap();
        let b = cache
            .load(&dir.path().join(".").join("s.png"), false)
            .unwrap();
        assert!(Arc::ptr_eq(&a, &b));
        let c = cache.load(&p, true).unwrap();
        assert!(!Arc::ptr_eq(&a, &c));
        assert_eq!(Arc::strong_count(&a), 3);
    }

    /// Missing, empty, undecodable, truncated and zero-size or too-large images are refused
    /// with one line naming the file and the cause.
    #[test]
    fn bad_files_are_refused_in_one_line() {
        let dir = tempfile::tempdir().unwrap();
        let mut cache = BitmapCache::new();
        let good = png(dir.path(), "ok.png", 2, 2, 3, &[9; 12]);
        let bytes = std::fs::read(&good).unwrap();
        let cases: [(&str, Option<&[u8]>, &str); 4] = [
            ("missing.png", None, "cannot open"),
            ("empty.png", Some(&[]), "empty"),
            (
                "junk.png",
                Some(b"hello, not an image"),
                "not an image format",
            ),
            ("cut.png", Some(&bytes[..bytes.len() / 2]), "cannot decode"),
        ];
        for (name, content, cause) in cases {
            let p = dir.path().join(name);
            if let Some(c) = content {
                std::fs::write(&p, c).unwrap();
            }
            let e = cache.load(&p, false).unwrap_err();
            assert!(!e.contains('\n'), "{e}");
            assert!(e.contains(name) && e.contains(cause), "{name}: {e}");
        }
        let e = BitmapImage::from_texels("big.exr", 1 << 15, 1 << 14, 3, Vec::new()).unwrap_err();
        assert!(e.contains("big.exr") && e.contains("too large"), "{e}");
        let e = BitmapImage::from_texels("z.exr", 0, 4, 3, Vec::new()).unwrap_err();
        assert!(e.contains("z.exr") && e.contains("zero size"), "{e}");
        let e = BitmapImage::from_texels("n.exr", 1, 1, 1, vec![f32::NAN]).unwrap_err();
        assert!(e.contains("n.exr") && e.contains("not finite"), "{e}");
    }

    /// An EXR is linear whatever `raw` says, values above 1 kept: texel (1, 0) read back by a
    /// nearest lookup (1e-6).
    #[test]
    fn exr_images_are_linear() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("l.exr");
        exr::prelude::write_rgb_file(&p, 2, 1, |x, _| {
            if x == 0 {
                (0.0f32, 0.0f32, 0.0f32)
            } else {
                (0.5, 2.0, 0.25)
            }
        })
        .unwrap();
        for raw in [false, true] {
            let img = BitmapImage::load(&p, raw).unwrap();
            assert_eq!((img.width, img.height, img.channels), (2, 1, 3));
            let mut b = Bitmap::new(Arc::new(img));
            b.filter = Filter::Nearest;
            let got = b.eval(Vec2::new(0.75, 0.5));
            assert!(close(got, Vec3::new(0.5, 2.0, 0.25), 1e-6), "{got}");
        }
    }
}
