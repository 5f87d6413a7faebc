//! Provides `--stage-timeout`: a watchdog thread that notices a stage which does not return from
//! `process_tile`, and hands the image so far to the caller before the process ends.
//!
//! A thread stuck in plugin code cannot be stopped or unwound, and the frame's tile loop waits
//! for it forever, so the render thread never gets control back. The watchdog therefore owns
//! the end of the process once it fires: it tells the other workers to take no new tile, waits
//! until every tile still in flight is a hung one (a tile busy for less than the timeout is given
//! time to finish its merge), copies the framebuffer, and calls the caller's `on_hang`, which
//! writes the outputs and exits. A hung stage that returns after all skips its merge, and the
//! render thread parks instead of starting another frame.

use std::sync::atomic::{AtomicBool, AtomicU32, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use parking_lot::Mutex;
use tessera_sdk::abi::StageKind;

use crate::film::{Framebuffer, RawFramebuffer};

/// What the watchdog reports when a stage hangs.
pub struct Hang {
    /// One line: plugin, stage, tile, pixels, frame and the timeout.
    pub message: String,
    /// The image so far: every completed frame plus the tiles of the current frame that merged.
    pub framebuffer: Framebuffer,
    /// Frames completed before the hang.
    pub frames: u32,
    /// The hung frame's number within its epoch.
    pub frame: u32,
    /// Tiles of the hung frame that merged into `framebuffer` before the hang.
    pub partial_tiles: u32,
    /// Tiles the hung frame renders.
    pub frame_tiles: u32,
}

/// The caller's reaction to a hang. It must end the process (write outputs, then exit):
/// the render thread is blocked for good.
pub type OnHang = Box<dyn Fn(Hang) + Send + Sync>;

/// `--stage-timeout`: the limit and what to do when it is exceeded.
pub struct StageTimeout {
    /// Longest time one `process_tile` call may take.
    pub limit: Duration,
    /// Called once, on the watchdog thread.
    pub on_hang: OnHang,
}

/// What one worker is doing.
#[derive(Clone, Copy)]
struct Busy {
    since: Instant,
    tile: u32,
    x0: u32,
    y0: u32,
    frame: u32,
    /// `None` while merging into the framebuffer.
    stage: Option<StageKind>,
}

/// State shared by the workers, the render loop and the watchdog thread.
pub struct Watch {
    limit: Duration,
    /// Plugin names by stage: RayGeneration, Trace, Shade.
    names: [String; 3],
    slots: Vec<Mutex<Option<Busy>>>,
    abort: AtomicBool,
    done: AtomicBool,
    frames_done: AtomicU32,
    /// Tiles of the current frame merged, and how many it renders.
    merged: AtomicU32,
    frame_tiles: AtomicU32,
    framebuffer: Mutex<Option<RawFramebuffer>>,
}

fn stage_index(kind: StageKind) -> usize {
    match kind {
        StageKind::RayGeneration => 0,
        StageKind::Trace => 1,
        _ => 2,
    }
}

impl Watch {
    /// Whether the watchdog fired: workers take no new tile and skip merges.
    pub fn aborted(&self) -> bool {
        self.abort.load(Ordering::SeqCst)
    }

    /// Worker `thread` starts `stage` on a tile (or, with `stage = None`, its merge).
    pub fn enter(
        &self,
        thread: usize,
        tile: u32,
        xy: (u32, u32),
        frame: u32,
        stage: Option<StageKind>,
    ) {
        if let Some(slot) = self.slots.get(thread) {
            *slot.lock() = Some(Busy {
                since: Instant::now(),
                tile,
                x0: xy.0,
                y0: xy.1,
                frame,
                stage,
            });
        }
    }

    /// Worker `thread` finished its tile.
    pub fn leave(&self, thread: usize) {
        if let Some(slot) = self.slots.get(thread) {
            *slot.lock() = None;
        }
    }

    /// The render loop publishes the framebuffer of the frame being run and the number of
    /// tiles it renders.
    pub fn set_frame(&self, fb: RawFramebuffer, tiles: u32) {
        *self.framebuffer.lock() = Some(fb);
        self.merged.store(0, Ordering::SeqCst);
        self.frame_tiles.store(tiles, Ordering::SeqCst);
    }

    /// Worker `thread` merged its tile into the framebuffer and is done with it.
    pub fn merged(&self, thread: usize) {
        self.merged.fetch_add(1, Ordering::SeqCst);
        self.leave(thread);
    }

    /// The render loop completed a frame.
    pub fn frame_done(&self, frames: u32) {
        self.frames_done.store(frames, Ordering::SeqCst);
    }

    /// The oldest busy slot older than the limit, if any.
    fn hung(&self) -> Option<Busy> {
        self.slots
            .iter()
            .filter_map(|s| *s.lock())
            .filter(|b| b.stage.is_some() && b.since.elapsed() >= self.limit)
            .min_by_key(|b| b.since)
    }

    /// Whether every busy slot is a hung stage call (so nobody touches the framebuffer).
    fn quiescent(&self) -> bool {
        self.slots.iter().all(|s| {
            s.lock()
                .is_none_or(|b| b.stage.is_some() && b.since.elapsed() >= self.limit)
        })
    }
}

/// A running watchdog; [`Watchdog::stop`] ends its thread.
pub struct Watchdog {
    /// The shared state the workers report to.
    pub watch: Arc<Watch>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Watchdog {
    /// Starts the watchdog thread for a pool of `threads` workers running the stages `names`.
    pub fn start(
        timeout: StageTimeout,
        threads: usize,
        names: [String; 3],
    ) -> Result<Self, String> {
        let watch = Arc::new(Watch {
            limit: timeout.limit,
            names,
            slots: (0..threads).map(|_| Mutex::new(None)).collect(),
            abort: AtomicBool::new(false),
            done: AtomicBool::new(false),
            frames_done: AtomicU32::new(0),
            merged: AtomicU32::new(0),
            frame_tiles: AtomicU32::new(0),
            framebuffer: Mutex::new(None),
        });
        let w = Arc::clone(&watch);
        let on_hang = timeout.on_hang;
        // Poll often enough that the report comes within a tenth of the limit (and at most
        // every 100 ms, so a long limit costs nothing measurable).
        let poll = (timeout.limit / 10).clamp(Duration::from_millis(5), Duration::from_millis(100));
        let thread = std::thread::Builder::new()
            .name("tessera-watchdog".into())
            .spawn(move || {
                while !w.done.load(Ordering::SeqCst) {
                    std::thread::sleep(poll);
                    let Some(busy) = w.hung() else { continue };
                    w.abort.store(true, Ordering::SeqCst);
                    while !w.quiescent() {
                        std::thread::sleep(Duration::from_millis(2));
                    }
                    let Some(raw) = *w.framebuffer.lock() else {
                        continue;
                    };
                    // SAFETY: every worker is idle or inside a hung stage call (quiescent), no
                    // new tile starts (abort), the render thread is blocked in the frame, so
                    // nobody writes the framebuffer, which outlives the blocked render.
                    let framebuffer = unsafe { raw.copy() };
                    let stage = busy.stage.unwrap_or(StageKind::Shade);
                    let message = format!(
                        "{} ({}) did not return from process_tile on tile {} (pixels {},{}) in \
                         frame {} within --stage-timeout {} s",
                        w.names[stage_index(stage)],
                        stage.cli_name(),
                        busy.tile,
                        busy.x0,
                        busy.y0,
                        busy.frame,
                        w.limit.as_secs_f64()
                    );
                    on_hang(Hang {
                        message,
                        framebuffer,
                        frames: w.frames_done.load(Ordering::SeqCst),
                        frame: busy.frame,
                        partial_tiles: w.merged.load(Ordering::SeqCst),
                        frame_tiles: w.frame_tiles.load(Ordering::SeqCst),
                    });
                    return;
                }
            })
            .map_err(|e| format!("--stage-timeout: cannot start the watchdog thread: {e}"))?;
        Ok(Watchdog {
            watch,
            thread: Some(thread),
        })
    }

    /// Stops the watchdog thread (the render ended normally).
    pub fn stop(mut self) {
        self.watch.done.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
