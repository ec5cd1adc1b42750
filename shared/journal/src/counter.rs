//! A small durable counter beside the journal (`counters.bin`): how many measurements
//! map-fusion has rejected, kept across restarts. Each rejection record in the log carries
//! the count too (written first), so a crash between the two writes loses nothing; this file
//! keeps the count once those records' segments are deleted.
//!
//! Format: two 16-byte slots, each `count` (u64 LE), the CRC-32 of those 8 bytes (u32 LE) and
//! the magic `WTMC`. Value `n` is written to slot `n % 2` with one `pwrite` and an
//! `fdatasync`, so a write torn by a crash damages only the slot being written and the other
//! still holds `n - 1`; reading takes the larger of the valid slots. (A CRC rather than a
//! check like `count ^ constant`, which a flip of the same bit in both halves passes; the
//! `journal_open` fuzz target damages this file too.) A missing or empty file is 0; a file
//! with no valid slot is reported (the count restarts at 0, the journal itself is
//! unaffected).

use std::fs::File;
use std::os::unix::fs::FileExt;
use std::path::{Path, PathBuf};

use crate::JournalError;
use crate::fsutil::{self, io_err};

/// File name of the counter in the journal directory.
pub const COUNTERS_FILE: &str = "counters.bin";

const SLOT: usize = 16;
const MAGIC: [u8; 4] = *b"WTMC";

/// The durable rejected-measurement counter.
#[derive(Debug)]
pub(crate) struct DurableCounter {
    file: File,
    path: PathBuf,
    value: u64,
}

fn encode(count: u64) -> [u8; SLOT] {
    let bytes = count.to_le_bytes();
    let mut slot = [0u8; SLOT];
    slot[..8].copy_from_slice(&bytes);
    slot[8..12].copy_from_slice(&crc32fast::hash(&bytes).to_le_bytes());
    slot[12..].copy_from_slice(&MAGIC);
    slot
}

fn decode(slot: &[u8]) -> Option<u64> {
    let count: [u8; 8] = slot.get(..8)?.try_into().ok()?;
    let crc = u32::from_le_bytes(slot.get(8..12)?.try_into().ok()?);
    (slot.get(12..SLOT)? == MAGIC && crc32fast::hash(&count) == crc).then_some(u64::from_le_bytes(count))
}

impl DurableCounter {
    /// Opens (creating, owner-only) the counter in `dir`; a file without a valid slot gives
    /// a warning in `warnings` and the count 0. The journal's directory inventory has
    /// already checked an existing file's type and permissions.
    pub(crate) fn open(dir: &Path, warnings: &mut Vec<String>) -> Result<Self, JournalError> {
        let path = dir.join(COUNTERS_FILE);
        let file = fsutil::open_file(&path, false, false)?;
        let mut buf = [0u8; 2 * SLOT];
        let len = file.metadata().map_err(|e| io_err("stat", &path, e))?.len();
        let n = (len as usize).min(buf.len());
        file.read_exact_at(&mut buf[..n], 0).map_err(|e| io_err("read", &path, e))?;
        let slots = [decode(&buf[..SLOT]), decode(&buf[SLOT..])];
        let value = slots.iter().flatten().copied().max();
        if value.is_none() && len > 0 {
            warnings.push(format!(
                "{} holds no valid count ({len} bytes); the rejected-measurement count restarts at 0",
                path.display()
            ));
        }
        Ok(Self { file, path, value: value.unwrap_or(0) })
    }

    /// The current count.
    pub(crate) fn value(&self) -> u64 {
        self.value
    }

    /// Stores `next` and makes it durable (no allocation: one stack buffer, one `pwrite`, one
    /// `fdatasync`). On error the in-memory count is not changed.
    pub(crate) fn store(&mut self, next: u64) -> Result<u64, JournalError> {
        let slot = encode(next);
        let offset = (next % 2) * SLOT as u64;
        self.file.write_all_at(&slot, offset).map_err(|e| io_err("write", &self.path, e))?;
        self.file.sync_data().map_err(|e| io_err("fsync", &self.path, e))?;
        self.value = next;
        Ok(next)
    }
}
