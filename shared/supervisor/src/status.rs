//! Status of the set: the supervisor's own view ([`SetStatus`]) and what
//! `wheretomap status --domain NAME [--json]` reads from shared memory ([`read_status`]).

use std::fmt;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use serde::Serialize;
use wtm_ipc::{
    BELIEF, BeliefHeader, Heartbeat, IpcCell, IpcService, SUPERVISOR_STATUS, SupervisedProcess,
    SupervisedState, SupervisorStatus, UnknownValue, Versioned,
};

/// How an instance ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct ExitInfo {
    /// Exit code, when it exited.
    pub code: Option<i32>,
    /// Signal, when a signal ended it.
    pub signal: Option<i32>,
}

impl fmt::Display for ExitInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (self.code, self.signal) {
            (_, Some(s)) => write!(f, "signal {s} ({})", signal_name(s)),
            (Some(c), None) => write!(f, "exit code {c}"),
            (None, None) => f.write_str("unknown"),
        }
    }
}

/// Short name of a signal number.
pub fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGABRT => "SIGABRT",
        libc::SIGKILL => "SIGKILL",
        libc::SIGSEGV => "SIGSEGV",
        libc::SIGTERM => "SIGTERM",
        libc::SIGINT => "SIGINT",
        libc::SIGBUS => "SIGBUS",
        libc::SIGFPE => "SIGFPE",
        libc::SIGILL => "SIGILL",
        _ => "other",
    }
}

/// The figures of a heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct HeartbeatFigures {
    /// Process state reported by the process (`starting`, `idle`, `busy`, ...).
    pub state: &'static str,
    /// Cycles since start.
    pub cycle_count: u64,
    /// Longest cycle, ns.
    pub worst_cycle_ns: u64,
    /// Last cycle, ns.
    pub last_cycle_ns: u64,
    /// System-heap allocations since start-up completed (0 in steady state).
    pub allocations_since_startup: u64,
    /// Samples loaned since start-up completed.
    pub loans_since_startup: u64,
    /// Allocations the fixed block pool served since start-up completed (iceoryx2 0.10
    /// allocates one control block per loan, so `pool_allocations_since_startup ==
    /// loans_since_startup` means nothing else allocated).
    pub pool_allocations_since_startup: u64,
    /// The most pool blocks the process held at once.
    pub pool_high_water: u64,
    /// Seqs decided as fused (map-fusion).
    pub measurements_fused: u64,
    /// Seqs decided as rejected for their contents (map-fusion).
    pub measurements_rejected: u64,
    /// RETRY answers of this instance: sequence gaps (resent later) and journal failures.
    pub measurements_retried: u64,
    /// ALREADY_FUSED answers of this instance (resends recognised).
    pub measurements_duplicate: u64,
    /// REJECTED answers of this instance that decided no seq.
    pub measurements_refused: u64,
    /// The seq map-fusion expects next (0 elsewhere).
    pub next_measurement_seq: u64,
}

impl From<&Heartbeat> for HeartbeatFigures {
    fn from(h: &Heartbeat) -> Self {
        Self {
            state: h.process_state().map_or("unknown", |s| s.describe()),
            cycle_count: h.cycle_count,
            worst_cycle_ns: h.worst_cycle_ns,
            last_cycle_ns: h.last_cycle_ns,
            allocations_since_startup: h.allocations_since_startup,
            loans_since_startup: h.loans_since_startup,
            pool_allocations_since_startup: h.pool_allocations_since_startup,
            pool_high_water: h.pool_high_water,
            measurements_fused: h.measurements_fused,
            measurements_rejected: h.measurements_rejected,
            measurements_retried: h.measurements_retried,
            measurements_duplicate: h.measurements_duplicate,
            measurements_refused: h.measurements_refused,
            next_measurement_seq: h.next_measurement_seq,
        }
    }
}

/// One process as the supervisor sees it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ProcessStatus {
    /// Name.
    pub name: String,
    /// Supervision state (in JSON its lower-case name, e.g. `"running"`).
    #[serde(serialize_with = "serialize_describe")]
    pub state: SupervisedState,
    /// OS pid of the current instance.
    pub pid: Option<u32>,
    /// Restarts so far.
    pub restarts: u32,
    /// How the last instance ended.
    pub last_exit: Option<ExitInfo>,
    /// Time since the last heartbeat, ms.
    pub since_heartbeat_ms: Option<u64>,
    /// Time until the pending restart, ms.
    pub restart_in_ms: Option<u64>,
    /// Last heartbeat figures.
    pub heartbeat: Option<HeartbeatFigures>,
}

/// The supervisor's view of the whole set ([`super::Supervisor::status`]).
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct SetStatus {
    /// Domain.
    pub domain: String,
    /// Time since the supervisor started, ms.
    pub uptime_ms: u64,
    /// Restarts of all processes.
    pub total_restarts: u64,
    /// True while shutting down.
    pub stopping: bool,
    /// The processes, in configuration order.
    pub processes: Vec<ProcessStatus>,
}

impl SetStatus {
    /// The process called `name`.
    pub fn process(&self, name: &str) -> Option<&ProcessStatus> {
        self.processes.iter().find(|p| p.name == name)
    }
    /// True when every process is `Running`.
    pub fn all_running(&self) -> bool {
        self.processes.iter().all(|p| p.state == SupervisedState::Running)
    }
}

/// The latest belief of the domain, read from `wheretomap/belief`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct BeliefStatus {
    /// Belief sequence.
    pub seq: u64,
    /// Last fused measurement sequence.
    pub source_measurement_seq: u64,
    /// Grid columns.
    pub width: u32,
    /// Grid rows.
    pub height: u32,
    /// True for a predicted belief.
    pub predicted: bool,
    /// The belief fingerprint (`wtm_belief::fingerprint`: SHA-256 over the 12-byte cells in
    /// index order), lower-case hex.
    pub fingerprint: String,
}

/// map-fusion's measurement figures, from its heartbeat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct MeasurementStatus {
    /// map-fusion is replaying its journal (or still starting): the figures are not known yet.
    pub replaying: bool,
    /// Seqs decided as fused, over the journal's life.
    pub fused: u64,
    /// Seqs decided as rejected for their contents, over the journal's life.
    pub rejected: u64,
    /// This instance: RETRY answers (sequence gaps, resent later; journal failures).
    pub retried: u64,
    /// This instance: resends recognised (ALREADY_FUSED).
    pub duplicate: u64,
    /// This instance: refusals that decided no seq (wrong version, reused seq, a resent
    /// rejected measurement).
    pub refused: u64,
    /// The seq map-fusion expects next.
    pub next_seq: u64,
}

impl MeasurementStatus {
    /// From map-fusion's heartbeat figures.
    pub fn from_heartbeat(h: &HeartbeatFigures) -> Self {
        Self {
            replaying: matches!(h.state, "replaying" | "starting"),
            fused: h.measurements_fused,
            rejected: h.measurements_rejected,
            retried: h.measurements_retried,
            duplicate: h.measurements_duplicate,
            refused: h.measurements_refused,
            next_seq: h.next_measurement_seq,
        }
    }
}

/// What `wheretomap status` prints ([`read_status`]); `serde_json::to_string_pretty` for `--json`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct StatusReport {
    /// Domain.
    pub domain: String,
    /// OS pid of the supervisor.
    pub supervisor_pid: u32,
    /// Status sequence.
    pub status_seq: u64,
    /// Supervisor uptime, ms.
    pub uptime_ms: u64,
    /// True while shutting down.
    pub stopping: bool,
    /// Restarts of all processes.
    pub total_restarts: u64,
    /// The processes.
    pub processes: Vec<ProcessStatus>,
    /// The latest belief (None when no belief was published / none arrived in time).
    pub belief: Option<BeliefStatus>,
    /// Seqs decided as fused, from map-fusion's heartbeat (None without map-fusion, and
    /// while it replays its journal).
    pub measurements_fused: Option<u64>,
    /// Seqs decided as rejected, from map-fusion's heartbeat (None as above).
    pub measurements_rejected: Option<u64>,
    /// All of map-fusion's measurement figures (None without a heartbeat from it).
    pub measurements: Option<MeasurementStatus>,
}

fn fmt_ms(v: Option<u64>) -> String {
    v.map(|ms| format!("{ms} ms")).unwrap_or_else(|| "-".into())
}

fn fmt_processes(f: &mut fmt::Formatter<'_>, processes: &[ProcessStatus]) -> fmt::Result {
    writeln!(
        f,
        "{:<16} {:<9} {:>8} {:>8} {:>12} {:>10} {:>12} {:>8} {:>8} {:>8} {:>8}  last exit",
        "process",
        "state",
        "pid",
        "restarts",
        "last hb",
        "cycles",
        "worst cycle",
        "heap",
        "loans",
        "pool",
        "reported"
    )?;
    for p in processes {
        let hb = p.heartbeat.as_ref();
        writeln!(
            f,
            "{:<16} {:<9} {:>8} {:>8} {:>12} {:>10} {:>12} {:>8} {:>8} {:>8} {:>8}  {}",
            p.name,
            p.state.describe(),
            p.pid.map(|v| v.to_string()).unwrap_or_else(|| "-".into()),
            p.restarts,
            fmt_ms(p.since_heartbeat_ms),
            hb.map(|h| h.cycle_count.to_string()).unwrap_or_else(|| "-".into()),
            hb.map(|h| format!("{:.3} ms", h.worst_cycle_ns as f64 / 1e6)).unwrap_or_else(|| "-".into()),
            hb.map(|h| h.allocations_since_startup.to_string()).unwrap_or_else(|| "-".into()),
            hb.map(|h| h.loans_since_startup.to_string()).unwrap_or_else(|| "-".into()),
            hb.map(|h| h.pool_allocations_since_startup.to_string()).unwrap_or_else(|| "-".into()),
            hb.map(|h| h.state).unwrap_or("-"),
            p.last_exit.map(|e| e.to_string()).unwrap_or_else(|| "-".into()),
        )?;
    }
    Ok(())
}

impl fmt::Display for SetStatus {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "domain {}  up {:.1} s  restarts {}{}",
            self.domain,
            self.uptime_ms as f64 / 1000.0,
            self.total_restarts,
            if self.stopping { "  (stopping)" } else { "" }
        )?;
        fmt_processes(f, &self.processes)
    }
}

impl fmt::Display for StatusReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "domain {}  supervisor pid {}  up {:.1} s  restarts {}  status #{}{}",
            self.domain,
            self.supervisor_pid,
            self.uptime_ms as f64 / 1000.0,
            self.total_restarts,
            self.status_seq,
            if self.stopping { "  (stopping)" } else { "" }
        )?;
        fmt_processes(f, &self.processes)?;
        match &self.belief {
            Some(b) => writeln!(
                f,
                "belief seq {} ({}x{}{}, last measurement {})  sha256 {}",
                b.seq,
                b.width,
                b.height,
                if b.predicted { ", predicted" } else { "" },
                b.source_measurement_seq,
                b.fingerprint
            )?,
            None => writeln!(f, "belief: none")?,
        }
        match &self.measurements {
            Some(m) if m.replaying => {
                writeln!(f, "measurements: replaying (map-fusion is rebuilding the belief)")
            }
            Some(m) => writeln!(
                f,
                "measurements fused {}, rejected {} (invalid contents); next seq {}; this map-fusion: \
                 resends recognised {}, retries asked {} (sequence gaps, resent later), refused {}",
                m.fused, m.rejected, m.next_seq, m.duplicate, m.retried, m.refused
            ),
            None => writeln!(f, "measurements: no map-fusion heartbeat"),
        }
    }
}

/// Errors of [`read_status`].
#[derive(Debug, thiserror::Error)]
pub enum StatusError {
    /// Invalid domain or iceoryx2 failure.
    #[error(transparent)]
    Ipc(#[from] wtm_ipc::IpcError),
    /// No supervisor status service in the domain.
    #[error("no supervisor is running in domain {domain} ({detail})")]
    NoSupervisor {
        /// Domain.
        domain: String,
        /// iceoryx2's reason.
        detail: String,
    },
    /// The service exists but no status arrived in time.
    #[error("no supervisor status received from domain {domain} within {timeout:?}")]
    Timeout {
        /// Domain.
        domain: String,
        /// How long we waited.
        timeout: Duration,
    },
    /// A status of another layout version.
    #[error("supervisor status version {0}, expected {expected}", expected = SupervisorStatus::VERSION)]
    Version(u32),
    /// A status whose process entry holds a state this build does not know.
    #[error("supervisor status: {0}")]
    UnknownValue(#[from] UnknownValue),
}

/// Converts one wire entry.
pub(crate) fn process_from_wire(p: &SupervisedProcess) -> Result<ProcessStatus, UnknownValue> {
    let n = (p.name_len as usize).min(p.name.len());
    let state = p.supervised_state()?;
    Ok(ProcessStatus {
        name: String::from_utf8_lossy(&p.name[..n]).into_owned(),
        state,
        pid: (p.pid != 0).then_some(p.pid),
        restarts: p.restarts,
        last_exit: (p.last_exit_code >= 0 || p.last_exit_signal > 0).then_some(ExitInfo {
            code: (p.last_exit_code >= 0).then_some(p.last_exit_code),
            signal: (p.last_exit_signal > 0).then_some(p.last_exit_signal),
        }),
        since_heartbeat_ms: (p.since_heartbeat_ns != u64::MAX).then_some(p.since_heartbeat_ns / 1_000_000),
        restart_in_ms: (state == SupervisedState::Backoff).then_some(p.restart_in_ns / 1_000_000),
        heartbeat: (p.has_heartbeat != 0).then(|| HeartbeatFigures::from(&p.heartbeat)),
    })
}

/// A wire enum as its lower-case description (the status JSON's form).
fn serialize_describe<S: serde::Serializer>(state: &SupervisedState, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_str(state.describe())
}

/// [`read_status_with`] with a 2 s timeout.
pub fn read_status(domain: &str) -> Result<StatusReport, StatusError> {
    read_status_with(domain, Duration::from_secs(2))
}

/// Reads the supervisor status of `domain` (waiting up to `timeout` for the supervisor's next
/// publish) and the latest belief (waiting up to `timeout` as well; map-fusion delivers the
/// history sample to a new reader when it next updates its connections). Creates a node
/// `wtm-status` in the domain for the duration of the call; creates no service.
pub fn read_status_with(domain: &str, timeout: Duration) -> Result<StatusReport, StatusError> {
    let config = wtm_ipc::config_for_domain(domain)?;
    let node = wtm_ipc::create_node(&config, "wtm-status", SignalHandlingMode::Disabled)?;
    let q = SUPERVISOR_STATUS.qos;
    let name = ServiceName::new(SUPERVISOR_STATUS.name).map_err(|e| wtm_ipc::IpcError::InvalidName {
        name: SUPERVISOR_STATUS.name.into(),
        detail: format!("{e:?}"),
    })?;
    let service = node
        .service_builder(&name)
        .publish_subscribe::<SupervisorStatus>()
        .history_size(q.history_size)
        .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .max_nodes(q.max_nodes)
        .enable_safe_overflow(q.enable_safe_overflow)
        .open()
        .map_err(|e| StatusError::NoSupervisor { domain: domain.into(), detail: format!("{e:?}") })?;
    let subscriber = wtm_ipc::create_subscriber(&service, &SUPERVISOR_STATUS)?;
    let event = wtm_ipc::open_event(&node, SUPERVISOR_STATUS.name)?;
    let listener = wtm_ipc::create_listener(&event, SUPERVISOR_STATUS.name)?;
    let status = wait_for(timeout, &listener, || {
        subscriber.receive().map_err(|e| wtm_ipc::IpcError::Receive { source: e }).map(|s| s.map(|s| *s))
    })?
    .ok_or_else(|| StatusError::Timeout { domain: domain.into(), timeout })?;
    if !status.is_current_version() {
        return Err(StatusError::Version(status.version));
    }
    let count = (status.count as usize).min(status.processes.len());
    let processes: Vec<ProcessStatus> =
        status.processes[..count].iter().map(process_from_wire).collect::<Result<_, _>>()?;
    let measurements = processes
        .iter()
        .find(|p| p.name == "map-fusion")
        .and_then(|p| p.heartbeat.as_ref())
        .map(MeasurementStatus::from_heartbeat);
    let known = measurements.filter(|m| !m.replaying);
    let belief = read_belief(&node, timeout)?;
    Ok(StatusReport {
        domain: domain.into(),
        supervisor_pid: status.supervisor_pid,
        status_seq: status.seq,
        uptime_ms: status.uptime_ns / 1_000_000,
        stopping: status.stopping != 0,
        total_restarts: status.total_restarts,
        processes,
        belief,
        measurements_fused: known.map(|m| m.fused),
        measurements_rejected: known.map(|m| m.rejected),
        measurements,
    })
}

/// Polls `recv` until it yields a value or `timeout` passes, sleeping on `listener` between
/// tries.
fn wait_for<T>(
    timeout: Duration,
    listener: &iceoryx2::port::listener::Listener<IpcService>,
    mut recv: impl FnMut() -> Result<Option<T>, wtm_ipc::IpcError>,
) -> Result<Option<T>, wtm_ipc::IpcError> {
    let end = Instant::now() + timeout;
    loop {
        if let Some(v) = recv()? {
            return Ok(Some(v));
        }
        let now = Instant::now();
        if now >= end {
            return Ok(None);
        }
        let _ = listener.timed_wait(|_| {}, (end - now).min(Duration::from_millis(50)));
    }
}

fn read_belief(node: &wtm_ipc::IpcNode, timeout: Duration) -> Result<Option<BeliefStatus>, StatusError> {
    let q = BELIEF.qos;
    let Ok(name) = ServiceName::new(BELIEF.name) else { return Ok(None) };
    let Ok(service) = node
        .service_builder(&name)
        .publish_subscribe::<[IpcCell]>()
        .user_header::<BeliefHeader>()
        .history_size(q.history_size)
        .subscriber_max_buffer_size(q.subscriber_max_buffer_size)
        .subscriber_max_borrowed_samples(q.subscriber_max_borrowed_samples)
        .max_publishers(q.max_publishers)
        .max_subscribers(q.max_subscribers)
        .max_nodes(q.max_nodes)
        .enable_safe_overflow(q.enable_safe_overflow)
        .open()
    else {
        return Ok(None);
    };
    // no publisher: nothing will arrive
    if service.dynamic_config().number_of_publishers() == 0 {
        return Ok(None);
    }
    let subscriber = wtm_ipc::belief_subscriber(&service, &BELIEF)?;
    let event = wtm_ipc::open_event(node, BELIEF.name)?;
    let listener = wtm_ipc::create_listener(&event, BELIEF.name)?;
    let status = wait_for(timeout, &listener, || {
        let Some(sample) = subscriber.receive().map_err(|e| wtm_ipc::IpcError::Receive { source: e })? else {
            return Ok(None);
        };
        if wtm_ipc::check_belief(&sample).is_err() {
            return Ok(None);
        }
        let h = *sample.user_header();
        let digest = wtm_belief::fingerprint(wtm_ipc::cells_as_belief(sample.payload()));
        Ok(Some(BeliefStatus {
            seq: h.seq,
            source_measurement_seq: h.source_measurement_seq,
            width: h.width,
            height: h.height,
            predicted: h.predicted != 0,
            fingerprint: wtm_belief::fingerprint_hex(&digest),
        }))
    })?;
    Ok(status)
}
