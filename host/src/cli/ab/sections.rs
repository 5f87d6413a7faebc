//! Provides the report's sections, one function each: frames vs time (1), accuracy vs time
//! (2), equal primary rays (3), the adaptive parameter sweep (4) and the adaptive AOVs (5).

use super::experiment::{time_to_error, Ctx, Run};
use super::plot::line_plot;
use super::report::{Report, Rows};
use super::AbArgs;
use crate::chain::RenderLimits;
use crate::cli::CliError;
use crate::film::metrics::Errors;
use crate::film::{aov, output};

/// What every section reads: the arguments, the shared run context, and the runs of sections
/// 1, 2 and 5 (each chain in `--chains` order, for each thread count).
pub(super) struct Page<'a> {
    /// The arguments.
    pub args: &'a AbArgs,
    /// Engine, chains and reference.
    pub ctx: &'a Ctx,
    /// The timed runs.
    pub runs: &'a [Run],
    /// The largest frame count.
    pub last: u32,
    /// The progress bar over all runs.
    pub bar: std::cell::RefCell<super::progress::Bar>,
}

impl Page<'_> {
    /// The timed runs by thread count, each group in `--chains` order (the baseline first).
    fn groups(&self) -> impl Iterator<Item = &[Run]> {
        self.runs.chunks_exact(self.args.chains.len())
    }

    /// The compared chains, after the baseline.
    fn others(&self) -> &[String] {
        &self.args.chains[1..]
    }

    /// The thread count of sections 3 and 4: the largest measured.
    fn threads(&self) -> usize {
        *self.args.threads.iter().max().unwrap_or(&1)
    }

    /// Runs chain `name` with `extra` stage values to `limits`, writes its image as `file`
    /// and measures its error.
    fn final_image(
        &self,
        rep: &Report,
        name: &str,
        extra: &[(String, String)],
        limits: RenderLimits,
        file: &str,
    ) -> Result<(Run, Errors), CliError> {
        let r = self
            .ctx
            .run(name, extra, self.threads(), limits, &[], &[])?;
        let e = self.ctx.errors_of(&r.fb);
        rep.write_png(file, &r.fb)?;
        Ok((r, e))
    }
}

/// One series per run: its label and the points `points` reads off it.
fn series(
    runs: &[&Run],
    points: impl Fn(&Run) -> Vec<(f64, f64)>,
) -> Vec<(String, Vec<(f64, f64)>)> {
    runs.iter().map(|r| (r.label(), points(r))).collect()
}

/// Section 1: render time to each frame count, per thread count: the median over the repeats
/// with its range, and each speed-up as the median of the paired ratios (repeat by repeat)
/// with their range, marked "within noise" when the range holds 1.0.
pub(super) fn times(rep: &mut Report, page: &Page<'_>) -> Result<(), CliError> {
    use super::interleave::{paired_ratio, within_noise};
    let args = page.args;
    rep.heading("1. Frames vs time");
    let mut rows = Rows::default();
    for group in page.groups() {
        let threads = group[0].threads;
        for &f in &args.frames {
            let t = |r: &Run| {
                r.frame_times
                    .iter()
                    .find(|(g, _)| *g == f)
                    .map_or(f64::NAN, |x| x.1)
            };
            let spread = |r: &Run| {
                let at: Vec<f64> = r
                    .repeat_times
                    .iter()
                    .filter_map(|s| s.iter().find(|(g, _)| *g == f).map(|x| x.1))
                    .collect();
                let lo = at.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = at.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                (lo, hi)
            };
            let mut row = vec![threads.to_string(), f.to_string()];
            let mut csv = vec![threads.to_string(), f.to_string()];
            for r in group {
                let (lo, hi) = spread(r);
                row.push(if args.repeats > 1 {
                    format!("{:.3} ({lo:.3}-{hi:.3})", t(r))
                } else {
                    format!("{:.3}", t(r))
                });
                csv.push(format!("{:.4},{lo:.4},{hi:.4}", t(r)));
            }
            for r in &group[1..] {
                match paired_ratio(&group[0], r, f) {
                    Some((m, lo, hi)) => {
                        let noise = match within_noise(lo, hi, args.repeats) {
                            Some(true) => ", within noise",
                            _ => "",
                        };
                        row.push(if args.repeats > 1 {
                            format!("{m:.2}x ({lo:.2}-{hi:.2}{noise})")
                        } else {
                            format!("{m:.2}x")
                        });
                        let n = within_noise(lo, hi, args.repeats)
                            .map_or(String::new(), |b| b.to_string());
                        csv.push(format!("{m:.4},{lo:.4},{hi:.4},{n}"));
                    }
                    None => {
                        row.push("-".to_string());
                        csv.push(",,,".to_string());
                    }
                }
            }
            rows.table.push(row);
            rows.csv.push(csv.join(","));
        }
    }
    rep.para(&format!(
        "Render time (s) to each frame count: the median over {} interleaved repeat(s){}; a \
         speed-up is the median of the baseline's time over the chain's, repeat by repeat{}.",
        args.repeats,
        if args.repeats > 1 {
            " with its range"
        } else {
            ""
        },
        if args.repeats > 1 {
            ", with their range; \"within noise\" marks a range that holds 1.00x"
        } else {
            " (one repeat: no spread, so nothing can be said about noise; use --repeats)"
        }
    ));
    let mut header = vec!["threads".to_string(), "frames".to_string()];
    header.extend(args.chains.iter().map(|c| format!("{c} (s)")));
    header.extend(page.others().iter().map(|c| format!("speed-up {c}")));
    rep.table(&strs(&header), &rows.table);
    let mut columns: Vec<String> = args
        .chains
        .iter()
        .map(|c| format!("{c}_s,{c}_min_s,{c}_max_s"))
        .collect();
    columns.extend(page.others().iter().map(|c| {
        format!("speed_up_{c},speed_up_{c}_min,speed_up_{c}_max,speed_up_{c}_within_noise")
    }));
    rep.csv(
        "frames_time.csv",
        &format!("threads,frames,{}", columns.join(",")),
        &rows.csv,
    )?;
    let all: Vec<&Run> = page.runs.iter().collect();
    let points = series(&all, |r| {
        r.frame_times
            .iter()
            .map(|&(f, t)| (f64::from(f), t))
            .collect()
    });
    let svg = line_plot(
        "Render time vs frames (thesis Abb. 18/29)",
        "frames",
        "wall time (s)",
        &points,
        false,
    )?;
    rep.svg("frames_time.svg", &svg, "render time vs frames")
}

/// Section 2: error against the reference over render time, and the time each chain takes to
/// reach four error levels.
pub(super) fn errors(rep: &mut Report, page: &Page<'_>) -> Result<(), CliError> {
    let args = page.args;
    rep.heading("2. Accuracy vs time");
    let mut csv_rows = Vec::new();
    for r in page.runs {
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
    rep.csv(
        "error_time.csv",
        "chain,threads,frames,seconds,primary_rays,mrse,rmse,relmse",
        &csv_rows,
    )?;
    let all: Vec<&Run> = page.runs.iter().collect();
    let points = series(&all, |r| {
        r.checkpoints
            .iter()
            .map(|c| (c.seconds, c.errors.mrse))
            .collect()
    });
    let svg = line_plot(
        "MRSE vs render time (log-log)",
        "wall time (s)",
        "MRSE",
        &points,
        true,
    )?;
    rep.svg("error_time.svg", &svg, "error vs time")?;
    let mut rows = Vec::new();
    let mut speed_csv = Vec::new();
    for group in page.groups() {
        let (table, csv) = equal_error_rows(group);
        rows.extend(table);
        speed_csv.extend(csv);
        let last: Vec<String> = group
            .iter()
            .map(|r| {
                let e = r.last_errors();
                format!(
                    "{} MRSE {:.3e} RMSE {:.3e} relMSE {:.3e}",
                    r.chain, e.mrse, e.rmse, e.relmse
                )
            })
            .collect();
        rep.para(&format!(
            "{} thread(s), after {} frames: {}.",
            group[0].threads,
            page.last,
            last.join("; ")
        ));
    }
    let mut header = vec!["threads".to_string(), "MRSE level".to_string()];
    header.extend(args.chains.iter().map(|c| format!("{c} time (s)")));
    header.extend(
        page.others()
            .iter()
            .map(|c| format!("speed-up {c} vs {}", args.chains[0])),
    );
    rep.para(&format!(
        "Time to each error level (four levels between {}'s first and last error), and the \
         speed-up at equal error against {}.",
        args.chains[0], args.chains[0]
    ));
    rep.table(&strs(&header), &rows);
    rep.csv(
        "error_levels.csv",
        "chain,threads,mrse_level,seconds,speed_up",
        &speed_csv,
    )
}

/// Four error levels between the baseline's first and last error (it reaches all of them),
/// with the time each run of `group` (the baseline first) takes to reach them and the
/// speed-ups against the baseline: table rows and CSV rows.
fn equal_error_rows(group: &[Run]) -> (Vec<Vec<String>>, Vec<String>) {
    let base = &group[0];
    let worst = base.checkpoints.first().map_or(1.0, |c| c.errors.mrse);
    let best = base.checkpoints.last().map_or(1.0, |c| c.errors.mrse);
    let (mut table, mut csv) = (Vec::new(), Vec::new());
    for k in 1..=4 {
        let level = (worst.ln() + (best.ln() - worst.ln()) * f64::from(k) / 5.0).exp();
        let times: Vec<Option<f64>> = group.iter().map(|r| time_to_error(r, level)).collect();
        let speed = |t: Option<f64>| match (times[0], t) {
            (Some(x), Some(y)) if y > 0.0 => Some(x / y),
            _ => None,
        };
        let mut row = vec![base.threads.to_string(), format!("{level:.3e}")];
        row.extend(
            times
                .iter()
                .map(|t| t.map_or("not reached".to_string(), |t| format!("{t:.3}"))),
        );
        row.extend(
            times[1..]
                .iter()
                .map(|&t| speed(t).map_or("-".to_string(), |s| format!("{s:.2}x"))),
        );
        table.push(row);
        for (r, &t) in group.iter().zip(&times) {
            let f = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:.4}"));
            csv.push(format!(
                "{},{},{level:.6e},{},{}",
                r.chain,
                r.threads,
                f(t),
                f(speed(t))
            ));
        }
    }
    (table, csv)
}

/// `&str`s of `v`, for table headers.
fn strs(v: &[String]) -> Vec<&str> {
    v.iter().map(String::as_str).collect()
}

/// Section 3: every chain until the same number of primary rays (thesis 9.2.2).
pub(super) fn equal_rays(rep: &mut Report, page: &Page<'_>) -> Result<(), CliError> {
    let (args, ctx, threads) = (page.args, page.ctx, page.threads());
    rep.heading("3. Equal primary rays (thesis 9.2.2)");
    let pixels = u64::from(ctx.width) * u64::from(ctx.height);
    let target = super::equal_rays_target(args, ctx);
    let mut rows = Rows::default();
    for name in &args.chains {
        let limits = RenderLimits {
            frames: 1_000_000,
            until_converged: true,
            ray_limit: Some(target),
            ..RenderLimits::frames(0)
        };
        let file = format!("equal_rays_{name}.png");
        page.bar
            .borrow_mut()
            .stage(&format!("equal rays: {name}, {target} primary rays"));
        let (r, e) = page.final_image(rep, name, &[], limits, &file)?;
        page.bar.borrow_mut().advance(target / pixels.max(1));
        let o = &r.outcome;
        rows.images.push((
            file,
            format!(
                "{name}: {} frames, {:.2} s, MRSE {:.3e}",
                o.frames, o.seconds, e.mrse
            ),
        ));
        rows.table.push(vec![
            name.to_string(),
            o.rays_primary.to_string(),
            o.frames.to_string(),
            format!("{:.2}", o.seconds),
            format!("{:.3e}", e.mrse),
            format!("{:.3e}", e.rmse),
            format!("{:.3e}", e.relmse),
        ]);
        rows.csv.push(format!(
            "{name},{threads},{},{},{:.4},{:.6e},{:.6e},{:.6e}",
            o.rays_primary, o.frames, o.seconds, e.mrse, e.rmse, e.relmse
        ));
    }
    let reference_png = "reference.png".to_string();
    output::write_png_rgb(
        &rep.dir.join(&reference_png),
        ctx.width,
        ctx.height,
        ctx.reference.iter().copied(),
    )
    .map_err(CliError::runtime)?;
    rows.images.push((
        reference_png,
        format!("reference ({} spp stock)", args.reference_spp),
    ));
    rep.rows(
        &format!("Every chain until {target} primary rays (or convergence), {threads} thread(s)."),
        &[
            "chain",
            "primary rays",
            "frames",
            "time (s)",
            "MRSE",
            "RMSE",
            "relMSE",
        ],
        (
            "equal_rays.csv",
            "chain,threads,primary_rays,frames,seconds,mrse,rmse,relmse",
        ),
        &rows,
    )
}

/// Section 4: the adaptive chain for each parameter set of `--sweep` (thesis 9.1).
pub(super) fn sweep(
    rep: &mut Report,
    page: &Page<'_>,
    chain: &str,
    sets: &[(f64, i64, i64)],
) -> Result<(), CliError> {
    rep.heading("4. Adaptive parameter sweep (thesis 9.1)");
    let mut rows = Rows::default();
    for (i, (eps, n, neps)) in sets.iter().enumerate() {
        let extra = vec![
            ("epsilon".to_string(), eps.to_string()),
            ("n".to_string(), n.to_string()),
            ("n_eps".to_string(), neps.to_string()),
        ];
        let limits = RenderLimits {
            until_converged: true,
            ..RenderLimits::frames(page.last)
        };
        let file = format!("sweep_{i}.png");
        page.bar.borrow_mut().stage(&format!(
            "sweep {chain}: epsilon {eps}, n {n}, n_eps {neps}"
        ));
        let (r, e) = page.final_image(rep, chain, &extra, limits, &file)?;
        page.bar.borrow_mut().advance(u64::from(page.last));
        let o = &r.outcome;
        let conv = if o.converged { "yes" } else { "no" };
        rows.images.push((
            file,
            format!(
                "eps {eps}, n {n}, n_eps {neps}: MRSE {:.3e}, {:.2} s, converged {conv}",
                e.mrse, o.seconds
            ),
        ));
        rows.table.push(vec![
            eps.to_string(),
            n.to_string(),
            neps.to_string(),
            o.frames.to_string(),
            format!("{:.2}", o.seconds),
            o.rays_primary.to_string(),
            format!("{:.3e}", e.mrse),
            conv.to_string(),
        ]);
        rows.csv.push(format!(
            "{eps},{n},{neps},{},{:.4},{},{:.6e},{:.6e},{:.6e},{}",
            o.frames, o.seconds, o.rays_primary, e.mrse, e.rmse, e.relmse, o.converged
        ));
    }
    rep.rows(
        &format!(
            "Chain {chain} until convergence or {} frames, {} thread(s).",
            page.last,
            page.threads()
        ),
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
        (
            "sweep.csv",
            "epsilon,n,n_eps,frames,seconds,primary_rays,mrse,rmse,relmse,converged",
        ),
        &rows,
    )
}

/// Section 5: per adaptive run (one whose chain declares an active-mask AOV), the active
/// fraction over time; for the last run of each adaptive chain, its image, the heatmap, the
/// active mask and, when declared, the difference x100.
pub(super) fn aovs(rep: &mut Report, page: &Page<'_>) -> Result<(), CliError> {
    use tessera_sdk::abi::AovMeaning;
    rep.heading("5. Adaptive runs: active pixels, samples, difference");
    let adaptive: Vec<&Run> = page
        .runs
        .iter()
        .filter(|r| aov::find(&r.outcome.aovs, AovMeaning::ACTIVE_MASK).is_some())
        .collect();
    if adaptive.is_empty() {
        rep.para("No chain is adaptive (no stage declares an active-mask AOV).");
        return Ok(());
    }
    let points = series(&adaptive, |r| r.active.clone());
    let svg = line_plot(
        "Active pixel fraction vs time",
        "wall time (s)",
        "active fraction",
        &points,
        false,
    )?;
    rep.svg("active_time.svg", &svg, "active pixel fraction vs time")?;
    for chain in &page.args.chains {
        let Some(r) = adaptive.iter().rev().find(|r| &r.chain == chain) else {
            continue;
        };
        // The first adaptive chain keeps the historical file names.
        let prefix = if adaptive[0].chain == *chain {
            String::new()
        } else {
            format!("{chain}_")
        };
        let snap = &r.outcome.aovs;
        let dir = &rep.dir;
        let file = |name: &str| format!("{prefix}{name}");
        let image = if prefix.is_empty() {
            "adaptive.png".to_string()
        } else {
            format!("{chain}.png")
        };
        aov::write_heatmap(&dir.join(file("heatmap.png")), &r.fb).map_err(CliError::runtime)?;
        aov::write_mask(&dir.join(file("mask.png")), &r.fb, snap).map_err(CliError::runtime)?;
        let diff =
            aov::write_diff(&dir.join(file("diff.png")), &r.fb, snap).map_err(CliError::runtime)?;
        rep.write_png(&image, &r.fb)?;
        let mut images = vec![
            (
                image,
                format!("{chain} image after {} frames", r.outcome.frames),
            ),
            (
                file("heatmap.png"),
                format!("{chain}: samples per pixel (blue few, red most)"),
            ),
            (
                file("mask.png"),
                format!("{chain}: active mask (white = still shot)"),
            ),
        ];
        if diff {
            images.push((
                file("diff.png"),
                format!("{chain}: |image - old image| x 100 (thesis Abb. 34)"),
            ));
        }
        rep.pngs(&images)?;
    }
    let mut csv_rows = Vec::new();
    for r in &adaptive {
        for (i, (t, a)) in r.active.iter().enumerate() {
            csv_rows.push(format!("{},{},{},{t:.6},{a:.6}", r.chain, r.threads, i + 1));
        }
    }
    rep.csv(
        "active.csv",
        "chain,threads,frames,seconds,active_fraction",
        &csv_rows,
    )
}
