//! The harness loop: wakes on listener events and on the heartbeat interval, times cycles,
//! stops on request, and its heartbeat reports allocations after start-up.

wtm_runtime::install_counting_allocator!();

use wtm_runtime::{CommonArgs, Flow, Harness, RunExit, Wake};

#[test]
fn loop_wakes_on_events_and_heartbeats_without_allocating() {
    let domain = wtm_ipc::DomainGuard::unique().expect("domain");
    let args = CommonArgs::parse(["--domain", domain.name(), "--heartbeat-ms", "5"]).expect("args");
    let mut h = Harness::new(&args, "loop-test", 100).expect("harness");
    let event = wtm_ipc::open_event(h.node(), "wheretomap/test_wake").expect("event");
    let listener = wtm_ipc::create_listener(&event, "wheretomap/test_wake").expect("listener");
    let notifier = wtm_ipc::create_notifier(&event, "wheretomap/test_wake").expect("notifier");
    let (mut ticks, mut events) = (0u32, 0u32);
    h.startup_complete();
    let exit = h
        .run(&[&listener], |cycle, wake| {
            match wake {
                Wake::Heartbeat => {
                    ticks += 1;
                    let _ = notifier.notify();
                }
                Wake::Event(i) => {
                    assert_eq!(i, 0);
                    events += 1;
                    cycle.set_measurements(u64::from(events), 0);
                }
            }
            if events >= 20 { Flow::Stop } else { Flow::Continue }
        })
        .expect("run");
    assert_eq!(exit, RunExit::Stopped);
    assert!(ticks >= 20, "ticks {ticks}");
    assert_eq!(events, 20);
    let hb = h.heartbeat();
    assert_eq!(hb.cycle_count, u64::from(ticks + events));
    assert_eq!(hb.measurements_fused, 20);
    assert!(hb.worst_cycle_ns >= hb.last_cycle_ns);
    // one test in this binary: the process-wide count is this loop's
    let allocations = h.allocations_since_startup();
    eprintln!("allocations in 20 event + {ticks} heartbeat cycles: {allocations}");
    assert_eq!(allocations, 0);
}
