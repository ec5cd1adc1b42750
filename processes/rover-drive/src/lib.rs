//! rover-drive's own decisions, as a library a test can drive without IPC (the campaign's
//! steps are [`wtm_campaign::Progress`]'s): which fused belief a rover path was planned on
//! ([`BeliefLog`]), when to send the pending measurement again and what map-fusion's answers
//! mean for it ([`Sender`]), the measurements' payloads ([`write_measurement`]), and the
//! campaign's progress on disk ([`SavedProgress`]).

#![deny(missing_docs)]

use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use wtm_belief::CellReading;
use wtm_campaign::{CampaignSettings, MeasurementKind, PendingMeasurement, Progress};
use wtm_ipc::{
    AckReason, AckStatus, CopterMeasurement, MAX_CELLS_PER_MEASUREMENT, MeasuredCell, MeasurementAck,
    ROVER_ODOMETRY_CAMERA, Versioned,
};
use wtm_mission::MissionSetup;

/// How long an unanswered measurement waits before it is sent again.
pub const RESEND_AFTER: Duration = Duration::from_secs(2);

/// Fused beliefs remembered by [`BeliefLog`].
pub const BELIEF_LOG: usize = 32;

/// The `(belief seq, source_measurement_seq)` of the last [`BELIEF_LOG`] fused beliefs
/// received: a rover path names the belief it was planned on by its seq, and answers a plan
/// request only if that belief holds the request's measurements.
#[derive(Debug, Clone)]
pub struct BeliefLog {
    entries: [(u64, u64); BELIEF_LOG],
    next: usize,
}

impl Default for BeliefLog {
    fn default() -> Self {
        Self { entries: [(0, 0); BELIEF_LOG], next: 0 }
    }
}

impl BeliefLog {
    /// Records a fused belief.
    pub fn record(&mut self, seq: u64, source_measurement_seq: u64) {
        self.entries[self.next % BELIEF_LOG] = (seq, source_measurement_seq);
        self.next += 1;
    }

    /// The measurements belief `seq` holds (its `source_measurement_seq`), if it is known.
    pub fn version_of(&self, seq: u64) -> Option<u64> {
        self.entries.iter().find(|(s, _)| *s == seq && seq != 0).map(|(_, v)| *v)
    }
}

/// What an answer of map-fusion means for the pending measurement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AckEvent {
    /// It is fused (now, or by an earlier send).
    Fused(u64),
    /// It is refused for good: the campaign cannot go on as the single-process one.
    Refused(u64, AckReason),
    /// map-fusion's journal does not hold the measurements the campaign counts on (it expects
    /// `next_seq` while the pending measurement is `pending`).
    Mismatch {
        /// The seq map-fusion expects.
        next_seq: u64,
        /// The pending seq.
        pending: u64,
    },
    /// Nothing for us.
    Nothing,
}

/// One measurement at a time: sent, answered, sent again when map-fusion (re)starts, asks
/// for it, or has not answered within [`RESEND_AFTER`]. A send again carries the same seq and
/// readings, so map-fusion answers ALREADY_FUSED when it had fused it.
#[derive(Debug, Clone, Default)]
pub struct Sender {
    pending: Option<u64>,
    sent_at: Option<Instant>,
    due: bool,
    sends: u64,
}

impl Sender {
    /// Whether to send measurement `seq` now (the pending one, if any): a new one, a resend
    /// asked for, or an overdue one.
    pub fn want_send(&mut self, seq: Option<u64>, now: Instant) -> bool {
        if seq != self.pending {
            self.pending = seq;
            self.sent_at = None;
            self.due = seq.is_some();
        }
        self.pending.is_some()
            && (self.due || self.sent_at.is_none_or(|t| now.duration_since(t) >= RESEND_AFTER))
    }

    /// `seq` was sent (if it reached no map-fusion, its READY or the timeout sends it again).
    pub fn on_sent(&mut self, seq: u64, now: Instant) {
        if Some(seq) == self.pending {
            self.sent_at = Some(now);
            self.due = false;
            self.sends += 1;
        }
    }

    /// Sends so far (resends included).
    pub fn sends(&self) -> u64 {
        self.sends
    }

    /// Takes in one answer of map-fusion.
    pub fn on_ack(&mut self, ack: &MeasurementAck) -> AckEvent {
        let (Some(pending), true) = (self.pending, ack.is_current_version()) else {
            return AckEvent::Nothing;
        };
        let Ok(status) = ack.status() else { return AckEvent::Nothing };
        match status {
            AckStatus::Ready => {
                if ack.next_seq < pending {
                    return AckEvent::Mismatch { next_seq: ack.next_seq, pending };
                }
                // A (re)started map-fusion: send again (it answers ALREADY_FUSED if it had it).
                self.due = true;
                AckEvent::Nothing
            }
            _ if ack.seq != pending => AckEvent::Nothing,
            AckStatus::Fused | AckStatus::AlreadyFused => {
                self.pending = None;
                AckEvent::Fused(pending)
            }
            AckStatus::Rejected => AckEvent::Refused(pending, ack.reason().unwrap_or(AckReason::Ok)),
            AckStatus::Retry => match ack.reason() {
                Ok(AckReason::SeqGap) if ack.next_seq < pending => {
                    AckEvent::Mismatch { next_seq: ack.next_seq, pending }
                }
                // Not durable: map-fusion restarts, and its READY sends it again.
                _ => AckEvent::Nothing,
            },
        }
    }
}

/// Why a measurement could not be written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MeasurementError {
    /// More readings than a measurement holds.
    #[error("{cells} readings, a measurement holds {max}")]
    TooManyCells {
        /// Readings.
        cells: usize,
        /// [`MAX_CELLS_PER_MEASUREMENT`].
        max: usize,
    },
    /// An image at an altitude the camera cannot take.
    #[error("an image at altitude {0} m: {1}")]
    Camera(f64, String),
}

/// The camera id of the setup's camera among the scenario's presets.
pub fn camera_id(setup: &MissionSetup) -> u32 {
    setup.scenario.cameras.iter().position(|c| c.name == setup.camera.name).unwrap_or(0) as u32
}

/// Writes measurement `m` with `readings` (as [`Progress::measurement`] gave them) into
/// `out`, which the caller zeroed: an image with the camera's pose and noise, or the rover's
/// odometry at its cell with the campaign's noise; the readings in increasing index order.
pub fn write_measurement(
    setup: &MissionSetup,
    settings: &CampaignSettings,
    progress: &Progress,
    m: &PendingMeasurement,
    readings: &mut [CellReading],
    out: &mut CopterMeasurement,
) -> Result<(), MeasurementError> {
    if readings.len() > MAX_CELLS_PER_MEASUREMENT {
        return Err(MeasurementError::TooManyCells { cells: readings.len(), max: MAX_CELLS_PER_MEASUREMENT });
    }
    // A cell is read once per measurement, so the order does not change the fused belief.
    readings.sort_by_key(|r| r.index);
    match m.kind {
        MeasurementKind::Image { observation: o, .. } => {
            let w = setup.camera.noise_var(o.z).map_err(|e| MeasurementError::Camera(o.z, e.to_string()))?;
            out.camera_id = camera_id(setup);
            (out.x_m, out.y_m, out.z_m) = (o.x as f32, o.y as f32, o.z as f32);
            out.noise_var = w as f32;
        }
        MeasurementKind::Odometry => {
            let (x, y) = setup.grid().centre_of(progress.state.track.cell());
            out.camera_id = ROVER_ODOMETRY_CAMERA;
            (out.x_m, out.y_m, out.z_m) = (x as f32, y as f32, 0.0);
            out.noise_var = settings.config.rover_noise_var as f32;
        }
    }
    out.version = CopterMeasurement::VERSION;
    out.seq = m.seq;
    out.yaw_rad = 0.0;
    out.cell_count = readings.len() as u32;
    for (d, r) in out.cells.iter_mut().zip(readings.iter()) {
        *d = MeasuredCell { index: r.index, reading: r.value, noise_var: r.noise_var };
    }
    Ok(())
}

/// Why the saved progress could not be used.
#[derive(Debug, thiserror::Error)]
pub enum SavedError {
    /// Reading or writing the file failed.
    #[error("{op} {path}: {source}")]
    Io {
        /// What was done.
        op: &'static str,
        /// The file.
        path: PathBuf,
        /// Why it failed.
        source: std::io::Error,
    },
    /// The file is not a saved progress.
    #[error("{path} is not a campaign progress of this build: {reason}")]
    Unreadable {
        /// The file.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The file holds another campaign.
    #[error(
        "{path} holds the campaign '{saved}', this process was started for '{wanted}' (remove the file, or use another domain)"
    )]
    OtherCampaign {
        /// The file.
        path: PathBuf,
        /// The campaign saved.
        saved: String,
        /// The campaign asked for.
        wanted: String,
    },
}

/// The campaign's progress on disk: `progress.json` in rover-drive's directory, replaced
/// atomically (written beside, flushed, renamed, the directory flushed) after every step,
/// under a first line naming the campaign (scenario, seeds, policy, caps), so a restart
/// carries on only with its own campaign.
#[derive(Debug, Clone)]
pub struct SavedProgress {
    dir: PathBuf,
    key: String,
}

impl SavedProgress {
    /// The progress of the campaign `key` in `dir` (created owner-only if missing).
    pub fn new(dir: &Path, key: String) -> Result<Self, SavedError> {
        use std::os::unix::fs::DirBuilderExt;
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .map_err(|source| SavedError::Io { op: "create directory", path: dir.to_path_buf(), source })?;
        Ok(Self { dir: dir.to_path_buf(), key })
    }

    /// The key of a campaign: what must not change between a process and its restart.
    pub fn key_of(setup: &MissionSetup, settings: &CampaignSettings, progress: &Progress) -> String {
        format!(
            "{} seed {}, policy {}, truth draw {}, {} sols, {} images per sortie",
            setup.scenario.site.name,
            setup.scenario.site.seed,
            progress.state.policy.name(),
            progress.state.draw,
            settings.max_sols,
            settings.config.images_per_sortie
        )
    }

    /// The file.
    pub fn path(&self) -> PathBuf {
        self.dir.join("progress.json")
    }

    /// The saved progress, if there is one.
    pub fn load(&self) -> Result<Option<Progress>, SavedError> {
        let path = self.path();
        let text = match std::fs::read_to_string(&path) {
            Ok(t) => t,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
            Err(source) => return Err(SavedError::Io { op: "read", path, source }),
        };
        let Some((key, body)) = text.split_once('\n') else {
            return Err(SavedError::Unreadable { path, reason: "no campaign line".into() });
        };
        if key != self.key {
            return Err(SavedError::OtherCampaign { path, saved: key.to_string(), wanted: self.key.clone() });
        }
        Progress::from_json(body)
            .map(Some)
            .map_err(|e| SavedError::Unreadable { path, reason: e.to_string() })
    }

    /// Saves `progress`, durably, replacing the previous one atomically.
    pub fn save(&self, progress: &Progress) -> Result<(), SavedError> {
        use std::os::unix::fs::OpenOptionsExt;
        let path = self.path();
        let tmp = self.dir.join("progress.json.tmp");
        let io = |op: &'static str, p: &Path| {
            let p = p.to_path_buf();
            move |source| SavedError::Io { op, path: p, source }
        };
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)
            .map_err(io("create", &tmp))?;
        f.write_all(self.key.as_bytes()).map_err(io("write", &tmp))?;
        f.write_all(b"\n").map_err(io("write", &tmp))?;
        f.write_all(progress.to_json().as_bytes()).map_err(io("write", &tmp))?;
        f.sync_all().map_err(io("fsync", &tmp))?;
        std::fs::rename(&tmp, &path).map_err(io("rename", &tmp))?;
        std::fs::File::open(&self.dir).and_then(|d| d.sync_all()).map_err(io("fsync directory", &self.dir))
    }
}

/// Where rover-drive keeps the progress when `--campaign-state DIR` is not given: beside
/// map-fusion's journal, `$TMPDIR/wheretomap-<domain>/rover-drive`.
pub fn default_state_dir(domain: &str) -> PathBuf {
    std::env::temp_dir().join(format!("wheretomap-{domain}")).join("rover-drive")
}
