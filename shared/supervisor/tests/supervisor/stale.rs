//! After the supervisor itself is SIGKILLed (run here as a child process), the next start in
//! the same domain cleans what the dead run left through iceoryx2 and starts cleanly, and so
//! does `wheretomap clean`'s sweep without a new start, leaving a running set alone; a
//! supervisor that gets SIGTERM stops its set and leaves nothing behind.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use crate::common::*;
use wtm_supervisor::sweep::{SweepOutcome, sweep_domains, unique_domains_in_shm};
use wtm_supervisor::{StopReason, SupervisedState, Supervisor, read_status_with, run_supervisor};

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

/// A child supervisor that is killed and reaped when dropped, so that a test that fails half
/// way leaves no supervisor running (nor its set, which dies with it), holding the test run's
/// output open.
struct ChildSupervisor(Child);

impl std::ops::Deref for ChildSupervisor {
    type Target = Child;
    fn deref(&self) -> &Child {
        &self.0
    }
}

impl std::ops::DerefMut for ChildSupervisor {
    fn deref_mut(&mut self) -> &mut Child {
        &mut self.0
    }
}

impl Drop for ChildSupervisor {
    fn drop(&mut self) {
        // Both fail harmlessly for a child already reaped.
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn spawn_child_supervisor(domain: &str) -> ChildSupervisor {
    let child = Command::new(std::env::current_exe().expect("exe"))
        .args(["--exact", "stale::child_supervisor", "--nocapture", "--test-threads=1"])
        .env(CHILD_DOMAIN, domain)
        .stdout(Stdio::null())
        .spawn()
        .expect("spawn child supervisor");
    ChildSupervisor(child)
}

/// Polls `read_status` until both processes run (proves the cross-process status reader).
fn wait_running(domain: &str) -> Vec<u32> {
    let end = Instant::now() + Duration::from_secs(15);
    loop {
        if let Ok(r) = read_status_with(domain, Duration::from_millis(300))
            && r.processes.len() == 2
            && r.processes.iter().all(|p| p.state == SupervisedState::Running && p.heartbeat.is_some())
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

/// Waits until every node of `domain` is dead (the children of a killed supervisor die with
/// it, by PR_SET_PDEATHSIG).
fn wait_all_dead(domain: &str) {
    let config = wtm_ipc::config_for_domain(domain).expect("config");
    let end = Instant::now() + Duration::from_secs(5);
    loop {
        let nodes = wtm_ipc::list_nodes(&config).expect("nodes");
        if nodes.len() >= 3 && nodes.iter().all(|n| n.state == "dead") {
            return;
        }
        assert!(Instant::now() < end, "nodes not all dead: {nodes:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `wheretomap clean`'s sweep: a killed run's domain, named like `launch`'s default after a
/// process that is gone, is found in /dev/shm and emptied through iceoryx2 (a dry run first
/// changes nothing); a running set's domain is left alone and keeps running, whether it is
/// given by name (its nodes are alive) or found (the process that named it is alive).
#[test]
fn sweep_removes_a_killed_runs_domain_and_leaves_a_running_set_alone() {
    // A pid that is gone: a reaped child's.
    let mut gone = Command::new("true").spawn().expect("spawn true");
    let gone_pid = gone.id();
    gone.wait().expect("reap");
    let nanos = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).expect("clock").as_nanos();
    let dead_domain = format!("wtm_{gone_pid}_{nanos:x}_0");
    let mut killed = spawn_child_supervisor(&dead_domain);
    wait_running(&dead_domain);
    killed.kill().expect("SIGKILL supervisor");
    killed.wait().expect("reap supervisor");
    wait_all_dead(&dead_domain);
    let left = domain_files(&format!("{dead_domain}_")).len();
    assert!(left > 0, "the killed run should have left files");

    let live_domain = wtm_ipc::unique_domain_name();
    let mut running = spawn_child_supervisor(&live_domain);
    wait_running(&live_domain);
    let live_files = domain_files(&format!("{live_domain}_"));

    let found = unique_domains_in_shm();
    assert!(found.contains(&(dead_domain.clone(), gone_pid)), "{dead_domain} not found in {found:?}");
    let me = std::process::id();
    assert!(found.contains(&(live_domain.clone(), me)), "{live_domain} not found in {found:?}");

    let targets =
        [(dead_domain.clone(), Some(gone_pid)), (live_domain.clone(), None), (live_domain.clone(), Some(me))];
    let dry = sweep_domains(&targets, true);
    assert_eq!(dry[0].outcome, SweepOutcome::WouldRemove, "{}", dry[0]);
    assert_eq!(domain_files(&format!("{dead_domain}_")).len(), left, "a dry run removed files");

    let report = sweep_domains(&targets, false);
    assert!(
        matches!(report[0].outcome, SweepOutcome::Removed { dead_nodes, .. } if dead_nodes >= 3),
        "{}",
        report[0]
    );
    assert_eq!(report[0].files_after, 0, "{}", report[0]);
    assert!(
        domain_files(&format!("{dead_domain}_")).is_empty(),
        "{:?}",
        domain_files(&format!("{dead_domain}_"))
    );
    assert!(matches!(report[1].outcome, SweepOutcome::InUse { alive } if alive >= 3), "{}", report[1]);
    assert_eq!(report[2].outcome, SweepOutcome::CreatorAlive { pid: me }, "{}", report[2]);
    // The sweep removed none of the running set's files. Connections are left out: they come
    // and go with the readers (the status reader of `wait_running` above connected to the
    // supervisor's status service and went; its connection is removed when the publisher
    // next updates its connections), and the set may have made new ones since.
    let after = domain_files(&format!("{live_domain}_"));
    let removed: Vec<_> = live_files
        .iter()
        .filter(|(name, _)| !name.ends_with(".connection"))
        .filter(|(name, _)| !after.iter().any(|(n, _)| n == name))
        .collect();
    assert!(removed.is_empty(), "the sweep removed files of the running set: {removed:?}");

    // The running set still runs, and stops cleanly.
    wait_running(&live_domain);
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(running.id() as libc::pid_t, libc::SIGTERM) }, 0);
    assert!(running.wait().expect("wait").success());
    assert_domain_empty(&live_domain);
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
