//! A counting global allocator with a fixed block pool, and scoped allocation probes.
//!
//! Every binary of the process set installs [`CountingAllocator`] as its global allocator
//! (see [`install_counting_allocator!`](crate::install_counting_allocator)); the harness
//! then reports the heap allocations made after start-up in every heartbeat, and tests
//! prove that a hot loop allocates nothing with an [`AllocationProbe`].
//!
//! **The block pool.** iceoryx2 0.10 allocates one 48-byte control block (an `Rc`) inside
//! every sample loan, and no publisher setting or service variant avoids it (see
//! `tests/system/process_alloc.rs`). Flight software does not call the system
//! heap after initialisation, so once start-up is over ([`enable_block_pool`], called by
//! `Harness::startup_complete`) every request of at most [`POOL_BLOCK_BYTES`] bytes is served
//! from a pool of [`POOL_BLOCKS`] fixed blocks reserved in the binary's static memory:
//! O(1), lock-free, no fragmentation, and bounded (one block per sample on loan). Only if the
//! pool is exhausted, or for a larger request, does the allocator fall back to the heap, and
//! that is counted as a heap allocation like any other. The pool's use is counted apart
//! ([`pool_allocations`], [`pool_blocks_in_use`], [`pool_high_water`]), so nothing is hidden.
//!
//! Counting is done with relaxed atomics (per process) and, at the same time, in
//! thread-local cells (per thread). A test binary runs its tests on several threads, so a
//! test should use [`AllocationProbe::thread`], which only sees its own thread's
//! allocations; [`AllocationProbe::process`] sees every thread.

use core::alloc::{GlobalAlloc, Layout};
use core::cell::{Cell, UnsafeCell};
use core::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::alloc::System;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static DEALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static ALLOCATED_BYTES: AtomicU64 = AtomicU64::new(0);
static POOL_ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);

thread_local! {
    // `const` initialisers and no destructors: accessing them never allocates, so they are
    // safe to touch from inside the allocator.
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static THREAD_DEALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static THREAD_BYTES: Cell<u64> = const { Cell::new(0) };
    static THREAD_POOL_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

/// Bytes per pool block (and their alignment): requests up to this size and alignment are
/// served from the pool once it is enabled.
pub const POOL_BLOCK_BYTES: usize = 64;
/// Blocks in the pool (64 KiB of static memory). A process holds one block per sample on
/// loan (a few) plus whatever small objects connection set-up keeps; the high-water mark is
/// reported by [`pool_high_water`].
pub const POOL_BLOCKS: usize = 1024;

#[repr(C, align(64))]
struct PoolMemory(UnsafeCell<[[u8; POOL_BLOCK_BYTES]; POOL_BLOCKS]>);

// SAFETY: blocks are handed out to one owner at a time by the lock-free free list below;
// the pool itself never reads or writes block contents.
unsafe impl Sync for PoolMemory {}

static POOL_MEMORY: PoolMemory = PoolMemory(UnsafeCell::new([[0; POOL_BLOCK_BYTES]; POOL_BLOCKS]));
static POOL_ENABLED: AtomicBool = AtomicBool::new(false);
/// Blocks never handed out yet are taken in order (no start-up pass to build a list).
static POOL_FRESH: AtomicU32 = AtomicU32::new(0);
/// Free list head: low 32 bits `index + 1` (0 = empty), high 32 bits a tag that changes on
/// every update, so a pop that raced with a pop and a push of the same block fails its
/// compare-and-swap instead of installing a stale successor (the ABA problem).
static POOL_FREE: AtomicU64 = AtomicU64::new(0);
/// Per block: the free list successor (`index + 1`, 0 = none).
static POOL_NEXT: [AtomicU32; POOL_BLOCKS] = [const { AtomicU32::new(0) }; POOL_BLOCKS];
static POOL_IN_USE: AtomicU64 = AtomicU64::new(0);
static POOL_HIGH_WATER: AtomicU64 = AtomicU64::new(0);

fn pool_base() -> *mut u8 {
    POOL_MEMORY.0.get().cast()
}

/// The block index of `ptr` if it points into the pool.
fn pool_index(ptr: *mut u8) -> Option<usize> {
    let offset = (ptr as usize).wrapping_sub(pool_base() as usize);
    (offset < POOL_BLOCK_BYTES * POOL_BLOCKS).then_some(offset / POOL_BLOCK_BYTES)
}

fn fits_pool(layout: Layout) -> bool {
    layout.size() <= POOL_BLOCK_BYTES && layout.align() <= POOL_BLOCK_BYTES
}

/// Takes a block (a free one, else a fresh one), if any is left.
fn pool_take() -> Option<usize> {
    let mut head = POOL_FREE.load(Ordering::Acquire);
    while head as u32 != 0 {
        let index = (head as u32 - 1) as usize;
        let next = POOL_NEXT[index].load(Ordering::Relaxed);
        let new = ((head >> 32).wrapping_add(1) << 32) | next as u64;
        match POOL_FREE.compare_exchange_weak(head, new, Ordering::AcqRel, Ordering::Acquire) {
            Ok(_) => return Some(index),
            Err(now) => head = now,
        }
    }
    POOL_FRESH
        .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |n| ((n as usize) < POOL_BLOCKS).then_some(n + 1))
        .ok()
        .map(|n| n as usize)
}

/// Returns block `index` to the free list.
fn pool_give(index: usize) {
    let mut head = POOL_FREE.load(Ordering::Relaxed);
    loop {
        POOL_NEXT[index].store(head as u32, Ordering::Relaxed);
        let new = ((head >> 32).wrapping_add(1) << 32) | (index as u64 + 1);
        match POOL_FREE.compare_exchange_weak(head, new, Ordering::Release, Ordering::Relaxed) {
            Ok(_) => return,
            Err(now) => head = now,
        }
    }
}

/// Serves `layout` from the pool if it is enabled, fits and a block is left.
fn pool_alloc(layout: Layout) -> Option<*mut u8> {
    if !POOL_ENABLED.load(Ordering::Relaxed) || !fits_pool(layout) {
        return None;
    }
    let index = pool_take()?;
    POOL_ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    let _ = THREAD_POOL_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
    let in_use = POOL_IN_USE.fetch_add(1, Ordering::Relaxed) + 1;
    POOL_HIGH_WATER.fetch_max(in_use, Ordering::Relaxed);
    // SAFETY: `index < POOL_BLOCKS`, so the offset stays inside the pool's static array.
    Some(unsafe { pool_base().add(index * POOL_BLOCK_BYTES) })
}

/// From now on, small requests are served from the fixed block pool (see the module docs).
/// Called by `Harness::startup_complete`; idempotent.
pub fn enable_block_pool() {
    POOL_ENABLED.store(true, Ordering::Relaxed);
}

/// Whether [`enable_block_pool`] was called in this process.
pub fn block_pool_enabled() -> bool {
    POOL_ENABLED.load(Ordering::Relaxed)
}

/// A global allocator that counts allocations (including reallocations), deallocations and
/// requested bytes, per process and per thread, and serves them from [`System`] or, once
/// [`enable_block_pool`] was called, small ones from the fixed block pool.
#[derive(Debug, Default)]
pub struct CountingAllocator;

impl CountingAllocator {
    /// The allocator (a unit value; all counters are statics).
    pub const fn new() -> Self {
        Self
    }
}

#[inline]
fn count_alloc(size: usize) {
    INSTALLED.store(true, Ordering::Relaxed);
    ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    ALLOCATED_BYTES.fetch_add(size as u64, Ordering::Relaxed);
    // `try_with` fails (and we skip the per-thread count) while a thread is being torn down.
    let _ = THREAD_ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
    let _ = THREAD_BYTES.try_with(|c| c.set(c.get() + size as u64));
}

#[inline]
fn count_dealloc() {
    DEALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    let _ = THREAD_DEALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: pool blocks are 64-byte aligned, 64 bytes long, and handed to one owner at a time
// (only requests that fit are served from it); everything else is forwarded unchanged to
// `System`, and a pointer is returned to where it came from (its address tells). The
// bookkeeping touches only atomics and const-initialised thread-locals without destructors,
// which never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_alloc(layout.size());
        if let Some(p) = pool_alloc(layout) {
            return p;
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_alloc(layout.size());
        if let Some(p) = pool_alloc(layout) {
            // SAFETY: a whole block of the pool, owned by the caller from now on.
            unsafe { p.write_bytes(0, layout.size()) };
            return p;
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        count_dealloc();
        if let Some(index) = pool_index(ptr) {
            POOL_IN_USE.fetch_sub(1, Ordering::Relaxed);
            pool_give(index);
            return;
        }
        // SAFETY: `ptr` is not a pool block, so `System` allocated it with `layout`.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if pool_index(ptr).is_none() {
            count_alloc(new_size);
            // SAFETY: a `System` block, forwarded unchanged.
            return unsafe { System.realloc(ptr, layout, new_size) };
        }
        if new_size <= POOL_BLOCK_BYTES {
            // Still fits its block: nothing moves (counted as the caller asked for bytes).
            count_alloc(new_size);
            return ptr;
        }
        // SAFETY: the caller guarantees `new_size` with `layout.align()` is a valid layout.
        let new_layout = unsafe { Layout::from_size_align_unchecked(new_size, layout.align()) };
        // SAFETY: a valid non-zero-size layout (it is larger than a block).
        let new = unsafe { self.alloc(new_layout) };
        if !new.is_null() {
            // SAFETY: both blocks hold at least `layout.size()` bytes and do not overlap.
            unsafe { core::ptr::copy_nonoverlapping(ptr, new, layout.size()) };
            // SAFETY: `ptr` is the caller's live pool block with `layout`.
            unsafe { self.dealloc(ptr, layout) };
        }
        new
    }
}

/// Installs [`CountingAllocator`] as the global allocator of the binary. Put it once at the
/// top level of every `main.rs` of the process set (and of test binaries that use
/// [`AllocationProbe`]):
///
/// ```ignore
/// wtm_runtime::install_counting_allocator!();
/// ```
#[macro_export]
macro_rules! install_counting_allocator {
    () => {
        #[global_allocator]
        static WTM_COUNTING_ALLOCATOR: $crate::alloc::CountingAllocator =
            $crate::alloc::CountingAllocator::new();
    };
}

/// Allocations (and reallocations) of the whole process since it started, whether the heap
/// or the block pool served them.
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

/// Deallocations (heap or pool) of the whole process since it started.
pub fn deallocations() -> u64 {
    DEALLOCATIONS.load(Ordering::Relaxed)
}

/// Bytes requested from the allocator (allocations plus new sizes of reallocations) by the whole
/// process since it started.
pub fn allocated_bytes() -> u64 {
    ALLOCATED_BYTES.load(Ordering::Relaxed)
}

/// Allocations (heap or pool) made by the calling thread.
pub fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

/// Deallocations (heap or pool) made by the calling thread.
pub fn thread_deallocations() -> u64 {
    THREAD_DEALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

/// Bytes requested by the calling thread.
pub fn thread_allocated_bytes() -> u64 {
    THREAD_BYTES.try_with(Cell::get).unwrap_or(0)
}

/// Allocations served from the block pool by the whole process since it started (also
/// counted in [`allocations`]).
pub fn pool_allocations() -> u64 {
    POOL_ALLOCATIONS.load(Ordering::Relaxed)
}

/// Pool blocks handed out and not yet freed.
pub fn pool_blocks_in_use() -> u64 {
    POOL_IN_USE.load(Ordering::Relaxed)
}

/// The most pool blocks ever in use at once.
pub fn pool_high_water() -> u64 {
    POOL_HIGH_WATER.load(Ordering::Relaxed)
}

/// Allocations served by the system heap (every allocation not served by the pool).
pub fn heap_allocations() -> u64 {
    allocations().saturating_sub(pool_allocations())
}

/// Pool allocations made by the calling thread.
pub fn thread_pool_allocations() -> u64 {
    THREAD_POOL_ALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

/// True once [`CountingAllocator`] has served an allocation, i.e. it is the global allocator
/// of this binary. Without it every count stays 0, so a probe would prove nothing; tests
/// should `assert!(counting_installed())` (any Rust program allocates before `main`'s body
/// runs its first test).
pub fn counting_installed() -> bool {
    INSTALLED.load(Ordering::Relaxed)
}

/// Which counters an [`AllocationProbe`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProbeScope {
    /// Every thread of the process.
    Process,
    /// Only the thread that created the probe (read it on that thread).
    Thread,
}

/// A scoped allocation counter: remembers the counters when created and reports the
/// difference.
///
/// ```ignore
/// let probe = AllocationProbe::thread();
/// work();
/// assert_eq!(probe.allocations(), 0);
/// ```
#[derive(Debug, Clone, Copy)]
pub struct AllocationProbe {
    scope: ProbeScope,
    allocations: u64,
    deallocations: u64,
    bytes: u64,
    pool: u64,
}

impl AllocationProbe {
    /// A probe of the whole process (all threads).
    pub fn process() -> Self {
        Self {
            scope: ProbeScope::Process,
            allocations: allocations(),
            deallocations: deallocations(),
            bytes: allocated_bytes(),
            pool: pool_allocations(),
        }
    }

    /// A probe of the calling thread only; use it in tests, which share a process with other
    /// tests running on other threads. Read it on the same thread.
    pub fn thread() -> Self {
        Self {
            scope: ProbeScope::Thread,
            allocations: thread_allocations(),
            deallocations: thread_deallocations(),
            bytes: thread_allocated_bytes(),
            pool: thread_pool_allocations(),
        }
    }

    /// The probe's scope.
    pub fn scope(&self) -> ProbeScope {
        self.scope
    }

    /// Allocations since the probe was created.
    pub fn allocations(&self) -> u64 {
        let now = match self.scope {
            ProbeScope::Process => allocations(),
            ProbeScope::Thread => thread_allocations(),
        };
        now.wrapping_sub(self.allocations)
    }

    /// Allocations since the probe was created that the block pool served (a part of
    /// [`allocations`](Self::allocations)).
    pub fn pool_allocations(&self) -> u64 {
        let now = match self.scope {
            ProbeScope::Process => pool_allocations(),
            ProbeScope::Thread => thread_pool_allocations(),
        };
        now.wrapping_sub(self.pool)
    }

    /// Allocations since the probe was created that the system heap served.
    pub fn heap_allocations(&self) -> u64 {
        self.allocations().saturating_sub(self.pool_allocations())
    }

    /// Deallocations since the probe was created.
    pub fn deallocations(&self) -> u64 {
        let now = match self.scope {
            ProbeScope::Process => deallocations(),
            ProbeScope::Thread => thread_deallocations(),
        };
        now.wrapping_sub(self.deallocations)
    }

    /// Bytes requested since the probe was created.
    pub fn bytes(&self) -> u64 {
        let now = match self.scope {
            ProbeScope::Process => allocated_bytes(),
            ProbeScope::Thread => thread_allocated_bytes(),
        };
        now.wrapping_sub(self.bytes)
    }
}
