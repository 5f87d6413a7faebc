//! Provides `tessera farm slurm`: a ready-to-submit Slurm job that renders a scene as N parts
//! (an sbatch job array, one part per task) and merges them in a job that depends on the array
//! (docs/farm.md). tessera schedules nothing itself; Slurm does.
//!
//! Written into DIR: `part.sbatch` (the array), `merge.sbatch` (the merge), `submit.sh` (submits
//! both, the merge with `--dependency=afterok:<array>`), `README.md` (how to submit and watch),
//! and the directories `parts/` and `logs/`. Every part checkpoints; a requeued (preempted)
//! part finds its checkpoint and continues with `--resume`, bit-identical to an uninterrupted
//! part. The render options pass through unchanged; the jobs run in the directory the farm
//! command ran in, so relative paths mean what they meant here.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use clap::{FromArgMatches, Subcommand};

use super::render::{self, RenderArgs};
use super::{outputs, split, CliError};
use crate::chain::TileGrid;

/// The farm commands.
#[derive(Subcommand, Debug)]
pub enum FarmCommand {
    /// Write a Slurm job array rendering SCENE as --parts parts, plus a merge job that runs
    /// after all parts succeeded. Render options (e.g. --frames, --resolution, --chain,
    /// --set) pass through to every part.
    Slurm(SlurmArgs),
}

/// How a render is split.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitKind {
    /// Sample ranges: every part renders the whole image for a range of frames.
    Frames,
    /// Regions: every part renders a band of tile rows for all frames.
    Regions,
}

/// Arguments of `tessera farm slurm`.
#[derive(clap::Args, Debug, Clone)]
pub struct SlurmArgs {
    /// Built-in scene name or scene file.
    #[arg(value_name = "SCENE")]
    pub scene: String,
    /// Number of parts (array tasks). Required.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=100_000))]
    pub parts: Option<u32>,
    /// How to split: `frames` (exact for chains without per-pixel state) or `regions` (any
    /// chain). Default: frames, or regions for chains whose raygen deactivates pixels.
    #[arg(long, value_enum)]
    pub split: Option<SplitKind>,
    /// Directory for the job: scripts, README, parts, logs and the merged image. Required.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// CPUs per part (`#SBATCH --cpus-per-task`; each part renders with that many threads).
    #[arg(long, value_name = "N", default_value_t = 2, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub cpus_per_task: u32,
    /// Time limit of each part (`#SBATCH --time`, e.g. `2:00:00`).
    #[arg(long, value_name = "TIME")]
    pub time: Option<String>,
    /// Slurm partition (`#SBATCH --partition`).
    #[arg(long, value_name = "NAME")]
    pub partition: Option<String>,
    /// Extra sbatch option for both jobs, e.g. `--sbatch=--mem=4G` (repeatable).
    #[arg(long = "sbatch", value_name = "OPTION", allow_hyphen_values = true)]
    pub sbatch: Vec<String>,
    /// The tessera binary on the cluster (default: this one, which must then be on a shared
    /// filesystem).
    #[arg(long, value_name = "PATH")]
    pub tessera: Option<PathBuf>,
    /// Render options, passed to every part unchanged.
    #[arg(
        value_name = "RENDER OPTIONS",
        trailing_var_arg = true,
        allow_hyphen_values = true
    )]
    pub render: Vec<String>,
}

/// Render options the farm sets itself, per part.
const FARM_SET: &[(&str, &str)] = &[
    ("out", "--out"),
    ("png", "--png"),
    ("stats", "--stats"),
    ("frame_range", "--frame-range"),
    ("region", "--region"),
    ("checkpoint", "--checkpoint"),
    ("resume", "--resume"),
    ("mask", "--mask"),
    ("heatmap", "--heatmap"),
    ("diff", "--diff"),
];

/// Quotes `s` for a POSIX shell.
pub fn sh_quote(s: &str) -> String {
    let plain = !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "_./:=,+-@%".contains(c));
    if plain {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

/// The farm's own options, when clap left them among the render options (they may come
/// after the first render option): taken out of `args.render` and applied.
fn take_farm_options(args: &mut SlurmArgs) -> Result<(), CliError> {
    let mut farm = vec!["tessera".to_string(), args.scene.clone()];
    let mut rest = Vec::new();
    let mut it = std::mem::take(&mut args.render).into_iter();
    let takes_value = [
        "--parts",
        "--split",
        "--out",
        "--cpus-per-task",
        "--time",
        "--partition",
        "--sbatch",
        "--tessera",
    ];
    while let Some(a) = it.next() {
        let key = a.split('=').next().unwrap_or_default();
        if takes_value.contains(&key) {
            let has_value = a.contains('=');
            farm.push(a);
            if !has_value {
                farm.extend(it.next());
            }
        } else {
            rest.push(a);
        }
    }
    if farm.len() > 2 {
        // Re-parse the farm options found among the render options over the ones clap set.
        let cmd = <SlurmArgs as clap::Args>::augment_args(clap::Command::new("slurm"));
        let matches = cmd
            .try_get_matches_from(&farm)
            .map_err(|e| CliError::input(first_line(&e.to_string())))?;
        let late = SlurmArgs::from_arg_matches(&matches)
            .map_err(|e| CliError::input(first_line(&e.to_string())))?;
        for id in matches.ids() {
            if matches.value_source(id.as_str()) != Some(clap::parser::ValueSource::CommandLine) {
                continue;
            }
            match id.as_str() {
                "parts" => args.parts = late.parts,
                "split" => args.split = late.split,
                "out" => args.out = late.out.clone(),
                "cpus_per_task" => args.cpus_per_task = late.cpus_per_task,
                "time" => args.time = late.time.clone(),
                "partition" => args.partition = late.partition.clone(),
                "sbatch" => args.sbatch.extend(late.sbatch.iter().cloned()),
                "tessera" => args.tessera = late.tessera.clone(),
                _ => {}
            }
        }
    }
    args.render = rest;
    Ok(())
}

fn first_line(s: &str) -> String {
    s.lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("invalid arguments")
        .trim()
        .trim_start_matches("error: ")
        .to_string()
}

/// The render options parsed as `tessera render` would, with the ids given.
fn parse_render(scene: &str, options: &[String]) -> Result<(RenderArgs, Vec<String>), CliError> {
    let argv = ["tessera", "render", scene]
        .into_iter()
        .map(String::from)
        .chain(options.iter().cloned());
    let matches = <super::Cli as clap::CommandFactory>::command()
        .try_get_matches_from(argv)
        .map_err(|e| CliError::input(format!("render option: {}", first_line(&e.to_string()))))?;
    let sub = matches
        .subcommand_matches("render")
        .ok_or_else(|| CliError::input("render options: not a render"))?;
    let given: Vec<String> = sub
        .ids()
        .filter(|id| sub.value_source(id.as_str()) == Some(clap::parser::ValueSource::CommandLine))
        .map(|id| id.as_str().to_string())
        .collect();
    let args = RenderArgs::from_arg_matches(sub)
        .map_err(|e| CliError::input(first_line(&e.to_string())))?;
    Ok((args, given))
}

/// What the farm needs to know of the render: size, frames, and whether its raygen
/// deactivates pixels. Loads the scene and the chain as `render` does, so a bad option fails
/// here, before any file is written.
fn probe(args: &RenderArgs) -> Result<((u32, u32), u32, String, bool), CliError> {
    let spec = render::chain_spec(args)?;
    let job = render::prepare(args, &spec)?;
    let (size, scene_frames) = (job.size, job.scene.frames);
    let chain = job
        .chain
        .ok_or_else(|| CliError::runtime("the job has no chain"))?;
    let stateful = chain
        .raygen
        .plugin
        .manifest
        .capabilities
        .contains(tessera_sdk::abi::Capabilities::EMITS_NULL_RAYS);
    let frames = if args.until_converged {
        args.frames_cap
    } else {
        args.frames.unwrap_or(scene_frames)
    };
    Ok((size, frames, chain.raygen.name().to_string(), stateful))
}

/// The per-part options: `--frame-range` of N uneven-free ranges, or `--region` bands of
/// whole tile rows.
fn part_options(
    kind: SplitKind,
    parts: u32,
    (w, h): (u32, u32),
    frames: u32,
) -> Result<Vec<Vec<String>>, CliError> {
    let n = u64::from(parts);
    match kind {
        SplitKind::Frames => {
            if parts > frames {
                return Err(CliError::input(format!(
                    "--parts {parts}: more parts than the render's {frames} frames"
                )));
            }
            let f = u64::from(frames);
            Ok((0..n)
                .map(|i| {
                    let (a, b) = (i * f / n, (i + 1) * f / n);
                    vec!["--frame-range".to_string(), format!("{a}..{b}")]
                })
                .collect())
        }
        SplitKind::Regions => {
            let rows = u64::from(TileGrid::new(w, h).tiles_y);
            if n > rows {
                return Err(CliError::input(format!(
                    "--parts {parts}: the {w}x{h} image has only {rows} rows of {} px tiles \
                     (at most {rows} region parts)",
                    tessera_sdk::abi::TILE_SIZE
                )));
            }
            let tile = u64::from(tessera_sdk::abi::TILE_SIZE);
            Ok((0..n)
                .map(|i| {
                    let y0 = (i * rows / n) * tile;
                    let y1 = ((i + 1) * rows / n * tile).min(u64::from(h));
                    vec![
                        "--region".to_string(),
                        split::region_text([0, y0 as u32, w, y1 as u32]),
                    ]
                })
                .collect())
        }
    }
}

/// Runs `tessera farm`.
pub fn run(command: FarmCommand) -> Result<(), CliError> {
    match command {
        FarmCommand::Slurm(a) => slurm(a),
    }
}

/// How the split is named in the scripts, the README and the summary line.
fn split_text(kind: SplitKind) -> &'static str {
    match kind {
        SplitKind::Frames => "frame ranges",
        SplitKind::Regions => "regions",
    }
}

/// `p` quoted for a POSIX shell.
fn quote_path(p: &Path) -> String {
    sh_quote(&p.display().to_string())
}

/// `#SBATCH` lines shared by both jobs.
fn common_sbatch(args: &SlurmArgs, cwd: &Path) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "#SBATCH --chdir={}",
        sh_quote(&cwd.display().to_string())
    );
    if let Some(p) = &args.partition {
        let _ = writeln!(s, "#SBATCH --partition={p}");
    }
    for o in &args.sbatch {
        let _ = writeln!(s, "#SBATCH {o}");
    }
    s
}

/// A split render: how many parts, how they are split, and each part's own render options.
struct Plan {
    /// The number of parts (array tasks).
    parts: u32,
    kind: SplitKind,
    /// The image size in pixels.
    size: (u32, u32),
    /// The render's frames, all parts together.
    frames: u32,
    /// Per part, the options the farm adds: `--frame-range A..B` or `--region X0,Y0,X1,Y1`.
    per_part: Vec<Vec<String>>,
}

/// Everything the generated files are written from.
struct Job<'a> {
    args: &'a SlurmArgs,
    plan: Plan,
    /// The job directory (`--out`), absolute.
    abs: PathBuf,
    /// The directory the farm command ran in, where the jobs run (`--chdir`).
    cwd: PathBuf,
    /// The shell lines setting `TESSERA` (and `TESSERA_PLUGIN_PATH`, when set here).
    env_lines: String,
    /// Whether the render options set `--threads`; else a part uses its Slurm CPUs.
    threads_given: bool,
}

/// `tessera farm slurm`: checks the arguments, plans the parts, and writes the job.
fn slurm(mut args: SlurmArgs) -> Result<(), CliError> {
    take_farm_options(&mut args)?;
    let (render_args, given) = parse_render(&args.scene, &args.render)?;
    check_options(&args, &given)?;
    let (parts, dir) = required(&args)?;
    check_job_dir(&dir)?;
    let tessera = tessera_binary(&args)?;
    let plan = plan_parts(&args, &render_args, parts)?;
    let (abs, cwd) = make_job_dir(&dir)?;
    let job = Job {
        args: &args,
        plan,
        abs,
        cwd,
        env_lines: env_lines(&tessera),
        threads_given: given.iter().any(|g| g == "threads"),
    };
    write_files(
        &job.abs,
        &[
            ("part.sbatch", &part_sbatch(&job), true),
            ("merge.sbatch", &merge_sbatch(&job), true),
            ("submit.sh", &submit_sh(&job), true),
            ("README.md", &readme(&job), false),
        ],
    )?;
    println!(
        "tessera farm: {} parts ({}) of {} written to {}; submit with: bash {}/submit.sh",
        job.plan.parts,
        split_text(job.plan.kind),
        args.scene,
        job.abs.display(),
        quote_path(&job.abs)
    );
    Ok(())
}

/// Refuses render options the farm sets per part (`given` holds the ids of the render options
/// on the command line), a `--time` or `--partition` that is empty or holds white space, and
/// an `--sbatch` that is not one option.
fn check_options(args: &SlurmArgs, given: &[String]) -> Result<(), CliError> {
    for (id, flag) in FARM_SET {
        if given.iter().any(|g| g == id) {
            return Err(CliError::input(format!(
                "{flag}: the farm sets it for every part; not a render option of `farm slurm`"
            )));
        }
    }
    for (flag, v) in [("--time", &args.time), ("--partition", &args.partition)] {
        if v.as_deref()
            .is_some_and(|v| v.is_empty() || v.chars().any(|c| c.is_whitespace()))
        {
            return Err(CliError::input(format!(
                "{flag}: empty or contains white space"
            )));
        }
    }
    if let Some(o) = args
        .sbatch
        .iter()
        .find(|o| !o.starts_with('-') || o.contains('\n'))
    {
        return Err(CliError::input(format!(
            "--sbatch {o}: expected one sbatch option such as --mem=4G"
        )));
    }
    Ok(())
}

/// The required `--parts` and `--out`, or the error naming the first one missing.
fn required(args: &SlurmArgs) -> Result<(u32, PathBuf), CliError> {
    match (args.parts, args.out.clone()) {
        (Some(n), Some(dir)) => Ok((n, dir)),
        _ => Err(CliError::input(if args.parts.is_none() {
            "--parts N: required (the number of parts)"
        } else {
            "--out DIR: required (the job's directory)"
        })),
    }
}

/// Checks that the job directory can be written and holds no parts of an earlier job, which
/// the merge would otherwise mix in.
fn check_job_dir(dir: &Path) -> Result<(), CliError> {
    outputs::check_report_dir("--out", dir)?;
    let parts_dir = dir.join("parts");
    if std::fs::read_dir(&parts_dir).is_ok_and(|mut d| d.next().is_some()) {
        return Err(CliError::input(format!(
            "--out {}: holds the parts of an earlier job ({}); remove them or choose another \
             directory",
            dir.display(),
            parts_dir.display()
        )));
    }
    Ok(())
}

/// The tessera binary the jobs run: `--tessera`, or this executable.
fn tessera_binary(args: &SlurmArgs) -> Result<PathBuf, CliError> {
    match &args.tessera {
        Some(p) => Ok(p.clone()),
        None => std::env::current_exe()
            .and_then(std::fs::canonicalize)
            .map_err(|e| CliError::runtime(format!("the tessera executable: {e}"))),
    }
}

/// Plans the parts: probes the render, chooses the split (regions for chains whose raygen
/// deactivates pixels, unless `--split` says), and checks every part's command against
/// `render`'s own split checks, all before any file is written.
fn plan_parts(args: &SlurmArgs, render_args: &RenderArgs, parts: u32) -> Result<Plan, CliError> {
    let (size, frames, raygen, stateful) = probe(render_args)?;
    let kind = args.split.unwrap_or(if stateful {
        SplitKind::Regions
    } else {
        SplitKind::Frames
    });
    let per_part = part_options(kind, parts, size, frames)?;
    for options in &per_part {
        let mut all = args.render.clone();
        all.extend(options.iter().cloned());
        let (a, _) = parse_render(&args.scene, &all)?;
        split::plan(&a, size, frames, &raygen, stateful)?;
    }
    Ok(Plan {
        parts,
        kind,
        size,
        frames,
        per_part,
    })
}

/// Creates the job directory with `logs/` and `parts/`; returns it absolute, and the working
/// directory the jobs will run in.
fn make_job_dir(dir: &Path) -> Result<(PathBuf, PathBuf), CliError> {
    std::fs::create_dir_all(dir.join("logs"))
        .and_then(|()| std::fs::create_dir_all(dir.join("parts")))
        .map_err(|e| CliError::runtime(format!("--out {}: {e}", dir.display())))?;
    let abs = std::fs::canonicalize(dir)
        .map_err(|e| CliError::runtime(format!("--out {}: {e}", dir.display())))?;
    let cwd = std::env::current_dir()
        .map_err(|e| CliError::runtime(format!("the working directory: {e}")))?;
    Ok((abs, cwd))
}

/// The shell lines both jobs start with: `TESSERA` (overridable from the environment), and
/// `TESSERA_PLUGIN_PATH` when it is set here.
fn env_lines(tessera: &Path) -> String {
    let mut s = format!("TESSERA=${{TESSERA:-{}}}\n", quote_path(tessera));
    if let Ok(p) = std::env::var("TESSERA_PLUGIN_PATH") {
        let _ = writeln!(s, "export TESSERA_PLUGIN_PATH={}", sh_quote(&p));
    }
    s
}

/// `part.sbatch`: the job array, one part per task, each checkpointing and resuming from its
/// checkpoint when requeued.
fn part_sbatch(job: &Job) -> String {
    let (args, n, abs) = (job.args, job.plan.parts, quote_path(&job.abs));
    let render_line: Vec<String> = std::iter::once(args.scene.clone())
        .chain(args.render.iter().cloned())
        .map(|a| sh_quote(&a))
        .collect();
    let threads = if job.threads_given {
        ""
    } else {
        " --threads \"${SLURM_CPUS_PER_TASK:-1}\""
    };
    let mut part = String::new();
    let _ = writeln!(part, "#!/bin/bash");
    let _ = writeln!(
        part,
        "# Generated by `tessera farm slurm` (tessera {}): {n} parts of {}, split by {}.",
        env!("CARGO_PKG_VERSION"),
        args.scene,
        split_text(job.plan.kind)
    );
    let _ = writeln!(part, "#SBATCH --job-name=tessera-parts");
    let _ = writeln!(part, "#SBATCH --array=0-{}", n - 1);
    let _ = writeln!(part, "#SBATCH --cpus-per-task={}", args.cpus_per_task);
    let _ = writeln!(part, "#SBATCH --output={abs}/logs/part-%a.log");
    let _ = writeln!(part, "#SBATCH --open-mode=append");
    // Preempted parts go back into the queue and resume from their checkpoint; SIGTERM (at
    // preemption, and 120 s before --time runs out) makes tessera checkpoint and stop.
    let _ = writeln!(part, "#SBATCH --requeue");
    let _ = writeln!(part, "#SBATCH --signal=B:TERM@120");
    if let Some(t) = &args.time {
        let _ = writeln!(part, "#SBATCH --time={t}");
    }
    part.push_str(&common_sbatch(args, &job.cwd));
    let _ = writeln!(part, "set -euo pipefail");
    part.push_str(&job.env_lines);
    let _ = writeln!(part, "DIR={abs}");
    let _ = writeln!(
        part,
        "ID=${{SLURM_ARRAY_TASK_ID:?submit with sbatch, or set SLURM_ARRAY_TASK_ID}}"
    );
    let _ = writeln!(part, "case \"$ID\" in");
    for (i, o) in job.plan.per_part.iter().enumerate() {
        let _ = writeln!(part, "  {i}) PART=({}) ;;", o.join(" "));
    }
    let _ = writeln!(
        part,
        "  *) echo \"part.sbatch: no part $ID (0-{})\" >&2; exit 2 ;;",
        n - 1
    );
    let _ = writeln!(part, "esac");
    let _ = writeln!(part, "NAME=$(printf 'part-%03d' \"$ID\")");
    let _ = writeln!(part, "CKPT=\"$DIR/parts/$NAME.ckpt\"");
    let _ = writeln!(part, "RESUME=()");
    let _ = writeln!(
        part,
        "# A requeued part continues from its checkpoint, bit-identical to an uninterrupted one."
    );
    let _ = writeln!(
        part,
        "if [ -s \"$CKPT\" ]; then RESUME=(--resume \"$CKPT\"); fi"
    );
    let _ = writeln!(
        part,
        "exec \"$TESSERA\" render {} \"${{PART[@]}}\"{threads} \\\n  --out \"$DIR/parts/$NAME.exr\" \
         --stats \"$DIR/parts/$NAME.json\" --checkpoint \"$CKPT\" ${{RESUME[@]+\"${{RESUME[@]}}\"}}",
        render_line.join(" ")
    );
    part
}

/// `merge.sbatch`: the merge of all parts into `merged.exr`, `merged.png` and `merged.json`.
fn merge_sbatch(job: &Job) -> String {
    let (n, abs) = (job.plan.parts, quote_path(&job.abs));
    let mut merge = String::new();
    let _ = writeln!(merge, "#!/bin/bash");
    let _ = writeln!(
        merge,
        "# Generated by `tessera farm slurm`: merges the {n} parts of part.sbatch."
    );
    let _ = writeln!(merge, "#SBATCH --job-name=tessera-merge");
    let _ = writeln!(merge, "#SBATCH --cpus-per-task=1");
    let _ = writeln!(merge, "#SBATCH --output={abs}/logs/merge.log");
    merge.push_str(&common_sbatch(job.args, &job.cwd));
    let _ = writeln!(merge, "set -euo pipefail");
    merge.push_str(&job.env_lines);
    let _ = writeln!(merge, "DIR={abs}");
    let files: Vec<String> = (0..n)
        .map(|i| format!("\"$DIR/parts/part-{i:03}.exr\""))
        .collect();
    let _ = writeln!(
        merge,
        "exec \"$TESSERA\" merge {} \\\n  --out \"$DIR/merged.exr\" --png \"$DIR/merged.png\" \
         --stats \"$DIR/merged.json\"",
        files.join(" ")
    );
    merge
}

/// `submit.sh`: submits the array, then the merge with `--dependency=afterok` on it, and
/// keeps both job ids in `job-ids`.
fn submit_sh(job: &Job) -> String {
    format!(
        "#!/bin/bash\n\
         # Submits the parts (a job array) and the merge, which runs once every part succeeded.\n\
         set -euo pipefail\n\
         DIR={dir}\n\
         ARRAY=$(sbatch --parsable \"$DIR/part.sbatch\")\n\
         ARRAY=${{ARRAY%%;*}}\n\
         MERGE=$(sbatch --parsable --dependency=afterok:\"$ARRAY\" \"$DIR/merge.sbatch\")\n\
         MERGE=${{MERGE%%;*}}\n\
         echo \"$ARRAY $MERGE\" > \"$DIR/job-ids\"\n\
         echo \"parts: job array $ARRAY (tasks 0-{last}); merge: job $MERGE (after all parts)\"\n\
         echo \"watch: squeue -j $ARRAY,$MERGE   result: $DIR/merged.exr\"\n",
        dir = quote_path(&job.abs),
        last = job.plan.parts - 1
    )
}

/// `README.md`: what the job renders, how to submit and watch it, and what to do when a part
/// fails or there is no Slurm.
fn readme(job: &Job) -> String {
    format!(
        "# tessera farm job: {scene}\n\n\
         {n} parts split by {how}, {w}x{h}, {frames} frames; render options: `{opts}`.\n\
         Generated by `tessera farm slurm` (tessera {version}).\n\n\
         Submit (the parts as a job array, then the merge with `--dependency=afterok`):\n\n\
         ```sh\nbash {dir}/submit.sh\n```\n\n\
         Watch:\n\n\
         ```sh\nsqueue -j \"$(tr ' ' , < {dir}/job-ids)\"\n```\n\n\
         The merged image is `{dir}/merged.exr` (with `merged.png` and `merged.json`); the parts \
         and their stats are in `parts/`, the logs in `logs/`. `sacct -j ARRAY` shows every \
         task's exit code.\n\n\
         A preempted part is requeued by Slurm and resumes from `parts/part-NNN.ckpt`. A part \
         stopped by its time limit writes its checkpoint and fails; requeue it with \
         `scontrol requeue ARRAY_TASK` (it resumes), then the merge runs. Without Slurm, run \
         the parts by hand: `seq 0 {last} | xargs -P 2 -I{{}} env SLURM_ARRAY_TASK_ID={{}} \
         bash {dir}/part.sbatch`, then `bash {dir}/merge.sbatch`. See docs/farm.md.\n",
        scene = job.args.scene,
        n = job.plan.parts,
        how = split_text(job.plan.kind),
        w = job.plan.size.0,
        h = job.plan.size.1,
        frames = job.plan.frames,
        opts = job.args.render.join(" "),
        version = env!("CARGO_PKG_VERSION"),
        dir = quote_path(&job.abs),
        last = job.plan.parts - 1
    )
}

/// Writes the generated files into the job directory `abs`, the scripts executable.
fn write_files(abs: &Path, files: &[(&str, &str, bool)]) -> Result<(), CliError> {
    for &(file, text, exec) in files {
        let path = abs.join(file);
        crate::film::output::write_text(&path, text)
            .map_err(|e| CliError::runtime(format!("--out {e}")))?;
        if exec {
            use std::os::unix::fs::PermissionsExt;
            let _ = std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o755));
        }
    }
    Ok(())
}
