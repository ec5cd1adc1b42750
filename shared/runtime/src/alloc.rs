//! A counting global allocator and scoped allocation probes.
//!
//! Every binary of the process set installs [`CountingAllocator`] as its global allocator
//! (see [`install_counting_allocator!`](crate::install_counting_allocator)); the harness
//! then reports the allocations made after start-up in every heartbeat, and tests prove
//! that a hot loop allocates nothing with an [`AllocationProbe`].
//!
//! Counting is done with relaxed atomics (per process) and, at the same time, in
//! thread-local cells (per thread). A test binary runs its tests on several threads, so a
//! test should use [`AllocationProbe::thread`], which only sees its own thread's
//! allocations; [`AllocationProbe::process`] sees every thread.

use core::alloc::{GlobalAlloc, Layout};
use core::cell::Cell;
use core::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::alloc::System;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static DEALLOCATIONS: AtomicU64 = AtomicU64::new(0);
static ALLOCATED_BYTES: AtomicU64 = AtomicU64::new(0);
static INSTALLED: AtomicBool = AtomicBool::new(false);

thread_local! {
    // `const` initialisers and no destructors: accessing them never allocates, so they are
    // safe to touch from inside the allocator.
    static THREAD_ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static THREAD_DEALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static THREAD_BYTES: Cell<u64> = const { Cell::new(0) };
}

/// A global allocator that forwards to [`System`] and counts allocations (including
/// reallocations), deallocations and requested bytes, per process and per thread.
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

// SAFETY: every call is forwarded unchanged to `System`; the bookkeeping touches only atomics
// and const-initialised thread-locals without destructors, which never allocate.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count_alloc(layout.size());
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count_alloc(layout.size());
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        count_dealloc();
        // SAFETY: `ptr` was allocated by `System` with `layout` (all our allocations are).
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count_alloc(new_size);
        // SAFETY: forwarded unchanged.
        unsafe { System.realloc(ptr, layout, new_size) }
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

/// Heap allocations (and reallocations) of the whole process since it started.
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::Relaxed)
}

/// Heap deallocations of the whole process since it started.
pub fn deallocations() -> u64 {
    DEALLOCATIONS.load(Ordering::Relaxed)
}

/// Bytes requested from the heap (allocations plus new sizes of reallocations) by the whole
/// process since it started.
pub fn allocated_bytes() -> u64 {
    ALLOCATED_BYTES.load(Ordering::Relaxed)
}

/// Heap allocations made by the calling thread.
pub fn thread_allocations() -> u64 {
    THREAD_ALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

/// Heap deallocations made by the calling thread.
pub fn thread_deallocations() -> u64 {
    THREAD_DEALLOCATIONS.try_with(Cell::get).unwrap_or(0)
}

/// Bytes requested by the calling thread.
pub fn thread_allocated_bytes() -> u64 {
    THREAD_BYTES.try_with(Cell::get).unwrap_or(0)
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
}

impl AllocationProbe {
    /// A probe of the whole process (all threads).
    pub fn process() -> Self {
        Self {
            scope: ProbeScope::Process,
            allocations: allocations(),
            deallocations: deallocations(),
            bytes: allocated_bytes(),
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
