//! A process that stops heartbeating (hangs in its loop, or is stopped with SIGSTOP) is
//! found by its missed heartbeat deadline, SIGKILLed and restarted; one that said it is
//! replaying has its start-up deadline instead.

use std::time::Duration;

use crate::common::*;
use wtm_supervisor::{SupervisedState, Supervisor, SupervisorEvent};

#[test]
fn hung_process_is_detected_by_deadline_and_restarted() {
    let domain = wtm_ipc::unique_domain_name();
    let once = marker(&domain, "hang");
    let once_arg = once.display().to_string();
    let spec = fast_spec("sleepy", &["--hang-after", "5", "--once", &once_arg]);
    let mut sup = Supervisor::start(fast_opts(&domain, vec![spec])).expect("start");
    let (ok, events) = run_until(&mut sup, Duration::from_secs(10), |s| {
        let p = &s.processes[0];
        p.restarts == 1 && p.state == SupervisedState::Running
    });
    assert!(ok, "{}\n{events:?}", sup.status());
    let missed = events
        .iter()
        .find_map(|(_, e)| match e {
            SupervisorEvent::MissedDeadline { silent_ms, .. } => Some(*silent_ms),
            _ => None,
        })
        .expect("missed deadline");
    assert!((300..2000).contains(&missed), "silent for {missed} ms");
    assert_eq!(sup.status().processes[0].last_exit.and_then(|e| e.signal), Some(libc::SIGKILL));
    sup.stop().expect("stop");
    assert_domain_empty(&domain);
    let _ = std::fs::remove_file(once);
}

#[test]
fn sigstopped_process_is_detected_by_deadline_and_restarted() {
    let domain = wtm_ipc::unique_domain_name();
    let mut sup = Supervisor::start(fast_opts(&domain, vec![fast_spec("frozen", &[])])).expect("start");
    let (ok, _) =
        run_until(&mut sup, Duration::from_secs(10), |s| s.processes[0].state == SupervisedState::Running);
    assert!(ok, "{}", sup.status());
    let pid = sup.status().processes[0].pid.expect("pid");
    // SAFETY: signalling our own grandchild test process.
    assert_eq!(unsafe { libc::kill(pid as libc::pid_t, libc::SIGSTOP) }, 0);
    let (ok, events) = run_until(&mut sup, Duration::from_secs(10), |s| {
        let p = &s.processes[0];
        p.restarts == 1 && p.state == SupervisedState::Running && p.pid != Some(pid)
    });
    assert!(ok, "{}\n{events:?}", sup.status());
    assert!(
        events.iter().any(|(_, e)| matches!(e, SupervisorEvent::MissedDeadline { pid: p, .. } if *p == pid))
    );
    sup.stop().expect("stop");
    assert_domain_empty(&domain);
}

/// A process that announced REPLAYING and is silent for four times its heartbeat deadline
/// (but well within its start-up deadline) is not killed; one silent beyond the start-up
/// deadline is.
#[test]
fn a_replaying_process_has_the_startup_deadline() {
    let domain = wtm_ipc::unique_domain_name();
    // Heartbeat deadline 300 ms, start-up deadline 3 s (fast_spec).
    let patient = fast_spec("replayer", &["--replay-ms", "1200"]);
    let mut sup = Supervisor::start(fast_opts(&domain, vec![patient])).expect("start");
    let (ok, events) = run_until(&mut sup, Duration::from_secs(10), |s| {
        s.processes[0].heartbeat.is_some_and(|h| h.state == "idle")
    });
    assert!(ok, "{}\n{events:?}", sup.status());
    assert!(
        !events.iter().any(|(_, e)| matches!(e, SupervisorEvent::MissedDeadline { .. })),
        "killed while replaying: {events:?}"
    );
    assert_eq!(sup.status().processes[0].restarts, 0);
    sup.stop().expect("stop");
    assert_domain_empty(&domain);

    let domain = wtm_ipc::unique_domain_name();
    let stuck = fast_spec("stuck", &["--replay-ms", "60000"]);
    let mut sup = Supervisor::start(fast_opts(&domain, vec![stuck])).expect("start");
    let (ok, events) = run_until(&mut sup, Duration::from_secs(20), |s| s.processes[0].restarts >= 1);
    assert!(ok, "{}\n{events:?}", sup.status());
    let missed = events
        .iter()
        .find_map(|(_, e)| match e {
            SupervisorEvent::MissedDeadline { silent_ms, .. } => Some(*silent_ms),
            _ => None,
        })
        .expect("missed deadline");
    assert!(missed >= 3000, "killed after {missed} ms of replay, before the start-up deadline");
    sup.stop().expect("stop");
    assert_domain_empty(&domain);
}
