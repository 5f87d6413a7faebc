//! Provides the part of a split render that `tessera render` does (docs/farm.md):
//! `--frame-range A..B` renders frames A to B-1 of the render, `--region X0,Y0,X1,Y1` a
//! tile-aligned rectangle of it at the full image's camera. The part's EXR keeps the exact
//! per-pixel sums (film/part.rs) so `tessera merge` rebuilds the single render.
//!
//! Frames can be rendered apart only when no stage carries per-pixel state from frame to
//! frame: the sampler is a pure hash of (seed, pixel, frame, dimension), so frame A of a
//! part is frame A of the single render. A RayGeneration that deactivates pixels (emits NULL
//! rays: the adaptive chains) decides frame f from frames 0..f, so its renders split by region
//! only. Its neighbour guard (thesis 7.3) reads the masks of the pixels next to a tile, so a
//! region renders a halo of `--region-halo` tiles (default 1 for such chains) around itself and
//! discards it: the region's border pixels then see neighbours that were rendered, as in the
//! single render.

use serde_json::json;
use tessera_sdk::abi::TILE_SIZE;

use super::render::RenderArgs;
use super::CliError;
use crate::chain::{Progress, TileGrid};
use crate::film::part::{PartMeta, FORMAT};

/// Parses `--frame-range A..B` (frames A to B-1, A < B).
pub fn parse_frame_range(s: &str) -> Result<(u32, u32), String> {
    let bad = || format!("`{s}` is not FIRST..END (frames FIRST to END-1, e.g. 0..64)");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let a: u32 = a.trim().parse().map_err(|_| bad())?;
    let b: u32 = b.trim().parse().map_err(|_| bad())?;
    if a >= b {
        return Err(format!(
            "`{s}`: the range is empty (FIRST must be below END)"
        ));
    }
    Ok((a, b))
}

/// Parses `--region X0,Y0,X1,Y1` (pixels, X1 and Y1 exclusive); the image checks come later.
pub fn parse_region(s: &str) -> Result<[u32; 4], String> {
    let bad = || format!("`{s}` is not X0,Y0,X1,Y1 (pixels; X1 and Y1 exclusive)");
    let v: Vec<u32> = s
        .split(',')
        .map(|t| t.trim().parse::<u32>())
        .collect::<Result<_, _>>()
        .map_err(|_| bad())?;
    let [x0, y0, x1, y1] = v.as_slice() else {
        return Err(bad());
    };
    if x0 >= x1 || y0 >= y1 {
        return Err(format!("`{s}`: the region is empty (X0 < X1 and Y0 < Y1)"));
    }
    Ok([*x0, *y0, *x1, *y1])
}

/// The region as `X0,Y0,X1,Y1`.
pub fn region_text(r: [u32; 4]) -> String {
    format!("{},{},{},{}", r[0], r[1], r[2], r[3])
}

/// What this render is a part of, checked against the image and the chain.
#[derive(Debug, Clone)]
pub struct Split {
    /// Frames `[first, end)` when the render is a frame range.
    pub frames: Option<(u32, u32)>,
    /// Frames of the whole render (the `--frames` target).
    pub render_frames: u32,
    /// The pixels the part holds.
    pub region: [u32; 4],
    /// The region grown by the halo: the pixels rendered.
    pub rendered: [u32; 4],
    /// Halo, tiles.
    pub halo: u32,
    /// The image size.
    pub size: (u32, u32),
}

/// The split of `args` for a `width` x `height` render of `frames` frames whose raygen
/// `raygen` deactivates pixels when `stateful`; `None` without `--frame-range` and `--region`.
/// Every refusal is one line naming the flag.
pub fn plan(
    args: &RenderArgs,
    (width, height): (u32, u32),
    frames: u32,
    raygen: &str,
    stateful: bool,
) -> Result<Option<Split>, CliError> {
    if args.frame_range.is_none() && args.region.is_none() {
        if args.region_halo.is_some() {
            return Err(CliError::input("--region-halo: needs --region"));
        }
        return Ok(None);
    }
    if let Some((a, b)) = args.frame_range {
        let flag = format!("--frame-range {a}..{b}");
        if stateful {
            return Err(CliError::input(format!(
                "{flag}: raygen `{raygen}` carries per-pixel state from frame to frame, so its \
                 frames cannot be rendered apart; split the image with --region instead"
            )));
        }
        if args.until_converged {
            return Err(CliError::input(format!(
                "{flag}: not with --until-converged (a frame range has a fixed end)"
            )));
        }
        if args.camera_change_at.is_some() {
            return Err(CliError::input(format!(
                "{flag}: not with --camera-change-at (a part must lie inside one epoch)"
            )));
        }
        if args.frames.is_some_and(|f| b > f) {
            return Err(CliError::input(format!(
                "{flag}: ends after the render's {} frames (--frames)",
                args.frames.unwrap_or_default()
            )));
        }
    }
    let full = [0, 0, width, height];
    let region = match args.region {
        None => full,
        Some(r) => {
            let flag = format!("--region {}", region_text(r));
            let [x0, y0, x1, y1] = r;
            if x1 > width || y1 > height {
                return Err(CliError::input(format!(
                    "{flag}: outside the {width}x{height} image"
                )));
            }
            let aligned = |v: u32, end: u32| v.is_multiple_of(TILE_SIZE) || v == end;
            if !(aligned(x0, 0) && aligned(y0, 0) && aligned(x1, width) && aligned(y1, height)) {
                return Err(CliError::input(format!(
                    "{flag}: not tile-aligned (every edge a multiple of {TILE_SIZE} or the \
                     image border)"
                )));
            }
            r
        }
    };
    let halo = args.region_halo.unwrap_or(u32::from(stateful));
    let grow = halo.saturating_mul(TILE_SIZE);
    let rendered = [
        region[0].saturating_sub(grow),
        region[1].saturating_sub(grow),
        region[2].saturating_add(grow).min(width),
        region[3].saturating_add(grow).min(height),
    ];
    // A range without --frames is taken as the end of the render; the merge takes the
    // largest end its parts name.
    let render_frames = match args.frame_range {
        Some((_, b)) => args.frames.unwrap_or(b),
        None => frames,
    };
    Ok(Some(Split {
        frames: args.frame_range,
        render_frames,
        region,
        rendered,
        halo,
        size: (width, height),
    }))
}

impl Split {
    /// The frame the render stops at.
    pub fn end_frame(&self, frames: u32) -> u32 {
        self.frames.map_or(frames, |(_, b)| b)
    }

    /// Where a fresh (not resumed) part starts: at frame A of a frame range. The frames before
    /// A count no active pixels (a checkpoint holds one count per frame; the stats leave them
    /// out, see [`Split::stats`]).
    pub fn start(&self) -> Option<Progress> {
        self.frames.map(|(a, _)| Progress {
            frames: a,
            epoch_frames: a,
            active_pixels: vec![0; a as usize],
            ..Progress::default()
        })
    }

    /// The tiles to render (`None`: all).
    pub fn tiles(&self) -> Option<Vec<u32>> {
        let (w, h) = self.size;
        (self.rendered != [0, 0, w, h]).then(|| TileGrid::new(w, h).tiles_in(self.rendered))
    }

    /// The keys a checkpoint of this part adds to the render's identity, so a part's
    /// checkpoint never resumes another part.
    pub fn identity_keys(&self) -> Vec<(String, String)> {
        let mut keys = vec![(
            "frame-range".to_string(),
            self.frames
                .map_or_else(|| "all".into(), |(a, b)| format!("{a}..{b}")),
        )];
        keys.push(("region".into(), region_text(self.region)));
        keys.push(("region-halo".into(), self.halo.to_string()));
        keys
    }

    /// The part's metadata after a render that reached frame `done` (frames over the whole
    /// render, the first frame of a range included).
    pub fn meta(
        &self,
        identity: &[(String, String)],
        outcome: &crate::chain::RenderOutcome,
    ) -> PartMeta {
        let first = self.frames.map_or(0, |(a, _)| a);
        PartMeta {
            format: FORMAT,
            identity: identity.to_vec(),
            width: self.size.0,
            height: self.size.1,
            frames: [first, outcome.frames.max(first)],
            render_frames: self.render_frames,
            region: self.region,
            complete: outcome.error.is_none() && !outcome.interrupted,
            converged: outcome.converged,
            seconds: outcome.seconds,
            rays_primary: outcome.rays_primary,
            rays_total: outcome.rays_total,
        }
    }

    /// Adds the `part` entry to the stats JSON (identity, range, region and the Slurm task, if
    /// any) and keeps in `active_pixels` only the frames the part rendered.
    pub fn stats(&self, meta: &PartMeta, stats: &mut serde_json::Value) {
        let first = meta.frames[0] as usize;
        if let Some(a) = stats
            .get_mut("active_pixels")
            .and_then(|a| a.as_array_mut())
        {
            a.drain(..first.min(a.len()));
        }
        let env = |k: &str| std::env::var(k).ok();
        stats["part"] = json!({
            "frame_range": meta.frames,
            "render_frames": meta.render_frames,
            "region": meta.region,
            "rendered_region": self.rendered,
            "halo_tiles": self.halo,
            "identity": meta
                .identity
                .iter()
                .map(|(k, v)| (k.clone(), json!(v)))
                .collect::<serde_json::Map<_, _>>(),
            "slurm": env("SLURM_JOB_ID").map(|job| json!({
                "job_id": job,
                "array_job_id": env("SLURM_ARRAY_JOB_ID"),
                "array_task_id": env("SLURM_ARRAY_TASK_ID"),
                "node": env("SLURMD_NODENAME"),
            })),
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_ranges_and_regions_parse_or_name_the_cause() {
        assert_eq!(parse_frame_range("0..64"), Ok((0, 64)));
        assert_eq!(parse_frame_range(" 5 .. 6 "), Ok((5, 6)));
        for bad in ["", "5", "5..5", "6..5", "-1..3", "a..b", "1..2..3"] {
            assert!(parse_frame_range(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_region("0,32,64,96"), Ok([0, 32, 64, 96]));
        for bad in [
            "",
            "0,0,32",
            "0,0,32,32,1",
            "32,0,32,64",
            "0,64,32,32",
            "x,0,1,1",
        ] {
            assert!(parse_region(bad).is_err(), "{bad}");
        }
    }
}
