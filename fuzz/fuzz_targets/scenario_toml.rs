//! Any text as a scenario file: parsing and the checks that follow it must return an error
//! naming the problem, never panic (the grid, the cost model, the default camera).
#![no_main]

use libfuzzer_sys::fuzz_target;
use wtm_scenario::Scenario;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    if let Ok(scenario) = Scenario::from_toml_str(text, "fuzz.toml") {
        let _ = scenario.validate();
        let _ = scenario.grid();
        let _ = scenario.cost_model();
        let _ = scenario.default_camera();
        // What `wheretomap` writes back must parse again.
        if let Ok(out) = scenario.to_toml_string() {
            assert!(
                Scenario::from_toml_str(&out, "round-trip.toml").is_ok(),
                "written scenario does not parse:\n{out}"
            );
        }
    }
});
