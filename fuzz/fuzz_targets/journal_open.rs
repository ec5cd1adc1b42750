//! A damaged journal: the input patches the bytes of a valid journal (three records in a log
//! segment, a snapshot and the rejected counter) and may truncate them; reopening must never
//! panic or load garbage: it returns an error naming the problem, or a belief whose every
//! cell is valid, with the records before the damage kept.
#![no_main]

use std::fs;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use wtm_belief::{BeliefCell, CellReading, validate_cells};
use wtm_journal::{Journal, JournalMeasurement, JournalOptions};

const CELLS: usize = 64;

fn prior() -> Vec<BeliefCell> {
    (0..CELLS).map(|i| BeliefCell::prior(0.5 + i as f32 * 0.01, 0.3)).collect()
}

fn fresh_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("wtm-fuzz-journal-{}-{name}", std::process::id()));
    let _ = fs::remove_dir_all(&dir);
    fs::create_dir_all(&dir).expect("journal dir");
    fs::set_permissions(&dir, fs::Permissions::from_mode(0o700)).expect("chmod");
    dir
}

/// The files of a valid journal: (name, bytes).
fn template() -> &'static [(String, Vec<u8>)] {
    static FILES: OnceLock<Vec<(String, Vec<u8>)>> = OnceLock::new();
    FILES.get_or_init(|| {
        let dir = fresh_dir("template");
        let opts = JournalOptions { snapshot_every: 2, max_readings: 16 };
        let (mut j, rec) = Journal::open(&dir, &prior(), opts).expect("open");
        let mut cells = rec.cells;
        for seq in 1..=3u64 {
            let readings: Vec<CellReading> = (0..4)
                .map(|k| CellReading {
                    index: (seq as u32 * 7 + k * 5) % CELLS as u32,
                    value: 1.0 + k as f32,
                    noise_var: 0.1,
                })
                .collect();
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
        }
        j.append_rejection(&wtm_journal::JournalRejection { seq: 4, reason: 6, camera_id: 0, pose: [0.0; 4] })
            .expect("rejection");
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
        files
    })
}

fn write_all(dir: &Path, files: &[(String, Vec<u8>)]) {
    for (name, bytes) in files {
        fs::write(dir.join(name), bytes).expect("write");
    }
}

fuzz_target!(|data: &[u8]| {
    // data: [file selector, truncate flag, then (offset u16, xor u8) patches]
    let files = template();
    if data.len() < 2 || files.is_empty() {
        return;
    }
    let mut damaged = files.to_vec();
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
    let dir = fresh_dir("case");
    write_all(&dir, &damaged);
    if let Ok((j, rec)) =
        Journal::open(&dir, &prior(), JournalOptions { snapshot_every: 2, max_readings: 16 })
    {
        assert!(validate_cells(&rec.cells).is_ok(), "a recovered belief holds an invalid cell");
        assert!(rec.last_seq <= 4, "a record that was never written appeared: {}", rec.last_seq);
        // The counter and the rejection record are checksummed, not signed: a patch can only
        // make a slot or the record invalid (CRC-32), so the count reads 1 or 0.
        assert!(j.rejected() <= 1, "the rejected count grew: {}", j.rejected());
    }
});
