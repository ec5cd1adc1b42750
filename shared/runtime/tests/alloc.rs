//! The counting allocator counts, and a thread probe sees only its own thread.

wtm_runtime::install_counting_allocator!();

use std::hint::black_box;

use wtm_runtime::alloc::{AllocationProbe, ProbeScope, counting_installed};

#[test]
fn counts_allocations_of_this_thread() {
    assert!(counting_installed());
    let probe = AllocationProbe::thread();
    assert_eq!(probe.scope(), ProbeScope::Thread);
    let v: Vec<u64> = black_box(Vec::with_capacity(100));
    drop(v);
    assert_eq!(probe.allocations(), 1);
    assert_eq!(probe.deallocations(), 1);
    assert_eq!(probe.bytes(), 800);
}

#[test]
fn no_allocation_is_zero() {
    let mut buf = [0u64; 64];
    let probe = AllocationProbe::thread();
    for (i, b) in buf.iter_mut().enumerate() {
        *b = black_box(i as u64 * 3);
    }
    assert_eq!(probe.allocations(), 0);
    black_box(buf);
}

#[test]
fn thread_probe_ignores_other_threads() {
    let barrier = std::sync::Barrier::new(2);
    std::thread::scope(|s| {
        s.spawn(|| {
            barrier.wait();
            for _ in 0..10 {
                black_box(Box::new(1u32));
            }
            barrier.wait();
        });
        // thread creation itself allocates on this thread, so probe after the spawn
        let probe = AllocationProbe::thread();
        let process = AllocationProbe::process();
        barrier.wait();
        barrier.wait();
        assert_eq!(probe.allocations(), 0, "other threads' allocations leaked into the thread probe");
        assert!(process.allocations() >= 10);
    });
}

#[test]
fn heartbeat_publishing_allocates_nothing() {
    let domain = wtm_ipc::DomainGuard::unique().expect("domain");
    let args = wtm_runtime::CommonArgs::parse(["--domain", domain.name()]).expect("args");
    let mut h = wtm_runtime::Harness::new(&args, "alloc-probe", 100).expect("harness");
    h.startup_complete();
    h.publish_heartbeat().expect("warm-up");
    let probe = AllocationProbe::thread();
    for _ in 0..100 {
        h.publish_heartbeat().expect("heartbeat");
    }
    // iceoryx2 0.10's publisher allocates once per sent sample (found here; the send path is
    // upstream code). After start-up the block pool serves it, so the heap sees nothing; the
    // harness excludes its own heartbeat sends from the reported figures.
    assert!(probe.allocations() <= 100, "{} allocations for 100 heartbeats", probe.allocations());
    assert_eq!(probe.heap_allocations(), 0, "a heartbeat send reached the heap after start-up");
    assert_eq!(probe.pool_allocations(), probe.allocations());
    let probe = AllocationProbe::thread();
    for _ in 0..100 {
        let _ = h.heartbeat();
    }
    assert_eq!(probe.allocations(), 0);
    assert_eq!(h.allocations_since_startup(), 0, "the harness's own sends leaked into the figure");
    assert_eq!(h.pool_allocations_since_startup(), 0, "the harness's own sends leaked into the figure");
}
