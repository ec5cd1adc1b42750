//! Any text as a scenario file: parsing and the checks that follow it must return an error
//! naming the problem, never panic. A scenario that parses (and so passed
//! `Scenario::validate`) must give its grid, cost model and default camera, and what
//! `wheretomap` writes back must parse again into the same scenario.
#![no_main]

use libfuzzer_sys::fuzz_target;
use wtm_mission::ScenarioPlanning;
use wtm_scenario::Scenario;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else { return };
    let Ok(scenario) = Scenario::from_toml_str(text, "fuzz.toml") else { return };
    assert!(scenario.validate().is_ok(), "a parsed scenario does not validate");
    if let Err(e) = scenario.grid() {
        panic!("a valid scenario has no grid: {e}");
    }
    if let Err(e) = scenario.cost_model() {
        panic!("a valid scenario has no cost model: {e}");
    }
    if let Err(e) = scenario.default_camera() {
        panic!("a valid scenario has no default camera: {e}");
    }
    let out = match scenario.to_toml_string() {
        Ok(out) => out,
        Err(e) => panic!("a valid scenario cannot be written: {e}"),
    };
    match Scenario::from_toml_str(&out, "round-trip.toml") {
        Ok(again) => assert!(again == scenario, "the written scenario reads back different:\n{out}"),
        Err(e) => panic!("the written scenario does not parse: {e}\n{out}"),
    }
});
