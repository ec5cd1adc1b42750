//! `append` does not allocate in steady state (a counting global allocator; its own binary,
//! with a single test, so no other thread allocates meanwhile).

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use common::{TempDir, measurement, prior};
use wtm_journal::{Journal, JournalOptions};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator, only counting.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn append_and_fuse_do_not_allocate() {
    let cells = 200 * 200;
    let tmp = TempDir::new("noalloc");
    let p = prior(cells);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, JournalOptions::default()).expect("open");
    let mut live = rec.cells;
    // Largest allowed measurement and small ones, prepared beforehand.
    let ms: Vec<_> =
        (1..=20).map(|s| measurement(3, s, cells, if s.is_multiple_of(4) { 16384 } else { 500 })).collect();
    let big = ms.iter().map(|m| m.readings.len()).max().unwrap_or(0);
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for m in &ms {
        j.append_and_fuse(&m.as_journal(), &mut live).expect("append");
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert_eq!(after - before, 0, "append allocated ({big} readings max)");
    // Journaling a rejected measurement (map-fusion does it in its loop) allocates nothing,
    // and neither does the digest of a measurement.
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for k in 0..10 {
        let r = wtm_journal::JournalRejection { seq: 21 + k, reason: 3, camera_id: 0, pose: [0.0; 4] };
        j.append_rejection(&r).expect("rejection");
    }
    let digest = wtm_journal::measurement_crc(&ms[3].as_journal());
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed) - before, 0, "append_rejection allocated");
    // Nor does a group of records with one commit.
    let group: Vec<_> = (31..=34).map(|s| measurement(5, s, cells, 400)).collect();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    for m in &group {
        j.append_deferred(&m.as_journal()).expect("append");
    }
    j.commit().expect("commit");
    assert_eq!(ALLOCATIONS.load(Ordering::Relaxed) - before, 0, "a group commit allocated");
    assert_eq!(j.rejected(), 10);
    assert_ne!(digest, 0);
}
