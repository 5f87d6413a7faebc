//! The adaptive RayGeneration's evaluation on hand-made states, in process: the host's real
//! engine services and shared buffers, a framebuffer and criterion set up by hand, and the
//! neighbour guard checked pixel by pixel (isolated candidates, horizontal and vertical active
//! pairs, image borders, tile borders).

use adaptive_common::{mask_copy_written, mask_position, mask_words, CRITERION, MASK, OLD_IMAGE};
use tessera::chain::services::{HostServices, SharedBuffers};
use tessera::engine::{Engine, EngineSettings};
use tessera::film::Framebuffer;
use tessera::scene::{CameraDesc, Scene};
use tessera_sdk::abi::{FrameContext, FrameInfo, Tile, TILE_SIZE};
use tessera_sdk::prelude::{ParamValue, Params, TileStage, Value};

const W: u32 = 64;
const H: u32 = 32;
const TILES_X: u32 = 2;

/// Runs one evaluating frame (f = 2, headlight) of the adaptive RayGeneration with n = 0,
/// n_eps = 0: `candidates` have K = 0 (-> 1 > n_eps), every other active pixel K = -100;
/// `inactive` are deactivated in last frame's mask. The colour equals the old image everywhere.
/// Returns the set of pixels inactive after the frame.
fn evaluate(candidates: &[(u32, u32)], inactive: &[(u32, u32)]) -> Vec<(u32, u32)> {
    let mut scene = Scene::empty("empty");
    scene.camera = CameraDesc::default();
    let engine = Engine::new(scene, EngineSettings::default());
    let buffers = SharedBuffers::default();
    let services = HostServices::new(&engine, &buffers);
    let mut fb = Framebuffer::new(W, H);
    for y in 0..H {
        for x in 0..W {
            fb.set_pixel(x, y, [0.5, 0.5, 0.5], 10);
        }
    }
    let params = [
        ParamValue {
            name: "epsilon".into(),
            value: Value::Float(0.01),
        },
        ParamValue {
            name: "n".into(),
            value: Value::Int(0),
        },
        ParamValue {
            name: "n_eps".into(),
            value: Value::Int(0),
        },
        ParamValue {
            name: "jitter_sampler".into(),
            value: Value::Text("independent".into()),
        },
    ];
    let mut stage = adaptive_raygen::create(&Params(&params)).unwrap();
    let frame = 2;
    let shared = fb.shared();
    let ctx = FrameContext {
        info: FrameInfo {
            frame,
            epoch: 0,
            seed: 0,
            width: W,
            height: H,
            tiles_x: TILES_X,
            tiles_y: 1,
            light_count: 0,
            light: tessera_sdk::abi::HEADLIGHT,
            camera: CameraDesc::default().info(W, H).unwrap(),
        },
        framebuffer: shared.view(),
        engine: services.handle(),
    };
    stage.begin_frame(&ctx).unwrap();
    let pixels = (W * H) as u64;
    let words = mask_words(2);
    let old = buffers.get_or_create(OLD_IMAGE, 12, pixels).unwrap();
    let k = buffers.get_or_create(CRITERION, 2, pixels).unwrap();
    let mask = buffers.get_or_create(MASK, 4, 2 * words as u64).unwrap();
    let prev = 1 - mask_copy_written(frame);
    // SAFETY: single-threaded set-up of buffers nobody else uses.
    unsafe {
        for i in 0..pixels as usize {
            old.write::<[f32; 3]>(i, [0.5, 0.5, 0.5]);
            k.write::<i16>(i, -100);
        }
        for &(x, y) in candidates {
            k.write::<i16>((y * W + x) as usize, 0);
        }
        for &(x, y) in inactive {
            let (word, bit) = mask_position(x, y, TILES_X);
            let p = (mask.ptr as *mut u32).add(prev * words + word);
            *p |= 1 << bit;
        }
    }
    for index in 0..TILES_X {
        let mut tile = Tile::empty();
        tile.index = index;
        tile.x0 = index * TILE_SIZE;
        tile.width = TILE_SIZE;
        tile.height = TILE_SIZE;
        stage.process_tile(&ctx, &mut tile).unwrap();
        // Inactive pixels get NULL rays, active ones real rays.
        for pack in 0..256 {
            for lane in 0..4 {
                let (x, y) = tile.pixel(pack, lane);
                let (word, bit) = mask_position(x, y, TILES_X);
                let cur = mask_copy_written(frame);
                let off = unsafe { *(mask.ptr as *const u32).add(cur * words + word) } >> bit & 1;
                assert_eq!(tile.rays[pack].is_null(lane), off == 1, "ray of ({x}, {y})");
            }
        }
    }
    let cur = mask_copy_written(frame);
    let mut out = Vec::new();
    for y in 0..H {
        for x in 0..W {
            let (word, bit) = mask_position(x, y, TILES_X);
            // SAFETY: the frame is over.
            if unsafe { *(mask.ptr as *const u32).add(cur * words + word) } >> bit & 1 == 1 {
                out.push((x, y));
            }
        }
    }
    out
}

fn newly_off(candidates: &[(u32, u32)], inactive: &[(u32, u32)]) -> Vec<(u32, u32)> {
    evaluate(candidates, inactive)
        .into_iter()
        .filter(|p| !inactive.contains(p))
        .collect()
}

#[test]
fn isolated_candidate_stays_active() {
    assert_eq!(newly_off(&[(10, 10)], &[]), []);
}

#[test]
fn horizontal_or_vertical_active_pair_blocks() {
    // A vertical line of candidates: each one's up and down are candidates (inactive after
    // step 1), but its left and right are active, so the horizontal pair keeps all of them.
    assert_eq!(newly_off(&[(10, 10), (10, 9), (10, 11)], &[]), []);
    // A horizontal line: the vertical pair keeps all of them.
    assert_eq!(newly_off(&[(10, 10), (9, 10), (11, 10)], &[]), []);
    // Break the horizontal pair of the vertical line's middle pixel: only it goes.
    assert_eq!(
        newly_off(&[(10, 10), (10, 9), (10, 11)], &[(11, 10)]),
        [(10, 10)]
    );
}

#[test]
fn candidate_with_one_neighbour_missing_in_each_pair_is_deactivated() {
    // Left inactive since last frame, down a candidate: neither pair is complete.
    let off = newly_off(&[(10, 10), (10, 11)], &[(9, 10)]);
    assert!(off.contains(&(10, 10)), "{off:?}");
    // A whole candidate block deactivates together (no pixel inside has an active pair).
    let block: Vec<(u32, u32)> = (4..8).flat_map(|x| (4..8).map(move |y| (x, y))).collect();
    assert_eq!(newly_off(&block, &[]).len(), 16);
}

#[test]
fn outside_the_image_counts_as_inactive() {
    // Left edge, not a corner: up and down active -> stays.
    assert_eq!(newly_off(&[(0, 5)], &[]), []);
    // Corner (0, 0): left and up are outside; with right a candidate, no pair is complete.
    assert_eq!(newly_off(&[(0, 0), (1, 0)], &[]), [(0, 0), (1, 0)]);
    // Bottom-right corner of the image.
    assert_eq!(newly_off(&[(63, 31), (62, 31)], &[]), [(62, 31), (63, 31)]);
}

#[test]
fn tile_borders_read_the_neighbour_tile_from_last_frames_mask() {
    // (31, 10) is in tile 0; its right neighbour (32, 10) in tile 1 is a candidate this frame,
    // but tile 0 reads last frame's mask, where it is active: left (30,10) active too -> the
    // horizontal pair blocks. Up/down are candidates so the vertical pair cannot.
    let c = [(31, 10), (32, 10), (31, 9), (31, 11)];
    let off = newly_off(&c, &[]);
    assert!(!off.contains(&(31, 10)), "{off:?}");
    // The same from the other side: (32, 10) sees (31, 10) active in last frame's mask and
    // (33, 10) active: it stays too.
    assert!(!off.contains(&(32, 10)), "{off:?}");
    // With (32, 10) inactive since last frame, (31, 10) loses its horizontal pair.
    let off = newly_off(&[(31, 10), (31, 9), (31, 11)], &[(32, 10)]);
    assert!(off.contains(&(31, 10)), "{off:?}");
}
