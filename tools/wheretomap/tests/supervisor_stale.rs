//! After the supervisor itself is SIGKILLed (run here as a child process), the next start in
//! the same domain cleans what the dead run left through iceoryx2 and starts cleanly; a
//! supervisor that gets SIGTERM stops its set and leaves nothing behind.

mod supervisor_common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use supervisor_common::*;
use wheretomap::supervisor::{ProcState, StopReason, Supervisor, read_status_with, run_supervisor};

const CHILD_DOMAIN: &str = "WTM_SUPERVISOR_TEST_CHILD_DOMAIN";

/// Child half: runs a supervisor (with SIGINT/SIGTERM handling) when re-executed by the
/// tests below; a no-op in a normal test run.
#[test]
fn child_supervisor() {
    let Ok(domain) = std::env::var(CHILD_DOMAIN) else { return };
    let mut opts = fast_opts(&domain, vec![fast_spec("alpha", &[]), fast_spec("beta", &[])]);
    opts.handle_signals = true;
    let report = run_supervisor(opts).expect("supervisor");
    assert_eq!(report.reason, StopReason::TerminationRequested);
    assert!(report.shutdown.leftover_shm_files.is_empty(), "{:?}", report.shutdown.leftover_shm_files);
}

fn spawn_child_supervisor(domain: &str) -> Child {
    Command::new(std::env::current_exe().expect("exe"))
        .args(["--exact", "child_supervisor", "--nocapture", "--test-threads=1"])
        .env(CHILD_DOMAIN, domain)
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn child supervisor")
}

/// Polls `read_status` until both processes run (proves the cross-process status reader).
fn wait_running(domain: &str) -> Vec<u32> {
    let end = Instant::now() + Duration::from_secs(15);
    loop {
        if let Ok(r) = read_status_with(domain, Duration::from_millis(300))
            && r.processes.len() == 2
            && r.processes.iter().all(|p| p.state == ProcState::Running && p.heartbeat.is_some())
        {
            return r.processes.iter().filter_map(|p| p.pid).collect();
        }
        assert!(Instant::now() < end, "child supervisor's set never ran");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn start_after_killed_supervisor_cleans_stale_state() {
    let domain = wtm_ipc::unique_domain_name();
    let config = wtm_ipc::config_for_domain(&domain).expect("config");
    let mut child = spawn_child_supervisor(&domain);
    let pids = wait_running(&domain);
    child.kill().expect("SIGKILL supervisor");
    child.wait().expect("reap supervisor");

    // its children die with it (PR_SET_PDEATHSIG) and every node of the run is now dead
    let end = Instant::now() + Duration::from_secs(5);
    let nodes = loop {
        let nodes = wtm_ipc::list_nodes(&config).expect("nodes");
        if nodes.iter().all(|n| n.state == "dead") {
            break nodes;
        }
        assert!(Instant::now() < end, "nodes still alive: {nodes:?} (pids {pids:?})");
        std::thread::sleep(Duration::from_millis(20));
    };
    assert!(nodes.len() >= 3, "supervisor + 2 processes should have left dead nodes: {nodes:?}");
    assert!(!domain_files(&format!("{domain}_")).is_empty(), "the killed run should have left files");

    let mut sup =
        Supervisor::start(fast_opts(&domain, vec![fast_spec("alpha", &[]), fast_spec("beta", &[])]))
            .expect("restart");
    let stale = sup.stale_cleanup();
    assert!(stale.dead_nodes_cleaned >= 3, "{stale:?}");
    let (ok, _) = run_until(&mut sup, Duration::from_secs(10), |s| s.all_running());
    assert!(ok, "{}", sup.status());
    assert!(sup.status().processes.iter().all(|p| p.restarts == 0));
    sup.stop().expect("stop");
    assert_domain_empty(&domain);
}

#[test]
fn sigterm_stops_supervisor_and_its_set_cleanly() {
    let domain = wtm_ipc::unique_domain_name();
    let mut child = spawn_child_supervisor(&domain);
    let pids = wait_running(&domain);
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) }, 0);
    let status = child.wait().expect("wait");
    assert!(status.success(), "child supervisor: {status:?}");
    for pid in pids {
        // SAFETY: probing whether the pid still exists.
        let gone = unsafe { libc::kill(pid as libc::pid_t, 0) } != 0;
        assert!(gone, "process {pid} survived the supervisor's shutdown");
    }
    assert_domain_empty(&domain);
}
