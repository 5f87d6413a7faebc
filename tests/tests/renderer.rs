//! The library's render session, [`tessera::chain::Renderer`], through real plugins: steps of
//! a render add up to the uninterrupted render bit for bit, the tiles' costs survive between
//! steps (so a stepped render, as the viewer's, starts each frame with the costliest tiles),
//! the cancel flag stops a step after the current frame and leaves the renderer usable, and a
//! camera change starts a new epoch.

use std::sync::atomic::Ordering;
use std::sync::Arc;

use tessera::chain::{self, ChainSpec, Registry, Renderer};
use tessera::engine::{Engine, EngineSettings};
use tessera_tests::*;

const SIZE: (u32, u32) = (80, 48);

fn engine() -> Arc<Engine> {
    let scene = tessera::scene::load("default").unwrap();
    let settings = EngineSettings::for_scene(&scene, 7);
    Arc::new(Engine::new(scene, settings))
}

fn chain(name: &str) -> chain::Chain {
    let dir = plugin_lib("stock-raygen").parent().unwrap().to_path_buf();
    let registry = Registry::new(&[dir]);
    let spec = ChainSpec::preset(name).unwrap();
    chain::build_chain_layered(&registry, &spec, &[], &tessera::engine::keys::names()).unwrap()
}

#[test]
fn steps_add_up_to_the_uninterrupted_render_bit_for_bit() {
    for name in ["stock", "adaptive"] {
        let engine = engine();
        let mut whole = chain(name);
        let mut fb = tessera::film::Framebuffer::new(SIZE.0, SIZE.1);
        let limits = chain::RenderLimits::frames(9);
        let outcome = chain::render(&engine, &mut whole, &mut fb, 2, limits, |_, _, _| {}).unwrap();
        assert_eq!(outcome.frames, 9);

        let mut r = Renderer::new(Arc::clone(&engine), chain(name), SIZE, 1).unwrap();
        for n in [2, 3, 4] {
            let o = r.step(n, false, &[], |_| {}).unwrap();
            assert!(o.error.is_none(), "{name}: {:?}", o.error);
        }
        assert_eq!(r.progress().frames, 9);
        assert_eq!(r.framebuffer().sums(), fb.sums(), "{name}: sums differ");
        assert_eq!(r.framebuffer().sample_counts(), fb.sample_counts());
    }
}

#[test]
fn tile_costs_survive_between_steps() {
    let mut r = Renderer::new(engine(), chain("stock"), SIZE, 2).unwrap();
    let tiles = chain::TileGrid::new(SIZE.0, SIZE.1).count() as usize;
    assert_eq!(r.tile_costs().recorded(), 0, "no frame ran yet");
    r.step(1, false, &[], |_| {}).unwrap();
    // Every tile's cost of the first step is there when the next step orders its tiles.
    assert_eq!(r.tile_costs().recorded(), tiles);
    r.step(1, false, &[], |_| {}).unwrap();
    assert_eq!(r.tile_costs().recorded(), tiles);
}

#[test]
fn cancel_stops_after_the_current_frame_and_the_renderer_goes_on() {
    let mut r = Renderer::new(engine(), chain("stock"), SIZE, 2).unwrap();
    let cancel = r.cancel_flag();
    let o = r
        .step(50, false, &[], |b| {
            if b.progress.frames == 3 {
                cancel.store(true, Ordering::Relaxed);
            }
        })
        .unwrap();
    assert!(o.interrupted);
    assert_eq!(r.progress().frames, 3);
    let o = r.step(2, false, &[], |_| {}).unwrap();
    assert!(!o.interrupted);
    assert_eq!(r.progress().frames, 5);
    assert!(r.framebuffer().sample_counts().iter().all(|&s| s == 5));
}

#[test]
fn a_camera_change_starts_a_new_epoch() {
    let mut r = Renderer::new(engine(), chain("stock"), SIZE, 2).unwrap();
    r.step(3, false, &[], |_| {}).unwrap();
    let moved = r.camera().orbit(10.0);
    r.set_camera(moved);
    assert_eq!(r.progress().epoch, 1);
    assert_eq!(r.progress().frames, 0);
    assert!(r.framebuffer().sample_counts().iter().all(|&s| s == 0));
    r.step(2, false, &[], |_| {}).unwrap();
    assert_eq!(r.progress().epoch_frames, 2);
    assert!(r.framebuffer().sample_counts().iter().all(|&s| s == 2));
}

/// A renderer checkpointed after 4 frames and resumed in a new renderer gives, 5 frames later,
/// the uninterrupted 9-frame render bit for bit (the adaptive chain's shared buffers included).
#[test]
fn a_checkpoint_resumes_in_a_new_renderer_bit_for_bit() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.ckpt");
    let engine = engine();
    let mut whole = Renderer::new(Arc::clone(&engine), chain("adaptive"), SIZE, 2).unwrap();
    whole.step(9, false, &[], |_| {}).unwrap();

    let mut first = Renderer::new(Arc::clone(&engine), chain("adaptive"), SIZE, 1).unwrap();
    first.step(4, false, &[], |_| {}).unwrap();
    let id = [("render".to_string(), "test".to_string())];
    first.write_checkpoint(&path, &id, &[]).unwrap();
    drop(first);

    let saved = tessera::chain::checkpoint::read(&path).unwrap();
    assert_eq!(saved.identity, id);
    let mut second = Renderer::new(engine, chain("adaptive"), SIZE, 2).unwrap();
    second.resume(saved).unwrap();
    assert_eq!(second.progress().frames, 4);
    second.step(5, false, &[], |_| {}).unwrap();
    assert_eq!(second.progress(), whole.progress());
    assert_eq!(second.framebuffer().sums(), whole.framebuffer().sums());
    assert_eq!(
        second.framebuffer().sample_counts(),
        whole.framebuffer().sample_counts()
    );
}
