//! Any copter readings (index, value, noise variance; out-of-map indices, NaN, infinities,
//! subnormals and negative noise included) fused into a belief: either refused with the belief
//! untouched (bit for bit), or accepted with every cell finite, its variance positive and
//! never larger than before.
#![no_main]

use libfuzzer_sys::fuzz_target;
use wtm_belief::{BeliefCell, CellReading, fuse_readings};

const CELLS: usize = 64;

fuzz_target!(|data: &[u8]| {
    let readings: Vec<CellReading> = data
        .chunks_exact(12)
        .map(|c| CellReading {
            index: u32::from_le_bytes([c[0], c[1], c[2], c[3]]) % (2 * CELLS as u32),
            value: f32::from_le_bytes([c[4], c[5], c[6], c[7]]),
            noise_var: f32::from_le_bytes([c[8], c[9], c[10], c[11]]),
        })
        .collect();
    let before: Vec<BeliefCell> = (0..CELLS)
        .map(|i| BeliefCell::prior(0.5 + i as f32 * 0.05, 0.2 + (i % 3) as f32 * 0.3))
        .collect();
    let mut cells = before.clone();
    match fuse_readings(&mut cells, &readings) {
        Err(_) => {
            let same = cells
                .iter()
                .zip(&before)
                .all(|(a, b)| a.mean.to_bits() == b.mean.to_bits() && a.var.to_bits() == b.var.to_bits());
            assert!(same, "a refused measurement changed the belief");
        }
        Ok(_) => {
            for (a, b) in cells.iter().zip(&before) {
                assert!(a.mean.is_finite() && a.var.is_finite() && a.var > 0.0, "{a:?} from {b:?}");
                assert!(a.var <= b.var, "fusion grew a variance: {a:?} from {b:?}");
            }
        }
    }
});
