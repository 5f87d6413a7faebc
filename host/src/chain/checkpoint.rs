//! Provides the checkpoint file: everything an exact resume needs, written atomically.
//!
//! A checkpoint holds the render's identity (scene and mesh file hashes, plugin names and
//! versions, parameter values, seed, resolution: see `cli::resume`), the command-line settings
//! that recreate it, the progress at a frame
//! boundary ([`Progress`]), the framebuffer's exact f64 sums and sample counts, and the bytes of
//! every stage's shared buffers. The sampler is a pure function of (seed, pixel, frame,
//! dimension), so continuing from this state renders exactly what the uninterrupted render
//! would have rendered.
//!
//! Layout, version 1, all integers little-endian:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `TESSCKPT` |
//! | 8 | 4 | format version (1) |
//! | 12 | 4 | reserved, 0 |
//! | 16 | 8 | payload length L |
//! | 24 | L | payload |
//! | 24 + L | 8 | [`hash64`](super::hash) of bytes 0 .. 24 + L |
//!
//! Payload, in order:
//! - identity and settings: each a u32 count of (key, value) strings, a string being a u32
//!   length and UTF-8 bytes;
//! - progress: u32 frames, epoch, epoch_frames; u64 rays_primary, rays_secondary,
//!   nan_samples; u32 resets; u8 converged; u64 count and that many u64 active pixels;
//! - framebuffer: u32 width, height; width x height x 3 f64 sums; width x height u32 counts;
//! - buffers: u32 count, each a name string, u32 element size, u64 element count and the bytes.
//!
//! The file is written to a temporary file beside the target, fsynced, renamed over the target,
//! and the directory is fsynced: a crash or `kill -9` at any moment leaves either the previous
//! checkpoint or the new one, never a mixture. A symbolic link, device or FIFO stays what it is
//! (film/write.rs).

use std::fs::File;
use std::io::Write;
use std::path::Path;

use super::hash::{hash64, Hasher64};
use super::services::BufferView;
use super::Progress;
use crate::film::{Framebuffer, MAX_PIXELS};

/// The framebuffer part of a checkpoint, borrowed from a live framebuffer or from a copy being
/// written in the background.
#[derive(Debug, Clone, Copy)]
pub struct Pixels<'a> {
    /// Width.
    pub width: u32,
    /// Height.
    pub height: u32,
    /// Per-pixel f64 sums, row-major.
    pub sums: &'a [[f64; 3]],
    /// Per-pixel sample counts, row-major.
    pub counts: &'a [u32],
}

impl<'a> Pixels<'a> {
    /// The pixels of `fb`.
    pub fn of(fb: &'a Framebuffer) -> Self {
        Pixels {
            width: fb.width(),
            height: fb.height(),
            sums: fb.sums(),
            counts: fb.sample_counts(),
        }
    }
}

/// The file's first bytes.
pub const MAGIC: &[u8; 8] = b"TESSCKPT";
/// The format version this host writes and reads.
pub const VERSION: u32 = 1;
/// Header bytes before the payload.
const HEADER: usize = 24;

/// Why a checkpoint could not be written or read. One line naming the file.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct CheckpointError {
    /// The file.
    pub path: String,
    /// The cause.
    pub message: String,
}

fn err(path: &Path, message: impl std::fmt::Display) -> CheckpointError {
    CheckpointError {
        path: path.display().to_string(),
        message: message.to_string(),
    }
}

/// A checkpoint read back.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// (key, value) pairs naming the render; compared with [`first_mismatch`].
    pub identity: Vec<(String, String)>,
    /// (key, value) pairs of the command line that recreates the render (`cli::resume`).
    pub settings: Vec<(String, String)>,
    /// Frame counters and statistics so far.
    pub progress: Progress,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Per-pixel f64 sums, row-major.
    pub sums: Vec<[f64; 3]>,
    /// Per-pixel sample counts, row-major.
    pub counts: Vec<u32>,
    /// Every shared buffer: (name, element size, count, bytes).
    pub buffers: Vec<(String, u32, u64, Vec<u8>)>,
}

/// Owned shared buffers, (name, element size, count, bytes), as views.
pub fn buffer_views(buffers: &[(String, u32, u64, Vec<u8>)]) -> Vec<BufferView<'_>> {
    buffers
        .iter()
        .map(|(name, elem_size, count, bytes)| BufferView {
            name,
            elem_size: *elem_size,
            count: *count,
            bytes,
        })
        .collect()
}

impl Checkpoint {
    /// The buffers as views, for [`super::services::SharedBuffers::restore`].
    pub fn buffer_views(&self) -> Vec<BufferView<'_>> {
        buffer_views(&self.buffers)
    }

    /// The value of identity key `key`.
    pub fn identity_value(&self, key: &str) -> Option<&str> {
        self.identity
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
    }
}

/// The first identity key whose value differs between a checkpoint (`saved`) and this render
/// (`now`): (key, saved value, current value). A key missing on one side counts as differing.
pub fn first_mismatch(
    saved: &[(String, String)],
    now: &[(String, String)],
) -> Option<(String, String, String)> {
    let get = |list: &[(String, String)], key: &str| {
        list.iter()
            .find(|(k, _)| k == key)
            .map_or_else(|| "(none)".to_string(), |(_, v)| v.clone())
    };
    now.iter()
        .map(|(k, _)| k)
        .chain(saved.iter().map(|(k, _)| k))
        .find_map(|k| {
            let (a, b) = (get(saved, k), get(now, k));
            (a != b).then(|| (k.clone(), a, b))
        })
}

fn string_len(s: &str) -> u64 {
    4 + s.len() as u64
}

/// Bytes of the payload, computed from the parts so the header can carry it before the
/// payload is streamed.
fn payload_len(
    identity: &[(String, String)],
    settings: &[(String, String)],
    progress: &Progress,
    fb: Pixels<'_>,
    buffers: &[BufferView<'_>],
) -> u64 {
    let pixels = u64::from(fb.width) * u64::from(fb.height);
    let list_len = |l: &[(String, String)]| {
        4 + l
            .iter()
            .map(|(k, v)| string_len(k) + string_len(v))
            .sum::<u64>()
    };
    let identity_len = list_len(identity) + list_len(settings);
    let progress_len = 12 + 24 + 4 + 1 + 8 + 8 * progress.active_pixels.len() as u64;
    let fb_len = 8 + pixels * (24 + 4);
    let buffers_len: u64 = 4 + buffers
        .iter()
        .map(|b| string_len(b.name) + 4 + 8 + b.bytes.len() as u64)
        .sum::<u64>();
    identity_len + progress_len + fb_len + buffers_len
}

/// Streams bytes to a file through a 1 MiB staging buffer, hashing them on the way.
struct Sink {
    file: File,
    staged: Vec<u8>,
    hasher: Hasher64,
    written: u64,
}

impl Sink {
    const CHUNK: usize = 1 << 20;

    fn put(&mut self, bytes: &[u8]) -> std::io::Result<()> {
        self.staged.extend_from_slice(bytes);
        self.written += bytes.len() as u64;
        if self.staged.len() >= Self::CHUNK {
            self.flush()?;
        }
        Ok(())
    }

    fn put_str(&mut self, s: &str) -> std::io::Result<()> {
        self.put(&(s.len() as u32).to_le_bytes())?;
        self.put(s.as_bytes())
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.hasher.update(&self.staged);
        self.file.write_all(&self.staged)?;
        self.staged.clear();
        Ok(())
    }
}

/// Writes a checkpoint of the render state atomically (see the module docs); returns its size
/// in bytes.
pub fn write(
    path: &Path,
    identity: &[(String, String)],
    settings: &[(String, String)],
    progress: &Progress,
    fb: Pixels<'_>,
    buffers: &[BufferView<'_>],
) -> Result<u64, CheckpointError> {
    let mut size = 0;
    crate::film::write::write_replacing(path, crate::film::write::Durability::Synced, |tmp| {
        size = write_file(tmp, [identity, settings], progress, fb, buffers)
            .map_err(|e| e.to_string())?;
        Ok(())
    })
    .map_err(|e| err(path, e))?;
    Ok(size)
}

fn write_file(
    tmp: &Path,
    lists: [&[(String, String)]; 2],
    progress: &Progress,
    fb: Pixels<'_>,
    buffers: &[BufferView<'_>],
) -> std::io::Result<u64> {
    let len = payload_len(lists[0], lists[1], progress, fb, buffers);
    let mut s = Sink {
        file: File::create(tmp)?,
        staged: Vec::with_capacity(Sink::CHUNK + 4096),
        hasher: Hasher64::default(),
        written: 0,
    };
    s.put(MAGIC)?;
    s.put(&VERSION.to_le_bytes())?;
    s.put(&0u32.to_le_bytes())?;
    s.put(&len.to_le_bytes())?;

    for list in lists {
        s.put(&(list.len() as u32).to_le_bytes())?;
        for (k, v) in list {
            s.put_str(k)?;
            s.put_str(v)?;
        }
    }
    let p = progress;
    for v in [p.frames, p.epoch, p.epoch_frames] {
        s.put(&v.to_le_bytes())?;
    }
    for v in [p.rays_primary, p.rays_secondary, p.nan_samples] {
        s.put(&v.to_le_bytes())?;
    }
    s.put(&p.resets.to_le_bytes())?;
    s.put(&[u8::from(p.converged)])?;
    s.put(&(p.active_pixels.len() as u64).to_le_bytes())?;
    for v in &p.active_pixels {
        s.put(&v.to_le_bytes())?;
    }

    s.put(&fb.width.to_le_bytes())?;
    s.put(&fb.height.to_le_bytes())?;
    if fb.sums.len() != fb.counts.len()
        || fb.sums.len() as u64 != u64::from(fb.width) * u64::from(fb.height)
    {
        return Err(std::io::Error::other(
            "internal: pixel arrays do not match the size",
        ));
    }
    for sum in fb.sums {
        for c in sum {
            s.put(&c.to_le_bytes())?;
        }
    }
    for count in fb.counts {
        s.put(&count.to_le_bytes())?;
    }

    s.put(&(buffers.len() as u32).to_le_bytes())?;
    for b in buffers {
        s.put_str(b.name)?;
        s.put(&b.elem_size.to_le_bytes())?;
        s.put(&b.count.to_le_bytes())?;
        s.put(b.bytes)?;
    }
    if s.written != HEADER as u64 + len {
        return Err(std::io::Error::other(format!(
            "internal: payload of {} bytes, header says {len}",
            s.written - HEADER as u64
        )));
    }
    s.flush()?;
    let checksum = s.hasher.finish();
    s.file.write_all(&checksum.to_le_bytes())?;
    s.file.sync_all()?;
    Ok(s.written + 8)
}

/// Bounds-checked little-endian reads of a payload.
struct Reader<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        let left = (self.bytes.len() - self.pos) as u64;
        if n > left {
            return Err(format!(
                "{what}: needs {n} bytes at payload offset {}, {left} left (corrupted)",
                self.pos
            ));
        }
        let s = &self.bytes[self.pos..self.pos + n as usize];
        self.pos += n as usize;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N as u64, what)?);
        Ok(a)
    }

    fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.array::<1>(what)?[0])
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }

    fn string(&mut self, what: &str) -> Result<String, String> {
        let n = self.u32(what)?;
        let b = self.take(u64::from(n), what)?;
        String::from_utf8(b.to_vec()).map_err(|_| format!("{what}: not UTF-8 (corrupted)"))
    }

    /// A count of items of `item_bytes` each that must fit in what is left, so a corrupted
    /// count cannot make the reader allocate more than the file holds.
    fn count(&mut self, n: u64, item_bytes: u64, what: &str) -> Result<usize, String> {
        let left = (self.bytes.len() - self.pos) as u64;
        if n.checked_mul(item_bytes).is_none_or(|b| b > left) {
            return Err(format!(
                "{what}: {n} items do not fit in the {left} bytes left (corrupted)"
            ));
        }
        Ok(n as usize)
    }
}

/// Reads and checks a checkpoint: magic, version, length and checksum first, then every field
/// with bounds checks. A damaged file is an error, never a panic.
pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|e| err(path, e))?;
    parse(&bytes).map_err(|m| err(path, m))
}

/// Parses the bytes of a checkpoint file (see [`read`]).
pub fn parse(bytes: &[u8]) -> Result<Checkpoint, String> {
    if bytes.len() < 8 || &bytes[..8] != MAGIC {
        return Err("not a tessera checkpoint (bad magic)".into());
    }
    if bytes.len() < HEADER + 8 {
        return Err(format!("truncated: {} bytes", bytes.len()));
    }
    let mut head = Reader { bytes, pos: 8 };
    let version = head.u32("version")?;
    if version != VERSION {
        return Err(format!(
            "checkpoint format version {version}; this tessera reads version {VERSION}"
        ));
    }
    let _reserved = head.u32("reserved")?;
    let len = head.u64("payload length")?;
    let expected = (HEADER as u64 + 8).checked_add(len);
    if expected != Some(bytes.len() as u64) {
        return Err(format!(
            "truncated or padded: the header announces {len} payload bytes, the file has {} \
             (expected {} bytes in all)",
            bytes.len() - HEADER - 8,
            expected.map_or_else(|| "more than 2^64".to_string(), |e| e.to_string())
        ));
    }
    let body_end = bytes.len() - 8;
    let mut sum = [0u8; 8];
    sum.copy_from_slice(&bytes[body_end..]);
    if hash64(&bytes[..body_end]) != u64::from_le_bytes(sum) {
        return Err("checksum mismatch (the file is corrupted)".into());
    }
    let mut r = Reader {
        bytes: &bytes[..body_end],
        pos: HEADER,
    };

    let mut list = |what: &str| -> Result<Vec<(String, String)>, String> {
        let n = r.u32(what)?;
        let n = r.count(u64::from(n), 8, what)?;
        let mut l = Vec::with_capacity(n);
        for _ in 0..n {
            let k = r.string(what)?;
            let v = r.string(what)?;
            l.push((k, v));
        }
        Ok(l)
    };
    let identity = list("identity")?;
    let settings = list("settings")?;
    let frames = r.u32("frames")?;
    let epoch = r.u32("epoch")?;
    let epoch_frames = r.u32("epoch frames")?;
    let rays_primary = r.u64("primary rays")?;
    let rays_secondary = r.u64("secondary rays")?;
    let nan_samples = r.u64("non-finite samples")?;
    let resets = r.u32("resets")?;
    let converged = match r.u8("converged")? {
        0 => false,
        1 => true,
        v => return Err(format!("converged flag {v} (corrupted)")),
    };
    let n = r.u64("active pixel count")?;
    let n = r.count(n, 8, "active pixels per frame")?;
    let mut active_pixels = Vec::with_capacity(n);
    for _ in 0..n {
        active_pixels.push(r.u64("active pixels")?);
    }
    if epoch_frames > frames || active_pixels.len() != frames as usize || resets != epoch {
        return Err(format!(
            "inconsistent progress: {frames} frames, {epoch_frames} in epoch {epoch}, {resets} \
             resets, {} per-frame counts (corrupted)",
            active_pixels.len()
        ));
    }
    let width = r.u32("width")?;
    let height = r.u32("height")?;
    let pixels = u64::from(width) * u64::from(height);
    if width == 0 || height == 0 || pixels > MAX_PIXELS {
        return Err(format!("resolution {width}x{height} (corrupted)"));
    }
    let n = r.count(pixels, 28, "framebuffer")?;
    let sum_bytes = r.take(pixels * 24, "sums")?;
    let sums: Vec<[f64; 3]> = sum_bytes
        .chunks_exact(24)
        .map(|px| {
            let c = |i: usize| {
                let mut b = [0u8; 8];
                b.copy_from_slice(&px[i * 8..i * 8 + 8]);
                f64::from_le_bytes(b)
            };
            [c(0), c(1), c(2)]
        })
        .collect();
    let counts: Vec<u32> = r
        .take(pixels * 4, "sample counts")?
        .chunks_exact(4)
        .map(|b| u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    debug_assert_eq!(sums.len(), n);

    let nb = r.u32("buffer count")?;
    let nb = r.count(u64::from(nb), 20, "buffers")?;
    let mut buffers = Vec::with_capacity(nb);
    for _ in 0..nb {
        let name = r.string("buffer name")?;
        let elem_size = r.u32("buffer element size")?;
        let count = r.u64("buffer element count")?;
        let len = u64::from(elem_size)
            .checked_mul(count)
            .ok_or_else(|| format!("buffer `{name}`: {count} x {elem_size} bytes (corrupted)"))?;
        let data = r.take(len, "buffer bytes")?.to_vec();
        buffers.push((name, elem_size, count, data));
    }
    if r.pos != r.bytes.len() {
        return Err(format!(
            "{} unread bytes after the last buffer (corrupted)",
            r.bytes.len() - r.pos
        ));
    }
    Ok(Checkpoint {
        identity,
        settings,
        progress: Progress {
            frames,
            epoch,
            epoch_frames,
            rays_primary,
            rays_secondary,
            nan_samples,
            resets,
            converged,
            active_pixels,
        },
        width,
        height,
        sums,
        counts,
        buffers,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::path::PathBuf;

    fn sample() -> (Vec<(String, String)>, Progress, Framebuffer, Vec<u8>) {
        let identity = vec![
            ("scene".to_string(), "default".to_string()),
            ("seed".to_string(), "7".to_string()),
        ];
        let progress = Progress {
            frames: 3,
            epoch: 0,
            epoch_frames: 3,
            rays_primary: 36,
            rays_secondary: 5,
            nan_samples: 0,
            resets: 0,
            converged: false,
            active_pixels: vec![12, 12, 12],
        };
        let sums = (0..12)
            .map(|i| [f64::from(i) * 0.1, 1e-300, -0.0])
            .collect();
        let fb = Framebuffer::from_sums(4, 3, sums, vec![3; 12]).unwrap();
        (identity, progress, fb, (0u8..=200).collect())
    }

    fn write_sample(dir: &Path) -> PathBuf {
        let (identity, progress, fb, buf) = sample();
        let views = [BufferView {
            name: "a.buf",
            elem_size: 1,
            count: buf.len() as u64,
            bytes: &buf,
        }];
        let path = dir.join("c.ckpt");
        let settings = vec![("frames".to_string(), "9".to_string())];
        let size = write(
            &path,
            &identity,
            &settings,
            &progress,
            Pixels::of(&fb),
            &views,
        )
        .unwrap();
        assert_eq!(size, std::fs::metadata(&path).unwrap().len());
        path
    }

    #[test]
    fn round_trip_keeps_every_bit_and_leaves_no_temporary_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = write_sample(dir.path());
        let c = read(&path).unwrap();
        let (identity, progress, fb, buf) = sample();
        assert_eq!(c.identity, identity);
        assert_eq!(c.settings, vec![("frames".to_string(), "9".to_string())]);
        assert_eq!(c.progress, progress);
        assert_eq!((c.width, c.height), (4, 3));
        let bits =
            |s: &[[f64; 3]]| -> Vec<u64> { s.iter().flatten().map(|v| v.to_bits()).collect() };
        assert_eq!(bits(&c.sums), bits(fb.sums()));
        assert_eq!(c.counts, fb.sample_counts());
        assert_eq!(c.buffers, vec![("a.buf".to_string(), 1, 201, buf)]);
        assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    }

    #[test]
    fn every_truncation_and_every_byte_flip_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let bytes = std::fs::read(write_sample(dir.path())).unwrap();
        for len in 0..bytes.len() {
            assert!(parse(&bytes[..len]).is_err(), "truncated to {len}");
        }
        for i in 0..bytes.len() {
            let mut b = bytes.clone();
            b[i] ^= 0x5a;
            assert!(parse(&b).is_err(), "byte {i} flipped");
        }
    }

    #[test]
    fn identity_mismatch_names_the_first_differing_key() {
        let a = vec![
            ("scene".to_string(), "x".to_string()),
            ("seed".to_string(), "1".to_string()),
        ];
        assert_eq!(first_mismatch(&a, &a), None);
        let mut b = a.clone();
        b[1].1 = "2".into();
        assert_eq!(
            first_mismatch(&a, &b),
            Some(("seed".into(), "1".into(), "2".into()))
        );
        assert_eq!(
            first_mismatch(&a[..1], &a),
            Some(("seed".into(), "(none)".into(), "1".into()))
        );
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
            let _ = parse(&bytes);
        }

        #[test]
        fn damaged_checkpoints_are_refused(
            cut in 0usize..2000,
            flips in proptest::collection::vec((0usize..2000, 1u8..=255), 0..4),
        ) {
            let dir = tempfile::tempdir().unwrap();
            let good = std::fs::read(write_sample(dir.path())).unwrap();
            let mut b = good.clone();
            for (i, x) in &flips {
                let i = i % b.len();
                b[i] ^= x;
            }
            b.truncate(cut.min(b.len()));
            if b != good {
                prop_assert!(parse(&b).is_err());
            }
        }

        #[test]
        fn a_valid_header_over_random_payload_never_panics(
            payload in proptest::collection::vec(any::<u8>(), 0..400),
        ) {
            // A correct checksum over garbage: the field reader's bounds checks must hold.
            let mut b = Vec::new();
            b.extend_from_slice(MAGIC);
            b.extend_from_slice(&VERSION.to_le_bytes());
            b.extend_from_slice(&0u32.to_le_bytes());
            b.extend_from_slice(&(payload.len() as u64).to_le_bytes());
            b.extend_from_slice(&payload);
            let h = hash64(&b);
            b.extend_from_slice(&h.to_le_bytes());
            let _ = parse(&b);
        }
    }
}
