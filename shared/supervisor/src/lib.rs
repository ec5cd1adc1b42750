//! The supervisor of the onboard process set.
//!
//! [`Supervisor::start`] takes a domain (a fresh unique one by default), cleans what a dead
//! earlier run left in it (iceoryx2's dead-node API, then [`wtm_ipc::remove_domain_resources`];
//! never by deleting files), creates every service of the set (so processes only open them and
//! they survive process restarts), and spawns the processes with `--domain`. [`Supervisor::step`]
//! watches heartbeats and exits: a missed heartbeat deadline means hung (SIGKILL; while a
//! process's last heartbeat says it is starting or replaying, the start-up deadline applies
//! instead); a crashed,
//! exited or hung process is reaped, its dead node is cleaned through iceoryx2, and it is
//! restarted with exponential backoff until its restart limit. Every state change is logged to
//! stderr (`[<monotonic s>] supervisor[pid]: ...`) and published as
//! [`wtm_ipc::SupervisorStatus`] (read by [`read_status`]). [`Supervisor::stop`] (or SIGINT /
//! SIGTERM under [`run_supervisor`]) sends SIGTERM, then SIGKILL after the grace period, and
//! removes every resource of the domain.
//!
//! Children are started in their own process group (a terminal's Ctrl-C reaches only the
//! supervisor, which then stops them in order) with `PR_SET_PDEATHSIG = SIGKILL`: if the
//! supervisor is killed, its children die too and the next start finds only dead nodes. The
//! death signal is tied to the *thread* that spawned the child: call [`Supervisor::start`] and
//! [`Supervisor::step`] from a thread that outlives the set (the main thread in `launch`).
//!
//! ```ignore
//! let mut sup = Supervisor::start(SupervisorOptions::from_config_file("config/processes.toml".as_ref())?)?;
//! while !sup.step(Duration::from_millis(100))?.termination_requested { /* inject, wait, ... */ }
//! let report = sup.stop()?;
//! ```

pub mod config;
pub mod status;
pub mod sweep;

use std::collections::VecDeque;
use std::fmt;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use serde::Serialize;
use wtm_ipc::{
    BELIEF, BeliefService, COPTER_PLAN, CopterMeasurement, CopterPlan, EventService, HEARTBEAT, Heartbeat,
    IpcError, IpcNode, IpcService, MEASUREMENT_ACK, MEASUREMENTS, MeasurementAck, PREDICTED_BELIEF,
    ProcessState, ROVER_PATH, RoverPath, SUPERVISOR_STATUS, SupervisedProcess, SupervisorStatus,
    TypedPublisher, TypedService, TypedSubscriber,
};

pub use config::{DEFAULT_PROCESSES_TOML, ProcessSpec, RestartPolicy, SupervisorOptions};
pub use status::{
    BeliefStatus, ExitInfo, HeartbeatFigures, MeasurementStatus, ProcessStatus, SetStatus, StatusError,
    StatusReport, read_status, read_status_with,
};
/// A supervised process's state: the wire enum of the status payload, re-exported for the
/// supervisor's users.
pub use wtm_ipc::SupervisedState;

const WHO: &str = "supervisor";
/// Node name of the supervisor.
pub const SUPERVISOR_NODE: &str = "wtm-supervisor";

/// Errors of the supervisor.
#[derive(Debug, thiserror::Error)]
pub enum SupervisorError {
    /// The process-set file could not be read or parsed.
    #[error("config {path}: {detail}")]
    Config {
        /// File.
        path: PathBuf,
        /// Reason.
        detail: String,
    },
    /// Invalid options.
    #[error("invalid process-set configuration: {0}")]
    InvalidConfig(String),
    /// An iceoryx2 operation failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Installing the signal handler failed.
    #[error(transparent)]
    Signal(#[from] wtm_runtime::signals::SignalError),
    /// A process's executable does not exist.
    #[error("{name}: executable {path} not found")]
    MissingBinary {
        /// Process name.
        name: String,
        /// Path looked for.
        path: PathBuf,
    },
    /// The directory of the current executable could not be found.
    #[error("cannot locate the current executable: {0}")]
    CurrentExe(#[source] std::io::Error),
    /// Spawning a process failed.
    #[error("cannot spawn {name} ({path}): {source}")]
    Spawn {
        /// Process name.
        name: String,
        /// Executable.
        path: PathBuf,
        /// OS error.
        #[source]
        source: std::io::Error,
    },
    /// The domain still has live nodes of another run (another supervisor?).
    #[error("domain {domain} is in use by live node(s): {nodes}")]
    DomainInUse {
        /// Domain.
        domain: String,
        /// `name(pid)` of the live nodes.
        nodes: String,
    },
    /// After stopping every process the domain still had live nodes (e.g. a node of the
    /// caller's own), so its resources were not removed.
    #[error("domain {domain} not cleaned: {detail}")]
    NotClean {
        /// Domain.
        domain: String,
        /// Reason.
        detail: String,
    },
}

/// Something that happened during [`Supervisor::step`] (also logged).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub enum SupervisorEvent {
    /// A process was spawned.
    Spawned {
        /// Name.
        name: String,
        /// pid.
        pid: u32,
        /// 0 for the first start, else the restart number.
        restart: u32,
    },
    /// Its first heartbeat arrived.
    Running {
        /// Name.
        name: String,
        /// pid.
        pid: u32,
    },
    /// Its heartbeat deadline passed; it was SIGKILLed.
    MissedDeadline {
        /// Name.
        name: String,
        /// pid.
        pid: u32,
        /// Time since the last heartbeat (or since the spawn), ms.
        silent_ms: u64,
    },
    /// It died.
    Died {
        /// Name.
        name: String,
        /// pid.
        pid: u32,
        /// How.
        exit: ExitInfo,
    },
    /// Dead nodes cleaned through iceoryx2 after a death.
    CleanedDeadNodes {
        /// Count.
        count: usize,
    },
    /// A restart is scheduled.
    RestartScheduled {
        /// Name.
        name: String,
        /// Delay, ms.
        delay_ms: u64,
    },
    /// Restart limit reached: not restarted again.
    GaveUp {
        /// Name.
        name: String,
        /// Restarts within the window.
        restarts: u32,
    },
}

impl fmt::Display for SupervisorEvent {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Spawned { name, pid, restart: 0 } => write!(f, "{name}[{pid}] starting"),
            Self::Spawned { name, pid, restart } => write!(f, "{name}[{pid}] starting (restart {restart})"),
            Self::Running { name, pid } => write!(f, "{name}[{pid}] running"),
            Self::MissedDeadline { name, pid, silent_ms } => {
                write!(f, "{name}[{pid}] missed-deadline: no heartbeat for {silent_ms} ms, sending SIGKILL")
            }
            Self::Died { name, pid, exit } => match exit.signal {
                Some(_) => write!(f, "{name}[{pid}] crashed ({exit})"),
                None => write!(f, "{name}[{pid}] exited ({exit})"),
            },
            Self::CleanedDeadNodes { count } => write!(f, "cleaned {count} dead node(s) through iceoryx2"),
            Self::RestartScheduled { name, delay_ms } => write!(f, "{name} restarting in {delay_ms}ms"),
            Self::GaveUp { name, restarts } => {
                write!(f, "{name} failed: {restarts} restarts within the window, giving up")
            }
        }
    }
}

/// What one [`Supervisor::step`] saw.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct StepOutcome {
    /// Events, in order.
    pub events: Vec<SupervisorEvent>,
    /// SIGINT/SIGTERM arrived (the caller should [`Supervisor::stop`]).
    pub termination_requested: bool,
}

/// What the start-up cleanup of the domain found ([`Supervisor::stale_cleanup`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct StaleCleanup {
    /// Dead nodes of an earlier run removed through iceoryx2.
    pub dead_nodes_cleaned: usize,
    /// Orphan services force-removed.
    pub services_removed: usize,
    /// Whether the persistent node-counter segment was removed.
    pub global_mgmt_removed: bool,
}

/// What [`Supervisor::stop`] did.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ShutdownReport {
    /// Domain.
    pub domain: String,
    /// The set just before the last process was stopped.
    pub final_status: SetStatus,
    /// Processes that exited after SIGTERM.
    pub terminated: Vec<String>,
    /// Processes that needed SIGKILL after the grace period.
    pub killed: Vec<String>,
    /// Dead nodes cleaned at the end.
    pub dead_nodes_cleaned: usize,
    /// Orphan services removed at the end.
    pub services_removed: usize,
    /// Files of the domain still in /dev/shm afterwards (should be empty).
    pub leftover_shm_files: Vec<String>,
}

/// Why [`run_supervisor`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum StopReason {
    /// SIGINT/SIGTERM.
    TerminationRequested,
    /// Every process reached its restart limit.
    AllFailed,
}

/// What [`run_supervisor`] returns.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SupervisorReport {
    /// Why it stopped.
    pub reason: StopReason,
    /// The shutdown.
    pub shutdown: ShutdownReport,
}

/// Starts the set, supervises it until SIGINT/SIGTERM (or until every process has failed),
/// stops it and cleans the domain.
pub fn run_supervisor(opts: SupervisorOptions) -> Result<SupervisorReport, SupervisorError> {
    serve(opts, |_| {})
}

/// [`run_supervisor`], calling `started` with the domain's name once the set is started (so
/// a caller can tell its clients where to connect). A fresh domain (no `opts.domain`) has its
/// state on disk removed after the stop; a named domain keeps it, so the next set started in
/// it continues from the belief fused so far.
pub fn serve(
    mut opts: SupervisorOptions,
    started: impl FnOnce(&str),
) -> Result<SupervisorReport, SupervisorError> {
    opts.handle_signals = true;
    let fresh = opts.domain.is_none();
    let mut sup = Supervisor::start(opts)?;
    let domain = sup.domain().to_string();
    started(&domain);
    let reason = loop {
        let outcome = sup.step(Duration::from_millis(200))?;
        if outcome.termination_requested {
            break StopReason::TerminationRequested;
        }
        if !sup.procs.is_empty() && sup.procs.iter().all(|p| p.state == SupervisedState::Failed) {
            break StopReason::AllFailed;
        }
    };
    let shutdown = sup.stop()?;
    if fresh {
        let _ = std::fs::remove_dir_all(wtm_ipc::domain_state_dir(&domain));
    }
    Ok(SupervisorReport { reason, shutdown })
}

struct Managed {
    spec: ProcessSpec,
    program: PathBuf,
    child: Option<Child>,
    state: SupervisedState,
    pid: u32,
    restarts: u32,
    restart_times: VecDeque<Instant>,
    consecutive_failures: u32,
    spawned_at: Instant,
    last_heartbeat_at: Option<Instant>,
    heartbeat: Option<Heartbeat>,
    restart_at: Option<Instant>,
    last_exit: Option<ExitInfo>,
}

/// Ports and services the supervisor holds; dropped (ports first) before the domain cleanup.
struct Ports {
    status_publisher: TypedPublisher<SupervisorStatus>,
    status_notifier: Notifier<IpcService>,
    heartbeat_subscriber: TypedSubscriber<Heartbeat>,
    heartbeat_listener: Listener<IpcService>,
    _status: TypedService<SupervisorStatus>,
    _belief: BeliefService,
    _predicted: BeliefService,
    _measurements: TypedService<CopterMeasurement>,
    _ack: TypedService<MeasurementAck>,
    _rover_path: TypedService<RoverPath>,
    _copter_plan: TypedService<CopterPlan>,
    _heartbeat: TypedService<Heartbeat>,
    _events: Vec<EventService>,
    _node: IpcNode,
}

impl Ports {
    fn create(config: &wtm_ipc::Config) -> Result<Self, IpcError> {
        let node = wtm_ipc::create_node(config, SUPERVISOR_NODE, SignalHandlingMode::Disabled)?;
        // The node created the domain's node-counter segment 0666; make it owner-only before
        // any process starts.
        wtm_ipc::restrict_global_mgmt(config)?;
        let belief = wtm_ipc::open_belief_service(&node, &BELIEF)?;
        let predicted = wtm_ipc::open_belief_service(&node, &PREDICTED_BELIEF)?;
        let measurements = wtm_ipc::open_service::<CopterMeasurement>(&node, &MEASUREMENTS)?;
        let ack = wtm_ipc::open_service::<MeasurementAck>(&node, &MEASUREMENT_ACK)?;
        let rover_path = wtm_ipc::open_service::<RoverPath>(&node, &ROVER_PATH)?;
        let copter_plan = wtm_ipc::open_service::<CopterPlan>(&node, &COPTER_PLAN)?;
        let heartbeat = wtm_ipc::open_service::<Heartbeat>(&node, &HEARTBEAT)?;
        let status = wtm_ipc::open_service::<SupervisorStatus>(&node, &SUPERVISOR_STATUS)?;
        let mut events = Vec::new();
        for spec in wtm_ipc::ALL_SERVICES.iter().chain([&SUPERVISOR_STATUS]) {
            events.push(wtm_ipc::open_event(&node, spec.name)?);
        }
        let heartbeat_event = wtm_ipc::open_event(&node, HEARTBEAT.name)?;
        let status_event = wtm_ipc::open_event(&node, SUPERVISOR_STATUS.name)?;
        Ok(Self {
            status_publisher: wtm_ipc::create_publisher(&status, &SUPERVISOR_STATUS)?,
            status_notifier: wtm_ipc::create_notifier(&status_event, SUPERVISOR_STATUS.name)?,
            heartbeat_subscriber: wtm_ipc::create_subscriber(&heartbeat, &HEARTBEAT)?,
            heartbeat_listener: wtm_ipc::create_listener(&heartbeat_event, HEARTBEAT.name)?,
            _status: status,
            _belief: belief,
            _predicted: predicted,
            _measurements: measurements,
            _ack: ack,
            _rover_path: rover_path,
            _copter_plan: copter_plan,
            _heartbeat: heartbeat,
            _events: events,
            _node: node,
        })
    }
}

/// A running process set. Dropping it without [`Supervisor::stop`] SIGKILLs the processes
/// and cleans the domain (best effort).
pub struct Supervisor {
    ports: Option<Ports>,
    config: wtm_ipc::Config,
    domain: String,
    opts: SupervisorOptions,
    procs: Vec<Managed>,
    started: Instant,
    status_seq: u64,
    last_status: Option<Instant>,
    status_dirty: bool,
    stale: StaleCleanup,
    stopping: bool,
    finished: bool,
}

impl fmt::Debug for Supervisor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Supervisor").field("domain", &self.domain).field("status", &self.status()).finish()
    }
}

fn ms(d: Duration) -> u64 {
    u64::try_from(d.as_millis()).unwrap_or(u64::MAX)
}

fn exit_info(status: ExitStatus) -> ExitInfo {
    ExitInfo { code: status.code(), signal: status.signal() }
}

impl Supervisor {
    /// Cleans stale state of the domain, creates the services and spawns every process.
    pub fn start(opts: SupervisorOptions) -> Result<Self, SupervisorError> {
        Self::start_with(opts, |_| Ok::<(), SupervisorError>(())).map(|(sup, ())| sup)
    }

    /// [`Supervisor::start`], calling `before_spawn` with the domain once its services exist
    /// and before any process runs, and returning what it made with the supervisor.
    ///
    /// A reader that must see every sample of a service with little history (the launcher's
    /// rover-path record) connects there: a reader that connects after the processes start
    /// can miss what they publish first. If `before_spawn` fails, no process was started and
    /// the domain is cleaned when the supervisor is dropped.
    pub fn start_with<T, E: From<SupervisorError>>(
        opts: SupervisorOptions,
        before_spawn: impl FnOnce(&str) -> Result<T, E>,
    ) -> Result<(Self, T), E> {
        let mut sup = Self::prepare(opts)?;
        let made = before_spawn(&sup.domain)?;
        let mut events = Vec::new();
        for i in 0..sup.procs.len() {
            sup.spawn(i, &mut events)?;
        }
        sup.publish_status();
        Ok((sup, made))
    }

    /// Everything of [`Supervisor::start`] but spawning the processes.
    fn prepare(opts: SupervisorOptions) -> Result<Self, SupervisorError> {
        opts.validate()?;
        if opts.handle_signals {
            wtm_runtime::signals::install_termination_handler()?;
        }
        let bin_dir = match &opts.bin_dir {
            Some(d) => d.clone(),
            None => std::env::current_exe()
                .map_err(SupervisorError::CurrentExe)?
                .parent()
                .map(PathBuf::from)
                .unwrap_or_default(),
        };
        let mut procs = Vec::with_capacity(opts.processes.len());
        for spec in &opts.processes {
            let program = if spec.program.components().count() > 1 {
                spec.program.clone()
            } else {
                bin_dir.join(&spec.program)
            };
            if !program.is_file() {
                return Err(SupervisorError::MissingBinary { name: spec.name.clone(), path: program });
            }
            procs.push(Managed {
                spec: spec.clone(),
                program,
                child: None,
                state: SupervisedState::Stopped,
                pid: 0,
                restarts: 0,
                restart_times: VecDeque::new(),
                consecutive_failures: 0,
                spawned_at: Instant::now(),
                last_heartbeat_at: None,
                heartbeat: None,
                restart_at: None,
                last_exit: None,
            });
        }
        let domain = opts.domain.clone().unwrap_or_else(wtm_ipc::unique_domain_name);
        let config = wtm_ipc::config_for_domain(&domain)?;
        let log = opts.log;
        if log {
            wtm_runtime::wtm_log!(WHO, "domain {domain}: {} process(es)", procs.len());
        }
        let stale = clean_stale(&domain, &config, opts.stale_wait)?;
        if log && (stale.dead_nodes_cleaned > 0 || stale.services_removed > 0) {
            wtm_runtime::wtm_log!(
                WHO,
                "cleaned stale state of an earlier run: {} dead node(s), {} orphan service(s)",
                stale.dead_nodes_cleaned,
                stale.services_removed
            );
        }
        let ports = Ports::create(&config)?;
        Ok(Self {
            ports: Some(ports),
            config,
            domain,
            opts,
            procs,
            started: Instant::now(),
            status_seq: 0,
            last_status: None,
            status_dirty: true,
            stale,
            stopping: false,
            finished: false,
        })
    }

    /// The domain.
    pub fn domain(&self) -> &str {
        &self.domain
    }

    /// The domain's iceoryx2 config.
    pub fn config(&self) -> &wtm_ipc::Config {
        &self.config
    }

    /// What the start-up cleanup removed.
    pub fn stale_cleanup(&self) -> StaleCleanup {
        self.stale
    }

    /// Supervises for `timeout`: handles heartbeats (sleeping on the heartbeat event between
    /// them, at most `poll_interval` at a time to notice exits), deadlines, exits and due
    /// restarts. Returns early when SIGINT/SIGTERM arrived.
    pub fn step(&mut self, timeout: Duration) -> Result<StepOutcome, SupervisorError> {
        let end = Instant::now() + timeout;
        let mut out = StepOutcome::default();
        loop {
            self.supervise_once(&mut out.events)?;
            if self.opts.handle_signals && wtm_runtime::signals::termination_requested() {
                out.termination_requested = true;
                return Ok(out);
            }
            let now = Instant::now();
            if now >= end {
                return Ok(out);
            }
            let mut wait = (end - now).min(self.opts.poll_interval);
            for p in &self.procs {
                if let Some(at) = p.restart_at {
                    wait = wait.min(at.saturating_duration_since(now));
                }
            }
            if let Some(ports) = &self.ports {
                let _ = ports.heartbeat_listener.timed_wait(|_| {}, wait.max(Duration::from_millis(1)));
            }
        }
    }

    /// Steps until `pred(status)` holds or `timeout` passes; returns whether it held.
    pub fn wait_until(
        &mut self,
        timeout: Duration,
        mut pred: impl FnMut(&SetStatus) -> bool,
    ) -> Result<bool, SupervisorError> {
        let end = Instant::now() + timeout;
        loop {
            if pred(&self.status()) {
                return Ok(true);
            }
            let now = Instant::now();
            if now >= end {
                return Ok(false);
            }
            if self.step((end - now).min(Duration::from_millis(20)))?.termination_requested {
                return Ok(pred(&self.status()));
            }
        }
    }

    /// The set as the supervisor sees it now.
    pub fn status(&self) -> SetStatus {
        let now = Instant::now();
        SetStatus {
            domain: self.domain.clone(),
            uptime_ms: ms(now - self.started),
            total_restarts: self.procs.iter().map(|p| u64::from(p.restarts)).sum(),
            stopping: self.stopping,
            processes: self
                .procs
                .iter()
                .map(|p| ProcessStatus {
                    name: p.spec.name.clone(),
                    state: p.state,
                    pid: (p.pid != 0).then_some(p.pid),
                    restarts: p.restarts,
                    last_exit: p.last_exit,
                    since_heartbeat_ms: p.last_heartbeat_at.map(|t| ms(now - t)),
                    restart_in_ms: p.restart_at.map(|t| ms(t.saturating_duration_since(now))),
                    heartbeat: p.heartbeat.as_ref().map(HeartbeatFigures::from),
                })
                .collect(),
        }
    }

    /// Stops every process (SIGTERM, SIGKILL after the grace period), drops the supervisor's
    /// ports and removes every resource of the domain.
    pub fn stop(mut self) -> Result<ShutdownReport, SupervisorError> {
        self.stopping = true;
        let final_status = self.status();
        if self.opts.log {
            wtm_runtime::wtm_log!(WHO, "stopping {} process(es)", self.procs.len());
        }
        for p in &mut self.procs {
            p.restart_at = None;
            if p.child.is_some() {
                // SAFETY: plain kill(2) on our own child's pid.
                unsafe { libc::kill(p.pid as libc::pid_t, libc::SIGTERM) };
                p.state = SupervisedState::Stopping;
            } else {
                p.state = SupervisedState::Stopped;
            }
        }
        self.status_dirty = true;
        self.publish_status();
        let mut terminated = Vec::new();
        let mut killed = Vec::new();
        let end = Instant::now() + self.opts.stop_grace;
        loop {
            let mut alive = 0;
            for p in &mut self.procs {
                if let Some(child) = &mut p.child {
                    match child.try_wait() {
                        Ok(Some(st)) => {
                            p.last_exit = Some(exit_info(st));
                            p.child = None;
                            p.state = SupervisedState::Stopped;
                            terminated.push(p.spec.name.clone());
                            if self.opts.log {
                                wtm_runtime::wtm_log!(
                                    WHO,
                                    "{}[{}] stopped ({})",
                                    p.spec.name,
                                    p.pid,
                                    exit_info(st)
                                );
                            }
                            p.pid = 0;
                        }
                        _ => alive += 1,
                    }
                }
            }
            if alive == 0 || Instant::now() >= end {
                break;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        for p in &mut self.procs {
            if let Some(mut child) = p.child.take() {
                let _ = child.kill();
                let st = child.wait().ok();
                p.last_exit = st.map(exit_info);
                p.state = SupervisedState::Stopped;
                killed.push(p.spec.name.clone());
                if self.opts.log {
                    wtm_runtime::wtm_log!(
                        WHO,
                        "{}[{}] stopped (SIGKILL after {} ms grace)",
                        p.spec.name,
                        p.pid,
                        ms(self.opts.stop_grace)
                    );
                }
                p.pid = 0;
            }
        }
        self.ports = None;
        self.finished = true;
        let cleanup = wtm_ipc::remove_domain_resources(&self.config);
        let leftover_shm_files = domain_shm_files(&self.domain);
        match cleanup {
            Ok(c) => {
                if self.opts.log {
                    wtm_runtime::wtm_log!(
                        WHO,
                        "stopped; domain {} cleaned ({} dead node(s), {} orphan service(s), {} stale node file(s)); {} file(s) left",
                        self.domain,
                        c.dead_nodes_cleaned,
                        c.services_removed,
                        c.stale_node_files_removed,
                        leftover_shm_files.len()
                    );
                }
                Ok(ShutdownReport {
                    domain: self.domain.clone(),
                    final_status,
                    terminated,
                    killed,
                    dead_nodes_cleaned: c.dead_nodes_cleaned,
                    services_removed: c.services_removed,
                    leftover_shm_files,
                })
            }
            Err(e) => Err(SupervisorError::NotClean { domain: self.domain.clone(), detail: e.to_string() }),
        }
    }

    fn log_event(&self, e: &SupervisorEvent) {
        if self.opts.log {
            wtm_runtime::wtm_log!(WHO, "{e}");
        }
    }

    fn push(&mut self, events: &mut Vec<SupervisorEvent>, e: SupervisorEvent) {
        self.log_event(&e);
        self.status_dirty = true;
        events.push(e);
    }

    fn spawn(&mut self, i: usize, events: &mut Vec<SupervisorEvent>) -> Result<(), SupervisorError> {
        let p = &self.procs[i];
        let mut cmd = Command::new(&p.program);
        cmd.arg("--domain")
            .arg(&self.domain)
            .arg("--heartbeat-ms")
            .arg(ms(p.spec.heartbeat_period).max(1).to_string());
        if let Some(s) = &self.opts.scenario {
            cmd.arg("--scenario").arg(s);
        }
        if let Some(s) = self.opts.seed {
            cmd.arg("--seed").arg(s.to_string());
        }
        if let Some(c) = &self.opts.config_path {
            cmd.arg("--config").arg(c);
        }
        cmd.args(&p.spec.args).stdin(Stdio::null());
        if self.opts.quiet_children {
            cmd.stdout(Stdio::null()).stderr(Stdio::null());
        }
        // SAFETY: getpid is async-signal-safe; the closure below only calls async-signal-safe
        // functions (setpgid, prctl, getppid, _exit) between fork and exec.
        let parent = unsafe { libc::getpid() };
        unsafe {
            cmd.pre_exec(move || {
                libc::setpgid(0, 0);
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL as libc::c_ulong, 0, 0, 0);
                if libc::getppid() != parent {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
        let child = cmd.spawn().map_err(|source| SupervisorError::Spawn {
            name: p.spec.name.clone(),
            path: p.program.clone(),
            source,
        })?;
        let pid = child.id();
        let restart = p.restarts;
        let name = p.spec.name.clone();
        let p = &mut self.procs[i];
        p.child = Some(child);
        p.pid = pid;
        p.state = SupervisedState::Starting;
        p.spawned_at = Instant::now();
        p.last_heartbeat_at = None;
        p.restart_at = None;
        self.push(events, SupervisorEvent::Spawned { name, pid, restart });
        Ok(())
    }

    fn supervise_once(&mut self, events: &mut Vec<SupervisorEvent>) -> Result<(), SupervisorError> {
        self.drain_heartbeats(events)?;
        let now = Instant::now();
        for i in 0..self.procs.len() {
            // exits
            let exited = match self.procs[i].child.as_mut().map(Child::try_wait) {
                Some(Ok(Some(st))) => Some(exit_info(st)),
                _ => None,
            };
            if let Some(exit) = exited {
                self.on_death(i, exit, events)?;
                continue;
            }
            // deadlines
            let p = &self.procs[i];
            // A process that says it is still starting (map-fusion replaying its journal)
            // has the start-up deadline; once it is idle or busy, the heartbeat deadline.
            let starting = p.heartbeat.is_some_and(|h| {
                matches!(h.process_state(), Ok(ProcessState::Starting | ProcessState::Replaying))
            });
            let deadline = if starting { p.spec.startup_deadline } else { p.spec.heartbeat_deadline };
            let silent = match (p.state, p.last_heartbeat_at) {
                (SupervisedState::Running, Some(t)) if now - t > deadline => Some(now - t),
                (SupervisedState::Starting, _) if now - p.spawned_at > p.spec.startup_deadline => {
                    Some(now - p.spawned_at)
                }
                _ => None,
            };
            if let Some(silent) = silent {
                let (name, pid) = (p.spec.name.clone(), p.pid);
                self.push(events, SupervisorEvent::MissedDeadline { name, pid, silent_ms: ms(silent) });
                let exit = match self.procs[i].child.as_mut() {
                    Some(child) => {
                        let _ = child.kill(); // SIGKILL, also ends a SIGSTOPped process
                        child
                            .wait()
                            .map(exit_info)
                            .unwrap_or(ExitInfo { code: None, signal: Some(libc::SIGKILL) })
                    }
                    None => ExitInfo { code: None, signal: Some(libc::SIGKILL) },
                };
                self.on_death(i, exit, events)?;
                continue;
            }
            // due restarts
            if self.procs[i].state == SupervisedState::Backoff
                && self.procs[i].restart_at.is_some_and(|t| t <= now)
                && !self.stopping
            {
                let p = &mut self.procs[i];
                p.restarts += 1;
                p.restart_times.push_back(now);
                if let Err(e) = self.spawn(i, events) {
                    // an executable that vanished: count it as a failed start
                    if self.opts.log {
                        wtm_runtime::wtm_log!(WHO, "{e}");
                    }
                    self.schedule_restart(i, events);
                }
            }
        }
        let due = self.last_status.is_none_or(|t| now - t >= self.opts.status_period);
        if self.status_dirty || due {
            self.publish_status();
        }
        Ok(())
    }

    fn drain_heartbeats(&mut self, events: &mut Vec<SupervisorEvent>) -> Result<(), SupervisorError> {
        let Some(ports) = &self.ports else { return Ok(()) };
        let _ = ports.heartbeat_listener.try_wait(|_| {});
        let mut received: Vec<Heartbeat> = Vec::new();
        while let Some(sample) =
            ports.heartbeat_subscriber.receive().map_err(|e| IpcError::Receive { source: e })?
        {
            if sample.version == Heartbeat::VERSION {
                received.push(*sample);
            }
        }
        let now = Instant::now();
        for hb in received {
            let Some(i) = self.procs.iter().position(|p| p.pid != 0 && p.pid == hb.pid) else { continue };
            let p = &mut self.procs[i];
            p.last_heartbeat_at = Some(now);
            p.heartbeat = Some(hb);
            if p.state == SupervisedState::Starting {
                p.state = SupervisedState::Running;
                let (name, pid) = (p.spec.name.clone(), p.pid);
                self.push(events, SupervisorEvent::Running { name, pid });
            }
        }
        Ok(())
    }

    fn on_death(
        &mut self,
        i: usize,
        exit: ExitInfo,
        events: &mut Vec<SupervisorEvent>,
    ) -> Result<(), SupervisorError> {
        let p = &mut self.procs[i];
        p.child = None;
        p.last_exit = Some(exit);
        let (name, pid) = (p.spec.name.clone(), p.pid);
        p.pid = 0;
        if p.last_heartbeat_at.is_some_and(|t| t - p.spawned_at >= p.spec.restart.stable_after) {
            p.consecutive_failures = 0;
        }
        self.push(events, SupervisorEvent::Died { name, pid, exit });
        let count = wtm_ipc::cleanup_dead_nodes(&self.config)?;
        if count > 0 {
            self.push(events, SupervisorEvent::CleanedDeadNodes { count });
        }
        self.schedule_restart(i, events);
        Ok(())
    }

    fn schedule_restart(&mut self, i: usize, events: &mut Vec<SupervisorEvent>) {
        let now = Instant::now();
        let p = &mut self.procs[i];
        let window = p.spec.restart.window;
        while p.restart_times.front().is_some_and(|t| now - *t > window) {
            p.restart_times.pop_front();
        }
        let in_window = p.restart_times.len() as u32;
        if self.stopping {
            p.state = SupervisedState::Stopped;
            return;
        }
        if in_window >= p.spec.restart.max_restarts {
            p.state = SupervisedState::Failed;
            p.restart_at = None;
            let name = p.spec.name.clone();
            self.push(events, SupervisorEvent::GaveUp { name, restarts: in_window });
            return;
        }
        p.consecutive_failures += 1;
        let delay = p.spec.restart.backoff(p.consecutive_failures);
        p.state = SupervisedState::Backoff;
        p.restart_at = Some(now + delay);
        let name = p.spec.name.clone();
        self.push(events, SupervisorEvent::RestartScheduled { name, delay_ms: ms(delay) });
    }

    fn publish_status(&mut self) {
        let Some(ports) = &self.ports else { return };
        let now = Instant::now();
        self.status_seq += 1;
        let mut s = SupervisorStatus {
            version: SupervisorStatus::VERSION,
            count: self.procs.len().min(wtm_ipc::MAX_SUPERVISED) as u32,
            seq: self.status_seq,
            uptime_ns: u64::try_from((now - self.started).as_nanos()).unwrap_or(u64::MAX),
            supervisor_pid: std::process::id(),
            stopping: u32::from(self.stopping),
            total_restarts: self.procs.iter().map(|p| u64::from(p.restarts)).sum(),
            ..SupervisorStatus::default()
        };
        for (i, (dst, p)) in s.processes.iter_mut().zip(&self.procs).enumerate() {
            let name = p.spec.name.as_bytes();
            let n = name.len().min(dst.name.len());
            dst.name[..n].copy_from_slice(&name[..n]);
            *dst = SupervisedProcess {
                index: i as u32,
                state: p.state.wire(),
                pid: p.pid,
                restarts: p.restarts,
                last_exit_code: p.last_exit.and_then(|e| e.code).unwrap_or(-1),
                last_exit_signal: p.last_exit.and_then(|e| e.signal).unwrap_or(0),
                since_heartbeat_ns: p
                    .last_heartbeat_at
                    .map(|t| u64::try_from((now - t).as_nanos()).unwrap_or(u64::MAX))
                    .unwrap_or(u64::MAX),
                restart_in_ns: p
                    .restart_at
                    .map(|t| u64::try_from(t.saturating_duration_since(now).as_nanos()).unwrap_or(u64::MAX))
                    .unwrap_or(0),
                has_heartbeat: u32::from(p.heartbeat.is_some()),
                name_len: n as u32,
                name: dst.name,
                heartbeat: p.heartbeat.unwrap_or_default(),
            };
        }
        if ports.status_publisher.send_copy(s).is_ok() {
            let _ = ports.status_notifier.notify();
        }
        self.last_status = Some(now);
        self.status_dirty = false;
    }
}

impl Drop for Supervisor {
    fn drop(&mut self) {
        if self.finished {
            return;
        }
        for p in &mut self.procs {
            if let Some(mut child) = p.child.take() {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
        self.ports = None;
        let _ = wtm_ipc::remove_domain_resources(&self.config);
    }
}

/// Start-up cleanup: waits (up to `wait`) for live nodes of an earlier run to die, cleans the
/// dead ones through iceoryx2, then removes orphan services and the node-counter segment.
fn clean_stale(
    domain: &str,
    config: &wtm_ipc::Config,
    wait: Duration,
) -> Result<StaleCleanup, SupervisorError> {
    let end = Instant::now() + wait;
    let mut dead = 0;
    loop {
        dead += wtm_ipc::cleanup_dead_nodes(config)?;
        let alive = wtm_ipc::live_nodes(config)?;
        if alive.is_empty() {
            // A short-lived reader (`wheretomap status` polled in a loop, a client waiting for
            // the set to come up) can create its node between the listing above and the
            // check inside `remove_domain_resources`; that is a retry, not a busy domain.
            match wtm_ipc::remove_domain_resources(config) {
                Ok(c) => {
                    return Ok(StaleCleanup {
                        dead_nodes_cleaned: dead + c.dead_nodes_cleaned,
                        services_removed: c.services_removed,
                        global_mgmt_removed: c.global_mgmt_removed,
                    });
                }
                Err(wtm_ipc::IpcError::DomainInUse { .. }) if Instant::now() < end => {}
                Err(e) => return Err(e.into()),
            }
        } else if Instant::now() >= end {
            let nodes = alive.iter().map(|n| format!("{}({})", n.name, n.pid)).collect::<Vec<_>>().join(", ");
            return Err(SupervisorError::DomainInUse { domain: domain.into(), nodes });
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Files in `/dev/shm` whose name starts with `<domain>_` (read-only listing, for reports
/// and tests).
pub fn domain_shm_files(domain: &str) -> Vec<String> {
    let prefix = format!("{domain}_");
    let Ok(rd) = std::fs::read_dir("/dev/shm") else { return Vec::new() };
    rd.flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&prefix))
        .map(|e| e.path().display().to_string())
        .collect()
}

/// (path, mode) of every file whose name starts with `prefix` under /dev/shm and
/// /tmp/iceoryx2 (recursively; read-only listing, for reports and tests).
pub fn domain_files(prefix: &str) -> Vec<(String, u32)> {
    let mut out = Vec::new();
    for root in ["/dev/shm", "/tmp/iceoryx2"] {
        walk(std::path::Path::new(root), prefix, &mut out);
    }
    out
}

fn walk(dir: &std::path::Path, prefix: &str, out: &mut Vec<(String, u32)>) {
    let Ok(rd) = std::fs::read_dir(dir) else { return };
    for e in rd.flatten() {
        let p = e.path();
        if p.is_dir() {
            walk(&p, prefix, out);
        } else if e.file_name().to_string_lossy().starts_with(prefix) {
            let mode = e
                .metadata()
                .map(|m| std::os::unix::fs::PermissionsExt::mode(&m.permissions()) & 0o777)
                .unwrap_or(0);
            out.push((p.display().to_string(), mode));
        }
    }
}
