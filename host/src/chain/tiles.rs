//! Provides the tiles of a frame: the tile grid and its one-job-per-tile schedule over a
//! thread pool (most expensive tiles first), the scratch tile each worker thread reuses, the
//! tile a worker is processing (for fault reports), and the run of one tile through
//! RayGeneration -> Trace -> Shade -> merge.

use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use parking_lot::Mutex;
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
        self.run_scheduled(pool, only, None, f)
    }

    /// [`TileGrid::run_some`], taking the tiles that cost most in `costs` first and recording
    /// what each costs now (see [`TileCosts`]).
    pub fn run_by_cost<E: Send>(
        &self,
        pool: &rayon::ThreadPool,
        only: Option<&[u32]>,
        costs: &TileCosts,
        f: impl Fn(&mut Tile) -> Result<(), E> + Sync,
    ) -> Result<(), E> {
        self.run_scheduled(pool, only, Some(costs), f)
    }

    /// One job per tile: every pool thread takes the next tile of the order until none is
    /// left or a tile fails (then the others finish the tile they hold and stop).
    fn run_scheduled<E: Send>(
        &self,
        pool: &rayon::ThreadPool,
        only: Option<&[u32]>,
        costs: Option<&TileCosts>,
        f: impl Fn(&mut Tile) -> Result<(), E> + Sync,
    ) -> Result<(), E> {
        let mut order: Vec<u32> = match only {
            Some(list) => list.to_vec(),
            None => (0..self.count()).collect(),
        };
        if let Some(costs) = costs {
            costs.order(&mut order);
        }
        let next = AtomicUsize::new(0);
        let stop = AtomicBool::new(false);
        let first_error: Mutex<Option<E>> = Mutex::new(None);
        pool.broadcast(|_| {
            while !stop.load(Ordering::Relaxed) {
                let Some(&index) = order.get(next.fetch_add(1, Ordering::Relaxed)) else {
                    break;
                };
                let started = costs.map(|c| (c, Instant::now()));
                let done = with_scratch_tile(|tile| {
                    self.place(tile, index);
                    f(tile)
                });
                if let Some((costs, started)) = started {
                    costs.record(index, started.elapsed());
                }
                if let Err(e) = done {
                    first_error.lock().get_or_insert(e);
                    stop.store(true, Ordering::Relaxed);
                }
            }
        });
        first_error.into_inner().map_or(Ok(()), Err)
    }
}

/// What each tile of a grid cost the last time it ran, so that a frame starts with its most
/// expensive tiles (longest processing time first). A frame ends at a barrier: taken in
/// row-major order, its last tile may be an expensive one that a single thread finishes while
/// the others wait. With the cheap tiles last, the threads run out of work within a cheap
/// tile of each other. The order changes which thread runs a tile, never what the tile
/// computes, so images stay bit-identical (docs/architecture.md, "Random numbers").
pub struct TileCosts {
    /// Nanoseconds per tile index (0 = not run yet).
    nanos: Vec<AtomicU64>,
}

impl TileCosts {
    /// No costs known yet for the tiles of `grid` (the first frame runs in row-major order).
    pub fn new(grid: &TileGrid) -> TileCosts {
        TileCosts {
            nanos: (0..grid.count()).map(|_| AtomicU64::new(0)).collect(),
        }
    }

    /// Sorts `tiles` by their last cost, most expensive first; ties (such as tiles never run)
    /// keep row-major order.
    fn order(&self, tiles: &mut [u32]) {
        let cost = |i: u32| {
            self.nanos
                .get(i as usize)
                .map_or(0, |c| c.load(Ordering::Relaxed))
        };
        tiles.sort_by_key(|&i| (std::cmp::Reverse(cost(i)), i));
    }

    /// How many tiles have a known cost (ran at least once).
    pub fn recorded(&self) -> usize {
        self.nanos
            .iter()
            .filter(|c| c.load(Ordering::Relaxed) > 0)
            .count()
    }

    /// Records that tile `index` took `took`.
    fn record(&self, index: u32, took: Duration) {
        if let Some(c) = self.nanos.get(index as usize) {
            c.store(
                u64::try_from(took.as_nanos()).unwrap_or(u64::MAX).max(1),
                Ordering::Relaxed,
            );
        }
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
    /// Samples the stages set (merged or refused).
    pub samples: AtomicU64,
    /// Tiles merged into the framebuffer.
    pub merged: AtomicU32,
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
            samples: AtomicU64::new(0),
            merged: AtomicU32::new(0),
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
        self.samples
            .fetch_add(counts.merged + counts.non_finite, Ordering::Relaxed);
        self.merged.fetch_add(1, Ordering::Relaxed);
        if let Some(w) = watch {
            w.merged(worker);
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

    /// The tiles a pool thread takes, in the order it takes them.
    fn visits(
        grid: &TileGrid,
        pool: &rayon::ThreadPool,
        only: Option<&[u32]>,
        costs: &TileCosts,
    ) -> Vec<u32> {
        let seen = Mutex::new(Vec::new());
        let done: Result<(), ()> = grid.run_by_cost(pool, only, costs, |tile| {
            seen.lock().push(tile.index);
            Ok(())
        });
        assert!(done.is_ok());
        seen.into_inner()
    }

    /// With no costs known a frame takes its tiles in row-major order; after that the most
    /// expensive first, ties in row-major order, each tile exactly once, also for a subset
    /// (`only`); on two threads every tile still runs exactly once.
    #[test]
    fn tiles_run_once_each_most_expensive_first() {
        let grid = TileGrid::new(TILE_SIZE * 3, TILE_SIZE * 2);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let costs = TileCosts::new(&grid);
        assert_eq!(visits(&grid, &one, None, &costs), [0, 1, 2, 3, 4, 5]);
        // A run records the tiles' real costs, so each check sets them first.
        let set_costs = || {
            for (tile, micros) in [(0, 5), (1, 40), (2, 5), (3, 90), (4, 1), (5, 5)] {
                costs.record(tile, Duration::from_micros(micros));
            }
        };
        set_costs();
        assert_eq!(visits(&grid, &one, None, &costs), [3, 1, 0, 2, 5, 4]);
        set_costs();
        assert_eq!(visits(&grid, &one, Some(&[4, 0, 1]), &costs), [1, 0, 4]);
        let two = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let mut all = visits(&grid, &two, None, &costs);
        all.sort_unstable();
        assert_eq!(all, [0, 1, 2, 3, 4, 5]);
    }

    /// The first failing tile's error is returned and the remaining tiles are not started
    /// (one thread: nothing runs after the failure).
    #[test]
    fn a_failing_tile_stops_the_frame() {
        let grid = TileGrid::new(TILE_SIZE * 3, TILE_SIZE * 2);
        let one = rayon::ThreadPoolBuilder::new()
            .num_threads(1)
            .build()
            .unwrap();
        let ran = Mutex::new(Vec::new());
        let done = grid.run_some(&one, None, |tile| {
            ran.lock().push(tile.index);
            if tile.index == 2 {
                Err(tile.index)
            } else {
                Ok(())
            }
        });
        assert_eq!(done, Err(2));
        assert_eq!(ran.into_inner(), [0, 1, 2]);
    }
}
