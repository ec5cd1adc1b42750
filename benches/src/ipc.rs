//! `wheretomap bench ipc [--json FILE] [--quick]`: what the shared-memory transport costs.
//!
//! Three figures, each as p50 / p99 / max over a number of samples (fewer with `--quick`):
//!
//! 1. **End to end, on a running set** ([`EndToEnd`]). The process set is started in-process
//!    ([`Supervisor::start`], a fresh domain; the default scenario, `config/small.toml` with
//!    `--quick`) and left to converge. Then, one at a time, a synthetic copter measurement is
//!    loaned, written in place and sent on `wheretomap/measurements`; the clock starts just
//!    before `send()`. It stops (a) when a subscriber of ours on `wheretomap/belief` (the same
//!    service and QoS rover-nav subscribes with) receives the fused belief that includes it,
//!    and (b) when rover-nav's rover path planned on that belief is received. Between samples
//!    the rover-copter iteration the new path starts is let run to its end, so every sample
//!    meets an idle set.
//! 2. **iceoryx2 delivery, full belief against 4 KiB** ([`Transport`]). A peer process (this
//!    binary re-executed as the hidden `wtm-bench ipc-peer`) subscribes to two belief-typed
//!    services of a private domain: one with the full 800 x 800 belief (7,680,000 B of
//!    12-byte cells plus the 56 B header), one with 336 cells (4,032 B, the largest
//!    16-cell-wide grid within 4 KiB). Each sample is loaned
//!    uninitialised and written in place (timed separately, [`Transport::full_write`]); the
//!    clock starts just before `send()`, the event service wakes the peer (it sleeps in
//!    `Listener::timed_wait`, no polling), and the peer stamps the moment its `receive()`
//!    returns, on the same `CLOCK_MONOTONIC`, and acknowledges through iceoryx2.
//! 3. **The same bytes over a Unix domain socket** between the same two processes
//!    (`std::os::unix::net`): from just before `write_all` to the peer's `read_exact` of the
//!    whole payload returning (the peer is blocked in `read` beforehand).
//!
//! One sample is in flight at a time, each sent [`SEND_GAP`] after the previous answer (so the
//! peer is asleep for every one), and the four transport figures are interleaved round by
//! round, so a change of the machine's load shifts them alike.
//!
//! The report gives the ratios full / 4 KiB for iceoryx2 (target <= 1.5x: zero-copy
//! delivery does not grow with the payload) and socket / iceoryx2 at full size (target
//! >= 20x). Nothing is asserted; the figures are printed and optionally written as JSON.

use std::fmt;
use std::io::{Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use wtm_belief::BeliefCell;
use wtm_ipc::{
    BELIEF, BeliefHeader, BeliefPublisher, BeliefSubscriber, COPTER_PLAN, CopterMeasurement, CopterPlan,
    IpcCell, IpcError, IpcNode, IpcService, MEASUREMENTS, PubSubQos, ROVER_PATH, RoverPath, ServiceSpec,
    TypedPublisher, TypedSubscriber, Versioned,
};
use wtm_mission::{MissionError, MissionSetup, Overrides};
use wtm_runtime::clock::monotonic_ns;

use super::BenchError;
use wheretomap::inject::{ImageRequest, InjectError, camera_id, synthesize};
use wheretomap::mission_day::{LaunchOptions, supervisor_options};
use wtm_supervisor::{Supervisor, SupervisorError};

/// Side of the full belief of the transport figures (the default scenario's grid).
pub const FULL_SIDE: u32 = 800;
/// Cells of the small payload: 336 x 12 B = 4,032 B (a 21 x 16 grid; the largest 16-wide
/// one within 4 KiB).
pub const SMALL_CELLS: u32 = 336;
/// Samples of the end-to-end figure (quick, full run).
pub const E2E_SAMPLES: (usize, usize) = (5, 10);
/// Samples of each transport figure (quick, full run).
pub const TRANSPORT_SAMPLES: (usize, usize) = (30, 300);
/// Transport samples sent first and left out of the statistics (page faults, connections).
pub const WARMUP_SAMPLES: usize = 3;

/// The full-size belief-typed service of the transport bench (private domain, BELIEF's QoS).
const BENCH_FULL: ServiceSpec = ServiceSpec { name: "wtm-bench/belief_full", qos: BELIEF.qos };
/// The 4 KiB belief-typed service of the transport bench.
const BENCH_SMALL: ServiceSpec = ServiceSpec { name: "wtm-bench/belief_4k", qos: BELIEF.qos };
/// Peer -> bench acknowledgements `[kind, seq, receive ns, check]`.
const BENCH_ACK: ServiceSpec = ServiceSpec {
    name: "wtm-bench/ack",
    qos: PubSubQos {
        history_size: 0,
        subscriber_max_buffer_size: 4,
        subscriber_max_borrowed_samples: 1,
        publisher_max_loaned_samples: 1,
        max_publishers: 1,
        max_subscribers: 1,
        max_nodes: 4,
        enable_safe_overflow: true,
    },
};
/// Event service the bench notifies after each send (the peer sleeps on it).
const BENCH_SENT: &str = "wtm-bench/sent";

/// Event ids on [`BENCH_SENT`] and `kind` values of an acknowledgement.
mod kind {
    /// Peer is ready (acknowledgement only).
    pub const READY: u64 = 0;
    /// A sample on the full service.
    pub const FULL: u64 = 1;
    /// A sample on the 4 KiB service.
    pub const SMALL: u64 = 2;
    /// Read one 4 KiB and one full frame from the socket, then listen again.
    pub const SOCKET: u64 = 3;
    /// Measurements over: exit.
    pub const DONE: u64 = 4;
}

type Ack = [u64; 4];

/// How to run the IPC bench.
#[derive(Debug, Clone, Default)]
pub struct IpcBenchOptions {
    /// Fewer samples and the small scenario (CI).
    pub quick: bool,
    /// Write the report as JSON here.
    pub json: Option<PathBuf>,
    /// Scenario of the end-to-end figure (`None`: the built-in default; with `quick`,
    /// `config/small.toml`).
    pub scenario: Option<PathBuf>,
    /// Where the process binaries (map-fusion, rover-nav, copter-sched) are (`None`: beside
    /// the current executable).
    pub bin_dir: Option<PathBuf>,
    /// The `wheretomap` binary re-executed as the peer process (`None`: the current
    /// executable; tests pass `CARGO_BIN_EXE_wheretomap`).
    pub peer_exe: Option<PathBuf>,
    /// Log the supervisor's state changes to stderr.
    pub log: bool,
}

/// Why the IPC bench failed.
#[derive(Debug, thiserror::Error)]
pub enum IpcBenchError {
    /// An iceoryx2 operation failed.
    #[error("{0}")]
    Ipc(#[from] IpcError),
    /// The process set could not be started or stopped.
    #[error("supervisor: {0}")]
    Supervisor(#[from] SupervisorError),
    /// The scenario is invalid.
    #[error("scenario: {0}")]
    Setup(#[from] MissionError),
    /// A synthetic measurement could not be made.
    #[error("measurement: {0}")]
    Inject(#[from] InjectError),
    /// Something awaited did not happen in time.
    #[error("{what} did not happen within {seconds} s")]
    Timeout {
        /// What was awaited.
        what: &'static str,
        /// Seconds waited.
        seconds: f64,
    },
    /// SIGINT/SIGTERM arrived.
    #[error("interrupted by a signal")]
    Interrupted,
    /// rover-nav published an infeasible path.
    #[error("rover-nav found no rover path on belief {0}")]
    NoRoverPath(u64),
    /// A socket or process operation failed.
    #[error("{what}: {source}")]
    Io {
        /// What was done.
        what: &'static str,
        /// The cause.
        #[source]
        source: std::io::Error,
    },
    /// The peer process misbehaved (died, wrong data, protocol error).
    #[error("peer process: {0}")]
    Peer(String),
}

fn io(what: &'static str) -> impl FnOnce(std::io::Error) -> IpcBenchError {
    move |source| IpcBenchError::Io { what, source }
}

/// p50 / p99 / max of one figure, microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LatencyStats {
    /// Samples the figures are computed over.
    pub samples: usize,
    /// Median (nearest rank), µs.
    pub p50_us: f64,
    /// 99th percentile (nearest rank), µs.
    pub p99_us: f64,
    /// Largest, µs.
    pub max_us: f64,
    /// Smallest, µs.
    pub min_us: f64,
    /// Arithmetic mean, µs.
    pub mean_us: f64,
}

impl LatencyStats {
    /// Statistics of nanosecond samples (sorted in place). All zero for no sample.
    pub fn from_ns(samples: &mut [u64]) -> Self {
        samples.sort_unstable();
        let n = samples.len();
        if n == 0 {
            return Self { samples: 0, p50_us: 0.0, p99_us: 0.0, max_us: 0.0, min_us: 0.0, mean_us: 0.0 };
        }
        let rank = |p: f64| samples[((p * n as f64).ceil() as usize).clamp(1, n) - 1] as f64 / 1e3;
        let sum: f64 = samples.iter().map(|&s| s as f64).sum();
        Self {
            samples: n,
            p50_us: rank(0.50),
            p99_us: rank(0.99),
            max_us: samples[n - 1] as f64 / 1e3,
            min_us: samples[0] as f64 / 1e3,
            mean_us: sum / n as f64 / 1e3,
        }
    }
}

impl fmt::Display for LatencyStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "p50 {:>10}  p99 {:>10}  max {:>10}  (n = {})",
            us_text(self.p50_us),
            us_text(self.p99_us),
            us_text(self.max_us),
            self.samples
        )
    }
}

fn us_text(us: f64) -> String {
    if us >= 1e4 { format!("{:.1} ms", us / 1e3) } else { format!("{us:.1} us") }
}

/// Figure 1: injected measurement to fused belief and to rover path, on a running set.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EndToEnd {
    /// Scenario (site name).
    pub scenario: String,
    /// Grid width x height, cells.
    pub grid: [u32; 2],
    /// Bytes of one belief sample (header + cells).
    pub belief_bytes: usize,
    /// Cells each synthetic measurement carries.
    pub cells_per_measurement: usize,
    /// Just before the measurement's `send()` to our subscriber on `wheretomap/belief`
    /// receiving the fused belief (map-fusion's validation, fusion, publish, notification).
    pub measurement_to_belief: LatencyStats,
    /// Just before `send()` to receiving rover-nav's path planned on that belief (adds
    /// rover-nav's wake-up and its rover solve).
    pub measurement_to_rover_path: LatencyStats,
}

/// Figures 2 and 3: one payload from this process to the peer process.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Transport {
    /// Where the subscriber runs (`process`: the re-executed binary).
    pub peer: String,
    /// Bytes of the full sample: 56 B header + 800 x 800 x 12 B cells.
    pub full_bytes: usize,
    /// Bytes of the small sample: 56 B header + 336 x 12 B cells.
    pub small_bytes: usize,
    /// Samples left out at the start.
    pub warmup: usize,
    /// iceoryx2, 4 KiB: just before `send()` to the peer's `receive()` returning.
    pub iceoryx2_small: LatencyStats,
    /// iceoryx2, full belief: just before `send()` to the peer's `receive()` returning.
    pub iceoryx2_full: LatencyStats,
    /// Loaning the full sample and writing its 640,000 cells in place (not part of the
    /// delivery figures).
    pub full_write: LatencyStats,
    /// Unix domain socket, 4 KiB: `write_all` start to the peer's `read_exact` returning.
    pub socket_small: LatencyStats,
    /// Unix domain socket, full belief.
    pub socket_full: LatencyStats,
    /// iceoryx2 p50 full / p50 4 KiB (target <= 1.5).
    pub iceoryx2_full_over_small_p50: f64,
    /// iceoryx2 p99 full / p99 4 KiB.
    pub iceoryx2_full_over_small_p99: f64,
    /// p50 socket full / p50 iceoryx2 full (target >= 20).
    pub socket_over_iceoryx2_full_p50: f64,
    /// p99 socket full / p99 iceoryx2 full.
    pub socket_over_iceoryx2_full_p99: f64,
    /// `iceoryx2_full_over_small_p50 <= 1.5`.
    pub size_independent: bool,
    /// `socket_over_iceoryx2_full_p50 >= 20`.
    pub beats_socket_20x: bool,
}

/// What `wheretomap bench ipc` measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IpcBenchReport {
    /// Quick mode (fewer samples, small scenario).
    pub quick: bool,
    /// iceoryx2 version.
    pub iceoryx2: String,
    /// CPUs available to this process.
    pub cpus: usize,
    /// Figure 1.
    pub end_to_end: EndToEnd,
    /// Figures 2 and 3.
    pub transport: Transport,
}

impl fmt::Display for IpcBenchReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let e = &self.end_to_end;
        let t = &self.transport;
        writeln!(
            f,
            "bench ipc{}: iceoryx2 {}, {} CPU(s)",
            if self.quick { " (quick)" } else { "" },
            self.iceoryx2,
            self.cpus
        )?;
        writeln!(
            f,
            "end to end on a running set: {} ({} x {} cells, belief {} B), {} cells per measurement",
            e.scenario, e.grid[0], e.grid[1], e.belief_bytes, e.cells_per_measurement
        )?;
        writeln!(f, "  measurement -> fused belief received     {}", e.measurement_to_belief)?;
        writeln!(f, "  measurement -> replanned rover path      {}", e.measurement_to_rover_path)?;
        writeln!(
            f,
            "delivery to a subscriber in another {} woken by the event service (+{} warm-up samples):",
            t.peer, t.warmup
        )?;
        writeln!(f, "  iceoryx2 4 KiB ({:>9} B)             {}", t.small_bytes, t.iceoryx2_small)?;
        writeln!(f, "  iceoryx2 full belief ({:>9} B)       {}", t.full_bytes, t.iceoryx2_full)?;
        writeln!(f, "  (writing the full belief in place, excluded: {})", t.full_write)?;
        writeln!(f, "  unix socket 4 KiB ({:>9} B)          {}", t.small_bytes, t.socket_small)?;
        writeln!(f, "  unix socket full belief ({:>9} B)    {}", t.full_bytes, t.socket_full)?;
        writeln!(
            f,
            "iceoryx2 full / 4 KiB: {:.2}x p50, {:.2}x p99 (target <= 1.5x: {})",
            t.iceoryx2_full_over_small_p50,
            t.iceoryx2_full_over_small_p99,
            if t.size_independent { "met" } else { "NOT met" }
        )?;
        writeln!(
            f,
            "socket / iceoryx2 at full size: {:.1}x p50, {:.1}x p99 (target >= 20x: {})",
            t.socket_over_iceoryx2_full_p50,
            t.socket_over_iceoryx2_full_p99,
            if t.beats_socket_20x { "met" } else { "NOT met" }
        )
    }
}

fn ratio(a: f64, b: f64) -> f64 {
    if b > 0.0 { a / b } else { f64::INFINITY }
}

/// Runs the three figures (the end-to-end one first, with the set stopped before the
/// transport figures start) and writes `--json` if asked.
pub fn run_ipc_bench(opts: &IpcBenchOptions) -> Result<IpcBenchReport, BenchError> {
    let end_to_end = end_to_end(opts)?;
    let transport = transport(opts)?;
    let report = IpcBenchReport {
        quick: opts.quick,
        iceoryx2: "0.10.0".to_string(),
        cpus: std::thread::available_parallelism().map_or(1, |n| n.get()),
        end_to_end,
        transport,
    };
    if let Some(path) = &opts.json {
        super::write_report(path, &report)?;
    }
    Ok(report)
}

// ---------------------------------------------------------------------------------------------
// figure 1: end to end on a running set
// ---------------------------------------------------------------------------------------------

/// The scenario of the end-to-end figure: the option, else (quick) `config/small.toml` in the
/// working directory or in this source tree, else the built-in default.
fn e2e_scenario(opts: &IpcBenchOptions) -> Option<PathBuf> {
    if opts.scenario.is_some() || !opts.quick {
        return opts.scenario.clone();
    }
    let here = PathBuf::from("config/small.toml");
    if here.is_file() {
        return Some(here);
    }
    let tree = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/small.toml");
    tree.is_file().then_some(tree)
}

/// Our ports in the set's domain.
struct SetPorts {
    belief_sub: BeliefSubscriber,
    belief_listener: Listener<IpcService>,
    belief_nudge: Notifier<IpcService>,
    path_sub: TypedSubscriber<RoverPath>,
    path_listener: Listener<IpcService>,
    plan_sub: TypedSubscriber<CopterPlan>,
    plan_listener: Listener<IpcService>,
    measurement_pub: TypedPublisher<CopterMeasurement>,
    measurement_notify: Notifier<IpcService>,
    _node: IpcNode,
}

impl SetPorts {
    fn open(domain: &str) -> Result<Self, IpcError> {
        let config = wtm_ipc::config_for_domain(domain)?;
        let node = wtm_ipc::create_node(
            &config,
            &format!("bench-ipc-{}", std::process::id()),
            SignalHandlingMode::Disabled,
        )?;
        let belief = wtm_ipc::open_belief_service(&node, &BELIEF)?;
        let belief_event = wtm_ipc::open_event(&node, BELIEF.name)?;
        let path = wtm_ipc::open_service::<RoverPath>(&node, &ROVER_PATH)?;
        let plan = wtm_ipc::open_service::<CopterPlan>(&node, &COPTER_PLAN)?;
        let measurements = wtm_ipc::open_service::<CopterMeasurement>(&node, &MEASUREMENTS)?;
        Ok(Self {
            belief_sub: wtm_ipc::belief_subscriber(&belief, &BELIEF)?,
            belief_listener: wtm_ipc::create_listener(&belief_event, BELIEF.name)?,
            belief_nudge: wtm_ipc::create_notifier(&belief_event, BELIEF.name)?,
            path_sub: wtm_ipc::create_subscriber(&path, &ROVER_PATH)?,
            path_listener: wtm_ipc::create_listener(
                &wtm_ipc::open_event(&node, ROVER_PATH.name)?,
                ROVER_PATH.name,
            )?,
            plan_sub: wtm_ipc::create_subscriber(&plan, &COPTER_PLAN)?,
            plan_listener: wtm_ipc::create_listener(
                &wtm_ipc::open_event(&node, COPTER_PLAN.name)?,
                COPTER_PLAN.name,
            )?,
            measurement_pub: wtm_ipc::create_publisher(&measurements, &MEASUREMENTS)?,
            measurement_notify: wtm_ipc::create_notifier(
                &wtm_ipc::open_event(&node, MEASUREMENTS.name)?,
                MEASUREMENTS.name,
            )?,
            _node: node,
        })
    }

    /// Drops every pending notification and sample.
    fn drain(&self) -> Result<(), IpcError> {
        for l in [&self.belief_listener, &self.path_listener, &self.plan_listener] {
            wtm_ipc::drain_listener(l)?;
        }
        while self.belief_sub.receive().map_err(|source| IpcError::Receive { source })?.is_some() {}
        while self.path_sub.receive().map_err(|source| IpcError::Receive { source })?.is_some() {}
        while self.plan_sub.receive().map_err(|source| IpcError::Receive { source })?.is_some() {}
        Ok(())
    }
}

/// Sleeps on `listener` (in slices of at most 100 ms) until `check` yields a value, the
/// timeout passes or a signal arrives. `idle` runs whenever a slice ends without an event.
fn wait_on<T>(
    listener: &Listener<IpcService>,
    what: &'static str,
    timeout: Duration,
    mut check: impl FnMut() -> Result<Option<T>, IpcBenchError>,
    mut idle: impl FnMut() -> Result<(), IpcBenchError>,
) -> Result<T, IpcBenchError> {
    let until = Instant::now() + timeout;
    loop {
        if let Some(v) = check()? {
            return Ok(v);
        }
        let now = Instant::now();
        if now >= until {
            return Err(IpcBenchError::Timeout { what, seconds: timeout.as_secs_f64() });
        }
        if wtm_runtime::signals::termination_requested() {
            return Err(IpcBenchError::Interrupted);
        }
        let slice = (until - now).min(Duration::from_millis(100));
        let woken = listener
            .timed_wait(|_| {}, slice)
            .map_err(|e| IpcError::ListenerWait { detail: format!("{e:?}") })?;
        if woken == 0 {
            idle()?;
        }
    }
}

fn step(sup: &mut Supervisor) -> Result<(), IpcBenchError> {
    if sup.step(Duration::ZERO)?.termination_requested {
        return Err(IpcBenchError::Interrupted);
    }
    Ok(())
}

fn end_to_end(opts: &IpcBenchOptions) -> Result<EndToEnd, IpcBenchError> {
    let scenario = e2e_scenario(opts);
    let setup = MissionSetup::load_or_default(scenario.as_deref(), &Overrides::default())?;
    let grid = *setup.grid();
    let launch = LaunchOptions {
        scenario: scenario.clone(),
        bin_dir: opts.bin_dir.clone(),
        log: opts.log,
        ..LaunchOptions::default()
    };
    let mut sup_opts = supervisor_options(&launch)?;
    sup_opts.quiet_children = !opts.log;
    let mut sup = Supervisor::start(sup_opts)?;
    let domain = sup.domain().to_string();
    let result = measure_end_to_end(&mut sup, &setup, opts.quick);
    // Our ports are dropped inside `measure_end_to_end`, so the domain cleans completely;
    // map-fusion's measurement journal of this throw-away domain goes too.
    let stopped = sup.stop();
    let _ = std::fs::remove_dir_all(wtm_ipc::domain_state_dir(&domain));
    let (to_belief, to_path, cells_per_measurement) = result?;
    stopped?;
    Ok(EndToEnd {
        scenario: setup.scenario.site.name.clone(),
        grid: [grid.width, grid.height],
        belief_bytes: core::mem::size_of::<BeliefHeader>() + grid.cells() * core::mem::size_of::<IpcCell>(),
        cells_per_measurement,
        measurement_to_belief: to_belief,
        measurement_to_rover_path: to_path,
    })
}

fn measure_end_to_end(
    sup: &mut Supervisor,
    setup: &MissionSetup,
    quick: bool,
) -> Result<(LatencyStats, LatencyStats, usize), IpcBenchError> {
    let samples = if quick { E2E_SAMPLES.0 } else { E2E_SAMPLES.1 };
    let phase = Duration::from_secs(if quick { 60 } else { 180 });
    let quiet = Duration::from_secs(if quick { 1 } else { 3 });
    let ports = SetPorts::open(sup.domain())?;

    // The iteration on the belief map-fusion starts from (the prior, belief 1, in a fresh
    // domain) must be over before the first measurement. rover-nav only looks at the belief
    // when notified, and a prior published before its subscriber existed arrives without a
    // notification: nudge it until a path shows up.
    let seen_path = std::cell::Cell::new(false);
    let mut last_nudge = Instant::now();
    // (belief seq, last fused measurement seq) of the starting belief.
    let mut start: Option<(u64, u64)> = None;
    let (_base, fused_before) = wait_on(
        &ports.plan_listener,
        "the rover-copter iteration on the starting belief",
        phase,
        || {
            while let Some(s) = ports.belief_sub.receive().map_err(|source| IpcError::Receive { source })? {
                let h = s.user_header();
                if h.predicted == 0 && start.is_none() {
                    start = Some((h.seq, h.source_measurement_seq));
                }
            }
            let Some((base, fused)) = start else { return Ok(None) };
            while let Some(s) = ports.path_sub.receive().map_err(|source| IpcError::Receive { source })? {
                seen_path.set(true);
                if !s.payload().is_planned() {
                    return Err(IpcBenchError::NoRoverPath(s.payload().belief_seq));
                }
            }
            let mut done = false;
            while let Some(s) = ports.plan_sub.receive().map_err(|source| IpcError::Receive { source })? {
                let p: &CopterPlan = s.payload();
                done |= p.is_current_version() && p.belief_seq == base && p.is_final();
            }
            Ok(done.then_some((base, fused)))
        },
        || {
            step(sup)?;
            if !seen_path.get() && last_nudge.elapsed() >= Duration::from_secs(1) {
                last_nudge = Instant::now();
                ports.belief_nudge.notify().map_err(|source| IpcError::Notify { source })?;
            }
            Ok(())
        },
    )?;

    // Images at the highest candidate altitude (the largest footprint), at seeded points of
    // the inner 60 % of the map.
    let (w, h) = setup.grid().extent_m();
    let z = setup.lattice.altitudes_m.iter().copied().fold(f64::NAN, f64::max);
    let z = if z.is_finite() { z } else { setup.constraints.altitude_max_m };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let cam = camera_id(setup);
    let mut to_belief = Vec::with_capacity(samples);
    let mut to_path = Vec::with_capacity(samples);
    let mut cells = 0usize;
    for k in 0..samples {
        let req = ImageRequest {
            seq: fused_before + k as u64 + 1,
            x: rng.random_range(0.2 * w..0.8 * w),
            y: rng.random_range(0.2 * h..0.8 * h),
            z,
        };
        ports.drain()?;
        let mut sample = wtm_ipc::loan_zeroed(&ports.measurement_pub)?;
        synthesize(setup, cam, &req, 1, sample.payload_mut())?;
        cells = sample.payload().cell_count as usize;
        let t0 = Instant::now();
        sample.send().map_err(|source| IpcError::Send { source })?;
        ports.measurement_notify.notify().map_err(|source| IpcError::Notify { source })?;

        let (fused_seq, t_belief) = wait_on(
            &ports.belief_listener,
            "the fused belief",
            phase,
            || {
                let mut found = None;
                while let Some(s) =
                    ports.belief_sub.receive().map_err(|source| IpcError::Receive { source })?
                {
                    let hdr = s.user_header();
                    if hdr.predicted == 0
                        && hdr.source_measurement_seq == req.seq
                        && wtm_ipc::check_belief(&s).is_ok()
                    {
                        found = Some((hdr.seq, t0.elapsed()));
                    }
                }
                Ok(found)
            },
            || Ok(()),
        )?;
        let t_path = wait_on(
            &ports.path_listener,
            "the rover path on the fused belief",
            phase,
            || {
                let mut found = None;
                while let Some(s) = ports.path_sub.receive().map_err(|source| IpcError::Receive { source })? {
                    let p: &RoverPath = s.payload();
                    if p.is_current_version() && p.predicted == 0 && p.belief_seq == fused_seq {
                        if !p.is_planned() {
                            return Err(IpcBenchError::NoRoverPath(fused_seq));
                        }
                        found = Some(t0.elapsed());
                    }
                }
                Ok(found)
            },
            || Ok(()),
        )?;
        to_belief.push(u64::try_from(t_belief.as_nanos()).unwrap_or(u64::MAX));
        to_path.push(u64::try_from(t_path.as_nanos()).unwrap_or(u64::MAX));

        // Let the iteration the new path starts run to its end, or until the set has been
        // quiet for `quiet` (longer than any single planning step of the scenario): a copter
        // plan that failed is not published, and no iteration may start at all.
        let mut last_activity = Instant::now();
        wait_on(
            &ports.plan_listener,
            "the rover-copter iteration on the fused belief",
            phase,
            || {
                let mut done = false;
                while let Some(s) = ports.plan_sub.receive().map_err(|source| IpcError::Receive { source })? {
                    let p: &CopterPlan = s.payload();
                    last_activity = Instant::now();
                    done |= p.is_current_version() && p.belief_seq == fused_seq && p.is_final();
                }
                while ports.path_sub.receive().map_err(|source| IpcError::Receive { source })?.is_some() {
                    last_activity = Instant::now();
                }
                Ok((done || last_activity.elapsed() >= quiet).then_some(()))
            },
            || step(sup),
        )?;
        step(sup)?;
    }
    drop(ports);
    Ok((LatencyStats::from_ns(&mut to_belief), LatencyStats::from_ns(&mut to_path), cells))
}

// ---------------------------------------------------------------------------------------------
// figures 2 and 3: iceoryx2 and a Unix domain socket to a peer process
// ---------------------------------------------------------------------------------------------

/// The value of cell `i` of sample `seq` (cheap, and different for every sample).
fn cell_value(i: usize, seq: u64) -> IpcCell {
    IpcCell(BeliefCell::prior(seq as f32 + i as f32 * 1e-6, 1.0))
}

/// What the peer sends back for a belief sample: the sample's seq and last cell, so the bench
/// knows the data arrived.
fn belief_check(seq: u64, last: &IpcCell) -> u64 {
    (u64::from(last.0.mean.to_bits()) << 32) | (seq & 0xffff_ffff)
}

/// Kills and reaps the peer unless it exited.
struct PeerGuard(Option<Child>);

impl Drop for PeerGuard {
    fn drop(&mut self) {
        if let Some(mut c) = self.0.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

struct BenchPorts {
    full: BeliefPublisher,
    small: BeliefPublisher,
    sent: Notifier<IpcService>,
    ack_sub: TypedSubscriber<Ack>,
    ack_listener: Listener<IpcService>,
    _node: IpcNode,
}

impl BenchPorts {
    fn create(config: &wtm_ipc::Config) -> Result<Self, IpcError> {
        let node = wtm_ipc::create_node(config, "wtm-bench-ipc", SignalHandlingMode::Disabled)?;
        let full = wtm_ipc::open_belief_service(&node, &BENCH_FULL)?;
        let small = wtm_ipc::open_belief_service(&node, &BENCH_SMALL)?;
        let ack = wtm_ipc::open_service::<Ack>(&node, &BENCH_ACK)?;
        Ok(Self {
            full: wtm_ipc::belief_publisher(&full, &BENCH_FULL, (FULL_SIDE * FULL_SIDE) as usize)?,
            small: wtm_ipc::belief_publisher(&small, &BENCH_SMALL, SMALL_CELLS as usize)?,
            sent: wtm_ipc::create_notifier(&wtm_ipc::open_event(&node, BENCH_SENT)?, BENCH_SENT)?,
            ack_sub: wtm_ipc::create_subscriber(&ack, &BENCH_ACK)?,
            ack_listener: wtm_ipc::create_listener(
                &wtm_ipc::open_event(&node, BENCH_ACK.name)?,
                BENCH_ACK.name,
            )?,
            _node: node,
        })
    }

    /// The next acknowledgement, sleeping on the ack event (the peer's death ends the wait).
    fn wait_ack(&self, peer: &mut PeerGuard) -> Result<Ack, IpcBenchError> {
        let timeout = Duration::from_secs(20);
        let until = Instant::now() + timeout;
        loop {
            if let Some(s) = self.ack_sub.receive().map_err(|source| IpcError::Receive { source })? {
                return Ok(*s.payload());
            }
            if let Some(child) = peer.0.as_mut()
                && let Ok(Some(status)) = child.try_wait()
            {
                peer.0 = None;
                return Err(IpcBenchError::Peer(format!("exited early ({status})")));
            }
            let now = Instant::now();
            if now >= until {
                return Err(IpcBenchError::Timeout {
                    what: "the peer's acknowledgement",
                    seconds: timeout.as_secs_f64(),
                });
            }
            self.ack_listener
                .timed_wait(|_| {}, (until - now).min(Duration::from_millis(200)))
                .map_err(|e| IpcError::ListenerWait { detail: format!("{e:?}") })?;
        }
    }

    /// Sends one belief-typed sample of `width x height` cells; returns (write ns, delivery ns).
    fn round_trip(
        &self,
        peer: &mut PeerGuard,
        which: u64,
        seq: u64,
        (width, height): (u32, u32),
        last_ack: &mut Instant,
    ) -> Result<(u64, u64), IpcBenchError> {
        let publisher = if which == kind::FULL { &self.full } else { &self.small };
        let n = width as usize * height as usize;
        let w0 = monotonic_ns();
        let mut sample = publisher.loan_slice_uninit(n).map_err(|source| IpcError::Loan { source })?;
        *sample.user_header_mut() = BeliefHeader {
            version: BeliefHeader::VERSION,
            seq,
            width,
            height,
            resolution_m: 0.05,
            ..BeliefHeader::default()
        };
        let sample = sample.write_from_fn(|i| cell_value(i, seq));
        let w1 = monotonic_ns();
        settle(last_ack);
        let t0 = monotonic_ns();
        sample.send().map_err(|source| IpcError::Send { source })?;
        self.sent
            .notify_with_custom_event_id(EventId::new(which as usize))
            .map_err(|source| IpcError::Notify { source })?;
        let [k, s, t_recv, check] = self.wait_ack(peer)?;
        *last_ack = Instant::now();
        let expected = belief_check(seq, &cell_value(n - 1, seq));
        if k != which || s != seq || check != expected {
            return Err(IpcBenchError::Peer(format!(
                "acknowledged kind {k} seq {s} check {check:#x}, expected kind {which} seq {seq} check {expected:#x}"
            )));
        }
        Ok((w1 - w0, t_recv.saturating_sub(t0)))
    }
}

/// Idle time before every measured send, since the previous acknowledgement: the peer is
/// asleep in its wait for every sample of every size (without it a sample sent right after
/// the previous acknowledgement finds the peer still on its way into the wait, which is
/// cheaper to wake, and the 4 KiB samples, whose write takes no time, would get that
/// advantage).
pub const SEND_GAP: Duration = Duration::from_millis(1);

/// Sleeps until [`SEND_GAP`] has passed since `last_ack`.
fn settle(last_ack: &Instant) {
    let elapsed = last_ack.elapsed();
    if elapsed < SEND_GAP {
        std::thread::sleep(SEND_GAP - elapsed);
    }
}

/// Bytes of the socket frame header `[payload length, seq]` (little-endian u64s).
const FRAME_HEADER: usize = 16;
/// Bytes of the socket acknowledgement `[seq, receive ns, check]`.
const SOCKET_ACK: usize = 24;

fn le_u64(b: &[u8]) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[..8]);
    u64::from_le_bytes(a)
}

/// One payload of `len` bytes over the socket; returns write-to-fully-read ns.
fn socket_round_trip(
    stream: &mut UnixStream,
    frame: &mut [u8],
    len: usize,
    seq: u64,
    last_ack: &mut Instant,
) -> Result<u64, IpcBenchError> {
    frame[..8].copy_from_slice(&(len as u64).to_le_bytes());
    frame[8..16].copy_from_slice(&seq.to_le_bytes());
    let expected = le_u64(&frame[FRAME_HEADER + len - 8..]);
    let mut ack = [0u8; SOCKET_ACK];
    settle(last_ack);
    let t0 = monotonic_ns();
    stream.write_all(&frame[..FRAME_HEADER + len]).map_err(io("writing to the socket"))?;
    stream.read_exact(&mut ack).map_err(io("reading the socket acknowledgement"))?;
    *last_ack = Instant::now();
    let (s, t_recv, check) = (le_u64(&ack), le_u64(&ack[8..]), le_u64(&ack[16..]));
    if s != seq || check != expected {
        return Err(IpcBenchError::Peer(format!(
            "socket ack seq {s} check {check:#x}, expected {seq} {expected:#x}"
        )));
    }
    Ok(t_recv.saturating_sub(t0))
}

fn transport(opts: &IpcBenchOptions) -> Result<Transport, IpcBenchError> {
    let samples = if opts.quick { TRANSPORT_SAMPLES.0 } else { TRANSPORT_SAMPLES.1 };
    let exe = match &opts.peer_exe {
        Some(p) => p.clone(),
        None => std::env::current_exe().map_err(io("locating the current executable"))?,
    };
    // Declared first, so it is dropped last: cleans the private domain after every port.
    let domain = wtm_ipc::DomainGuard::unique()?;
    let ports = BenchPorts::create(domain.config())?;
    let socket_path = std::env::temp_dir().join(format!("{}.sock", domain.name()));
    let _ = std::fs::remove_file(&socket_path);
    let listener = UnixListener::bind(&socket_path).map_err(io("binding the Unix socket"))?;
    let result = (|| {
        let child = Command::new(&exe)
            .args(["ipc-peer", "--domain", domain.name(), "--socket"])
            .arg(&socket_path)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .map_err(io("spawning the peer process"))?;
        let mut peer = PeerGuard(Some(child));
        let ready = ports.wait_ack(&mut peer)?;
        if ready[0] != kind::READY {
            return Err(IpcBenchError::Peer(format!("expected a ready acknowledgement, got {ready:?}")));
        }
        // The peer connected before acknowledging, so accept returns at once.
        let (mut stream, _) = listener.accept().map_err(io("accepting the peer's connection"))?;

        // The socket carries the same bytes as the iceoryx2 samples: header + cells.
        let cell = core::mem::size_of::<IpcCell>();
        let header = core::mem::size_of::<BeliefHeader>();
        let full_len = header + (FULL_SIDE * FULL_SIDE) as usize * cell;
        let small_len = header + SMALL_CELLS as usize * cell;
        let mut frame = vec![0u8; FRAME_HEADER + full_len];
        for (i, chunk) in frame[FRAME_HEADER + header..].chunks_exact_mut(cell).enumerate() {
            wtm_belief::encode_cell(&cell_value(i, 1).0, chunk);
        }

        // The four figures interleaved, so a change of the machine's load during the run
        // shifts all of them alike: per round iceoryx2 4 KiB, iceoryx2 full, then (after the
        // peer has switched to the socket and acknowledged) socket 4 KiB, socket full.
        let full = (FULL_SIDE, FULL_SIDE);
        let small = (SMALL_CELLS / 16, 16);
        let mut figures: [Vec<u64>; 5] = Default::default();
        let mut last_ack = Instant::now();
        for i in 0..WARMUP_SAMPLES + samples {
            let seq = i as u64 + 1;
            let (_, iox_small) = ports.round_trip(&mut peer, kind::SMALL, seq, small, &mut last_ack)?;
            let (write, iox_full) = ports.round_trip(&mut peer, kind::FULL, seq, full, &mut last_ack)?;
            ports
                .sent
                .notify_with_custom_event_id(EventId::new(kind::SOCKET as usize))
                .map_err(|source| IpcError::Notify { source })?;
            let switched = ports.wait_ack(&mut peer)?;
            if switched[..2] != [kind::SOCKET, 0] {
                return Err(IpcBenchError::Peer(format!("expected the socket switch, got {switched:?}")));
            }
            last_ack = Instant::now();
            let sock_small = socket_round_trip(&mut stream, &mut frame, small_len, seq, &mut last_ack)?;
            let sock_full = socket_round_trip(&mut stream, &mut frame, full_len, seq, &mut last_ack)?;
            if i >= WARMUP_SAMPLES {
                for (figure, v) in figures.iter_mut().zip([iox_small, iox_full, write, sock_small, sock_full])
                {
                    figure.push(v);
                }
            }
        }
        ports
            .sent
            .notify_with_custom_event_id(EventId::new(kind::DONE as usize))
            .map_err(|source| IpcError::Notify { source })?;
        let [iox_small, iox_full, writes, sock_small, sock_full] = &mut figures;
        if let Some(mut child) = peer.0.take() {
            let status = child.wait().map_err(io("waiting for the peer process"))?;
            if !status.success() {
                return Err(IpcBenchError::Peer(format!("exited with {status}")));
            }
        }

        let iceoryx2_small = LatencyStats::from_ns(iox_small);
        let iceoryx2_full = LatencyStats::from_ns(iox_full);
        let socket_small = LatencyStats::from_ns(sock_small);
        let socket_full = LatencyStats::from_ns(sock_full);
        let full_over_small = ratio(iceoryx2_full.p50_us, iceoryx2_small.p50_us);
        let socket_over = ratio(socket_full.p50_us, iceoryx2_full.p50_us);
        Ok(Transport {
            peer: "process".to_string(),
            full_bytes: full_len,
            small_bytes: small_len,
            warmup: WARMUP_SAMPLES,
            iceoryx2_small,
            iceoryx2_full,
            full_write: LatencyStats::from_ns(writes),
            socket_small,
            socket_full,
            iceoryx2_full_over_small_p50: full_over_small,
            iceoryx2_full_over_small_p99: ratio(iceoryx2_full.p99_us, iceoryx2_small.p99_us),
            socket_over_iceoryx2_full_p50: socket_over,
            socket_over_iceoryx2_full_p99: ratio(socket_full.p99_us, iceoryx2_full.p99_us),
            size_independent: full_over_small <= 1.5,
            beats_socket_20x: socket_over >= 20.0,
        })
    })();
    let _ = std::fs::remove_file(&socket_path);
    drop(listener);
    drop(ports);
    result
}

// ---------------------------------------------------------------------------------------------
// the peer process (`wtm-bench ipc-peer`)
// ---------------------------------------------------------------------------------------------

/// The peer of [`run_ipc_bench`]'s transport figures, run as `wtm-bench ipc-peer
/// --domain D --socket PATH` by the bench itself: subscribes to the bench services of domain
/// `D`, connects to the bench's Unix socket at `PATH`, acknowledges readiness, then sleeps on
/// the `wtm-bench/sent` event. For each notification it
/// * (a belief sample) takes the sample of the notified service, stamps the time `receive()`
///   returned and acknowledges it through iceoryx2;
/// * (the socket) acknowledges the switch, then reads two frames (4 KiB, full) from the
///   socket, each completely, stamping the time and answering on the socket;
/// * (done) exits.
///
/// It exits with an error if its parent goes away.
pub fn run_ipc_peer(domain: &str, socket: &Path) -> Result<(), IpcBenchError> {
    let parent = std::os::unix::process::parent_id();
    let config = wtm_ipc::config_for_domain(domain)?;
    let node =
        wtm_ipc::create_node(&config, "wtm-bench-ipc-peer", SignalHandlingMode::HandleTerminationRequests)?;
    let full_service = wtm_ipc::open_belief_service(&node, &BENCH_FULL)?;
    let small_service = wtm_ipc::open_belief_service(&node, &BENCH_SMALL)?;
    let full = wtm_ipc::belief_subscriber(&full_service, &BENCH_FULL)?;
    let small = wtm_ipc::belief_subscriber(&small_service, &BENCH_SMALL)?;
    let sent = wtm_ipc::create_listener(&wtm_ipc::open_event(&node, BENCH_SENT)?, BENCH_SENT)?;
    let ack_service = wtm_ipc::open_service::<Ack>(&node, &BENCH_ACK)?;
    let ack_pub = wtm_ipc::create_publisher(&ack_service, &BENCH_ACK)?;
    let ack_notify = wtm_ipc::create_notifier(&wtm_ipc::open_event(&node, BENCH_ACK.name)?, BENCH_ACK.name)?;
    let mut stream = UnixStream::connect(socket).map_err(io("connecting to the bench's socket"))?;

    let ack = |a: Ack| -> Result<(), IpcError> {
        ack_pub.send_copy(a).map_err(|source| IpcError::Send { source })?;
        ack_notify.notify().map_err(|source| IpcError::Notify { source })?;
        Ok(())
    };
    ack([kind::READY, 0, 0, 0])?;

    let cell = core::mem::size_of::<IpcCell>();
    let max = core::mem::size_of::<BeliefHeader>() + (FULL_SIDE * FULL_SIDE) as usize * cell;
    let mut buf = vec![0u8; max];
    loop {
        let mut woken = [false; 5];
        let n = sent
            .timed_wait(
                |a| {
                    if let Some(flag) = woken.get_mut(a.id.as_value()) {
                        *flag = true;
                    }
                },
                Duration::from_secs(1),
            )
            .map_err(|e| IpcError::ListenerWait { detail: format!("{e:?}") })?;
        if n == 0 && std::os::unix::process::parent_id() != parent {
            return Err(IpcBenchError::Peer("the bench process went away".into()));
        }
        for (which, sub) in [(kind::SMALL, &small), (kind::FULL, &full)] {
            if !woken[which as usize] {
                continue;
            }
            if let Some(s) = sub.receive().map_err(|source| IpcError::Receive { source })? {
                let t = monotonic_ns();
                let seq = s.user_header().seq;
                let check = s.payload().last().map_or(0, |last| belief_check(seq, last));
                drop(s);
                ack([which, seq, t, check])?;
            }
        }
        if woken[kind::SOCKET as usize] {
            ack([kind::SOCKET, 0, 0, 0])?;
            for _ in 0..2 {
                serve_frame(&mut stream, &mut buf)?;
            }
        }
        if woken[kind::DONE as usize] {
            return Ok(());
        }
    }
}

/// Reads one frame from the socket completely, stamps the time and answers
/// `[seq, receive ns, last 8 payload bytes]`.
fn serve_frame(stream: &mut UnixStream, buf: &mut [u8]) -> Result<(), IpcBenchError> {
    let mut header = [0u8; FRAME_HEADER];
    stream.read_exact(&mut header).map_err(io("reading a frame header"))?;
    let (len, seq) = (le_u64(&header), le_u64(&header[8..]));
    let max = buf.len();
    let len = usize::try_from(len)
        .ok()
        .filter(|&l| (8..=max).contains(&l))
        .ok_or_else(|| IpcBenchError::Peer(format!("frame of {len} bytes (8 to {max} expected)")))?;
    stream.read_exact(&mut buf[..len]).map_err(io("reading a frame"))?;
    let t = monotonic_ns();
    let mut reply = [0u8; SOCKET_ACK];
    reply[..8].copy_from_slice(&seq.to_le_bytes());
    reply[8..16].copy_from_slice(&t.to_le_bytes());
    reply[16..].copy_from_slice(&buf[len - 8..len]);
    stream.write_all(&reply).map_err(io("answering on the socket"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nearest_rank_percentiles() {
        let mut v: Vec<u64> = (1..=100).map(|i| i * 1000).collect();
        let s = LatencyStats::from_ns(&mut v);
        assert_eq!((s.samples, s.p50_us, s.p99_us, s.max_us, s.min_us), (100, 50.0, 99.0, 100.0, 1.0));
        let mut one = [7000u64];
        let s = LatencyStats::from_ns(&mut one);
        assert_eq!((s.p50_us, s.p99_us, s.max_us), (7.0, 7.0, 7.0));
        assert_eq!(LatencyStats::from_ns(&mut []).samples, 0);
    }

    #[test]
    fn small_payload_is_4_kib() {
        let cell = core::mem::size_of::<IpcCell>();
        assert!(SMALL_CELLS as usize * cell <= 4096 && (SMALL_CELLS as usize + 16) * cell > 4096);
        assert_eq!((SMALL_CELLS / 16) * 16, SMALL_CELLS);
    }
}
