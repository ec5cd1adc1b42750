//! A crashed process is restarted with backoff and its heartbeats resume; a process that
//! keeps crashing is given up after its restart limit.

use std::time::Duration;

use crate::common::*;
use wtm_supervisor::{SupervisedState, Supervisor, SupervisorEvent};

#[test]
fn crashed_process_is_restarted_with_backoff_and_heartbeats_resume() {
    let domain = wtm_ipc::unique_domain_name();
    let once = marker(&domain, "crash");
    let once_arg = once.display().to_string();
    let spec = fast_spec("alpha", &["--crash-after", "5", "--once", &once_arg]);
    let mut sup = Supervisor::start(fast_opts(&domain, vec![spec, fast_spec("beta", &[])])).expect("start");

    let (ok, events) = run_until(&mut sup, Duration::from_secs(10), |s| {
        let a = s.process("alpha").expect("alpha");
        a.restarts == 1
            && a.state == SupervisedState::Running
            && a.heartbeat.is_some_and(|h| h.cycle_count >= 5)
            && s.process("beta").is_some_and(|b| b.state == SupervisedState::Running)
    });
    let status = sup.status();
    assert!(ok, "alpha not back: {status}\n{events:?}");
    let alpha = status.process("alpha").expect("alpha");
    assert_eq!(alpha.last_exit.and_then(|e| e.signal), Some(libc::SIGABRT), "{status}");
    assert_eq!(status.process("beta").map(|b| b.restarts), Some(0), "beta must be untouched");
    assert_eq!(alpha.heartbeat.map(|h| h.allocations_since_startup), Some(0), "{status}");

    let when = |f: &dyn Fn(&SupervisorEvent) -> bool| events.iter().find(|(_, e)| f(e)).map(|(t, _)| *t);
    let died = when(&|e| matches!(e, SupervisorEvent::Died { name, .. } if name == "alpha")).expect("died");
    assert!(
        events.iter().any(|(_, e)| matches!(e, SupervisorEvent::CleanedDeadNodes { count } if *count >= 1))
    );
    assert!(
        events.iter().any(
            |(_, e)| matches!(e, SupervisorEvent::RestartScheduled { name, delay_ms: 50 } if name == "alpha")
        ),
        "{events:?}"
    );
    let respawned =
        when(&|e| matches!(e, SupervisorEvent::Spawned { name, restart: 1, .. } if name == "alpha"))
            .expect("spawn");
    // The backoff is 50 ms from the death's detection, which lies after `died.start`; the
    // respawn lies before `respawned.end`. (Between the steps' ends the gap can be shorter
    // under load: the detecting step goes on cleaning the dead node.)
    let gap = respawned.end - died.start;
    assert!(gap >= Duration::from_millis(50), "restarted within {gap:?} of the crash");

    let report = sup.stop().expect("stop");
    assert!(report.leftover_shm_files.is_empty(), "{:?}", report.leftover_shm_files);
    assert_domain_empty(&domain);
    let _ = std::fs::remove_file(once);
}

#[test]
fn process_that_keeps_crashing_is_given_up_with_growing_backoff() {
    let domain = wtm_ipc::unique_domain_name();
    let mut spec = fast_spec("crashy", &["--crash-after", "2"]);
    spec.restart.max_restarts = 3;
    let mut sup = Supervisor::start(fast_opts(&domain, vec![spec])).expect("start");
    let (ok, events) =
        run_until(&mut sup, Duration::from_secs(10), |s| s.processes[0].state == SupervisedState::Failed);
    assert!(ok, "{}", sup.status());
    let delays: Vec<u64> = events
        .iter()
        .filter_map(|(_, e)| match e {
            SupervisorEvent::RestartScheduled { delay_ms, .. } => Some(*delay_ms),
            _ => None,
        })
        .collect();
    assert_eq!(delays, vec![50, 100, 200], "{events:?}");
    assert!(events.iter().any(|(_, e)| matches!(e, SupervisorEvent::GaveUp { restarts: 3, .. })));
    assert_eq!(sup.status().processes[0].restarts, 3);
    sup.stop().expect("stop");
    assert_domain_empty(&domain);
}

#[test]
fn exited_process_is_restarted() {
    let domain = wtm_ipc::unique_domain_name();
    let once = marker(&domain, "exit");
    let once_arg = once.display().to_string();
    let spec = fast_spec("quitter", &["--exit-after", "3", "--exit-code", "7", "--once", &once_arg]);
    let mut sup = Supervisor::start(fast_opts(&domain, vec![spec])).expect("start");
    let (ok, _) = run_until(&mut sup, Duration::from_secs(10), |s| {
        s.processes[0].restarts == 1 && s.processes[0].state == SupervisedState::Running
    });
    assert!(ok, "{}", sup.status());
    assert_eq!(sup.status().processes[0].last_exit.and_then(|e| e.code), Some(7));
    sup.stop().expect("stop");
    assert_domain_empty(&domain);
    let _ = std::fs::remove_file(once);
}
