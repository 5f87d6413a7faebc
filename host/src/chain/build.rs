//! Provides chain building: loading the three stages, checking that each fills its slot and
//! that their capabilities fit together, and creating the stages with their parameters, all
//! before the first frame.

use abi_stable::std_types::RSlice;
use tessera_sdk::abi::{Capabilities, ParamValue, StageKind};

use super::params::{route_sets, Assignment};
use super::{Chain, ChainError, ChainSpec, Plugin, Registry, StageSlot};

/// A chain whose three libraries are loaded and checked, its stages not yet created: what
/// parameter routing looks at, and what [`LoadedChain::create`] makes stages from (any number
/// of times).
#[derive(Clone)]
pub struct LoadedChain {
    /// What error messages call the chain (a preset name, or the three plugin names).
    pub label: String,
    /// RayGeneration, Trace and Shade, in that order.
    pub stages: Vec<(Plugin, StageKind)>,
}

impl LoadedChain {
    /// Loads the three stages of `spec` and checks that they fit together.
    pub fn load(registry: &Registry, spec: &ChainSpec) -> Result<LoadedChain, ChainError> {
        let slots = [
            (StageKind::RayGeneration, &spec.raygen),
            (StageKind::Trace, &spec.trace),
            (StageKind::Shade, &spec.shade),
        ];
        let mut stages = Vec::new();
        for (slot, name) in slots {
            let plugin = registry.resolve(name, slot)?;
            let stage = plugin.manifest.stage;
            if stage != slot {
                return Err(ChainError::Invalid(format!(
                    "{}: plugin `{}` is a {:?} stage and cannot fill the {} slot",
                    plugin.path.display(),
                    plugin.manifest.name,
                    stage,
                    slot.cli_name()
                )));
            }
            stages.push((plugin, slot));
        }
        check_capabilities(&stages)?;
        let label = stages
            .iter()
            .map(|(p, _)| p.manifest.name.as_str())
            .collect::<Vec<_>>()
            .join("/");
        Ok(LoadedChain { label, stages })
    }

    /// The same chain under another name in error messages.
    pub fn labelled(mut self, label: &str) -> LoadedChain {
        self.label = label.to_string();
        self
    }

    /// Every stage's parameters at their defaults (schema order).
    pub fn defaults(&self) -> Vec<Vec<ParamValue>> {
        self.stages
            .iter()
            .map(|(p, _)| {
                p.manifest
                    .params
                    .iter()
                    .map(|s| ParamValue {
                        name: s.name.clone(),
                        value: s.default.clone(),
                    })
                    .collect()
            })
            .collect()
    }

    /// Creates the stages with their defaults overridden by the `assignments` of chain
    /// number `index` (in order: a later one wins).
    pub fn create<'a>(
        &self,
        index: usize,
        assignments: impl IntoIterator<Item = &'a Assignment>,
    ) -> Result<Chain, ChainError> {
        let mut values = self.defaults();
        for a in assignments.into_iter().filter(|a| a.chain == index) {
            a.apply(&mut values);
        }
        // Declared ranges are checked for every stage before any is created.
        for ((plugin, slot), params) in self.stages.iter().zip(&values) {
            plugin
                .check_ranges(*slot, params)
                .map_err(ChainError::Invalid)?;
        }
        let mut built = Vec::new();
        for ((plugin, slot), params) in self.stages.iter().zip(values) {
            let stage = (plugin.module.create())(RSlice::from_slice(&params))
                .into_result()
                .map_err(|e| {
                    ChainError::Invalid(format!(
                        "{} ({}): could not be created: {e}",
                        plugin.manifest.name,
                        slot.cli_name()
                    ))
                })?;
            built.push(StageSlot {
                plugin: plugin.clone(),
                stage,
                params,
            });
        }
        let mut it = built.into_iter();
        let (Some(raygen), Some(trace), Some(shade)) = (it.next(), it.next(), it.next()) else {
            unreachable!("three slots were built");
        };
        Ok(Chain {
            raygen,
            trace,
            shade,
        })
    }
}

/// Loads and checks a chain, splitting `sets` (key, value) among the stages (see
/// [`route_sets`] for the keys). `host_keys` are accepted keys the caller handles itself
/// (listed in errors only).
pub fn build_chain(
    registry: &Registry,
    spec: &ChainSpec,
    sets: &[(String, String)],
    host_keys: &[&str],
) -> Result<Chain, ChainError> {
    build_chain_layered(registry, spec, &[sets], host_keys)
}

/// [`build_chain`] with the `--set` values in layers, e.g. a scene file's defaults and then the
/// command line: a later layer overrides an earlier one; within one layer a parameter is set
/// at most once.
pub fn build_chain_layered(
    registry: &Registry,
    spec: &ChainSpec,
    layers: &[&[(String, String)]],
    host_keys: &[&str],
) -> Result<Chain, ChainError> {
    let loaded = LoadedChain::load(registry, spec)?;
    let mut assignments = Vec::new();
    for layer in layers {
        assignments.extend(route_sets(&[&loaded], layer, host_keys)?);
    }
    loaded.create(0, &assignments)
}

fn check_capabilities(plugins: &[(Plugin, StageKind)]) -> Result<(), ChainError> {
    let caps = |i: usize| plugins[i].0.manifest.capabilities;
    if caps(0).contains(Capabilities::EMITS_NULL_RAYS) {
        for i in [1, 2] {
            if !caps(i).contains(Capabilities::HANDLES_NULL_RAYS) {
                return Err(ChainError::Invalid(format!(
                    "chain: raygen `{}` emits NULL rays, but {} `{}` cannot handle NULL rays \
                     (it does not declare HANDLES_NULL_RAYS)",
                    plugins[0].0.manifest.name,
                    plugins[i].1.cli_name(),
                    plugins[i].0.manifest.name
                )));
            }
        }
    }
    Ok(())
}
