//! Provides the EXR of one part of a split render (`render --frame-range` / `--region`) and its
//! read-back for `tessera merge` (docs/farm.md).
//!
//! A part holds a rectangle of the image (the EXR data window; the display window is the
//! whole image) after a range of frames. Beside the usual R, G, B means and the `samples`
//! count it stores each pixel's exact f64 sums, so a merge adds sums and divides once, exactly
//! as the framebuffer does (film/mod.rs). EXR has no 64-bit sample type: each f64 sum is kept
//! as its bit pattern in two u32 channels, `sum64.Rhi` / `sum64.Rlo` (and G, B), which the
//! lossless compressor stores as they are. Means with counts would not do: `mean * count`
//! is not the sum the mean was rounded from, so a merge of means is off in the last bits and
//! never equals the single render.
//!
//! What the part is of travels in the EXR header as the text attribute `tessera.part`: a JSON
//! [`PartMeta`] with the render's identity (scene hash, seed, resolution, chain, parameters),
//! the frame range and the region.

use std::io::Cursor;
use std::path::Path;

use ::exr::prelude::*;
use serde::{Deserialize, Serialize};
use std::result::Result;

use super::aov::AovImage;
use super::output::{write_atomically, OutputError};
use super::Framebuffer;

/// Name of the header attribute holding the [`PartMeta`] JSON.
pub const META_ATTRIBUTE: &str = "tessera.part";

/// Version of the part format.
pub const FORMAT: u32 = 1;

/// The six u32 channels of the f64 sums: high and low 32 bits of R, G and B.
const SUM_CHANNELS: [&str; 6] = [
    "sum64.Rhi",
    "sum64.Rlo",
    "sum64.Ghi",
    "sum64.Glo",
    "sum64.Bhi",
    "sum64.Blo",
];

/// What a part is of: the identity of the render and the piece of it the part holds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PartMeta {
    /// [`FORMAT`].
    pub format: u32,
    /// The render's identity, key by key (the keys of a checkpoint's identity): parts of one
    /// render have the same.
    pub identity: Vec<(String, String)>,
    /// Width of the whole image.
    pub width: u32,
    /// Height of the whole image.
    pub height: u32,
    /// Frames rendered, `[first, end)`: the frames of the whole render this part sampled.
    pub frames: [u32; 2],
    /// Frames of the whole render (its `--frames`): the merge checks the parts reach it.
    pub render_frames: u32,
    /// The pixels held, `[x0, y0, x1, y1)` (the EXR data window).
    pub region: [u32; 4],
    /// Whether the part's render completed what it was asked for.
    pub complete: bool,
    /// Whether the part's last frame had no active pixel (`--until-converged`): rendering on
    /// would not change it.
    pub converged: bool,
    /// Render seconds of the part.
    pub seconds: f64,
    /// Primary rays of the part.
    pub rays_primary: u64,
    /// Primary and secondary rays of the part.
    pub rays_total: u64,
}

/// A part read back: its metadata and the pixels of its region.
#[derive(Debug, Clone)]
pub struct Part {
    /// What it is of.
    pub meta: PartMeta,
    /// f64 sums of the region's pixels, row-major over the region.
    pub sums: Vec<[f64; 3]>,
    /// Sample counts of the region's pixels.
    pub counts: Vec<u32>,
    /// Other f32 channels (AOV layers such as `adaptive.mask.Y`), by name, over the region.
    pub extra: Vec<(String, Vec<f32>)>,
}

/// JSON with every non-ASCII character escaped, because EXR text attributes hold bytes
/// 0..=255 only.
fn ascii_json(value: &impl Serialize) -> Result<String, String> {
    let text = serde_json::to_string(value).map_err(|e| e.to_string())?;
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        if c.is_ascii() {
            out.push(c);
        } else {
            let mut units = [0u16; 2];
            for u in c.encode_utf16(&mut units) {
                out.push_str(&format!("\\u{u:04x}"));
            }
        }
    }
    Ok(out)
}

/// Writes the part EXR of `fb`: the pixels of `meta.region`, with the sums, the `samples`
/// channel, the `aovs` (whole-image AOVs, cropped to the region) and `meta` in the header.
pub fn write_part_exr(
    path: &Path,
    fb: &Framebuffer,
    aovs: &[AovImage],
    meta: &PartMeta,
) -> Result<(), OutputError> {
    let fail = |m: String| OutputError {
        path: path.display().to_string(),
        message: m,
    };
    let [x0, y0, x1, y1] = meta.region;
    if x0 >= x1 || y0 >= y1 || x1 > fb.width() || y1 > fb.height() {
        return Err(fail(format!(
            "region {x0},{y0},{x1},{y1} is not inside the {}x{} image",
            fb.width(),
            fb.height()
        )));
    }
    let width = fb.width() as usize;
    let pixels: Vec<usize> = (y0..y1)
        .flat_map(|y| (x0..x1).map(move |x| y as usize * width + x as usize))
        .collect();
    let colors = fb.colors();
    let sums = fb.sums();
    let plane = |c: usize| -> Vec<f32> { pixels.iter().map(|&i| colors[i][c]).collect() };
    let mut channels = vec![
        AnyChannel::new("R", FlatSamples::F32(plane(0))),
        AnyChannel::new("G", FlatSamples::F32(plane(1))),
        AnyChannel::new("B", FlatSamples::F32(plane(2))),
        AnyChannel::new(
            "samples",
            FlatSamples::U32(pixels.iter().map(|&i| fb.sample_counts()[i]).collect()),
        ),
    ];
    for (k, name) in SUM_CHANNELS.iter().enumerate() {
        let (c, high) = (k / 2, k % 2 == 0);
        let bits = pixels
            .iter()
            .map(|&i| {
                let b = sums[i][c].to_bits();
                if high {
                    (b >> 32) as u32
                } else {
                    b as u32
                }
            })
            .collect();
        channels.push(AnyChannel::new(*name, FlatSamples::U32(bits)));
    }
    for a in aovs {
        let n = a.channels.len();
        if a.data.len() != colors.len() * n {
            return Err(fail(format!("AOV `{}` does not cover the image", a.name)));
        }
        for (c, cname) in a.channels.iter().enumerate() {
            let values = pixels.iter().map(|&i| a.data[i * n + c]).collect();
            channels.push(AnyChannel::new(
                format!("{}.{cname}", a.name).as_str(),
                FlatSamples::F32(values),
            ));
        }
    }
    let json = ascii_json(meta).map_err(fail)?;
    let text = Text::new_or_none(&json).ok_or_else(|| fail("metadata is not latin-1".into()))?;
    let mut attributes = LayerAttributes::named("tessera");
    attributes.layer_position = Vec2(x0 as i32, y0 as i32);
    let layer = Layer::new(
        ((x1 - x0) as usize, (y1 - y0) as usize),
        attributes,
        Encoding::SMALL_LOSSLESS,
        AnyChannels::sort(channels.into()),
    );
    let mut image_attributes =
        ImageAttributes::with_size((fb.width() as usize, fb.height() as usize));
    image_attributes
        .other
        .insert(Text::from(META_ATTRIBUTE), AttributeValue::Text(text));
    let image = Image::new(image_attributes, layer);
    write_atomically(path, |tmp| {
        image.write().to_file(tmp).map_err(|e| e.to_string())
    })
}

/// Reads a part EXR; the error is one line's cause (the caller names the file).
pub fn read_part_exr(path: &Path) -> Result<Part, String> {
    let bytes = std::fs::read(path).map_err(|e| format!("cannot read file: {e}"))?;
    std::panic::catch_unwind(|| decode_part(&bytes))
        .map_err(|_| "the EXR decoder panicked: corrupt file".to_string())?
}

/// [`read_part_exr`] of bytes in memory, without the panic guard.
fn decode_part(bytes: &[u8]) -> Result<Part, String> {
    // The header first: the metadata and the size are checked before any pixel is decoded.
    let meta_data = MetaData::read_from_buffered(Cursor::new(bytes), false)
        .map_err(|e| format!("not a readable EXR file: {e}"))?;
    let header = meta_data
        .headers
        .first()
        .ok_or_else(|| "the EXR file has no layer".to_string())?;
    // A single-layer file does not tell image from layer attributes; look at both.
    let key = Text::from(META_ATTRIBUTE);
    let found = header
        .shared_attributes
        .other
        .get(&key)
        .or_else(|| header.own_attributes.other.get(&key));
    let text = match found {
        Some(AttributeValue::Text(t)) => t.to_string(),
        _ => {
            return Err(format!(
                "not a part of a split render (no `{META_ATTRIBUTE}` attribute; render parts \
                 with --frame-range or --region)"
            ))
        }
    };
    let meta: PartMeta =
        serde_json::from_str(&text).map_err(|e| format!("bad `{META_ATTRIBUTE}`: {e}"))?;
    if meta.format != FORMAT {
        return Err(format!(
            "part format {} (this tessera reads {FORMAT})",
            meta.format
        ));
    }
    let [x0, y0, x1, y1] = meta.region;
    let pixels = u64::from(meta.width) * u64::from(meta.height);
    if x0 >= x1 || y0 >= y1 || x1 > meta.width || y1 > meta.height || pixels > 1 << 28 {
        return Err(format!(
            "region {x0},{y0},{x1},{y1} does not fit the {}x{} image",
            meta.width, meta.height
        ));
    }
    let size = header.layer_size;
    let position = header.own_attributes.layer_position;
    if size != Vec2((x1 - x0) as usize, (y1 - y0) as usize)
        || position != Vec2(x0 as i32, y0 as i32)
    {
        return Err(format!(
            "the data window ({}x{} at {},{}) is not the region {x0},{y0},{x1},{y1}",
            size.0, size.1, position.0, position.1
        ));
    }
    let image = read()
        .no_deep_data()
        .largest_resolution_level()
        .all_channels()
        .first_valid_layer()
        .all_attributes()
        .non_parallel()
        .from_buffered(Cursor::new(bytes))
        .map_err(|e| format!("corrupt EXR file: {e}"))?;
    let layer = &image.layer_data;
    let count = size.0 * size.1;
    let channel = |name: &str| {
        layer
            .channel_data
            .list
            .iter()
            .find(|c| c.name.eq(name))
            .filter(|c| c.sample_data.len() == count)
            .ok_or_else(|| format!("channel `{name}` is missing"))
    };
    let u32s = |name: &str| -> Result<Vec<u32>, String> {
        match &channel(name)?.sample_data {
            FlatSamples::U32(v) => Ok(v.clone()),
            _ => Err(format!("channel `{name}` is not u32")),
        }
    };
    let counts = u32s("samples")?;
    let halves: Vec<Vec<u32>> = SUM_CHANNELS
        .iter()
        .map(|&n| u32s(n))
        .collect::<Result<_, _>>()?;
    let sums = (0..count)
        .map(|i| {
            [0, 1, 2].map(|c| {
                f64::from_bits(u64::from(halves[2 * c][i]) << 32 | u64::from(halves[2 * c + 1][i]))
            })
        })
        .collect();
    let known = ["R", "G", "B", "samples"];
    let extra = layer
        .channel_data
        .list
        .iter()
        .filter(|c| {
            let n = c.name.to_string();
            !known.contains(&n.as_str()) && !SUM_CHANNELS.contains(&n.as_str())
        })
        .map(|c| (c.name.to_string(), c.sample_data.values_as_f32().collect()))
        .collect();
    Ok(Part {
        meta,
        sums,
        counts,
        extra,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_part_round_trips_its_exact_sums_region_and_metadata() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("p.exr");
        let mut fb = Framebuffer::new(70, 40);
        // Sums whose low bits an f32 would lose.
        for (i, x) in (0..70).enumerate() {
            fb.set_pixel(x, 35, [0.1 + i as f32 * 1e-3, 1.0 / 3.0, 7.0], 3 + i as u32);
        }
        let meta = PartMeta {
            format: FORMAT,
            identity: vec![("scene".into(), "caf\u{e9} \u{1F600}".into())],
            width: 70,
            height: 40,
            frames: [3, 9],
            render_frames: 9,
            region: [32, 32, 70, 40],
            complete: true,
            converged: false,
            seconds: 1.5,
            rays_primary: 10,
            rays_total: 20,
        };
        write_part_exr(&path, &fb, &[], &meta).unwrap();
        let part = read_part_exr(&path).unwrap();
        assert_eq!(part.meta, meta);
        assert_eq!(part.counts.len(), 38 * 8);
        for (j, x) in (32..70u32).enumerate() {
            let i = (35 * 70 + x) as usize;
            let k = 3 * 38 + j;
            assert_eq!(part.counts[k], fb.sample_counts()[i]);
            assert_eq!(
                part.sums[k].map(f64::to_bits),
                fb.sums()[i].map(f64::to_bits)
            );
        }
        // The ordinary reader sees the region's colours.
        let plain = crate::film::exr::read_exr(&path).unwrap();
        assert_eq!((plain.width, plain.height), (38, 8));
        // A plain EXR is not a part.
        crate::film::output::write_exr(&path, &fb).unwrap();
        assert!(read_part_exr(&path).unwrap_err().contains("tessera.part"));
    }
}
