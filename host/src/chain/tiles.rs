//! Provides the tiles of a frame: the tile grid and its one-job-per-tile schedule over a
//! thread pool, the scratch tile each worker thread reuses, the tile a worker is processing
//! (for fault reports), and the run of one tile through RayGeneration -> Trace -> Shade ->
//! merge.

use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicU64, Ordering};

use parking_lot::Mutex;
use rayon::prelude::*;
use tessera_sdk::abi::{FrameContext, RayPack, Tile, PACKS_PER_TILE, TILE_SIZE};

use super::watchdog::Watch;
use super::Chain;
use crate::film::SharedFramebuffer;

thread_local! {
    /// Each worker thread's reusable tile (55 KB): allocated once per thread, not per tile.
    static SCRATCH: RefCell<Box<Tile>> = RefCell::new(Tile::empty());
}

thread_local! {
    /// The tile this worker thread is processing (index, x0, y0), for fault reports of engine
    /// services, which are called from plugin code and do not know the tile.
    static CURRENT_TILE: Cell<Option<(u32, u32, u32)>> = const { Cell::new(None) };
}

/// The tile the calling worker thread is processing: (index, x0, y0).
pub fn current_tile() -> Option<(u32, u32, u32)> {
    CURRENT_TILE.with(|t| t.get())
}

/// Runs `f` with this thread's scratch tile.
pub fn with_scratch_tile<R>(f: impl FnOnce(&mut Tile) -> R) -> R {
    SCRATCH.with(|t| f(&mut t.borrow_mut()))
}

/// The tiles of a `width` x `height` image: `TILE_SIZE` squares in row-major order, the last
/// column and row cut at the image border.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TileGrid {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Tiles per row.
    pub tiles_x: u32,
    /// Tiles per column.
    pub tiles_y: u32,
}

impl TileGrid {
    /// The grid of a `width` x `height` image.
    pub fn new(width: u32, height: u32) -> TileGrid {
        TileGrid {
            width,
            height,
            tiles_x: width.div_ceil(TILE_SIZE),
            tiles_y: height.div_ceil(TILE_SIZE),
        }
    }

    /// Number of tiles.
    pub fn count(&self) -> u32 {
        self.tiles_x * self.tiles_y
    }

    /// Sets `tile`'s index, origin and size to those of tile `index` (its packs are left as
    /// they are).
    pub fn place(&self, tile: &mut Tile, index: u32) {
        tile.index = index;
        tile.x0 = (index % self.tiles_x) * TILE_SIZE;
        tile.y0 = (index / self.tiles_x) * TILE_SIZE;
        tile.width = (self.width - tile.x0).min(TILE_SIZE);
        tile.height = (self.height - tile.y0).min(TILE_SIZE);
    }

    /// Runs `f` on every tile on `pool`, each on its thread's scratch tile placed by
    /// [`TileGrid::place`]; stops early at the first error.
    pub fn run<E: Send>(
        &self,
        pool: &rayon::ThreadPool,
        f: impl Fn(&mut Tile) -> Result<(), E> + Sync,
    ) -> Result<(), E> {
        self.run_some(pool, None, f)
    }

    /// The indices of the tiles covering the pixel rectangle `[x0, y0, x1, y1)`, row-major.
    pub fn tiles_in(&self, [x0, y0, x1, y1]: [u32; 4]) -> Vec<u32> {
        let (tx0, ty0) = (x0 / TILE_SIZE, y0 / TILE_SIZE);
        let (tx1, ty1) = (
            x1.div_ceil(TILE_SIZE).min(self.tiles_x),
            y1.div_ceil(TILE_SIZE).min(self.tiles_y),
        );
        (ty0..ty1)
            .flat_map(|ty| (tx0..tx1).map(move |tx| ty * self.tiles_x + tx))
            .collect()
    }

    /// [`TileGrid::run`] over the tiles `only` lists (every tile when `None`).
    pub fn run_some<E: Send>(
        &self,
        pool: &rayon::ThreadPool,
        only: Option<&[u32]>,
        f: impl Fn(&mut Tile) -> Result<(), E> + Sync,
    ) -> Result<(), E> {
        let all: Vec<u32>;
        let indices = match only {
            Some(list) => list,
            None => {
                all = (0..self.count()).collect();
                &all
            }
        };
        pool.install(|| {
            indices
                .par_iter()
                .copied()
                // One job per tile: rayon's default splitting makes about two chunks per
                // thread, and a chunk holding the expensive middle of the image leaves the
                // other thread idle at the frame's barrier.
                .with_max_len(1)
                .try_for_each(|index| {
                    with_scratch_tile(|tile| {
                        self.place(tile, index);
                        f(tile)
                    })
                })
        })
    }
}

/// One frame's tile work: runs a tile through the three stages and merges it, counting live
/// primary rays and refused samples and keeping the first failure.
pub struct TileRun<'a> {
    /// The frame's context, as the stages see it.
    pub ctx: &'a FrameContext,
    /// The stages.
    pub chain: &'a Chain,
    /// The framebuffer, merged into tile by tile.
    pub framebuffer: &'a SharedFramebuffer<'a>,
    /// The stage watchdog, if any.
    pub watch: Option<&'a Watch>,
    /// Frame number within the epoch (for messages and the watchdog).
    pub frame: u32,
    /// Live primary rays made by the RayGeneration.
    pub primary: AtomicU64,
    /// Non-finite samples refused by the merge.
    pub nan: AtomicU64,
    /// The first stage failure of the frame.
    pub failure: Mutex<Option<String>>,
}

/// Why a tile was not finished; the message, if any, is in [`TileRun::failure`].
#[derive(Debug)]
pub struct TileStopped;

impl<'a> TileRun<'a> {
    /// A run of `chain` over frame `frame` with nothing counted yet.
    pub fn new(
        ctx: &'a FrameContext,
        chain: &'a Chain,
        framebuffer: &'a SharedFramebuffer<'a>,
        watch: Option<&'a Watch>,
        frame: u32,
    ) -> Self {
        TileRun {
            ctx,
            chain,
            framebuffer,
            watch,
            frame,
            primary: AtomicU64::new(0),
            nan: AtomicU64::new(0),
            failure: Mutex::new(None),
        }
    }

    /// Runs the placed `tile` through RayGeneration -> Trace -> Shade and merges its samples.
    pub fn run(&self, tile: &mut Tile) -> Result<(), TileStopped> {
        let (index, frame, watch) = (tile.index, self.frame, self.watch);
        for p in 0..PACKS_PER_TILE {
            tile.rays[p] = RayPack::NULL;
            tile.hits[p].valid = 0;
            tile.samples[p].has_sample = 0;
        }
        let worker = rayon::current_thread_index().unwrap_or(0);
        if watch.is_some_and(|w| w.aborted()) {
            return Err(TileStopped);
        }
        CURRENT_TILE.with(|t| t.set(Some((index, tile.x0, tile.y0))));
        for (slot, kind) in self.chain.slots() {
            if let Some(w) = watch {
                w.enter(worker, index, (tile.x0, tile.y0), frame, Some(kind));
            }
            if let Err(e) = slot.stage.process_tile(self.ctx, tile).into_result() {
                self.failure.lock().get_or_insert_with(|| {
                    format!(
                        "{} ({}) failed on tile {index} (pixels {},{}) in frame {frame}: {e}",
                        slot.name(),
                        kind.cli_name(),
                        tile.x0,
                        tile.y0
                    )
                });
                if let Some(w) = watch {
                    w.leave(worker);
                }
                CURRENT_TILE.with(|t| t.set(None));
                return Err(TileStopped);
            }
            if kind == tessera_sdk::abi::StageKind::RayGeneration {
                let live: u32 = (0..PACKS_PER_TILE)
                    .map(|p| (tile.rays[p].live_mask() & tile.inside_mask(p)).count_ones())
                    .sum();
                self.primary.fetch_add(u64::from(live), Ordering::Relaxed);
            }
        }
        CURRENT_TILE.with(|t| t.set(None));
        if let Some(w) = watch {
            // Declared a merge before looking at the abort flag, so the watchdog waits
            // for it or the merge is skipped (see the watchdog's docs).
            w.enter(worker, index, (tile.x0, tile.y0), frame, None);
            if w.aborted() {
                w.leave(worker);
                return Err(TileStopped);
            }
        }
        // SAFETY: each tile index is processed by exactly one thread in this frame.
        let counts = unsafe { self.framebuffer.merge_tile(tile) };
        self.nan.fetch_add(counts.non_finite, Ordering::Relaxed);
        if let Some(w) = watch {
            w.leave(worker);
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_covers_the_image_and_cuts_the_border_tiles() {
        let grid = TileGrid::new(TILE_SIZE * 2 + 5, TILE_SIZE + 1);
        assert_eq!((grid.tiles_x, grid.tiles_y, grid.count()), (3, 2, 6));
        let mut tile = Tile::empty();
        grid.place(&mut tile, 2);
        assert_eq!(
            (tile.x0, tile.y0, tile.width, tile.height),
            (2 * TILE_SIZE, 0, 5, TILE_SIZE)
        );
        grid.place(&mut tile, 4);
        assert_eq!(
            (tile.x0, tile.y0, tile.width, tile.height),
            (TILE_SIZE, TILE_SIZE, TILE_SIZE, 1)
        );
    }
}
