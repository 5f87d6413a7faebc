//! Provides the root-module layout of tessera-sdk 0.1.0, before the fields that 0.1.1 appended
//! ([`crate::abi::StageModule::param_ranges`], [`crate::abi::StageModule::aovs`],
//! [`crate::abi::Stage::fill_aov`]), so that a host can still load a plugin built against it.
//!
//! abi_stable accepts a library whose prefix types have *more* fields than the loader knows
//! (a newer plugin in an older host) but refuses one with *fewer* (an older plugin in a newer
//! host: "too many fields"). The host therefore checks an older plugin against this layout,
//! which is the 0.1.0 one field for field (abi_stable compares type names and packages, not
//! module paths), and then reads the module through the current type: the prefix metadata the
//! plugin itself carries makes the appended accessors return `None` and the appended trait
//! method fall back to its default. See `docs/abi-versioning.md`.
//!
//! Only the host uses this module; plugins never need it.

#![allow(non_camel_case_types, non_local_definitions, missing_docs)]

use abi_stable::{
    library::RootModule,
    package_version_strings, sabi_trait,
    sabi_types::VersionStrings,
    std_types::{RBox, RResult, RSlice},
    StableAbi,
};

use crate::abi::{FrameContext, Manifest, ParamValue, PluginError, Tile};

/// The 0.1.0 stage trait: three methods.
#[sabi_trait]
pub trait Stage: Send + Sync {
    fn begin_frame(&mut self, ctx: &FrameContext) -> RResult<(), PluginError>;
    fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> RResult<(), PluginError>;
    #[sabi(last_prefix_field)]
    fn end_frame(&mut self, ctx: &FrameContext) -> RResult<(), PluginError>;
}

/// The 0.1.0 owned stage object.
pub type StageBox = Stage_TO<'static, RBox<()>>;

/// The 0.1.0 root module: three fields.
#[repr(C)]
#[derive(StableAbi)]
#[sabi(kind(Prefix(prefix_ref = StageModule_Ref)))]
#[sabi(missing_field(option))]
pub struct StageModule {
    pub abi_version: u32,
    pub manifest: extern "C" fn() -> Manifest,
    #[sabi(last_prefix_field)]
    pub create: extern "C" fn(params: RSlice<'_, ParamValue>) -> RResult<StageBox, PluginError>,
}

impl RootModule for StageModule_Ref {
    abi_stable::declare_root_module_statics! {StageModule_Ref}
    const BASE_NAME: &'static str = "tessera_stage";
    const NAME: &'static str = "tessera_stage";
    const VERSION_STRINGS: VersionStrings = package_version_strings!();
}
