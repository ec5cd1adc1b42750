#![allow(dead_code)]
//! Helpers of the supervisor tests: fast options around `wtm-test-process`, event collection
//! and read-only listings of a domain's files.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use wtm_supervisor::{ProcessSpec, RestartPolicy, SetStatus, Supervisor, SupervisorEvent, SupervisorOptions};

/// The test process binary.
pub const TEST_PROCESS: &str = env!("CARGO_BIN_EXE_wtm-test-process");

/// A process spec with short periods: heartbeat 20 ms, deadline 300 ms, start-up 3 s, backoff
/// 50 ms x2 up to 400 ms, at most 5 restarts per minute.
pub fn fast_spec(name: &str, extra: &[&str]) -> ProcessSpec {
    let mut spec = ProcessSpec::new(name, TEST_PROCESS);
    spec.args = ["--name", name].iter().chain(extra).map(|s| s.to_string()).collect();
    spec.heartbeat_period = Duration::from_millis(20);
    spec.heartbeat_deadline = Duration::from_millis(300);
    spec.startup_deadline = Duration::from_secs(3);
    spec.restart = RestartPolicy {
        initial_backoff: Duration::from_millis(50),
        multiplier: 2.0,
        max_backoff: Duration::from_millis(400),
        max_restarts: 5,
        window: Duration::from_secs(60),
        stable_after: Duration::from_secs(30),
    };
    spec
}

/// Options for a test: its own domain, quiet children, short status period and grace.
pub fn fast_opts(domain: &str, processes: Vec<ProcessSpec>) -> SupervisorOptions {
    SupervisorOptions {
        domain: Some(domain.to_string()),
        processes,
        status_period: Duration::from_millis(50),
        stop_grace: Duration::from_secs(2),
        poll_interval: Duration::from_millis(10),
        handle_signals: false,
        quiet_children: true,
        ..SupervisorOptions::default()
    }
}

/// A marker file for `--once`, unique to the domain.
pub fn marker(domain: &str, what: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("{domain}_{what}.marker"));
    let _ = std::fs::remove_file(&p);
    p
}

/// Steps until `pred` holds (or `timeout`), collecting the events with their times.
pub fn run_until(
    sup: &mut Supervisor,
    timeout: Duration,
    mut pred: impl FnMut(&SetStatus) -> bool,
) -> (bool, Vec<(StepSpan, SupervisorEvent)>) {
    let end = Instant::now() + timeout;
    let mut events = Vec::new();
    loop {
        if pred(&sup.status()) {
            return (true, events);
        }
        if Instant::now() >= end {
            return (false, events);
        }
        let start = Instant::now();
        let out = sup.step(Duration::from_millis(10)).expect("step");
        let span = StepSpan { start, end: Instant::now() };
        events.extend(out.events.into_iter().map(|e| (span, e)));
    }
}

/// When the step that reported an event ran: the event happened between `start` and `end`.
/// (A bound between two events is exact only from the first's `start` to the second's
/// `end`; the step may spend milliseconds, e.g. cleaning a dead node, after the event.)
#[derive(Debug, Clone, Copy)]
pub struct StepSpan {
    /// Before the step.
    pub start: Instant,
    /// After it.
    pub end: Instant,
}

pub use wtm_supervisor::domain_files;

/// Asserts the domain has no node, no service and no file left.
pub fn assert_domain_empty(domain: &str) {
    let config = wtm_ipc::config_for_domain(domain).expect("config");
    let nodes = wtm_ipc::list_nodes(&config).expect("nodes");
    assert!(nodes.is_empty(), "nodes left: {nodes:?}");
    let services = wtm_ipc::list_services(&config).expect("services");
    assert!(services.is_empty(), "services left: {services:?}");
    let files = domain_files(&format!("{domain}_"));
    assert!(files.is_empty(), "files left: {files:?}");
}
