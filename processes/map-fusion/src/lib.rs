//! map-fusion's decisions, as a library a test can drive without IPC: what becomes of each
//! copter measurement ([`Fusion::handle`]), what map-fusion answers ([`Answer`], turned into a
//! [`MeasurementAck`] by [`Fusion::ack`]), and what a measurement must satisfy to be fused
//! ([`validate`]).
//!
//! # The rules (docs/ipc-layout.md, "Measurement sequence")
//!
//! One sequence for the whole set. map-fusion decides each seq once, in order, from 1: it
//! expects `next_seq`, and a decided seq (fused, or rejected for its contents) is never
//! decided again. A measurement is looked at in this order:
//! 1. a payload version this build does not read: REJECTED `BAD_VERSION` (nothing else is
//!    read, nothing decided);
//! 2. `seq` 0: a query, answered READY with `next_seq`;
//! 3. `seq > next_seq`: RETRY `SEQ_GAP` (send again from `next_seq`, in order);
//! 4. its contents ([`validate`]): refused with the reason of the first problem found. If its
//!    seq is `next_seq`, the refusal decides the seq (journaled, durable before the answer):
//!    REJECTED, and the next measurement takes the following seq. Below `next_seq` it
//!    decides nothing (REJECTED all the same);
//! 5. a valid measurement below `next_seq`: ALREADY_FUSED if its contents are those of the
//!    measurement fused with that seq (CRC-32 of the journal record, remembered for the last
//!    [`DIGEST_MEMORY`] decided seqs, and after a restart for every seq whose record the
//!    journal still holds), else REJECTED `SEQ_REUSED`;
//! 6. a valid measurement with `seq == next_seq`: journaled and flushed, then fused: FUSED.
//!
//! A journal that fails to make a decision durable answers RETRY `NOT_DURABLE` and marks the
//! state failed ([`Fusion::failure`]): the process must exit and restart (recovery then
//! rebuilds everything that was made durable). [`Fusion::handle_deferred`] and
//! [`Fusion::commit`] decide a group of measurements with one `fdatasync`.

#![deny(missing_docs)]

use std::path::{Path, PathBuf};

use wtm_belief::{BeliefCell, CameraModel, CellReading, Footprint, Grid};
use wtm_ipc::{
    AckReason, AckStatus, CopterMeasurement, MAX_CELLS_PER_MEASUREMENT, MeasurementAck,
    ROVER_ODOMETRY_CAMERA, Versioned,
};
use wtm_journal::{
    Journal, JournalError, JournalMeasurement, JournalOptions, JournalRejection, Recovery, measurement_crc,
};
use wtm_mission::MissionSetup;
use wtm_runtime::MeasurementFigures;

/// Decided seqs whose contents map-fusion remembers while it runs (a resend of one of them is
/// recognised as such; an older seq sent again is answered `SEQ_REUSED`).
pub const DIGEST_MEMORY: usize = 4096;

/// Relative tolerance of the noise checks: the image's `noise_var` against the camera
/// model's `w` at its altitude, and each reading's against the image's times the texture.
/// Both sides compute in `f64` and round to `f32`, which differs by far less.
pub const NOISE_TOLERANCE: f64 = 1e-4;

/// A cell's centre may lie this far outside the stated footprint (metres) and still count as
/// inside: the pose travels as `f32`, and a sender may have computed the footprint from the
/// unrounded pose.
pub const FOOTPRINT_SLACK_M: f64 = 1e-3;

/// Where map-fusion keeps its journal when `--journal DIR` is not given: per domain, in the
/// temp directory; returns `(top, dir)` for [`Journal::open_under`]:
/// `$TMPDIR/wheretomap-<domain>` and its `journal` directory.
pub fn default_journal_location(domain: &str) -> (PathBuf, PathBuf) {
    let top = wtm_ipc::domain_state_dir(domain);
    let dir = top.join("journal");
    (top, dir)
}

/// Why a measurement's contents are refused: the reason, and the position in `cells` of the
/// reading at fault (when one is).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Refusal {
    /// The ack reason.
    pub reason: AckReason,
    /// Position of the offending reading in `cells`.
    pub position: Option<u32>,
}

impl Refusal {
    fn of(reason: AckReason) -> Self {
        Self { reason, position: None }
    }
    fn at(reason: AckReason, position: usize) -> Self {
        Self { reason, position: Some(position as u32) }
    }
}

impl core::fmt::Display for Refusal {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self.position {
            Some(p) => write!(f, "{} ({}, reading {p})", self.reason.describe(), self.reason.name()),
            None => write!(f, "{} ({})", self.reason.describe(), self.reason.name()),
        }
    }
}

/// What a measurement is checked against.
#[derive(Debug, Clone)]
pub struct ValidationContext<'a> {
    /// The grid.
    pub grid: &'a Grid,
    /// The camera presets, indexed by `camera_id`.
    pub cameras: &'a [CameraModel],
    /// Per-cell noise factor of the site.
    pub texture: &'a [f32],
    /// Lowest imaging altitude, m.
    pub altitude_min_m: f64,
    /// Highest imaging altitude, m.
    pub altitude_max_m: f64,
    /// Noise variance of the rover's own readings (`campaign.rover_noise_var`), when the
    /// scenario has a campaign; without one, odometry measurements are `UNKNOWN_CAMERA`.
    pub rover_noise_var: Option<f64>,
}

fn normal_positive(v: f32) -> bool {
    v.is_normal() && v > 0.0
}

/// Checks everything a measurement claims, in this order (the first problem is the answer):
/// `cell_count` (`EMPTY`, `TOO_MANY_CELLS`), `camera_id` (`UNKNOWN_CAMERA`), the pose
/// (`POSE_OUTSIDE_MAP` for x, y not finite or outside `[0, width] x [0, height]` m, `BAD_YAW`,
/// `ALTITUDE_OUT_OF_RANGE`), the image's noise (`BAD_NOISE` unless positive, finite and
/// normal; `IMAGE_NOISE_MISMATCH` unless within [`NOISE_TOLERANCE`] of the camera model's `w`
/// at `z_m`), then every reading in order: its index (`CELL_OUTSIDE_MAP`,
/// `CELLS_NOT_ASCENDING` unless above the previous one), its centre inside the stated pose's
/// footprint (`CELL_OUTSIDE_FOOTPRINT`, [`FOOTPRINT_SLACK_M`]), its value (`BAD_READING`
/// unless finite), its noise (`BAD_NOISE`; `CELL_NOISE_TOO_LOW` below the image's noise times
/// the cell's texture factor, less [`NOISE_TOLERANCE`]). On success `readings` holds the
/// readings in order (cleared first; no allocation within its capacity).
///
/// A measurement of the rover's own odometry (`camera_id` [`ROVER_ODOMETRY_CAMERA`]) has no
/// camera: see [`validate_odometry`].
pub fn validate(
    m: &CopterMeasurement,
    ctx: &ValidationContext<'_>,
    readings: &mut Vec<CellReading>,
) -> Result<(), Refusal> {
    readings.clear();
    let n = m.cell_count as usize;
    if n == 0 {
        return Err(Refusal::of(AckReason::Empty));
    }
    if n > MAX_CELLS_PER_MEASUREMENT {
        return Err(Refusal::of(AckReason::TooManyCells));
    }
    if m.camera_id == ROVER_ODOMETRY_CAMERA {
        return validate_odometry(m, ctx, readings);
    }
    let Some(camera) = ctx.cameras.get(m.camera_id as usize) else {
        return Err(Refusal::of(AckReason::UnknownCamera));
    };
    let (w_m, h_m) = ctx.grid.extent_m();
    let (x, y, z, yaw) = (m.x_m as f64, m.y_m as f64, m.z_m as f64, m.yaw_rad as f64);
    if !(x.is_finite() && y.is_finite() && (0.0..=w_m).contains(&x) && (0.0..=h_m).contains(&y)) {
        return Err(Refusal::of(AckReason::PoseOutsideMap));
    }
    if !yaw.is_finite() {
        return Err(Refusal::of(AckReason::BadYaw));
    }
    if !(z.is_finite() && (ctx.altitude_min_m..=ctx.altitude_max_m).contains(&z)) {
        return Err(Refusal::of(AckReason::AltitudeOutOfRange));
    }
    if !normal_positive(m.noise_var) {
        return Err(Refusal::of(AckReason::BadNoise));
    }
    let (Ok(w_model), Ok(side)) = (camera.noise_var(z), camera.footprint_side_m(z)) else {
        return Err(Refusal::of(AckReason::AltitudeOutOfRange));
    };
    let w = m.noise_var as f64;
    if (w - w_model).abs() > NOISE_TOLERANCE * w_model {
        return Err(Refusal::of(AckReason::ImageNoiseMismatch));
    }
    let footprint = Footprint::new(x, y, side + 2.0 * FOOTPRINT_SLACK_M, yaw);
    let cells = ctx.grid.cells();
    let mut previous: Option<u32> = None;
    for (k, c) in m.valid_cells().iter().enumerate() {
        let i = c.index as usize;
        if i >= cells {
            return Err(Refusal::at(AckReason::CellOutsideMap, k));
        }
        if previous.is_some_and(|p| c.index <= p) {
            return Err(Refusal::at(AckReason::CellsNotAscending, k));
        }
        previous = Some(c.index);
        let (cx, cy) = ctx.grid.centre_of(c.index);
        if !footprint.contains(cx, cy) {
            return Err(Refusal::at(AckReason::CellOutsideFootprint, k));
        }
        if !c.reading.is_finite() {
            return Err(Refusal::at(AckReason::BadReading, k));
        }
        if !normal_positive(c.noise_var) {
            return Err(Refusal::at(AckReason::BadNoise, k));
        }
        let texture = ctx.texture.get(i).copied().unwrap_or(1.0) as f64;
        if (c.noise_var as f64) < w * texture * (1.0 - NOISE_TOLERANCE) {
            return Err(Refusal::at(AckReason::CellNoiseTooLow, k));
        }
    }
    readings.extend(m.valid_cells().iter().map(|c| CellReading {
        index: c.index,
        value: c.reading,
        noise_var: c.noise_var,
    }));
    Ok(())
}

/// The checks of a measurement of the rover's own odometry, after its `cell_count`: the
/// scenario has a campaign (else `UNKNOWN_CAMERA`); the pose, the rover's position, inside the
/// map (`POSE_OUTSIDE_MAP`) with a finite yaw (`BAD_YAW`) and `z_m` 0
/// (`ALTITUDE_OUT_OF_RANGE`); `noise_var` positive, finite and normal (`BAD_NOISE`) and within
/// [`NOISE_TOLERANCE`] of `campaign.rover_noise_var` (`IMAGE_NOISE_MISMATCH`); then every
/// reading as an image's, but with no footprint: its index (`CELL_OUTSIDE_MAP`,
/// `CELLS_NOT_ASCENDING`), value (`BAD_READING`) and noise (`BAD_NOISE`, `CELL_NOISE_TOO_LOW`
/// below the measurement's `noise_var`).
pub fn validate_odometry(
    m: &CopterMeasurement,
    ctx: &ValidationContext<'_>,
    readings: &mut Vec<CellReading>,
) -> Result<(), Refusal> {
    readings.clear();
    let Some(v_model) = ctx.rover_noise_var else {
        return Err(Refusal::of(AckReason::UnknownCamera));
    };
    let (w_m, h_m) = ctx.grid.extent_m();
    let (x, y) = (m.x_m as f64, m.y_m as f64);
    if !(x.is_finite() && y.is_finite() && (0.0..=w_m).contains(&x) && (0.0..=h_m).contains(&y)) {
        return Err(Refusal::of(AckReason::PoseOutsideMap));
    }
    if !m.yaw_rad.is_finite() {
        return Err(Refusal::of(AckReason::BadYaw));
    }
    if m.z_m != 0.0 {
        return Err(Refusal::of(AckReason::AltitudeOutOfRange));
    }
    if !normal_positive(m.noise_var) {
        return Err(Refusal::of(AckReason::BadNoise));
    }
    let v = m.noise_var as f64;
    if (v - v_model).abs() > NOISE_TOLERANCE * v_model {
        return Err(Refusal::of(AckReason::ImageNoiseMismatch));
    }
    let cells = ctx.grid.cells();
    let mut previous: Option<u32> = None;
    for (k, c) in m.valid_cells().iter().enumerate() {
        if c.index as usize >= cells {
            return Err(Refusal::at(AckReason::CellOutsideMap, k));
        }
        if previous.is_some_and(|p| c.index <= p) {
            return Err(Refusal::at(AckReason::CellsNotAscending, k));
        }
        previous = Some(c.index);
        if !c.reading.is_finite() {
            return Err(Refusal::at(AckReason::BadReading, k));
        }
        if !normal_positive(c.noise_var) {
            return Err(Refusal::at(AckReason::BadNoise, k));
        }
        if (c.noise_var as f64) < v * (1.0 - NOISE_TOLERANCE) {
            return Err(Refusal::at(AckReason::CellNoiseTooLow, k));
        }
    }
    readings.extend(m.valid_cells().iter().map(|c| CellReading {
        index: c.index,
        value: c.reading,
        noise_var: c.noise_var,
    }));
    Ok(())
}

/// What [`Fusion::handle`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Answer {
    /// The ack status.
    pub status: AckStatus,
    /// The ack reason.
    pub reason: AckReason,
    /// The reading at fault, for a refusal about one reading.
    pub position: Option<u32>,
    /// Whether the answer decided the measurement's seq (fused, or rejected at `next_seq`).
    pub decided: bool,
}

impl Answer {
    fn new(status: AckStatus, reason: AckReason) -> Self {
        Self { status, reason, position: None, decided: false }
    }
    /// Whether the belief changed.
    pub fn fused(&self) -> bool {
        self.status == AckStatus::Fused
    }
    /// The answer to a measurement whose decision could not be made durable.
    pub fn not_durable() -> Self {
        Self::new(AckStatus::Retry, AckReason::NotDurable)
    }
}

/// Why map-fusion's state could not be opened.
#[derive(Debug, thiserror::Error)]
pub enum FusionError {
    /// The journal refused to open (insecure directory, wrong belief size, I/O).
    #[error("journal: {0}")]
    Journal(#[from] JournalError),
    /// A camera preset of the scenario is invalid.
    #[error("scenario: {0}")]
    Scenario(#[from] wtm_scenario::ScenarioError),
}

/// Contents of recently decided seqs, by seq (seqs are decided without gaps, so a slot per
/// `seq % DIGEST_MEMORY`).
#[derive(Debug)]
struct Digests {
    slots: Box<[(u64, u32, bool)]>,
}

impl Digests {
    fn new() -> Self {
        Self { slots: vec![(0, 0, false); DIGEST_MEMORY].into_boxed_slice() }
    }
    fn insert(&mut self, seq: u64, crc: u32, fused: bool) {
        self.slots[(seq % DIGEST_MEMORY as u64) as usize] = (seq, crc, fused);
    }
    /// `(crc, fused)` of `seq`, if remembered.
    fn get(&self, seq: u64) -> Option<(u32, bool)> {
        let (s, crc, fused) = self.slots[(seq % DIGEST_MEMORY as u64) as usize];
        (s == seq && seq != 0).then_some((crc, fused))
    }
}

/// The belief and everything map-fusion decides about measurements.
pub struct Fusion {
    setup: MissionSetup,
    cameras: Vec<CameraModel>,
    journal: Journal,
    belief: Vec<BeliefCell>,
    readings: Vec<CellReading>,
    digests: Digests,
    next_seq: u64,
    fused: u64,
    retried: u64,
    duplicate: u64,
    refused: u64,
    failure: Option<String>,
    /// No snapshot before this many decisions (set after a failed one).
    snapshot_retry_at: u64,
}

impl core::fmt::Debug for Fusion {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Fusion")
            .field("next_seq", &self.next_seq)
            .field("figures", &self.figures())
            .field("failure", &self.failure)
            .finish_non_exhaustive()
    }
}

impl Fusion {
    /// Opens the journal in `dir` (inside the tree whose top is `top`, see
    /// [`Journal::open_under`]) and rebuilds the belief from it on the setup's prior.
    pub fn open(
        setup: MissionSetup,
        top: &Path,
        dir: &Path,
        options: JournalOptions,
    ) -> Result<(Self, Recovery), FusionError> {
        let cameras = setup
            .scenario
            .cameras
            .iter()
            .map(|c| setup.scenario.camera(&c.name))
            .collect::<Result<_, _>>()?;
        let (journal, mut recovery) = Journal::open_under(top, dir, setup.site.prior.cells(), options)?;
        let mut digests = Digests::new();
        for d in &recovery.decided {
            digests.insert(d.seq, d.crc, d.fused);
        }
        let last = journal.last_seq();
        let belief = std::mem::take(&mut recovery.cells);
        recovery.cells = Vec::new();
        let fusion = Self {
            fused: last.saturating_sub(journal.rejected()),
            cameras,
            journal,
            belief,
            readings: Vec::with_capacity(MAX_CELLS_PER_MEASUREMENT),
            digests,
            next_seq: last + 1,
            retried: 0,
            duplicate: 0,
            refused: 0,
            failure: None,
            snapshot_retry_at: 0,
            setup,
        };
        Ok((fusion, recovery))
    }

    /// The mission setup.
    pub fn setup(&self) -> &MissionSetup {
        &self.setup
    }

    /// The fused belief.
    pub fn belief(&self) -> &[BeliefCell] {
        &self.belief
    }

    /// The seq expected next; every seq below it is decided.
    pub fn next_seq(&self) -> u64 {
        self.next_seq
    }

    /// The last decided seq (0: none).
    pub fn last_decided(&self) -> u64 {
        self.next_seq - 1
    }

    /// The heartbeat's measurement figures. `fused` is the decided seqs less the rejected
    /// ones (seqs are decided without gaps from 1).
    pub fn figures(&self) -> MeasurementFigures {
        MeasurementFigures {
            fused: self.fused,
            rejected: self.journal.rejected(),
            retried: self.retried,
            duplicate: self.duplicate,
            refused: self.refused,
            next_seq: self.next_seq,
        }
    }

    /// Set when the journal failed: the process must exit (and be restarted) rather than go
    /// on; every later measurement is answered RETRY `NOT_DURABLE`.
    pub fn failure(&self) -> Option<&str> {
        self.failure.as_deref()
    }

    /// The journal.
    pub fn journal(&self) -> &Journal {
        &self.journal
    }

    /// The start-up announcement (and the answer to a query): READY with `next_seq`.
    pub fn ready(&self) -> MeasurementAck {
        MeasurementAck::new(AckStatus::Ready, 0, AckReason::Ok, self.next_seq)
    }

    /// The ack of an answer to the measurement with `seq`.
    pub fn ack(&self, seq: u64, answer: &Answer) -> MeasurementAck {
        MeasurementAck::new(answer.status, seq, answer.reason, self.next_seq)
    }

    fn context(&self) -> ValidationContext<'_> {
        ValidationContext {
            grid: self.setup.grid(),
            cameras: &self.cameras,
            texture: &self.setup.site.texture,
            altitude_min_m: self.setup.constraints.altitude_min_m,
            altitude_max_m: self.setup.constraints.altitude_max_m,
            rover_noise_var: self.setup.scenario.campaign.as_ref().map(|c| c.rover_noise_var),
        }
    }

    fn not_durable(&mut self, e: JournalError) -> Answer {
        self.failure = Some(e.to_string());
        self.retried += 1;
        Answer::not_durable()
    }

    /// Decides what becomes of one measurement (the rules of the crate docs) and makes the
    /// decision durable before it returns. The belief changes only on FUSED. Allocation-free.
    pub fn handle(&mut self, m: &CopterMeasurement) -> Answer {
        let answer = self.handle_deferred(m);
        if answer.decided && !self.commit() {
            return Answer::not_durable();
        }
        answer
    }

    /// [`Fusion::handle`] without making the decision durable: a group of measurements then
    /// costs one `fdatasync` ([`Fusion::commit`]). Answer none of them before the commit
    /// succeeded; if it fails, answer every deciding one RETRY `NOT_DURABLE` (the process then
    /// exits, and its restart recovers what reached the disk). A FUSED answer has already
    /// changed [`Fusion::belief`]: publish it only after the commit.
    pub fn handle_deferred(&mut self, m: &CopterMeasurement) -> Answer {
        if !m.is_current_version() {
            self.refused += 1;
            return Answer::new(AckStatus::Rejected, AckReason::BadVersion);
        }
        if m.seq == 0 {
            return Answer::new(AckStatus::Ready, AckReason::Ok);
        }
        if self.failure.is_some() {
            self.retried += 1;
            return Answer::new(AckStatus::Retry, AckReason::NotDurable);
        }
        if m.seq > self.next_seq {
            self.retried += 1;
            return Answer::new(AckStatus::Retry, AckReason::SeqGap);
        }
        let mut readings = std::mem::take(&mut self.readings);
        let checked = validate(m, &self.context(), &mut readings);
        let answer = self.decide(m, checked, &readings);
        self.readings = readings;
        answer
    }

    fn decide(
        &mut self,
        m: &CopterMeasurement,
        checked: Result<(), Refusal>,
        readings: &[CellReading],
    ) -> Answer {
        if let Err(refusal) = checked {
            let mut answer = Answer::new(AckStatus::Rejected, refusal.reason);
            answer.position = refusal.position;
            if m.seq < self.next_seq {
                self.refused += 1;
                return answer;
            }
            let record = JournalRejection {
                seq: m.seq,
                reason: refusal.reason.wire(),
                camera_id: m.camera_id,
                pose: [m.x_m, m.y_m, m.z_m, m.yaw_rad],
            };
            return match self.journal.append_rejection_deferred(&record) {
                Ok(_) => {
                    self.digests.insert(m.seq, 0, false);
                    self.next_seq += 1;
                    answer.decided = true;
                    answer
                }
                Err(e) => self.not_durable(e),
            };
        }
        let record = JournalMeasurement {
            seq: m.seq,
            camera_id: m.camera_id,
            x_m: m.x_m,
            y_m: m.y_m,
            z_m: m.z_m,
            yaw_rad: m.yaw_rad,
            readings,
        };
        let crc = measurement_crc(&record);
        if m.seq < self.next_seq {
            return match self.digests.get(m.seq) {
                Some((known, true)) if known == crc => {
                    self.duplicate += 1;
                    Answer::new(AckStatus::AlreadyFused, AckReason::Ok)
                }
                _ => {
                    self.refused += 1;
                    Answer::new(AckStatus::Rejected, AckReason::SeqReused)
                }
            };
        }
        // Journaled, then fused; answered only once the commit made it durable, so an answered
        // measurement survives any crash.
        match self.journal.append_deferred(&record) {
            Ok(()) => {
                // Cannot fail: the journal validated the same readings against the same grid.
                let _ = wtm_belief::fuse_readings(&mut self.belief, readings);
                self.digests.insert(m.seq, crc, true);
                self.next_seq += 1;
                self.fused += 1;
                Answer { status: AckStatus::Fused, reason: AckReason::Ok, position: None, decided: true }
            }
            Err(e) => self.not_durable(e),
        }
    }

    /// Makes the decisions since the last commit durable (one `fdatasync`). `false`: the
    /// journal failed, [`Fusion::failure`] says why, and the process must exit.
    pub fn commit(&mut self) -> bool {
        match self.journal.commit() {
            Ok(()) => true,
            Err(e) => {
                self.failure = Some(e.to_string());
                false
            }
        }
    }

    /// Whether a journal snapshot is due (`snapshot_every` records since the last one; after
    /// a failed snapshot, not before `snapshot_every` more decisions).
    pub fn snapshot_due(&self) -> bool {
        self.journal.records_since_snapshot() >= self.journal.options().snapshot_every
            && self.last_decided() >= self.snapshot_retry_at
    }

    /// Writes a journal snapshot if one is due (see [`Journal::maybe_snapshot`]). A failure
    /// loses nothing (the log still holds every record); the next try waits for
    /// `snapshot_every` more decisions.
    pub fn maybe_snapshot(&mut self) -> Result<bool, JournalError> {
        if !self.snapshot_due() {
            return Ok(false);
        }
        match self.journal.maybe_snapshot(&self.belief) {
            Ok(s) => Ok(s.is_some()),
            Err(e) => {
                self.snapshot_retry_at = self.last_decided() + self.journal.options().snapshot_every;
                Err(e)
            }
        }
    }
}
