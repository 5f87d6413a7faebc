//! Provides `tessera merge`: the parts of a split render (`render --frame-range` /
//! `--region`, film/part.rs) back into the image of the single render (docs/farm.md).
//!
//! Every part must be of the same render (the identity: scene and its files hash, resolution,
//! seed, chain, parameters; the first differing key is the error), the regions must tile the
//! image without overlap, and the frame ranges of each region must follow each other from
//! frame 0 to the render's end without overlap or gap. Regions are pasted; the f64 sums of a
//! region's frame ranges are added in frame order (whatever the order of the arguments) and
//! divided once, as the framebuffer does. The output is itself a part covering the union, so
//! merged files merge further.

use std::path::PathBuf;
use std::time::Instant;

use serde_json::json;

use super::outputs::{self, Output};
use super::CliError;
use crate::film::aov::AovImage;
use crate::film::part::{self, Part, PartMeta, FORMAT};
use crate::film::{output, Framebuffer};

/// Arguments of `tessera merge`.
#[derive(clap::Args, Debug, Clone)]
pub struct MergeArgs {
    /// The parts (EXR files written by `render --frame-range` or `--region`).
    #[arg(value_name = "PART.exr", required = true)]
    pub parts: Vec<PathBuf>,
    /// The merged EXR (itself a part of the whole range and image).
    #[arg(long, value_name = "FILE.exr", required = true)]
    pub out: PathBuf,
    /// PNG preview of the merged image (sRGB).
    #[arg(long, value_name = "FILE.png")]
    pub png: Option<PathBuf>,
    /// Stats JSON: the parts, their ranges and regions, summed rays and seconds.
    #[arg(long, value_name = "FILE.json")]
    pub stats: Option<PathBuf>,
    /// No summary line.
    #[arg(long)]
    pub quiet: bool,
}

/// A part with its file name, for messages.
struct Named {
    path: PathBuf,
    part: Part,
}

impl Named {
    fn name(&self) -> String {
        self.path.display().to_string()
    }
}

fn overlaps(a: [u32; 4], b: [u32; 4]) -> bool {
    a[0] < b[2] && b[0] < a[2] && a[1] < b[3] && b[1] < a[3]
}

/// A region `[x0, y0, x1, y1]` and the indices of the parts that cover it.
type RegionParts = ([u32; 4], Vec<usize>);

/// The regions of `parts` (each once, in order of first appearance) with the indices of their
/// parts sorted by first frame; refuses overlapping regions and uncovered pixels.
fn regions(parts: &[Named], (w, h): (u32, u32)) -> Result<Vec<RegionParts>, String> {
    let mut groups: Vec<RegionParts> = Vec::new();
    for (i, p) in parts.iter().enumerate() {
        let r = p.part.meta.region;
        match groups.iter_mut().find(|(g, _)| *g == r) {
            Some((_, members)) => members.push(i),
            None => {
                if let Some((g, members)) = groups.iter().find(|(g, _)| overlaps(*g, r)) {
                    return Err(format!(
                        "{}: region {} overlaps region {} of {}",
                        p.name(),
                        super::split::region_text(r),
                        super::split::region_text(*g),
                        parts[members[0]].name()
                    ));
                }
                groups.push((r, vec![i]));
            }
        }
    }
    let area: u64 = groups
        .iter()
        .map(|(r, _)| u64::from(r[2] - r[0]) * u64::from(r[3] - r[1]))
        .sum();
    if area != u64::from(w) * u64::from(h) {
        // Regions are tile-aligned: the first uncovered pixel is at a tile corner or at the
        // border of a region.
        let mut xs: Vec<u32> = groups.iter().flat_map(|(r, _)| [r[0], r[2]]).collect();
        let mut ys: Vec<u32> = groups.iter().flat_map(|(r, _)| [r[1], r[3]]).collect();
        xs.push(0);
        ys.push(0);
        let covered = |x: u32, y: u32| {
            groups
                .iter()
                .any(|(r, _)| x >= r[0] && x < r[2] && y >= r[1] && y < r[3])
        };
        ys.sort_unstable();
        xs.sort_unstable();
        let hole = ys
            .iter()
            .filter(|&&y| y < h)
            .flat_map(|&y| xs.iter().filter(|&&x| x < w).map(move |&x| (x, y)))
            .find(|&(x, y)| !covered(x, y))
            .unwrap_or((0, 0));
        return Err(format!(
            "missing region: pixel {},{} of the {w}x{h} image is in no part",
            hole.0, hole.1
        ));
    }
    for (_, members) in &mut groups {
        members.sort_by_key(|&i| parts[i].part.meta.frames[0]);
    }
    Ok(groups)
}

/// Checks that the frame ranges of one region follow each other from 0 to `end` (or to a
/// converged part's end); returns the region's last frame.
fn check_frames(parts: &[Named], members: &[usize], end: u32) -> Result<u32, String> {
    let region = super::split::region_text(parts[members[0]].part.meta.region);
    let mut at = 0u32;
    let mut last: Option<&Named> = None;
    for &i in members {
        let p = &parts[i];
        let [a, b] = p.part.meta.frames;
        if a < at {
            let prev = last.map(Named::name).unwrap_or_default();
            return Err(format!(
                "{}: frames {a}..{b} overlap frames ..{at} of {prev} (region {region})",
                p.name()
            ));
        }
        if a > at {
            return Err(format!(
                "missing range: frames {at}..{a} of region {region} are in no part (before {})",
                p.name()
            ));
        }
        at = b;
        last = Some(p);
    }
    let converged = last.is_some_and(|p| p.part.meta.converged);
    if at < end && !converged {
        let after = last.map(Named::name).unwrap_or_default();
        return Err(format!(
            "missing range: frames {at}..{end} of region {region} are in no part (after \
             {after}; the render has {end} frames)"
        ));
    }
    Ok(at)
}

/// The AOV layers of single-range regions, pasted into whole-image AOVs; `None` (with the
/// reason) when the parts do not all carry the same layers or a region has several ranges.
fn paste_aovs(
    parts: &[Named],
    groups: &[([u32; 4], Vec<usize>)],
    (w, h): (u32, u32),
) -> Result<Vec<AovImage>, &'static str> {
    let names: Vec<&String> = parts[0].part.extra.iter().map(|(n, _)| n).collect();
    if names.is_empty() {
        return Ok(Vec::new());
    }
    if groups.iter().any(|(_, m)| m.len() > 1) {
        return Err("AOV layers of frame ranges cannot be combined");
    }
    if parts.iter().any(|p| {
        p.part
            .extra
            .iter()
            .map(|(n, _)| n)
            .ne(names.iter().copied())
    }) {
        return Err("the parts carry different AOV layers");
    }
    // Channel `layer.c`: grouped by layer, channels in the order the file lists them.
    let mut images: Vec<AovImage> = Vec::new();
    let mut slots = Vec::new();
    for name in &names {
        let (layer, channel) = name.rsplit_once('.').unwrap_or(("aov", name.as_str()));
        let k = match images.iter().position(|a| a.name == layer) {
            Some(k) => k,
            None => {
                images.push(AovImage {
                    name: layer.to_string(),
                    plugin: String::new(),
                    meaning: tessera_sdk::abi::AovMeaning::DATA,
                    channels: Vec::new(),
                    data: Vec::new(),
                });
                images.len() - 1
            }
        };
        images[k].channels.push(channel.to_string());
        slots.push((k, images[k].channels.len() - 1));
    }
    for a in &mut images {
        a.data = vec![0.0; (w * h) as usize * a.channels.len()];
    }
    for p in parts {
        let [x0, y0, x1, _] = p.part.meta.region;
        let rw = (x1 - x0) as usize;
        for (c, (_, values)) in p.part.extra.iter().enumerate() {
            let (k, ch) = slots[c];
            let n = images[k].channels.len();
            for (j, v) in values.iter().enumerate() {
                let (x, y) = (x0 as usize + j % rw, y0 as usize + j / rw);
                images[k].data[(y * w as usize + x) * n + ch] = *v;
            }
        }
    }
    Ok(images)
}

/// Runs `tessera merge`.
pub fn run(args: MergeArgs) -> Result<(), CliError> {
    let t = Instant::now();
    let plan = output_plan(&args)?;
    let parts = read_parts(&args.parts)?;
    let size = check_same_render(&parts)?;
    let (groups, end, last_frame) = check_coverage(&parts, size)?;
    let fb = add_sums(&parts, &groups, size)?;
    let aovs = match paste_aovs(&parts, &groups, size) {
        Ok(a) => a,
        Err(why) => {
            if !args.quiet {
                eprintln!("warning: merge: AOV layers left out: {why}");
            }
            Vec::new()
        }
    };
    let meta = merged_meta(&parts, size, last_frame, end);
    let stats = stats_json(&parts, &groups, &fb, &meta, t);
    write_outputs(&plan, &fb, &aovs, &meta, &stats)?;
    if !args.quiet {
        eprintln!(
            "tessera merge: {} parts ({} regions), {}x{}, frames 0..{last_frame} -> {}",
            parts.len(),
            groups.len(),
            size.0,
            size.1,
            plan.iter()
                .map(|o| o.path.display().to_string())
                .collect::<Vec<_>>()
                .join(", ")
        );
    }
    Ok(())
}

/// A merge error: the parts do not fit together.
fn merge_error(e: String) -> CliError {
    CliError::input(format!("merge: {e}"))
}

/// The outputs to write (`--out`, then `--png` and `--stats` when given), checked to be
/// writable and to be none of the parts.
fn output_plan(args: &MergeArgs) -> Result<Vec<Output>, CliError> {
    let mut plan = vec![Output {
        flag: "--out",
        path: args.out.clone(),
    }];
    for (flag, p) in [("--png", &args.png), ("--stats", &args.stats)] {
        if let Some(p) = p {
            plan.push(Output {
                flag,
                path: p.clone(),
            });
        }
    }
    outputs::check_all(&plan)?;
    for o in &plan {
        if let Some(p) = args.parts.iter().find(|p| outputs::same_file(p, &o.path)) {
            return Err(CliError::input(format!(
                "{} {}: is also a part to merge ({})",
                o.flag,
                o.path.display(),
                p.display()
            )));
        }
    }
    Ok(plan)
}

/// Reads the part EXRs, in the order given.
fn read_parts(paths: &[PathBuf]) -> Result<Vec<Named>, CliError> {
    let mut parts = Vec::with_capacity(paths.len());
    for path in paths {
        let part = part::read_part_exr(path)
            .map_err(|e| CliError::input(format!("{}: {e}", path.display())))?;
        parts.push(Named {
            path: path.clone(),
            part,
        });
    }
    Ok(parts)
}

/// Checks that every part is of the first one's render (the same identity and image size);
/// returns that size.
fn check_same_render(parts: &[Named]) -> Result<(u32, u32), CliError> {
    let first = &parts[0];
    let size = (first.part.meta.width, first.part.meta.height);
    for p in &parts[1..] {
        let m = &p.part.meta;
        if let Some((key, was, is)) =
            crate::chain::checkpoint::first_mismatch(&first.part.meta.identity, &m.identity)
        {
            return Err(CliError::input(format!(
                "{}: a part of another render than {}: {key} is `{is}`, not `{was}`",
                p.name(),
                first.name()
            )));
        }
        if (m.width, m.height) != size {
            return Err(CliError::input(format!(
                "{}: the image is {}x{}, not {}x{} as in {}",
                p.name(),
                m.width,
                m.height,
                size.0,
                size.1,
                first.name()
            )));
        }
    }
    Ok(size)
}

/// Checks that the regions tile the image and each region's frame ranges run from 0 to the
/// render's end; returns the regions with their parts, that end, and the last frame merged.
fn check_coverage(
    parts: &[Named],
    size: (u32, u32),
) -> Result<(Vec<RegionParts>, u32, u32), CliError> {
    let groups = regions(parts, size).map_err(merge_error)?;
    let end = parts
        .iter()
        .map(|p| p.part.meta.render_frames.max(p.part.meta.frames[1]))
        .max()
        .unwrap_or(0);
    let mut last_frame = 0;
    for (_, members) in &groups {
        last_frame = last_frame.max(check_frames(parts, members, end).map_err(merge_error)?);
    }
    Ok((groups, end, last_frame))
}

/// The merged framebuffer: regions pasted, the f64 sums and counts of a region's frame ranges
/// added in frame order (`regions` sorts a region's parts so), divided once.
fn add_sums(
    parts: &[Named],
    groups: &[RegionParts],
    (w, h): (u32, u32),
) -> Result<Framebuffer, CliError> {
    let n = w as usize * h as usize;
    let mut sums = vec![[0.0f64; 3]; n];
    let mut counts = vec![0u32; n];
    for (r, members) in groups {
        let rw = (r[2] - r[0]) as usize;
        for &i in members {
            let p = &parts[i].part;
            for (j, (s, &c)) in p.sums.iter().zip(&p.counts).enumerate() {
                let (x, y) = (r[0] as usize + j % rw, r[1] as usize + j / rw);
                let k = y * w as usize + x;
                counts[k] = counts[k].checked_add(c).ok_or_else(|| {
                    merge_error(format!("{}: sample counts overflow", parts[i].name()))
                })?;
                for (acc, v) in sums[k].iter_mut().zip(s) {
                    *acc += v;
                }
            }
        }
    }
    Framebuffer::from_sums(w, h, sums, counts)
        .ok_or_else(|| CliError::runtime("merge: internal error: framebuffer size"))
}

/// The merged part's metadata: the whole image and frames `0..last_frame` of a render of
/// `end` frames, complete and converged when every part is, seconds and rays summed.
fn merged_meta(parts: &[Named], (w, h): (u32, u32), last_frame: u32, end: u32) -> PartMeta {
    PartMeta {
        format: FORMAT,
        identity: parts[0].part.meta.identity.clone(),
        width: w,
        height: h,
        frames: [0, last_frame],
        render_frames: end,
        region: [0, 0, w, h],
        complete: parts.iter().all(|p| p.part.meta.complete),
        converged: parts.iter().all(|p| p.part.meta.converged),
        seconds: parts.iter().map(|p| p.part.meta.seconds).sum(),
        rays_primary: parts.iter().map(|p| p.part.meta.rays_primary).sum(),
        rays_total: parts.iter().map(|p| p.part.meta.rays_total).sum(),
    }
}

/// The `--stats` JSON: every part with its range, region and cost, and the merged totals;
/// `merge_seconds` counts from `t`.
fn stats_json(
    parts: &[Named],
    groups: &[RegionParts],
    fb: &Framebuffer,
    meta: &PartMeta,
    t: Instant,
) -> serde_json::Value {
    json!({
        "merged": parts.iter().map(|p| json!({
            "file": p.name(),
            "frame_range": p.part.meta.frames,
            "region": p.part.meta.region,
            "complete": p.part.meta.complete,
            "converged": p.part.meta.converged,
            "seconds": p.part.meta.seconds,
            "rays_primary": p.part.meta.rays_primary,
            "rays_total": p.part.meta.rays_total,
        })).collect::<Vec<_>>(),
        "parts": parts.len(),
        "regions": groups.len(),
        "resolution": [meta.width, meta.height],
        "frames": meta.frames[1],
        "render_frames": meta.render_frames,
        "samples": fb.sample_counts().iter().map(|&c| u64::from(c)).sum::<u64>(),
        "identity": meta.identity.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<_, _>>(),
        "part_seconds": meta.seconds,
        "rays_primary": meta.rays_primary,
        "rays_total": meta.rays_total,
        "merge_seconds": t.elapsed().as_secs_f64(),
    })
}

/// Writes the outputs in the order planned: the merged part EXR, the PNG, the stats.
fn write_outputs(
    plan: &[Output],
    fb: &Framebuffer,
    aovs: &[AovImage],
    meta: &PartMeta,
    stats: &serde_json::Value,
) -> Result<(), CliError> {
    for o in plan {
        let result = match o.flag {
            "--out" => part::write_part_exr(&o.path, fb, aovs, meta),
            "--png" => output::write_png(&o.path, fb),
            _ => output::write_text(
                &o.path,
                &serde_json::to_string_pretty(stats).map_err(CliError::runtime)?,
            ),
        };
        result.map_err(|e| CliError::runtime(format!("{} {e}", o.flag)))?;
    }
    Ok(())
}
