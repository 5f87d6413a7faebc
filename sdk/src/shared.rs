//! Provides typed, tile-scoped views of the host's shared buffers ([`SharedBuffer`]) and the
//! tile-major layout of per-pixel bit masks ([`MaskLayout`]), so that a stage reads and writes
//! them without `unsafe`.
//!
//! A shared buffer is host memory that every tile of a frame can reach; what makes a write
//! race-free is *which* elements a call touches (docs/architecture.md, "Shared buffers"). The
//! views here turn that rule into types:
//!
//! | call | view | what it reaches |
//! |---|---|---|
//! | `process_tile` | [`PixelBuffer::tile_mut`] -> [`TilePixels`] | the calling tile's pixels, read and write |
//! | `process_tile` | [`TileMask::tile_mut`] -> [`TileWords`] | the calling tile's words of the copy written this frame |
//! | `process_tile`, `begin_frame`, `end_frame`, `fill_aov` | [`TileMask::previous`] -> [`MaskCopy`] | the whole copy written last frame, read only |
//! | `begin_frame`, `end_frame` | [`Buffer::frame_mut`] | the whole buffer, read and write |
//! | `begin_frame`, `end_frame`, `fill_aov` | [`Buffer::read`], [`TileMask::written`] | the whole buffer / this frame's copy, read only |
//!
//! The calling tile is not taken from the `&mut Tile` a stage may change but recorded by the
//! sdk before the stage runs (the [`export_stage!`](crate::export_stage) wrapper and
//! `testing::run_frame` do it); a view asked for outside the call it belongs to, a
//! second mutable view of one buffer in one call, or a handle of an earlier render epoch is an
//! error ([`PluginError::Failed`]), never undefined behaviour.
//!
//! ```
//! use tessera_sdk::prelude::*;
//!
//! /// Counts, per pixel, the frames that shot it.
//! struct Count(Option<PixelBuffer<u32>>);
//!
//! impl TileStage for Count {
//!     fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
//!         self.0 = Some(PixelBuffer::request(ctx, "count.frames")?);
//!         Ok(())
//!     }
//!     fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
//!         let mut count = self.0.ok_or_else(|| PluginError::failed("no buffer"))?.tile_mut(ctx)?;
//!         for y in 0..tile.height {
//!             for n in count.row_mut(y) {
//!                 *n += 1;
//!             }
//!         }
//!         Ok(())
//!     }
//! }
//! ```
//!
//! # The safety argument
//! It is made once, in `Span::slice`. The host (host/src/chain/tiles.rs, services.rs)
//! guarantees: a buffer's memory is fixed and valid for its epoch; `begin_frame` and
//! `end_frame` run on one thread while no `process_tile` runs; each tile of a frame is processed
//! by exactly one thread, its stages one after another; tiles cover disjoint pixels; no stage
//! writes a shared buffer while `fill_aov` runs. Given that, a mutable view of the calling
//! tile's elements (pixels, or the tile's mask words of this frame's copy) aliases nothing
//! another thread touches, and this module's bookkeeping keeps two views on one thread apart.

use std::cell::{Cell, RefCell};
use std::marker::PhantomData;
use std::ops::{Deref, DerefMut, Index, IndexMut, Range};

use crate::abi::{FrameContext, FrameInfo, PluginError, SharedBuffer, TILE_SIZE};

/// Types valid for every bit pattern, so a zeroed or checkpoint-restored shared buffer holds
/// valid values of them: plain integers, floats, and arrays of those.
///
/// # Safety
/// Every bit pattern of `size_of::<Self>()` bytes must be a valid `Self`, and `Self` must have
/// no padding and no interior mutability or pointers.
pub unsafe trait AnyBits: Copy + Send + Sync + 'static {}

// SAFETY: integers and floats are valid for every bit pattern and have no padding.
unsafe impl AnyBits for u8 {}
// SAFETY: as above.
unsafe impl AnyBits for u16 {}
// SAFETY: as above.
unsafe impl AnyBits for u32 {}
// SAFETY: as above.
unsafe impl AnyBits for u64 {}
// SAFETY: as above.
unsafe impl AnyBits for i8 {}
// SAFETY: as above.
unsafe impl AnyBits for i16 {}
// SAFETY: as above.
unsafe impl AnyBits for i32 {}
// SAFETY: as above.
unsafe impl AnyBits for i64 {}
// SAFETY: as above.
unsafe impl AnyBits for f32 {}
// SAFETY: as above.
unsafe impl AnyBits for f64 {}
// SAFETY: an array of such elements has no padding between them and is valid for every bit
// pattern when each element is.
unsafe impl<T: AnyBits, const N: usize> AnyBits for [T; N] {}

/// `u32` words of one mask copy of one tile: one per tile row, bit = column.
pub const MASK_WORDS_PER_TILE: usize = TILE_SIZE as usize;

/// Which of the two copies of a double-buffered mask frame `frame` (frames completed) writes;
/// it reads the other one, written the frame before.
#[inline(always)]
pub fn mask_copy_written(frame: u32) -> usize {
    (frame % 2) as usize
}

/// The tile-major layout of a per-pixel bit mask: tile `t` (row-major over the tile grid) owns
/// the [`MASK_WORDS_PER_TILE`] words `t * 32 .. t * 32 + 32`, word `r` holding row `r` of the
/// tile, bit `c` its column `c`. A tile therefore writes only its own words, and an edge tile
/// pads its rows and columns outside the image (2 bits per pixel for two copies whose image
/// sides are multiples of 32).
///
/// ```
/// use tessera_sdk::shared::MaskLayout;
/// let layout = MaskLayout::new(3, 2); // 96 x 64 pixels
/// assert_eq!(layout.words(), 6 * 32);
/// assert_eq!(layout.position(33, 5), (32 + 5, 1)); // tile 1, row 5, column 1
/// assert_eq!(layout.tile_words(4), 128..160);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MaskLayout {
    /// Tiles per row.
    pub tiles_x: u32,
    /// Tiles per column.
    pub tiles_y: u32,
}

impl MaskLayout {
    /// The layout for a grid of `tiles_x` x `tiles_y` tiles.
    #[must_use]
    pub const fn new(tiles_x: u32, tiles_y: u32) -> Self {
        MaskLayout { tiles_x, tiles_y }
    }

    /// The layout of the frame's image.
    #[must_use]
    pub const fn of(info: &FrameInfo) -> Self {
        MaskLayout::new(info.tiles_x, info.tiles_y)
    }

    /// Words of one copy of the mask.
    #[must_use]
    pub const fn words(&self) -> usize {
        self.tiles_x as usize * self.tiles_y as usize * MASK_WORDS_PER_TILE
    }

    /// The words of tile `tile` in one copy.
    #[must_use]
    pub const fn tile_words(&self, tile: u32) -> Range<usize> {
        let start = tile as usize * MASK_WORDS_PER_TILE;
        start..start + MASK_WORDS_PER_TILE
    }

    /// Word index and bit of pixel (x, y) in one copy. Pixels outside the grid give words
    /// outside [`MaskLayout::words`].
    #[must_use]
    #[inline(always)]
    pub const fn position(&self, x: u32, y: u32) -> (usize, u32) {
        let tile = (y / TILE_SIZE) * self.tiles_x + x / TILE_SIZE;
        (
            tile as usize * MASK_WORDS_PER_TILE + (y % TILE_SIZE) as usize,
            x % TILE_SIZE,
        )
    }
}

/// The pixels of the tile a `process_tile` call processes, recorded before the stage runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct TileRegion {
    pub(crate) index: u32,
    pub(crate) x0: u32,
    pub(crate) y0: u32,
    pub(crate) width: u32,
    pub(crate) height: u32,
}

impl TileRegion {
    pub(crate) fn of(tile: &crate::abi::Tile) -> Self {
        TileRegion {
            index: tile.index,
            x0: tile.x0,
            y0: tile.y0,
            width: tile.width,
            height: tile.height,
        }
    }
}

/// Which stage call is running on this thread: what the views may reach.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Scope {
    /// Not inside a stage call made through the sdk.
    Outside,
    /// `begin_frame` or `end_frame`: one thread, no tile running.
    Frame,
    /// `process_tile` of this tile.
    Tile(TileRegion),
    /// `fill_aov`: every buffer readable, none written.
    Aov,
}

thread_local! {
    static SCOPE: Cell<Scope> = const { Cell::new(Scope::Outside) };
    /// Buffers viewed in the running call: (start address, mutable).
    static VIEWED: RefCell<Vec<(usize, bool)>> = const { RefCell::new(Vec::new()) };
}

/// Runs `f` as stage call `scope` on this thread, restoring the previous scope afterwards
/// (also when `f` panics). Used by the export macro's wrapper and by `testing`.
pub(crate) fn in_scope<R>(scope: Scope, f: impl FnOnce() -> R) -> R {
    struct Restore(Scope, usize);
    impl Drop for Restore {
        fn drop(&mut self) {
            SCOPE.with(|s| s.set(self.0));
            VIEWED.with(|v| v.borrow_mut().truncate(self.1));
        }
    }
    let previous = SCOPE.with(|s| s.replace(scope));
    let _restore = Restore(previous, VIEWED.with(|v| v.borrow().len()));
    f()
}

fn scope() -> Scope {
    SCOPE.with(Cell::get)
}

/// A registration of a view in [`VIEWED`], removed when the view drops.
struct Claim(usize);

impl Claim {
    /// Registers a view of the buffer at `addr`; refuses a mutable view beside any other view
    /// of it, and any view beside a mutable one.
    fn new(addr: usize, mutable: bool, name: &str) -> Result<Claim, PluginError> {
        VIEWED.with(|v| {
            let mut v = v.borrow_mut();
            if v.iter().any(|&(a, m)| a == addr && (m || mutable)) {
                return Err(PluginError::failed(format!(
                    "shared buffer `{name}` is already viewed in this call; drop the other view \
                     first"
                )));
            }
            v.push((addr, mutable));
            Ok(Claim(addr))
        })
    }
}

impl Drop for Claim {
    fn drop(&mut self) {
        VIEWED.with(|v| {
            let mut v = v.borrow_mut();
            if let Some(i) = v.iter().rposition(|&(a, _)| a == self.0) {
                v.swap_remove(i);
            }
        });
    }
}

/// The elements of one buffer: where they start and how many there are. Holds no reference,
/// so it aliases nothing; views turn parts of it into references.
#[derive(Clone, Copy)]
struct Span<T> {
    ptr: *mut T,
    len: usize,
}

impl<T: AnyBits> Span<T> {
    /// Elements `start .. start + len` as a slice.
    ///
    /// # Panics
    /// If the range is not inside the buffer.
    ///
    /// Every reference into a shared buffer made by this module comes from here. Callers (the
    /// views below, all private to this module) uphold: the range lies in what their view may
    /// reach (checked when the view was made: scope, calling tile, bounds); a `&mut` is made
    /// only from a mutable view through `&mut self` of that view, so it is the only reference
    /// to those elements on this thread; shared slices are made only of elements nobody writes
    /// while the view lives.
    /// The caller also chooses the lifetime `'a`: a view's own accessors tie it to their
    /// `&self` / `&mut self`, [`MaskCopy`] to the context of the call.
    fn slice<'a>(self, start: usize, len: usize) -> &'a mut [T] {
        assert!(
            start.checked_add(len).is_some_and(|end| end <= self.len),
            "elements {start}..{} outside a shared buffer of {}",
            start.saturating_add(len),
            self.len
        );
        if len == 0 {
            return &mut [];
        }
        // SAFETY: `ptr` points to `self.len` elements of host memory (checked when the handle
        // was made: length, 16-byte alignment >= align_of::<T>(), not null), valid and fixed
        // for the handle's epoch (checked against the context when the view was made), and
        // `T: AnyBits` makes every bit pattern in it a valid `T`. The range is in bounds
        // (asserted above). No other thread reaches these elements while the view lives: the
        // host processes each tile of a frame on exactly one thread, tiles own disjoint pixels
        // and mask words, `begin_frame` / `end_frame` run alone, and nothing writes during
        // `fill_aov` (host/src/chain/tiles.rs, services.rs); the view was made in the scope
        // that grants this range. No other reference on this thread overlaps it: views register
        // in `VIEWED` (one mutable view per buffer and call), and a mutable slice borrows its
        // view mutably.
        unsafe { std::slice::from_raw_parts_mut(self.ptr.add(start), len) }
    }
}

/// A shared buffer of `count` elements of `T`, as requested in `begin_frame`; `Copy`, so a
/// stage keeps it for the frame. Views of it borrow the [`FrameContext`] of the call they are
/// made in.
pub struct Buffer<T> {
    raw: SharedBuffer,
    count: usize,
    epoch: u32,
    _t: PhantomData<fn() -> T>,
}

impl<T> Clone for Buffer<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for Buffer<T> {}

impl<T> std::fmt::Debug for Buffer<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Buffer")
            .field("count", &self.count)
            .field("epoch", &self.epoch)
            .finish()
    }
}

impl<T: AnyBits> Buffer<T> {
    /// Gets or creates the named buffer of `count` elements of `T` (`size_of::<T>()` bytes
    /// each) through [`crate::abi::EngineServices::shared_buffer`]; allowed where that is
    /// (`begin_frame`, `end_frame`, `fill_aov`).
    pub fn request(ctx: &FrameContext, name: &str, count: usize) -> Result<Self, PluginError> {
        let size = std::mem::size_of::<T>();
        if size == 0 || std::mem::align_of::<T>() > 16 {
            return Err(PluginError::failed(format!(
                "shared buffer `{name}`: elements must be 1 to u32::MAX bytes aligned to at \
                 most 16"
            )));
        }
        let raw = ctx.engine.shared_buffer(name, size as u32, count as u64)?;
        let bytes = count.checked_mul(size);
        let fits = bytes.is_some_and(|b| raw.len >= b as u64);
        if !fits || (raw.ptr.is_null() && count > 0) || !(raw.ptr as usize).is_multiple_of(16) {
            return Err(PluginError::failed(format!(
                "shared buffer `{name}`: the host returned {} bytes at {:p} for {count} x {size}",
                raw.len, raw.ptr
            )));
        }
        Ok(Buffer {
            raw,
            count,
            epoch: ctx.info.epoch,
            _t: PhantomData,
        })
    }

    /// The buffer's element count.
    #[must_use]
    pub fn len(&self) -> usize {
        self.count
    }

    /// Whether it has no elements.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// The raw handle, for the unsafe accessors of [`SharedBuffer`].
    #[must_use]
    pub fn raw(&self) -> SharedBuffer {
        self.raw
    }

    fn span(&self) -> Span<T> {
        Span {
            ptr: self.raw.ptr as *mut T,
            len: self.count,
        }
    }

    fn check(&self, ctx: &FrameContext, allowed: &[Scope], what: &str) -> Result<(), PluginError> {
        if ctx.info.epoch != self.epoch {
            return Err(PluginError::failed(format!(
                "{what}: the buffer is of render epoch {}, this frame of epoch {}; request it \
                 again in begin_frame",
                self.epoch, ctx.info.epoch
            )));
        }
        let s = scope();
        let ok = allowed.iter().any(|a| match (a, s) {
            (Scope::Tile(_), Scope::Tile(_)) => true,
            _ => *a == s,
        });
        if !ok {
            return Err(PluginError::failed(format!(
                "{what} is not allowed here ({s:?}); see tessera_sdk::shared"
            )));
        }
        Ok(())
    }

    /// The whole buffer, read and write, in `begin_frame` / `end_frame` (one thread, no tile
    /// running).
    pub fn frame_mut<'c>(&self, ctx: &'c FrameContext) -> Result<Whole<'c, T>, PluginError> {
        self.check(ctx, &[Scope::Frame], "Buffer::frame_mut")?;
        Ok(Whole {
            span: self.span(),
            _claim: Claim::new(self.raw.ptr as usize, true, "frame_mut")?,
            _ctx: PhantomData,
        })
    }

    /// The whole buffer, read only, in `begin_frame`, `end_frame` or `fill_aov` (nobody writes
    /// it then).
    pub fn read<'c>(&self, ctx: &'c FrameContext) -> Result<WholeRef<'c, T>, PluginError> {
        self.check(ctx, &[Scope::Frame, Scope::Aov], "Buffer::read")?;
        Ok(WholeRef {
            span: self.span(),
            _claim: Claim::new(self.raw.ptr as usize, false, "read")?,
            _ctx: PhantomData,
        })
    }
}

/// A whole buffer, read and write ([`Buffer::frame_mut`]); dereferences to `[T]`.
pub struct Whole<'c, T: AnyBits> {
    span: Span<T>,
    _claim: Claim,
    _ctx: PhantomData<&'c FrameContext>,
}

impl<T: AnyBits> Deref for Whole<'_, T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        self.span.slice(0, self.span.len)
    }
}

impl<T: AnyBits> DerefMut for Whole<'_, T> {
    fn deref_mut(&mut self) -> &mut [T] {
        self.span.slice(0, self.span.len)
    }
}

/// A whole buffer, read only ([`Buffer::read`]); dereferences to `[T]`.
pub struct WholeRef<'c, T: AnyBits> {
    span: Span<T>,
    _claim: Claim,
    _ctx: PhantomData<&'c FrameContext>,
}

impl<T: AnyBits> Deref for WholeRef<'_, T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        self.span.slice(0, self.span.len)
    }
}

/// A shared buffer of one `T` per pixel, row-major over the image (element `y * width + x`).
pub struct PixelBuffer<T> {
    buffer: Buffer<T>,
    width: u32,
    height: u32,
}

impl<T> Clone for PixelBuffer<T> {
    fn clone(&self) -> Self {
        *self
    }
}
impl<T> Copy for PixelBuffer<T> {}

impl<T> std::fmt::Debug for PixelBuffer<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PixelBuffer")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("epoch", &self.buffer.epoch)
            .finish()
    }
}

impl<T: AnyBits> PixelBuffer<T> {
    /// Gets or creates the named buffer of `width * height` elements of `T` for the frame's
    /// image (see [`Buffer::request`]).
    pub fn request(ctx: &FrameContext, name: &str) -> Result<Self, PluginError> {
        let (width, height) = (ctx.info.width, ctx.info.height);
        let buffer = Buffer::request(ctx, name, width as usize * height as usize)?;
        Ok(PixelBuffer {
            buffer,
            width,
            height,
        })
    }

    /// The buffer as a whole (for [`Buffer::frame_mut`] and [`Buffer::read`]).
    #[must_use]
    pub fn buffer(&self) -> Buffer<T> {
        self.buffer
    }

    /// The calling tile's pixels, read and write, in `process_tile`. Coordinates are the
    /// tile's own: (0, 0) is its top-left pixel, `x < tile.width`, `y < tile.height`.
    pub fn tile_mut<'c>(&self, ctx: &'c FrameContext) -> Result<TilePixels<'c, T>, PluginError> {
        self.buffer
            .check(ctx, &[Scope::Tile(NO_TILE)], "PixelBuffer::tile_mut")?;
        let Scope::Tile(r) = scope() else {
            unreachable!("checked above")
        };
        if (ctx.info.width, ctx.info.height) != (self.width, self.height)
            || r.x0.checked_add(r.width).is_none_or(|x| x > self.width)
            || r.y0.checked_add(r.height).is_none_or(|y| y > self.height)
        {
            return Err(PluginError::failed(format!(
                "PixelBuffer::tile_mut: tile {} ({}x{} at {},{}) is not inside the buffer's {}x{} \
                 image",
                r.index, r.width, r.height, r.x0, r.y0, self.width, self.height
            )));
        }
        Ok(TilePixels {
            span: self.buffer.span(),
            stride: self.width as usize,
            region: r,
            _claim: Claim::new(self.buffer.raw.ptr as usize, true, "tile_mut")?,
            _ctx: PhantomData,
        })
    }
}

const NO_TILE: TileRegion = TileRegion {
    index: 0,
    x0: 0,
    y0: 0,
    width: 0,
    height: 0,
};

/// The calling tile's pixels of a [`PixelBuffer`] ([`PixelBuffer::tile_mut`]), in the tile's
/// coordinates; index it with `view[(x, y)]` or take whole rows.
pub struct TilePixels<'c, T: AnyBits> {
    span: Span<T>,
    stride: usize,
    region: TileRegion,
    _claim: Claim,
    _ctx: PhantomData<&'c FrameContext>,
}

impl<T: AnyBits> TilePixels<'_, T> {
    fn row_start(&self, y: u32) -> usize {
        assert!(y < self.region.height, "row {y} outside the tile");
        (self.region.y0 + y) as usize * self.stride + self.region.x0 as usize
    }

    /// Row `y` of the tile (`tile.width` elements).
    ///
    /// # Panics
    /// If `y >= tile.height`.
    #[must_use]
    pub fn row(&self, y: u32) -> &[T] {
        self.span
            .slice(self.row_start(y), self.region.width as usize)
    }

    /// Row `y` of the tile, writable.
    ///
    /// # Panics
    /// If `y >= tile.height`.
    pub fn row_mut(&mut self, y: u32) -> &mut [T] {
        self.span
            .slice(self.row_start(y), self.region.width as usize)
    }

    /// The tile's width and height in pixels.
    #[must_use]
    pub fn size(&self) -> (u32, u32) {
        (self.region.width, self.region.height)
    }
}

impl<T: AnyBits> Index<(u32, u32)> for TilePixels<'_, T> {
    type Output = T;
    /// Pixel (x, y) of the tile.
    ///
    /// # Panics
    /// If (x, y) lies outside the tile.
    fn index(&self, (x, y): (u32, u32)) -> &T {
        &self.row(y)[x as usize]
    }
}

impl<T: AnyBits> IndexMut<(u32, u32)> for TilePixels<'_, T> {
    fn index_mut(&mut self, (x, y): (u32, u32)) -> &mut T {
        &mut self.row_mut(y)[x as usize]
    }
}

/// A double-buffered per-pixel bit mask in the tile-major [`MaskLayout`]: two copies of
/// `u32` words, frame `f` writing copy [`mask_copy_written`]`(f)` and reading the other, so that
/// a tile may read its neighbours' bits of last frame while they write this frame's.
#[derive(Clone, Copy, Debug)]
pub struct TileMask {
    words: Buffer<u32>,
    layout: MaskLayout,
}

impl TileMask {
    /// Gets or creates the named mask (`2 * layout.words()` words of 4 bytes) for the frame's
    /// tile grid (see [`Buffer::request`]).
    pub fn request(ctx: &FrameContext, name: &str) -> Result<Self, PluginError> {
        let layout = MaskLayout::of(&ctx.info);
        Ok(TileMask {
            words: Buffer::request(ctx, name, 2 * layout.words())?,
            layout,
        })
    }

    /// The layout of one copy.
    #[must_use]
    pub fn layout(&self) -> MaskLayout {
        self.layout
    }

    fn copy<'c>(&self, copy: usize, ctx: &'c FrameContext) -> Result<MaskCopy<'c>, PluginError> {
        if MaskLayout::of(&ctx.info) != self.layout {
            return Err(PluginError::failed(
                "TileMask: the frame's tile grid differs from the mask's",
            ));
        }
        let words = self.layout.words();
        Ok(MaskCopy {
            // Nobody writes this copy while the context lives (the callers' scopes).
            words: &*self.words.span().slice(copy * words, words),
            layout: self.layout,
        })
    }

    /// The copy written last frame, read only (nobody writes it this frame); in any stage call.
    pub fn previous<'c>(&self, ctx: &'c FrameContext) -> Result<MaskCopy<'c>, PluginError> {
        self.words.check(
            ctx,
            &[Scope::Tile(NO_TILE), Scope::Frame, Scope::Aov],
            "TileMask::previous",
        )?;
        let copy = 1 - mask_copy_written(ctx.info.frame);
        self.copy(copy, ctx)
    }

    /// The copy written this frame, read only, once it is written: in `end_frame`, the next
    /// `begin_frame` (where it is "previous") or `fill_aov`.
    pub fn written<'c>(&self, ctx: &'c FrameContext) -> Result<MaskCopy<'c>, PluginError> {
        self.words
            .check(ctx, &[Scope::Frame, Scope::Aov], "TileMask::written")?;
        let copy = mask_copy_written(ctx.info.frame);
        self.copy(copy, ctx)
    }

    /// The calling tile's [`MASK_WORDS_PER_TILE`] words of the copy written this frame, read
    /// and write, in `process_tile`.
    pub fn tile_mut<'c>(&self, ctx: &'c FrameContext) -> Result<TileWords<'c>, PluginError> {
        self.words
            .check(ctx, &[Scope::Tile(NO_TILE)], "TileMask::tile_mut")?;
        let Scope::Tile(r) = scope() else {
            unreachable!("checked above")
        };
        if MaskLayout::of(&ctx.info) != self.layout
            || r.index >= self.layout.tiles_x * self.layout.tiles_y
        {
            return Err(PluginError::failed(format!(
                "TileMask::tile_mut: tile {} is not in the mask's {}x{} tiles",
                r.index, self.layout.tiles_x, self.layout.tiles_y
            )));
        }
        let start = mask_copy_written(ctx.info.frame) * self.layout.words()
            + self.layout.tile_words(r.index).start;
        Ok(TileWords {
            span: self.words.span(),
            start,
            _claim: Claim::new(self.words.raw.ptr as usize, true, "TileMask::tile_mut")?,
            _ctx: PhantomData,
        })
    }
}

/// One copy of a [`TileMask`], read only.
#[derive(Clone, Copy, Debug)]
pub struct MaskCopy<'c> {
    words: &'c [u32],
    layout: MaskLayout,
}

impl<'c> MaskCopy<'c> {
    /// Whether the bit of pixel (x, y) is set.
    ///
    /// # Panics
    /// If (x, y) lies outside the tile grid.
    #[must_use]
    #[inline(always)]
    pub fn is_set(&self, x: u32, y: u32) -> bool {
        let (word, bit) = self.layout.position(x, y);
        self.words[word] >> bit & 1 == 1
    }

    /// The words of tile `tile`, one per row.
    ///
    /// # Panics
    /// If the grid has no tile `tile`.
    #[must_use]
    pub fn tile(&self, tile: u32) -> &'c [u32] {
        &self.words[self.layout.tile_words(tile)]
    }

    /// Every word of the copy.
    #[must_use]
    pub fn words(&self) -> &'c [u32] {
        self.words
    }
}

/// The calling tile's words of a [`TileMask`] copy ([`TileMask::tile_mut`]); dereferences to
/// `[u32]` of [`MASK_WORDS_PER_TILE`] words, word `r` = tile row `r`.
pub struct TileWords<'c> {
    span: Span<u32>,
    start: usize,
    _claim: Claim,
    _ctx: PhantomData<&'c FrameContext>,
}

impl Deref for TileWords<'_> {
    type Target = [u32];
    fn deref(&self) -> &[u32] {
        self.span.slice(self.start, MASK_WORDS_PER_TILE)
    }
}

impl DerefMut for TileWords<'_> {
    fn deref_mut(&mut self) -> &mut [u32] {
        self.span.slice(self.start, MASK_WORDS_PER_TILE)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::prelude::{StageKind, Tile, TileStage};
    use crate::testing::{run_frame, FakeEngine, FrameBuilder, TestFramebuffer};

    #[test]
    fn mask_positions_are_tile_major() {
        let l = MaskLayout::new(3, 2);
        assert_eq!(l.position(0, 0), (0, 0));
        assert_eq!(l.position(31, 1), (1, 31));
        assert_eq!(l.position(32, 0), (32, 0));
        assert_eq!(l.position(5, 33), (3 * 32 + 1, 5));
        assert_eq!(l.words(), 192);
        assert_eq!(l.tile_words(5), 160..192);
        assert_eq!((mask_copy_written(0), mask_copy_written(7)), (0, 1));
    }

    #[test]
    fn every_pixel_has_one_bit_inside_its_own_tiles_words() {
        // 70 x 40 pixels: 3 x 2 tiles, the last column and row cut.
        let l = MaskLayout::new(3, 2);
        let mut seen = vec![0u32; l.words()];
        for y in 0..40 {
            for x in 0..70 {
                let (word, bit) = l.position(x, y);
                let tile = (y / 32) * 3 + x / 32;
                assert!(l.tile_words(tile).contains(&word), "({x}, {y})");
                assert_eq!(seen[word] >> bit & 1, 0, "({x}, {y}) shares a bit");
                seen[word] |= 1 << bit;
            }
        }
        assert_eq!(seen.iter().map(|w| w.count_ones()).sum::<u32>(), 70 * 40);
    }

    /// Writes `tile index + 1` into every pixel of its tile and sets the tile's mask bits of
    /// this frame's copy where last frame's copy has them clear.
    struct Paint {
        pixels: Option<PixelBuffer<u32>>,
        mask: Option<TileMask>,
    }

    impl TileStage for Paint {
        fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
            self.pixels = Some(PixelBuffer::request(ctx, "t.pixels")?);
            self.mask = Some(TileMask::request(ctx, "t.mask")?);
            Ok(())
        }
        fn process_tile(&self, ctx: &FrameContext, tile: &mut Tile) -> Result<(), PluginError> {
            let mut px = self.pixels.unwrap().tile_mut(ctx)?;
            assert_eq!(px.size(), (tile.width, tile.height));
            for y in 0..tile.height {
                px.row_mut(y).fill(tile.index + 1);
            }
            let prev = self.mask.unwrap().previous(ctx)?;
            let prev_rows = prev.tile(tile.index);
            let mut words = self.mask.unwrap().tile_mut(ctx)?;
            for (w, p) in words.iter_mut().zip(prev_rows) {
                *w = !p;
            }
            Ok(())
        }
    }

    #[test]
    fn tile_views_reach_exactly_their_tiles_pixels_and_words() {
        let mut engine = FakeEngine::new();
        let fb = TestFramebuffer::new(70, 40);
        let mut stage = Paint {
            pixels: None,
            mask: None,
        };
        for frame in 0..2 {
            let ctx = FrameBuilder::new(70, 40).frame(frame).context(&engine, &fb);
            run_frame(&mut stage, StageKind::RayGeneration, &ctx).unwrap();
        }
        let pixels = engine.shared_mut::<u32>("t.pixels", 70 * 40).to_vec();
        for y in 0..40 {
            for x in 0..70 {
                let tile = (y / 32) * 3 + x / 32;
                assert_eq!(pixels[(y * 70 + x) as usize], tile + 1, "({x}, {y})");
            }
        }
        // Frame 0 wrote copy 0 as !0 (copy 1 was zero); frame 1 wrote copy 1 as !copy 0 = 0.
        let mask = engine.shared_mut::<u32>("t.mask", 2 * 192).to_vec();
        assert!(mask[..192].iter().all(|&w| w == u32::MAX));
        assert!(mask[192..].iter().all(|&w| w == 0));
    }

    /// A stage that tries one access per `process_tile` and reports the error.
    struct Try(
        fn(&FrameContext, &Buffers) -> Result<(), PluginError>,
        Option<Buffers>,
    );
    #[derive(Clone, Copy)]
    struct Buffers {
        pixels: PixelBuffer<f32>,
        mask: TileMask,
    }

    impl TileStage for Try {
        fn begin_frame(&mut self, ctx: &FrameContext) -> Result<(), PluginError> {
            let b = Buffers {
                pixels: PixelBuffer::request(ctx, "t.f")?,
                mask: TileMask::request(ctx, "t.m")?,
            };
            // Allowed here: the whole buffer, and both mask copies read only.
            b.pixels.buffer().frame_mut(ctx)?[0] = 1.0;
            b.mask.previous(ctx)?;
            // Not allowed here: a tile view.
            assert!(b.pixels.tile_mut(ctx).is_err());
            assert!(b.mask.tile_mut(ctx).is_err());
            self.1.get_or_insert(b);
            Ok(())
        }
        fn process_tile(&self, ctx: &FrameContext, _tile: &mut Tile) -> Result<(), PluginError> {
            (self.0)(ctx, self.1.as_ref().unwrap())
        }
    }

    fn refused(f: fn(&FrameContext, &Buffers) -> Result<(), PluginError>) -> String {
        let engine = FakeEngine::new();
        let fb = TestFramebuffer::new(40, 40);
        let ctx = FrameBuilder::new(40, 40).context(&engine, &fb);
        let mut stage = Try(f, None);
        match run_frame(&mut stage, StageKind::RayGeneration, &ctx) {
            Ok(_) => String::new(),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn views_outside_their_call_or_twice_in_one_call_are_errors() {
        // The control: one view of each kind is fine.
        assert_eq!(
            refused(|ctx, b| {
                b.pixels.tile_mut(ctx)?[(0, 0)] = 2.0;
                b.mask.tile_mut(ctx)?[3] = 1;
                b.mask.previous(ctx).map(drop)
            }),
            ""
        );
        // Dropping a view releases it.
        assert_eq!(
            refused(|ctx, b| {
                drop(b.pixels.tile_mut(ctx)?);
                b.pixels.tile_mut(ctx).map(drop)
            }),
            ""
        );
        let twice = refused(|ctx, b| {
            let _a = b.pixels.tile_mut(ctx)?;
            b.pixels.tile_mut(ctx).map(drop)
        });
        assert!(twice.contains("already viewed"), "{twice}");
        let whole = refused(|ctx, b| b.pixels.buffer().frame_mut(ctx).map(drop));
        assert!(whole.contains("not allowed here"), "{whole}");
        let read = refused(|ctx, b| b.pixels.buffer().read(ctx).map(drop));
        assert!(read.contains("not allowed here"), "{read}");
        let written = refused(|ctx, b| b.mask.written(ctx).map(drop));
        assert!(written.contains("not allowed here"), "{written}");
    }

    #[test]
    fn a_direct_call_outside_the_sdk_and_a_stale_epoch_are_errors() {
        let engine = FakeEngine::new();
        let fb = TestFramebuffer::new(40, 40);
        let ctx = FrameBuilder::new(40, 40).context(&engine, &fb);
        let mut stage = Try(|ctx, b| b.pixels.tile_mut(ctx).map(drop), None);
        ctx.begin_frame(&mut stage).unwrap();
        // Called past the sdk's wrapper, the stage has no calling tile.
        let mut tile = ctx.tile(0);
        let e = stage.process_tile(&ctx, &mut tile).unwrap_err();
        assert!(e.to_string().contains("not allowed here"), "{e}");
        ctx.process_tile(&stage, &mut tile).unwrap();
        // A handle of epoch 0 in a frame of epoch 1.
        let next = FrameBuilder::new(40, 40).epoch(1).context(&engine, &fb);
        let e = next.process_tile(&stage, &mut tile).unwrap_err();
        assert!(e.to_string().contains("epoch"), "{e}");
    }
}
