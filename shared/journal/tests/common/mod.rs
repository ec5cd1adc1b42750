//! Helpers shared by the journal tests: temp directories, a deterministic RNG, synthetic
//! measurements and the reference replay.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use wtm_belief::{BeliefCell, CellReading, fuse_readings};
use wtm_journal::JournalMeasurement;

/// A scratch directory removed on drop; the journal goes in `journal` inside it, which the
/// journal creates itself.
pub struct TempDir {
    root: PathBuf,
}

impl TempDir {
    pub fn new(name: &str) -> Self {
        static COUNTER: AtomicU64 = AtomicU64::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let root =
            std::env::temp_dir().join("wtm-journal-tests").join(format!("{name}-{}-{n}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).expect("create temp dir");
        Self { root }
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    pub fn journal(&self) -> PathBuf {
        self.root.join("journal")
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.root);
    }
}

/// SplitMix64: small, deterministic, good enough for test data.
#[derive(Debug, Clone)]
pub struct Rng(pub u64);

impl Rng {
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// Uniform in `0..n` (n > 0).
    pub fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }

    /// Uniform in `[lo, hi)`.
    pub fn f32_in(&mut self, lo: f32, hi: f32) -> f32 {
        lo + (hi - lo) * ((self.next_u64() >> 40) as f32 / (1u64 << 24) as f32)
    }
}

/// An owned measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct Meas {
    pub seq: u64,
    pub camera_id: u32,
    pub pose: [f32; 4],
    pub readings: Vec<CellReading>,
}

impl Meas {
    pub fn as_journal(&self) -> JournalMeasurement<'_> {
        JournalMeasurement {
            seq: self.seq,
            camera_id: self.camera_id,
            x_m: self.pose[0],
            y_m: self.pose[1],
            z_m: self.pose[2],
            yaw_rad: self.pose[3],
            readings: &self.readings,
        }
    }
}

/// The measurement with sequence number `seq` of the stream `seed`: a function of both only,
/// so a worker process and the checking test agree on it.
pub fn measurement(seed: u64, seq: u64, cells: usize, max_readings: usize) -> Meas {
    let mut rng = Rng(seed ^ seq.wrapping_mul(0x2545_f491_4f6c_dd1d));
    let n = 1 + rng.below(max_readings as u64) as usize;
    let start = rng.below(cells as u64) as u32;
    let readings = (0..n)
        .map(|k| CellReading {
            // Mostly a contiguous footprint, sometimes a random cell (repeats are allowed).
            index: if rng.below(8) == 0 {
                rng.below(cells as u64) as u32
            } else {
                (start + k as u32) % cells as u32
            },
            value: rng.f32_in(0.3, 2.5),
            noise_var: rng.f32_in(0.01, 1.0),
        })
        .collect();
    Meas {
        seq,
        camera_id: (seq % 2) as u32,
        pose: [rng.f32_in(0.0, 160.0), rng.f32_in(0.0, 160.0), rng.f32_in(1.0, 10.0), rng.f32_in(-3.1, 3.1)],
        readings,
    }
}

/// A prior with varied cells.
pub fn prior(cells: usize) -> Vec<BeliefCell> {
    (0..cells).map(|i| BeliefCell::prior(0.5 + (i % 7) as f32 * 0.25, 0.1 + (i % 5) as f32 * 0.2)).collect()
}

/// The reference: the prior with `ms` fused in order.
pub fn replay(prior: &[BeliefCell], ms: &[Meas]) -> Vec<BeliefCell> {
    let mut cells = prior.to_vec();
    for m in ms {
        fuse_readings(&mut cells, &m.readings).expect("valid test measurement");
    }
    cells
}

/// Bitwise equality of two beliefs (f32 `==` would treat -0.0 and 0.0 as equal).
pub fn same_bits(a: &[BeliefCell], b: &[BeliefCell]) -> bool {
    a.len() == b.len()
        && a.iter()
            .zip(b)
            .all(|(x, y)| x.mean.to_bits() == y.mean.to_bits() && x.var.to_bits() == y.var.to_bits())
}

/// The log segments in a journal directory, ascending.
pub fn segments(dir: &Path) -> Vec<PathBuf> {
    files_with(dir, "log-", ".bin")
}

/// The snapshots in a journal directory, ascending.
pub fn snapshots(dir: &Path) -> Vec<PathBuf> {
    files_with(dir, "snapshot-", ".bin")
}

pub fn files_with(dir: &Path, prefix: &str, suffix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .expect("list journal dir")
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with(prefix) && n.ends_with(suffix))
        })
        .collect();
    v.sort();
    v
}

/// Flips one bit of a file.
pub fn flip_bit(path: &Path, byte: u64, bit: u8) {
    let mut bytes = std::fs::read(path).expect("read file to damage");
    bytes[byte as usize] ^= 1 << bit;
    std::fs::write(path, bytes).expect("write damaged file");
}
