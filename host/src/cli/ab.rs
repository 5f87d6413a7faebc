//! Provides `tessera ab`: runs two chains on the same scene, seed and threads and writes a report
//! (report.html, report.md, CSV, SVG plots, PNG images) of what each unit of accuracy costs in
//! time — the thesis's section 9 and more: frames vs time, error vs time against a reference,
//! equal primary rays, the adaptive parameter sweep, and the adaptive AOVs.
//!
//! The reference is a stock render with many samples, cached by a hash of the scene file,
//! resolution, samples, seed, depth, integrator and effects (or a user EXR via `--reference`);
//! never an adaptive one.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use base64::Engine as _;
use plotters::prelude::*;

use super::{parse_resolution, parse_set, CliError, PluginDirs};
use crate::chain::{self, ChainSpec, Registry, RenderLimits, RenderOutcome};
use crate::engine::{Engine, EngineSettings};
use crate::film::metrics::{errors, Errors, RELMSE_EPSILON};
use crate::film::{aov, output, Framebuffer};
use crate::scene;

/// Arguments of `tessera ab`.
#[derive(clap::Args, Debug, Clone)]
pub struct AbArgs {
    /// Scene (built-in name, scene file or mesh).
    #[arg(value_name = "SCENE")]
    pub scene: String,
    /// Chain A (a preset: stock or adaptive).
    #[arg(long, default_value = "stock")]
    pub a: String,
    /// Chain B.
    #[arg(long, default_value = "adaptive")]
    pub b: String,
    /// Frame counts to time (the largest is the length of each run).
    #[arg(
        long,
        value_name = "LIST",
        value_delimiter = ',',
        default_value = "100,300,1000"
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
    /// both chains; a stage parameter goes to each chain that declares it. A key that neither
    /// the host nor either chain knows is an error.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
    pub set: Vec<(String, String)>,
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
    /// Small and fast: 48x48, frames 8,16, one thread, a 256-spp reference.
    #[arg(long)]
    pub quick: bool,
    /// Where else to look for plugins.
    #[command(flatten)]
    pub dirs: PluginDirs,
}

/// One error measurement during a run.
#[derive(Debug, Clone, Copy)]
struct Checkpoint {
    frames: u32,
    seconds: f64,
    rays: u64,
    errors: Errors,
}

/// One run of one chain.
struct Run {
    chain: String,
    threads: usize,
    /// Render seconds to reach each of `AbArgs::frames`.
    frame_times: Vec<(u32, f64)>,
    checkpoints: Vec<Checkpoint>,
    /// (seconds, active fraction) per frame.
    active: Vec<(f64, f64)>,
    outcome: RenderOutcome,
    fb: Framebuffer,
}

fn hash(bytes: &[u8], mut h: u64) -> u64 {
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x100_0000_01b3);
    }
    h
}

/// Frames at which to measure error: powers of two and the timed counts, up to `last`.
fn error_frames(last: u32, timed: &[u32]) -> Vec<u32> {
    let mut v: Vec<u32> = (0..32)
        .map(|k| 1u32 << k)
        .take_while(|&f| f <= last)
        .collect();
    v.extend(timed.iter().copied().filter(|&f| f <= last));
    v.push(last);
    v.sort_unstable();
    v.dedup();
    v
}

/// The chain preset `name`.
fn preset(name: &str) -> Result<ChainSpec, CliError> {
    ChainSpec::preset(name).ok_or_else(|| {
        CliError::input(format!(
            "--a/--b {name}: unknown chain (known: stock, adaptive)"
        ))
    })
}

/// Every `--set` key the stages of `spec` accept: `param`, `stage.param` and
/// `plugin-name.param`.
fn declared_keys(registry: &Registry, spec: &ChainSpec) -> Result<Vec<String>, CliError> {
    let probe = chain::build_chain(registry, spec, &[], &[]).map_err(CliError::input)?;
    Ok([&probe.raygen, &probe.trace, &probe.shade]
        .iter()
        .flat_map(|s| {
            let stage = s.plugin.manifest.stage.cli_name().to_string();
            let name = s.name().to_string();
            s.plugin.manifest.params.iter().flat_map(move |p| {
                [
                    p.name.to_string(),
                    format!("{stage}.{}", p.name),
                    format!("{name}.{}", p.name),
                ]
            })
        })
        .collect())
}

/// Applies the host's keys of `sets` to `settings` and `overrides` and checks that every other
/// key is a parameter of one of `chains`; returns the stage keys.
fn route_sets(
    registry: &Registry,
    chains: &[&str],
    sets: &[(String, String)],
    settings: &mut EngineSettings,
    overrides: &mut crate::scene::EffectOverrides,
) -> Result<Vec<(String, String)>, CliError> {
    let stage_sets = super::render::apply_host_keys(sets, settings, overrides)?;
    let mut known: Vec<String> = Vec::new();
    for name in chains {
        for k in declared_keys(registry, &preset(name)?)? {
            if !known.contains(&k) {
                known.push(k);
            }
        }
    }
    for (k, _) in &stage_sets {
        if !known.contains(k) {
            let mut accepted: Vec<&str> = super::render::HOST_KEYS.to_vec();
            accepted.extend(known.iter().map(String::as_str));
            return Err(CliError::input(format!(
                "--set {k}: no such key in the host or the {} chains (accepted: {})",
                chains.join(" and "),
                accepted.join(", ")
            )));
        }
    }
    Ok(stage_sets)
}

struct Ctx<'a> {
    engine: &'a Engine,
    registry: Registry,
    reference: Vec<[f32; 3]>,
    width: u32,
    height: u32,
    sets: Vec<(String, String)>,
}

impl Ctx<'_> {
    fn chain(&self, name: &str, extra: &[(String, String)]) -> Result<chain::Chain, CliError> {
        let spec = preset(name)?;
        // One --set list serves both chains: each takes the keys it declares (`run` has
        // checked that every key is declared by one of them).
        let declared = declared_keys(&self.registry, &spec)?;
        let sets: Vec<(String, String)> = self
            .sets
            .iter()
            .chain(extra)
            .filter(|(k, _)| declared.contains(k))
            .cloned()
            .collect();
        chain::build_chain(&self.registry, &spec, &sets, &[]).map_err(CliError::input)
    }

    fn errors_of(&self, fb: &Framebuffer) -> Errors {
        errors(
            fb.colors().iter().map(|c| [c[0], c[1], c[2]]),
            &self.reference,
        )
    }

    /// Renders `chain` with error checkpoints at `measure` (their cost excluded).
    fn run(
        &self,
        name: &str,
        extra: &[(String, String)],
        threads: usize,
        limits: RenderLimits,
        timed: &[u32],
        measure: &[u32],
    ) -> Result<Run, CliError> {
        let mut chain = self.chain(name, extra)?;
        let mut fb = Framebuffer::new(self.width, self.height);
        let mut frame_times = Vec::new();
        let mut checkpoints = Vec::new();
        let mut per_frame = Vec::new();
        let outcome = chain::render(
            self.engine,
            &mut chain,
            &mut fb,
            threads,
            limits,
            |f, secs, fb| {
                per_frame.push(secs);
                if timed.contains(&f) {
                    frame_times.push((f, secs));
                }
                if measure.contains(&f) {
                    let rays = fb.sample_counts().iter().map(|&s| u64::from(s)).sum();
                    checkpoints.push(Checkpoint {
                        frames: f,
                        seconds: secs,
                        rays,
                        errors: self.errors_of(fb),
                    });
                }
            },
        )
        .map_err(CliError::runtime)?;
        if let Some(e) = &outcome.error {
            return Err(CliError::runtime(e));
        }
        let pixels = f64::from(self.width) * f64::from(self.height);
        let active = per_frame
            .iter()
            .zip(&outcome.active_pixels)
            .map(|(&t, &a)| (t, a as f64 / pixels))
            .collect();
        Ok(Run {
            chain: name.to_string(),
            threads,
            frame_times,
            checkpoints,
            active,
            outcome,
            fb,
        })
    }
}

/// The reference image: a user EXR or a cached stock render.
fn reference(
    args: &AbArgs,
    engine: &Engine,
    registry: &Registry,
    width: u32,
    height: u32,
    spp: u32,
    log: &mut String,
) -> Result<Vec<[f32; 3]>, CliError> {
    if let Some(p) = &args.reference {
        let img = output::read_exr(p).map_err(CliError::input)?;
        if (img.width, img.height) != (width as usize, height as usize) {
            return Err(CliError::input(format!(
                "{}: reference is {}x{}, the render is {width}x{height}",
                p.display(),
                img.width,
                img.height
            )));
        }
        let _ = writeln!(log, "reference: {} (user supplied)", p.display());
        return Ok(img.rgb);
    }
    let scene_bytes =
        std::fs::read(&args.scene).unwrap_or_else(|_| args.scene.clone().into_bytes());
    let mut h = hash(&scene_bytes, 0xcbf2_9ce4_8422_2325);
    h = hash(
        format!(
            "{width}x{height}:{spp}:{}:{}:{}:{}:{}",
            args.seed,
            engine.settings.max_depth,
            engine.settings.rr_depth,
            engine.settings.integrator.name(),
            engine.effects.names().join("+")
        )
        .as_bytes(),
        h,
    );
    let cache = std::env::var_os("XDG_CACHE_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".cache")))
        .unwrap_or_else(std::env::temp_dir)
        .join("tessera/references");
    let file = cache.join(format!("{h:016x}.exr"));
    if let Ok(img) = output::read_exr(&file) {
        if (img.width, img.height) == (width as usize, height as usize) {
            let _ = writeln!(
                log,
                "reference: cached {} ({spp} spp stock)",
                file.display()
            );
            return Ok(img.rgb);
        }
    }
    let mut chain = chain::build_chain(
        registry,
        &ChainSpec::preset("stock").expect("preset"),
        &[],
        &[],
    )
    .map_err(CliError::input)?;
    let mut fb = Framebuffer::new(width, height);
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let outcome = chain::render(
        engine,
        &mut chain,
        &mut fb,
        threads,
        RenderLimits::frames(spp),
        |_, _, _| {},
    )
    .map_err(CliError::runtime)?;
    std::fs::create_dir_all(&cache)
        .map_err(|e| CliError::runtime(format!("{}: {e}", cache.display())))?;
    output::write_exr(&file, &fb).map_err(CliError::runtime)?;
    let _ = writeln!(
        log,
        "reference: rendered {spp} spp stock in {:.1} s, cached as {}",
        outcome.seconds,
        file.display()
    );
    Ok(fb.colors().iter().map(|c| [c[0], c[1], c[2]]).collect())
}

fn plot_err(e: impl std::fmt::Display) -> CliError {
    CliError::runtime(format!("plot: {e}"))
}

const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// A line plot as an SVG string; `log` makes both axes logarithmic.
fn line_plot(
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[(String, Vec<(f64, f64)>)],
    log: bool,
) -> Result<String, CliError> {
    let pts = series
        .iter()
        .flat_map(|(_, s)| s.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite() && (!log || (*x > 0.0 && *y > 0.0)));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (1e-3, 1.0, 1e-3, 1.0);
    }
    if log {
        (x0, x1, y0, y1) = (x0 * 0.8, x1 * 1.25, y0 * 0.8, y1 * 1.25);
    } else {
        let pad = (y1 - y0).abs().max(1e-9) * 0.05;
        (x0, y0, y1) = (x0.min(0.0), y0.min(0.0), y1 + pad);
        x1 = x1.max(x0 + 1e-9);
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 400)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut b = ChartBuilder::on(&root);
        b.caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70);
        macro_rules! draw {
            ($chart:expr) => {{
                let mut chart = $chart;
                chart
                    .configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(y_desc)
                    .draw()
                    .map_err(plot_err)?;
                for (i, (name, s)) in series.iter().enumerate() {
                    let c = COLOURS[i % COLOURS.len()];
                    let data: Vec<(f64, f64)> = s
                        .iter()
                        .copied()
                        .filter(|(x, y)| {
                            x.is_finite() && y.is_finite() && (!log || (*x > 0.0 && *y > 0.0))
                        })
                        .collect();
                    chart
                        .draw_series(LineSeries::new(data.clone(), c.stroke_width(2)))
                        .map_err(plot_err)?
                        .label(name.as_str())
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                        });
                    chart
                        .draw_series(data.iter().map(|&p| Circle::new(p, 3, c.filled())))
                        .map_err(plot_err)?;
                }
                chart
                    .configure_series_labels()
                    .border_style(BLACK)
                    .background_style(WHITE.mix(0.9))
                    .draw()
                    .map_err(plot_err)?;
            }};
        }
        if log {
            draw!(b
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(plot_err)?);
        } else {
            draw!(b.build_cartesian_2d(x0..x1, y0..y1).map_err(plot_err)?);
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

/// Time at which a run's error (MRSE) first drops to `level`, interpolated log-log between
/// checkpoints; `None` if it never does.
fn time_to_error(run: &Run, level: f64) -> Option<f64> {
    let c = &run.checkpoints;
    for w in c.windows(2) {
        let (a, b) = (w[0], w[1]);
        if a.errors.mrse >= level && b.errors.mrse <= level && a.seconds > 0.0 {
            let t = (level.ln() - a.errors.mrse.ln()) / (b.errors.mrse.ln() - a.errors.mrse.ln());
            let t = if t.is_finite() { t } else { 1.0 };
            return Some((a.seconds.ln() + t * (b.seconds.ln() - a.seconds.ln())).exp());
        }
    }
    c.first()
        .filter(|f| f.errors.mrse <= level)
        .map(|f| f.seconds)
}

/// The report being written: Markdown and HTML side by side.
struct Report {
    dir: PathBuf,
    md: String,
    html: String,
}

impl Report {
    fn heading(&mut self, text: &str) {
        let _ = writeln!(self.md, "\n## {text}\n");
        let _ = writeln!(self.html, "<h2>{}</h2>", esc(text));
    }
    fn para(&mut self, text: &str) {
        let _ = writeln!(self.md, "{text}\n");
        let _ = writeln!(self.html, "<p>{}</p>", esc(text));
    }
    fn table(&mut self, header: &[&str], rows: &[Vec<String>]) {
        let _ = writeln!(self.md, "| {} |", header.join(" | "));
        let _ = writeln!(self.md, "|{}", "---|".repeat(header.len()));
        for r in rows {
            let _ = writeln!(self.md, "| {} |", r.join(" | "));
        }
        self.md.push('\n');
        self.html.push_str("<table><tr>");
        for h in header {
            let _ = write!(self.html, "<th>{}</th>", esc(h));
        }
        self.html.push_str("</tr>");
        for r in rows {
            self.html.push_str("<tr>");
            for c in r {
                let _ = write!(self.html, "<td>{}</td>", esc(c));
            }
            self.html.push_str("</tr>");
        }
        self.html.push_str("</table>\n");
    }
    fn svg(&mut self, name: &str, svg: &str, alt: &str) -> Result<(), CliError> {
        output::write_text(&self.dir.join(name), svg).map_err(CliError::runtime)?;
        let _ = writeln!(self.md, "![{alt}]({name})\n");
        let data = base64::engine::general_purpose::STANDARD.encode(svg.as_bytes());
        let _ = writeln!(
            self.html,
            "<figure><img alt=\"{}\" src=\"data:image/svg+xml;base64,{data}\"><figcaption>{}</figcaption></figure>",
            esc(alt),
            esc(alt)
        );
        Ok(())
    }
    /// Embeds PNG files (already written into the report directory) side by side.
    fn pngs(&mut self, items: &[(String, String)]) -> Result<(), CliError> {
        self.html.push_str("<div class=\"row\">");
        for (file, caption) in items {
            let bytes = std::fs::read(self.dir.join(file))
                .map_err(|e| CliError::runtime(format!("{file}: {e}")))?;
            let data = base64::engine::general_purpose::STANDARD.encode(&bytes);
            let _ = write!(
                self.html,
                "<figure><img alt=\"{}\" src=\"data:image/png;base64,{data}\"><figcaption>{}</figcaption></figure>",
                esc(caption),
                esc(caption)
            );
            let _ = write!(self.md, "![{caption}]({file}) ");
        }
        self.html.push_str("</div>\n");
        self.md.push_str("\n\n");
        Ok(())
    }
}

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn csv(dir: &Path, name: &str, header: &str, rows: &[String]) -> Result<(), CliError> {
    let mut text = format!("{header}\n");
    for r in rows {
        text.push_str(r);
        text.push('\n');
    }
    output::write_text(&dir.join(name), &text).map_err(CliError::runtime)
}

/// Runs `tessera ab`.
pub fn run(mut args: AbArgs) -> Result<(), CliError> {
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
    let last = *args
        .frames
        .last()
        .ok_or_else(|| CliError::input("--frames: give frame counts >= 1"))?;
    let sweep: Vec<(f64, i64, i64)> = args
        .sweep
        .iter()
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
        .collect::<Result<_, _>>()?;
    const SECTIONS: &[&str] = &["times", "errors", "equal-rays", "sweep", "aovs"];
    if let Some(bad) = args
        .sections
        .iter()
        .find(|s| !SECTIONS.contains(&s.as_str()))
    {
        return Err(CliError::input(format!(
            "--sections {bad}: unknown section (known: {})",
            SECTIONS.join(", ")
        )));
    }
    let section = |name: &str| args.sections.iter().any(|s| s == name);
    let (times, errors_on, equal_rays, sweep_on, aovs) = (
        section("times"),
        section("errors"),
        section("equal-rays"),
        section("sweep"),
        section("aovs"),
    );
    let runs_needed = times || errors_on || aovs;
    let needs_reference = errors_on || equal_rays || sweep_on;
    // Before the scene is built: a typo in the report path must not cost the runs.
    super::outputs::check_report_dir("--report", &args.report)?;
    let mut scene = scene::load(&args.scene).map_err(CliError::input)?;
    let (width, height) = args.resolution.unwrap_or(scene.resolution);
    scene.camera.info(width, height).map_err(CliError::input)?;
    let registry = Registry::new(&args.dirs.plugin_dir);
    // The scene's [render.set] first, then the command line's, as in `render`.
    let sets: Vec<(String, String)> = scene
        .render_set
        .iter()
        .chain(args.set.iter())
        .cloned()
        .collect();
    let mut settings = EngineSettings::for_scene(&scene, args.seed);
    let mut overrides = scene.effect_overrides;
    let mut chains = vec![args.a.as_str(), args.b.as_str()];
    if sweep_on {
        chains.push("adaptive");
    }
    let stage_sets = route_sets(&registry, &chains, &sets, &mut settings, &mut overrides)?;
    scene.effect_overrides = overrides;
    std::fs::create_dir_all(&args.report)
        .map_err(|e| CliError::input(format!("{}: {e}", args.report.display())))?;
    let mut log = String::new();
    let scene_name = scene.name.clone();
    // The reference uses another seed than the compared runs, so their noise is independent.
    let ref_engine = Engine::new(
        scene.clone(),
        EngineSettings {
            seed: args.seed.wrapping_add(1),
            ..settings
        },
    );
    let reference = if needs_reference {
        reference(
            &args,
            &ref_engine,
            &registry,
            width,
            height,
            args.reference_spp,
            &mut log,
        )?
    } else {
        let _ = writeln!(log, "no reference (sections without error figures)");
        vec![[0.0; 3]; (width * height) as usize]
    };
    drop(ref_engine);
    let engine = Engine::new(scene, settings);
    let ctx = Ctx {
        engine: &engine,
        registry,
        reference,
        width,
        height,
        sets: stage_sets,
    };
    let dir = args.report.clone();
    let measure = if errors_on {
        error_frames(last, &args.frames)
    } else {
        Vec::new()
    };

    // 1 + 2: frames vs time and error vs time, per chain and thread count.
    let mut runs = Vec::new();
    for &threads in args.threads.iter().filter(|_| runs_needed) {
        for name in [&args.a, &args.b] {
            eprintln!("ab: {name} chain, {threads} threads, {last} frames");
            runs.push(ctx.run(
                name,
                &[],
                threads,
                RenderLimits::frames(last),
                &args.frames,
                &measure,
            )?);
        }
    }
    let label = |r: &Run| format!("{} ({} thr)", r.chain, r.threads);
    for r in &runs {
        let file = format!("frames_{}_{}t.png", r.chain, r.threads);
        output::write_png(&dir.join(file), &r.fb).map_err(CliError::runtime)?;
    }

    let mut rep = Report {
        dir: dir.clone(),
        md: String::new(),
        html: String::new(),
    };
    let title = format!("tessera A/B: {} vs {} on {scene_name}", args.a, args.b);
    let _ = writeln!(rep.md, "# {title}\n");
    let _ = writeln!(
        rep.html,
        "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{}</title><style>\
         body{{font-family:sans-serif;max-width:1100px;margin:2em auto;}}\
         table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #999;padding:3px 8px;text-align:right}}\
         figure{{display:inline-block;margin:6px}}img{{max-width:100%;image-rendering:pixelated}}\
         .row img{{width:256px}}</style></head><body><h1>{}</h1>",
        esc(&title),
        esc(&title)
    );
    rep.para(&format!(
        "Scene {}, {width}x{height}, seed {}, integrator {}, max depth {}, effects: {}. {} Error \
         metrics against the reference: MRSE = mean over pixels and channels of \
         (v-r)^2/(r+0.01)^2 (pbrt-v4), RMSE, relMSE = mean of (v-r)^2/(r^2+{RELMSE_EPSILON}). \
         Time spent measuring error is excluded from render time.",
        args.scene,
        args.seed,
        engine.settings.integrator.name(),
        engine.settings.max_depth,
        engine.effects.names().join(", "),
        log.trim()
    ));

    if times {
        rep.heading("1. Frames vs time");
        let mut rows = Vec::new();
        let mut csv_rows = Vec::new();
        for &threads in &args.threads {
            let pair: Vec<&Run> = runs.iter().filter(|r| r.threads == threads).collect();
            for &f in &args.frames {
                let t = |r: &Run| {
                    r.frame_times
                        .iter()
                        .find(|(g, _)| *g == f)
                        .map_or(f64::NAN, |x| x.1)
                };
                let (ta, tb) = (t(pair[0]), t(pair[1]));
                rows.push(vec![
                    threads.to_string(),
                    f.to_string(),
                    format!("{ta:.2}"),
                    format!("{tb:.2}"),
                    format!("{:.2}x", ta / tb),
                ]);
                csv_rows.push(format!("{threads},{f},{ta:.4},{tb:.4}"));
            }
        }
        rep.table(
            &[
                "threads",
                "frames",
                &format!("{} (s)", args.a),
                &format!("{} (s)", args.b),
                "speed-up B",
            ],
            &rows,
        );
        csv(
            &dir,
            "frames_time.csv",
            &format!("threads,frames,{}_s,{}_s", args.a, args.b),
            &csv_rows,
        )?;
        let series: Vec<(String, Vec<(f64, f64)>)> = runs
            .iter()
            .map(|r| {
                (
                    label(r),
                    r.frame_times
                        .iter()
                        .map(|&(f, t)| (f64::from(f), t))
                        .collect(),
                )
            })
            .collect();
        let svg = line_plot(
            "Render time vs frames (thesis Abb. 18/29)",
            "frames",
            "wall time (s)",
            &series,
            false,
        )?;
        rep.svg("frames_time.svg", &svg, "render time vs frames")?;
    }
    if errors_on {
        rep.heading("2. Accuracy vs time");
        let mut csv_rows = Vec::new();
        for r in &runs {
            for c in &r.checkpoints {
                csv_rows.push(format!(
                    "{},{},{},{:.6},{},{:.6e},{:.6e},{:.6e}",
                    r.chain,
                    r.threads,
                    c.frames,
                    c.seconds,
                    c.rays,
                    c.errors.mrse,
                    c.errors.rmse,
                    c.errors.relmse
                ));
            }
        }
        csv(
            &dir,
            "error_time.csv",
            "chain,threads,frames,seconds,primary_rays,mrse,rmse,relmse",
            &csv_rows,
        )?;
        let series: Vec<(String, Vec<(f64, f64)>)> = runs
            .iter()
            .map(|r| {
                (
                    label(r),
                    r.checkpoints
                        .iter()
                        .map(|c| (c.seconds, c.errors.mrse))
                        .collect(),
                )
            })
            .collect();
        let svg = line_plot(
            "MRSE vs render time (log-log)",
            "wall time (s)",
            "MRSE",
            &series,
            true,
        )?;
        rep.svg("error_time.svg", &svg, "error vs time")?;
        let mut rows = Vec::new();
        for &threads in &args.threads {
            let pair: Vec<&Run> = runs.iter().filter(|r| r.threads == threads).collect();
            let (a, b) = (pair[0], pair[1]);
            let worst = a.checkpoints.first().map_or(1.0, |c| c.errors.mrse);
            let best = a.checkpoints.last().map_or(1.0, |c| c.errors.mrse);
            // Four levels between chain A's first and last error (A reaches all of them).
            for k in 1..=4 {
                let level = (worst.ln() + (best.ln() - worst.ln()) * f64::from(k) / 5.0).exp();
                let (ta, tb) = (time_to_error(a, level), time_to_error(b, level));
                let f = |t: Option<f64>| t.map_or("not reached".to_string(), |t| format!("{t:.3}"));
                let speed = match (ta, tb) {
                    (Some(x), Some(y)) if y > 0.0 => format!("{:.2}x", x / y),
                    _ => "-".into(),
                };
                rows.push(vec![
                    threads.to_string(),
                    format!("{level:.3e}"),
                    f(ta),
                    f(tb),
                    speed,
                ]);
            }
            let last_a = a.checkpoints.last().map(|c| c.errors).unwrap_or_default();
            let last_b = b.checkpoints.last().map(|c| c.errors).unwrap_or_default();
            rep.para(&format!(
            "{threads} thread(s), after {last} frames: {} MRSE {:.3e} RMSE {:.3e} relMSE {:.3e}; \
             {} MRSE {:.3e} RMSE {:.3e} relMSE {:.3e}.",
            args.a,
            last_a.mrse,
            last_a.rmse,
            last_a.relmse,
            args.b,
            last_b.mrse,
            last_b.rmse,
            last_b.relmse
        ));
        }
        rep.table(
            &[
                "threads",
                "MRSE level",
                &format!("{} time (s)", args.a),
                &format!("{} time (s)", args.b),
                "speed-up at equal error",
            ],
            &rows,
        );
    }
    let threads = *args.threads.iter().max().unwrap_or(&1);
    // 3: equal primary rays.
    if equal_rays {
        rep.heading("3. Equal primary rays (thesis 9.2.2)");
        let pixels = u64::from(width) * u64::from(height);
        let target = args
            .equal_rays
            .unwrap_or(20_000_000 * pixels / (512 * 512))
            .max(pixels);
        let mut items = Vec::new();
        let mut rows = Vec::new();
        let mut csv_rows = Vec::new();
        for name in [&args.a, &args.b] {
            let limits = RenderLimits {
                frames: 1_000_000,
                until_converged: true,
                ray_limit: Some(target),
                ..RenderLimits::frames(0)
            };
            let r = ctx.run(name, &[], threads, limits, &[], &[])?;
            let e = ctx.errors_of(&r.fb);
            let file = format!("equal_rays_{name}.png");
            output::write_png(&dir.join(&file), &r.fb).map_err(CliError::runtime)?;
            items.push((
                file,
                format!(
                    "{name}: {} frames, {:.2} s, MRSE {:.3e}",
                    r.outcome.frames, r.outcome.seconds, e.mrse
                ),
            ));
            rows.push(vec![
                name.to_string(),
                r.outcome.rays_primary.to_string(),
                r.outcome.frames.to_string(),
                format!("{:.2}", r.outcome.seconds),
                format!("{:.3e}", e.mrse),
                format!("{:.3e}", e.rmse),
                format!("{:.3e}", e.relmse),
            ]);
            csv_rows.push(format!(
                "{name},{threads},{},{},{:.4},{:.6e},{:.6e},{:.6e}",
                r.outcome.rays_primary,
                r.outcome.frames,
                r.outcome.seconds,
                e.mrse,
                e.rmse,
                e.relmse
            ));
        }
        csv(
            &dir,
            "equal_rays.csv",
            "chain,threads,primary_rays,frames,seconds,mrse,rmse,relmse",
            &csv_rows,
        )?;
        let ref_fb_png = "reference.png".to_string();
        output::write_png_rgb(
            &dir.join(&ref_fb_png),
            width,
            height,
            ctx.reference.iter().copied(),
        )
        .map_err(CliError::runtime)?;
        items.push((
            ref_fb_png,
            format!("reference ({} spp stock)", args.reference_spp),
        ));
        rep.para(&format!(
            "Both chains until {target} primary rays (or convergence), {threads} thread(s)."
        ));
        rep.table(
            &[
                "chain",
                "primary rays",
                "frames",
                "time (s)",
                "MRSE",
                "RMSE",
                "relMSE",
            ],
            &rows,
        );
        rep.pngs(&items)?;
    }
    // 4: the parameter sweep (thesis 9.1).
    if sweep_on {
        rep.heading("4. Adaptive parameter sweep (thesis 9.1)");
        let mut rows = Vec::new();
        let mut csv_rows = Vec::new();
        let mut items = Vec::new();
        for (i, (eps, n, neps)) in sweep.iter().enumerate() {
            let sets = vec![
                ("epsilon".to_string(), eps.to_string()),
                ("n".to_string(), n.to_string()),
                ("n_eps".to_string(), neps.to_string()),
            ];
            let limits = RenderLimits {
                until_converged: true,
                ..RenderLimits::frames(last)
            };
            let r = ctx.run("adaptive", &sets, threads, limits, &[], &[])?;
            let e = ctx.errors_of(&r.fb);
            let file = format!("sweep_{i}.png");
            output::write_png(&dir.join(&file), &r.fb).map_err(CliError::runtime)?;
            let conv = if r.outcome.converged { "yes" } else { "no" };
            items.push((
                file,
                format!(
                    "eps {eps}, n {n}, n_eps {neps}: MRSE {:.3e}, {:.2} s, converged {conv}",
                    e.mrse, r.outcome.seconds
                ),
            ));
            rows.push(vec![
                eps.to_string(),
                n.to_string(),
                neps.to_string(),
                r.outcome.frames.to_string(),
                format!("{:.2}", r.outcome.seconds),
                r.outcome.rays_primary.to_string(),
                format!("{:.3e}", e.mrse),
                conv.to_string(),
            ]);
            csv_rows.push(format!(
                "{eps},{n},{neps},{},{:.4},{},{:.6e},{:.6e},{:.6e},{}",
                r.outcome.frames,
                r.outcome.seconds,
                r.outcome.rays_primary,
                e.mrse,
                e.rmse,
                e.relmse,
                r.outcome.converged
            ));
        }
        rep.para(&format!(
            "Adaptive chain until convergence or {last} frames, {threads} thread(s)."
        ));
        rep.table(
            &[
                "epsilon",
                "n",
                "n_eps",
                "frames",
                "time (s)",
                "primary rays",
                "MRSE",
                "converged",
            ],
            &rows,
        );
        csv(
            &dir,
            "sweep.csv",
            "epsilon,n,n_eps,frames,seconds,primary_rays,mrse,rmse,relmse,converged",
            &csv_rows,
        )?;
        rep.pngs(&items)?;
    }
    // 5: per adaptive run: active fraction over time, heatmap, difference x100.
    if aovs {
        rep.heading("5. Adaptive runs: active pixels, samples, difference");
        let adaptive_runs: Vec<&Run> = runs.iter().filter(|r| r.chain == "adaptive").collect();
        if adaptive_runs.is_empty() {
            rep.para("Neither chain is adaptive.");
        } else {
            let series: Vec<(String, Vec<(f64, f64)>)> = adaptive_runs
                .iter()
                .map(|r| (label(r), r.active.clone()))
                .collect();
            let svg = line_plot(
                "Active pixel fraction vs time",
                "wall time (s)",
                "active fraction",
                &series,
                false,
            )?;
            rep.svg("active_time.svg", &svg, "active pixel fraction vs time")?;
            let r = adaptive_runs[adaptive_runs.len() - 1];
            let snap = &r.outcome.aovs;
            aov::write_heatmap(&dir.join("heatmap.png"), &r.fb).map_err(CliError::runtime)?;
            aov::write_diff(&dir.join("diff.png"), &r.fb, snap).map_err(CliError::runtime)?;
            aov::write_mask(&dir.join("mask.png"), &r.fb, snap).map_err(CliError::runtime)?;
            output::write_png(&dir.join("adaptive.png"), &r.fb).map_err(CliError::runtime)?;
            rep.pngs(&[
                (
                    "adaptive.png".into(),
                    format!("adaptive image after {} frames", r.outcome.frames),
                ),
                (
                    "heatmap.png".into(),
                    "samples per pixel (blue few, red most)".into(),
                ),
                ("mask.png".into(), "active mask (white = still shot)".into()),
                (
                    "diff.png".into(),
                    "|image - old image| x 100 (thesis Abb. 34)".into(),
                ),
            ])?;
            let mut csv_rows = Vec::new();
            for r in &adaptive_runs {
                for (i, (t, a)) in r.active.iter().enumerate() {
                    csv_rows.push(format!("{},{},{t:.6},{a:.6}", r.threads, i + 1));
                }
            }
            csv(
                &dir,
                "active.csv",
                "threads,frames,seconds,active_fraction",
                &csv_rows,
            )?;
        }
    }
    rep.html.push_str("</body></html>\n");
    output::write_text(&dir.join("report.md"), &rep.md).map_err(CliError::runtime)?;
    output::write_text(&dir.join("report.html"), &rep.html).map_err(CliError::runtime)?;
    eprintln!(
        "ab: report written to {}",
        dir.join("report.html").display()
    );
    Ok(())
}
