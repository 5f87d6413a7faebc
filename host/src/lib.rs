//! Provides the tessera host: the framebuffer and image outputs, scenes, the engine (BVH,
//! Whitted and path-tracing kernels), the plugin chain (loader, checks, executor, thread pool)
//! and the command line.
//!
//! Data moves one way: `film` -> `scene` -> `engine` -> `chain` -> `cli`; each module uses only
//! the ones before it, and nothing but `chain` knows about plugins (docs/architecture.md,
//! "Layers of the host"; `layers.rs` checks it).

pub mod chain;
pub mod cli;
pub mod engine;
pub mod film;
#[cfg(test)]
mod layers;
pub mod scene;
#[cfg(test)]
mod test_rng;
