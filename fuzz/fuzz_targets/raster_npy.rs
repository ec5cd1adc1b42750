//! Any bytes as a user's `.npy` raster (float32 and uint8, on an 8 x 6 grid): a clear error
//! or the right number of values (finite for float32), never a panic or a huge allocation.
//!
//! The two readers share everything up to the dtype check (header checks, header parse,
//! shape and order), so the uint8 reader runs only when the float32 one got that far: on
//! any other input it would return the same error from the same code, and the header
//! parse is most of an input's time.
//!
//! The input is written to a file under the temporary directory (`TMPDIR`, a tmpfs in
//! `tools/fuzz.sh`), since the readers take a path.
#![no_main]

use libfuzzer_sys::fuzz_target;
use wtm_belief::Grid;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("wtm-fuzz-raster-{}.npy", std::process::id()));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    let grid = Grid::new(8, 6, 1.0).expect("grid");
    let past_header = match wtm_scenario::read_npy_f32(&path, &grid) {
        Ok(v) => {
            assert_eq!(v.len(), 48);
            assert!(v.iter().all(|x| x.is_finite()));
            true
        }
        Err(e) => e.to_string().contains("dtype is"),
    };
    if past_header && let Ok(v) = wtm_scenario::read_npy_u8(&path, &grid) {
        assert_eq!(v.len(), 48);
    }
});
