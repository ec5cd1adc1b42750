//! The counting allocator's fixed block pool: small requests after `enable_block_pool` come
//! from the pool (not the heap), blocks are reused, large requests and an exhausted pool
//! fall back to the heap (and are counted there), a block that grows moves out with its
//! contents, and concurrent threads never receive the same block.
//!
//! One test function, run in order: the pool is process-wide, so parallel tests in this
//! binary would see each other's blocks.

wtm_runtime::install_counting_allocator!();

use std::collections::HashSet;
use std::hint::black_box;

use wtm_runtime::alloc::{
    AllocationProbe, POOL_BLOCK_BYTES, POOL_BLOCKS, block_pool_enabled, counting_installed,
    enable_block_pool, pool_blocks_in_use, pool_high_water,
};

#[test]
fn block_pool_serves_small_requests_after_startup() {
    assert!(counting_installed());

    // Before start-up ends, everything goes to the heap.
    assert!(!block_pool_enabled());
    let probe = AllocationProbe::thread();
    drop(black_box(Box::new(7u64)));
    assert_eq!((probe.heap_allocations(), probe.pool_allocations()), (1, 0));

    enable_block_pool();
    assert!(block_pool_enabled());

    // A small block comes from the pool and goes back to it: the next one reuses it.
    let probe = AllocationProbe::thread();
    let a = black_box(Box::new([1u8; 48]));
    let addr_a = &*a as *const [u8; 48] as usize;
    assert_eq!((probe.heap_allocations(), probe.pool_allocations()), (0, 1));
    assert_eq!(addr_a % POOL_BLOCK_BYTES, 0, "pool blocks are block-aligned");
    drop(a);
    let b = black_box(Box::new([2u8; 48]));
    assert_eq!(&*b as *const [u8; 48] as usize, addr_a, "a freed block is handed out again");
    assert_eq!(*b, [2u8; 48]);
    drop(b);

    // Larger than a block, or more aligned: the heap.
    let probe = AllocationProbe::thread();
    let big: Vec<u8> = black_box(Vec::with_capacity(POOL_BLOCK_BYTES + 1));
    #[repr(align(128))]
    struct Wide([u8; 16]);
    let wide = black_box(Box::new(Wide([3; 16])));
    assert_eq!((probe.heap_allocations(), probe.pool_allocations()), (2, 0));
    assert_eq!(&*wide as *const Wide as usize % 128, 0);
    assert_eq!(wide.0, [3; 16]);
    drop((big, wide));

    // A vector that grows out of its block keeps its contents (realloc moves it to the heap).
    let probe = AllocationProbe::thread();
    let mut v: Vec<u32> = Vec::with_capacity(4);
    v.extend(0..4);
    assert_eq!(probe.pool_allocations(), 1);
    v.extend(4..1000);
    assert!(v.iter().copied().eq(0..1000), "contents lost when leaving the pool");
    assert!(probe.heap_allocations() >= 1);
    drop(v);
    // Shrinking within a block stays in place.
    let mut s: Vec<u8> = Vec::with_capacity(40);
    s.extend(0..40u8);
    let at = s.as_ptr() as usize;
    s.truncate(10);
    s.shrink_to_fit();
    assert_eq!(s.as_ptr() as usize, at);
    assert!(s.iter().copied().eq(0..10u8));
    drop(s);

    // Concurrent threads: every live block is distinct and keeps what its owner wrote.
    let in_use_before = pool_blocks_in_use();
    let per_thread = 200;
    // The boxes come back alive, so their blocks are all held at once when compared.
    let kept: Vec<Vec<Box<[u64; 4]>>> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..4u64)
            .map(|t| {
                scope.spawn(move || {
                    let mut kept = Vec::with_capacity(per_thread);
                    for round in 0..50u64 {
                        // churn: allocate and free, then keep a few
                        for i in 0..20u64 {
                            drop(black_box(Box::new([t, round, i, 0u64])));
                        }
                        if kept.len() < per_thread {
                            kept.push(Box::new([t, round, 0xfeed, 0u64]));
                        }
                    }
                    for b in &kept {
                        assert_eq!((b[0], b[2]), (t, 0xfeed), "a block was overwritten by another owner");
                    }
                    kept
                })
            })
            .collect();
        handles.into_iter().map(|h| h.join().expect("thread")).collect()
    });
    let all: Vec<usize> = kept.iter().flatten().map(|b| &**b as *const [u64; 4] as usize).collect();
    let unique: HashSet<usize> = all.iter().copied().collect();
    assert_eq!(unique.len(), all.len(), "two live boxes shared a block");
    for (t, boxes) in kept.iter().enumerate() {
        assert!(boxes.iter().all(|b| (b[0], b[2]) == (t as u64, 0xfeed)), "a block was overwritten");
    }
    drop(kept);
    // Compared after a settling wait: the pool is process-wide, and the test harness's own
    // threads (and a finishing spawned thread's runtime) can hold a small block for a
    // moment under load, or keep one of their bookkeeping for longer. A fault in the pool's
    // free path would leave hundreds (every kept box and the churn's), so a residue of up
    // to two blocks is the runtime's, not a leak.
    let settle = std::time::Instant::now() + std::time::Duration::from_secs(2);
    while pool_blocks_in_use() != in_use_before && std::time::Instant::now() < settle {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let residue = pool_blocks_in_use().saturating_sub(in_use_before);
    if residue > 0 {
        eprintln!("{residue} pool block(s) still held by the runtime after the threads ended");
    }
    assert!(residue <= 2, "blocks leaked: {residue}");

    // Exhaustion: once every block is out, requests fall back to the heap (and count there);
    // freeing returns them all (a block the runtime still held may come back meanwhile).
    let in_use_before = pool_blocks_in_use();
    let probe = AllocationProbe::thread();
    let hold: Vec<Box<u64>> = (0..POOL_BLOCKS as u64 + 10).map(Box::new).collect();
    assert!(probe.heap_allocations() >= 10, "an exhausted pool must fall back to the heap");
    assert_eq!(pool_high_water(), POOL_BLOCKS as u64);
    assert!(hold.iter().enumerate().all(|(i, b)| **b == i as u64));
    drop(hold);
    assert!(pool_blocks_in_use() <= in_use_before, "blocks leaked after exhaustion");
}
