//! Provides `tessera ab`: runs two or more chains on the same scene, seed and threads and
//! writes a report
//! (report.html, report.md, CSV, SVG plots, PNG images) of what each unit of accuracy costs in
//! time — the thesis's section 9 and more: frames vs time, error vs time against a reference,
//! equal primary rays, the adaptive parameter sweep, and the adaptive AOVs.
//!
//! The reference is a stock render with many samples, cached by a hash of the scene file,
//! resolution, samples, seed, depth, integrator and effects (or a user EXR via `--reference`);
//! never an adaptive one.

mod budget;
mod experiment;
mod header;
mod interleave;
mod plot;
mod progress;
mod reference;
mod report;
mod sections;

use std::fmt::Write as _;
use std::path::PathBuf;

use super::{parse_resolution, parse_set, CliError, PluginDirs};
use crate::chain::{check_repeats, JobOptions, RenderLimits};
use crate::engine::{Engine, EngineSettings};
use crate::film::metrics::RELMSE_EPSILON;
use experiment::{error_frames, Chains, Ctx, Run};
use report::Report;
use sections::Page;

/// Arguments of `tessera ab`.
#[derive(clap::Args, Debug, Clone)]
pub struct AbArgs {
    /// Scene (built-in name, scene file or mesh).
    #[arg(value_name = "SCENE")]
    pub scene: String,
    /// Define a parameter of a Mitsuba scene (.xml): `$NAME` in the file reads VALUE,
    /// overriding its `<default>` (Mitsuba's own `-D`; repeatable).
    #[arg(short = 'D', value_name = "NAME=VALUE", value_parser = crate::cli::parse_set)]
    pub define: Vec<(String, String)>,
    /// Chain A: a preset (stock, adaptive, variance), RAYGEN/TRACE/SHADE plugin names,
    /// raygen=LIB,trace=LIB,shade=LIB, or a chain file FILE.toml.
    #[arg(
        long,
        value_name = "CHAIN",
        default_value = "stock",
        conflicts_with = "chains"
    )]
    pub a: String,
    /// Chain B, in --a's syntax (`--a stock --b stock` is a null test).
    #[arg(
        long,
        value_name = "CHAIN",
        default_value = "adaptive",
        conflicts_with = "chains"
    )]
    pub b: String,
    /// Two or more chains, compared side by side in every section (`--chains
    /// stock,mine=thinlens-raygen/count-trace/stock-shade,adaptive`: presets, or
    /// LABEL=RAYGEN/TRACE/SHADE, or LABEL=FILE.toml); the first is the baseline of every
    /// speed-up. A chain given twice is compared with itself (a null test). Replaces --a/--b.
    #[arg(long, value_name = "LIST", value_delimiter = ',')]
    pub chains: Vec<String>,
    /// The chains' labels (filled from --chains or --a/--b) and specs.
    #[arg(skip)]
    pub specs: Vec<(String, crate::chain::ChainSpec)>,
    /// Frame counts to time (the largest is the length of each run).
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "100,300,1000",
        value_parser = super::parse_frames,
        allow_negative_numbers = true
    )]
    pub frames: Vec<u32>,
    /// Thread counts.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "1,2"
    )]
    pub threads: Vec<usize>,
    /// Report directory (created).
    #[arg(long, value_name = "DIR", default_value = "ab-report")]
    pub report: PathBuf,
    /// Image size (default: the scene's).
    #[arg(long, value_name = "WxH", value_parser = parse_resolution)]
    pub resolution: Option<(u32, u32)>,
    /// Reference EXR instead of a cached stock render.
    #[arg(long, value_name = "FILE.exr")]
    pub reference: Option<PathBuf>,
    /// Samples per pixel of the stock reference.
    #[arg(long, value_name = "N", default_value_t = 4096)]
    pub reference_spp: u32,
    /// Primary rays of the equal-rays comparison (default: 20 million scaled to the image size
    /// as at 512x512).
    #[arg(long, value_name = "N")]
    pub equal_rays: Option<u64>,
    /// Adaptive parameter sets `epsilon:n:n_eps`, separated by commas.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "0.1:3:1,0.001:5:5,0.0001:5:50"
    )]
    pub sweep: Vec<String>,
    /// Seed of both chains (the reference uses seed + 1).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// `--set` values: host keys (`integrator`, `effects.*`, `engine.*`) apply to the scene of
    /// every chain; a stage parameter goes to each chain that declares it, or only to the
    /// chain labelled LABEL when given as `LABEL.KEY=VALUE` (`--set adaptive.n_eps=20`). A key
    /// that neither the host nor a chain knows is an error.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
    pub set: Vec<(String, String)>,
    /// A stage parameter of the first chain only (`--a`), after --set (repeatable).
    #[arg(long = "set-a", value_name = "KEY=VALUE", value_parser = parse_set)]
    pub set_a: Vec<(String, String)>,
    /// A stage parameter of the second chain only (`--b`), after --set (repeatable).
    #[arg(long = "set-b", value_name = "KEY=VALUE", value_parser = parse_set)]
    pub set_b: Vec<(String, String)>,
    /// Report sections to run: `times` (frames vs time, 1), `errors` (accuracy vs time, 2),
    /// `equal-rays` (3), `sweep` (4), `aovs` (5). Without `errors`, `equal-rays` and `sweep`
    /// no reference is needed.
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "times,errors,equal-rays,sweep,aovs"
    )]
    pub sections: Vec<String>,
    /// Repeats of the timed runs: every time is the median over them, and each speed-up the
    /// median of the paired ratios with their range ("within noise" when it holds 1.0).
    #[arg(long, value_name = "N", default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..))]
    pub repeats: u32,
    /// Frames per turn of the interleaved timed runs (default: a hundredth of the longest
    /// run, 1 to 10).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..))]
    pub block: Option<u32>,
    /// Fit the report into this much time (`90s`, `10m`, `1.5h`): from a short measured run
    /// of every chain it picks the repeats, frame counts, thread counts and sections that fit
    /// and says what it dropped.
    #[arg(long, value_name = "DURATION", value_parser = budget::parse_duration)]
    pub time_budget: Option<f64>,
    /// Small and fast: 48x48, frames 8,16, one thread, a 256-spp reference.
    #[arg(long)]
    pub quick: bool,
    /// Where else to look for plugins.
    #[command(flatten)]
    pub dirs: PluginDirs,
}

/// The report sections.
const SECTIONS: &[&str] = &["times", "errors", "equal-rays", "sweep", "aovs"];

/// Which sections to write.
#[derive(Debug, Clone, Copy)]
struct Sections {
    times: bool,
    errors: bool,
    equal_rays: bool,
    sweep: bool,
    aovs: bool,
}

impl Sections {
    /// The sections `--sections` names.
    fn parse(names: &[String]) -> Result<Sections, CliError> {
        if let Some(bad) = names.iter().find(|s| !SECTIONS.contains(&s.as_str())) {
            return Err(CliError::input(format!(
                "--sections {bad}: unknown section (known: {})",
                SECTIONS.join(", ")
            )));
        }
        let on = |name: &str| names.iter().any(|s| s == name);
        Ok(Sections {
            times: on("times"),
            errors: on("errors"),
            equal_rays: on("equal-rays"),
            sweep: on("sweep"),
            aovs: on("aovs"),
        })
    }

    /// Whether the timed runs of chains A and B are needed.
    fn runs(&self) -> bool {
        self.times || self.errors || self.aovs
    }

    /// Whether a reference image is needed.
    fn reference(&self) -> bool {
        self.errors || self.equal_rays || self.sweep
    }
}

/// Parses `--sweep` entries `epsilon:n:n_eps`.
fn parse_sweep(list: &[String]) -> Result<Vec<(f64, i64, i64)>, CliError> {
    list.iter()
        .map(|s| {
            let parse = |s: &str| -> Option<(f64, i64, i64)> {
                let p: Vec<&str> = s.split(':').collect();
                match p.as_slice() {
                    [e, n, k] => Some((e.parse().ok()?, n.parse().ok()?, k.parse().ok()?)),
                    _ => None,
                }
            };
            parse(s)
                .ok_or_else(|| CliError::input(format!("--sweep {s}: expected epsilon:n:n_eps")))
        })
        .collect()
}

/// Applies `--quick`, resolves `--chains` (or `--a`/`--b`) into `chains`, and checks the frame
/// and thread lists; returns the largest frame count.
fn normalise(args: &mut AbArgs) -> Result<u32, CliError> {
    args.specs = chain_specs(args)?;
    args.chains = args.specs.iter().map(|(l, _)| l.clone()).collect();
    if let Some(l) = args.chains.iter().find(|l| {
        matches!(
            l.as_str(),
            "raygen" | "trace" | "shade" | "engine" | "effects"
        )
    }) {
        return Err(CliError::input(format!(
            "--chains: `{l}` cannot be a label (it prefixes --set keys)"
        )));
    }
    if args.quick {
        args.resolution.get_or_insert((48, 48));
        args.frames = vec![8, 16];
        args.threads = vec![1];
        args.reference_spp = args.reference_spp.min(256);
    }
    if args.threads.is_empty() || args.threads.contains(&0) {
        return Err(CliError::input("--threads: give thread counts >= 1"));
    }
    args.frames.retain(|&f| f > 0);
    args.frames.sort_unstable();
    args.frames.dedup();
    args.frames
        .last()
        .copied()
        .ok_or_else(|| CliError::input("--frames: give frame counts >= 1"))
}

/// The labelled chains of `--chains` (or `--a`/`--b`): a preset is labelled by its name, a
/// `LABEL=SPEC` item by its label, `--a`/`--b` chains that are no preset `a` and `b`; a label
/// given twice gets `-2`, `-3` (the same chain compared with itself: a null test).
fn chain_specs(args: &AbArgs) -> Result<Vec<(String, crate::chain::ChainSpec)>, CliError> {
    use crate::chain::ChainSpec;
    let items: Vec<(&str, String, String)> = if args.chains.is_empty() {
        [("--a", &args.a, "a"), ("--b", &args.b, "b")]
            .into_iter()
            .map(|(flag, text, label)| {
                let label = if ChainSpec::preset(text).is_some() {
                    text
                } else {
                    label
                };
                (flag, label.to_string(), text.clone())
            })
            .collect()
    } else {
        args.chains
            .iter()
            .enumerate()
            .map(|(i, item)| {
                let (label, text) = match item.split_once('=') {
                    Some((l, t)) if !matches!(l.trim(), "raygen" | "trace" | "shade") => {
                        (l.trim().to_string(), t.to_string())
                    }
                    _ if ChainSpec::preset(item.trim()).is_some() => {
                        (item.trim().to_string(), item.clone())
                    }
                    _ => (format!("chain{}", i + 1), item.clone()),
                };
                ("--chains", label, text)
            })
            .collect()
    };
    if items.len() < 2 {
        return Err(CliError::input(
            "--chains: give two or more chains, e.g. stock,variance",
        ));
    }
    let mut out: Vec<(String, ChainSpec)> = Vec::new();
    for (flag, label, text) in items {
        let bad = |cause: String| CliError::input(format!("{flag} {text}: {cause}"));
        if label.is_empty()
            || !label
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_".contains(c))
        {
            return Err(bad(format!(
                "the label `{label}` may hold only letters, digits, `-` and `_`"
            )));
        }
        let spec = ChainSpec::parse(&text).map_err(bad)?;
        let mut unique = label.clone();
        let mut n = 1;
        while out.iter().any(|(l, _)| *l == unique) {
            n += 1;
            unique = format!("{label}-{n}");
        }
        out.push((unique, spec));
    }
    Ok(out)
}

/// Each chain's own stage keys, in `args.specs` order: `--set-a` for the first, `--set-b` for
/// the second, and every `--set LABEL.KEY=VALUE`, which is taken out of `args.set`. Host keys
/// apply to the scene of every chain, so they are refused here.
fn own_sets(args: &mut AbArgs) -> Result<Vec<Vec<(String, String)>>, CliError> {
    let mut own: Vec<Vec<(String, String)>> = vec![Vec::new(); args.specs.len()];
    own[0].clone_from(&args.set_a);
    own[1].clone_from(&args.set_b);
    let labels: Vec<String> = args.specs.iter().map(|(l, _)| l.clone()).collect();
    let mut rest = Vec::new();
    for (k, v) in std::mem::take(&mut args.set) {
        let target = k
            .split_once('.')
            .and_then(|(label, key)| Some((labels.iter().position(|l| l == label)?, key)));
        match target {
            Some((i, key)) => own[i].push((key.to_string(), v)),
            None => rest.push((k, v)),
        }
    }
    args.set = rest;
    for (i, sets) in own.iter().enumerate() {
        for (k, v) in sets {
            if crate::engine::keys::find(k).is_some() || k.starts_with("effects.") {
                return Err(CliError::input(format!(
                    "--set {}.{k}={v}: a host key applies to the scene of every chain; give it \
                     as --set {k}={v}",
                    labels[i]
                )));
            }
        }
        check_repeats(sets).map_err(CliError::input)?;
    }
    Ok(own)
}

/// The timed runs of sections 1, 2 and 5: for each thread count, the chains interleaved in
/// one process and repeated (`interleave`), their images written to the report.
fn timed_runs(
    args: &AbArgs,
    ctx: &Ctx,
    rep: &Report,
    last: u32,
    measure: &[u32],
    bar: &mut progress::Bar,
) -> Result<Vec<Run>, CliError> {
    let timing = interleave::Interleave {
        repeats: args.repeats,
        block: args
            .block
            .unwrap_or_else(|| interleave::Interleave::default_block(last)),
    };
    let mut runs = Vec::new();
    for &threads in &args.threads {
        bar.stage(&format!(
            "{} interleaved, {threads} thread(s), {last} frames, {} repeat(s)",
            args.chains.join(" + "),
            timing.repeats
        ));
        let group = interleave::interleaved_runs(
            ctx,
            &args.chains,
            threads,
            last,
            &args.frames,
            measure,
            timing,
            bar,
        )?;
        for r in &group {
            rep.write_png(&format!("frames_{}_{}t.png", r.chain, r.threads), &r.fb)?;
        }
        runs.extend(group);
    }
    Ok(runs)
}

/// Seconds per frame of every chain at every thread count of `args`, from a few frames of
/// each (the first frames, which cost the most in an adaptive chain: the estimate errs long).
fn frame_costs(args: &AbArgs, ctx: &Ctx, last: u32) -> Result<Vec<Vec<f64>>, CliError> {
    let frames = last.min(4);
    let mut costs = Vec::new();
    for &threads in &args.threads {
        let mut row = Vec::new();
        for name in &args.chains {
            let r = ctx.run(name, &[], threads, RenderLimits::frames(frames), &[], &[])?;
            row.push(r.outcome.seconds / f64::from(frames.max(1)));
        }
        costs.push(row);
    }
    Ok(costs)
}

/// Applies `--time-budget`: measures a frame of every chain, fits the plan into the budget
/// (`budget::fit`) and returns what was dropped, one line each.
fn apply_budget(
    args: &mut AbArgs,
    ctx: &Ctx,
    sections: &mut Sections,
    last: &mut u32,
    reference_secs: f64,
    sweep_sets: usize,
) -> Result<Vec<String>, CliError> {
    let Some(seconds) = args.time_budget else {
        return Ok(Vec::new());
    };
    let per_frame = frame_costs(args, ctx, *last)?;
    let pixels = f64::from(ctx.width) * f64::from(ctx.height);
    let costs = budget::Costs {
        per_frame,
        reference: reference_secs,
        equal_rays_frames: equal_rays_target(args, ctx) as f64 / pixels,
        sweep_frames: sweep_sets as f64 * f64::from(*last),
    };
    let wanted = budget::Plan {
        frames: args.frames.clone(),
        repeats: args.repeats,
        threads: args.threads.clone(),
        equal_rays: sections.equal_rays,
        sweep: sections.sweep,
    };
    let (plan, dropped) = budget::fit(&wanted, &costs, seconds);
    args.frames = plan.frames;
    args.repeats = plan.repeats;
    args.threads = plan.threads;
    sections.equal_rays = plan.equal_rays;
    sections.sweep = plan.sweep;
    *last = *args.frames.last().unwrap_or(last);
    Ok(dropped)
}

/// The primary rays of the equal-rays section: `--equal-rays`, or 20 million scaled to the
/// image as at 512x512, at least one per pixel.
fn equal_rays_target(args: &AbArgs, ctx: &Ctx) -> u64 {
    let pixels = u64::from(ctx.width) * u64::from(ctx.height);
    args.equal_rays
        .unwrap_or(20_000_000 * pixels / (512 * 512))
        .max(pixels)
}

/// Runs `tessera ab`.
pub fn run(mut args: AbArgs) -> Result<(), CliError> {
    let started = std::time::Instant::now();
    let mut last = normalise(&mut args)?;
    let own = own_sets(&mut args)?;
    let sweep = parse_sweep(&args.sweep)?;
    let mut sections = Sections::parse(&args.sections)?;
    check_repeats(&args.set).map_err(CliError::input)?;
    // Before the scene is built: a typo in the report path must not cost the runs.
    super::outputs::check_report_dir("--report", &args.report)?;
    // The scene's [render.set] first, then the command line's, as in `render`: host keys
    // apply to the scene of every chain, stage keys go to each chain that declares them.
    let options = JobOptions {
        resolution: args.resolution,
        seed: args.seed,
        threads: None,
        plugin_dirs: args.dirs.plugin_dir.clone(),
        defines: args.define.clone(),
    };
    let job = super::prepare_job(&args.scene, &args.set, None, &options, false)?;
    let (width, height) = job.size;
    let (scene, settings, registry) = (job.scene, job.settings, job.registry);
    let (scene_sets, cli_sets) = (job.scene_sets, job.sets);
    let chains = Chains::load(&registry, &args.specs, &[&scene_sets, &cli_sets], &own)?;
    // The sweep varies the thesis's parameters: it runs on the first chain declaring all three.
    let sweep_chain = adaptive_chain(&chains, &args.chains)?;
    let mut omitted = Vec::new();
    if sections.sweep && sweep_chain.is_none() {
        sections.sweep = false;
        omitted.push(
            "4. Adaptive parameter sweep: left out, as no chain declares the thesis's \
             parameters epsilon, n and n_eps."
                .to_string(),
        );
    }
    std::fs::create_dir_all(&args.report)
        .map_err(|e| CliError::input(format!("{}: {e}", args.report.display())))?;
    let mut log = String::new();
    let scene_name = scene.name.clone();
    let reference = if sections.reference() {
        // The reference uses another seed than the compared runs, so their noise is
        // independent.
        let ref_settings = EngineSettings {
            seed: args.seed.wrapping_add(1),
            ..settings
        };
        let ref_engine = Engine::new(scene.clone(), ref_settings);
        let (spp, log) = (args.reference_spp, &mut log);
        reference::reference(&args, &ref_engine, &registry, width, height, spp, log)?
    } else {
        let _ = writeln!(log, "no reference (sections without error figures)");
        vec![[0.0; 3]; (width * height) as usize]
    };
    let engine = std::sync::Arc::new(Engine::new(scene, settings));
    let ctx = Ctx {
        engine: std::sync::Arc::clone(&engine),
        chains,
        reference,
        width,
        height,
    };
    let dropped = match args.time_budget {
        Some(budget) => {
            let left = budget - started.elapsed().as_secs_f64();
            args.time_budget = Some(left.max(1e-3));
            let (s, n) = (&mut sections, sweep.len());
            apply_budget(&mut args, &ctx, s, &mut last, 0.0, n)?
        }
        None => Vec::new(),
    };
    for d in &dropped {
        eprintln!("ab: --time-budget: dropped {d}");
    }
    let title = format!("tessera A/B: {} on {scene_name}", args.chains.join(" vs "));
    let mut rep = Report::new(args.report.clone(), &title);
    let measure = if sections.errors {
        error_frames(last, &args.frames)
    } else {
        Vec::new()
    };
    let pixels = u64::from(width) * u64::from(height);
    let chain_count = args.chains.len() as u64;
    let mut total = 0;
    if sections.runs() {
        total +=
            args.threads.len() as u64 * u64::from(args.repeats) * chain_count * u64::from(last);
    }
    if sections.equal_rays {
        total += chain_count * equal_rays_target(&args, &ctx) / pixels.max(1);
    }
    if sections.sweep {
        total += sweep.len() as u64 * u64::from(last);
    }
    let mut bar = progress::Bar::new(total, false);
    let runs = if sections.runs() {
        timed_runs(&args, &ctx, &rep, last, &measure, &mut bar)?
    } else {
        Vec::new()
    };
    header::header(&mut rep, &ctx, &args.chains)?;
    rep.para(&format!(
        "Scene {}, {width}x{height}, seed {}, integrator {}, max depth {}, effects: {}. {} Error \
         metrics against the reference: MRSE = mean over pixels and channels of \
         (v-r)^2/(r+0.01)^2 (pbrt-v4), RMSE, relMSE = mean of (v-r)^2/(r^2+{RELMSE_EPSILON}). \
         Time spent measuring error is excluded from render time. Timed runs: the chains \
         interleaved in one process, {} repeat(s), each time the median over the repeats \
         (docs/ab-method.md).",
        args.scene,
        args.seed,
        engine.settings.integrator.name(),
        engine.settings.max_depth,
        engine.effects.names().join(", "),
        log.trim(),
        args.repeats,
    ));
    if let Some(budget) = args.time_budget {
        rep.para(&format!(
            "--time-budget: {} left for the runs; dropped: {}.",
            progress::clock(budget),
            if dropped.is_empty() {
                "nothing".to_string()
            } else {
                dropped.join(", ")
            }
        ));
    }
    let page = Page {
        args: &args,
        ctx: &ctx,
        runs: &runs,
        last,
        bar: std::cell::RefCell::new(bar),
    };
    if sections.times {
        sections::times(&mut rep, &page)?;
    }
    if sections.errors {
        sections::errors(&mut rep, &page)?;
    }
    if sections.equal_rays {
        sections::equal_rays(&mut rep, &page)?;
    }
    if let Some(chain) = sweep_chain.filter(|_| sections.sweep) {
        sections::sweep(&mut rep, &page, &chain, &sweep)?;
    }
    if sections.aovs {
        sections::aovs(&mut rep, &page)?;
    }
    for line in &omitted {
        rep.para(line);
    }
    page.bar.borrow_mut().finish();
    let html = rep.finish()?;
    eprintln!("ab: report written to {}", html.display());
    Ok(())
}

/// The first chain whose stages declare `epsilon`, `n` and `n_eps` (the thesis's adaptive
/// parameters, which the sweep varies).
fn adaptive_chain(chains: &Chains, labels: &[String]) -> Result<Option<String>, CliError> {
    for label in labels {
        let chain = chains.build(label, &[])?;
        let declared = |name: &str| {
            chain
                .slots()
                .iter()
                .any(|(s, _)| s.params.iter().any(|p| p.name.as_str() == name))
        };
        if ["epsilon", "n", "n_eps"].iter().all(|n| declared(n)) {
            return Ok(Some(label.clone()));
        }
    }
    Ok(None)
}
