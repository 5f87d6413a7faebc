//! Provides the execution chain: loading the three stages and checking that they fit together
//! before the first frame (`build`), routing `--set` values to their parameters (`params`),
//! and running frames (`executor`) over the tiles of the image (`tiles`).
//!
//! One frame: `begin_frame` of each stage on one thread; then, in parallel over tiles,
//! RayGeneration -> Trace -> Shade -> merge into the framebuffer; a barrier; `end_frame`.

pub mod aovs;
pub mod build;
pub mod checkpoint;
pub mod executor;
pub mod hash;
pub mod job;
pub mod loader;
pub mod params;
pub mod renderer;
pub mod services;
pub mod tiles;
pub mod watchdog;

use tessera_sdk::abi::{ParamValue, StageBox, StageKind};

pub use build::{build_chain, build_chain_layered, LoadedChain};
pub use executor::{
    frame_info, render, render_resumable, FrameBoundary, Progress, RenderLimits, RenderOutcome,
    RenderStart,
};
pub use job::{JobError, JobOptions, RenderJob};
pub use loader::{LoadError, Plugin, Registry};
pub use params::{check_repeats, route_sets, Assignment};
pub use renderer::{Renderer, RunOptions};
pub use services::BufferView;
pub use tiles::{current_tile, with_scratch_tile, TileGrid};

/// Why a chain could not be built. One line naming the plugin, stage or key.
#[derive(Debug, thiserror::Error)]
pub enum ChainError {
    /// A library could not be found or loaded.
    #[error(transparent)]
    Load(#[from] LoadError),
    /// The stages do not fit together, or a parameter is wrong.
    #[error("{0}")]
    Invalid(String),
}

/// A loaded stage in its slot.
pub struct StageSlot {
    /// The library.
    pub plugin: Plugin,
    /// The stage object.
    pub stage: StageBox,
    /// The parameter values it was created with (schema order).
    pub params: Vec<ParamValue>,
}

impl StageSlot {
    /// The plugin's name.
    pub fn name(&self) -> &str {
        self.plugin.manifest.name.as_str()
    }
}

/// The three stages of a render.
pub struct Chain {
    /// RayGeneration.
    pub raygen: StageSlot,
    /// Trace.
    pub trace: StageSlot,
    /// Shade.
    pub shade: StageSlot,
}

impl Chain {
    /// The stages in chain order, with their slots.
    pub fn slots(&self) -> [(&StageSlot, StageKind); 3] {
        [
            (&self.raygen, StageKind::RayGeneration),
            (&self.trace, StageKind::Trace),
            (&self.shade, StageKind::Shade),
        ]
    }

    /// [`Chain::slots`], mutable.
    pub fn slots_mut(&mut self) -> [(&mut StageSlot, StageKind); 3] {
        [
            (&mut self.raygen, StageKind::RayGeneration),
            (&mut self.trace, StageKind::Trace),
            (&mut self.shade, StageKind::Shade),
        ]
    }
}

/// Names or paths of the three stages.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChainSpec {
    /// RayGeneration plugin name or path.
    pub raygen: String,
    /// Trace plugin name or path.
    pub trace: String,
    /// Shade plugin name or path.
    pub shade: String,
}

impl ChainSpec {
    /// The preset names, for messages.
    pub const PRESETS: &'static [&'static str] = &["stock", "adaptive", "variance"];

    /// A named preset: `stock`, `adaptive`, or `variance` (the error-driven sampler, which
    /// reuses the adaptive chain's masked Trace).
    pub fn preset(name: &str) -> Option<ChainSpec> {
        let spec = |raygen: &str, trace: &str, shade: &str| ChainSpec {
            raygen: format!("{raygen}-raygen"),
            trace: format!("{trace}-trace"),
            shade: format!("{shade}-shade"),
        };
        match name {
            "stock" | "adaptive" => Some(spec(name, name, name)),
            "variance" => Some(spec(name, "adaptive", name)),
            _ => None,
        }
    }

    /// The syntaxes [`ChainSpec::parse`] accepts, for messages.
    pub const SYNTAX: &'static str = "a preset (stock, adaptive, variance), RAYGEN/TRACE/SHADE \
         plugin names, raygen=LIB,trace=LIB,shade=LIB (names or library paths; a stage not \
         given is stock's), or a chain file FILE.toml with a [chain] table of the same keys";

    /// Any chain: a preset name; three plugin names `RAYGEN/TRACE/SHADE`
    /// (`thinlens-raygen/count-trace/stock-shade`); stage keys `raygen=LIB,trace=LIB,shade=LIB`
    /// (plugin names or library paths; a stage not given is the stock chain's); or a chain
    /// file `FILE.toml` whose `[chain]` table has the same keys (a library path in it is
    /// relative to the file). The error is the cause, for the caller to prefix with its flag.
    pub fn parse(text: &str) -> Result<ChainSpec, String> {
        let text = text.trim();
        if let Some(spec) = ChainSpec::preset(text) {
            return Ok(spec);
        }
        if text.to_ascii_lowercase().ends_with(".toml") {
            return ChainSpec::from_file(std::path::Path::new(text));
        }
        if text.contains('=') {
            let pairs = text.split(',').map(|kv| {
                kv.split_once('=')
                    .map(|(k, v)| (k.trim().to_string(), v.trim().to_string()))
                    .ok_or_else(|| format!("`{kv}` is not STAGE=LIB"))
            });
            return ChainSpec::from_stages(pairs.collect::<Result<Vec<_>, _>>()?);
        }
        let parts: Vec<&str> = text.split('/').map(str::trim).collect();
        if parts.len() == 3 && parts.iter().all(|p| !p.is_empty() && !p.contains('.')) {
            return Ok(ChainSpec {
                raygen: parts[0].to_string(),
                trace: parts[1].to_string(),
                shade: parts[2].to_string(),
            });
        }
        Err(format!(
            "unknown chain `{text}` (give {})",
            ChainSpec::SYNTAX
        ))
    }

    /// The stock chain with the stages `pairs` names replaced (`raygen`, `trace`, `shade`).
    fn from_stages(pairs: Vec<(String, String)>) -> Result<ChainSpec, String> {
        let mut spec = ChainSpec::preset("stock").unwrap_or_else(|| ChainSpec {
            raygen: String::new(),
            trace: String::new(),
            shade: String::new(),
        });
        let mut given: Vec<String> = Vec::new();
        for (k, v) in pairs {
            let slot = match k.as_str() {
                "raygen" => &mut spec.raygen,
                "trace" => &mut spec.trace,
                "shade" => &mut spec.shade,
                _ => return Err(format!("`{k}`: not a stage (raygen, trace or shade)")),
            };
            if given.contains(&k) {
                return Err(format!("`{k}` given twice"));
            }
            if v.is_empty() {
                return Err(format!("`{k}=`: no library given"));
            }
            *slot = v;
            given.push(k);
        }
        Ok(spec)
    }

    /// A chain file: a TOML `[chain]` table with `raygen`, `trace` and `shade` keys.
    fn from_file(path: &std::path::Path) -> Result<ChainSpec, String> {
        let shown = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{shown}: {e}"))?;
        let table: toml::Table = text.parse().map_err(|e| format!("{shown}: {e}"))?;
        let chain = table
            .get("chain")
            .and_then(toml::Value::as_table)
            .ok_or_else(|| format!("{shown}: no [chain] table"))?;
        let dir = crate::film::write::parent_dir(path);
        let mut pairs = Vec::new();
        for (k, v) in chain {
            let v = v
                .as_str()
                .ok_or_else(|| format!("{shown}: `chain.{k}`: expected a string"))?;
            // A library path is relative to the chain file; a plugin name stays a name.
            let is_path = v.contains('/') || v.ends_with(std::env::consts::DLL_SUFFIX);
            let v = if is_path && std::path::Path::new(v).is_relative() {
                dir.join(v).display().to_string()
            } else {
                v.to_string()
            };
            pairs.push((k.clone(), v));
        }
        ChainSpec::from_stages(pairs).map_err(|e| format!("{shown}: {e}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(r: &str, t: &str, s: &str) -> ChainSpec {
        ChainSpec {
            raygen: r.into(),
            trace: t.into(),
            shade: s.into(),
        }
    }

    #[test]
    fn every_chain_syntax_parses_and_bad_ones_say_why() {
        let stock = ChainSpec::preset("stock").unwrap();
        assert_eq!(ChainSpec::parse("stock").unwrap(), stock);
        assert_eq!(
            ChainSpec::parse("thinlens-raygen/count-trace/stock-shade").unwrap(),
            spec("thinlens-raygen", "count-trace", "stock-shade")
        );
        assert_eq!(
            ChainSpec::parse("shade=/x/libmine.so, raygen=my-raygen").unwrap(),
            spec("my-raygen", "stock-trace", "/x/libmine.so")
        );
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("mine.toml");
        std::fs::write(
            &file,
            "[chain]\nraygen = \"libs/libr.so\"\ntrace = \"adaptive-trace\"\n",
        )
        .unwrap();
        let from_file = ChainSpec::parse(file.to_str().unwrap()).unwrap();
        let raygen = dir.path().join("libs/libr.so").display().to_string();
        assert_eq!(from_file, spec(&raygen, "adaptive-trace", "stock-shade"));
        for (bad, why) in [
            ("fancy", "unknown chain `fancy`"),
            ("light=x", "not a stage"),
            ("shade=a,shade=b", "given twice"),
            ("raygen=", "no library"),
            ("a/b", "unknown chain"),
            ("/nope/chain.toml", "/nope/chain.toml"),
        ] {
            let e = ChainSpec::parse(bad).unwrap_err();
            assert!(e.contains(why), "{bad}: {e}");
        }
        std::fs::write(&file, "[render]\n").unwrap();
        let e = ChainSpec::parse(file.to_str().unwrap()).unwrap_err();
        assert!(e.contains("no [chain] table"), "{e}");
    }
}
