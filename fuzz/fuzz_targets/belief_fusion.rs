//! Any copter readings (index, value, noise variance; out-of-map indices, NaN, infinities,
//! subnormals and negative noise included) fused into a belief of prior cells (`corr_sd =
//! sqrt(var)`), independent cells (`corr_sd = 0`) and cells in between: either refused with
//! the belief untouched (bit for bit, `corr_sd` included), or accepted with every cell valid
//! (`BeliefCell::is_valid`: finite, `var > 0`, `0 <= corr_sd <= sqrt(var)`), its mean not
//! negative, and neither its variance nor its correlated share larger than before.
#![no_main]

use libfuzzer_sys::fuzz_target;
use wtm_belief::{BeliefCell, CellReading, fuse_readings};

const CELLS: usize = 64;

fn bits(c: &BeliefCell) -> [u32; 3] {
    [c.mean.to_bits(), c.var.to_bits(), c.corr_sd.to_bits()]
}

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
        .map(|i| {
            let (mean, var) = (0.5 + i as f32 * 0.05, 0.2 + (i % 3) as f32 * 0.3);
            match i % 3 {
                0 => BeliefCell::prior(mean, var),
                1 => BeliefCell::independent(mean, var),
                _ => BeliefCell { corr_sd: 0.5 * var.sqrt(), ..BeliefCell::prior(mean, var) },
            }
        })
        .collect();
    let mut cells = before.clone();
    match fuse_readings(&mut cells, &readings) {
        Err(_) => {
            let same = cells.iter().zip(&before).all(|(a, b)| bits(a) == bits(b));
            assert!(same, "a refused measurement changed the belief");
        }
        Ok(_) => {
            for (a, b) in cells.iter().zip(&before) {
                assert!(a.is_valid(), "fusion made an invalid cell: {a:?} from {b:?}");
                assert!(a.mean >= 0.0, "fusion made a negative mean: {a:?} from {b:?}");
                assert!(a.var <= b.var, "fusion grew a variance: {a:?} from {b:?}");
                assert!(a.corr_sd <= b.corr_sd, "fusion grew a correlated share: {a:?} from {b:?}");
            }
        }
    }
});
