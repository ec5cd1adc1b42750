//! Round trips, crashes and damaged journals: recovery keeps every good record, reports what it
//! drops and never loads garbage into the belief.

mod common;

use std::fs::OpenOptions;
use std::io::Write;

use common::{Meas, TempDir, flip_bit, measurement, prior, replay, same_bits, segments, snapshots};
use wtm_belief::{BeliefError, CellReading, fingerprint};
use wtm_journal::format::{RECORD_HEADER_LEN, encode_record, record_len};
use wtm_journal::{Journal, JournalError, JournalOptions, RecordProblem, SnapshotProblem};

const CELLS: usize = 60 * 50;

fn options(snapshot_every: u64) -> JournalOptions {
    JournalOptions { snapshot_every, max_readings: 400 }
}

fn stream(seed: u64, n: u64) -> Vec<Meas> {
    // Every fifth seq is skipped: a rejected measurement is never journaled.
    (1..)
        .filter(|s: &u64| !s.is_multiple_of(5))
        .take(n as usize)
        .map(|s| measurement(seed, s, CELLS, 300))
        .collect()
}

/// Appends `ms` (fusing live) with `maybe_snapshot` after each; returns the live belief and the
/// durable segment length after each append.
fn run(journal: &mut Journal, belief: &mut [wtm_belief::BeliefCell], ms: &[Meas]) -> Vec<u64> {
    let mut lens = Vec::new();
    for m in ms {
        journal.append_and_fuse(&m.as_journal(), belief).expect("append");
        lens.push(journal.current_segment().1);
        journal.maybe_snapshot(belief).expect("snapshot");
    }
    lens
}

#[test]
fn round_trip_with_snapshots_rebuilds_the_live_fingerprint() {
    let tmp = TempDir::new("round-trip");
    let p = prior(CELLS);
    let ms = stream(1, 500);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(37)).expect("open");
    assert!(rec.is_clean() && rec.last_seq == 0 && rec.snapshot_used.is_none());
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms);
    assert!(same_bits(&live, &replay(&p, &ms)));
    let last = j.last_seq();
    drop(j);

    // Only the newest snapshot and its predecessor remain, plus the segments after the older.
    let snaps = snapshots(&tmp.journal());
    assert_eq!(snaps.len(), 2, "{snaps:?}");
    assert!(segments(&tmp.journal()).len() <= 2);

    let (j, rec) = Journal::open(tmp.journal(), &p, options(37)).expect("reopen");
    println!("{rec}");
    assert!(rec.is_clean(), "{rec}");
    assert_eq!(rec.last_seq, last);
    assert_eq!(rec.snapshot_used, Some(j.snapshots()[1]));
    assert_eq!(rec.records_replayed, 500 % 37);
    assert_eq!(fingerprint(&rec.cells), fingerprint(&live));
    assert!(same_bits(&rec.cells, &live));
}

#[test]
fn crash_by_drop_mid_way_keeps_every_record_and_appends_continue() {
    let tmp = TempDir::new("drop");
    let p = prior(CELLS);
    let ms = stream(2, 120);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(50)).expect("open");
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms[..73]);
    drop(j); // "crash": no flush, no close-time work

    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(50)).expect("reopen");
    assert!(rec.is_clean(), "{rec}");
    assert_eq!(rec.last_seq, ms[72].seq);
    assert_eq!(rec.snapshot_used, Some(ms[49].seq));
    assert!(same_bits(&rec.cells, &live));
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms[73..]);
    drop(j);
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(50)).expect("reopen");
    assert!(rec.is_clean(), "{rec}");
    assert!(same_bits(&rec.cells, &replay(&p, &ms)));
}

#[test]
fn partial_record_written_by_hand_is_dropped_and_log_truncated() {
    let tmp = TempDir::new("partial");
    let p = prior(CELLS);
    let ms = stream(3, 12);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("open");
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms[..10]);
    let (seg, good_len) = (j.current_segment().0.to_path_buf(), j.current_segment().1);
    let prev = j.last_seq();
    drop(j);

    // The crash hit in the middle of writing record 11.
    let mut buf = Vec::new();
    let n = encode_record(&mut buf, CELLS as u32, prev, &ms[10].as_journal());
    for cut in [1, RECORD_HEADER_LEN - 1, RECORD_HEADER_LEN, RECORD_HEADER_LEN + 5, n - 1] {
        OpenOptions::new()
            .append(true)
            .open(&seg)
            .expect("open segment")
            .write_all(&buf[..cut])
            .expect("write");
        let (j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
        assert_eq!(rec.dropped.len(), 1, "{rec}");
        let d = &rec.dropped[0];
        assert_eq!((d.offset, d.bytes_dropped), (good_len, cut as u64));
        assert!(matches!(d.problem, RecordProblem::Truncated { .. }), "{d}");
        assert!(d.preserved_as.as_ref().is_some_and(|p| p.exists()));
        assert_eq!(rec.last_seq, prev);
        assert!(same_bits(&rec.cells, &live));
        assert_eq!(std::fs::metadata(&seg).expect("stat").len(), good_len, "log truncated");
        drop(j);
    }
    // Appends continue after the last good record.
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
    assert!(rec.is_clean(), "{rec}");
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms[10..]);
    drop(j);
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
    assert!(rec.is_clean(), "{rec}");
    assert!(same_bits(&rec.cells, &replay(&p, &ms)));
}

#[test]
fn truncated_last_record_is_detected_dropped_and_appends_continue() {
    let tmp = TempDir::new("truncated");
    let p = prior(CELLS);
    let ms = stream(4, 20);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("open");
    let mut live = rec.cells;
    let lens = run(&mut j, &mut live, &ms[..15]);
    let seg = j.current_segment().0.to_path_buf();
    drop(j);
    // Cut the last record short (the tail of the final write never reached the disk).
    let f = OpenOptions::new().write(true).open(&seg).expect("open segment");
    f.set_len(lens[14] - 7).expect("truncate");
    drop(f);

    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
    println!("{rec}");
    assert_eq!(rec.dropped.len(), 1);
    assert_eq!(rec.dropped[0].seq, Some(ms[14].seq));
    assert!(matches!(rec.dropped[0].problem, RecordProblem::Truncated { .. }));
    assert_eq!(rec.last_seq, ms[13].seq);
    assert!(same_bits(&rec.cells, &replay(&p, &ms[..14])));
    assert_eq!(std::fs::metadata(&seg).expect("stat").len(), lens[13]);
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms[14..]);
    drop(j);
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
    assert!(rec.is_clean(), "{rec}");
    assert!(same_bits(&rec.cells, &replay(&p, &ms)));
}

#[test]
fn flipped_bit_in_a_middle_record_stops_replay_there() {
    let p = prior(CELLS);
    let ms = stream(5, 10);
    // A bit in the payload (a reading), in the header's length field, and in the seq.
    for (name, at, expect_header) in
        [("payload", RECORD_HEADER_LEN as u64 + 30, false), ("length", 9, true), ("seq", 17, true)]
    {
        let tmp = TempDir::new(&format!("flip-{name}"));
        let (mut j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("open");
        let mut live = rec.cells;
        let lens = run(&mut j, &mut live, &ms);
        let seg = j.current_segment().0.to_path_buf();
        drop(j);
        flip_bit(&seg, lens[4] + at, 3); // inside record 6 (index 5)

        let (j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
        println!("{rec}");
        assert_eq!(rec.dropped.len(), 1, "{rec}");
        let d = &rec.dropped[0];
        assert_eq!(d.offset, lens[4]);
        assert_eq!(d.bytes_dropped, lens[9] - lens[4]);
        if expect_header {
            assert!(matches!(d.problem, RecordProblem::HeaderChecksum { .. }), "{d}");
        } else {
            assert!(matches!(d.problem, RecordProblem::PayloadChecksum { .. }), "{d}");
            assert_eq!(d.seq, Some(ms[5].seq));
        }
        assert_eq!(rec.last_seq, ms[4].seq);
        assert_eq!(rec.records_replayed, 5);
        // Exactly the good prefix, no garbage.
        assert!(same_bits(&rec.cells, &replay(&p, &ms[..5])));
        let kept = d.preserved_as.clone().expect("tail kept");
        assert_eq!(std::fs::metadata(&kept).expect("stat").len(), lens[9] - lens[4]);
        assert_eq!(std::fs::metadata(&seg).expect("stat").len(), lens[4]);
        assert_eq!(j.last_seq(), ms[4].seq);
    }
}

#[test]
fn zero_filled_tail_is_bad_magic_not_garbage() {
    let tmp = TempDir::new("zeros");
    let p = prior(CELLS);
    let ms = stream(6, 5);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("open");
    let mut live = rec.cells;
    let lens = run(&mut j, &mut live, &ms);
    let seg = j.current_segment().0.to_path_buf();
    drop(j);
    // Some file systems extend the size before the data lands: zeros after a crash.
    OpenOptions::new().append(true).open(&seg).expect("open").write_all(&[0u8; 4096]).expect("write");
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
    assert_eq!(rec.dropped.len(), 1);
    assert!(matches!(rec.dropped[0].problem, RecordProblem::BadMagic { .. }));
    assert_eq!(rec.dropped[0].offset, lens[4]);
    assert!(same_bits(&rec.cells, &live));
}

#[test]
fn flipped_bit_in_newest_snapshot_falls_back_to_the_previous_one() {
    let tmp = TempDir::new("snap-fallback");
    let p = prior(CELLS);
    let ms = stream(7, 95);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(30)).expect("open");
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms);
    let snaps = j.snapshots().to_vec();
    assert_eq!(snaps, vec![ms[59].seq, ms[89].seq]);
    drop(j);
    let newest = snapshots(&tmp.journal()).pop().expect("a snapshot");
    flip_bit(&newest, 64 + 12 * 1234 + 2, 0);

    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(30)).expect("reopen");
    println!("{rec}");
    assert_eq!(rec.snapshots_rejected.len(), 1);
    assert_eq!(rec.snapshots_rejected[0].problem, SnapshotProblem::FingerprintMismatch);
    assert_eq!(rec.snapshot_used, Some(snaps[0]));
    assert_eq!(rec.records_replayed, 35);
    assert!(rec.dropped.is_empty());
    assert!(same_bits(&rec.cells, &live), "previous snapshot + log = live belief");
    assert!(!newest.exists(), "the bad snapshot is set aside");
    // It snapshots again at once (35 >= 30) and carries on.
    let info = j.maybe_snapshot(&rec.cells).expect("snapshot").expect("due");
    assert_eq!(info.seq, ms[94].seq);
    drop(j);
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(30)).expect("reopen");
    assert!(rec.is_clean(), "{rec}");
    assert!(same_bits(&rec.cells, &live));
}

#[test]
fn bad_only_snapshot_falls_back_to_the_prior_plus_the_whole_log() {
    let tmp = TempDir::new("snap-prior");
    let p = prior(CELLS);
    let ms = stream(8, 45);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(30)).expect("open");
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms);
    drop(j);
    let snap = snapshots(&tmp.journal()).pop().expect("a snapshot");
    flip_bit(&snap, 20, 1); // the seq in the header: header checksum
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(30)).expect("reopen");
    println!("{rec}");
    assert_eq!(rec.snapshots_rejected[0].problem, SnapshotProblem::HeaderChecksum);
    assert_eq!(rec.snapshot_used, None);
    assert_eq!(rec.records_replayed, 45);
    assert!(same_bits(&rec.cells, &live));
}

#[test]
fn truncated_snapshot_and_leftover_temp_file() {
    let tmp = TempDir::new("snap-trunc");
    let p = prior(CELLS);
    let ms = stream(9, 40);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(30)).expect("open");
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms);
    drop(j);
    let snap = snapshots(&tmp.journal()).pop().expect("a snapshot");
    let f = OpenOptions::new().write(true).open(&snap).expect("open");
    f.set_len(1000).expect("truncate");
    drop(f);
    std::fs::write(tmp.journal().join("snapshot-00000000000000000099.tmp"), b"half a snapshot").expect("tmp");
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(30)).expect("reopen");
    println!("{rec}");
    assert!(matches!(rec.snapshots_rejected[0].problem, SnapshotProblem::BadLength { .. }));
    assert!(rec.warnings.iter().any(|w| w.contains(".tmp")));
    assert!(!tmp.journal().join("snapshot-00000000000000000099.tmp").exists());
    assert!(same_bits(&rec.cells, &live));
}

#[test]
fn duplicate_seq_is_dropped_and_append_refuses_it() {
    let tmp = TempDir::new("duplicate");
    let p = prior(CELLS);
    let ms = stream(10, 8);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("open");
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms[..5]);
    // The live API refuses a resend.
    let err = j.append(&ms[3].as_journal()).expect_err("duplicate");
    assert!(matches!(err, JournalError::SeqNotIncreasing { .. }), "{err}");
    let seg = j.current_segment().0.to_path_buf();
    let last = j.last_seq();
    drop(j);
    // A duplicate record on disk (as a buggy writer would leave it) with valid checksums,
    // followed by a good record chained to the last real one.
    let mut buf = Vec::new();
    let mut dup = ms[3].clone();
    dup.readings[0].value += 1.0; // different content: it must not be applied
    let n = encode_record(&mut buf, CELLS as u32, last, &dup.as_journal());
    let mut f = OpenOptions::new().append(true).open(&seg).expect("open");
    f.write_all(&buf[..n]).expect("write");
    let n = encode_record(&mut buf, CELLS as u32, last, &ms[5].as_journal());
    f.write_all(&buf[..n]).expect("write");
    drop(f);

    let (_j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
    println!("{rec}");
    assert_eq!(rec.dropped.len(), 1);
    assert_eq!(rec.dropped[0].seq, Some(ms[3].seq));
    assert_eq!(rec.dropped[0].problem, RecordProblem::Duplicate { last_seq: last });
    assert_eq!(rec.last_seq, ms[5].seq);
    assert!(same_bits(&rec.cells, &replay(&p, &ms[..6])));
}

#[test]
fn a_missing_segment_is_a_gap_not_silently_skipped() {
    let tmp = TempDir::new("gap");
    let p = prior(CELLS);
    let ms = stream(11, 25);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(10)).expect("open");
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms);
    drop(j);
    // Lose both snapshots and the first segment: the second segment no longer chains to 0.
    for s in snapshots(&tmp.journal()) {
        std::fs::remove_file(s).expect("rm");
    }
    let segs = segments(&tmp.journal());
    assert!(segs.len() >= 2, "{segs:?}");
    std::fs::remove_file(&segs[0]).expect("rm");
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(10)).expect("reopen");
    println!("{rec}");
    assert!(matches!(rec.dropped[0].problem, RecordProblem::Gap { last_seq: 0, .. }), "{rec}");
    assert_eq!(rec.last_seq, 0);
    assert!(same_bits(&rec.cells, &p), "nothing after a gap is loaded");
    // Appends continue (the empty, misnamed segment is replaced), and survive a reopen.
    let (mut j, rec) = (_j, rec);
    let mut live = rec.cells;
    let again = stream(11, 3);
    run(&mut j, &mut live, &again);
    assert_eq!(segments(&tmp.journal()).len(), 1);
    drop(j);
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(10)).expect("reopen");
    assert!(rec.is_clean(), "{rec}");
    assert!(same_bits(&rec.cells, &replay(&p, &again)));
}

#[test]
fn invalid_measurements_are_refused_without_writing() {
    let tmp = TempDir::new("refuse");
    let p = prior(CELLS);
    let (mut j, _rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("open");
    let mut m = measurement(12, 1, CELLS, 10);
    for (bad, what) in [
        (CellReading { index: CELLS as u32, value: 1.0, noise_var: 0.1 }, "out of map"),
        (CellReading { index: 0, value: f32::NAN, noise_var: 0.1 }, "NaN"),
        (CellReading { index: 0, value: 1.0, noise_var: 0.0 }, "zero variance"),
        (CellReading { index: 0, value: 1.0, noise_var: -1.0 }, "negative variance"),
        (CellReading { index: 0, value: 1.0, noise_var: f32::INFINITY }, "infinite variance"),
    ] {
        m.readings.push(bad);
        let err = j.append(&m.as_journal()).expect_err(what);
        assert!(matches!(err, JournalError::InvalidMeasurement { .. }), "{what}: {err}");
        m.readings.pop();
    }
    let empty = Meas { readings: vec![], ..m.clone() };
    assert!(matches!(
        j.append(&empty.as_journal()),
        Err(JournalError::InvalidMeasurement { source: BeliefError::EmptyMeasurement, .. })
    ));
    let big = measurement(12, 1, CELLS, 1);
    let big = Meas { readings: vec![big.readings[0]; 401], ..big };
    assert!(matches!(j.append(&big.as_journal()), Err(JournalError::TooManyReadings { .. })));
    assert_eq!(j.current_segment().1, 0, "nothing written");
    j.append(&m.as_journal()).expect("the good one");
    assert_eq!(j.current_segment().1, record_len(m.readings.len()) as u64);
}

#[test]
fn a_second_open_is_refused_while_the_first_holds_the_lock() {
    let tmp = TempDir::new("lock");
    let p = prior(CELLS);
    let (j, _) = Journal::open(tmp.journal(), &p, options(10)).expect("open");
    let err = Journal::open(tmp.journal(), &p, options(10)).expect_err("locked");
    assert!(matches!(err, JournalError::Locked { .. }), "{err}");
    drop(j);
    Journal::open(tmp.journal(), &p, options(10)).expect("free again");
}

#[test]
fn a_prior_of_another_size_does_not_load_the_records() {
    let tmp = TempDir::new("grid");
    let p = prior(CELLS);
    let ms = stream(13, 5);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("open");
    let mut live = rec.cells;
    run(&mut j, &mut live, &ms);
    drop(j);
    let seg = segments(&tmp.journal());
    let before: Vec<u64> = seg.iter().map(|s| std::fs::metadata(s).expect("stat").len()).collect();
    let other = prior(CELLS + 1);
    let err = Journal::open(tmp.journal(), &other, options(1000)).expect_err("wrong size");
    assert!(matches!(err, JournalError::WrongBeliefSize { .. }), "{err}");
    println!("{err}");
    let after: Vec<u64> = seg.iter().map(|s| std::fs::metadata(s).expect("stat").len()).collect();
    assert_eq!(before, after, "nothing changed");
    // With a snapshot, the snapshot's cell count says it.
    let (mut j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
    assert!(rec.is_clean());
    j.snapshot(&live).expect("snapshot");
    drop(j);
    let err = Journal::open(tmp.journal(), &other, options(1000)).expect_err("wrong size");
    assert!(matches!(err, JournalError::WrongBeliefSize { .. }), "{err}");
    let (_j, rec) = Journal::open(tmp.journal(), &p, options(1000)).expect("reopen");
    assert!(rec.is_clean(), "{rec}");
    assert!(same_bits(&rec.cells, &live));
}

fn rejection(seq: u64) -> wtm_journal::JournalRejection {
    wtm_journal::JournalRejection { seq, reason: 6, camera_id: 0, pose: [1.0, 2.0, 3.0, 0.0] }
}

/// The rejected-measurement count survives a reopen; a write torn in one counter slot leaves
/// the previous count in the other, and the rejection records still in the log carry the
/// count too; a counter file with no valid slot is reported; the belief is never affected,
/// and a rejection decides its seq.
#[test]
fn rejected_count_survives_reopen_and_a_torn_slot() {
    let tmp = TempDir::new("rejected");
    let p = prior(1000);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, JournalOptions::default()).expect("open");
    assert_eq!(j.rejected(), 0);
    assert!(rec.warnings.is_empty(), "{:?}", rec.warnings);
    let mut live = rec.cells;
    j.append_and_fuse(&measurement(1, 1, 1000, 50).as_journal(), &mut live).expect("append");
    for k in 1..=5 {
        assert_eq!(j.append_rejection(&rejection(1 + k)).expect("rejection"), k);
    }
    assert_eq!(j.last_seq(), 6, "a rejection decides its seq");
    assert!(j.append_rejection(&rejection(6)).is_err(), "a decided seq is not decided again");
    let m7 = measurement(2, 7, 1000, 50);
    j.append_and_fuse(&m7.as_journal(), &mut live).expect("append after rejections");
    drop(j);
    let (j, rec) = Journal::open(tmp.journal(), &p, JournalOptions::default()).expect("reopen");
    assert_eq!(j.rejected(), 5);
    assert_eq!((rec.last_seq, rec.records_replayed, rec.rejections_replayed), (7, 7, 5));
    let decided: Vec<(u64, bool)> = rec.decided.iter().map(|d| (d.seq, d.fused)).collect();
    assert_eq!(decided, [(1, true), (2, false), (3, false), (4, false), (5, false), (6, false), (7, true)]);
    assert_eq!(rec.decided[6].crc, wtm_journal::measurement_crc(&m7.as_journal()), "the digest of seq 7");
    assert!(rec.warnings.is_empty(), "{:?}", rec.warnings);
    assert!(same_bits(&rec.cells, &live));
    drop(j);

    // 5 is in slot 1 (bytes 16..32), 4 in slot 0: tear slot 1. The log's last rejection
    // record still says 5.
    let path = tmp.journal().join(wtm_journal::COUNTERS_FILE);
    flip_bit(&path, 19, 3);
    let (mut j, rec) = Journal::open(tmp.journal(), &p, JournalOptions::default()).expect("reopen torn");
    assert_eq!(j.rejected(), 5, "the records keep the count the torn slot lost");
    assert!(rec.warnings.is_empty(), "{:?}", rec.warnings);
    assert_eq!(j.append_rejection(&rejection(8)).expect("rejection"), 6, "counting goes on from there");
    drop(j);

    // Both slots garbage: a warning naming the file; the records keep the count; the belief
    // is untouched.
    std::fs::write(&path, [0xAAu8; 32]).expect("garble");
    let (j, rec) = Journal::open(tmp.journal(), &p, JournalOptions::default()).expect("reopen garbled");
    assert_eq!(j.rejected(), 6);
    assert!(rec.warnings.iter().any(|w| w.contains("counters.bin")), "{:?}", rec.warnings);
    assert!(same_bits(&rec.cells, &live));
}

mod property {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig { cases: 32, ..ProptestConfig::default() })]

        /// Random valid streams, random snapshot cadence, a crash at a random moment (between
        /// appends, part-way through writing a record, or part-way through a snapshot): the
        /// recovered belief is exactly the applied prefix, and finishing the stream afterwards
        /// gives the fault-free belief.
        #[test]
        fn random_crash_points_recover_the_applied_prefix(
            seed in any::<u64>(),
            n in 1u64..40,
            every in 1u64..12,
            crash_after in 0u64..40,
            crash_kind in 0u8..3,
            cut_frac in 0.0f64..1.0,
        ) {
            let tmp = TempDir::new("prop");
            let p = prior(CELLS);
            let ms = stream(seed, n);
            let k = (crash_after % (n + 1)) as usize;
            let (mut j, rec) = Journal::open(tmp.journal(), &p, options(every)).expect("open");
            let mut live = rec.cells;
            run(&mut j, &mut live, &ms[..k]);
            let (seg, _) = j.current_segment();
            let seg = seg.to_path_buf();
            let last = j.last_seq();
            drop(j);
            match crash_kind {
                1 if k < ms.len() => {
                    let mut buf = Vec::new();
                    let len = encode_record(&mut buf, CELLS as u32, last, &ms[k].as_journal());
                    let cut = ((len as f64 * cut_frac) as usize).min(len - 1);
                    OpenOptions::new().append(true).open(&seg).expect("open")
                        .write_all(&buf[..cut]).expect("write");
                }
                2 => {
                    let name = format!("snapshot-{last:020}.tmp");
                    std::fs::write(tmp.journal().join(name), vec![7u8; (cut_frac * 5000.0) as usize])
                        .expect("tmp");
                }
                _ => {}
            }
            let (mut j, rec) = Journal::open(tmp.journal(), &p, options(every)).expect("reopen");
            prop_assert!(rec.dropped.iter().all(|d| matches!(
                d.problem, RecordProblem::Truncated { .. } | RecordProblem::BadMagic { .. })), "{}", rec);
            prop_assert_eq!(rec.last_seq, last);
            prop_assert!(same_bits(&rec.cells, &replay(&p, &ms[..k])));
            prop_assert!(same_bits(&rec.cells, &live));
            let mut live = rec.cells;
            run(&mut j, &mut live, &ms[k..]);
            drop(j);
            let (_j, rec) = Journal::open(tmp.journal(), &p, options(every)).expect("reopen");
            prop_assert!(rec.is_clean(), "{}", rec);
            prop_assert!(same_bits(&rec.cells, &replay(&p, &ms)));
            prop_assert!(wtm_belief::validate_cells(&rec.cells).is_ok());
        }
    }
}

/// A group of records with one commit: written in order, durable at the commit, reopened
/// like records appended one by one; a snapshot commits what is written first.
#[test]
fn a_group_commit_keeps_every_record() {
    let tmp = TempDir::new("group");
    let p = prior(1000);
    let (mut j, rec) =
        Journal::open(tmp.journal(), &p, JournalOptions { snapshot_every: 100, max_readings: 64 })
            .expect("open");
    let mut live = rec.cells;
    let ms: Vec<_> = (1..=5).map(|s| measurement(4, s, 1000, 50)).collect();
    for m in &ms[..3] {
        j.append_deferred(&m.as_journal()).expect("append");
        wtm_belief::fuse_readings(&mut live, m.as_journal().readings).expect("fuse");
    }
    j.append_rejection_deferred(&rejection(4)).expect("rejection");
    assert!(j.uncommitted());
    j.commit().expect("commit");
    assert!(!j.uncommitted());
    j.commit().expect("a commit with nothing written does nothing");
    j.append_deferred(&ms[4].as_journal()).expect("append");
    wtm_belief::fuse_readings(&mut live, ms[4].as_journal().readings).expect("fuse");
    j.snapshot(&live).expect("snapshot");
    assert!(!j.uncommitted(), "the snapshot committed the record before it");
    drop(j);
    let (j, rec) = Journal::open(tmp.journal(), &p, JournalOptions { snapshot_every: 100, max_readings: 64 })
        .expect("reopen");
    assert_eq!((rec.last_seq, j.rejected()), (5, 1));
    assert!(same_bits(&rec.cells, &live));
}
