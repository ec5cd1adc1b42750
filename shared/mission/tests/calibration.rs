//! The calibration check on the small scenario: the declared model's p-quantile is covered
//! with frequency p, the independent-cells model's is not, the paper's measure always is,
//! and a truth more correlated than the model says is caught.

use std::path::{Path, PathBuf};

use wtm_mission::calibration::{
    Calibration, CalibrationError, CalibrationOptions, CalibrationPlan, calibrate,
};
use wtm_mission::{MissionSetup, Overrides, apply_overrides};
use wtm_planner::iteration::Mission;

fn config(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config").join(name)
}

fn plan_of(setup: &MissionSetup) -> CalibrationPlan {
    let mut mission = Mission::new(*setup.grid(), setup.capacities).expect("mission");
    let out = mission.run(&setup.inputs(), &setup.settings).expect("plans");
    CalibrationPlan {
        initial_path: out.initial_path.to_vec(),
        observations: out.plan.observations().to_vec(),
        final_path: out.final_path.to_vec(),
    }
}

fn check(setup: &MissionSetup, runs: usize) -> Calibration {
    let plan = plan_of(setup);
    assert!(!plan.observations.is_empty(), "the plan must fly");
    calibrate(setup, &plan, CalibrationOptions { runs, threads: 2, noise_seed: 5 }, &|_| ())
        .expect("calibrates")
}

#[test]
fn declared_model_is_calibrated_and_the_others_are_not() {
    let setup =
        MissionSetup::load(&config("small.toml"), &Overrides { images: Some(2), ..Overrides::default() })
            .expect("small scenario");
    let runs = 400;
    let c = check(&setup, runs);
    eprintln!("{c:#?}");
    let band = 4.0 * c.binomial_sd;
    for (name, p) in [("initial", &c.initial), ("final", &c.final_)] {
        assert!((p.coverage - c.p).abs() <= band, "{name}: coverage {} vs p {} +- {band}", p.coverage, c.p);
        assert!(
            p.coverage_independent < c.p - 0.1,
            "{name}: independent cells covered {}",
            p.coverage_independent
        );
        assert!(p.coverage_paper > 0.99, "{name}: the paper's measure covered {}", p.coverage_paper);
        // The model's sd is the residual's, within the estimate's noise (~4 % at 400 draws).
        assert!(
            (p.residual_sd / p.model_sd - 1.0).abs() < 0.15,
            "{name}: {} vs {}",
            p.residual_sd,
            p.model_sd
        );
        assert!(p.independent_sd < 0.6 * p.model_sd, "{name}: independent sd {}", p.independent_sd);
    }
    // The images shrank the final path's uncertainty.
    assert!(c.final_.model_sd < c.initial.model_sd);
    assert!(c.clamped_fraction < 0.01, "{}", c.clamped_fraction);
    // Same inputs, same figures, whatever the threads do.
    let again =
        calibrate(&setup, &plan_of(&setup), CalibrationOptions { runs, threads: 1, noise_seed: 5 }, &|_| ())
            .expect("calibrates");
    assert_eq!(again, c);
}

/// A truth correlated over twice the model's length has a larger variance along a path than
/// the model's V: the check sees the coverage fall below p.
#[test]
fn a_misspecified_correlation_is_caught() {
    let base =
        MissionSetup::load(&config("small.toml"), &Overrides { images: Some(1), ..Overrides::default() })
            .expect("small scenario");
    let mut scenario = apply_overrides(base.scenario.clone(), &Overrides::default()).expect("valid");
    scenario.site.truth_correlation_m = Some(4.0 * scenario.model.correlation_m);
    let site = wtm_scenario::Site::build(&scenario, Path::new(".")).expect("site");
    let setup = MissionSetup::from_parts(scenario, base.scenario_path.clone(), site, None).expect("setup");
    let c = check(&setup, 300);
    assert!(c.initial.coverage < c.p - 6.0 * c.binomial_sd, "initial coverage {}", c.initial.coverage);
    assert!(c.initial.residual_sd > 1.3 * c.initial.model_sd);
}

#[test]
fn bad_requests_are_refused() {
    let setup = MissionSetup::load(&config("small.toml"), &Overrides::default()).expect("small scenario");
    let plan = plan_of(&setup);
    let none = calibrate(&setup, &plan, CalibrationOptions { runs: 0, threads: 1, noise_seed: 1 }, &|_| ());
    assert!(matches!(none, Err(CalibrationError::NoRuns)));
    let mut broken = plan.clone();
    broken.final_path.swap(1, 5);
    let err = calibrate(&setup, &broken, CalibrationOptions { runs: 1, threads: 1, noise_seed: 1 }, &|_| ())
        .expect_err("a broken path");
    assert!(err.to_string().contains("final rover path is not 8-connected"), "{err}");
}
