//! Provides the `tessera` command line: `render`, `plugins`, `bench`, `ab` (two chains
//! compared on one scene, with a report), `view` (the live viewer), and `merge` / `farm` (split
//! renders, docs/farm.md).
//!
//! Exit codes: 0 ok, 1 runtime failure, 2 bad usage or bad input, 130 interrupted (Ctrl-C, i.e.
//! SIGINT, or SIGTERM; the image so far and a checkpoint are written). Every error is one line naming the
//! file or key and the cause.

pub mod ab;
pub mod bench;
pub mod bench_rays;
pub mod docs;
pub mod farm;
pub mod merge;
pub mod outputs;
pub mod plugins;
pub mod render;
pub mod resume;
pub mod split;
pub mod view;

use std::path::PathBuf;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};

use crate::film::MAX_PIXELS;

/// Largest side of an image.
pub const MAX_SIDE: u32 = 1 << 15;

/// A CLI failure: exit code and a one-line message.
#[derive(Debug)]
pub struct CliError {
    /// 1 runtime failure, 2 bad usage or input.
    pub code: i32,
    /// One line.
    pub message: String,
}

impl CliError {
    /// Bad usage or bad input (exit 2).
    pub fn input(message: impl std::fmt::Display) -> Self {
        CliError {
            code: 2,
            message: message.to_string(),
        }
    }
    /// Runtime failure (exit 1).
    pub fn runtime(message: impl std::fmt::Display) -> Self {
        CliError {
            code: 1,
            message: message.to_string(),
        }
    }
}

/// tessera: a progressive CPU path tracer whose RayGeneration, Trace and Shade stages are
/// plugins loaded at run time.
#[derive(Parser, Debug)]
#[command(name = "tessera", version, about, long_about = None)]
pub struct Cli {
    /// The command.
    #[command(subcommand)]
    pub command: Command,
}

/// The commands.
#[derive(Subcommand, Debug)]
pub enum Command {
    /// Render a scene progressively through a chain of stage plugins.
    Render(Box<render::RenderArgs>),
    /// List the discovered stage plugins with their parameters.
    Plugins(plugins::PluginsArgs),
    /// Measure primary-ray and full-path throughput, through the plugin chain and direct.
    Bench(bench::BenchArgs),
    /// Compare two chains on one scene: frames vs time, error vs time, equal rays, parameter
    /// sweep; writes a report (HTML, Markdown, CSV, plots, images).
    Ab(Box<ab::AbArgs>),
    /// Watch a render converge in a window; move the camera, switch chains, compare A and B.
    View(Box<view::ViewArgs>),
    /// Merge the parts of a split render (`render --frame-range` / `--region`) exactly.
    Merge(merge::MergeArgs),
    /// Write a ready-to-submit cluster job that splits a render into parts and merges them.
    #[command(subcommand)]
    Farm(farm::FarmCommand),
}

/// Options shared by commands that load plugins.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct PluginDirs {
    /// Extra directory to search for plugin libraries (repeatable; searched before
    /// TESSERA_PLUGIN_PATH and the executable's directory).
    #[arg(long = "plugin-dir", value_name = "DIR", value_parser = parse_plugin_dir)]
    pub plugin_dir: Vec<PathBuf>,
}

/// Parses `WxH`.
pub fn parse_resolution(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}` is not WIDTHxHEIGHT"))?;
    let parse = |v: &str| -> Result<u32, String> {
        let n: u64 = v
            .trim()
            .parse()
            .map_err(|_| format!("`{s}` is not WIDTHxHEIGHT"))?;
        if n == 0 {
            return Err(format!("`{s}`: width and height must be at least 1"));
        }
        if n > u64::from(MAX_SIDE) {
            return Err(format!(
                "`{s}`: a side larger than {MAX_SIDE} pixels is refused"
            ));
        }
        Ok(n as u32)
    };
    let (w, h) = (parse(w)?, parse(h)?);
    if u64::from(w) * u64::from(h) > MAX_PIXELS {
        return Err(format!(
            "`{s}`: more than {MAX_PIXELS} pixels is refused (memory)"
        ));
    }
    Ok((w, h))
}

/// [`RenderJob::prepare`](crate::chain::RenderJob::prepare) for a subcommand: its error is bad
/// input (exit 2), and the loader's warnings are printed unless `quiet`.
pub fn prepare_job(
    scene: &str,
    sets: &[(String, String)],
    spec: Option<&crate::chain::ChainSpec>,
    options: &crate::chain::JobOptions,
    quiet: bool,
) -> Result<crate::chain::RenderJob, CliError> {
    let job =
        crate::chain::RenderJob::prepare(scene, sets, spec, options).map_err(CliError::input)?;
    if !quiet {
        for w in &job.warnings {
            eprintln!("warning: {w}");
        }
    }
    Ok(job)
}

/// Parses a frame count (`--frames`): an integer >= 1. Negative numbers reach this parser
/// (the flags say `allow_negative_numbers`) so they are refused for what they are.
pub fn parse_frames(s: &str) -> Result<u32, String> {
    match parse_frame_count(s)? {
        0 => Err(format!(
            "`{s}`: expected a frame count >= 1 (a render needs at least one frame)"
        )),
        n => Ok(n),
    }
}

/// Parses a frame count that may be 0 (`render --frames`, where 0 with `--checkpoint` writes
/// the starting state of a render).
pub fn parse_frame_count(s: &str) -> Result<u32, String> {
    match s.trim().parse::<i128>() {
        Ok(n) if (0..=i128::from(u32::MAX)).contains(&n) => Ok(n as u32),
        _ => Err(format!("`{s}`: expected a frame count 1..={}", u32::MAX)),
    }
}

/// Parses a `--plugin-dir`: an existing directory, so a typo is not silently searched.
pub fn parse_plugin_dir(s: &str) -> Result<PathBuf, String> {
    let p = PathBuf::from(s);
    match std::fs::metadata(&p) {
        Ok(m) if m.is_dir() => Ok(p),
        Ok(_) => Err(format!("`{s}` is not a directory")),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            Err(format!("directory `{s}` does not exist"))
        }
        Err(e) => Err(format!("`{s}`: {e}")),
    }
}

/// Parses `KEY=VALUE`.
pub fn parse_set(s: &str) -> Result<(String, String), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("`{s}` is not KEY=VALUE"))?;
    if k.trim().is_empty() {
        return Err(format!("`{s}`: empty key"));
    }
    Ok((k.trim().to_string(), v.trim().to_string()))
}

/// Runs the CLI on `args` (including the program name); returns the exit code.
pub fn run(args: impl IntoIterator<Item = std::ffi::OsString>) -> i32 {
    let parsed = Cli::command()
        .try_get_matches_from(args)
        .and_then(|m| Cli::from_arg_matches(&m).map(|c| (c, m)));
    let cli = match parsed {
        Ok((mut c, matches)) => {
            // `--resume` fills what the command line did not give, so it needs to know which
            // values were typed rather than defaulted.
            if let (Command::Render(a), Some(sub)) =
                (&mut c.command, matches.subcommand_matches("render"))
            {
                a.explicit = sub
                    .ids()
                    .filter(|id| {
                        sub.value_source(id.as_str())
                            == Some(clap::parser::ValueSource::CommandLine)
                    })
                    .map(|id| id.as_str().to_string())
                    .collect();
            }
            c
        }
        Err(e) => {
            use clap::error::ErrorKind;
            return match e.kind() {
                ErrorKind::DisplayHelp
                | ErrorKind::DisplayVersion
                | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand => {
                    let _ = e.print();
                    if e.kind() == ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand {
                        2
                    } else {
                        0
                    }
                }
                _ => {
                    eprintln!("{}", one_line(&e.to_string()));
                    2
                }
            };
        }
    };
    let result = match cli.command {
        Command::Render(a) => render::run(*a),
        Command::Plugins(a) => plugins::run(a),
        Command::Bench(a) => bench::run(a),
        Command::Ab(a) => ab::run(*a),
        Command::View(a) => view::run(*a),
        Command::Merge(a) => merge::run(a),
        Command::Farm(a) => farm::run(a),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: {}", e.message);
            e.code
        }
    }
}

/// The first paragraph of a clap error as one line: "the following required arguments were
/// not provided:" continues with the arguments on the next lines, which must not be cut off.
fn one_line(text: &str) -> String {
    let line = text
        .lines()
        .skip_while(|l| l.trim().is_empty())
        .take_while(|l| !l.trim().is_empty())
        .map(str::trim)
        .collect::<Vec<_>>()
        .join(" ");
    if line.is_empty() {
        "error: invalid arguments".into()
    } else {
        line
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_clap_error_keeps_its_whole_first_paragraph() {
        let text = "error: the following required arguments were not provided:\n  <PARTS>...\n  \
                    --out <FILE>\n\nUsage: tessera merge --out <FILE> <PARTS>...\n";
        assert_eq!(
            one_line(text),
            "error: the following required arguments were not provided: <PARTS>... --out <FILE>"
        );
        assert_eq!(one_line("\n\n"), "error: invalid arguments");
    }

    #[test]
    fn frame_counts_are_positive_integers() {
        assert_eq!(parse_frames("12"), Ok(12));
        for bad in ["0", "-5", "4294967296", "1.5", "x", ""] {
            assert!(parse_frames(bad).is_err(), "{bad}");
        }
        assert!(parse_frames("-5").unwrap_err().contains("frame count"));
    }

    #[test]
    fn resolution_parsing_refuses_zero_and_absurd_sizes() {
        assert_eq!(parse_resolution("640x480"), Ok((640, 480)));
        assert!(parse_resolution("0x480").is_err());
        assert!(parse_resolution("-1x480").is_err());
        assert!(parse_resolution("1000000x1000000")
            .unwrap_err()
            .contains("refused"));
        assert!(parse_resolution("20000x20000")
            .unwrap_err()
            .contains("refused"));
        assert!(parse_resolution("640").is_err());
    }

    #[test]
    fn set_parsing() {
        assert_eq!(parse_set("a.b=1"), Ok(("a.b".into(), "1".into())));
        assert!(parse_set("novalue").is_err());
        assert!(parse_set("=3").is_err());
    }
}
