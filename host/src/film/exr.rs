//! Provides tessera's one OpenEXR reader, used for environment maps, `ab --reference` images and
//! the tests' read-back of renders.
//!
//! Input is not trusted: the file must start with the OpenEXR magic number, no layer may hold
//! more than [`MAX_TEXELS`] texels (checked from the header, before any pixel is decoded), the
//! decoder runs on the calling thread and a panic inside it becomes an error. Every error is one
//! line naming the file and the cause.
//!
//! The colour comes from the first layer with `R`, `G` and `B` channels (names compared without
//! regard to case, any sample type), else from the first layer with a `Y` channel, replicated to
//! grey. A `samples` channel of the chosen layer, as [`super::output::write_exr`] writes it, is
//! returned too.

use std::io::Cursor;
use std::path::Path;

use ::exr::prelude::{read, AnyChannels, FlatSamples, Layer, MetaData, ReadChannels, ReadLayers};

/// The most texels a layer may have (2^28, 4 GiB of RGB f32 texels); larger files are refused
/// before their pixels are decoded.
pub const MAX_TEXELS: usize = 1 << 28;

/// The first four bytes of every OpenEXR file.
const EXR_MAGIC: [u8; 4] = [0x76, 0x2f, 0x31, 0x01];

/// Why an EXR file could not be read; displays as one line naming the file and the cause.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct ExrError {
    /// The file, as given.
    pub path: String,
    /// What went wrong.
    pub message: String,
}

/// An image read by [`read_exr`].
#[derive(Debug, Clone)]
pub struct ExrImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// RGB per pixel, row-major, row 0 at the top (the data window).
    pub rgb: Vec<[f32; 3]>,
    /// The `samples` channel of the same layer, when present.
    pub samples: Option<Vec<u32>>,
}

/// Reads the colour (and, if present, the `samples` channel) of an EXR file; see the module
/// documentation for which layer is used.
///
/// # Errors
///
/// An [`ExrError`] naming the file when it cannot be read, is not an OpenEXR file, is truncated
/// or corrupt (including a decoder panic), has a layer larger than [`MAX_TEXELS`], has no layer
/// with R/G/B (or Y) channels (the message names the missing channels), has subsampled colour
/// channels, or has zero size.
pub fn read_exr(path: &Path) -> Result<ExrImage, ExrError> {
    let error = |message: String| ExrError {
        path: path.display().to_string(),
        message,
    };
    let bytes = std::fs::read(path).map_err(|e| error(format!("cannot read file: {e}")))?;
    decode_exr(&bytes).map_err(error)
}

/// Decodes an in-memory EXR file, with the checks of [`read_exr`]; the error is the cause alone.
pub fn decode_exr(bytes: &[u8]) -> Result<ExrImage, String> {
    // The decoder is not trusted to never panic on hostile input.
    std::panic::catch_unwind(|| decode_unguarded(bytes))
        .map_err(|_| "the EXR decoder panicked: corrupt file".to_string())?
}

/// One decoded layer with every channel.
type AnyLayer = Layer<AnyChannels<FlatSamples>>;

/// [`decode_exr`] without the panic guard.
fn decode_unguarded(bytes: &[u8]) -> Result<ExrImage, String> {
    if bytes.len() < EXR_MAGIC.len() || bytes[..EXR_MAGIC.len()] != EXR_MAGIC {
        return Err("not an OpenEXR file (bad magic number)".to_string());
    }
    let meta = MetaData::read_from_buffered(Cursor::new(bytes), false).map_err(describe)?;
    for header in meta.headers.iter() {
        let size = header.layer_size;
        if size.0.checked_mul(size.1).is_none_or(|n| n > MAX_TEXELS) {
            return Err(format!(
                "image too large ({}x{}; at most {MAX_TEXELS} texels)",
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
    let layers = &image.layer_data;
    let (layer, indices) = choose_layer(layers)?;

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
    let rgb = r
        .values_as_f32()
        .zip(g.values_as_f32())
        .zip(b.values_as_f32())
        .map(|((r, g), b)| [r, g, b])
        .collect();
    let samples = find(layer, "samples")
        .and_then(|i| channels.get(i))
        .map(|c| match &c.sample_data {
            FlatSamples::U32(v) => v.clone(),
            other => other.values_as_f32().map(|v| v as u32).collect(),
        });
    Ok(ExrImage {
        width,
        height,
        rgb,
        samples,
    })
}

/// The index of channel `name` in `layer` (case-insensitive).
fn find(layer: &AnyLayer, name: &str) -> Option<usize> {
    layer
        .channel_data
        .list
        .iter()
        .position(|c| c.name.eq_case_insensitive(name))
}

/// The layer giving the colour and the indices of its R, G, B (or Y, Y, Y) channels.
fn choose_layer(layers: &[AnyLayer]) -> Result<(&AnyLayer, [usize; 3]), String> {
    let rgb = layers.iter().find_map(|layer| {
        match (find(layer, "R"), find(layer, "G"), find(layer, "B")) {
            (Some(r), Some(g), Some(b)) => Some((layer, [r, g, b])),
            _ => None,
        }
    });
    let grey = || {
        layers
            .iter()
            .find_map(|layer| find(layer, "Y").map(|y| (layer, [y, y, y])))
    };
    if let Some(chosen) = rgb.or_else(grey) {
        return Ok(chosen);
    }
    let Some(first) = layers.first() else {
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
    Err(format!(
        "no layer has R, G and B (or Y) channels: missing channel {} (channels present: {})",
        missing.join(", "),
        if present.is_empty() {
            "none".to_string()
        } else {
            present.join(", ")
        }
    ))
}

/// One line for a decoder error.
fn describe(e: ::exr::error::Error) -> String {
    match e {
        // The exr crate reports every unexpected end of file this way.
        ::exr::error::Error::Invalid(m) if m == "reference to missing bytes" => {
            "truncated or corrupt EXR file: data ends before a referenced block".to_string()
        }
        ::exr::error::Error::Invalid(m) => format!("corrupt EXR file: {m}"),
        ::exr::error::Error::NotSupported(m) => format!("unsupported EXR file: {m}"),
        ::exr::error::Error::Io(io) => format!("I/O error while decoding EXR: {io}"),
        ::exr::error::Error::Aborted => "EXR decoding was aborted".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    /// The project's committed environment maps (`assets/envmaps`).
    fn asset_dir() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../assets/envmaps")
    }

    fn temp_path(tag: &str) -> PathBuf {
        std::env::temp_dir().join(format!("tessera_exr_{}_{tag}.exr", std::process::id()))
    }

    fn write_exr(
        path: &Path,
        channels: Vec<::exr::prelude::AnyChannel<FlatSamples>>,
        size: (usize, usize),
    ) {
        use ::exr::prelude::*;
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

    fn expect_error(path: &Path, cause: &str) -> String {
        let result = read_exr(path);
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
        if let Ok(image) = read_exr(&path) {
            // Some corruption is undetectable; then the result must be whole.
            assert_eq!(image.rgb.len(), image.width * image.height);
        }
        let _ = std::fs::remove_file(&path);
    }

    #[test]
    fn exr_without_rgb_is_an_error_naming_the_channels() {
        use ::exr::prelude::*;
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

    /// A header claiming more than [`MAX_TEXELS`] texels is refused before any pixel is read.
    #[test]
    fn oversized_header_is_an_error() {
        use ::exr::prelude::*;
        let path = temp_path("huge");
        write_exr(
            &path,
            vec![AnyChannel::new("Y", FlatSamples::F32(vec![1.0; 8 * 4]))],
            (8, 4),
        );
        let mut bytes = std::fs::read(&path).expect("read the test EXR");
        let key = b"dataWindow\0box2i\0";
        let at = bytes
            .windows(key.len())
            .position(|w| w == key)
            .expect("a data window attribute")
            + key.len()
            + 4;
        // xMin, yMin, xMax, yMax: make the window 40000 x 40000.
        bytes[at + 8..at + 12].copy_from_slice(&39_999i32.to_le_bytes());
        bytes[at + 12..at + 16].copy_from_slice(&39_999i32.to_le_bytes());
        std::fs::write(&path, &bytes).expect("write temp file");
        let text = expect_error(&path, "too large");
        assert!(text.contains("40000x40000"), "{text}");
        let _ = std::fs::remove_file(&path);
    }

    /// What tessera writes reads back, and channel names are matched without regard to case.
    #[test]
    fn lower_case_rgb_and_samples_read_back() {
        use ::exr::prelude::*;
        let path = temp_path("lower");
        write_exr(
            &path,
            vec![
                AnyChannel::new("r", FlatSamples::F32(vec![0.25; 6])),
                AnyChannel::new("g", FlatSamples::F32(vec![0.5; 6])),
                AnyChannel::new("b", FlatSamples::F32(vec![2.0; 6])),
                AnyChannel::new("samples", FlatSamples::U32(vec![7; 6])),
            ],
            (3, 2),
        );
        let image = read_exr(&path).expect("lower-case channels read");
        assert_eq!((image.width, image.height), (3, 2));
        assert_eq!(image.rgb[5], [0.25, 0.5, 2.0]);
        assert_eq!(image.samples, Some(vec![7; 6]));
        let _ = std::fs::remove_file(&path);
    }
}
