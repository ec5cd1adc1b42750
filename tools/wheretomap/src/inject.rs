//! Synthetic copter measurements, and sending them to a running process set
//! (`wheretomap inject`).
//!
//! A synthetic image at `(x, y, z)` sees the cells of its footprint; each reading is the
//! scenario's hidden ground truth plus Gaussian noise of the camera's variance at that
//! altitude times the cell's texture factor (MODEL.md). The noise is drawn from a ChaCha RNG
//! seeded by the injection seed and the measurement's sequence number, so a resent
//! measurement carries the very same readings and two runs with the same seed build the
//! same belief.

use std::time::{Duration, Instant};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use wtm_ipc::{
    BELIEF, BeliefSubscriber, COPTER_PLAN, CopterMeasurement, CopterPlan, IpcNode, IpcService,
    MAX_CELLS_PER_MEASUREMENT, MEASUREMENT_ACK, MEASUREMENTS, MeasuredCell, MeasurementAck, TypedPublisher,
    TypedSubscriber, Versioned, ack_reason,
};
use wtm_mission::MissionSetup;

use iceoryx2::port::notifier::Notifier;

/// One image to take: where, and its measurement sequence number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageRequest {
    /// Sequence number (consecutive from the belief's last fused measurement + 1).
    pub seq: u64,
    /// Camera x, m.
    pub x: f64,
    /// Camera y, m.
    pub y: f64,
    /// Altitude, m.
    pub z: f64,
}

/// Why injection failed.
#[derive(Debug, thiserror::Error)]
pub enum InjectError {
    /// An iceoryx2 operation failed.
    #[error("{0}")]
    Ipc(#[from] wtm_ipc::IpcError),
    /// A camera pose the camera model refuses.
    #[error("image at ({x}, {y}, {z}) m: {source}")]
    Camera {
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
        /// The camera model's complaint.
        source: wtm_belief::CameraError,
    },
    /// The footprint has more cells than a measurement can carry.
    #[error("image at altitude {z} m sees {cells} cells, more than the {max} a measurement carries")]
    TooManyCells {
        /// Altitude.
        z: f64,
        /// Cells seen.
        cells: usize,
        /// Capacity.
        max: usize,
    },
    /// The footprint misses the map.
    #[error("image at ({x}, {y}, {z}) m sees no cell of the map")]
    OffMap {
        /// x.
        x: f64,
        /// y.
        y: f64,
        /// z.
        z: f64,
    },
    /// No acknowledgement came in time.
    #[error(
        "no acknowledgement for measurement(s) {pending:?} within {timeout_s} s (is map-fusion running in this domain?)"
    )]
    Timeout {
        /// Sequences still unacknowledged.
        pending: Vec<u64>,
        /// Seconds waited.
        timeout_s: f64,
    },
    /// Nothing to inject (no plan yet, or a plan without images).
    #[error("{0}")]
    Nothing(String),
}

/// Writes the synthetic measurement of `req` in place (the payload is about 192 KiB and is
/// never built on the stack).
pub fn synthesize(
    setup: &MissionSetup,
    camera_id: u32,
    req: &ImageRequest,
    seed: u64,
    out: &mut CopterMeasurement,
) -> Result<(), InjectError> {
    let grid = setup.grid();
    let camera = &setup.camera;
    let bad = |source| InjectError::Camera { x: req.x, y: req.y, z: req.z, source };
    let footprint = camera.footprint(req.x, req.y, req.z, 0.0).map_err(bad)?;
    let w = camera.noise_var(req.z).map_err(bad)?;
    let n = footprint.cell_count(grid);
    if n > MAX_CELLS_PER_MEASUREMENT {
        return Err(InjectError::TooManyCells { z: req.z, cells: n, max: MAX_CELLS_PER_MEASUREMENT });
    }
    if n == 0 {
        return Err(InjectError::OffMap { x: req.x, y: req.y, z: req.z });
    }
    // One stream per measurement: the readings depend on (seed, seq) only.
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ req.seq.wrapping_mul(0x9E37_79B9_7F4A_7C15));
    let mut k = 0;
    footprint.for_each_cell(grid, |i| {
        let wi = (w * setup.site.texture[i as usize] as f64) as f32;
        let noise: f64 = StandardNormal.sample(&mut rng);
        let reading = setup.site.truth[i as usize] as f64 + (wi as f64).sqrt() * noise;
        out.cells[k] = MeasuredCell { index: i, reading: reading as f32, noise_var: wi };
        k += 1;
    });
    out.version = CopterMeasurement::VERSION;
    out.camera_id = camera_id;
    out.seq = req.seq;
    out.x_m = req.x as f32;
    out.y_m = req.y as f32;
    out.z_m = req.z as f32;
    out.yaw_rad = 0.0;
    out.noise_var = w as f32;
    out.cell_count = k as u32;
    Ok(())
}

/// The index of the setup's camera among the scenario's presets (the measurement's camera id).
pub fn camera_id(setup: &MissionSetup) -> u32 {
    setup.scenario.cameras.iter().position(|c| c.name == setup.camera.name).unwrap_or(0) as u32
}

/// A connection to a running set for injecting measurements and reading what it publishes.
pub struct Injector {
    node: IpcNode,
    publisher: TypedPublisher<CopterMeasurement>,
    notifier: Notifier<IpcService>,
    acks: TypedSubscriber<MeasurementAck>,
    belief: BeliefSubscriber,
    plans: TypedSubscriber<CopterPlan>,
    /// Acks received, in order.
    pub received_acks: Vec<MeasurementAck>,
    /// Measurements sent more than once.
    pub resends: u64,
}

/// How [`Injector::send_all`] paces its sends and how long it waits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pacing {
    /// Time between two images.
    pub interval: Duration,
    /// Resend what has had no answer for this long.
    pub resend_after: Duration,
    /// Give up after this long.
    pub timeout: Duration,
}

/// What [`Injector::send_all`] saw.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct InjectReport {
    /// Measurements acknowledged as fused (or already fused).
    pub accepted: Vec<u64>,
    /// Measurements rejected, with the reason.
    pub rejected: Vec<(u64, String)>,
    /// Resends (after a timeout or a sequence gap).
    pub resends: u64,
}

impl Injector {
    /// Opens the services of `domain`.
    pub fn connect(domain: &str) -> Result<Self, InjectError> {
        let config = wtm_ipc::config_for_domain(domain)?;
        let name = format!("inject-{}", std::process::id());
        let node = wtm_ipc::create_node(&config, &name, iceoryx2::prelude::SignalHandlingMode::Disabled)?;
        let service = wtm_ipc::open_service::<CopterMeasurement>(&node, &MEASUREMENTS)?;
        let publisher = wtm_ipc::create_publisher(&service, &MEASUREMENTS)?;
        let notifier =
            wtm_ipc::create_notifier(&wtm_ipc::open_event(&node, MEASUREMENTS.name)?, MEASUREMENTS.name)?;
        let ack_service = wtm_ipc::open_service::<MeasurementAck>(&node, &MEASUREMENT_ACK)?;
        let acks = wtm_ipc::create_subscriber(&ack_service, &MEASUREMENT_ACK)?;
        let belief_service = wtm_ipc::open_belief_service(&node, &BELIEF)?;
        let belief = wtm_ipc::belief_subscriber(&belief_service, &BELIEF)?;
        let plan_service = wtm_ipc::open_service::<CopterPlan>(&node, &COPTER_PLAN)?;
        let plans = wtm_ipc::create_subscriber(&plan_service, &COPTER_PLAN)?;
        Ok(Self { node, publisher, notifier, acks, belief, plans, received_acks: Vec::new(), resends: 0 })
    }

    /// The node (for callers that open more ports).
    pub fn node(&self) -> &IpcNode {
        &self.node
    }

    /// The last fused measurement sequence of the newest belief, waiting up to `timeout` for
    /// one to arrive.
    pub fn last_fused_seq(&self, timeout: Duration) -> Option<u64> {
        let until = Instant::now() + timeout;
        let mut last = None;
        loop {
            while let Ok(Some(s)) = self.belief.receive() {
                last = Some(s.user_header().source_measurement_seq);
            }
            if last.is_some() || Instant::now() >= until {
                return last;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    /// `(belief seq, last fused measurement seq)` of the newest fused belief received since
    /// the last call, if any.
    pub fn latest_belief_seq(&self) -> Option<(u64, u64)> {
        let mut last = None;
        while let Ok(Some(s)) = self.belief.receive() {
            last = Some((s.user_header().seq, s.user_header().source_measurement_seq));
        }
        last
    }

    /// The newest copter plan of the domain, waiting up to `timeout`.
    pub fn latest_plan(&self, timeout: Duration) -> Option<CopterPlan> {
        let until = Instant::now() + timeout;
        let mut last = None;
        loop {
            while let Ok(Some(s)) = self.plans.receive() {
                if s.payload().is_current_version() {
                    last = Some(*s.payload());
                }
            }
            if last.is_some() || Instant::now() >= until {
                return last;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    fn send_one(&self, setup: &MissionSetup, req: &ImageRequest, seed: u64) -> Result<(), InjectError> {
        let mut sample = wtm_ipc::loan_zeroed(&self.publisher)?;
        synthesize(setup, camera_id(setup), req, seed, sample.payload_mut())?;
        sample.send().map_err(|e| wtm_ipc::IpcError::Send { source: e })?;
        self.notifier.notify().map_err(|source| wtm_ipc::IpcError::Notify { source })?;
        Ok(())
    }

    /// Sends the images in order, `interval` apart, and waits until map-fusion has
    /// acknowledged each one. A measurement is kept until it is acknowledged: one without an
    /// answer after `resend_after` (map-fusion restarting, say) is sent again, and so is one
    /// refused for a sequence gap; a duplicate is acknowledged without being fused twice.
    pub fn send_all(
        &mut self,
        setup: &MissionSetup,
        requests: &[ImageRequest],
        seed: u64,
        pacing: Pacing,
        mut idle: impl FnMut(),
    ) -> Result<InjectReport, InjectError> {
        let Pacing { interval, resend_after, timeout } = pacing;
        let mut report = InjectReport::default();
        let started = Instant::now();
        // pending: index into requests, time last sent
        let mut pending: Vec<(usize, Instant)> = Vec::new();
        for (k, req) in requests.iter().enumerate() {
            self.send_one(setup, req, seed)?;
            pending.push((k, Instant::now()));
            let next = Instant::now() + interval;
            while Instant::now() < next {
                self.collect_acks(requests, &mut pending, &mut report);
                idle();
                std::thread::sleep(Duration::from_millis(1).min(interval));
            }
        }
        while !pending.is_empty() {
            if started.elapsed() > timeout {
                return Err(InjectError::Timeout {
                    pending: pending.iter().map(|&(k, _)| requests[k].seq).collect(),
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            self.collect_acks(requests, &mut pending, &mut report);
            // Resend, oldest first, whatever has waited too long (in sequence order, so
            // map-fusion sees no gap).
            let now = Instant::now();
            if pending.first().is_some_and(|&(_, t)| now.duration_since(t) > resend_after) {
                for p in pending.iter_mut() {
                    self.send_one(setup, &requests[p.0], seed)?;
                    p.1 = Instant::now();
                    report.resends += 1;
                }
            }
            idle();
            std::thread::sleep(Duration::from_millis(5));
        }
        self.resends += report.resends;
        Ok(report)
    }

    fn collect_acks(
        &mut self,
        requests: &[ImageRequest],
        pending: &mut Vec<(usize, Instant)>,
        report: &mut InjectReport,
    ) {
        while let Ok(Some(s)) = self.acks.receive() {
            let ack = *s.payload();
            self.received_acks.push(ack);
            let Some(pos) = pending.iter().position(|&(k, _)| requests[k].seq == ack.seq) else { continue };
            if ack.accepted == 1 {
                report.accepted.push(ack.seq);
                pending.remove(pos);
            } else if ack.reason == ack_reason::OUT_OF_ORDER {
                // A gap: an earlier one was lost (map-fusion restarted); force a resend.
                if let Some(p) = pending.get_mut(pos) {
                    p.1 = Instant::now().checked_sub(Duration::from_secs(3600)).unwrap_or(p.1);
                }
            } else {
                report.rejected.push((ack.seq, ack_reason::name(ack.reason).to_string()));
                pending.remove(pos);
            }
        }
    }
}

/// Where `wheretomap inject` takes its images.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InjectTarget {
    /// One image at each observation of the set's current copter plan.
    Plan,
    /// One image here.
    At([f64; 3]),
    /// `count` images at `rate_hz`, at `at` or at random points of the map.
    Stream {
        /// A fixed camera position, or `None` for random ones.
        at: Option<[f64; 3]>,
        /// Images.
        count: usize,
        /// Images per second.
        rate_hz: f64,
    },
}

/// `wheretomap inject`'s options.
#[derive(Debug, Clone)]
pub struct InjectOptions {
    /// The set's domain.
    pub domain: String,
    /// The scenario the set runs (its hidden truth makes the readings).
    pub scenario: Option<std::path::PathBuf>,
    /// Overrides (seed, camera).
    pub overrides: wtm_mission::Overrides,
    /// Where.
    pub target: InjectTarget,
    /// Noise seed.
    pub seed: u64,
    /// Longest wait for acknowledgements.
    pub timeout: Duration,
}

/// Why `wheretomap inject` failed.
#[derive(Debug, thiserror::Error)]
pub enum InjectRunError {
    /// The scenario is invalid.
    #[error("{0}")]
    Setup(#[from] wtm_mission::MissionError),
    /// Injection failed.
    #[error("{0}")]
    Inject(#[from] InjectError),
}

/// `wheretomap inject`: connects to a running set and sends the images.
pub fn run_inject(opts: &InjectOptions) -> Result<InjectReport, InjectRunError> {
    use rand::Rng;
    let setup = MissionSetup::load_or_default(opts.scenario.as_deref(), &opts.overrides)?;
    let mut injector = Injector::connect(&opts.domain)?;
    let first = injector.last_fused_seq(opts.timeout.min(Duration::from_secs(5))).ok_or_else(|| {
        InjectError::Nothing(format!("no belief is published in domain {}: is the set running?", opts.domain))
    })? + 1;
    let (positions, interval): (Vec<[f64; 3]>, Duration) = match opts.target {
        InjectTarget::Plan => {
            let plan = injector
                .latest_plan(Duration::from_secs(2))
                .ok_or_else(|| InjectError::Nothing("the set has published no copter plan yet".into()))?;
            if plan.planned().is_empty() {
                return Err(InjectError::Nothing("the current copter plan has no images".into()).into());
            }
            (plan.planned().iter().map(|o| [o.x_m, o.y_m, o.z_m]).collect(), Duration::ZERO)
        }
        InjectTarget::At(p) => (vec![p], Duration::ZERO),
        InjectTarget::Stream { at, count, rate_hz } => {
            let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
            let (w, h) = setup.grid().extent_m();
            let alts = &setup.lattice.altitudes_m;
            let pts = (0..count)
                .map(|_| {
                    at.unwrap_or_else(|| {
                        let z = alts[rng.random_range(0..alts.len().max(1))];
                        [rng.random_range(0.0..w), rng.random_range(0.0..h), z]
                    })
                })
                .collect();
            let rate = if rate_hz.is_finite() && rate_hz > 0.0 { rate_hz } else { 1.0 };
            (pts, Duration::from_secs_f64(1.0 / rate))
        }
    };
    let requests: Vec<ImageRequest> = positions
        .iter()
        .enumerate()
        .map(|(k, p)| ImageRequest { seq: first + k as u64, x: p[0], y: p[1], z: p[2] })
        .collect();
    let pacing = Pacing { interval, resend_after: Duration::from_secs(3), timeout: opts.timeout };
    Ok(injector.send_all(&setup, &requests, opts.seed, pacing, || {})?)
}
