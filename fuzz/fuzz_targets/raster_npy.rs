//! Any bytes as a user's `.npy` raster (float32 and uint8, on an 8 x 6 grid): a clear error
//! or the right number of values (finite for float32), never a panic or a huge allocation.
//!
//! The two readers share everything up to the dtype check (preamble, header parse, shape
//! and order), so the uint8 reader runs only when the float32 one got that far: on any
//! other input it would return the same error from the same code. The bytes are read from
//! memory (`read_npy_*_from`), the path only names them in errors.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;
use wtm_belief::Grid;

fuzz_target!(|data: &[u8]| {
    let path = Path::new("fuzz.npy");
    let grid = Grid::new(8, 6, 1.0).expect("grid");
    let past_header = match wtm_scenario::read_npy_f32_from(&mut &data[..], path, &grid) {
        Ok(v) => {
            assert_eq!(v.len(), 48);
            assert!(v.iter().all(|x| x.is_finite()));
            true
        }
        Err(e) => e.to_string().contains("dtype is"),
    };
    if past_header && let Ok(v) = wtm_scenario::read_npy_u8_from(&mut &data[..], path, &grid) {
        assert_eq!(v.len(), 48);
    }
});
