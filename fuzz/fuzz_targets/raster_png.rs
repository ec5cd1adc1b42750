//! Any bytes as a user's terrain-class PNG (8 x 6 grid, the classes of config/small.toml):
//! a clear error or one known class per cell, never a panic.
//!
//! The input is written to a file under the temporary directory (`TMPDIR`, a tmpfs in
//! `tools/fuzz.sh`), since the readers take a path.
#![no_main]

use std::sync::OnceLock;

use libfuzzer_sys::fuzz_target;
use wtm_belief::Grid;
use wtm_scenario::{Scenario, TerrainClass};

fn classes() -> &'static [TerrainClass] {
    static CLASSES: OnceLock<Vec<TerrainClass>> = OnceLock::new();
    CLASSES.get_or_init(|| {
        let s = Scenario::from_toml_str(include_str!("../../config/small.toml"), "small.toml")
            .expect("small.toml");
        s.terrain.classes
    })
}

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("wtm-fuzz-raster-{}.png", std::process::id()));
    if std::fs::write(&path, data).is_err() {
        return;
    }
    let grid = Grid::new(8, 6, 1.0).expect("grid");
    if let Ok(v) = wtm_scenario::read_class_png(&path, &grid, classes()) {
        assert_eq!(v.len(), 48);
        assert!(v.iter().all(|&c| (c as usize) < classes().len()), "class index out of range: {v:?}");
    }
});
