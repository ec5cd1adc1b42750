//! The process harness: node, heartbeat, event loop, cycle timing, clean exit on signals.
//!
//! ```ignore
//! wtm_runtime::install_counting_allocator!();
//!
//! fn main() -> std::process::ExitCode {
//!     let args = CommonArgs::from_env()?;                       // --domain is required
//!     let mut h = Harness::new(&args, "rover-nav", process_id::ROVER_NAV)?;
//!     let event = wtm_ipc::open_event(h.node(), BELIEF.name)?;  // open services, build buffers
//!     let belief_listener = wtm_ipc::create_listener(&event, BELIEF.name)?;
//!     h.startup_complete();                                      // allocations count from here
//!     h.run(&[&belief_listener], |cycle, wake| {
//!         match wake {
//!             Wake::Event(0) => { cycle.set_state(ProcessState::Busy); /* receive + plan */ }
//!             Wake::Heartbeat => { /* periodic work, e.g. publisher.update_connections() */ }
//!             _ => {}
//!         }
//!         Flow::Continue
//!     })?;                                                       // returns on SIGINT/SIGTERM
//!     // dropping `h` and the ports removes the node: nothing is left in the domain
//! }
//! ```
//!
//! * The harness installs the SIGINT/SIGTERM handler of [`crate::signals`] and creates its
//!   node with `SignalHandlingMode::Disabled`; the loop sleeps in `ppoll(2)` on the listeners'
//!   descriptors (see [`Harness::run`] for why not iceoryx2's `WaitSet`); [`Harness::run`] returns
//!   [`RunExit::Terminated`] when a signal arrives, and the caller drops every port.
//! * Every wake-up handed to the callback is one *cycle*: it is timed (last and worst cycle
//!   nanoseconds) and counted.
//! * The heartbeat ([`Heartbeat`]) is published on the heartbeat interval and on every state
//!   change, followed by a notification on the heartbeat event service so the supervisor
//!   wakes. It reports cycle count, worst and last cycle time, the heap allocations, sample
//!   loans and block-pool allocations counted since [`Harness::startup_complete`] (which
//!   also switches small requests to the pool), the pool's high-water mark, the state and
//!   the fused/rejected measurement counts the process sets through [`Cycle`].
//! * Listeners' pending notifications are drained by the harness before the callback runs,
//!   so the callback only receives the samples.

use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use wtm_ipc::{
    Config, EventService, HEARTBEAT, Heartbeat, IpcError, IpcNode, IpcService, ProcessState, TypedPublisher,
    TypedService,
};

use crate::alloc::{heap_allocations, pool_allocations, pool_high_water};
use crate::args::{ArgsError, CommonArgs};
use crate::signals::{self, SignalError};

/// Errors of the harness.
#[derive(Debug, thiserror::Error)]
pub enum RuntimeError {
    /// Bad command-line arguments.
    #[error(transparent)]
    Args(#[from] ArgsError),
    /// An iceoryx2 operation failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// Installing the signal handlers failed.
    #[error(transparent)]
    Signal(#[from] SignalError),
    /// `ppoll` failed.
    #[error("ppoll failed: {0}")]
    Poll(#[source] std::io::Error),
    /// Too many listeners for one loop.
    #[error("{given} listeners attached, at most {max}")]
    TooManyListeners {
        /// Listeners given.
        given: usize,
        /// [`MAX_LISTENERS`].
        max: usize,
    },
}

/// Most listeners one [`Harness::run`] loop can attach.
pub const MAX_LISTENERS: usize = 16;

/// Why the harness woke the process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// The listener at this index of the slice given to [`Harness::run`] was notified (its
    /// notifications are already drained; receive the samples now).
    Event(usize),
    /// The heartbeat interval elapsed (the heartbeat has just been published).
    Heartbeat,
    /// The previous cycle returned [`Flow::Pending`]: go on with the work it left.
    Pending,
}

/// What the callback wants next.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Flow {
    /// Keep waiting.
    Continue,
    /// More work is waiting (the cycle did a bounded share of it): run again at once, after
    /// publishing the heartbeat if it is due, without sleeping. How a loop with much to do
    /// keeps heartbeating.
    Pending,
    /// Leave the loop ([`RunExit::Stopped`]).
    Stop,
}

/// Why [`Harness::run`] returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunExit {
    /// SIGINT or SIGTERM arrived.
    Terminated,
    /// The callback returned [`Flow::Stop`].
    Stopped,
}

/// map-fusion's measurement figures in its heartbeat (see [`Heartbeat`]'s fields of the same
/// names).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MeasurementFigures {
    /// Seqs decided as fused, over the journal's life.
    pub fused: u64,
    /// Seqs decided as rejected, over the journal's life.
    pub rejected: u64,
    /// RETRY answers of this instance.
    pub retried: u64,
    /// ALREADY_FUSED answers of this instance.
    pub duplicate: u64,
    /// REJECTED answers of this instance that decided no seq.
    pub refused: u64,
    /// The seq expected next.
    pub next_seq: u64,
}

/// The figures the heartbeat reports, and the process's handle on them inside a cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Cycle {
    state: ProcessState,
    cycle_count: u64,
    worst_cycle_ns: u64,
    last_cycle_ns: u64,
    measurements: MeasurementFigures,
    state_changed: bool,
}

impl Cycle {
    /// Sets the state reported in the heartbeat; a change is logged and published at the
    /// end of the cycle.
    pub fn set_state(&mut self, state: ProcessState) {
        if state != self.state {
            self.state = state;
            self.state_changed = true;
        }
    }
    /// The current state.
    pub fn state(&self) -> ProcessState {
        self.state
    }
    /// Completed cycles (this one not yet counted).
    pub fn cycle_count(&self) -> u64 {
        self.cycle_count
    }
    /// Longest cycle so far, ns.
    pub fn worst_cycle_ns(&self) -> u64 {
        self.worst_cycle_ns
    }
    /// Last completed cycle, ns.
    pub fn last_cycle_ns(&self) -> u64 {
        self.last_cycle_ns
    }
    /// Sets the measurement figures (map-fusion).
    pub fn set_measurements(&mut self, figures: MeasurementFigures) {
        self.measurements = figures;
    }
    /// The measurement figures.
    pub fn measurements(&self) -> MeasurementFigures {
        self.measurements
    }
}

/// One process of the set: its node in the domain and its heartbeat.
///
/// Fields drop in declaration order: ports, then services, then the node, so dropping the
/// harness leaves nothing of this process in the domain.
pub struct Harness {
    heartbeat_publisher: TypedPublisher<Heartbeat>,
    heartbeat_notifier: Notifier<IpcService>,
    _heartbeat_service: TypedService<Heartbeat>,
    _heartbeat_event: EventService,
    node: IpcNode,
    config: Config,
    name: String,
    domain: String,
    process_id: u32,
    pid: u32,
    heartbeat_period: Duration,
    /// Heap allocations at the end of start-up.
    alloc_baseline: Option<u64>,
    /// Pool allocations at the end of start-up.
    pool_baseline: u64,
    /// `wtm_ipc::loans_made()` at the end of start-up.
    loan_baseline: u64,
    /// Heap and pool allocations made by the harness's own heartbeat sends (excluded from
    /// the figures).
    own_allocations: core::cell::Cell<u64>,
    own_pool_allocations: core::cell::Cell<u64>,
    cycle: Cycle,
}

impl core::fmt::Debug for Harness {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Harness")
            .field("name", &self.name)
            .field("domain", &self.domain)
            .field("process_id", &self.process_id)
            .field("cycle", &self.cycle)
            .finish_non_exhaustive()
    }
}

impl Harness {
    /// Installs the signal handlers, creates the node `name` in `args.domain`, opens the
    /// heartbeat service and publishes a first `STARTING` heartbeat.
    pub fn new(args: &CommonArgs, name: &str, process_id: u32) -> Result<Self, RuntimeError> {
        signals::install_termination_handler()?;
        let config = wtm_ipc::config_for_domain(&args.domain)?;
        let node = wtm_ipc::create_node(&config, name, SignalHandlingMode::Disabled)?;
        // Under the supervisor the segment is owner-only already; a process started alone
        // created it 0666. Not fatal: the process works either way, and says so.
        if let Err(e) = wtm_ipc::restrict_global_mgmt(&config) {
            crate::wtm_log!(name, "warning: {e}");
        }
        let heartbeat_service = wtm_ipc::open_service::<Heartbeat>(&node, &HEARTBEAT)?;
        let heartbeat_publisher = wtm_ipc::create_publisher(&heartbeat_service, &HEARTBEAT)?;
        let heartbeat_event = wtm_ipc::open_event(&node, HEARTBEAT.name)?;
        let heartbeat_notifier = wtm_ipc::create_notifier(&heartbeat_event, HEARTBEAT.name)?;
        let h = Self {
            heartbeat_publisher,
            heartbeat_notifier,
            _heartbeat_service: heartbeat_service,
            _heartbeat_event: heartbeat_event,
            node,
            config,
            name: name.to_string(),
            domain: args.domain.clone(),
            process_id,
            pid: std::process::id(),
            heartbeat_period: args.heartbeat_period,
            alloc_baseline: None,
            pool_baseline: 0,
            loan_baseline: 0,
            own_allocations: core::cell::Cell::new(0),
            own_pool_allocations: core::cell::Cell::new(0),
            cycle: Cycle::default(),
        };
        crate::wtm_log!(
            &h.name,
            "starting in domain {} (heartbeat every {:?})",
            h.domain,
            h.heartbeat_period
        );
        h.publish_heartbeat()?;
        Ok(h)
    }

    /// The process's iceoryx2 node (open the process's services with it).
    pub fn node(&self) -> &IpcNode {
        &self.node
    }
    /// The domain's iceoryx2 config.
    pub fn config(&self) -> &Config {
        &self.config
    }
    /// The process name (= node name).
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The domain name.
    pub fn domain(&self) -> &str {
        &self.domain
    }
    /// The heartbeat period.
    pub fn heartbeat_period(&self) -> Duration {
        self.heartbeat_period
    }
    /// The figures reported in the heartbeat.
    pub fn cycle(&self) -> &Cycle {
        &self.cycle
    }
    /// Mutable access to the figures outside the loop (e.g. to set the state during start-up).
    pub fn cycle_mut(&mut self) -> &mut Cycle {
        &mut self.cycle
    }

    /// Sets the state and publishes the heartbeat at once, outside the loop (e.g. `REPLAYING`
    /// before a long start-up step, so the supervisor and `status` see it).
    pub fn announce_state(&mut self, state: ProcessState) -> Result<(), RuntimeError> {
        self.cycle.set_state(state);
        self.cycle.state_changed = false;
        crate::wtm_log!(&self.name, "{state}");
        self.publish_heartbeat()
    }

    /// Marks the end of start-up: every buffer is allocated. From here on small requests are
    /// served by the fixed block pool ([`crate::alloc::enable_block_pool`]) and heartbeats
    /// report the heap and pool allocations counted from here; the state becomes `IDLE`
    /// (logged, heartbeat published).
    pub fn startup_complete(&mut self) {
        self.cycle.set_state(ProcessState::Idle);
        self.after_cycle();
        crate::alloc::enable_block_pool();
        self.alloc_baseline = Some(heap_allocations());
        self.pool_baseline = pool_allocations();
        self.loan_baseline = wtm_ipc::loans_made();
        self.own_allocations.set(0);
        self.own_pool_allocations.set(0);
        // publish the `IDLE` heartbeat now that the baseline is set (figure 0)
        let _ = self.publish_heartbeat();
    }

    /// System-heap allocations of the process since [`Harness::startup_complete`] (0 before
    /// it), minus those of the harness's own heartbeat sends. The process's own sends are
    /// counted.
    pub fn allocations_since_startup(&self) -> u64 {
        self.alloc_baseline
            .map(|b| heap_allocations().saturating_sub(b).saturating_sub(self.own_allocations.get()))
            .unwrap_or(0)
    }

    /// Allocations the block pool served since [`Harness::startup_complete`] (0 before it),
    /// minus those of the harness's own heartbeat sends: iceoryx2 0.10's publisher
    /// allocates one control block per loaned sample (measured in `tests/alloc.rs`), which
    /// would otherwise make the figure grow with every heartbeat.
    pub fn pool_allocations_since_startup(&self) -> u64 {
        if self.alloc_baseline.is_some() {
            pool_allocations()
                .saturating_sub(self.pool_baseline)
                .saturating_sub(self.own_pool_allocations.get())
        } else {
            0
        }
    }

    /// Samples the process loaned through wtm_ipc's helpers since
    /// [`Harness::startup_complete`] (0 before it); the heartbeat's own send is not one.
    pub fn loans_since_startup(&self) -> u64 {
        if self.alloc_baseline.is_some() {
            wtm_ipc::loans_made().saturating_sub(self.loan_baseline)
        } else {
            0
        }
    }

    /// The heartbeat as it would be published now.
    pub fn heartbeat(&self) -> Heartbeat {
        Heartbeat {
            version: Heartbeat::VERSION,
            process_id: self.process_id,
            pid: self.pid,
            state: self.cycle.state.wire(),
            cycle_count: self.cycle.cycle_count,
            worst_cycle_ns: self.cycle.worst_cycle_ns,
            last_cycle_ns: self.cycle.last_cycle_ns,
            allocations_since_startup: self.allocations_since_startup(),
            measurements_fused: self.cycle.measurements.fused,
            measurements_rejected: self.cycle.measurements.rejected,
            measurements_retried: self.cycle.measurements.retried,
            measurements_duplicate: self.cycle.measurements.duplicate,
            measurements_refused: self.cycle.measurements.refused,
            next_measurement_seq: self.cycle.measurements.next_seq,
            loans_since_startup: self.loans_since_startup(),
            pool_allocations_since_startup: self.pool_allocations_since_startup(),
            pool_high_water: pool_high_water(),
        }
    }

    /// Publishes the heartbeat now and notifies the heartbeat event.
    pub fn publish_heartbeat(&self) -> Result<(), RuntimeError> {
        let heartbeat = self.heartbeat();
        let probe = crate::alloc::AllocationProbe::thread();
        let sent = self.heartbeat_publisher.send_copy(heartbeat).map_err(|e| IpcError::Send { source: e });
        let notified = self.heartbeat_notifier.notify().map_err(|e| IpcError::Notify { source: e });
        self.own_allocations.set(self.own_allocations.get() + probe.heap_allocations());
        self.own_pool_allocations.set(self.own_pool_allocations.get() + probe.pool_allocations());
        sent?;
        notified?;
        Ok(())
    }

    fn after_cycle(&mut self) {
        if self.cycle.state_changed {
            self.cycle.state_changed = false;
            crate::wtm_log!(&self.name, "{}", self.cycle.state);
            // A failed heartbeat is not fatal: the supervisor's deadline is the backstop.
            let _ = self.publish_heartbeat();
        }
    }

    /// The loop: sleeps until one of `listeners` is notified or the heartbeat interval
    /// elapses; each wake-up runs `f` once (one timed cycle). Returns on SIGINT/SIGTERM
    /// ([`RunExit::Terminated`]) or when `f` returns [`Flow::Stop`]. The state is set to
    /// `STOPPING` (logged and heartbeated) on return.
    ///
    /// The sleep is one `ppoll(2)` over the listeners' file descriptors with the time to the
    /// next heartbeat as timeout — what iceoryx2's `WaitSet` does internally (listeners are
    /// `FileDescriptorBased`), but without the `WaitSet`'s heap allocation on every wake-up
    /// (iceoryx2 0.10 collects the triggered descriptors into a fresh `Vec`; measured in
    /// `tests/harness.rs`), so a loop whose callback allocates nothing reports 0 allocations.
    /// No busy polling: with no event, the process wakes once per heartbeat period. A cycle
    /// that returns [`Flow::Pending`] is followed at once by another ([`Wake::Pending`], or
    /// the wake-up of an event or the heartbeat that came meanwhile), the heartbeat published
    /// in between when due: a process that works through a long queue a bounded share per
    /// cycle heartbeats on time however long the queue.
    pub fn run<F>(&mut self, listeners: &[&Listener<IpcService>], mut f: F) -> Result<RunExit, RuntimeError>
    where
        F: FnMut(&mut Cycle, Wake) -> Flow,
    {
        let n = listeners.len();
        if n > MAX_LISTENERS {
            return Err(RuntimeError::TooManyListeners { given: n, max: MAX_LISTENERS });
        }
        let mut fds = [libc::pollfd { fd: -1, events: 0, revents: 0 }; MAX_LISTENERS];
        for (slot, l) in fds.iter_mut().zip(listeners) {
            // SAFETY: the descriptor stays valid while the listener lives, which outlives `run`.
            slot.fd = unsafe { l.file_descriptor().native_handle() };
            slot.events = libc::POLLIN;
        }
        let period = self.heartbeat_period;
        let mut next_tick = Instant::now() + period;
        let mut pending = false;
        let exit = loop {
            if signals::termination_requested() {
                break RunExit::Terminated;
            }
            let now = Instant::now();
            if now < next_tick {
                // With work pending, only look at the listeners (a zero timeout).
                let wait = if pending { Duration::ZERO } else { next_tick - now };
                let ts = libc::timespec {
                    tv_sec: wait.as_secs() as libc::time_t,
                    tv_nsec: wait.subsec_nanos() as libc::c_long,
                };
                // SAFETY: `fds` holds `n` initialised pollfds; `ts` is a valid timespec; no
                // signal mask change (null).
                let rc = unsafe { libc::ppoll(fds.as_mut_ptr(), n as libc::nfds_t, &ts, core::ptr::null()) };
                if rc < 0 {
                    let err = std::io::Error::last_os_error();
                    if err.raw_os_error() == Some(libc::EINTR) {
                        continue; // a signal: the flag is checked at the top
                    }
                    return Err(RuntimeError::Poll(err));
                }
            }
            let mut stop = false;
            let mut ran = false;
            let mut more = false;
            let note = |flow: Flow, stop: &mut bool, more: &mut bool| match flow {
                Flow::Stop => *stop = true,
                Flow::Pending => *more = true,
                Flow::Continue => {}
            };
            let now = Instant::now();
            if now >= next_tick {
                next_tick += period;
                if next_tick <= now {
                    next_tick = now + period; // a long cycle: do not burst to catch up
                }
                let _ = self.publish_heartbeat();
                note(self.one_cycle(&mut f, Wake::Heartbeat), &mut stop, &mut more);
                ran = true;
            }
            for (i, (pfd, l)) in fds.iter_mut().zip(listeners).enumerate() {
                if pfd.revents != 0 {
                    pfd.revents = 0;
                    let _ = l.try_wait(|_| {});
                    if !stop {
                        note(self.one_cycle(&mut f, Wake::Event(i)), &mut stop, &mut more);
                        ran = true;
                    }
                }
            }
            if pending && !ran && !stop {
                note(self.one_cycle(&mut f, Wake::Pending), &mut stop, &mut more);
            }
            pending = more;
            if stop {
                break RunExit::Stopped;
            }
        };
        self.cycle.set_state(ProcessState::Stopping);
        self.after_cycle();
        Ok(exit)
    }

    fn one_cycle<F: FnMut(&mut Cycle, Wake) -> Flow>(&mut self, f: &mut F, wake: Wake) -> Flow {
        let start = Instant::now();
        let flow = f(&mut self.cycle, wake);
        let ns = u64::try_from(start.elapsed().as_nanos()).unwrap_or(u64::MAX);
        self.cycle.cycle_count += 1;
        self.cycle.last_cycle_ns = ns;
        self.cycle.worst_cycle_ns = self.cycle.worst_cycle_ns.max(ns);
        self.after_cycle();
        flow
    }
}

impl Drop for Harness {
    fn drop(&mut self) {
        crate::wtm_log!(&self.name, "stopped");
    }
}
