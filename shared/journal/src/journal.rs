//! The journal: open and recover, append, snapshot.

use std::fmt;
use std::fs::{self, File};
use std::io;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use sha2::{Digest, Sha256};
use wtm_belief::{BeliefCell, CellReading, fuse_readings, validate_cells, validate_readings};

use crate::JournalError;
use crate::counter::{COUNTERS_FILE, DurableCounter};
use crate::format::{
    self, JournalMeasurement, JournalRejection, KIND_REJECTION, RECORD_HEADER_LEN, RECORD_TRAILER_LEN,
    RecordProblem, SNAPSHOT_CELL_LEN, SNAPSHOT_HEADER_LEN, SnapshotProblem,
};
use crate::fsutil::{self, io_err};

/// Bytes of the fixed buffer snapshots are streamed through (8192 cells).
const IO_BUF_LEN: usize = 64 * 1024;

/// Journal settings.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct JournalOptions {
    /// Write a snapshot (and start a new log segment) every this many records (>= 1).
    pub snapshot_every: u64,
    /// Largest number of readings in one measurement; the encode buffer is sized for it at
    /// open, so appends never allocate. Default 16384 (`wtm_ipc::MAX_CELLS_PER_MEASUREMENT`).
    pub max_readings: usize,
}

impl Default for JournalOptions {
    fn default() -> Self {
        Self { snapshot_every: 256, max_readings: 16384 }
    }
}

/// A record (or a whole segment) that recovery did not load into the belief.
#[derive(Debug, Clone, PartialEq)]
pub struct DroppedRecord {
    /// The segment file (its name before it was set aside, for later segments).
    pub file: PathBuf,
    /// Byte offset of the record in the file.
    pub offset: u64,
    /// The record's seq, when its header could be trusted.
    pub seq: Option<u64>,
    /// What was wrong.
    pub problem: RecordProblem,
    /// Bytes not replayed because of it (the record for a duplicate; the rest of the file when
    /// replay stopped here).
    pub bytes_dropped: u64,
    /// Where the dropped bytes were preserved, if they were (`*.damaged`).
    pub preserved_as: Option<PathBuf>,
}

impl fmt::Display for DroppedRecord {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} @ {}", self.file.display(), self.offset)?;
        if let Some(seq) = self.seq {
            write!(f, " (seq {seq})")?;
        }
        write!(f, ": {}; {} bytes dropped", self.problem, self.bytes_dropped)?;
        if let Some(p) = &self.preserved_as {
            write!(f, ", kept as {}", p.display())?;
        }
        Ok(())
    }
}

/// A snapshot that recovery refused.
#[derive(Debug, Clone, PartialEq)]
pub struct RejectedSnapshot {
    /// The file (as named before it was set aside as `*.damaged`).
    pub file: PathBuf,
    /// The seq in its file name.
    pub seq: u64,
    /// What was wrong.
    pub problem: SnapshotProblem,
}

/// One decided seq the journal still holds a record of ([`Recovery::decided`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct DecidedRecord {
    /// The seq.
    pub seq: u64,
    /// `true`: a fused measurement; `false`: a rejection.
    pub fused: bool,
    /// The record's payload CRC: for a fused measurement, [`format::measurement_crc`] of it.
    pub crc: u32,
}

/// What [`Journal::open`] rebuilt and what it found.
#[derive(Debug, Clone, PartialEq)]
pub struct Recovery {
    /// The rebuilt belief (the prior if the journal was empty).
    pub cells: Vec<BeliefCell>,
    /// The last decided seq (fused or rejected; 0: none). The next append needs a larger seq.
    pub last_seq: u64,
    /// Records replayed on top of the snapshot (or the prior), rejections included.
    pub records_replayed: u64,
    /// Of those, rejections (decided, nothing fused).
    pub rejections_replayed: u64,
    /// The decided seqs whose records the journal still holds, in seq order: those replayed
    /// and, read from their headers and trailers only, those the newest snapshot covers but
    /// whose segments are kept (at least the last `snapshot_every` before it, when there are
    /// that many). map-fusion compares a resent measurement's contents against these.
    pub decided: Vec<DecidedRecord>,
    /// Seq of the snapshot the replay started from; `None`: from the prior.
    pub snapshot_used: Option<u64>,
    /// Snapshots refused (newest first).
    pub snapshots_rejected: Vec<RejectedSnapshot>,
    /// Records not loaded, in file order.
    pub dropped: Vec<DroppedRecord>,
    /// Other findings (leftover temp files, permissions tightened, ...).
    pub warnings: Vec<String>,
    /// Wall time of the recovery.
    pub elapsed: Duration,
}

impl Recovery {
    /// `true` when nothing was dropped or refused (warnings aside).
    pub fn is_clean(&self) -> bool {
        self.dropped.is_empty() && self.snapshots_rejected.is_empty()
    }
}

impl fmt::Display for Recovery {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.snapshot_used {
            Some(s) => write!(f, "journal recovered from snapshot at seq {s}")?,
            None => write!(f, "journal recovered from the prior")?,
        }
        write!(
            f,
            " + {} records replayed ({} rejections): belief at seq {}, fingerprint {} ({:.1} ms)",
            self.records_replayed,
            self.rejections_replayed,
            self.last_seq,
            &wtm_belief::fingerprint_hex(&wtm_belief::fingerprint(&self.cells))[..16],
            self.elapsed.as_secs_f64() * 1e3
        )?;
        for s in &self.snapshots_rejected {
            write!(f, "\n  snapshot {} refused: {}", s.file.display(), s.problem)?;
        }
        for d in &self.dropped {
            write!(f, "\n  dropped: {d}")?;
        }
        for w in &self.warnings {
            write!(f, "\n  warning: {w}")?;
        }
        Ok(())
    }
}

/// A snapshot that was written.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SnapshotInfo {
    /// Its seq (the last measurement it includes).
    pub seq: u64,
    /// File size in bytes.
    pub bytes: u64,
    /// Time to write, fsync and rename it and start the new segment (not the clean-up).
    pub elapsed: Duration,
    /// Files deleted afterwards because later snapshots cover them.
    pub files_deleted: usize,
}

/// File name of the log segment whose smallest possible seq is `base`.
pub fn log_file_name(base: u64) -> String {
    format!("log-{base:020}.bin")
}

/// File name of the snapshot that includes every record up to `seq`.
pub fn snapshot_file_name(seq: u64) -> String {
    format!("snapshot-{seq:020}.bin")
}

fn parse_num(name: &str, prefix: &str, suffix: &str) -> Option<u64> {
    let digits = name.strip_prefix(prefix)?.strip_suffix(suffix)?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// The durable measurement journal. See the crate docs for the protocol and the format.
///
/// One `Journal` per directory (an exclusive `flock` enforces it, across processes too).
/// Dropping it needs no flush: everything `append` returned for is already durable.
pub struct Journal {
    dir: PathBuf,
    dir_handle: File,
    _lock: File,
    options: JournalOptions,
    grid_cells: u32,
    last_seq: u64,
    segment: File,
    segment_path: PathBuf,
    segment_base: u64,
    segment_len: u64,
    /// The durable end of the segment (everything up to it was synced).
    synced_len: u64,
    /// Bases of the live segments, ascending; the last is the current one.
    segments: Vec<u64>,
    /// Seqs of the valid snapshots, ascending.
    snapshots: Vec<u64>,
    records_since_snapshot: u64,
    encode_buf: Vec<u8>,
    io_buf: Box<[u8]>,
    poisoned: Option<String>,
    rejected: DurableCounter,
    /// Rejections so far: the larger of the counter file and the totals the replayed
    /// rejection records carry.
    rejected_total: u64,
}

impl fmt::Debug for Journal {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Journal")
            .field("dir", &self.dir)
            .field("grid_cells", &self.grid_cells)
            .field("last_seq", &self.last_seq)
            .field("segment", &self.segment_path)
            .field("segment_len", &self.segment_len)
            .field("snapshots", &self.snapshots)
            .field("records_since_snapshot", &self.records_since_snapshot)
            .field("poisoned", &self.poisoned)
            .finish()
    }
}

/// Result of reading one record during recovery.
enum Read {
    End,
    Bad { seq: Option<u64>, problem: RecordProblem },
    Record { seq: u64, prev_seq: u64, len: u64, kind: RecordKind, crc: u32 },
}

/// What a record that read back intact holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum RecordKind {
    /// A measurement; its readings are in the caller's buffer.
    Measurement,
    /// A rejection, with the rejection count it carries.
    Rejection { rejected_total: u64 },
}

impl Journal {
    /// Opens (creating if needed) the journal in `dir` and rebuilds the belief: the newest
    /// valid snapshot (else `prior`) plus the log records after it, through
    /// [`wtm_belief::fuse_readings`]. Damaged data is reported, set aside and never loaded (see
    /// the crate docs). `prior` fixes the belief's size; every record and snapshot must match it.
    pub fn open(
        dir: impl AsRef<Path>,
        prior: &[BeliefCell],
        options: JournalOptions,
    ) -> Result<(Journal, Recovery), JournalError> {
        let dir = dir.as_ref();
        Self::open_under(dir, dir, prior, options)
    }

    /// [`Journal::open`] for a journal directory `dir` inside a directory tree of its own
    /// whose top is `top` (e.g. `$TMPDIR/wheretomap-<domain>` above
    /// `$TMPDIR/wheretomap-<domain>/journal`): every directory from `top` down to `dir` is
    /// created owner-only (0700, whatever the umask) if missing, and must be a real directory
    /// (not a symbolic link) owned by this user and writable by nobody else, or the journal is
    /// refused ([`JournalError::InsecureDir`], [`JournalError::ForeignOwner`]); group/other
    /// read and search bits are removed with a warning. So no other local user can rename or
    /// remove the journal directory or anything above it up to `top`. `dir` must be `top` or
    /// lie below it ([`JournalError::InvalidOptions`] otherwise).
    pub fn open_under(
        top: impl AsRef<Path>,
        dir: impl AsRef<Path>,
        prior: &[BeliefCell],
        options: JournalOptions,
    ) -> Result<(Journal, Recovery), JournalError> {
        let started = Instant::now();
        let top = top.as_ref().to_path_buf();
        let dir = dir.as_ref().to_path_buf();
        if !dir.starts_with(&top) {
            return Err(JournalError::InvalidOptions("the journal directory must lie inside its tree's top"));
        }
        if options.snapshot_every == 0 {
            return Err(JournalError::InvalidOptions("snapshot_every must be at least 1"));
        }
        if options.max_readings == 0 || options.max_readings > format::MAX_READINGS_PER_RECORD {
            return Err(JournalError::InvalidOptions("max_readings must be in 1..=1048576"));
        }
        if prior.is_empty() {
            return Err(JournalError::InvalidPrior("the prior has no cells".into()));
        }
        let grid_cells = u32::try_from(prior.len())
            .map_err(|_| JournalError::InvalidPrior(format!("{} cells is too many", prior.len())))?;
        validate_cells(prior).map_err(|e| JournalError::InvalidPrior(e.to_string()))?;

        let mut warnings = Vec::new();
        let dir_handle = fsutil::secure_tree(&top, &dir, &mut warnings)?;
        let lock = fsutil::lock(&dir, &dir_handle)?;

        // Inventory.
        let mut snapshots = Vec::new();
        let mut segments = Vec::new();
        let mut damaged = 0usize;
        let mut counters_found = false;
        let mut dir_changed = false;
        let entries = fs::read_dir(&dir).map_err(|e| io_err("list directory", &dir, e))?;
        for entry in entries {
            let entry = entry.map_err(|e| io_err("list directory", &dir, e))?;
            let name = entry.file_name();
            let Some(name) = name.to_str() else {
                warnings.push(format!("ignoring file with a non-UTF-8 name: {:?}", entry.file_name()));
                continue;
            };
            let path = entry.path();
            if let Some(seq) = parse_num(name, "snapshot-", ".bin") {
                fsutil::check_file(&path, &mut warnings)?;
                snapshots.push(seq);
            } else if let Some(base) = parse_num(name, "log-", ".bin") {
                fsutil::check_file(&path, &mut warnings)?;
                segments.push(base);
            } else if parse_num(name, "snapshot-", ".tmp").is_some() {
                fs::remove_file(&path).map_err(|e| io_err("remove", &path, e))?;
                dir_changed = true;
                warnings.push(format!("removed {name}, a snapshot a crash interrupted"));
            } else if name.ends_with(".damaged") {
                damaged += 1;
            } else if name == COUNTERS_FILE {
                fsutil::check_file(&path, &mut warnings)?;
                counters_found = true;
            } else if name != "lock" {
                warnings.push(format!("ignoring unexpected file {name}"));
            }
        }
        if damaged > 0 {
            warnings.push(format!(
                "{damaged} *.damaged file(s) from earlier recoveries are kept in {} for inspection",
                dir.display()
            ));
        }
        snapshots.sort_unstable();
        segments.sort_unstable();

        // 1. The newest valid snapshot.
        let mut cells = prior.to_vec();
        let mut io_buf = vec![0u8; IO_BUF_LEN].into_boxed_slice();
        let mut snapshots_rejected = Vec::new();
        let mut snapshot_used = None;
        while let Some(&seq) = snapshots.last() {
            let path = dir.join(snapshot_file_name(seq));
            match load_snapshot(&path, seq, &mut cells, &mut io_buf) {
                Ok(()) => {
                    snapshot_used = Some(seq);
                    break;
                }
                Err(SnapshotProblem::CellCount { snapshot, expected }) => {
                    return Err(JournalError::WrongBeliefSize {
                        file: path,
                        journal_cells: snapshot,
                        prior_cells: expected,
                    });
                }
                Err(problem) => {
                    snapshots.pop();
                    let aside = set_aside(&path)?;
                    dir_changed = true;
                    warnings.push(format!("refused snapshot set aside as {}", aside.display()));
                    snapshots_rejected.push(RejectedSnapshot { file: path, seq, problem });
                }
            }
        }
        if snapshot_used.is_none() {
            cells.copy_from_slice(prior);
        }
        let start = snapshot_used.unwrap_or(0);

        // 2. Replay.
        let mut last_seq = start;
        let mut records_replayed = 0u64;
        let mut rejections_replayed = 0u64;
        let mut records_rejected_total = 0u64;
        let mut decided: Vec<DecidedRecord> = Vec::new();
        let mut dropped = Vec::new();
        let mut readings: Vec<CellReading> = Vec::new();
        let mut body: Vec<u8> = Vec::new();
        let mut stop: Option<(usize, u64)> = None;
        'segments: for (i, &base) in segments.iter().enumerate() {
            if let Some(&next) = segments.get(i + 1)
                && next.saturating_sub(1) <= start
            {
                // Every record in it is covered by the snapshot: only what it decided.
                scan_decided(&dir.join(log_file_name(base)), grid_cells, start, &mut decided);
                continue;
            }
            let path = dir.join(log_file_name(base));
            let file = fsutil::open_read(&path)?;
            let len = file.metadata().map_err(|e| io_err("stat", &path, e))?.len();
            let mut offset = 0u64;
            loop {
                match read_record(&file, &path, offset, len, grid_cells, &mut body, &mut readings)? {
                    Read::End => break,
                    Read::Bad { problem: RecordProblem::GridMismatch { record, journal }, .. } => {
                        return Err(JournalError::WrongBeliefSize {
                            file: path,
                            journal_cells: record,
                            prior_cells: journal,
                        });
                    }
                    Read::Bad { seq, problem } => {
                        dropped.push(DroppedRecord {
                            file: path,
                            offset,
                            seq,
                            problem,
                            bytes_dropped: len - offset,
                            preserved_as: None,
                        });
                        stop = Some((i, offset));
                        break 'segments;
                    }
                    Read::Record { seq, prev_seq, len: rec_len, kind, crc } => {
                        if seq <= last_seq {
                            // At or below the snapshot's seq and before anything was replayed:
                            // covered by the snapshot. Otherwise: a duplicate.
                            if last_seq == start && decided.last().is_none_or(|d| d.seq < seq) {
                                let fused = kind == RecordKind::Measurement;
                                decided.push(DecidedRecord { seq, fused, crc });
                            }
                            if last_seq > start {
                                dropped.push(DroppedRecord {
                                    file: path.clone(),
                                    offset,
                                    seq: Some(seq),
                                    problem: RecordProblem::Duplicate { last_seq },
                                    bytes_dropped: rec_len,
                                    preserved_as: None,
                                });
                            }
                        } else if prev_seq != last_seq {
                            dropped.push(DroppedRecord {
                                file: path,
                                offset,
                                seq: Some(seq),
                                problem: RecordProblem::Gap { prev_seq, last_seq },
                                bytes_dropped: len - offset,
                                preserved_as: None,
                            });
                            stop = Some((i, offset));
                            break 'segments;
                        } else if let RecordKind::Rejection { rejected_total } = kind {
                            last_seq = seq;
                            records_replayed += 1;
                            rejections_replayed += 1;
                            records_rejected_total = records_rejected_total.max(rejected_total);
                            decided.push(DecidedRecord { seq, fused: false, crc });
                        } else {
                            match fuse_readings(&mut cells, &readings) {
                                Ok(_) => {
                                    last_seq = seq;
                                    records_replayed += 1;
                                    decided.push(DecidedRecord { seq, fused: true, crc });
                                }
                                Err(e) => {
                                    // fuse_readings leaves the belief untouched on error.
                                    dropped.push(DroppedRecord {
                                        file: path,
                                        offset,
                                        seq: Some(seq),
                                        problem: RecordProblem::InvalidReadings(e),
                                        bytes_dropped: len - offset,
                                        preserved_as: None,
                                    });
                                    stop = Some((i, offset));
                                    break 'segments;
                                }
                            }
                        }
                        offset += rec_len;
                    }
                }
            }
        }

        // 3. Set aside what follows the stop point; truncate there.
        if let Some((i, offset)) = stop {
            let path = dir.join(log_file_name(segments[i]));
            let file = fsutil::open_file(&path, false, false)?;
            let len = file.metadata().map_err(|e| io_err("stat", &path, e))?.len();
            if len > offset {
                let keep = path.with_file_name(format!("{}.at-{offset}.damaged", log_file_name(segments[i])));
                preserve_tail(&file, &path, offset, len, &keep, &mut io_buf)?;
                if let Some(d) = dropped.last_mut() {
                    d.preserved_as = Some(keep);
                }
            }
            file.set_len(offset).map_err(|e| io_err("truncate", &path, e))?;
            file.sync_all().map_err(|e| io_err("fsync", &path, e))?;
            for &base in &segments[i + 1..] {
                let later = dir.join(log_file_name(base));
                let bytes = fs::symlink_metadata(&later).map(|m| m.len()).unwrap_or(0);
                let aside = set_aside(&later)?;
                dropped.push(DroppedRecord {
                    file: later,
                    offset: 0,
                    seq: None,
                    problem: RecordProblem::AfterDamage,
                    bytes_dropped: bytes,
                    preserved_as: Some(aside),
                });
            }
            segments.truncate(i + 1);
            dir_changed = true;
        }

        // 4. The segment new records go to. An empty last segment whose name does not fit the
        // next seq (left by a recovery that stopped at a gap) is replaced, so that segment
        // names keep following seq order.
        if let Some(&base) = segments.last()
            && base != last_seq + 1
        {
            let path = dir.join(log_file_name(base));
            if fs::symlink_metadata(&path).map_err(|e| io_err("stat", &path, e))?.len() == 0 {
                remove(&path)?;
                segments.pop();
                dir_changed = true;
            }
        }
        let (segment, segment_base) = match segments.last() {
            Some(&base) => (fsutil::open_file(&dir.join(log_file_name(base)), false, false)?, base),
            None => {
                let base = last_seq + 1;
                segments.push(base);
                dir_changed = true;
                (fsutil::open_file(&dir.join(log_file_name(base)), true, false)?, base)
            }
        };
        let segment_path = dir.join(log_file_name(segment_base));
        let segment_len = segment.metadata().map_err(|e| io_err("stat", &segment_path, e))?.len();
        // Creating the counter file is a change of the directory too.
        dir_changed |= !counters_found;
        let rejected = DurableCounter::open(&dir, &mut warnings)?;
        if dir_changed {
            fsutil::sync_dir(&dir_handle, &dir)?;
        }
        let rejected_total = rejected.value().max(records_rejected_total);

        let journal = Journal {
            dir,
            dir_handle,
            _lock: lock,
            options,
            grid_cells,
            last_seq,
            segment,
            segment_path,
            segment_base,
            segment_len,
            synced_len: segment_len,
            segments,
            snapshots,
            records_since_snapshot: records_replayed,
            encode_buf: Vec::with_capacity(format::record_len(options.max_readings)),
            io_buf,
            poisoned: None,
            rejected,
            rejected_total,
        };
        let recovery = Recovery {
            cells,
            last_seq,
            records_replayed,
            rejections_replayed,
            decided,
            snapshot_used,
            snapshots_rejected,
            dropped,
            warnings,
            elapsed: started.elapsed(),
        };
        Ok((journal, recovery))
    }

    /// Appends one measurement and makes it durable (`pwrite` + `fdatasync`) before returning.
    ///
    /// Refuses, writing nothing, a seq not above [`Journal::last_seq`], more readings than
    /// `max_readings`, and readings that [`wtm_belief::validate_readings`] refuses, so that
    /// every journaled record replays. Does not allocate. After a failed write or sync the
    /// journal is poisoned (see [`JournalError::Poisoned`]); do not acknowledge the measurement.
    pub fn append(&mut self, m: &JournalMeasurement<'_>) -> Result<(), JournalError> {
        self.append_deferred(m)?;
        self.commit()
    }

    /// [`Journal::append`] without the `fdatasync`: the record is written (`pwrite`) and
    /// counts as the last seq, but it is durable only after the next [`Journal::commit`]. A
    /// group of records then costs one `fdatasync`; answer none of them before the commit.
    pub fn append_deferred(&mut self, m: &JournalMeasurement<'_>) -> Result<(), JournalError> {
        if let Some(reason) = &self.poisoned {
            return Err(JournalError::Poisoned { reason: reason.clone() });
        }
        if m.seq <= self.last_seq {
            return Err(JournalError::SeqNotIncreasing { seq: m.seq, last_seq: self.last_seq });
        }
        if m.readings.len() > self.options.max_readings {
            return Err(JournalError::TooManyReadings {
                seq: m.seq,
                readings: m.readings.len(),
                max: self.options.max_readings,
            });
        }
        validate_readings(m.readings, self.grid_cells as usize)
            .map_err(|source| JournalError::InvalidMeasurement { seq: m.seq, source })?;
        let len = format::encode_record(&mut self.encode_buf, self.grid_cells, self.last_seq, m);
        let encoded = core::mem::take(&mut self.encode_buf);
        let written = self.write(&encoded[..len]);
        self.encode_buf = encoded;
        written?;
        self.last_seq = m.seq;
        self.records_since_snapshot += 1;
        Ok(())
    }

    /// Journals a rejected measurement and makes it durable before returning: its seq is
    /// decided (the next append needs a larger seq) and nothing is fused. The record carries
    /// the rejection count including this one, and the counter file is updated after it, so
    /// the count survives a crash between the two. Returns the new count. Refuses, writing
    /// nothing, a seq not above [`Journal::last_seq`]. Does not allocate. A failed write or
    /// sync poisons the journal, as for [`Journal::append`].
    pub fn append_rejection(&mut self, r: &JournalRejection) -> Result<u64, JournalError> {
        let total = self.append_rejection_deferred(r)?;
        self.commit()?;
        Ok(total)
    }

    /// [`Journal::append_rejection`] without the `fdatasync` (see
    /// [`Journal::append_deferred`]); the counter file is updated at the commit.
    pub fn append_rejection_deferred(&mut self, r: &JournalRejection) -> Result<u64, JournalError> {
        if let Some(reason) = &self.poisoned {
            return Err(JournalError::Poisoned { reason: reason.clone() });
        }
        if r.seq <= self.last_seq {
            return Err(JournalError::SeqNotIncreasing { seq: r.seq, last_seq: self.last_seq });
        }
        let total = self.rejected_total + 1;
        let record = format::encode_rejection(self.grid_cells, self.last_seq, r, total);
        self.write(&record)?;
        self.last_seq = r.seq;
        self.records_since_snapshot += 1;
        self.rejected_total = total;
        Ok(total)
    }

    /// Makes every record written since the last commit durable (one `fdatasync`); nothing to
    /// do when there is none. Then the counter file takes the rejection count (its failure
    /// loses nothing: the records hold it). A failed sync poisons the journal: the records
    /// since the last commit may or may not be on disk, so answer none of them (recovery at
    /// the next open keeps what did reach the disk).
    pub fn commit(&mut self) -> Result<(), JournalError> {
        if let Some(reason) = &self.poisoned {
            return Err(JournalError::Poisoned { reason: reason.clone() });
        }
        if self.segment_len == self.synced_len {
            return Ok(());
        }
        if let Err(e) = self.segment.sync_data() {
            // After a failed fsync the state of the page cache is unknown: cut back to what
            // was durable and refuse to go on.
            let _ = self.segment.set_len(self.synced_len);
            self.poisoned = Some(format!("fdatasync of {} failed: {e}", self.segment_path.display()));
            return Err(io_err("fdatasync", &self.segment_path, e));
        }
        self.synced_len = self.segment_len;
        if self.rejected.value() != self.rejected_total {
            let _ = self.rejected.store(self.rejected_total);
        }
        Ok(())
    }

    /// Whether records were written since the last commit.
    pub fn uncommitted(&self) -> bool {
        self.segment_len != self.synced_len
    }

    /// Writes `bytes` at the segment's written end and advances it; on failure truncates back
    /// to the durable end and poisons the journal.
    fn write(&mut self, bytes: &[u8]) -> Result<(), JournalError> {
        if let Err(e) = self.segment.write_all_at(bytes, self.segment_len) {
            // Cut the partial record (and anything not yet durable) off, then refuse to
            // continue. Recovery at the next open drops whatever partial record remains.
            let _ = self.segment.set_len(self.synced_len);
            self.poisoned = Some(format!("pwrite of {} failed: {e}", self.segment_path.display()));
            return Err(io_err("pwrite", &self.segment_path, e));
        }
        self.segment_len += bytes.len() as u64;
        Ok(())
    }

    /// [`Journal::append`], then [`wtm_belief::fuse_readings`] into `cells`: the order
    /// map-fusion must follow (durable first). `cells` is untouched if the append fails.
    pub fn append_and_fuse(
        &mut self,
        m: &JournalMeasurement<'_>,
        cells: &mut [BeliefCell],
    ) -> Result<(), JournalError> {
        if cells.len() != self.grid_cells as usize {
            return Err(JournalError::InvalidBelief(wtm_belief::BeliefError::SizeMismatch {
                expected: self.grid_cells as usize,
                got: cells.len(),
            }));
        }
        self.append(m)?;
        // Cannot fail: append validated the same readings against the same cell count.
        fuse_readings(cells, m.readings)
            .map(|_| ())
            .map_err(|source| JournalError::InvalidMeasurement { seq: m.seq, source })
    }

    /// Writes a snapshot if `snapshot_every` records were appended (or replayed) since the last
    /// one. `cells` must be the belief after every appended record (what `Recovery::cells`
    /// plus the fused appends give).
    pub fn maybe_snapshot(&mut self, cells: &[BeliefCell]) -> Result<Option<SnapshotInfo>, JournalError> {
        if self.records_since_snapshot < self.options.snapshot_every {
            return Ok(None);
        }
        self.snapshot(cells).map(Some)
    }

    /// Writes a snapshot of `cells` at [`Journal::last_seq`] now, starts a new log segment and
    /// deletes what the previous snapshot covers (see the crate docs). Streams the cells through
    /// a fixed buffer: no allocation proportional to the belief. `cells` must be the belief
    /// after every appended record; it is checked to be a valid belief of the right size.
    pub fn snapshot(&mut self, cells: &[BeliefCell]) -> Result<SnapshotInfo, JournalError> {
        // The snapshot covers every record written: they must be durable first.
        self.commit()?;
        let started = Instant::now();
        if cells.len() != self.grid_cells as usize {
            return Err(JournalError::InvalidBelief(wtm_belief::BeliefError::SizeMismatch {
                expected: self.grid_cells as usize,
                got: cells.len(),
            }));
        }
        validate_cells(cells).map_err(JournalError::InvalidBelief)?;
        let seq = self.last_seq;
        let final_path = self.dir.join(snapshot_file_name(seq));
        if self.snapshots.last() != Some(&seq) {
            let tmp = self.dir.join(format!("snapshot-{seq:020}.tmp"));
            let f = fsutil::open_file(&tmp, false, true)?;
            let mut hasher = Sha256::new();
            let mut offset = SNAPSHOT_HEADER_LEN as u64;
            for chunk in cells.chunks(IO_BUF_LEN / SNAPSHOT_CELL_LEN) {
                let bytes = &mut self.io_buf[..chunk.len() * SNAPSHOT_CELL_LEN];
                format::encode_cells(chunk, bytes);
                hasher.update(&*bytes);
                f.write_all_at(bytes, offset).map_err(|e| io_err("pwrite", &tmp, e))?;
                offset += bytes.len() as u64;
            }
            let fingerprint: [u8; 32] = hasher.finalize().into();
            let header = format::encode_snapshot_header(self.grid_cells, seq, &fingerprint);
            f.write_all_at(&header, 0).map_err(|e| io_err("pwrite", &tmp, e))?;
            f.sync_all().map_err(|e| io_err("fsync", &tmp, e))?;
            drop(f);
            fs::rename(&tmp, &final_path).map_err(|e| io_err("rename", &tmp, e))?;
            fsutil::sync_dir(&self.dir_handle, &self.dir)?;
            self.snapshots.push(seq);
        }
        // A new segment for the records after the snapshot (unless the current one is empty
        // and already starts there).
        if !(self.segment_len == 0 && self.segment_base == seq + 1) {
            let base = seq + 1;
            let path = self.dir.join(log_file_name(base));
            let f = fsutil::open_file(&path, true, false)?;
            fsutil::sync_dir(&self.dir_handle, &self.dir)?;
            self.segment = f;
            self.segment_path = path;
            self.segment_base = base;
            self.segment_len = 0;
            self.synced_len = 0;
            self.segments.push(base);
        }
        self.records_since_snapshot = 0;
        let elapsed = started.elapsed();
        let files_deleted = self.delete_covered()?;
        Ok(SnapshotInfo { seq, bytes: format::snapshot_len(cells.len()), elapsed, files_deleted })
    }

    /// Deletes snapshots older than the previous snapshot and segments whose records are all
    /// covered by the previous snapshot.
    fn delete_covered(&mut self) -> Result<usize, JournalError> {
        let n = self.snapshots.len();
        if n < 2 {
            return Ok(0);
        }
        let keep_from = self.snapshots[n - 2];
        let mut deleted = 0;
        let old_snapshots: Vec<u64> = self.snapshots.iter().copied().filter(|&s| s < keep_from).collect();
        for s in old_snapshots {
            remove(&self.dir.join(snapshot_file_name(s)))?;
            deleted += 1;
        }
        self.snapshots.retain(|&s| s >= keep_from);
        // Segment i holds seqs below segments[i + 1].
        let mut keep = Vec::with_capacity(self.segments.len());
        for (i, &base) in self.segments.iter().enumerate() {
            match self.segments.get(i + 1) {
                Some(&next) if next.saturating_sub(1) <= keep_from => {
                    remove(&self.dir.join(log_file_name(base)))?;
                    deleted += 1;
                }
                _ => keep.push(base),
            }
        }
        self.segments = keep;
        if deleted > 0 {
            fsutil::sync_dir(&self.dir_handle, &self.dir)?;
        }
        Ok(deleted)
    }

    /// Measurements rejected so far ([`Journal::append_rejection`]), across restarts: at open,
    /// the larger of `counters.bin` and the count the replayed rejection records carry.
    pub fn rejected(&self) -> u64 {
        self.rejected_total
    }

    /// The last decided seq (a measurement or a rejection; 0: none). A measurement with a seq
    /// at or below it is not appended again.
    pub fn last_seq(&self) -> u64 {
        self.last_seq
    }

    /// Records appended (or replayed) since the last snapshot.
    pub fn records_since_snapshot(&self) -> u64 {
        self.records_since_snapshot
    }

    /// The journal directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Number of belief cells the journal was opened for.
    pub fn grid_cells(&self) -> usize {
        self.grid_cells as usize
    }

    /// The options the journal was opened with.
    pub fn options(&self) -> JournalOptions {
        self.options
    }

    /// The current log segment and its durable length in bytes.
    pub fn current_segment(&self) -> (&Path, u64) {
        (&self.segment_path, self.segment_len)
    }

    /// Seqs of the snapshots on disk, ascending.
    pub fn snapshots(&self) -> &[u64] {
        &self.snapshots
    }
}

fn remove(path: &Path) -> Result<(), JournalError> {
    match fs::remove_file(path) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(io_err("remove", path, e)),
    }
}

/// Renames `path` to `path.damaged` (or `.damaged.<n>` if taken) and returns the new name.
fn set_aside(path: &Path) -> Result<PathBuf, JournalError> {
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let mut target = path.with_file_name(format!("{name}.damaged"));
    let mut n = 1;
    while target.exists() {
        target = path.with_file_name(format!("{name}.{n}.damaged"));
        n += 1;
    }
    fs::rename(path, &target).map_err(|e| io_err("rename", path, e))?;
    Ok(target)
}

/// Copies bytes `offset..len` of `file` into a new owner-only file `keep`, synced.
fn preserve_tail(
    file: &File,
    path: &Path,
    offset: u64,
    len: u64,
    keep: &Path,
    buf: &mut [u8],
) -> Result<(), JournalError> {
    let out = fsutil::open_file(keep, false, true)?;
    let mut at = offset;
    while at < len {
        let n = buf.len().min((len - at) as usize);
        file.read_exact_at(&mut buf[..n], at).map_err(|e| io_err("read", path, e))?;
        out.write_all_at(&buf[..n], at - offset).map_err(|e| io_err("write", keep, e))?;
        at += n as u64;
    }
    out.sync_all().map_err(|e| io_err("fsync", keep, e))
}

/// Reads and checks the record at `offset`; on success its readings are in `readings`.
/// I/O errors are returned as errors (never mistaken for damage).
fn read_record(
    file: &File,
    path: &Path,
    offset: u64,
    len: u64,
    grid_cells: u32,
    body: &mut Vec<u8>,
    readings: &mut Vec<CellReading>,
) -> Result<Read, JournalError> {
    let available = len - offset;
    if available == 0 {
        return Ok(Read::End);
    }
    if available < RECORD_HEADER_LEN as u64 {
        let mut partial = [0u8; RECORD_HEADER_LEN];
        let n = available as usize;
        file.read_exact_at(&mut partial[..n], offset).map_err(|e| io_err("read", path, e))?;
        // A zero-filled or foreign tail is "bad magic" rather than "truncated".
        let magic_len = n.min(4);
        let problem = if partial[..magic_len] != format::RECORD_MAGIC[..magic_len] {
            RecordProblem::BadMagic { found: [partial[0], partial[1], partial[2], partial[3]] }
        } else {
            RecordProblem::Truncated { needed: RECORD_HEADER_LEN as u64, available }
        };
        return Ok(Read::Bad { seq: None, problem });
    }
    let mut hb = [0u8; RECORD_HEADER_LEN];
    file.read_exact_at(&mut hb, offset).map_err(|e| io_err("read", path, e))?;
    let header = match format::decode_header(&hb) {
        Ok(h) => h,
        Err(problem) => return Ok(Read::Bad { seq: None, problem }),
    };
    let seq = Some(header.seq);
    let rec_len = header.record_len();
    if rec_len > available {
        return Ok(Read::Bad { seq, problem: RecordProblem::Truncated { needed: rec_len, available } });
    }
    if header.grid_cells != grid_cells {
        return Ok(Read::Bad {
            seq,
            problem: RecordProblem::GridMismatch { record: header.grid_cells, journal: grid_cells },
        });
    }
    let body_len = (rec_len - RECORD_HEADER_LEN as u64) as usize;
    body.resize(body_len, 0);
    file.read_exact_at(body, offset + RECORD_HEADER_LEN as u64).map_err(|e| io_err("read", path, e))?;
    let kind = if header.kind == KIND_REJECTION {
        match format::decode_rejection(&header, body) {
            Ok(meta) => RecordKind::Rejection { rejected_total: meta.rejected_total },
            Err(problem) => return Ok(Read::Bad { seq, problem }),
        }
    } else {
        if let Err(problem) = format::decode_payload(&header, body, readings) {
            return Ok(Read::Bad { seq, problem });
        }
        RecordKind::Measurement
    };
    let mut trailer = [0u8; RECORD_TRAILER_LEN];
    trailer.copy_from_slice(&body[body_len - RECORD_TRAILER_LEN..]);
    let crc = format::stored_payload_crc(&trailer);
    Ok(Read::Record { seq: header.seq, prev_seq: header.prev_seq, len: rec_len, kind, crc })
}

/// Appends to `out` the decided seqs of a segment the snapshot at `start` covers, from each
/// record's header (its CRC checked) and stored payload CRC, without reading or checking the
/// payloads; stops quietly at the first record that does not read back (it is covered: the
/// snapshot holds what it did).
fn scan_decided(path: &Path, grid_cells: u32, start: u64, out: &mut Vec<DecidedRecord>) {
    let Ok(file) = fsutil::open_read(path) else { return };
    let Ok(len) = file.metadata().map(|m| m.len()) else { return };
    let mut offset = 0u64;
    while len - offset >= (RECORD_HEADER_LEN + RECORD_TRAILER_LEN) as u64 {
        let mut hb = [0u8; RECORD_HEADER_LEN];
        if file.read_exact_at(&mut hb, offset).is_err() {
            return;
        }
        let Ok(header) = format::decode_header(&hb) else { return };
        let rec_len = header.record_len();
        if rec_len > len - offset || header.grid_cells != grid_cells || header.seq > start {
            return;
        }
        let mut trailer = [0u8; RECORD_TRAILER_LEN];
        if file.read_exact_at(&mut trailer, offset + rec_len - RECORD_TRAILER_LEN as u64).is_err() {
            return;
        }
        if out.last().is_none_or(|d| d.seq < header.seq) {
            out.push(DecidedRecord {
                seq: header.seq,
                fused: header.kind != KIND_REJECTION,
                crc: format::stored_payload_crc(&trailer),
            });
        }
        offset += rec_len;
    }
}

/// Loads and checks a snapshot into `cells` (which may be left clobbered on error).
fn load_snapshot(
    path: &Path,
    seq: u64,
    cells: &mut [BeliefCell],
    buf: &mut [u8],
) -> Result<(), SnapshotProblem> {
    let unreadable = |e: io::Error| SnapshotProblem::Unreadable(e.to_string());
    let f = fsutil::open_read(path).map_err(|e| SnapshotProblem::Unreadable(e.to_string()))?;
    let file_len = f.metadata().map_err(unreadable)?.len();
    if file_len < SNAPSHOT_HEADER_LEN as u64 {
        return Err(SnapshotProblem::BadLength { file_len, expected: format::snapshot_len(cells.len()) });
    }
    let mut hb = [0u8; SNAPSHOT_HEADER_LEN];
    f.read_exact_at(&mut hb, 0).map_err(unreadable)?;
    let header = format::decode_snapshot_header(&hb)?;
    if header.cells as usize != cells.len() {
        return Err(SnapshotProblem::CellCount { snapshot: header.cells, expected: cells.len() as u32 });
    }
    if header.last_seq != seq {
        return Err(SnapshotProblem::NameMismatch { header_seq: header.last_seq });
    }
    let expected = format::snapshot_len(cells.len());
    if file_len != expected {
        return Err(SnapshotProblem::BadLength { file_len, expected });
    }
    let mut hasher = Sha256::new();
    let mut offset = SNAPSHOT_HEADER_LEN as u64;
    for chunk in cells.chunks_mut(buf.len() / SNAPSHOT_CELL_LEN) {
        let bytes = &mut buf[..chunk.len() * SNAPSHOT_CELL_LEN];
        f.read_exact_at(bytes, offset).map_err(unreadable)?;
        hasher.update(&*bytes);
        format::decode_cells(bytes, chunk);
        offset += bytes.len() as u64;
    }
    let digest: [u8; 32] = hasher.finalize().into();
    if digest != header.fingerprint {
        return Err(SnapshotProblem::FingerprintMismatch);
    }
    validate_cells(cells).map_err(SnapshotProblem::InvalidCells)?;
    Ok(())
}
