//! Provides what `tessera render` writes at the end: the plan of output files with the flags
//! that named them, the stats JSON, writing every output with a rescue path, and the
//! `--stage-timeout` reaction that writes the image so far from the watchdog thread.

use std::path::PathBuf;

use serde_json::json;

use super::outputs::{self, Output, Rescued};
use super::render::RenderArgs;
use super::CliError;
use crate::chain::{self, watchdog::Hang};
use crate::film::{output, Framebuffer};

/// The output files of a render, with the flags that named them: EXR, PNG, stats, AOVs.
/// Without any of `--out`, `--png`, `--stats`, `render.exr` and `render.png` are written.
pub fn output_plan(args: &RenderArgs) -> Vec<Output> {
    let mut plan = Vec::new();
    let mut add = |flag, path: &Option<PathBuf>| {
        if let Some(p) = path {
            plan.push(Output {
                flag,
                path: p.clone(),
            });
        }
    };
    if args.out.is_none() && args.png.is_none() && args.stats.is_none() {
        add("--out", &Some(PathBuf::from("render.exr")));
        add("--png", &Some(PathBuf::from("render.png")));
    } else {
        add("--out", &args.out);
        add("--png", &args.png);
        add("--stats", &args.stats);
    }
    add("--mask", &args.mask);
    add("--heatmap", &args.heatmap);
    add("--diff", &args.diff);
    plan
}

/// What the output writers need to know about the render besides the framebuffer.
#[derive(Clone)]
pub struct StatsContext {
    /// Scene name.
    pub scene_name: String,
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Triangles in the scene.
    pub triangles: usize,
    /// Seconds to load the scene and the chain.
    pub setup_seconds: f64,
    /// The stages: stage, name, version, path.
    pub chain: Vec<serde_json::Value>,
    /// Every stage parameter and engine setting.
    pub params: serde_json::Map<String, serde_json::Value>,
    /// The integrator's name.
    pub integrator: String,
    /// Active effects.
    pub effects: Vec<String>,
    /// Worker threads.
    pub threads: usize,
    /// The seed.
    pub seed: u64,
    /// Whether the raygen deactivates pixels (adaptive bytes per pixel are reported).
    pub emits_null: bool,
}

impl StatsContext {
    /// The stats JSON of `outcome`; `failures` are the outputs and checkpoint that could not
    /// be written where asked (the render is then not complete either).
    pub fn json(&self, outcome: &chain::RenderOutcome, failures: &[String]) -> serde_json::Value {
        let pixels = f64::from(self.width) * f64::from(self.height);
        json!({
            "scene": self.scene_name,
            "resolution": [self.width, self.height],
            "triangles": self.triangles,
            "frames": outcome.frames,
            "seconds": outcome.seconds,
            "setup_seconds": self.setup_seconds,
            "rays_primary": outcome.rays_primary,
            "rays_total": outcome.rays_total,
            "converged": outcome.converged,
            "error_estimate": crate::film::aov::find(
                &outcome.aovs,
                tessera_sdk::abi::AovMeaning::ERROR_ESTIMATE
            )
            .map(|a| {
                let e = crate::film::aov::error_summary(a);
                json!({ "mean": e.mean, "p99": e.p99, "pixels_without": e.without })
            }),
            "active_pixels": outcome.active_pixels,
            "nan_samples": outcome.nan_samples,
            "chain": self.chain,
            "params": self.params,
            "integrator": self.integrator,
            "effects": self.effects,
            "threads": self.threads,
            "seed": self.seed,
            "adaptive_bytes_per_pixel": if self.emits_null {
                json!(outcome.shared_buffer_bytes as f64 / pixels)
            } else {
                serde_json::Value::Null
            },
            "resets": outcome.resets,
            "interrupted": outcome.interrupted,
            "partial_frame": (outcome.partial_tiles > 0).then(|| json!({
                "frame": outcome.epoch_frames,
                "tiles_merged": outcome.partial_tiles,
                "tiles": outcome.frame_tiles,
            })),
            "complete": outcome.error.is_none() && !outcome.interrupted && failures.is_empty(),
            "error": outcome.error.clone().or_else(|| {
                (!failures.is_empty()).then(|| failures.join("; "))
            }),
            "write_failures": failures,
        })
    }
}

/// Writes every output of `plan` (rescuing failed writes), returning the paths written and the
/// rescued failures. The stats JSON is written last, as `stats` makes it from the failures of
/// the others, so it records them. `layers` names the AOVs that go into the EXR (`all` for
/// every collected one). The AOVs were checked against the chain before the render; a PNG
/// view whose AOV the render could not collect (it stopped on an error, or ran no frame) is
/// skipped. A `part` of a split render writes its EXR as a part (film/part.rs) and its PNG
/// cropped to its region.
pub fn write_outputs(
    plan: &[Output],
    fb: &Framebuffer,
    outcome: &chain::RenderOutcome,
    stats: &dyn Fn(&[Rescued]) -> serde_json::Value,
    layers: &[String],
    part: Option<&crate::film::part::PartMeta>,
) -> Result<(Vec<PathBuf>, Vec<Rescued>), CliError> {
    use crate::film::aov;
    let (mut written, mut rescued) = (Vec::new(), Vec::new());
    let all = layers.iter().any(|l| l == "all");
    let exr_layers: Vec<aov::AovImage> = outcome
        .aovs
        .iter()
        .filter(|a| all || layers.contains(&a.name))
        .cloned()
        .collect();
    let aovs = &outcome.aovs;
    let (images, stats_outputs): (Vec<&Output>, Vec<&Output>) =
        plan.iter().partition(|o| o.flag != "--stats");
    for o in images {
        let missing = match o.flag {
            "--mask" => aov::find(aovs, tessera_sdk::abi::AovMeaning::ACTIVE_MASK).is_none(),
            "--diff" => aov::find(aovs, tessera_sdk::abi::AovMeaning::DIFFERENCE).is_none(),
            _ => false,
        };
        if missing {
            continue;
        }
        let result = outputs::write_or_rescue(o, |p| match o.flag {
            "--out" => match part {
                Some(meta) => crate::film::part::write_part_exr(p, fb, &exr_layers, meta),
                None => output::write_exr_with_aovs(p, fb, &exr_layers),
            },
            "--png" => match part {
                Some(meta) => {
                    let [x0, y0, x1, y1] = meta.region;
                    let w = fb.width();
                    let px = (y0..y1).flat_map(|y| {
                        (x0..x1).map(move |x| {
                            let c = fb.colors()[(y * w + x) as usize];
                            [c[0], c[1], c[2]]
                        })
                    });
                    output::write_png_rgb(p, x1 - x0, y1 - y0, px)
                }
                None => output::write_png(p, fb),
            },
            "--mask" => aov::write_mask(p, fb, aovs).map(|_| ()),
            "--heatmap" => aov::write_heatmap(p, fb),
            _ => aov::write_diff(p, fb, aovs).map(|_| ()),
        });
        record(result, &mut written, &mut rescued);
    }
    for o in stats_outputs {
        let text = serde_json::to_string_pretty(&stats(&rescued)).map_err(CliError::runtime)?;
        let result = outputs::write_or_rescue(o, |p| output::write_text(p, &text));
        record(result, &mut written, &mut rescued);
    }
    Ok((written, rescued))
}

/// Files one output's result: the path written (the asked one or the rescue), the failure.
fn record(
    result: Result<PathBuf, Rescued>,
    written: &mut Vec<PathBuf>,
    rescued: &mut Vec<Rescued>,
) {
    match result {
        Ok(p) => written.push(p),
        Err(r) => {
            if let Some(p) = &r.rescue {
                written.push(p.clone());
            }
            rescued.push(r);
        }
    }
}

/// The `--stage-timeout` reaction: write the image so far (EXR, PNG, stats; with rescue), wait
/// for a checkpoint being written, print the one-line report and exit 1. Runs on the watchdog
/// thread while the render is blocked.
pub fn on_hang(
    plan: Vec<Output>,
    ctx: StatsContext,
    checkpoint: Option<super::resume::PendingCheckpoint>,
) -> chain::watchdog::OnHang {
    Box::new(move |hang: Hang| {
        // The checkpoint of the last frame boundary may still be on its way to disk.
        let checkpoint_note = checkpoint
            .as_ref()
            .map(super::resume::PendingCheckpoint::wait);
        let outcome = chain::RenderOutcome {
            frames: hang.frames,
            epoch_frames: hang.frame,
            partial_tiles: hang.partial_tiles,
            frame_tiles: hang.frame_tiles,
            error: Some(hang.message.clone()),
            ..Default::default()
        };
        let images: Vec<Output> = plan
            .iter()
            .filter(|o| matches!(o.flag, "--out" | "--png" | "--stats"))
            .cloned()
            .collect();
        let checkpoint_failure = checkpoint_note.clone().and_then(Result::err);
        let stats = |rescued: &[Rescued]| {
            let failures: Vec<String> = checkpoint_failure
                .iter()
                .cloned()
                .chain(rescued.iter().map(Rescued::describe))
                .collect();
            ctx.json(&outcome, &failures)
        };
        // No AOVs: asking a stage to fill them could block behind the hung call.
        let mut note = match write_outputs(&images, &hang.framebuffer, &outcome, &stats, &[], None)
        {
            Ok((written, rescued)) if rescued.is_empty() => format!(
                "{} written to {}",
                outcome.image_contents(),
                written
                    .iter()
                    .map(|p| p.display().to_string())
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Ok((_, rescued)) => rescued
                .iter()
                .map(Rescued::describe)
                .collect::<Vec<_>>()
                .join("; "),
            Err(e) => e.message,
        };
        if let Some(n) = checkpoint_note {
            note.push_str("; ");
            note.push_str(&n.unwrap_or_else(|e| e));
        }
        eprintln!("error: {} ({note})", hang.message);
        std::process::exit(1);
    })
}
