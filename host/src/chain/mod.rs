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
}
