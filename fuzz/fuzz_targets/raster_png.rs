//! Any bytes as a user's terrain-class PNG (8 x 6 grid, the classes of config/small.toml):
//! a clear error or one known class per cell, never a panic.
//! The bytes are read from memory (`read_class_png_from`), the path only names them in
//! errors.
#![no_main]

use std::io::Cursor;
use std::path::Path;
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
    let grid = Grid::new(8, 6, 1.0).expect("grid");
    if let Ok(v) =
        wtm_scenario::read_class_png_from(Cursor::new(data), Path::new("fuzz.png"), &grid, classes())
    {
        assert_eq!(v.len(), 48);
        assert!(v.iter().all(|&c| (c as usize) < classes().len()), "class index out of range: {v:?}");
    }
});
