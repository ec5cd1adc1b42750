//! The fixed capacities that only the mission setup can check (they live in the planners'
//! constants and in wtm-ipc's message layouts, which the scenario crate does not see) are
//! checked when a scenario loads, with an error naming the capacity (docs/capacities.md).

use std::path::Path;

use wtm_mission::{MissionError, MissionSetup, Overrides, worst_case_footprint_cells};

fn small_toml() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/small.toml");
    std::fs::read_to_string(path).expect("config/small.toml")
}

/// Loads small.toml with `from` replaced by `to` (each must occur).
fn load_with(edits: &[(&str, &str)]) -> Result<MissionSetup, MissionError> {
    load_appended(edits, "")
}

/// The same, with `tail` appended (e.g. a `[capacities]` table).
fn load_appended(edits: &[(&str, &str)], tail: &str) -> Result<MissionSetup, MissionError> {
    let mut text = small_toml();
    for (from, to) in edits {
        assert!(text.contains(from), "small.toml has no `{from}`");
        text = text.replacen(from, to, 1);
    }
    text.push_str(tail);
    MissionSetup::from_toml(&text, "small-edited.toml", Path::new("."), &Overrides::default())
}

fn capacity_error(r: Result<MissionSetup, MissionError>) -> (String, &'static str) {
    match r {
        Err(e @ MissionError::Capacity { capacity_name, .. }) => (e.to_string(), capacity_name),
        Err(e) => panic!("expected a capacity error, got: {e}"),
        Ok(_) => panic!("expected a capacity error, the scenario loaded"),
    }
}

#[test]
fn shipped_scenarios_fit_every_capacity() {
    for file in ["jezero.toml", "small.toml"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(file);
        MissionSetup::load(&path, &Overrides::default()).unwrap_or_else(|e| panic!("{file}: {e}"));
    }
}

#[test]
fn worst_case_footprint_counts_boundary_centres() {
    // A 20 m square on 0.2 m cells: 100 cells across, 101 when both edges hit centres.
    assert_eq!(worst_case_footprint_cells(20.0, 0.2), 101 * 101);
    assert_eq!(worst_case_footprint_cells(0.1, 0.2), 1);
}

#[test]
fn footprint_larger_than_a_measurement_is_refused() {
    // 90 deg camera at 13 m: a 26 m square, up to 131 x 131 = 17161 cells > 16384.
    let (msg, name) = capacity_error(load_with(&[("altitude_max_m = 5.0", "altitude_max_m = 13.0")]));
    assert!(name.contains("MAX_CELLS_PER_MEASUREMENT"), "{msg}");
    assert!(
        msg.contains("copter.altitude_max_m = 13 m") && msg.contains("17161") && msg.contains("16384"),
        "{msg}"
    );
    // 12.7 m: 127 x 2 cells across, 128^2 = 16384 fits exactly.
    load_with(&[("altitude_max_m = 5.0", "altitude_max_m = 12.7")]).expect("a footprint of 16384 cells fits");
}

#[test]
fn image_capacity_above_the_planner_and_message_arrays_is_refused() {
    let (msg, name) = capacity_error(load_appended(&[], "\n[capacities]\nmax_images = 17\n"));
    assert!(name.contains("MAX_IMAGES"), "{msg}");
    assert!(msg.contains("capacities.max_images is 17"), "{msg}");
}

#[test]
fn iteration_cap_above_the_trace_is_refused() {
    let (msg, name) = capacity_error(load_with(&[("iteration_cap = 10", "iteration_cap = 33")]));
    assert_eq!(name, "wtm_planner::iteration::MAX_ITERATIONS", "{msg}");
    assert!(msg.contains("planner.iteration_cap is 33") && msg.contains("= 32"), "{msg}");
}

#[test]
fn rover_path_longer_than_the_path_message_is_refused() {
    // A 1800 m x 4 m strip: the shortest rover path has 8991 cells > 8192.
    let edits = [
        ("width = 200 ", "width = 9000 "),
        ("height = 200 ", "height = 20 "),
        (
            "keep_clear_m = [[4.0, 4.0], [36.0, 36.0], [6.0, 22.0], [30.0, 36.0]]",
            "keep_clear_m = [[1.0, 2.0], [1799.0, 2.0], [6.0, 2.0], [30.0, 2.0]]",
        ),
        ("start_m = [4.0, 4.0]", "start_m = [1.0, 2.0]"),
        ("goal_m = [36.0, 36.0]", "goal_m = [1799.0, 2.0]"),
        ("start_m = [6.0, 22.0, 1.0]", "start_m = [6.0, 2.0, 1.0]"),
        ("goal_m = [30.0, 36.0, 1.0]", "goal_m = [30.0, 2.0, 1.0]"),
    ];
    let (msg, name) = capacity_error(load_with(&edits));
    assert!(name.contains("MAX_PATH_CELLS"), "{msg}");
    assert!(msg.contains("8991") && msg.contains("8192"), "{msg}");
}
