//! Recovery after a `kill -9` of map-fusion in the middle of a measurement stream: fusion
//! resumes as soon as the restarted map-fusion has replayed its journal (not when the stream
//! has been sent), the injector resends only what was unanswered, once, and `status` never
//! reports fewer fused measurements than there were (it says "replaying" while map-fusion
//! rebuilds). The stall is measured and printed; the test asserts counts and orderings, and
//! bounds the stall only generously.

use std::time::{Duration, Instant};
use wtm_supervisor::SupervisedState;

use wtm_ipc::MAX_UNANSWERED;
use wtm_system_tests::stream::*;

const COUNT: u64 = 200;
const RATE_HZ: u64 = 20;

#[test]
fn fusion_resumes_right_after_a_map_fusion_restart() {
    let set = Set::start("recover", |_| {});
    let first = set.status().and_then(|s| s.measurements.map(|m| m.next_seq)).expect("next seq");
    let beliefs = BeliefWatch::start(set.domain());
    let started = Instant::now();
    let mut injector = inject_command(
        set.domain(),
        &["--scenario", &scenario(), "--count", &COUNT.to_string(), "--rate", &RATE_HZ.to_string()],
    )
    .args(["--inject-seed", "3"])
    .spawn()
    .expect("inject");

    // Kill map-fusion once 40 measurements are fused (2 s into the 10 s stream).
    let kill_after = first + 40;
    while beliefs.first_with(kill_after).is_none() {
        assert!(started.elapsed() < Duration::from_secs(60), "the stream did not start");
        std::thread::sleep(Duration::from_millis(10));
    }
    let pid = set.pid("map-fusion").expect("map-fusion's pid");
    let decided_at_kill = beliefs.records().last().map_or(0, |r| r.2);
    // SAFETY: kill(2) of a process of our set.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
    let killed = Instant::now();

    // Until map-fusion runs again: every status either says "replaying" (or has no figures
    // from it yet) or reports at least what was fused before the kill.
    let (mut replaying_seen, mut statuses) = (0, 0);
    let mut resumed_while_streaming = false;
    loop {
        if let Some(s) = set.status() {
            statuses += 1;
            if let Some(m) = s.measurements {
                if m.replaying {
                    replaying_seen += 1;
                    assert_eq!(s.measurements_fused, None, "a replaying map-fusion's count is not shown");
                } else {
                    assert!(
                        m.fused + m.rejected >= decided_at_kill,
                        "status went back: {m:?} after {decided_at_kill}"
                    );
                }
            }
            let back = s.processes.iter().any(|p| p.name == "map-fusion" && p.restarts >= 1)
                && s.processes.iter().all(|p| p.state == SupervisedState::Running);
            if back {
                break;
            }
        }
        assert!(killed.elapsed() < Duration::from_secs(60), "map-fusion was not restarted");
    }
    // Fusion goes on while the injector is still streaming (before, it waited for the end of
    // the send loop).
    while beliefs.first_with(decided_at_kill + 1).is_none() {
        assert!(killed.elapsed() < Duration::from_secs(60), "fusion did not resume");
        std::thread::sleep(Duration::from_millis(5));
    }
    if injector.try_wait().expect("wait").is_none() {
        resumed_while_streaming = true;
    }
    let out = injector.wait_with_output().expect("inject ends");
    let streamed = started.elapsed();
    assert!(out.status.success(), "inject failed: {}", String::from_utf8_lossy(&out.stderr));
    let (accepted, already, rejected, resends) = inject_figures(&out);
    let last = first + COUNT - 1;
    let (_, _, restarts) = settle(&set, last, Duration::from_secs(60));
    let resumed = beliefs.first_with(decided_at_kill + 1).expect("resumed");
    let stall = resumed.duration_since(killed);
    // The longest pause between two fused beliefs from the kill to the end.
    let records = beliefs.records();
    let longest = records
        .windows(2)
        .filter(|w| w[1].0 >= killed)
        .map(|w| w[1].0.duration_since(w[0].0.max(killed)))
        .max()
        .unwrap_or_default();
    beliefs.stop();
    let events = set.stop();
    eprintln!(
        "recovery: map-fusion killed after {decided_at_kill} decided; fusion resumed {:.0} ms after the \
         kill (longest pause between fused beliefs after it {:.0} ms); stream of {COUNT} at {RATE_HZ} Hz \
         took {:.1} s (fault-free {:.1} s); injector: accepted {accepted} ({already} already fused), \
         rejected {rejected}, resends {resends}; statuses during the restart {statuses}, \"replaying\" \
         in {replaying_seen}; restarts {restarts}",
        stall.as_secs_f64() * 1e3,
        longest.as_secs_f64() * 1e3,
        streamed.as_secs_f64(),
        COUNT as f64 / RATE_HZ as f64,
    );
    assert_eq!((accepted, rejected), (COUNT, 0));
    assert!(resends <= MAX_UNANSWERED as u64, "{resends} resends for one kill: at most what was unanswered");
    assert!(resumed_while_streaming, "fusion resumed only after the injector's stream ended");
    assert_eq!(restarts, 1, "one restart (map-fusion)");
    assert!(missed_deadlines(&events).is_empty(), "{:?}", missed_deadlines(&events));
    // Generous: the target is 2 s on the 2-core machine; a loaded CI machine may be slower.
    assert!(stall < Duration::from_secs(15), "fusion stalled {stall:?} after the kill");
}
