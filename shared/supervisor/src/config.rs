//! Supervisor options and `config/processes.toml`.

use std::path::{Path, PathBuf};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use super::SupervisorError;

/// Restart policy of one process. Delay before restart `k` (`k` consecutive failures) is
/// `min(initial_backoff * multiplier^(k-1), max_backoff)`; more than `max_restarts` restarts
/// within `window` make the process `FAILED` (not restarted again).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RestartPolicy {
    /// Delay before the first restart.
    pub initial_backoff: Duration,
    /// Growth per consecutive failure (>= 1).
    pub multiplier: f64,
    /// Longest delay.
    pub max_backoff: Duration,
    /// Restarts allowed within `window`.
    pub max_restarts: u32,
    /// Sliding window of `max_restarts`.
    pub window: Duration,
    /// Running this long resets the consecutive-failure count (and so the backoff).
    pub stable_after: Duration,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self {
            initial_backoff: Duration::from_millis(200),
            multiplier: 2.0,
            max_backoff: Duration::from_secs(10),
            max_restarts: 10,
            window: Duration::from_secs(300),
            stable_after: Duration::from_secs(30),
        }
    }
}

impl RestartPolicy {
    /// The delay before a restart after `consecutive_failures` (>= 1) failures in a row.
    pub fn backoff(&self, consecutive_failures: u32) -> Duration {
        let exp = consecutive_failures.saturating_sub(1).min(64) as i32;
        let secs = self.initial_backoff.as_secs_f64() * self.multiplier.powi(exp);
        let max = self.max_backoff.as_secs_f64();
        if secs.is_finite() && secs < max { Duration::from_secs_f64(secs) } else { self.max_backoff }
    }
}

/// One supervised process.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ProcessSpec {
    /// Process name (= its iceoryx2 node name), unique in the set, at most 32 bytes.
    pub name: String,
    /// Executable: a bare name is looked up in [`SupervisorOptions::bin_dir`]; a path with a
    /// `/` is used as is.
    pub program: PathBuf,
    /// Arguments after the common ones (`--domain`, `--heartbeat-ms`, ...).
    pub args: Vec<String>,
    /// Heartbeat period, passed as `--heartbeat-ms`.
    pub heartbeat_period: Duration,
    /// No heartbeat for this long (while running) = hung: SIGKILL and restart.
    pub heartbeat_deadline: Duration,
    /// The first heartbeat must arrive this soon after spawning.
    pub startup_deadline: Duration,
    /// Restart policy.
    pub restart: RestartPolicy,
}

impl ProcessSpec {
    /// A process with default timing (100 ms heartbeat, 2 s deadline, 20 s start-up) and
    /// the default restart policy.
    pub fn new(name: &str, program: impl Into<PathBuf>) -> Self {
        Self {
            name: name.to_string(),
            program: program.into(),
            args: Vec::new(),
            heartbeat_period: Duration::from_millis(100),
            heartbeat_deadline: Duration::from_secs(2),
            startup_deadline: Duration::from_secs(20),
            restart: RestartPolicy::default(),
        }
    }
}

/// Everything the supervisor needs.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SupervisorOptions {
    /// iceoryx2 domain; `None` = a fresh unique one ([`wtm_ipc::unique_domain_name`]).
    pub domain: Option<String>,
    /// The processes, in start order (at most [`wtm_ipc::MAX_SUPERVISED`]).
    pub processes: Vec<ProcessSpec>,
    /// Where bare program names are looked up; `None` = the directory of the current executable.
    pub bin_dir: Option<PathBuf>,
    /// Passed to every process as `--scenario`.
    pub scenario: Option<PathBuf>,
    /// Passed to every process as `--seed`.
    pub seed: Option<u64>,
    /// Passed to every process as `--config`.
    pub config_path: Option<PathBuf>,
    /// SupervisorStatus publish period.
    pub status_period: Duration,
    /// SIGTERM -> SIGKILL grace period at shutdown.
    pub stop_grace: Duration,
    /// At start, how long live nodes of an earlier run may take to die.
    pub stale_wait: Duration,
    /// Longest sleep between child-exit checks.
    pub poll_interval: Duration,
    /// Install the SIGINT/SIGTERM handler ([`wtm_runtime::signals`]); `step` then reports a
    /// termination request and `run_supervisor` stops the set.
    pub handle_signals: bool,
    /// Send the children's stdout/stderr to /dev/null instead of inheriting them.
    pub quiet_children: bool,
    /// Log state changes to stderr.
    pub log: bool,
}

impl Default for SupervisorOptions {
    fn default() -> Self {
        Self {
            domain: None,
            processes: Vec::new(),
            bin_dir: None,
            scenario: None,
            seed: None,
            config_path: None,
            status_period: Duration::from_millis(200),
            stop_grace: Duration::from_secs(3),
            stale_wait: Duration::from_secs(2),
            poll_interval: Duration::from_millis(20),
            handle_signals: true,
            quiet_children: false,
            log: true,
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRoot {
    supervisor: FileSupervisor,
    restart: FileRestart,
    process: Vec<FileProcess>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileSupervisor {
    status_period_ms: u64,
    stop_grace_ms: u64,
    stale_wait_ms: u64,
    poll_ms: u64,
}

#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileRestart {
    initial_backoff_ms: u64,
    multiplier: f64,
    max_backoff_ms: u64,
    max_restarts: u32,
    window_s: u64,
    stable_after_ms: u64,
}

impl From<FileRestart> for RestartPolicy {
    fn from(r: FileRestart) -> Self {
        Self {
            initial_backoff: Duration::from_millis(r.initial_backoff_ms),
            multiplier: r.multiplier,
            max_backoff: Duration::from_millis(r.max_backoff_ms),
            max_restarts: r.max_restarts,
            window: Duration::from_secs(r.window_s),
            stable_after: Duration::from_millis(r.stable_after_ms),
        }
    }
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FileProcess {
    name: String,
    binary: String,
    #[serde(default)]
    args: Vec<String>,
    heartbeat_period_ms: u64,
    heartbeat_deadline_ms: u64,
    startup_deadline_ms: u64,
    restart: Option<FileRestart>,
}

/// The process-set configuration built into the binaries (`config/processes.toml` of the
/// repository), used when no file is given and none is in the working directory.
pub const DEFAULT_PROCESSES_TOML: &str = include_str!("../../../config/processes.toml");

impl SupervisorOptions {
    /// The options of the process set: `file` if given, else `config/processes.toml` if the
    /// working directory has one, else the built-in [`DEFAULT_PROCESSES_TOML`].
    pub fn load(file: Option<&Path>) -> Result<Self, SupervisorError> {
        let local = Path::new("config/processes.toml");
        match file {
            Some(path) => Self::from_config_file(path),
            None if local.is_file() => Self::from_config_file(local),
            None => Self::from_toml_str(DEFAULT_PROCESSES_TOML),
        }
    }

    /// Reads `config/processes.toml` (or another file of that form) and checks it.
    pub fn from_config_file(path: &Path) -> Result<Self, SupervisorError> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| SupervisorError::Config { path: path.to_path_buf(), detail: e.to_string() })?;
        let mut opts = Self::from_toml_str(&text)
            .map_err(|e| SupervisorError::Config { path: path.to_path_buf(), detail: e.to_string() })?;
        opts.config_path = Some(path.to_path_buf());
        Ok(opts)
    }

    /// Parses the TOML text of a process-set file and checks it.
    pub fn from_toml_str(text: &str) -> Result<Self, SupervisorError> {
        let root: FileRoot =
            toml::from_str(text).map_err(|e| SupervisorError::InvalidConfig(e.to_string()))?;
        let default_restart = RestartPolicy::from(root.restart);
        let processes = root
            .process
            .into_iter()
            .map(|p| ProcessSpec {
                name: p.name,
                program: PathBuf::from(p.binary),
                args: p.args,
                heartbeat_period: Duration::from_millis(p.heartbeat_period_ms),
                heartbeat_deadline: Duration::from_millis(p.heartbeat_deadline_ms),
                startup_deadline: Duration::from_millis(p.startup_deadline_ms),
                restart: p.restart.map(RestartPolicy::from).unwrap_or(default_restart),
            })
            .collect();
        let opts = Self {
            processes,
            status_period: Duration::from_millis(root.supervisor.status_period_ms),
            stop_grace: Duration::from_millis(root.supervisor.stop_grace_ms),
            stale_wait: Duration::from_millis(root.supervisor.stale_wait_ms),
            poll_interval: Duration::from_millis(root.supervisor.poll_ms),
            ..Self::default()
        };
        opts.validate()?;
        Ok(opts)
    }

    /// Checks names, counts and timings.
    pub fn validate(&self) -> Result<(), SupervisorError> {
        let bad = |m: String| Err(SupervisorError::InvalidConfig(m));
        if self.processes.len() > wtm_ipc::MAX_SUPERVISED {
            return bad(format!("{} processes, at most {}", self.processes.len(), wtm_ipc::MAX_SUPERVISED));
        }
        if let Some(d) = &self.domain {
            wtm_ipc::validate_domain(d).map_err(|e| SupervisorError::InvalidConfig(e.to_string()))?;
        }
        if self.status_period.is_zero() || self.poll_interval.is_zero() {
            return bad("status_period and poll interval must be > 0".into());
        }
        for (i, p) in self.processes.iter().enumerate() {
            if p.name.is_empty() || p.name.len() > wtm_ipc::MAX_PROCESS_NAME {
                return bad(format!("process {i}: name must be 1..={} bytes", wtm_ipc::MAX_PROCESS_NAME));
            }
            if self.processes[..i].iter().any(|q| q.name == p.name) {
                return bad(format!("process name {:?} used twice", p.name));
            }
            if p.program.as_os_str().is_empty() {
                return bad(format!("{}: empty binary", p.name));
            }
            if p.heartbeat_period.is_zero() || p.heartbeat_deadline <= p.heartbeat_period {
                return bad(format!("{}: need 0 < heartbeat_period < heartbeat_deadline", p.name));
            }
            if p.startup_deadline < p.heartbeat_deadline {
                return bad(format!("{}: startup_deadline must be >= heartbeat_deadline", p.name));
            }
            let r = &p.restart;
            if !(r.multiplier.is_finite() && r.multiplier >= 1.0) {
                return bad(format!("{}: restart multiplier must be finite and >= 1", p.name));
            }
            if r.max_backoff < r.initial_backoff || r.window.is_zero() {
                return bad(format!("{}: need initial_backoff <= max_backoff and window > 0", p.name));
            }
        }
        Ok(())
    }
}
