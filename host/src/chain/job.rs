//! Provides [`RenderJob`]: the one path from a scene to a chain ready to render, which every
//! front end (`render`, `view`, `ab`, `bench`, `farm`) takes. It loads the scene, applies its
//! `[render.set]` keys and then the caller's, splitting the host keys (engine/keys.rs) from the
//! stage keys, checks the camera at the image size, and builds the chain, so every error comes
//! before the first frame. pbrt-v4's `CPURender` is the model (docs/architecture.md, "The
//! command line").

use std::path::PathBuf;

use super::{build_chain_layered, check_repeats, Chain, ChainSpec, Registry};
use crate::engine::{keys, EngineSettings};
use crate::scene::{self, Scene};

/// What a job takes besides the scene, its `--set` keys and its chain.
#[derive(Debug, Clone, Default)]
pub struct JobOptions {
    /// Image size; the scene's when `None`.
    pub resolution: Option<(u32, u32)>,
    /// Seed of every random number.
    pub seed: u64,
    /// Worker threads; the machine's cores when `None`.
    pub threads: Option<usize>,
    /// Where else to look for plugins (before `TESSERA_PLUGIN_PATH` and the executable's
    /// directory).
    pub plugin_dirs: Vec<PathBuf>,
    /// `-D NAME=VALUE`: parameters of a Mitsuba scene (docs/mitsuba-scenes.md); an error for
    /// other scenes.
    pub defines: Vec<(String, String)>,
}

/// Why a job could not be prepared: one line naming the file or key and the cause (bad
/// input: the CLI exits 2).
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct JobError(pub String);

/// A render prepared and checked (see the module docs).
///
/// ```
/// use tessera::chain::{JobOptions, RenderJob};
///
/// let sets = [("engine.max_depth".to_string(), "3".to_string())];
/// let options = JobOptions {
///     resolution: Some((64, 48)),
///     ..JobOptions::default()
/// };
/// // No chain: the plugins are looked up only when a chain is asked for.
/// let job = RenderJob::prepare("default", &sets, None, &options)?;
/// assert_eq!(job.size, (64, 48));
/// assert_eq!(job.settings.max_depth, 3);
/// assert!(job.sets.is_empty(), "a host key is not a stage key");
///
/// let bad = [("engine.max_depth".to_string(), "1001".to_string())];
/// let Err(e) = RenderJob::prepare("default", &bad, None, &options) else {
///     panic!("a depth over 1000 must be refused");
/// };
/// assert!(e.to_string().contains("expected an integer 0..=1000"));
/// # Ok::<(), tessera::chain::JobError>(())
/// ```
pub struct RenderJob {
    /// The scene as named: a built-in name or a file.
    pub source: String,
    /// The scene, with the effect overrides of the host keys applied.
    pub scene: Scene,
    /// The engine settings: the scene's, then its host keys, then the caller's.
    pub settings: EngineSettings,
    /// Image size.
    pub size: (u32, u32),
    /// Worker threads.
    pub threads: usize,
    /// Where plugins are found.
    pub registry: Registry,
    /// The scene's `[render.set]` stage keys (under the caller's).
    pub scene_sets: Vec<(String, String)>,
    /// The caller's stage keys.
    pub sets: Vec<(String, String)>,
    /// The chain, when one was asked for.
    pub chain: Option<Chain>,
    /// What the loader noticed (dropped triangles, meshes without triangles, non-finite
    /// texels, a user's plugin shadowing a shipped one): one line each, naming the file.
    pub warnings: Vec<String>,
}

impl RenderJob {
    /// Prepares a render of `source` with the `--set` keys `sets` and the chain `spec` (none:
    /// the caller builds its chains with [`RenderJob::build_chain`]).
    pub fn prepare(
        source: &str,
        sets: &[(String, String)],
        spec: Option<&ChainSpec>,
        options: &JobOptions,
    ) -> Result<RenderJob, JobError> {
        check_repeats(sets).map_err(|e| JobError(e.to_string()))?;
        let mut scene =
            scene::load_with(source, &options.defines).map_err(|e| JobError(e.to_string()))?;
        let mut warnings = Vec::new();
        if scene.dropped_triangles > 0 {
            warnings.push(format!(
                "{source}: dropped {} degenerate or non-finite triangles",
                scene.dropped_triangles
            ));
        }
        warnings.append(&mut scene.warnings);
        let size = options.resolution.unwrap_or(scene.resolution);
        scene
            .camera
            .info(size.0, size.1)
            .map_err(|e| JobError(format!("{source}: {e}")))?;
        let mut settings = EngineSettings::for_scene(&scene, options.seed);
        // The scene's [render.set] defaults first, then the caller's.
        let mut overrides = scene.effect_overrides;
        let apply = |sets: &[(String, String)], s: &mut EngineSettings, o: &mut _| {
            keys::apply_host_keys(sets, s, o).map_err(JobError)
        };
        let scene_sets = apply(&scene.render_set, &mut settings, &mut overrides)?;
        let stage_sets = apply(sets, &mut settings, &mut overrides)?;
        settings
            .check()
            .map_err(|e| JobError(format!("{source}: {e}")))?;
        scene.effect_overrides = overrides;
        let threads = options.threads.unwrap_or_else(|| {
            std::thread::available_parallelism().map_or(1, std::num::NonZero::get)
        });
        let registry = Registry::new(&options.plugin_dirs);
        warnings.extend(registry.shadowing());
        let mut job = RenderJob {
            source: source.to_string(),
            scene,
            settings,
            size,
            threads,
            registry,
            scene_sets,
            sets: stage_sets,
            chain: None,
            warnings,
        };
        if let Some(spec) = spec {
            let sets = job.sets.clone();
            job.chain = Some(job.build_chain(spec, &sets)?);
        }
        Ok(job)
    }

    /// Builds `spec` with the scene's `[render.set]` stage keys under `sets` (another chain on
    /// this job's scene: `ab`'s, the viewer's B).
    pub fn build_chain(
        &self,
        spec: &ChainSpec,
        sets: &[(String, String)],
    ) -> Result<Chain, JobError> {
        build_chain_layered(
            &self.registry,
            spec,
            &[&self.scene_sets, sets],
            &keys::names(),
        )
        .map_err(|e| JobError(e.to_string()))
    }
}
