//! Provides the image outputs: OpenEXR (R, G, B, a `samples` channel and the stages' AOVs as
//! layers) through the exr crate,
//! an sRGB PNG preview, each written through [`super::write`] so a crash never leaves a
//! truncated file behind and a device, FIFO or symbolic link stays what it is.

use std::io::Write;
use std::path::Path;

use exr::prelude::*;
use std::result::Result;

use super::Framebuffer;

/// Why an output could not be written. One line naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct OutputError {
    /// The file.
    pub path: String,
    /// The cause.
    pub message: String,
}

fn err(path: &Path, message: impl std::fmt::Display) -> OutputError {
    OutputError {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

/// Writes `path` without destroying what it is ([`super::write`]): a regular file or a new
/// one by a temporary file renamed into place, a symbolic link's target, a device or a FIFO in
/// place. `write` fills the file at the path it is given.
pub fn write_atomically(
    path: &Path,
    write: impl FnOnce(&Path) -> Result<(), String>,
) -> Result<(), OutputError> {
    super::write::write_replacing(path, super::write::Durability::Atomic, write)
        .map_err(|e| err(path, e))
}

/// Writes the framebuffer as an EXR: linear R, G, B (f32) and `samples` (u32, the per-pixel
/// sample count S(P)).
pub fn write_exr(path: &Path, fb: &Framebuffer) -> Result<(), OutputError> {
    write_exr_with_aovs(path, fb, &[])
}

/// Writes the framebuffer as an EXR with `aovs` as layers: channel `c` of AOV `name` is the
/// channel `name.c` (`adaptive.mask.Y`, `adaptive.diff.R`, ...), the multi-layer convention
/// that tev, Nuke and OpenEXR's tools read as a layer `name` beside R, G, B and `samples`.
pub fn write_exr_with_aovs(
    path: &Path,
    fb: &Framebuffer,
    aovs: &[super::aov::AovImage],
) -> Result<(), OutputError> {
    let size = (fb.width() as usize, fb.height() as usize);
    let channel = |c: usize| -> Vec<f32> { fb.colors().iter().map(|p| p[c]).collect() };
    let mut channels = vec![
        AnyChannel::new("R", FlatSamples::F32(channel(0))),
        AnyChannel::new("G", FlatSamples::F32(channel(1))),
        AnyChannel::new("B", FlatSamples::F32(channel(2))),
        AnyChannel::new("samples", FlatSamples::U32(fb.sample_counts().to_vec())),
    ];
    let pixels = size.0 * size.1;
    for a in aovs {
        let n = a.channels.len();
        if a.data.len() != pixels * n {
            return Err(err(
                path,
                format!(
                    "AOV `{}` has {} values, expected {}",
                    a.name,
                    a.data.len(),
                    pixels * n
                ),
            ));
        }
        for (c, cname) in a.channels.iter().enumerate() {
            let values: Vec<f32> = (0..pixels).map(|i| a.data[i * n + c]).collect();
            channels.push(AnyChannel::new(
                format!("{}.{cname}", a.name).as_str(),
                FlatSamples::F32(values),
            ));
        }
    }
    let layer = Layer::new(
        size,
        LayerAttributes::named("tessera"),
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(channels.into()),
    );
    let image = Image::from_layer(layer);
    write_atomically(path, |tmp| {
        image.write().to_file(tmp).map_err(|e| e.to_string())
    })
}

/// The sRGB transfer function of a linear value clamped to [0, 1], as an 8-bit code.
pub fn srgb8(linear: f32) -> u8 {
    let c = if linear.is_nan() {
        0.0
    } else {
        linear.clamp(0.0, 1.0)
    };
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Writes an 8-bit sRGB PNG preview of linear RGB pixels (row-major, `width` x `height`).
pub fn write_png_rgb(
    path: &Path,
    width: u32,
    height: u32,
    pixels: impl Iterator<Item = [f32; 3]>,
) -> Result<(), OutputError> {
    let data: Vec<u8> = pixels.flat_map(|p| p.map(srgb8)).collect();
    write_atomically(path, |tmp| {
        let file = std::fs::File::create(tmp).map_err(|e| e.to_string())?;
        let mut w = std::io::BufWriter::new(file);
        {
            let mut enc = png::Encoder::new(&mut w, width, height);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_source_srgb(png::SrgbRenderingIntent::Perceptual);
            let mut writer = enc.write_header().map_err(|e| e.to_string())?;
            writer.write_image_data(&data).map_err(|e| e.to_string())?;
        }
        w.flush().map_err(|e| e.to_string())
    })
}

/// Writes the framebuffer's PNG preview.
pub fn write_png(path: &Path, fb: &Framebuffer) -> Result<(), OutputError> {
    write_png_rgb(
        path,
        fb.width(),
        fb.height(),
        fb.colors().iter().map(|c| [c[0], c[1], c[2]]),
    )
}

/// Writes a text file (e.g. the stats JSON) atomically.
pub fn write_text(path: &Path, text: &str) -> Result<(), OutputError> {
    write_atomically(path, |tmp| {
        std::fs::write(tmp, text).map_err(|e| e.to_string())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn srgb_endpoints_and_midpoint() {
        assert_eq!(srgb8(0.0), 0);
        assert_eq!(srgb8(1.0), 255);
        assert_eq!(srgb8(7.0), 255);
        assert_eq!(srgb8(-1.0), 0);
        assert_eq!(srgb8(f32::NAN), 0);
        // 0.214 linear is about 50% in sRGB.
        assert!((srgb8(0.214) as i32 - 128).abs() <= 1);
    }

    #[test]
    fn exr_round_trip_keeps_colours_and_sample_counts() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("x.exr");
        let mut fb = Framebuffer::new(3, 2);
        {
            let shared = fb.shared();
            let mut tile = tessera_sdk::abi::Tile::empty();
            tile.width = 3;
            tile.height = 2;
            tile.samples[0].set(3, glam::Vec3::new(0.25, 0.5, 2.0));
            // SAFETY: single thread.
            unsafe { shared.merge_tile(&tile) };
        }
        write_exr(&path, &fb).unwrap();
        let back = crate::film::exr::read_exr(&path).unwrap();
        assert_eq!((back.width, back.height), (3, 2));
        assert_eq!(back.rgb[4], [0.25, 0.5, 2.0]);
        assert_eq!(back.samples.unwrap(), vec![0, 0, 0, 0, 1, 0]);
        // No temporary file is left behind.
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn writing_into_a_missing_directory_fails_naming_the_file() {
        let e = write_text(Path::new("/nonexistent-dir/x.json"), "{}").unwrap_err();
        assert!(e.to_string().contains("/nonexistent-dir/x.json"));
    }
}
