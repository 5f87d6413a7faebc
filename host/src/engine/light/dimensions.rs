//! Provides the random dimensions each light draws from at a vertex (docs/architecture.md,
//! "Random numbers"): light j's own block of 2^13 ([`light_dimension`]), and the sample index
//! it draws at when the frames take turns among the lights ([`light_sample_index`]).

use tessera_sdk::abi::HEADLIGHT;
use tessera_sdk::sampler::DIM_PLUGIN_BASE;

use super::super::Engine;
use super::NeeQuery;

/// Dimensions each light owns at a vertex: more than every bounce's own (8 per bounce from
/// `DIM_PATH_BASE`, for depth <= `MAX_DEPTH`; checked below).
const LIGHT_SPAN: u32 = 1 << 13;
/// Lights below this index draw from the engine's range, below the plugins' (128 blocks).
const LOW_LIGHTS: u32 = DIM_PLUGIN_BASE / LIGHT_SPAN;
/// Where the dimensions of the other lights start: above the three stage slots' ranges
/// (`DIM_PLUGIN_BASE` to `DIM_PLUGIN_BASE + 3 DIM_STAGE_SPAN`).
const HIGH_LIGHT_BASE: u32 = 1 << 23;
/// Blocks above [`HIGH_LIGHT_BASE`]: every dimension stays below 2^31, whose bit tags the
/// seeds of the 4D points. Only the lights beyond the 261,248th share dimensions again.
const HIGH_LIGHTS: u32 = ((1 << 31) - HIGH_LIGHT_BASE) / LIGHT_SPAN;

// The layout's premises: a path's dimensions fit in a block, and the high blocks start above
// the stage slots' ranges.
const _: () = assert!(
    tessera_sdk::sampler::DIM_PATH_BASE
        + (crate::scene::MAX_DEPTH + 1) * super::super::path::DIMS_PER_BOUNCE
        <= LIGHT_SPAN
);
const _: () =
    assert!(HIGH_LIGHT_BASE >= DIM_PLUGIN_BASE + 3 * tessera_sdk::sampler::DIM_STAGE_SPAN);

/// Dimension `dim` (a vertex's own) of light `light`'s block: light 0 uses the vertex's own
/// dimensions, lights below [`LOW_LIGHTS`] the blocks above them, the next ones blocks above
/// the plugins' ranges.
#[inline]
fn light_dimension(dim: u32, light: u32) -> u32 {
    if light < LOW_LIGHTS {
        dim + light * LIGHT_SPAN
    } else {
        HIGH_LIGHT_BASE + (light - LOW_LIGHTS) % HIGH_LIGHTS * LIGHT_SPAN + dim
    }
}

/// The sample index and first dimension of light `q.light`'s numbers at this vertex.
///
/// Light j draws from its own block of dimensions ([`light_dimension`]), so lights never
/// share numbers. With one light per frame, light j is sampled in the frames f = m L + j
/// only; its index is then m, so that each light sees consecutive indices. A stratified
/// sequence (Sobol) restricted to every L-th index is no longer stratified, and its error
/// does not vanish like 1/N.
#[inline]
pub(super) fn light_sample_index(engine: &Engine, q: &NeeQuery<'_>) -> (u32, u32) {
    if q.light == HEADLIGHT {
        return (q.frame_index, q.dim);
    }
    let count = engine.light_count();
    let dim = light_dimension(q.dim, q.light);
    match engine.settings.lights {
        crate::engine::LightSelection::OnePerFrame if count > 1 => (q.frame_index / count, dim),
        _ => (q.frame_index, dim),
    }
}

#[cfg(test)]
mod tests {
    use glam::Vec3;

    use super::*;
    use crate::engine::{EngineSettings, Integrator};
    use crate::scene::{builtin, Material, Scene};

    /// Every light's block of dimensions is its own: for the first 261,248 lights, the blocks
    /// from the first vertex's dimension to the last one's at depth 1000 are disjoint, none
    /// overlaps the plugins' ranges, and all lie below 2^31; the next light wraps around.
    /// Before, lights j and j + 128 drew the same numbers.
    #[test]
    fn lights_draw_from_disjoint_dimensions() {
        use tessera_sdk::sampler::{DIM_PATH_BASE, DIM_STAGE_SPAN};
        let last =
            DIM_PATH_BASE + crate::scene::MAX_DEPTH * crate::engine::path::DIMS_PER_BOUNCE + 7;
        let plugins = DIM_PLUGIN_BASE..DIM_PLUGIN_BASE + 3 * DIM_STAGE_SPAN;
        let mut blocks: Vec<(u32, u32)> = (0..LOW_LIGHTS + HIGH_LIGHTS)
            .map(|l| (light_dimension(DIM_PATH_BASE, l), light_dimension(last, l)))
            .collect();
        for &(a, b) in &blocks {
            assert!(a <= b && b < 1 << 31, "block {a}..={b}");
            assert!(
                b < plugins.start || a >= plugins.end,
                "block {a}..={b} in the plugins'"
            );
        }
        blocks.sort_unstable();
        assert!(blocks.windows(2).all(|w| w[0].1 < w[1].0));
        assert_eq!(light_dimension(DIM_PATH_BASE, 0), DIM_PATH_BASE);
        assert_ne!(
            light_dimension(DIM_PATH_BASE, 5),
            light_dimension(DIM_PATH_BASE, 133)
        );
        assert_eq!(
            light_dimension(DIM_PATH_BASE, LOW_LIGHTS + HIGH_LIGHTS),
            light_dimension(DIM_PATH_BASE, LOW_LIGHTS)
        );
    }

    /// The engine clamps a library caller's depth to `MAX_DEPTH`, the depth the light blocks
    /// above are sized for (the command line and scene files refuse or clamp larger ones).
    #[test]
    fn the_engine_clamps_the_depth_light_blocks_are_sized_for() {
        let mut scene = Scene::empty("floor");
        let m = scene.add_material(Material::lambert("floor", Vec3::splat(0.5)));
        scene
            .add_mesh_grouped(
                &builtin::quad([-1.0, 0.0, -1.0], [0.0, 0.0, 2.0], [2.0, 0.0, 0.0]),
                m,
            )
            .unwrap();
        scene.finish_lights();
        for (asked, got) in [(7, 7), (1000, 1000), (5000, 1000), (u32::MAX, 1000)] {
            let settings = EngineSettings {
                max_depth: asked,
                integrator: Integrator::Path,
                ..EngineSettings::default()
            };
            let engine = Engine::new(scene.clone(), settings);
            assert_eq!(engine.settings.max_depth, got, "asked for {asked}");
        }
    }
}
