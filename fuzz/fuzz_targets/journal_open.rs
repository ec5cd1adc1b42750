//! A damaged journal: the input patches the bytes of one file of a valid journal (three
//! measurement records and a rejection record in log segments, a snapshot and the rejected
//! counter) and may truncate it; reopening must never panic or load garbage. It returns an
//! error naming the problem, or the belief exactly as it was after some record `k <= 4`
//! (bit for bit, `k` its last seq; the rejection fuses nothing), with the rejected count at
//! most 1; an undamaged journal, or one whose counter alone is damaged, comes back with all
//! four records and the count 1 (the rejection record carries it too).
//!
//! The journal lives under the temporary directory (`TMPDIR`): `tools/fuzz.sh` points it at
//! a tmpfs, where the journal's file operations and fsyncs cost no disk I/O.
#![no_main]

use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use wtm_belief::{BeliefCell, CellReading, fuse_readings, validate_cells};
use wtm_journal::{COUNTERS_FILE, Journal, JournalMeasurement, JournalOptions, JournalRejection};

const CELLS: usize = 64;
/// Measurement records; the rejection record after them has seq `MEASUREMENTS + 1`.
const MEASUREMENTS: u64 = 3;
/// The last decided seq of the template journal.
const RECORDS: u64 = MEASUREMENTS + 1;
const OPTIONS: JournalOptions = JournalOptions { snapshot_every: 2, max_readings: 16 };

fn prior() -> Vec<BeliefCell> {
    (0..CELLS).map(|i| BeliefCell::prior(0.5 + i as f32 * 0.01, 0.3)).collect()
}

fn readings(seq: u64) -> Vec<CellReading> {
    (0..4)
        .map(|k| CellReading {
            index: (seq as u32 * 7 + k * 5) % CELLS as u32,
            value: 1.0 + k as f32,
            noise_var: 0.1,
        })
        .collect()
}

fn fresh_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("wtm-fuzz-journal-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).expect("journal dir");
    fs::set_permissions(&dir, fs::Permissions::from_mode(0o700)).expect("chmod");
    dir
}

struct Template {
    /// The files of a valid journal: (name, bytes), by name.
    files: Vec<(String, Vec<u8>)>,
    /// The belief after records 1..=k, for k = 0..=RECORDS (the last two equal).
    states: Vec<Vec<BeliefCell>>,
}

fn template() -> &'static Template {
    static TEMPLATE: OnceLock<Template> = OnceLock::new();
    TEMPLATE.get_or_init(|| {
        let dir = fresh_dir("template");
        let (mut j, rec) = Journal::open(&dir, &prior(), OPTIONS).expect("open");
        let mut cells = rec.cells;
        let mut states = vec![prior()];
        for seq in 1..=MEASUREMENTS {
            let readings = readings(seq);
            let m = JournalMeasurement {
                seq,
                camera_id: 1,
                x_m: 1.0,
                y_m: 2.0,
                z_m: 3.0,
                yaw_rad: 0.0,
                readings: &readings,
            };
            j.append_and_fuse(&m, &mut cells).expect("append");
            j.maybe_snapshot(&cells).expect("snapshot");
            let mut state = states.last().expect("state").clone();
            fuse_readings(&mut state, &readings).expect("fuse");
            assert!(state == cells, "the journal's live belief differs from plain fusion");
            states.push(state);
        }
        let rejection = JournalRejection { seq: RECORDS, reason: 6, camera_id: 0, pose: [0.0; 4] };
        assert_eq!(j.append_rejection(&rejection).expect("rejection"), 1);
        states.push(cells);
        drop(j);
        let mut files: Vec<(String, Vec<u8>)> = fs::read_dir(&dir)
            .expect("list")
            .flatten()
            .filter_map(|e| {
                let name = e.file_name().to_str()?.to_string();
                (name != "lock").then(|| (name, fs::read(e.path()).expect("read")))
            })
            .collect();
        files.sort();
        let _ = fs::remove_dir_all(&dir);
        assert!(
            files.len() >= 3,
            "template journal files: {:?}",
            files.iter().map(|f| &f.0).collect::<Vec<_>>()
        );
        Template { files, states }
    })
}

fn write_all(dir: &Path, files: &[(String, Vec<u8>)]) {
    for (name, bytes) in files {
        fs::write(dir.join(name), bytes).expect("write");
    }
}

fn same_bits(a: &[BeliefCell], b: &[BeliefCell]) -> bool {
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            x.mean.to_bits() == y.mean.to_bits()
                && x.var.to_bits() == y.var.to_bits()
                && x.corr_sd.to_bits() == y.corr_sd.to_bits()
        })
}

fuzz_target!(|data: &[u8]| {
    // data: [file selector, truncate flag, then (offset u16, xor u8) patches]
    let t = template();
    if data.len() < 2 {
        return;
    }
    let mut damaged = t.files.clone();
    let which = data[0] as usize % damaged.len();
    let bytes = &mut damaged[which].1;
    for p in data[2..].chunks_exact(3) {
        if bytes.is_empty() {
            break;
        }
        let at = u16::from_le_bytes([p[0], p[1]]) as usize % bytes.len();
        bytes[at] ^= p[2];
    }
    if data[1] & 1 == 1 && !bytes.is_empty() {
        let keep = (data[1] as usize >> 1) % bytes.len();
        bytes.truncate(keep);
    }
    let intact = damaged[which].1 == t.files[which].1;
    let counter_only = damaged[which].0 == COUNTERS_FILE;
    let dir = fresh_dir("case");
    write_all(&dir, &damaged);
    match Journal::open(&dir, &prior(), OPTIONS) {
        Ok((j, rec)) => {
            assert!(validate_cells(&rec.cells).is_ok(), "a recovered belief holds an invalid cell");
            assert!(rec.last_seq <= RECORDS, "a record that was never written appeared: {}", rec.last_seq);
            assert!(
                same_bits(&rec.cells, &t.states[rec.last_seq as usize]),
                "the recovered belief is not the belief after record {}",
                rec.last_seq
            );
            // The counter and the rejection record are checksummed, not signed: a patch can
            // only make a slot or the record invalid (CRC-32), so the count reads 1 or 0.
            assert!(j.rejected() <= 1, "the rejected count grew: {}", j.rejected());
            if intact || counter_only {
                assert_eq!(rec.last_seq, RECORDS, "records lost to damage elsewhere: {rec}");
                assert_eq!(j.rejected(), 1, "the rejection record's count was lost: {rec}");
            }
        }
        Err(e) => assert!(!intact, "an intact journal does not open: {e}"),
    }
});
