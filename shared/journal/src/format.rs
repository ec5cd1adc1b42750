//! The on-disk byte layout of log records and snapshots (see the crate docs for the tables).
//!
//! Everything is little-endian. Encoding writes into a caller buffer and never allocates when
//! the buffer's capacity suffices; decoding never trusts a length or count before it has been
//! bounded and covered by a checksum.

use std::fmt;

use wtm_belief::{BeliefCell, CellReading};

/// Magic of a log record: the ASCII bytes `WTMJ`.
pub const RECORD_MAGIC: [u8; 4] = *b"WTMJ";
/// Magic of a snapshot file: the ASCII bytes `WTMS`.
pub const SNAPSHOT_MAGIC: [u8; 4] = *b"WTMS";
/// Format version written into every record and snapshot header (2: snapshot cells carry
/// `corr_sd`).
pub const FORMAT_VERSION: u16 = 2;
/// Record kind of a copter measurement.
pub const KIND_MEASUREMENT: u16 = 1;
/// Record kind of a snapshot header.
pub const KIND_SNAPSHOT: u16 = 2;
/// Record kind of a rejected measurement: its seq is decided, nothing is fused.
pub const KIND_REJECTION: u16 = 3;
/// Bytes of a record header (magic .. header CRC).
pub const RECORD_HEADER_LEN: usize = 36;
/// Bytes of the fixed part of a measurement payload (camera id, count, pose).
pub const PAYLOAD_FIXED_LEN: usize = 24;
/// Bytes of a rejection payload (reason, camera id, pose, rejected total).
pub const REJECTION_PAYLOAD_LEN: usize = 32;
/// Bytes of one encoded reading (index u32, value f32, noise variance f32).
pub const READING_LEN: usize = 12;
/// Bytes of the record trailer (payload CRC).
pub const RECORD_TRAILER_LEN: usize = 4;
/// Bytes of a snapshot header; the cells follow at this offset.
pub const SNAPSHOT_HEADER_LEN: usize = 64;
/// Bytes of one snapshot cell (mean, var, corr_sd: f32 each, the fingerprint's layout).
pub const SNAPSHOT_CELL_LEN: usize = wtm_belief::CELL_BYTES;
/// The format's hard limit on readings per record, whatever the options say: a header that
/// claims more is treated as damaged before anything is allocated for it.
pub const MAX_READINGS_PER_RECORD: usize = 1 << 20;

/// One accepted copter measurement, as journaled.
///
/// The journal stores the pose and camera for the record's sake (audit, replay tools); only
/// `readings` change the belief.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JournalMeasurement<'a> {
    /// Measurement sequence number; strictly increasing over the journal's life (gaps are
    /// allowed: rejected measurements are never journaled).
    pub seq: u64,
    /// Camera preset identifier.
    pub camera_id: u32,
    /// Camera position x in metres (map frame).
    pub x_m: f32,
    /// Camera position y in metres (map frame).
    pub y_m: f32,
    /// Camera altitude z in metres.
    pub z_m: f32,
    /// Camera yaw in radians.
    pub yaw_rad: f32,
    /// The per-cell readings, fused in this order by [`wtm_belief::fuse_readings`].
    pub readings: &'a [CellReading],
}

/// One rejected measurement, as journaled: its seq is decided (the next measurement takes the
/// following seq), and the running count of rejections survives a crash with it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JournalRejection {
    /// The measurement's seq; strictly increasing with the measurements'.
    pub seq: u64,
    /// Why it was rejected (the IPC ack reason code; the journal does not interpret it).
    pub reason: u32,
    /// Camera preset identifier it claimed.
    pub camera_id: u32,
    /// Pose it claimed: x, y, z (m) and yaw (rad).
    pub pose: [f32; 4],
}

/// Total bytes of a rejection record.
pub const REJECTION_RECORD_LEN: usize = RECORD_HEADER_LEN + REJECTION_PAYLOAD_LEN + RECORD_TRAILER_LEN;

/// Total bytes of a measurement record with `readings` readings.
pub const fn record_len(readings: usize) -> usize {
    RECORD_HEADER_LEN + PAYLOAD_FIXED_LEN + READING_LEN * readings + RECORD_TRAILER_LEN
}

/// Total bytes of a snapshot file of `cells` cells.
pub const fn snapshot_len(cells: usize) -> u64 {
    SNAPSHOT_HEADER_LEN as u64 + (SNAPSHOT_CELL_LEN as u64) * cells as u64
}

#[inline]
fn crc(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

#[inline]
fn put(buf: &mut [u8], at: usize, bytes: &[u8]) {
    buf[at..at + bytes.len()].copy_from_slice(bytes);
}

#[inline]
fn get4(buf: &[u8], at: usize) -> [u8; 4] {
    let mut a = [0u8; 4];
    a.copy_from_slice(&buf[at..at + 4]);
    a
}

#[inline]
fn get_u16(buf: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([buf[at], buf[at + 1]])
}

#[inline]
fn get_u32(buf: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(get4(buf, at))
}

#[inline]
fn get_f32(buf: &[u8], at: usize) -> f32 {
    f32::from_le_bytes(get4(buf, at))
}

#[inline]
fn get_u64(buf: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&buf[at..at + 8]);
    u64::from_le_bytes(a)
}

/// Encodes one measurement record into `buf` (cleared first) and returns its length.
///
/// `grid_cells` is the belief's cell count and `prev_seq` the sequence number of the record
/// before it in the journal (0 for the first), which chains the records so that a missing
/// record or segment is detected at recovery. Does not validate the readings (the journal does
/// that before calling this) and does not allocate when `buf.capacity()` is at least
/// [`record_len`]`(m.readings.len())`.
pub fn encode_record(buf: &mut Vec<u8>, grid_cells: u32, prev_seq: u64, m: &JournalMeasurement<'_>) -> usize {
    let n = m.readings.len();
    let len = record_len(n);
    let payload_len = (PAYLOAD_FIXED_LEN + READING_LEN * n) as u32;
    buf.clear();
    buf.resize(len, 0);
    let b = buf.as_mut_slice();
    put_header(b, KIND_MEASUREMENT, payload_len, grid_cells, m.seq, prev_seq);
    let p = RECORD_HEADER_LEN;
    put(b, p, &m.camera_id.to_le_bytes());
    put(b, p + 4, &(n as u32).to_le_bytes());
    put(b, p + 8, &m.x_m.to_le_bytes());
    put(b, p + 12, &m.y_m.to_le_bytes());
    put(b, p + 16, &m.z_m.to_le_bytes());
    put(b, p + 20, &m.yaw_rad.to_le_bytes());
    let mut at = p + PAYLOAD_FIXED_LEN;
    for r in m.readings {
        put(b, at, &r.index.to_le_bytes());
        put(b, at + 4, &r.value.to_le_bytes());
        put(b, at + 8, &r.noise_var.to_le_bytes());
        at += READING_LEN;
    }
    let payload_crc = crc(&b[p..at]);
    put(b, at, &payload_crc.to_le_bytes());
    len
}

fn put_header(b: &mut [u8], kind: u16, payload_len: u32, grid_cells: u32, seq: u64, prev_seq: u64) {
    put(b, 0, &RECORD_MAGIC);
    put(b, 4, &FORMAT_VERSION.to_le_bytes());
    put(b, 6, &kind.to_le_bytes());
    put(b, 8, &payload_len.to_le_bytes());
    put(b, 12, &grid_cells.to_le_bytes());
    put(b, 16, &seq.to_le_bytes());
    put(b, 24, &prev_seq.to_le_bytes());
    let header_crc = crc(&b[..32]);
    put(b, 32, &header_crc.to_le_bytes());
}

/// The CRC-32 of a measurement's record payload (what [`encode_record`] stores in the
/// record's trailer), computed without encoding it: a digest of the measurement's contents
/// (camera, pose, every reading) that map-fusion compares a resend against. Allocation-free.
pub fn measurement_crc(m: &JournalMeasurement<'_>) -> u32 {
    let mut h = crc32fast::Hasher::new();
    h.update(&m.camera_id.to_le_bytes());
    h.update(&(m.readings.len() as u32).to_le_bytes());
    for v in [m.x_m, m.y_m, m.z_m, m.yaw_rad] {
        h.update(&v.to_le_bytes());
    }
    let mut block = [0u8; READING_LEN * 256];
    for chunk in m.readings.chunks(256) {
        for (dst, r) in block.chunks_exact_mut(READING_LEN).zip(chunk) {
            dst[..4].copy_from_slice(&r.index.to_le_bytes());
            dst[4..8].copy_from_slice(&r.value.to_le_bytes());
            dst[8..12].copy_from_slice(&r.noise_var.to_le_bytes());
        }
        h.update(&block[..chunk.len() * READING_LEN]);
    }
    h.finalize()
}

/// Encodes one rejection record into `out` (the record's fixed length) and returns it.
/// `rejected_total` is the count of rejections including this one.
pub fn encode_rejection(
    grid_cells: u32,
    prev_seq: u64,
    r: &JournalRejection,
    rejected_total: u64,
) -> [u8; REJECTION_RECORD_LEN] {
    let mut b = [0u8; REJECTION_RECORD_LEN];
    put_header(&mut b, KIND_REJECTION, REJECTION_PAYLOAD_LEN as u32, grid_cells, r.seq, prev_seq);
    let p = RECORD_HEADER_LEN;
    put(&mut b, p, &r.reason.to_le_bytes());
    put(&mut b, p + 4, &r.camera_id.to_le_bytes());
    for (k, v) in r.pose.iter().enumerate() {
        put(&mut b, p + 8 + 4 * k, &v.to_le_bytes());
    }
    put(&mut b, p + 24, &rejected_total.to_le_bytes());
    let payload_crc = crc(&b[p..p + REJECTION_PAYLOAD_LEN]);
    put(&mut b, p + REJECTION_PAYLOAD_LEN, &payload_crc.to_le_bytes());
    b
}

/// What is wrong with a record (or the bytes where a record should start).
#[derive(Debug, Clone, PartialEq)]
pub enum RecordProblem {
    /// The file ends inside the record: a write cut short by a crash.
    Truncated {
        /// Bytes the record needs from its start.
        needed: u64,
        /// Bytes left in the file from the record's start.
        available: u64,
    },
    /// The first four bytes are not `WTMJ` (zero-filled or overwritten space).
    BadMagic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// The header's CRC does not match.
    HeaderChecksum {
        /// CRC stored in the record.
        stored: u32,
        /// CRC of the bytes read.
        computed: u32,
    },
    /// A format version this code does not read.
    UnsupportedVersion(u16),
    /// A record kind this code does not know.
    UnknownKind(u16),
    /// The payload length is impossible (too large or inconsistent with the reading count).
    BadLength {
        /// Payload length in the header.
        payload_len: u32,
    },
    /// The record was written for a belief of another size.
    GridMismatch {
        /// Cells named in the record.
        record: u32,
        /// Cells of the journal's belief.
        journal: u32,
    },
    /// The payload's CRC does not match.
    PayloadChecksum {
        /// CRC stored in the record.
        stored: u32,
        /// CRC of the bytes read.
        computed: u32,
    },
    /// The record is intact but its readings are refused by the belief's validation.
    InvalidReadings(wtm_belief::BeliefError),
    /// The record's sequence number is not above the last replayed one.
    Duplicate {
        /// Sequence number of the last record replayed before it.
        last_seq: u64,
    },
    /// The record does not chain to the last replayed one: records before it are missing.
    Gap {
        /// The previous sequence number the record names.
        prev_seq: u64,
        /// Sequence number of the last record replayed.
        last_seq: u64,
    },
    /// A whole log segment after the point where replay stopped.
    AfterDamage,
}

impl fmt::Display for RecordProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Truncated { needed, available } => {
                write!(f, "truncated record: needs {needed} bytes, only {available} left in the file")
            }
            Self::BadMagic { found } => write!(f, "no record magic (found bytes {found:02x?})"),
            Self::HeaderChecksum { stored, computed } => {
                write!(f, "header checksum mismatch (stored {stored:08x}, computed {computed:08x})")
            }
            Self::UnsupportedVersion(v) => write!(f, "unsupported format version {v}"),
            Self::UnknownKind(k) => write!(f, "unknown record kind {k}"),
            Self::BadLength { payload_len } => write!(f, "impossible payload length {payload_len}"),
            Self::GridMismatch { record, journal } => {
                write!(f, "record is for a {record}-cell belief, the journal's belief has {journal} cells")
            }
            Self::PayloadChecksum { stored, computed } => {
                write!(f, "payload checksum mismatch (stored {stored:08x}, computed {computed:08x})")
            }
            Self::InvalidReadings(e) => write!(f, "intact record with invalid readings: {e}"),
            Self::Duplicate { last_seq } => {
                write!(f, "duplicate: sequence number not above the last replayed {last_seq}")
            }
            Self::Gap { prev_seq, last_seq } => write!(
                f,
                "gap: the record follows seq {prev_seq} but the last replayed is {last_seq} (records missing)"
            ),
            Self::AfterDamage => write!(f, "segment after the damaged point, set aside unread"),
        }
    }
}

/// A decoded record header.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RecordHeader {
    pub kind: u16,
    pub payload_len: u32,
    pub grid_cells: u32,
    pub seq: u64,
    pub prev_seq: u64,
}

impl RecordHeader {
    /// Total bytes of the record.
    pub fn record_len(&self) -> u64 {
        (RECORD_HEADER_LEN + RECORD_TRAILER_LEN) as u64 + self.payload_len as u64
    }
}

/// Decodes and checks a record header.
pub(crate) fn decode_header(b: &[u8; RECORD_HEADER_LEN]) -> Result<RecordHeader, RecordProblem> {
    let magic = get4(b, 0);
    if magic != RECORD_MAGIC {
        return Err(RecordProblem::BadMagic { found: magic });
    }
    let stored = get_u32(b, 32);
    let computed = crc(&b[..32]);
    if stored != computed {
        return Err(RecordProblem::HeaderChecksum { stored, computed });
    }
    let version = get_u16(b, 4);
    if version != FORMAT_VERSION {
        return Err(RecordProblem::UnsupportedVersion(version));
    }
    let kind = get_u16(b, 6);
    let payload_len = get_u32(b, 8);
    let pl = payload_len as usize;
    match kind {
        KIND_MEASUREMENT => {
            if pl < PAYLOAD_FIXED_LEN
                || !(pl - PAYLOAD_FIXED_LEN).is_multiple_of(READING_LEN)
                || (pl - PAYLOAD_FIXED_LEN) / READING_LEN > MAX_READINGS_PER_RECORD
            {
                return Err(RecordProblem::BadLength { payload_len });
            }
        }
        KIND_REJECTION => {
            if pl != REJECTION_PAYLOAD_LEN {
                return Err(RecordProblem::BadLength { payload_len });
            }
        }
        _ => return Err(RecordProblem::UnknownKind(kind)),
    }
    Ok(RecordHeader {
        kind,
        payload_len,
        grid_cells: get_u32(b, 12),
        seq: get_u64(b, 16),
        prev_seq: get_u64(b, 24),
    })
}

/// The fixed fields of a decoded payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct PayloadMeta {
    pub camera_id: u32,
    pub pose: [f32; 4],
}

/// A decoded rejection payload.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct RejectionMeta {
    pub rejected_total: u64,
}

/// Checks a rejection record's payload CRC (`body` = payload and trailer) and decodes it.
pub(crate) fn decode_rejection(header: &RecordHeader, body: &[u8]) -> Result<RejectionMeta, RecordProblem> {
    let pl = header.payload_len as usize;
    if pl != REJECTION_PAYLOAD_LEN || body.len() != pl + RECORD_TRAILER_LEN {
        return Err(RecordProblem::BadLength { payload_len: header.payload_len });
    }
    let stored = get_u32(body, pl);
    let computed = crc(&body[..pl]);
    if stored != computed {
        return Err(RecordProblem::PayloadChecksum { stored, computed });
    }
    Ok(RejectionMeta { rejected_total: get_u64(body, 24) })
}

/// The payload CRC stored in a record's trailer (`body` = payload and trailer), unchecked.
pub(crate) fn stored_payload_crc(body_trailer: &[u8; RECORD_TRAILER_LEN]) -> u32 {
    u32::from_le_bytes(*body_trailer)
}

/// Checks the payload CRC (`body` = payload followed by the 4-byte trailer) and decodes the
/// readings into `out` (cleared first).
pub(crate) fn decode_payload(
    header: &RecordHeader,
    body: &[u8],
    out: &mut Vec<CellReading>,
) -> Result<PayloadMeta, RecordProblem> {
    let pl = header.payload_len as usize;
    if body.len() != pl + RECORD_TRAILER_LEN {
        return Err(RecordProblem::BadLength { payload_len: header.payload_len });
    }
    let payload = &body[..pl];
    let stored = get_u32(body, pl);
    let computed = crc(payload);
    if stored != computed {
        return Err(RecordProblem::PayloadChecksum { stored, computed });
    }
    let count = get_u32(payload, 4) as usize;
    if PAYLOAD_FIXED_LEN + READING_LEN * count != pl {
        return Err(RecordProblem::BadLength { payload_len: header.payload_len });
    }
    let meta = PayloadMeta {
        camera_id: get_u32(payload, 0),
        pose: [get_f32(payload, 8), get_f32(payload, 12), get_f32(payload, 16), get_f32(payload, 20)],
    };
    out.clear();
    out.extend(payload[PAYLOAD_FIXED_LEN..].chunks_exact(READING_LEN).map(|r| CellReading {
        index: get_u32(r, 0),
        value: get_f32(r, 4),
        noise_var: get_f32(r, 8),
    }));
    Ok(meta)
}

/// Encodes a snapshot header.
pub(crate) fn encode_snapshot_header(
    cells: u32,
    last_seq: u64,
    fingerprint: &[u8; 32],
) -> [u8; SNAPSHOT_HEADER_LEN] {
    let mut b = [0u8; SNAPSHOT_HEADER_LEN];
    put(&mut b, 0, &SNAPSHOT_MAGIC);
    put(&mut b, 4, &FORMAT_VERSION.to_le_bytes());
    put(&mut b, 6, &KIND_SNAPSHOT.to_le_bytes());
    put(&mut b, 8, &cells.to_le_bytes());
    // 12..16: flags, zero.
    put(&mut b, 16, &last_seq.to_le_bytes());
    put(&mut b, 24, fingerprint);
    let c = crc(&b[..56]);
    put(&mut b, 56, &c.to_le_bytes());
    // 60..64: reserved, zero.
    b
}

/// What is wrong with a snapshot file.
#[derive(Debug, Clone, PartialEq)]
pub enum SnapshotProblem {
    /// Shorter or longer than its header says.
    BadLength {
        /// Length of the file.
        file_len: u64,
        /// Length the header (or the minimum header) requires.
        expected: u64,
    },
    /// The first four bytes are not `WTMS`.
    BadMagic,
    /// The header's CRC does not match.
    HeaderChecksum,
    /// A format version or kind this code does not read.
    Unsupported {
        /// Version found.
        version: u16,
        /// Kind found.
        kind: u16,
    },
    /// The snapshot holds a belief of another size.
    CellCount {
        /// Cells in the snapshot.
        snapshot: u32,
        /// Cells of the prior passed to `open`.
        expected: u32,
    },
    /// The sequence number in the header differs from the file name's.
    NameMismatch {
        /// Sequence number in the header.
        header_seq: u64,
    },
    /// The SHA-256 of the cells (the belief fingerprint) does not match the header.
    FingerprintMismatch,
    /// Checksums match but a cell is not a valid Gaussian.
    InvalidCells(wtm_belief::BeliefError),
    /// The file could not be read.
    Unreadable(String),
}

impl fmt::Display for SnapshotProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadLength { file_len, expected } => {
                write!(f, "file is {file_len} bytes, expected {expected}")
            }
            Self::BadMagic => write!(f, "no snapshot magic"),
            Self::HeaderChecksum => write!(f, "header checksum mismatch"),
            Self::Unsupported { version, kind } => write!(f, "unsupported version {version} / kind {kind}"),
            Self::CellCount { snapshot, expected } => {
                write!(f, "snapshot has {snapshot} cells, the belief has {expected}")
            }
            Self::NameMismatch { header_seq } => {
                write!(f, "header says seq {header_seq}, which differs from the file name")
            }
            Self::FingerprintMismatch => write!(f, "cells do not match their SHA-256 fingerprint"),
            Self::InvalidCells(e) => write!(f, "intact snapshot with an invalid cell: {e}"),
            Self::Unreadable(e) => write!(f, "unreadable: {e}"),
        }
    }
}

/// A decoded, checked snapshot header.
pub(crate) struct SnapshotHeader {
    pub cells: u32,
    pub last_seq: u64,
    pub fingerprint: [u8; 32],
}

pub(crate) fn decode_snapshot_header(
    b: &[u8; SNAPSHOT_HEADER_LEN],
) -> Result<SnapshotHeader, SnapshotProblem> {
    if get4(b, 0) != SNAPSHOT_MAGIC {
        return Err(SnapshotProblem::BadMagic);
    }
    if get_u32(b, 56) != crc(&b[..56]) {
        return Err(SnapshotProblem::HeaderChecksum);
    }
    let (version, kind) = (get_u16(b, 4), get_u16(b, 6));
    if version != FORMAT_VERSION || kind != KIND_SNAPSHOT {
        return Err(SnapshotProblem::Unsupported { version, kind });
    }
    let mut fingerprint = [0u8; 32];
    fingerprint.copy_from_slice(&b[24..56]);
    Ok(SnapshotHeader { cells: get_u32(b, 8), last_seq: get_u64(b, 16), fingerprint })
}

/// Encodes cells as LE `(mean, var, corr_sd)` triples into `out`
/// (`out.len() == SNAPSHOT_CELL_LEN * cells.len()`).
#[inline]
pub(crate) fn encode_cells(cells: &[BeliefCell], out: &mut [u8]) {
    for (dst, c) in out.chunks_exact_mut(SNAPSHOT_CELL_LEN).zip(cells) {
        wtm_belief::encode_cell(c, dst);
    }
}

/// Decodes LE `(mean, var, corr_sd)` triples into `cells`
/// (`bytes.len() == SNAPSHOT_CELL_LEN * cells.len()`).
#[inline]
pub(crate) fn decode_cells(bytes: &[u8], cells: &mut [BeliefCell]) {
    for (src, c) in bytes.chunks_exact(SNAPSHOT_CELL_LEN).zip(cells) {
        *c = BeliefCell { mean: get_f32(src, 0), var: get_f32(src, 4), corr_sd: get_f32(src, 8) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn record_round_trip_and_every_bit_flip_is_caught() {
        let readings = [
            CellReading { index: 3, value: 1.25, noise_var: 0.5 },
            CellReading { index: 7, value: 0.75, noise_var: 0.125 },
        ];
        let m = JournalMeasurement {
            seq: 42,
            camera_id: 2,
            x_m: 1.0,
            y_m: 2.0,
            z_m: 3.0,
            yaw_rad: 0.5,
            readings: &readings,
        };
        let mut buf = Vec::with_capacity(record_len(2));
        let cap = buf.capacity();
        let len = encode_record(&mut buf, 100, 41, &m);
        assert_eq!(len, record_len(2));
        assert_eq!(buf.capacity(), cap, "encoding must not reallocate");
        let mut hb = [0u8; RECORD_HEADER_LEN];
        hb.copy_from_slice(&buf[..RECORD_HEADER_LEN]);
        let h = decode_header(&hb).expect("valid header");
        assert_eq!((h.seq, h.prev_seq, h.grid_cells, h.record_len()), (42, 41, 100, len as u64));
        let mut out = Vec::new();
        let meta = decode_payload(&h, &buf[RECORD_HEADER_LEN..], &mut out).expect("valid payload");
        assert_eq!(meta.camera_id, 2);
        assert_eq!(meta.pose, [1.0, 2.0, 3.0, 0.5]);
        assert_eq!(out, readings);
        for bit in 0..len * 8 {
            let mut b = buf.clone();
            b[bit / 8] ^= 1 << (bit % 8);
            let mut hb = [0u8; RECORD_HEADER_LEN];
            hb.copy_from_slice(&b[..RECORD_HEADER_LEN]);
            let ok = decode_header(&hb)
                .and_then(|h| decode_payload(&h, &b[RECORD_HEADER_LEN..], &mut out).map(|_| ()));
            assert!(ok.is_err(), "flipping bit {bit} went unnoticed");
        }
    }

    #[test]
    fn measurement_crc_is_the_records_payload_crc() {
        let readings: Vec<CellReading> = (0..700)
            .map(|k| CellReading { index: k * 3, value: 1.0 + k as f32 * 0.01, noise_var: 0.05 })
            .collect();
        let m = JournalMeasurement {
            seq: 9,
            camera_id: 1,
            x_m: 4.0,
            y_m: 5.0,
            z_m: 2.5,
            yaw_rad: 0.25,
            readings: &readings,
        };
        let mut buf = Vec::new();
        let len = encode_record(&mut buf, 5000, 8, &m);
        let stored = u32::from_le_bytes(buf[len - 4..len].try_into().expect("4 bytes"));
        assert_eq!(measurement_crc(&m), stored);
        // Any change of the contents changes the digest.
        let mut other = readings.clone();
        other[699].value += 1e-3;
        assert_ne!(measurement_crc(&JournalMeasurement { readings: &other, ..m }), stored);
        assert_ne!(measurement_crc(&JournalMeasurement { camera_id: 0, ..m }), stored);
    }

    #[test]
    fn rejection_round_trip_and_every_bit_flip_is_caught() {
        let r = JournalRejection { seq: 12, reason: 13, camera_id: 1, pose: [1.0, 2.0, 3.0, 0.5] };
        let b = encode_rejection(100, 11, &r, 4);
        let mut hb = [0u8; RECORD_HEADER_LEN];
        hb.copy_from_slice(&b[..RECORD_HEADER_LEN]);
        let h = decode_header(&hb).expect("valid header");
        assert_eq!((h.kind, h.seq, h.prev_seq, h.record_len()), (KIND_REJECTION, 12, 11, b.len() as u64));
        let meta = decode_rejection(&h, &b[RECORD_HEADER_LEN..]).expect("valid payload");
        assert_eq!(meta.rejected_total, 4);
        for bit in 0..b.len() * 8 {
            let mut c = b;
            c[bit / 8] ^= 1 << (bit % 8);
            let mut hb = [0u8; RECORD_HEADER_LEN];
            hb.copy_from_slice(&c[..RECORD_HEADER_LEN]);
            let ok = decode_header(&hb).and_then(|h| {
                if h.kind == KIND_REJECTION {
                    decode_rejection(&h, &c[RECORD_HEADER_LEN..]).map(|_| ())
                } else {
                    Err(RecordProblem::UnknownKind(h.kind))
                }
            });
            assert!(ok.is_err(), "flipping bit {bit} went unnoticed");
        }
    }
}
