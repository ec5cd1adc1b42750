//! The harness loop: wakes on listener events and on the heartbeat interval, times cycles,
//! stops on request, and its heartbeat reports allocations after start-up.

wtm_runtime::install_counting_allocator!();

use std::sync::Mutex;

use wtm_runtime::{CommonArgs, Flow, Harness, RunExit, Wake};

/// The allocation count is process-wide: the tests of this binary run one at a time.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

#[test]
fn loop_wakes_on_events_and_heartbeats_without_allocating() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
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
                Wake::Pending => unreachable!("no cycle asked to go on"),
                Wake::Event(i) => {
                    assert_eq!(i, 0);
                    events += 1;
                    cycle.set_measurements(wtm_runtime::MeasurementFigures {
                        fused: u64::from(events),
                        ..Default::default()
                    });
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
    // the tests run one at a time: the process-wide count is this loop's
    let allocations = h.allocations_since_startup();
    eprintln!("allocations in 20 event + {ticks} heartbeat cycles: {allocations}");
    assert_eq!(allocations, 0);
}

/// A loop with a long queue does a bounded share per cycle and returns `Flow::Pending`: the
/// harness runs it again at once and publishes the heartbeat in between whenever it is due.
/// Every other unit of work here takes longer than the heartbeat period, so a heartbeat is
/// due after each of those whatever the machine's load: the counts are certain, no timing is
/// asserted.
#[test]
fn pending_work_goes_on_at_once_and_heartbeats_in_between() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let domain = wtm_ipc::DomainGuard::unique().expect("domain");
    let args = CommonArgs::parse(["--domain", domain.name(), "--heartbeat-ms", "5"]).expect("args");
    let mut h = Harness::new(&args, "pending-test", 101).expect("harness");
    let event = wtm_ipc::open_event(h.node(), "wheretomap/test_pending").expect("event");
    let listener = wtm_ipc::create_listener(&event, "wheretomap/test_pending").expect("listener");
    const UNITS: u32 = 12;
    let (mut left, mut pending_wakes, mut beats_during_work) = (UNITS, 0u32, 0u32);
    h.startup_complete();
    let exit = h
        .run(&[&listener], |_, wake| {
            match wake {
                Wake::Pending => pending_wakes += 1,
                Wake::Heartbeat if left < UNITS => beats_during_work += 1,
                _ => {}
            }
            if left == 0 {
                return Flow::Stop;
            }
            left -= 1;
            if left % 2 == 0 {
                std::thread::sleep(std::time::Duration::from_millis(6)); // a long unit, > the period
            }
            Flow::Pending
        })
        .expect("run");
    assert_eq!(exit, RunExit::Stopped);
    // Every long unit is followed by a due heartbeat (whose wake-up does the next unit); the
    // others go on as Pending wake-ups.
    assert!(beats_during_work >= UNITS / 2, "{beats_during_work} heartbeats during {UNITS} units");
    assert!(pending_wakes >= 1, "no Pending wake-up");
    assert_eq!(beats_during_work + pending_wakes + 1, UNITS + 1, "each unit in its own cycle, none lost");
}
