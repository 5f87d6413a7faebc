//! Provides the tessera host: scenes, the engine (BVH, path-tracing kernel), the framebuffer and
//! outputs, the plugin chain (loader, checks, executor, thread pool) and the command line.
//!
//! Data moves one way: `scene` -> `engine` -> `film` -> `chain` -> `cli`. Nothing in `engine`
//! knows about plugins.

pub mod chain;
pub mod cli;
pub mod engine;
pub mod film;
pub mod scene;
#[cfg(test)]
mod test_rng;
