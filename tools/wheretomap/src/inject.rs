//! Synthetic copter measurements, and sending them to a running process set
//! (`wheretomap inject`).
//!
//! A synthetic image at `(x, y, z)` sees the cells of its footprint; each reading is the
//! scenario's hidden ground truth plus Gaussian noise of the camera's variance at that
//! altitude times the cell's texture factor. The noise is drawn from a ChaCha RNG seeded by
//! the injection seed and the measurement's sequence number, so a resent measurement carries
//! the very same readings and two runs with the same seed build the same belief.
//!
//! Sending follows the set's sequence rules (docs/ipc-layout.md): the stream's first seq is
//! map-fusion's `next_seq` (asked with a seq-0 query), and [`SendWindow`] decides what goes
//! out when: at most [`wtm_ipc::MAX_UNANSWERED`] measurements unanswered; a restarted
//! map-fusion's READY, a sequence-gap answer or a silence of `resend_after` resend what is
//! unanswered at once and in order, once; a send that reaches no map-fusion holds the stream
//! until one is there. A stream with a state file ([`StreamState`]) can be resumed after the
//! injector's own restart with the same seqs and readings (`inject --resume`).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};
use wtm_ipc::{
    AckReason, AckStatus, COPTER_PLAN, CopterMeasurement, CopterPlan, IpcNode, IpcService,
    MAX_CELLS_PER_MEASUREMENT, MAX_UNANSWERED, MEASUREMENT_ACK, MEASUREMENTS, MeasuredCell, MeasurementAck,
    TypedPublisher, TypedSubscriber, Versioned,
};
use wtm_mission::MissionSetup;

/// One image to take: where, and its measurement sequence number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageRequest {
    /// Sequence number (consecutive from map-fusion's `next_seq`).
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
        /// Sequences still unacknowledged (the first few).
        pending: Vec<u64>,
        /// Seconds waited.
        timeout_s: f64,
    },
    /// map-fusion expects a seq this stream does not have: its journal is not the one the
    /// stream was numbered against (a fresh domain, a removed journal), or another sender
    /// took the seqs.
    #[error(
        "map-fusion expects seq {next_seq}, but this stream holds seqs {first}..={last}: the set's \
         journal is not the one the stream was numbered for (was it reset?)"
    )]
    SeqMismatch {
        /// What map-fusion expects.
        next_seq: u64,
        /// The stream's first seq.
        first: u64,
        /// The stream's last seq.
        last: u64,
    },
    /// Nothing to inject (no plan yet, or a plan without images).
    #[error("{0}")]
    Nothing(String),
    /// A stream state file could not be read or written.
    #[error("stream state {path}: {detail}")]
    State {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        detail: String,
    },
}

/// Writes the synthetic measurement of `req` in place (the payload is about 192 KiB and is
/// never built on the stack). The footprint and the noise are computed from the pose as it
/// travels (`f32`), so they are exactly what map-fusion checks them against.
pub fn synthesize(
    setup: &MissionSetup,
    camera_id: u32,
    req: &ImageRequest,
    seed: u64,
    out: &mut CopterMeasurement,
) -> Result<(), InjectError> {
    let grid = setup.grid();
    let camera = &setup.camera;
    let (x, y, z) = (req.x as f32, req.y as f32, req.z as f32);
    let bad = |source| InjectError::Camera { x: req.x, y: req.y, z: req.z, source };
    let footprint = camera.footprint(x as f64, y as f64, z as f64, 0.0).map_err(bad)?;
    let w = camera.noise_var(z as f64).map_err(bad)?;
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
    out.x_m = x;
    out.y_m = y;
    out.z_m = z;
    out.yaw_rad = 0.0;
    out.noise_var = w as f32;
    out.cell_count = k as u32;
    Ok(())
}

/// The index of the setup's camera among the scenario's presets (the measurement's camera id).
pub fn camera_id(setup: &MissionSetup) -> u32 {
    setup.scenario.cameras.iter().position(|c| c.name == setup.camera.name).unwrap_or(0) as u32
}

// ---------------------------------------------------------------------------------------------
// the send window
// ---------------------------------------------------------------------------------------------

/// The final answer to one measurement of a stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Fused (now, or already by an earlier send).
    Fused,
    /// Refused for good; the reason's wire name.
    Rejected(u32),
}

/// How long a send window waits for map-fusion after a send reached none, before it sends
/// the oldest unanswered measurement again to look.
pub const PROBE_INTERVAL: Duration = Duration::from_millis(200);

/// The decisions of a sender, without IPC: which measurement of a stream to send next, and
/// what each answer means (the module docs give the rules). Drive it with
/// [`SendWindow::next_send`] / [`SendWindow::on_sent`], [`SendWindow::on_ack`] and
/// [`SendWindow::on_tick`].
#[derive(Debug, Clone)]
pub struct SendWindow {
    first_seq: u64,
    len: usize,
    outcome: Vec<Option<Outcome>>,
    sent_at: Vec<Option<Instant>>,
    sends: Vec<u32>,
    queue: BTreeSet<usize>,
    next_new: usize,
    first_open: usize,
    window: usize,
    /// The seq everything unanswered was last resent from (after a READY or a gap answer):
    /// gap answers naming it again answer sends that were ahead of that resend.
    resent_from: Option<u64>,
    /// A send reached no map-fusion, or it announced a journal failure: hold (send nothing
    /// but queries) until READY.
    holding: bool,
    last_probe: Option<Instant>,
    resends: u64,
    already_fused: u64,
    fused: u64,
    /// `(seq, reason)` of the measurements refused for good, in answer order.
    rejections: Vec<(u64, u32)>,
}

/// What a send window has seen so far.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct StreamProgress {
    /// The leading measurements with a final answer: `0..done_through` are all answered.
    pub done_through: usize,
    /// Measurements fused (ALREADY_FUSED answers included).
    pub fused: u64,
    /// Of those, answered ALREADY_FUSED (fused by an earlier send whose answer was lost).
    pub already_fused: u64,
    /// `(seq, reason)` of the measurements refused for good.
    pub rejections: Vec<(u64, u32)>,
    /// Sends beyond the first of each measurement.
    pub resends: u64,
}

impl SendWindow {
    /// A window over `len` measurements numbered `first_seq..`, at most `window` unanswered.
    pub fn new(first_seq: u64, len: usize, window: usize) -> Self {
        Self {
            first_seq,
            len,
            outcome: vec![None; len],
            sent_at: vec![None; len],
            sends: vec![0; len],
            queue: BTreeSet::new(),
            next_new: 0,
            first_open: 0,
            window: window.max(1),
            resent_from: None,
            holding: false,
            last_probe: None,
            resends: 0,
            already_fused: 0,
            fused: 0,
            rejections: Vec::new(),
        }
    }

    /// Starts a window whose measurements `0..done.done_through` are already answered (a
    /// resumed stream): those in `done.rejections` rejected, the others fused.
    pub fn resumed(first_seq: u64, len: usize, window: usize, done: &StreamProgress) -> Self {
        let mut w = Self::new(first_seq, len, window);
        let done_through = done.done_through.min(len);
        for k in 0..done_through {
            w.outcome[k] = Some(Outcome::Fused);
        }
        for &(seq, reason) in &done.rejections {
            if let Some(k) = w.index_of(seq).filter(|&k| k < done_through) {
                w.outcome[k] = Some(Outcome::Rejected(reason));
                w.rejections.push((seq, reason));
            }
        }
        w.fused = (done_through - w.rejections.len()) as u64;
        w.next_new = done_through;
        w.first_open = done_through;
        w.resends = done.resends;
        w.already_fused = done.already_fused;
        w
    }

    /// The seq of measurement `k`.
    pub fn seq_of(&self, k: usize) -> u64 {
        self.first_seq + k as u64
    }

    fn index_of(&self, seq: u64) -> Option<usize> {
        let k = seq.checked_sub(self.first_seq)? as usize;
        (k < self.len).then_some(k)
    }

    /// Whether every measurement has its final answer.
    pub fn is_done(&self) -> bool {
        self.first_open >= self.len
    }

    /// The outcome of measurement `k`, once answered.
    pub fn outcome(&self, k: usize) -> Option<Outcome> {
        self.outcome[k]
    }

    /// The first measurement never sent (the pacing of a stream schedules new sends by it).
    pub fn next_new(&self) -> usize {
        self.next_new
    }

    /// Deliveries beyond the first of each measurement (a send that reached no subscriber is
    /// not one).
    pub fn resends(&self) -> u64 {
        self.resends
    }

    /// Whether the window holds the stream until map-fusion is back.
    pub fn holding(&self) -> bool {
        self.holding
    }

    /// Measurements answered for good so far (`0..done_through` all are).
    pub fn done_through(&self) -> usize {
        self.first_open
    }

    /// The figures so far, as a resumed window needs them. Only what the leading answered
    /// measurements did counts: an answer beyond the first unanswered one is answered again
    /// after a resume.
    pub fn progress(&self) -> StreamProgress {
        let rejections: Vec<(u64, u32)> =
            self.rejections.iter().copied().filter(|&(s, _)| s < self.seq_of(self.first_open)).collect();
        let fused = (self.first_open - rejections.len()) as u64;
        StreamProgress {
            done_through: self.first_open,
            fused,
            already_fused: self.already_fused,
            rejections,
            resends: self.resends,
        }
    }

    /// Seqs with a final answer beyond `done_through` are few (answers come in order); the
    /// whole stream's counts: (fused, rejected).
    pub fn counts(&self) -> (u64, u64) {
        (self.fused, self.rejections.len() as u64)
    }

    /// Seqs sent and not answered yet (the first `max`).
    pub fn unanswered(&self, max: usize) -> Vec<u64> {
        (self.first_open..self.next_new)
            .filter(|&k| self.outcome[k].is_none())
            .take(max)
            .map(|k| self.seq_of(k))
            .collect()
    }

    fn in_flight(&self) -> usize {
        (self.first_open..self.next_new)
            .filter(|&k| self.outcome[k].is_none() && !self.queue.contains(&k) && self.sends[k] > 0)
            .count()
    }

    /// The measurement to send now, if any: the first queued resend, else (when `new_allowed`,
    /// the stream's pacing) the next new one, as long as fewer than the window are unanswered.
    /// Nothing while holding: then [`SendWindow::wants_probe`] says when to ask (a seq-0 query)
    /// whether a map-fusion is there.
    pub fn next_send(&mut self, new_allowed: bool) -> Option<usize> {
        while let Some(&k) = self.queue.first() {
            if self.outcome[k].is_some() {
                self.queue.remove(&k);
            } else {
                break;
            }
        }
        if self.holding || self.in_flight() >= self.window {
            return None;
        }
        if let Some(&k) = self.queue.first() {
            return Some(k);
        }
        (new_allowed && self.next_new < self.len).then_some(self.next_new)
    }

    /// While holding, whether to send a query (seq 0) now: every [`PROBE_INTERVAL`]. A
    /// map-fusion that gets it answers READY, which ends the hold.
    pub fn wants_probe(&self, now: Instant) -> bool {
        self.holding && self.last_probe.is_none_or(|t| now.duration_since(t) >= PROBE_INTERVAL)
    }

    /// Records that a query was sent.
    pub fn on_probe_sent(&mut self, now: Instant) {
        self.last_probe = Some(now);
    }

    /// Records that measurement `k` was sent and reached `reached` subscribers. A send that
    /// reached none went nowhere: it is not counted, and the stream holds (no measurement goes
    /// out) until a map-fusion announces itself.
    pub fn on_sent(&mut self, k: usize, reached: usize, now: Instant) {
        if k == self.next_new {
            self.next_new += 1;
        }
        self.queue.remove(&k);
        if reached == 0 {
            self.holding = true;
            self.last_probe = Some(now);
            self.queue.insert(k);
            return;
        }
        self.sent_at[k] = Some(now);
        self.sends[k] += 1;
        if self.sends[k] > 1 {
            self.resends += 1;
        }
    }

    /// Queues for resending, in order, every sent and unanswered measurement from `from` on.
    fn requeue_from(&mut self, from: usize) {
        let from = from.max(self.first_open);
        for k in from..self.next_new {
            if self.outcome[k].is_none() {
                self.queue.insert(k);
            }
        }
        if from < self.len {
            self.resent_from = Some(self.seq_of(from));
        }
    }

    fn advance(&mut self) {
        while self.first_open < self.len && self.outcome[self.first_open].is_some() {
            self.first_open += 1;
        }
    }

    /// Takes in one answer of map-fusion (answers to other senders' measurements are
    /// ignored). Fails when map-fusion expects a seq below the stream's first (see
    /// [`InjectError::SeqMismatch`]).
    pub fn on_ack(&mut self, ack: &MeasurementAck) -> Result<(), InjectError> {
        if !ack.is_current_version() {
            return Ok(());
        }
        let Ok(status) = ack.status() else { return Ok(()) };
        // map-fusion has moved past the seq of the last resend: a later gap naming it again
        // is news.
        if self.resent_from.is_some_and(|s| ack.next_seq > s) {
            self.resent_from = None;
        }
        let mismatch = || InjectError::SeqMismatch {
            next_seq: ack.next_seq,
            first: self.first_seq,
            last: self.first_seq + self.len as u64 - 1,
        };
        match status {
            AckStatus::Ready => {
                // A (re)started map-fusion: whatever is unanswered was sent to its
                // predecessor or into the void. (A query's answer, seq 0, says the same.)
                if ack.next_seq < self.first_seq && self.first_open < self.len {
                    return Err(mismatch());
                }
                self.holding = false;
                self.requeue_from(0);
            }
            AckStatus::Retry => {
                let Some(k) = self.index_of(ack.seq) else { return Ok(()) };
                if self.outcome[k].is_some() {
                    return Ok(());
                }
                if ack.reason() == Ok(AckReason::NotDurable) {
                    // It is going down; its successor's READY starts the resend.
                    self.holding = true;
                    self.last_probe = Some(Instant::now());
                    self.queue.insert(k);
                    return Ok(());
                }
                if ack.next_seq < self.first_seq {
                    return Err(mismatch());
                }
                // A gap: the one expected was lost with a map-fusion. Resend from it, in
                // order, once: the gap answers to what was sent before that resend name the
                // same seq, and are old news (the channel keeps order, so the resend reaches
                // map-fusion after them).
                if self.resent_from == Some(ack.next_seq) {
                    return Ok(());
                }
                match self.index_of(ack.next_seq) {
                    Some(j) if self.outcome[j].is_none() => self.requeue_from(j),
                    Some(_) => {}
                    None => return Err(mismatch()),
                }
            }
            AckStatus::Fused | AckStatus::AlreadyFused | AckStatus::Rejected => {
                let Some(k) = self.index_of(ack.seq) else { return Ok(()) };
                if self.outcome[k].is_some() {
                    return Ok(());
                }
                if status == AckStatus::Rejected {
                    self.outcome[k] = Some(Outcome::Rejected(ack.reason));
                    self.rejections.push((ack.seq, ack.reason));
                } else {
                    self.outcome[k] = Some(Outcome::Fused);
                    self.fused += 1;
                }
                if status == AckStatus::AlreadyFused {
                    self.already_fused += 1;
                }
                self.queue.remove(&k);
                self.advance();
            }
        }
        Ok(())
    }

    /// Resends (once, in order) everything unanswered when the oldest unanswered send has had
    /// no answer for `resend_after` (a lost READY, a map-fusion that died silently).
    pub fn on_tick(&mut self, now: Instant, resend_after: Duration) {
        if self.holding {
            return;
        }
        let oldest = (self.first_open..self.next_new)
            .filter(|&k| self.outcome[k].is_none() && !self.queue.contains(&k))
            .filter_map(|k| self.sent_at[k].map(|t| (k, t)))
            .min_by_key(|&(_, t)| t);
        if let Some((k, t)) = oldest
            && now.duration_since(t) > resend_after
        {
            self.requeue_from(k);
        }
    }
}

// ---------------------------------------------------------------------------------------------
// the injector
// ---------------------------------------------------------------------------------------------

/// A connection to a running set for injecting measurements and reading its plans.
pub struct Injector {
    node: IpcNode,
    publisher: TypedPublisher<CopterMeasurement>,
    notifier: Notifier<IpcService>,
    acks: TypedSubscriber<MeasurementAck>,
    ack_listener: Listener<IpcService>,
    plans: TypedSubscriber<CopterPlan>,
    /// Acks received, in order.
    pub received_acks: Vec<MeasurementAck>,
    /// Measurements sent more than once.
    pub resends: u64,
}

/// How [`Injector::send_all`] paces its sends and how long it waits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pacing {
    /// Time between two new images, from the stream's start (`ZERO`: as fast as the window
    /// allows).
    pub interval: Duration,
    /// Resend what has had no answer for this long.
    pub resend_after: Duration,
    /// Give up after this long.
    pub timeout: Duration,
}

/// What [`Injector::send_all`] saw.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct InjectReport {
    /// Measurements fused (or found already fused), by seq.
    pub accepted: Vec<u64>,
    /// Of those, answered ALREADY_FUSED (an earlier send was fused, its answer lost).
    pub already_fused: u64,
    /// Measurements rejected, with the reason.
    pub rejected: Vec<(u64, String)>,
    /// Sends beyond the first of each measurement.
    pub resends: u64,
}

impl InjectReport {
    fn from_window(w: &SendWindow) -> Self {
        let mut report =
            InjectReport { already_fused: w.already_fused, resends: w.resends, ..Default::default() };
        for k in 0..w.len {
            match w.outcome(k) {
                Some(Outcome::Fused) => report.accepted.push(w.seq_of(k)),
                Some(Outcome::Rejected(r)) => {
                    let why = AckReason::try_from(r).map_or("unknown reason", AckReason::describe);
                    report.rejected.push((w.seq_of(k), why.to_string()));
                }
                None => {}
            }
        }
        report
    }

    /// One line: counts, the seqs (listed when few), resends.
    pub fn line(&self) -> String {
        let seqs = |v: &[u64]| match v {
            [] => String::new(),
            v if v.len() <= 20 => format!(" {v:?}"),
            [a, .., b] => format!(" (seqs {a}..={b})"),
            _ => String::new(),
        };
        format!(
            "accepted {} measurement(s){} ({} already fused), rejected {} {:?}, resends {}",
            self.accepted.len(),
            seqs(&self.accepted),
            self.already_fused,
            self.rejected.len(),
            self.rejected,
            self.resends
        )
    }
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
        let ack_listener = wtm_ipc::create_listener(
            &wtm_ipc::open_event(&node, MEASUREMENT_ACK.name)?,
            MEASUREMENT_ACK.name,
        )?;
        let plan_service = wtm_ipc::open_service::<CopterPlan>(&node, &COPTER_PLAN)?;
        let plans = wtm_ipc::create_subscriber(&plan_service, &COPTER_PLAN)?;
        Ok(Self {
            node,
            publisher,
            notifier,
            acks,
            ack_listener,
            plans,
            received_acks: Vec::new(),
            resends: 0,
        })
    }

    /// The node (for callers that open more ports).
    pub fn node(&self) -> &IpcNode {
        &self.node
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

    /// Sends one measurement and notifies; returns how many subscribers it reached.
    fn send_one(&self, setup: &MissionSetup, req: &ImageRequest, seed: u64) -> Result<usize, InjectError> {
        let mut sample = wtm_ipc::loan_zeroed(&self.publisher)?;
        synthesize(setup, camera_id(setup), req, seed, sample.payload_mut())?;
        let reached = sample.send().map_err(|e| wtm_ipc::IpcError::Send { source: e })?;
        self.notifier.notify().map_err(|source| wtm_ipc::IpcError::Notify { source })?;
        Ok(reached)
    }

    /// Sends a query (a measurement with seq 0; only its version is read).
    fn send_query(&self) -> Result<usize, InjectError> {
        let mut sample = wtm_ipc::loan_zeroed(&self.publisher)?;
        let q = sample.payload_mut();
        q.version = CopterMeasurement::VERSION;
        q.seq = 0;
        let reached = sample.send().map_err(|e| wtm_ipc::IpcError::Send { source: e })?;
        self.notifier.notify().map_err(|source| wtm_ipc::IpcError::Notify { source })?;
        Ok(reached)
    }

    /// Asks map-fusion which seq it expects next (a seq-0 query, answered READY), waiting up
    /// to `timeout`; any READY counts (a map-fusion that just started sends one unasked).
    pub fn query_next_seq(&mut self, timeout: Duration) -> Result<u64, InjectError> {
        let until = Instant::now() + timeout;
        let mut last_query: Option<Instant> = None;
        loop {
            while let Ok(Some(s)) = self.acks.receive() {
                let ack = *s.payload();
                self.received_acks.push(ack);
                if ack.is_current_version() && ack.status() == Ok(AckStatus::Ready) {
                    return Ok(ack.next_seq);
                }
            }
            let now = Instant::now();
            if now >= until {
                return Err(InjectError::Nothing(
                    "map-fusion did not answer a query for the next seq: is the set running in this domain?"
                        .into(),
                ));
            }
            if last_query.is_none_or(|t| now.duration_since(t) >= PROBE_INTERVAL) {
                self.send_query()?;
                last_query = Some(now);
            }
            let _ = self.ack_listener.timed_wait(|_| {}, Duration::from_millis(20));
        }
    }

    /// Sends the images in order and waits until map-fusion has answered each one for good.
    /// [`SendWindow`] decides what goes out when (the module docs); `interval` apart from the
    /// first send, or as fast as answers come back. `idle` is called between steps with the
    /// progress so far (a state file's checkpoint, a supervisor step).
    pub fn send_all(
        &mut self,
        setup: &MissionSetup,
        requests: &[ImageRequest],
        seed: u64,
        pacing: Pacing,
        idle: impl FnMut(&SendWindow),
    ) -> Result<InjectReport, InjectError> {
        let first = requests.first().map_or(1, |r| r.seq);
        let window = SendWindow::new(first, requests.len(), MAX_UNANSWERED);
        self.send_window(setup, requests, seed, pacing, window, idle)
    }

    /// [`Injector::send_all`] from a window that may have answered measurements already (a
    /// resumed stream).
    pub fn send_window(
        &mut self,
        setup: &MissionSetup,
        requests: &[ImageRequest],
        seed: u64,
        pacing: Pacing,
        mut window: SendWindow,
        mut idle: impl FnMut(&SendWindow),
    ) -> Result<InjectReport, InjectError> {
        debug_assert!(requests.windows(2).all(|w| w[1].seq == w[0].seq + 1), "consecutive seqs");
        let Pacing { interval, resend_after, timeout } = pacing;
        let started = Instant::now();
        let resumed_at = window.next_new();
        let mut last_answer = Instant::now();
        while !window.is_done() {
            let mut answered = false;
            while let Ok(Some(s)) = self.acks.receive() {
                let ack = *s.payload();
                self.received_acks.push(ack);
                window.on_ack(&ack)?;
                answered = true;
            }
            let now = Instant::now();
            if answered || window.unanswered(1).is_empty() {
                last_answer = now;
            }
            if window.is_done() {
                break;
            }
            if now.duration_since(last_answer) > timeout {
                return Err(InjectError::Timeout {
                    pending: window.unanswered(8),
                    timeout_s: timeout.as_secs_f64(),
                });
            }
            window.on_tick(now, resend_after);
            if window.wants_probe(now) {
                self.send_query()?;
                window.on_probe_sent(now);
            }
            let scheduled = |k: usize| started + interval.saturating_mul(k.saturating_sub(resumed_at) as u32);
            loop {
                let now = Instant::now();
                let new_allowed = window.next_new() < requests.len() && now >= scheduled(window.next_new());
                let Some(k) = window.next_send(new_allowed) else { break };
                let reached = self.send_one(setup, &requests[k], seed)?;
                window.on_sent(k, reached, Instant::now());
                if reached == 0 {
                    break;
                }
            }
            idle(&window);
            // Sleep until an answer, the next scheduled send, or a short tick (a probe, the
            // resend timer).
            let mut wait = Duration::from_millis(if window.holding() { 20 } else { 50 });
            if window.next_new() < requests.len() {
                wait = wait.min(scheduled(window.next_new()).saturating_duration_since(Instant::now()));
            }
            let _ = self.ack_listener.timed_wait(|_| {}, wait.max(Duration::from_micros(200)));
        }
        idle(&window);
        self.resends += window.resends();
        Ok(InjectReport::from_window(&window))
    }
}

// ---------------------------------------------------------------------------------------------
// wheretomap inject
// ---------------------------------------------------------------------------------------------

/// Where `wheretomap inject` takes its images.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum InjectTarget {
    /// One image at each observation of the set's current copter plan.
    Plan,
    /// One image here.
    At([f64; 3]),
    /// `count` images at `rate_hz` (infinite: as fast as answers come back), at `at` or at
    /// random points of the map.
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
    pub scenario: Option<PathBuf>,
    /// Overrides (seed, camera).
    pub overrides: wtm_mission::Overrides,
    /// Where.
    pub target: InjectTarget,
    /// Noise seed.
    pub seed: u64,
    /// Longest wait without an answer.
    pub timeout: Duration,
    /// Keep the stream's state here, so that `resume` can continue it.
    pub state: Option<PathBuf>,
    /// Continue the stream of `state` (its options replace the others).
    pub resume: bool,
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

/// What a stream is, written once when it starts (`inject --state FILE`): enough to send the
/// very same measurements again (the seqs and positions; the readings follow from the
/// scenario and the seed). Its progress goes to `FILE.progress`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StreamState {
    /// Format of this file (1).
    pub format: u32,
    /// The set's domain.
    pub domain: String,
    /// The scenario file (`None`: the built-in default).
    pub scenario: Option<PathBuf>,
    /// The site seed override.
    pub site_seed: Option<u64>,
    /// The camera override.
    pub camera: Option<String>,
    /// The noise seed.
    pub inject_seed: u64,
    /// Images per second (`None`: as fast as answers come back).
    pub rate_hz: Option<f64>,
    /// The seq of the first measurement.
    pub first_seq: u64,
    /// Camera positions `[x, y, z]`, m, one per measurement.
    pub positions: Vec<[f64; 3]>,
}

impl StreamState {
    const FORMAT: u32 = 1;

    fn state_err(path: &Path, detail: impl std::fmt::Display) -> InjectError {
        InjectError::State { path: path.to_path_buf(), detail: detail.to_string() }
    }

    /// Reads a state file.
    pub fn load(path: &Path) -> Result<Self, InjectError> {
        let text = std::fs::read_to_string(path).map_err(|e| Self::state_err(path, e))?;
        let state: Self = serde_json::from_str(&text).map_err(|e| Self::state_err(path, e))?;
        if state.format != Self::FORMAT {
            return Err(Self::state_err(
                path,
                format!("format {}, this build reads {}", state.format, Self::FORMAT),
            ));
        }
        Ok(state)
    }

    /// Writes it (owner-only, atomically: a temp file renamed over it, both synced).
    pub fn save(&self, path: &Path) -> Result<(), InjectError> {
        let text = serde_json::to_string(self).map_err(|e| Self::state_err(path, e))?;
        write_atomically(path, text.as_bytes()).map_err(|e| Self::state_err(path, e))
    }

    /// The progress file beside the state file.
    pub fn progress_path(path: &Path) -> PathBuf {
        let mut p = path.as_os_str().to_owned();
        p.push(".progress");
        PathBuf::from(p)
    }

    /// The saved progress (none yet: nothing answered).
    pub fn load_progress(path: &Path) -> Result<StreamProgress, InjectError> {
        let p = Self::progress_path(path);
        match std::fs::read_to_string(&p) {
            Ok(text) => serde_json::from_str(&text).map_err(|e| Self::state_err(&p, e)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(StreamProgress::default()),
            Err(e) => Err(Self::state_err(&p, e)),
        }
    }

    /// Saves the progress.
    pub fn save_progress(path: &Path, progress: &StreamProgress) -> Result<(), InjectError> {
        let p = Self::progress_path(path);
        let text = serde_json::to_string(progress).map_err(|e| Self::state_err(&p, e))?;
        write_atomically(&p, text.as_bytes()).map_err(|e| Self::state_err(&p, e))
    }
}

/// Writes `bytes` to `path` through `path.tmp` (mode 0600), synced, renamed, directory synced.
fn write_atomically(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    use std::io::Write;
    use std::os::unix::fs::OpenOptionsExt;
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let mut f = std::fs::OpenOptions::new().write(true).create(true).truncate(true).mode(0o600).open(&tmp)?;
    f.write_all(bytes)?;
    f.sync_all()?;
    drop(f);
    std::fs::rename(&tmp, path)?;
    let dir = path.parent().filter(|d| !d.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::File::open(dir)?.sync_all()
}

/// How often a stream with a state file saves its progress.
const PROGRESS_EVERY: Duration = Duration::from_millis(250);

/// `wheretomap inject`: connects to a running set and sends the images (or continues the
/// stream of a state file).
pub fn run_inject(opts: &InjectOptions) -> Result<InjectReport, InjectRunError> {
    use rand::Rng;
    let (state, progress) = if opts.resume {
        let Some(path) = &opts.state else {
            return Err(InjectError::Nothing("--resume needs --state FILE".into()).into());
        };
        let state = StreamState::load(path)?;
        if state.domain != opts.domain {
            return Err(InjectError::State {
                path: path.clone(),
                detail: format!("the stream belongs to domain {}, not {}", state.domain, opts.domain),
            }
            .into());
        }
        (state, StreamState::load_progress(path)?)
    } else {
        let setup = MissionSetup::load_or_default(opts.scenario.as_deref(), &opts.overrides)?;
        let mut injector = Injector::connect(&opts.domain)?;
        let first_seq = injector.query_next_seq(opts.timeout.min(Duration::from_secs(10)))?;
        let (positions, rate_hz): (Vec<[f64; 3]>, Option<f64>) = match opts.target {
            InjectTarget::Plan => {
                let plan = injector
                    .latest_plan(Duration::from_secs(2))
                    .ok_or_else(|| InjectError::Nothing("the set has published no copter plan yet".into()))?;
                if plan.planned().is_empty() {
                    return Err(InjectError::Nothing("the current copter plan has no images".into()).into());
                }
                (plan.planned().iter().map(|o| [o.x_m, o.y_m, o.z_m]).collect(), None)
            }
            InjectTarget::At(p) => (vec![p], None),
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
                (pts, rate_hz.is_finite().then_some(rate_hz))
            }
        };
        let state = StreamState {
            format: StreamState::FORMAT,
            domain: opts.domain.clone(),
            scenario: opts.scenario.clone(),
            site_seed: opts.overrides.seed,
            camera: opts.overrides.camera.clone(),
            inject_seed: opts.seed,
            rate_hz,
            first_seq,
            positions,
        };
        if let Some(path) = &opts.state {
            state.save(path)?;
            StreamState::save_progress(path, &StreamProgress::default())?;
        }
        drop(injector);
        (state, StreamProgress::default())
    };
    let overrides =
        wtm_mission::Overrides { seed: state.site_seed, camera: state.camera.clone(), ..Default::default() };
    let setup = MissionSetup::load_or_default(state.scenario.as_deref(), &overrides)?;
    let mut injector = Injector::connect(&state.domain)?;
    let requests: Vec<ImageRequest> = state
        .positions
        .iter()
        .enumerate()
        .map(|(k, p)| ImageRequest { seq: state.first_seq + k as u64, x: p[0], y: p[1], z: p[2] })
        .collect();
    let interval = state.rate_hz.map_or(Duration::ZERO, |r| Duration::from_secs_f64(1.0 / r));
    let pacing = Pacing { interval, resend_after: Duration::from_secs(3), timeout: opts.timeout };
    let window = SendWindow::resumed(state.first_seq, requests.len(), MAX_UNANSWERED, &progress);
    let mut last_save = Instant::now();
    let mut save_error = None;
    let report = injector.send_window(&setup, &requests, state.inject_seed, pacing, window, |w| {
        if let Some(path) = &opts.state
            && (last_save.elapsed() >= PROGRESS_EVERY || w.is_done())
            && save_error.is_none()
        {
            save_error = StreamState::save_progress(path, &w.progress()).err();
            last_save = Instant::now();
        }
    })?;
    if let Some(e) = save_error {
        return Err(e.into());
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ack(status: AckStatus, seq: u64, reason: AckReason, next_seq: u64) -> MeasurementAck {
        MeasurementAck::new(status, seq, reason, next_seq)
    }

    /// Sends whatever the window allows now, each reaching one subscriber; returns the seqs.
    fn pump(w: &mut SendWindow, now: Instant) -> Vec<u64> {
        let mut sent = Vec::new();
        while let Some(k) = w.next_send(true) {
            w.on_sent(k, 1, now);
            sent.push(w.seq_of(k));
        }
        sent
    }

    #[test]
    fn at_most_a_window_unanswered_and_answers_free_the_way() {
        let now = Instant::now();
        let mut w = SendWindow::new(10, 20, 4);
        assert_eq!(pump(&mut w, now), [10, 11, 12, 13]);
        w.on_ack(&ack(AckStatus::Fused, 10, AckReason::Ok, 11)).expect("ack");
        w.on_ack(&ack(AckStatus::Rejected, 11, AckReason::CellOutsideFootprint, 12)).expect("ack");
        assert_eq!(pump(&mut w, now), [14, 15]);
        assert_eq!(w.progress().done_through, 2);
        assert_eq!(w.resends(), 0);
        assert_eq!(w.outcome(1), Some(Outcome::Rejected(AckReason::CellOutsideFootprint.wire())));
    }

    /// A restarted map-fusion (READY) gets what is unanswered at once, in order, once; the
    /// gap answers its predecessor's leftovers cause afterwards trigger nothing more.
    #[test]
    fn ready_resends_the_unanswered_once_in_order() {
        let now = Instant::now();
        let mut w = SendWindow::new(1, 10, 4);
        assert_eq!(pump(&mut w, now), [1, 2, 3, 4]);
        w.on_ack(&ack(AckStatus::Fused, 1, AckReason::Ok, 2)).expect("ack");
        assert_eq!(pump(&mut w, now), [5]);
        // map-fusion dies with 2..=5 unanswered: the window is full, nothing more goes out.
        assert!(pump(&mut w, now).is_empty());
        w.on_ack(&ack(AckStatus::Ready, 0, AckReason::Ok, 2)).expect("ready");
        assert_eq!(pump(&mut w, now), [2, 3, 4, 5]);
        assert_eq!(w.resends(), 4);
        // A gap answer for something its predecessor's leftovers (none here) or our sends
        // before the READY caused, naming the seq just resent from: nothing more.
        w.on_ack(&ack(AckStatus::Retry, 3, AckReason::SeqGap, 2)).expect("old gap");
        assert!(pump(&mut w, now).is_empty());
        // The new instance fuses 2, then answers the rest.
        for s in 2..=5 {
            w.on_ack(&ack(AckStatus::Fused, s, AckReason::Ok, s + 1)).expect("ack");
        }
        assert_eq!(pump(&mut w, now), [6, 7, 8, 9]);
        assert_eq!(w.resends(), 4);
    }

    /// Gap answers: the first one resends from the missing seq; the others, for sends that
    /// were already ahead of that resend, resend nothing more.
    #[test]
    fn a_burst_of_gap_answers_resends_once() {
        let now = Instant::now();
        let mut w = SendWindow::new(1, 10, 8);
        assert_eq!(pump(&mut w, now), [1, 2, 3, 4, 5, 6, 7, 8]);
        // 1 and 2 were lost with a map-fusion; the new one gets 3.. and refuses them.
        w.on_ack(&ack(AckStatus::Retry, 3, AckReason::SeqGap, 1)).expect("gap");
        assert_eq!(pump(&mut w, now), [1, 2, 3, 4, 5, 6, 7, 8]);
        for s in 4..=8 {
            w.on_ack(&ack(AckStatus::Retry, s, AckReason::SeqGap, 1)).expect("gap");
        }
        assert!(pump(&mut w, now).is_empty(), "no second resend");
        assert_eq!(w.resends(), 8);
        // The resends arrive in order.
        for s in 1..=8 {
            w.on_ack(&ack(AckStatus::Fused, s, AckReason::Ok, s + 1)).expect("ack");
        }
        assert_eq!(w.progress().done_through, 8);
        assert_eq!(pump(&mut w, now), [9, 10]);
    }

    /// A send that reaches no map-fusion holds the stream (no sends into the void, and that
    /// send is not counted), asks with a query every PROBE_INTERVAL, and READY resumes it with
    /// what is unanswered, in order.
    #[test]
    fn no_map_fusion_holds_the_stream() {
        let t0 = Instant::now();
        let mut w = SendWindow::new(1, 10, 3);
        let first_two: Vec<u64> = (0..2)
            .map(|_| {
                let k = w.next_send(true).expect("a send");
                w.on_sent(k, 1, t0);
                w.seq_of(k)
            })
            .collect();
        assert_eq!(first_two, [1, 2]);
        let k = w.next_send(true).expect("third");
        w.on_sent(k, 0, t0);
        assert!(w.holding());
        assert_eq!(w.next_send(true), None, "nothing while holding");
        assert!(!w.wants_probe(t0 + Duration::from_millis(50)));
        assert!(w.wants_probe(t0 + PROBE_INTERVAL));
        w.on_probe_sent(t0 + PROBE_INTERVAL);
        assert!(!w.wants_probe(t0 + PROBE_INTERVAL));
        // 1 and 2 went to the map-fusion that died; its successor announces itself.
        w.on_ack(&ack(AckStatus::Ready, 0, AckReason::Ok, 1)).expect("ready");
        assert!(!w.holding());
        assert_eq!(pump(&mut w, t0 + PROBE_INTERVAL), [1, 2, 3]);
        assert_eq!(w.resends(), 2, "1 and 2 again; 3 reached nobody before");
    }

    #[test]
    fn silence_resends_after_the_timeout_once() {
        let t0 = Instant::now();
        let mut w = SendWindow::new(1, 3, 4);
        assert_eq!(pump(&mut w, t0), [1, 2, 3]);
        w.on_tick(t0 + Duration::from_secs(1), Duration::from_secs(3));
        assert!(pump(&mut w, t0 + Duration::from_secs(1)).is_empty());
        let t1 = t0 + Duration::from_secs(4);
        w.on_tick(t1, Duration::from_secs(3));
        assert_eq!(pump(&mut w, t1), [1, 2, 3]);
        w.on_tick(t1 + Duration::from_secs(1), Duration::from_secs(3));
        assert!(pump(&mut w, t1 + Duration::from_secs(1)).is_empty());
    }

    #[test]
    fn a_journal_that_expects_an_earlier_seq_is_named() {
        let now = Instant::now();
        let mut w = SendWindow::new(100, 5, 4);
        pump(&mut w, now);
        let e = w.on_ack(&ack(AckStatus::Ready, 0, AckReason::Ok, 1)).expect_err("mismatch");
        assert!(e.to_string().contains("expects seq 1"), "{e}");
        // Answers to other senders' seqs are not ours.
        let mut w = SendWindow::new(100, 5, 4);
        pump(&mut w, now);
        w.on_ack(&ack(AckStatus::Fused, 7, AckReason::Ok, 8)).expect("not ours");
        assert_eq!(w.progress().fused, 0);
    }

    #[test]
    fn a_resumed_window_starts_after_what_was_answered() {
        let now = Instant::now();
        let done = StreamProgress {
            done_through: 3,
            fused: 2,
            already_fused: 0,
            rejections: vec![(51, AckReason::BadReading.wire())],
            resends: 2,
        };
        let mut w = SendWindow::resumed(50, 6, 4, &done);
        assert_eq!(pump(&mut w, now), [53, 54, 55]);
        assert_eq!(w.progress(), done);
        assert_eq!(w.outcome(1), Some(Outcome::Rejected(AckReason::BadReading.wire())));
        assert_eq!(w.resends(), 2);
    }
}
