//! Provides a host built against tessera-sdk 0.1.0: `v010-host-probe PLUGIN.so` loads the
//! plugin as a 0.1.0 host does, creates its stage with the default parameters and runs one
//! frame of one 64x64 tile-grid image through it, printing one line:
//! `ok NAME STAGE live=N checksum=H` (N live rays of a RayGeneration, H a hash of the rays
//! and samples). Exit code 1 with the error on stderr when the plugin does not load or fails.

use std::ffi::c_void;

use tessera_sdk::abi::*;
use tessera_sdk::abi_stable::library::lib_header_from_path;
use tessera_sdk::abi_stable::prefix_type::WithMetadata;
use tessera_sdk::abi_stable::std_types::{RErr, RResult, RSlice, RStr};

extern "C" fn trace(_: *const c_void, _: &RayPack, hits: &mut HitPack, _: u32) {
    *hits = HitPack::default();
}
extern "C" fn occluded(_: *const c_void, _: &RayPack, _: &[f32; 4], _: u32) -> u32 {
    0
}
extern "C" fn shade(
    _: *const c_void,
    _: &ShadeQuery,
    _: &RayPack,
    _: &HitPack,
    out: &mut SamplePack,
    mask: u32,
) {
    for lane in 0..4 {
        if mask & (1 << lane) != 0 {
            out.set(lane, tessera_sdk::glam::Vec3::splat(0.5));
        }
    }
}
extern "C" fn surface(_: *const c_void, _: &RayPack, _: &HitPack, _: u32, _: &mut SurfaceInfo) -> bool {
    false
}
extern "C" fn background(_: *const c_void, _: &Vec3f) -> Vec3f {
    Vec3f::default()
}
extern "C" fn shared_buffer(
    _: *const c_void,
    name: RStr<'_>,
    _: u32,
    _: u64,
) -> RResult<SharedBuffer, PluginError> {
    RErr(PluginError::Failed {
        message: format!("the probe has no shared buffer `{name}`").into(),
    })
}

const VTABLE: EngineServices_Ref = {
    const S: &WithMetadata<EngineServices> = &WithMetadata::new(EngineServices {
        trace,
        occluded,
        shade,
        surface,
        background,
        shared_buffer,
    });
    EngineServices_Ref(S.static_as_prefix())
};

fn run(path: &str) -> Result<String, String> {
    let header = lib_header_from_path(path.as_ref()).map_err(|e| e.to_string())?;
    let module = header
        .init_root_module::<StageModule_Ref>()
        .map_err(|e| e.to_string().lines().next().unwrap_or_default().to_string())?;
    let manifest = (module.manifest())();
    let params: Vec<ParamValue> = manifest
        .params
        .iter()
        .map(|p| ParamValue {
            name: p.name.clone(),
            value: p.default.clone(),
        })
        .collect();
    let mut stage = (module.create())(RSlice::from_slice(&params))
        .into_result()
        .map_err(|e| e.to_string())?;
    let (width, height) = (64u32, 64u32);
    let color = vec![[0.0f32; 4]; (width * height) as usize];
    let samples = vec![0u32; (width * height) as usize];
    let ctx = FrameContext {
        info: FrameInfo {
            frame: 0,
            epoch: 0,
            seed: 1,
            width,
            height,
            tiles_x: 2,
            tiles_y: 2,
            light_count: 0,
            light: HEADLIGHT,
            camera: CameraInfo {
                position: Vec3f { x: 0.0, y: 0.0, z: 3.0 },
                top_left: Vec3f { x: -1.0, y: 1.0, z: 2.0 },
                step_x: Vec3f { x: 2.0 / 64.0, y: 0.0, z: 0.0 },
                step_y: Vec3f { x: 0.0, y: -2.0 / 64.0, z: 0.0 },
            },
        },
        framebuffer: FramebufferView {
            color: color.as_ptr(),
            samples: samples.as_ptr(),
            width,
            height,
        },
        engine: EngineHandle {
            this: std::ptr::null(),
            vtable: VTABLE,
        },
    };
    let mut tile = Tile::empty();
    tile.width = 32;
    tile.height = 32;
    stage.begin_frame(&ctx).into_result().map_err(|e| e.to_string())?;
    stage
        .process_tile(&ctx, &mut tile)
        .into_result()
        .map_err(|e| e.to_string())?;
    stage.end_frame(&ctx).into_result().map_err(|e| e.to_string())?;
    let live: u32 = tile.rays.iter().map(|r| r.live_mask().count_ones()).sum();
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for v in tile.rays.iter().flat_map(|r| r.origin.iter().chain(r.direction.iter()).flatten()) {
        h = (h ^ u64::from(v.to_bits())).wrapping_mul(0x100_0000_01b3);
    }
    for s in tile.samples.iter() {
        for v in s.color.iter().flatten() {
            h = (h ^ u64::from(v.to_bits())).wrapping_mul(0x100_0000_01b3);
        }
        h = (h ^ u64::from(s.has_sample)).wrapping_mul(0x100_0000_01b3);
    }
    Ok(format!(
        "ok {} {:?} live={live} checksum={h:016x}",
        manifest.name, manifest.stage
    ))
}

fn main() {
    let path = std::env::args().nth(1).unwrap_or_default();
    match run(&path) {
        Ok(line) => println!("{line}"),
        Err(e) => {
            eprintln!("error: {path}: {e}");
            std::process::exit(1);
        }
    }
}
