//! The durable, checksummed measurement journal of map-fusion: every accepted copter
//! measurement is on disk before it is acknowledged, and after any crash (`kill -9`, power
//! loss after an fsync) the belief is rebuilt from it **byte for byte**.
//!
//! # Use
//!
//! ```no_run
//! # use wtm_belief::{BeliefCell, CellReading};
//! # use wtm_journal::{Journal, JournalMeasurement, JournalOptions};
//! # fn main() -> Result<(), Box<dyn std::error::Error>> {
//! # let prior = vec![BeliefCell::prior(1.0, 0.5); 640_000];
//! # let readings = [CellReading { index: 0, value: 1.1, noise_var: 0.1 }];
//! let (mut journal, recovery) = Journal::open("/var/lib/wheretomap/journal", &prior, JournalOptions::default())?;
//! eprintln!("{recovery}");                       // what was replayed, dropped, warned
//! let mut belief = recovery.cells;                // bit-identical to the belief before the crash
//! // for each measurement that passed validation, in seq order:
//! let m = JournalMeasurement { seq: recovery.last_seq + 1, camera_id: 0, x_m: 30.0, y_m: 70.0,
//!                              z_m: 2.0, yaw_rad: 0.0, readings: &readings };
//! journal.append_and_fuse(&m, &mut belief)?;      // durable first, then fused
//! // ... only now acknowledge m.seq ...
//! journal.maybe_snapshot(&belief)?;               // every `snapshot_every` records
//! # Ok(()) }
//! ```
//!
//! The belief is changed only through [`wtm_belief::fuse_readings`], live and at replay, so the
//! rebuilt belief is bit-identical (same operations on the same `f32` inputs in the same order).
//! Sequence numbers must strictly increase; gaps are allowed. A rejected measurement is
//! journaled too ([`Journal::append_rejection`]): its seq is decided and nothing is fused.
//! Use [`Journal::last_seq`] (the last decided seq) to recognise a resend before appending,
//! and [`Recovery::decided`] with [`measurement_crc`] to tell a resend from another
//! measurement that reuses its seq.
//!
//! # Directory
//!
//! | file | content |
//! |---|---|
//! | `log-<B>.bin` | append-only segment of measurement records, `B` (20 digits) = the smallest seq it may hold |
//! | `snapshot-<S>.bin` | the whole belief after the record with seq `S` (20 digits) |
//! | `snapshot-<S>.tmp` | a snapshot being written; deleted at open if a crash left it |
//! | `*.damaged` | data set aside by recovery (never read again, never deleted by the journal) |
//! | `lock` | `flock`ed by the one process that has the journal open |
//! | `counters.bin` | the rejected-measurement count (two checksummed slots, see [`Journal::append_rejection`]) |
//!
//! # Durability protocol
//!
//! * **append**: the record is written at the segment's written end with `pwrite`, then
//!   `fdatasync` (which also makes the new file size durable). Only then does `append` return.
//!   [`Journal::append_deferred`] (and [`Journal::append_rejection_deferred`]) write without
//!   the sync, and [`Journal::commit`] syncs a whole group at once: map-fusion decides the
//!   measurements of one wake-up that way and answers them after the commit. If a write or a
//!   sync fails the journal truncates back to the durable end and refuses further appends
//!   ([`JournalError::Poisoned`]): after a failed fsync the page cache can no longer be
//!   trusted, so the process must restart and recover.
//! * **snapshot** (every `snapshot_every` records, [`Journal::maybe_snapshot`]): the cells are
//!   streamed through a fixed 64 KiB buffer into `snapshot-<S>.tmp`, the header (with the
//!   SHA-256) is written last, `fsync`, `rename` to `snapshot-<S>.bin`, `fsync` of the
//!   directory; then a new segment `log-<S+1>.bin` is created and the directory synced again.
//!   Only then are files deleted: snapshots older than the previous snapshot, and segments whose
//!   records are all covered by the previous snapshot. The previous snapshot and the log from it
//!   onwards are kept, so a damaged newest snapshot falls back to the previous one plus the log.
//! * every file and directory creation, rename and deletion is followed by a directory `fsync`.
//!
//! # Record format (log segments), little-endian
//!
//! A segment is a plain concatenation of records (no file header):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `WTMJ` (`57 54 4d 4a`) |
//! | 4 | 2 | format version, u16 = 2 |
//! | 6 | 2 | record kind, u16 = 1 (measurement) or 3 (rejection) |
//! | 8 | 4 | payload length `P`, u32 = 24 + 12 n (measurement) or 32 (rejection) |
//! | 12 | 4 | belief cell count, u32 (sanity: must equal the prior's) |
//! | 16 | 8 | measurement seq, u64 |
//! | 24 | 8 | prev seq, u64: the seq of the record before it in the journal, 0 for the first |
//! | 32 | 4 | header CRC-32 (IEEE, `crc32fast`) over bytes 0..32 |
//! | 36 | 4 | payload: camera id, u32 |
//! | 40 | 4 | payload: reading count n, u32 |
//! | 44 | 16 | payload: pose x, y, z (m), yaw (rad), 4 × f32 |
//! | 60 | 12 n | payload: n × (cell index u32, reading f32, noise variance f32) |
//! | 36 + P | 4 | payload CRC-32 over bytes 36..36+P |
//!
//! A rejection's payload (`P` = 32): reason code u32 (map-fusion's ack reason), camera id
//! u32, pose x, y, z (m), yaw (rad) 4 × f32, then the count of rejections including this
//! one, u64. Its seq is decided like a measurement's; replay fuses nothing for it.
//!
//! A record is `40 + P` bytes; 196,672 bytes for the largest (16384-reading) measurement, 72
//! for a rejection. A measurement record's payload CRC is [`measurement_crc`] of it, the
//! digest map-fusion compares a resend against.
//! The prev-seq chain makes a lost record or segment visible even though seq may have gaps.
//!
//! # Snapshot format, little-endian
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 4 | magic `WTMS` |
//! | 4 | 2 | format version, u16 = 2 |
//! | 6 | 2 | kind, u16 = 2 (snapshot) |
//! | 8 | 4 | cell count N, u32 |
//! | 12 | 4 | flags, 0 |
//! | 16 | 8 | last included seq S, u64 (must match the file name) |
//! | 24 | 32 | SHA-256 of the cells = the belief fingerprint (`wtm_belief::fingerprint`) |
//! | 56 | 4 | header CRC-32 over bytes 0..56 |
//! | 60 | 4 | reserved, 0 |
//! | 64 | 12 N | cells in index order, the fields of each cell interleaved: mean, var, corr_sd (f32 each) |
//!
//! The file is exactly `64 + 12 N` bytes (7,680,064 for 800 × 800).
//!
//! # Recovery rules ([`Journal::open`])
//!
//! 1. Snapshots newest first: the first one whose length, header CRC, cell count, name and
//!    SHA-256 check out (and whose cells are valid Gaussians) is loaded; each one refused is
//!    reported, renamed `*.damaged`, and the next older is tried. None: start from the prior.
//! 2. The records after it are replayed in order through [`wtm_belief::fuse_readings`] (a
//!    rejection only advances the last decided seq and the rejection count). A record with
//!    seq not above the last replayed is a duplicate: reported, skipped (records at or below
//!    the snapshot's seq are simply covered).
//! 3. Replay stops at the first record that is truncated, has a bad magic, CRC, version,
//!    kind, length or cell count, does not chain to the last replayed record (a gap: records
//!    missing), or fails validation. Nothing of it reaches the belief. The bytes from there to
//!    the end of the segment are copied to `log-<B>.bin.at-<offset>.damaged`, the segment is
//!    truncated there (new appends follow the last good record) and later segments are renamed
//!    `*.damaged`. All of it is reported in [`Recovery::dropped`].
//! 4. A snapshot or record whose intact (checksummed) header names another cell count than
//!    the prior's is a configuration error ([`JournalError::WrongBeliefSize`]): `open` fails
//!    and changes nothing, rather than discarding a journal that belongs to another map.
//! 5. I/O errors while reading a segment are returned as errors, never taken for damage, so a
//!    failing read never causes good data to be truncated.
//!
//! # Access protection
//!
//! The directory is created 0700 and every file 0600 (set explicitly with `chmod`/`fchmod`,
//! whatever the umask). `open` refuses a directory that is a symbolic link, not owned by the
//! effective user, or writable by group or others ([`JournalError::InsecureDir`],
//! [`JournalError::ForeignOwner`]); it tightens group/other read bits on the directory and on
//! files with a warning, and refuses journal files owned by someone else or that are not
//! regular files. [`Journal::open_under`] does the same for every directory from the top of
//! the journal's own tree down to it (map-fusion's default `$TMPDIR/wheretomap-<domain>/journal`
//! has the top `$TMPDIR/wheretomap-<domain>`), so nobody else can rename or remove anything in
//! it either. Files are opened with `O_NOFOLLOW`. One process at a time: `flock` on `lock`.
//!
//! This protects against **other local users** reading the measurements or tampering with the
//! journal (and against a second map-fusion writing into the same journal). It does **not**
//! protect against root, against other processes of the same user, against untrusted
//! directories above the tree's top (an attacker who can rename one of those can swap the
//! whole tree; the temp directory's sticky bit prevents that for the default), or against
//! storage that loses data despite a successful fsync (the CRCs and SHA-256 then detect the
//! damage, but cannot undo it). The checksums detect accidental corruption; they are not a
//! signature (anyone who can write the files can recompute them).
#![deny(missing_docs)]

mod counter;
pub mod format;
mod fsutil;
mod journal;

pub use counter::COUNTERS_FILE;
pub use format::{JournalMeasurement, JournalRejection, RecordProblem, SnapshotProblem, measurement_crc};
pub use journal::{
    DecidedRecord, DroppedRecord, Journal, JournalOptions, Recovery, RejectedSnapshot, SnapshotInfo,
    log_file_name, snapshot_file_name,
};

use std::path::PathBuf;

/// Why a journal operation failed.
#[derive(Debug, thiserror::Error)]
pub enum JournalError {
    /// A system call on a journal file or the directory failed.
    #[error("journal I/O error: {op} {}: {source}", path.display())]
    Io {
        /// The operation (`"open"`, `"fdatasync"`, ...).
        op: &'static str,
        /// The file or directory.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The journal path exists but is not a directory.
    #[error("journal path {} is not a directory", path.display())]
    NotADirectory {
        /// The path.
        path: PathBuf,
    },
    /// The journal directory is not safe to use.
    #[error("refusing journal directory {}: {reason}", path.display())]
    InsecureDir {
        /// The directory.
        path: PathBuf,
        /// What is wrong and what to do.
        reason: String,
    },
    /// A journal file is not safe to use.
    #[error("refusing journal file {}: {reason}", path.display())]
    InsecureFile {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        reason: String,
    },
    /// The directory or a file belongs to another user.
    #[error("refusing {}: owned by uid {owner}, but this process runs as uid {euid}", path.display())]
    ForeignOwner {
        /// The directory or file.
        path: PathBuf,
        /// Its owner.
        owner: u32,
        /// This process's effective uid.
        euid: u32,
    },
    /// Another process (or another `Journal` in this one) has the journal open.
    #[error("journal is in use by another process (lock {} is held)", path.display())]
    Locked {
        /// The lock file.
        path: PathBuf,
    },
    /// The prior passed to `open` is empty, too large, or not a valid belief.
    #[error("invalid prior belief: {0}")]
    InvalidPrior(String),
    /// The journal holds a belief of another size than the prior: a configuration error (the
    /// wrong scenario or journal directory), not damage, so nothing is dropped or changed.
    #[error(
        "{} holds a {journal_cells}-cell belief but the prior has {prior_cells} cells: wrong scenario \
         or journal directory? (nothing was changed)", file.display()
    )]
    WrongBeliefSize {
        /// The snapshot or segment that says so.
        file: PathBuf,
        /// Cells recorded in it (covered by its checksum).
        journal_cells: u32,
        /// Cells of the prior passed to `open`.
        prior_cells: u32,
    },
    /// Invalid options.
    #[error("invalid journal options: {0}")]
    InvalidOptions(&'static str),
    /// A measurement's seq is not above the last journaled one.
    #[error("measurement seq {seq} is not above the last journaled seq {last_seq}")]
    SeqNotIncreasing {
        /// The measurement's seq.
        seq: u64,
        /// The last journaled seq.
        last_seq: u64,
    },
    /// A measurement has more readings than the journal was opened for.
    #[error("measurement {seq} has {readings} readings, more than the journal's maximum {max}")]
    TooManyReadings {
        /// The measurement's seq.
        seq: u64,
        /// Its reading count.
        readings: usize,
        /// `JournalOptions::max_readings`.
        max: usize,
    },
    /// A measurement's readings are refused by the belief's validation (nothing was written).
    #[error("measurement {seq} refused: {source}")]
    InvalidMeasurement {
        /// The measurement's seq.
        seq: u64,
        /// What validation found.
        source: wtm_belief::BeliefError,
    },
    /// The belief passed for a snapshot has the wrong size or an invalid cell.
    #[error("belief refused for snapshot: {0}")]
    InvalidBelief(wtm_belief::BeliefError),
    /// An earlier write or fsync failed; the journal refuses to continue. Restart the process:
    /// `open` recovers everything that was made durable.
    #[error("journal is unusable after an earlier failure ({reason}); reopen it to recover")]
    Poisoned {
        /// The earlier failure.
        reason: String,
    },
}
