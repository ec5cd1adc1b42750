//! The measurement-stream tests' helpers: a supervised set on config/small.toml run on a
//! thread of the test (no mission day), the `wheretomap inject` binary, and watchers that
//! record every fused belief and every rover path with the time they arrived.
//!
//! `WTM_STREAM_SCENARIO=FILE` runs the set and the streams on another scenario (to measure
//! the figures on the default 800 x 800 one: `WTM_STREAM_SCENARIO=config/jezero.toml`).

use std::process::{Command, Output, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::prelude::SignalHandlingMode;
use wtm_ipc::{BELIEF, ROVER_PATH, RoverPath};
use wtm_supervisor::{
    StatusReport, SupervisedState, Supervisor, SupervisorEvent, SupervisorOptions, read_status_with,
};

use crate::common::{bin_dir, domain, ensure_process_binaries, remove_journal, root, small, wheretomap};

/// The scenario of the stream tests: config/small.toml, or `WTM_STREAM_SCENARIO`.
pub fn scenario() -> String {
    match std::env::var("WTM_STREAM_SCENARIO") {
        Ok(s) if !s.is_empty() => root().join(s).display().to_string(),
        _ => small(),
    }
}

/// A supervised set (the three processes of config/processes.toml on config/small.toml) on a
/// thread of its own, which also keeps every supervisor event.
pub struct Set {
    domain: String,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<Vec<SupervisorEvent>>>,
    /// (name, pid) of every running process, as of the supervisor's last step.
    running: Arc<Mutex<Vec<(String, u32)>>>,
    /// The longest time without a heartbeat the supervisor saw of each running process, ms.
    silence: Arc<Mutex<Vec<(String, u64)>>>,
}

impl Set {
    /// Starts the set in a fresh domain; `configure` may change the options first. Returns once
    /// every process runs and a belief is published.
    pub fn start(tag: &str, configure: impl FnOnce(&mut SupervisorOptions)) -> Self {
        ensure_process_binaries();
        let domain = domain(tag);
        let mut opts = SupervisorOptions::from_config_file(&root().join("config/processes.toml"))
            .expect("processes.toml");
        opts.domain = Some(domain.clone());
        opts.scenario = Some(scenario().into());
        opts.bin_dir = Some(bin_dir());
        opts.handle_signals = false;
        opts.quiet_children = true;
        opts.log = false;
        configure(&mut opts);
        let stop = Arc::new(AtomicBool::new(false));
        let running = Arc::new(Mutex::new(Vec::new()));
        let silence: Arc<Mutex<Vec<(String, u64)>>> = Arc::new(Mutex::new(Vec::new()));
        let (started, wait) = std::sync::mpsc::channel();
        let flag = stop.clone();
        let seen = running.clone();
        let quiet = silence.clone();
        // The children die with the thread that spawned them (PR_SET_PDEATHSIG), so the
        // supervisor lives on a thread that lasts until `stop`.
        let thread = std::thread::spawn(move || {
            let mut sup = match Supervisor::start(opts) {
                Ok(s) => s,
                Err(e) => {
                    let _ = started.send(Err(e.to_string()));
                    return Vec::new();
                }
            };
            let _ = started.send(Ok(()));
            let mut events = Vec::new();
            while !flag.load(Ordering::Relaxed) {
                match sup.step(Duration::from_millis(20)) {
                    Ok(o) => events.extend(o.events),
                    Err(e) => panic!("supervisor step: {e}"),
                }
                let status = sup.status();
                let now: Vec<(String, u32)> = status
                    .processes
                    .iter()
                    .filter(|p| p.state == SupervisedState::Running)
                    .filter_map(|p| Some((p.name.clone(), p.pid?)))
                    .collect();
                if let Ok(mut r) = seen.lock() {
                    *r = now;
                }
                if let Ok(mut q) = quiet.lock() {
                    for p in status.processes.iter().filter(|p| p.state == SupervisedState::Running) {
                        let ms = p.since_heartbeat_ms.unwrap_or(0);
                        match q.iter_mut().find(|(n, _)| *n == p.name) {
                            Some(e) => e.1 = e.1.max(ms),
                            None => q.push((p.name.clone(), ms)),
                        }
                    }
                }
            }
            sup.stop().expect("clean stop");
            events
        });
        match wait.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => panic!("the supervisor did not start: {e}"),
            Err(_) => panic!("the supervisor thread ended before starting"),
        }
        let set = Self { domain, stop, thread: Some(thread), running, silence };
        set.wait_status("the set to run", Duration::from_secs(120), |s| {
            s.processes.len() == 3
                && s.processes.iter().all(|p| p.state == SupervisedState::Running)
                && s.belief.is_some()
                && s.measurements_fused.is_some()
        });
        set
    }

    /// The domain.
    pub fn domain(&self) -> &str {
        &self.domain
    }

    /// The status, if one arrives within a second.
    pub fn status(&self) -> Option<StatusReport> {
        read_status_with(&self.domain, Duration::from_secs(1)).ok()
    }

    /// Waits until `ok(status)`; panics with the last status after `timeout`.
    pub fn wait_status(
        &self,
        what: &str,
        timeout: Duration,
        mut ok: impl FnMut(&StatusReport) -> bool,
    ) -> StatusReport {
        let until = Instant::now() + timeout;
        loop {
            let last = match read_status_with(&self.domain, Duration::from_secs(1)) {
                Ok(s) if ok(&s) => return s,
                Ok(s) => s.to_string(),
                Err(e) => e.to_string(),
            };
            assert!(Instant::now() < until, "timed out waiting for {what}; last status:\n{last}");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// The pid of a running process of the set, as of the supervisor's last step.
    pub fn pid(&self, name: &str) -> Option<u32> {
        self.running.lock().ok()?.iter().find(|(n, _)| n == name).map(|(_, pid)| *pid)
    }

    /// The longest time without a heartbeat the supervisor saw of each process while it ran,
    /// ms (sampled at every supervisor step, 20 ms or less apart).
    pub fn longest_silence(&self) -> Vec<(String, u64)> {
        self.silence.lock().map(|v| v.clone()).unwrap_or_default()
    }

    /// Stops the set; returns every supervisor event. The domain's journal is removed.
    pub fn stop(mut self) -> Vec<SupervisorEvent> {
        self.finish()
    }

    fn finish(&mut self) -> Vec<SupervisorEvent> {
        self.stop.store(true, Ordering::Relaxed);
        let events = self.thread.take().map(|t| t.join().expect("supervisor thread")).unwrap_or_default();
        remove_journal(&self.domain);
        events
    }
}

impl Drop for Set {
    fn drop(&mut self) {
        if self.thread.is_some() {
            let _ = self.finish();
        }
    }
}

/// The missed-deadline events among `events` (a process killed as hung).
pub fn missed_deadlines(events: &[SupervisorEvent]) -> Vec<String> {
    events
        .iter()
        .filter(|e| matches!(e, SupervisorEvent::MissedDeadline { .. }))
        .map(|e| e.to_string())
        .collect()
}

/// `wheretomap inject` on config/small.toml in `domain` with `args`, as a child process
/// (stdout piped).
pub fn inject_command(domain: &str, args: &[&str]) -> Command {
    let mut cmd = Command::new(wheretomap());
    cmd.args(["inject", "--domain", domain]).args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
    cmd
}

/// Runs `wheretomap inject`; returns its output and how long it took.
pub fn inject(domain: &str, args: &[&str]) -> (Output, Duration) {
    let started = Instant::now();
    let out = inject_command(domain, args).output().expect("inject runs");
    (out, started.elapsed())
}

/// The figures of inject's summary line: (accepted, already fused, rejected, resends).
pub fn inject_figures(out: &Output) -> (u64, u64, u64, u64) {
    let text = String::from_utf8_lossy(&out.stdout);
    let line = text.lines().last().unwrap_or_default();
    let after = |key: &str| -> u64 {
        line.split(key)
            .nth(1)
            .and_then(|r| r.trim_start().split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no `{key}` in inject's output: {line}"))
    };
    let already = line
        .split(" already fused")
        .next()
        .and_then(|l| l.rsplit('(').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no `(N already fused)` in inject's output: {line}"));
    (after("accepted "), already, after("rejected "), after("resends "))
}

/// The fused beliefs of a domain as they arrive: (arrival, belief seq, last decided seq).
pub struct BeliefWatch {
    records: Arc<Mutex<Vec<(Instant, u64, u64)>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl BeliefWatch {
    /// Subscribes (before returning) and records from a thread polling every 2 ms.
    pub fn start(domain: &str) -> Self {
        let records = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (r, s, d) = (records.clone(), stop.clone(), domain.to_string());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let config = wtm_ipc::config_for_domain(&d).expect("domain");
            let node =
                wtm_ipc::create_node(&config, "belief-watch", SignalHandlingMode::Disabled).expect("node");
            let service = wtm_ipc::open_belief_service(&node, &BELIEF).expect("belief service");
            let sub = wtm_ipc::belief_subscriber(&service, &BELIEF).expect("belief subscriber");
            let _ = ready_tx.send(());
            while !s.load(Ordering::Relaxed) {
                while let Ok(Some(sample)) = sub.receive() {
                    let h = *sample.user_header();
                    if h.predicted == 0
                        && let Ok(mut v) = r.lock()
                    {
                        v.push((Instant::now(), h.seq, h.source_measurement_seq));
                    }
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        });
        let _ = ready_rx.recv_timeout(Duration::from_secs(10));
        Self { records, stop, thread: Some(thread) }
    }

    /// What was recorded so far.
    pub fn records(&self) -> Vec<(Instant, u64, u64)> {
        self.records.lock().map(|v| v.clone()).unwrap_or_default()
    }

    /// The first arrival of a belief that includes measurement `seq`.
    pub fn first_with(&self, seq: u64) -> Option<Instant> {
        self.records().iter().find(|(_, _, s)| *s >= seq).map(|(t, _, _)| *t)
    }

    /// Stops the thread.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// Rover paths planned on fused beliefs: (belief seq, cells).
type SeenPaths = Arc<Mutex<Vec<(u64, Vec<u32>)>>>;

/// Rover paths planned on fused beliefs, recorded from a thread.
pub struct PathWatch {
    paths: SeenPaths,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl PathWatch {
    /// Subscribes (before returning) and records.
    pub fn start(domain: &str) -> Self {
        let paths: SeenPaths = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (p, s, d) = (paths.clone(), stop.clone(), domain.to_string());
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let thread = std::thread::spawn(move || {
            let config = wtm_ipc::config_for_domain(&d).expect("domain");
            let node =
                wtm_ipc::create_node(&config, "path-watch", SignalHandlingMode::Disabled).expect("node");
            let service = wtm_ipc::open_service::<RoverPath>(&node, &ROVER_PATH).expect("service");
            let sub = wtm_ipc::create_subscriber(&service, &ROVER_PATH).expect("subscriber");
            let _ = ready_tx.send(());
            while !s.load(Ordering::Relaxed) {
                while let Ok(Some(sample)) = sub.receive() {
                    let r: &RoverPath = sample.payload();
                    if let (0, Ok(mut v)) = (r.predicted, p.lock()) {
                        v.push((r.belief_seq, r.path().to_vec()));
                    }
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        });
        let _ = ready_rx.recv_timeout(Duration::from_secs(10));
        Self { paths, stop, thread: Some(thread) }
    }

    /// The last path planned on fused belief `seq`.
    pub fn find(&self, seq: u64) -> Option<Vec<u32>> {
        self.paths.lock().ok()?.iter().rev().find(|(s, _)| *s == seq).map(|(_, p)| p.clone())
    }

    /// Waits for the path on fused belief `seq`.
    pub fn wait(&self, seq: u64, timeout: Duration) -> Vec<u32> {
        let until = Instant::now() + timeout;
        loop {
            if let Some(p) = self.find(seq) {
                return p;
            }
            assert!(Instant::now() < until, "no rover path on belief {seq}");
            std::thread::sleep(Duration::from_millis(20));
        }
    }

    /// Stops the thread.
    pub fn stop(mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The settled end of a stream: waits until map-fusion has decided `last` and every process
/// runs; returns (belief seq, fingerprint, total restarts).
pub fn settle(set: &Set, last: u64, timeout: Duration) -> (u64, String, u64) {
    let s = set.wait_status(&format!("measurement {last} to be decided"), timeout, |s| {
        s.processes.iter().all(|p| p.state == SupervisedState::Running)
            && s.belief.as_ref().is_some_and(|b| !b.predicted && b.source_measurement_seq >= last)
    });
    let b = s.belief.expect("a belief");
    (b.seq, b.fingerprint, s.total_restarts)
}

/// A restart policy for a set that is killed many times on purpose: restart after 50 ms,
/// without growing backoff and without giving up (a crash loop is not what such a test is
/// about; the default policy would mark a process FAILED after 10 restarts in 5 minutes).
pub fn tolerant_restarts(opts: &mut SupervisorOptions) {
    for p in &mut opts.processes {
        p.restart.initial_backoff = Duration::from_millis(50);
        p.restart.multiplier = 1.0;
        p.restart.max_restarts = 100_000;
    }
}
