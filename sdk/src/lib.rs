//! Provides everything needed to write a tessera stage plugin: the stable ABI ([`abi`]), the
//! deterministic sampler ([`sampler`]), ray-origin offsetting ([`geometry`]), conveniences
//! ([`prelude`]) and the [`export_stage!`] macro. With the cargo feature `testing`, `testing`
//! adds a fake engine and a frame runner for a plugin's unit tests.
//!
//! tessera mirrors RenderGin's execution chain: every frame, each 32x32 [`abi::Tile`] runs
//! through a **RayGeneration**, a **Trace** and a **Shade** stage. Each stage is a `cdylib`
//! loaded at run time; the host owns the framebuffer and calls the stages from many threads.
//!
//! A complete Shade stage that colours every hit by its shading normal:
//!
//! ```
//! use tessera_sdk::prelude::*;
//!
//! struct NormalShade;
//!
//! impl TileStage for NormalShade {
//!     fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
//!         for pack in 0..PACKS_PER_TILE {
//!             let rays = tile.rays[pack];
//!             let hits = tile.hits[pack];
//!             tile.samples[pack].has_sample = 0;
//!             for lane in 0..LANES {
//!                 if rays.live_mask() & (1 << lane) == 0 {
//!                     continue; // NULL ray: no sample, the pixel keeps its value
//!                 }
//!                 let rgb = match ctx.engine.surface(&rays, &hits, lane) {
//!                     Some(s) => (Vec3::from(s.normal) + Vec3::ONE) * 0.5,
//!                     None => Vec3::ZERO,
//!                 };
//!                 // Index the pack at the write rather than holding `&mut tile.samples[pack]`
//!                 // across the loop: that borrow would forbid `tile.pixel(pack, lane)` here
//!                 // (E0502).
//! #               let _ = tile.pixel(pack, lane); // compiles: no borrow held (the guide's test)
//!                 tile.samples[pack].set(lane, rgb);
//!             }
//!         }
//!         Ok(())
//!     }
//! }
//!
//! fn manifest() -> PluginManifest {
//!     ManifestBuilder::new("normal-shade", env!("CARGO_PKG_VERSION"), StageKind::Shade)
//!         .doc("Colours hits by their shading normal.")
//!         .capabilities(Capabilities::HANDLES_NULL_RAYS)
//!         .build()
//! }
//!
//! fn create(_params: &Params<'_>) -> Result<NormalShade, PluginError> {
//!     Ok(NormalShade)
//! }
//!
//! tessera_sdk::export_stage!(manifest: manifest, create: create);
//! # fn main() {}
//! ```
//!
//! Build it with `crate-type = ["cdylib"]` and run it with
//! `tessera render --shade path/to/libnormal_shade.so`.
#![deny(missing_docs)]

pub mod abi;
#[doc(hidden)]
pub mod abi_v0;
pub mod filter;
pub mod geometry;
pub mod prelude;
pub mod sampler;
pub mod shared;
pub mod sobol;
pub mod spherical;
// Also under `cfg(test)`, so `cargo test --workspace` runs the module's own tests without
// turning the feature on for every crate of the workspace.
#[cfg(any(feature = "testing", test))]
pub mod testing;
pub mod value;
pub mod warp;

pub use abi_stable;
pub use glam;

/// The symbol name under which abi_stable looks for a library's root-module header
/// (`abi_stable::library::ROOT_MODULE_LOADER_NAME`); a test checks the two agree.
#[doc(hidden)]
#[macro_export]
macro_rules! __root_module_loader_name {
    () => {
        "_1as_0lib_1header_0root_bmodule_bloader"
    };
}

/// Exports a stage plugin: generates the abi_stable root module of the library.
///
/// `manifest` is a `fn() -> PluginManifest` (what [`prelude::ManifestBuilder::build`] returns;
/// a `fn() -> Manifest` works too), `create` a `fn(&Params) -> Result<S, PluginError>` for a
/// [`prelude::TileStage`] `S`. Every entry point catches panics and returns
/// [`abi::PluginError::Panicked`] instead (a panic must never cross the ABI). Use it once per
/// library, at the crate root. The plugin needs no dependency but `tessera-sdk`.
#[macro_export]
macro_rules! export_stage {
    (manifest: $manifest:expr, create: $create:expr $(,)?) => {
        const _: () = {
            use $crate::abi_stable as __abi;

            extern "C" fn __tessera_manifest() -> $crate::abi::Manifest {
                $crate::prelude::__manifest($manifest).manifest
            }

            extern "C" fn __tessera_param_ranges(
            ) -> __abi::std_types::RVec<$crate::abi::ParamRange> {
                $crate::prelude::__manifest($manifest).ranges.into()
            }

            extern "C" fn __tessera_aovs() -> __abi::std_types::RVec<$crate::abi::AovSpec> {
                $crate::prelude::__manifest($manifest).aovs.into()
            }

            extern "C" fn __tessera_create(
                params: __abi::std_types::RSlice<'_, $crate::abi::ParamValue>,
            ) -> __abi::std_types::RResult<$crate::abi::StageBox, $crate::abi::PluginError> {
                $crate::prelude::__create(params, $create)
            }

            extern "C" fn __tessera_examples(
            ) -> __abi::std_types::RVec<$crate::abi::PluginExample> {
                $crate::prelude::__manifest($manifest).examples.into()
            }

            #[export_name = "tessera_examples_v1"]
            pub static __TESSERA_EXAMPLES: $crate::abi::ExamplesExport =
                $crate::abi::ExamplesExport {
                    layout: <__abi::std_types::RVec<$crate::abi::PluginExample> as __abi::StableAbi>::LAYOUT,
                    examples: __tessera_examples,
                };

            fn __tessera_root_module() -> $crate::abi::StageModule_Ref {
                use __abi::prefix_type::PrefixTypeTrait;
                $crate::abi::StageModule {
                    abi_version: $crate::prelude::__manifest($manifest).abi_version,
                    manifest: __tessera_manifest,
                    create: __tessera_create,
                    param_ranges: __tessera_param_ranges,
                    aovs: __tessera_aovs,
                }
                .leak_into_prefix()
            }

            extern "C" fn __tessera_erased_root() -> __abi::library::RootModuleResult {
                __abi::library::__call_root_module_loader(__tessera_root_module)
            }

            #[export_name = $crate::__root_module_loader_name!()]
            pub static __TESSERA_ROOT_MODULE_LOADER: __abi::library::LibHeader = unsafe {
                __abi::library::LibHeader::from_constructor::<$crate::abi::StageModule_Ref>(
                    __tessera_erased_root,
                    __abi::library::CheckTypeLayout::Yes,
                )
            };
        };
    };
}

#[cfg(test)]
mod tests {
    use super::abi::*;
    use std::mem::{align_of, size_of};

    #[test]
    fn root_module_loader_symbol_matches_abi_stable() {
        assert_eq!(
            __root_module_loader_name!(),
            abi_stable::library::ROOT_MODULE_LOADER_NAME
        );
    }

    #[test]
    fn abi_type_sizes_and_alignments_are_as_documented() {
        assert_eq!((size_of::<Vec3f>(), align_of::<Vec3f>()), (12, 4));
        assert_eq!((size_of::<RayPack>(), align_of::<RayPack>()), (96, 4));
        assert_eq!((size_of::<HitPack>(), align_of::<HitPack>()), (68, 4));
        assert_eq!((size_of::<SamplePack>(), align_of::<SamplePack>()), (52, 4));
        assert_eq!((size_of::<Tile>(), align_of::<Tile>()), (55_316, 4));
        assert_eq!((size_of::<CameraInfo>(), align_of::<CameraInfo>()), (80, 4));
        assert_eq!(
            (size_of::<PixelFilterInfo>(), align_of::<PixelFilterInfo>()),
            (12, 4)
        );
        assert_eq!((size_of::<FrameInfo>(), align_of::<FrameInfo>()), (120, 8));
        assert_eq!((size_of::<ShadeQuery>(), align_of::<ShadeQuery>()), (24, 4));
        assert_eq!(
            (size_of::<SurfaceInfo>(), align_of::<SurfaceInfo>()),
            (56, 4)
        );
        assert_eq!(
            (size_of::<SharedBuffer>(), align_of::<SharedBuffer>()),
            (24, 8)
        );
        assert_eq!(
            (size_of::<EngineHandle>(), align_of::<EngineHandle>()),
            (16, 8)
        );
        assert_eq!(
            (size_of::<FramebufferView>(), align_of::<FramebufferView>()),
            (24, 8)
        );
        assert_eq!((size_of::<StageKind>(), align_of::<StageKind>()), (1, 1));
        assert_eq!(
            (size_of::<Capabilities>(), align_of::<Capabilities>()),
            (4, 4)
        );
        assert_eq!((size_of::<Value>(), align_of::<Value>()), (40, 8));
        assert_eq!((size_of::<ParamSpec>(), align_of::<ParamSpec>()), (104, 8));
        assert_eq!((size_of::<ParamValue>(), align_of::<ParamValue>()), (72, 8));
        assert_eq!((size_of::<ParamRange>(), align_of::<ParamRange>()), (48, 8));
        assert_eq!((size_of::<AovMeaning>(), align_of::<AovMeaning>()), (4, 4));
        assert_eq!((size_of::<AovSpec>(), align_of::<AovSpec>()), (112, 8));
        assert_eq!(
            (size_of::<PluginExample>(), align_of::<PluginExample>()),
            (64, 8)
        );
        assert_eq!(
            (size_of::<ExamplesExport>(), align_of::<ExamplesExport>()),
            (16, 8)
        );
    }

    #[test]
    fn the_examples_symbol_is_the_one_the_macro_exports() {
        // The macro needs a literal for `export_name`; this keeps the two in step.
        let lib = include_str!("lib.rs");
        assert!(lib.contains(&format!("#[export_name = \"{EXAMPLES_SYMBOL}\"]")));
    }

    #[test]
    fn null_ray_convention() {
        let mut p = RayPack::NULL;
        assert_eq!(p.live_mask(), 0);
        assert!((0..4).all(|l| p.is_null(l)));
        p.set(2, glam::Vec3::ONE, glam::Vec3::X);
        assert_eq!(p.live_mask(), 0b0100);
        assert!(!p.is_null(2) && p.is_null(1));
    }

    #[test]
    fn lane_order_is_the_documented_quad_order() {
        use crate::prelude::lane_pixel;
        assert_eq!(lane_pixel(32, 64, 0, 0), (32, 64));
        assert_eq!(lane_pixel(32, 64, 0, 1), (33, 64));
        assert_eq!(lane_pixel(32, 64, 0, 2), (32, 65));
        assert_eq!(lane_pixel(32, 64, 0, 3), (33, 65));
        assert_eq!(lane_pixel(0, 0, 17, 3), (3, 3));
    }
}
