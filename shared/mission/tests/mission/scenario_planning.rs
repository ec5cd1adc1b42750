//! The planners' inputs of the shipped scenarios: cost model, flight constraints, lattice.

use std::path::{Path, PathBuf};

use wtm_mission::{MissionError, ScenarioPlanning};
use wtm_scenario::Scenario;

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(name)
}

#[test]
fn shipped_scenarios_give_planner_inputs() {
    for name in ["jezero.toml", "small.toml", "examples/byo_class_png.toml"] {
        let s = Scenario::load(&config(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
        s.cost_model().unwrap_or_else(|e| panic!("{name}: cost model: {e}"));
        s.flight_constraints(s.copter.max_images).unwrap_or_else(|e| panic!("{name}: constraints: {e}"));
    }
}

#[test]
fn jezero_planner_inputs_are_the_papers() {
    let s = Scenario::load(&config("jezero.toml")).expect("loads");
    let fc = s.flight_constraints(3).expect("3 images fit");
    // 90 s at 3 m/s less 3 x 5 s of hover: 225 m of flight.
    assert!((fc.max_flight_length_m(3) - 225.0).abs() < 1e-9);
    assert_eq!(fc.rover_start, [20.0, 20.0]);
    let lattice = s.lattice();
    assert_eq!(lattice.spacing_m, 5.0);
    assert_eq!(lattice.altitudes_m, s.planner.altitudes_m);
    let cm = s.cost_model().expect("model");
    assert!((cm.z_p() - 1.644_853_626_951_472).abs() < 1e-9);
    assert!(s.cost_model_with_correlation(0.0).is_ok());
    assert!(matches!(s.flight_constraints(0), Err(MissionError::Scenario(_))));
    assert!(matches!(s.flight_constraints(17), Err(MissionError::Scenario(_))));
    // A correlation length that reaches past the cost model's table is refused by name.
    let err = s.cost_model_with_correlation(-1.0).expect_err("negative length");
    assert!(matches!(err, MissionError::CostModel(_)), "{err}");
    assert!(err.to_string().starts_with("[model]:"), "{err}");
}
