//! Every refusal of the copter planner, and the plans without images.

use crate::common::*;
use wtm_planner::copter::{CopterCapacities, CopterError, CopterPlanner, CopterSolverKind, PlanStatus};

fn refused(o: &Owned) -> CopterError {
    let mut planner = CopterPlanner::new(o.grid, caps()).expect("planner");
    match planner.plan(&o.problem(), CopterSolverKind::Exact, 0) {
        Err(e) => {
            assert!(!e.to_string().is_empty());
            e
        }
        Ok(p) => panic!("accepted: {p:?}"),
    }
}

#[test]
fn invalid_problems_are_refused() {
    let base = || small_problem(3, 2);
    let mut o = base();
    o.camera.fov_deg = 0.0;
    assert!(matches!(refused(&o), CopterError::Camera(_)));
    let mut o = base();
    o.fc.altitude_min_m = 5.0;
    o.fc.altitude_max_m = 4.0;
    assert!(matches!(refused(&o), CopterError::AltitudeRange { .. }));
    let mut o = base();
    o.fc.altitude_min_m = f64::NAN;
    assert!(matches!(refused(&o), CopterError::AltitudeRange { .. }));
    let mut o = base();
    o.lattice.altitudes_m = vec![2.0, 9.0];
    assert!(matches!(refused(&o), CopterError::LatticeAltitude { altitude: 9.0, .. }));
    let mut o = base();
    o.lattice.altitudes_m.clear();
    assert!(matches!(refused(&o), CopterError::NoLatticeAltitudes));
    for s in [0.0, -1.0, f64::NAN, 0.1] {
        let mut o = base();
        o.lattice.spacing_m = s;
        assert!(matches!(refused(&o), CopterError::LatticeSpacing { .. }), "spacing {s}");
    }
    let mut o = base();
    o.fc.flight_budget_s = 2.0;
    let e = refused(&o);
    assert!(matches!(e, CopterError::BudgetTooShort { .. }));
    assert!(e.to_string().contains("budget"));
    let mut o = base();
    o.fc.speed_mps = 0.0;
    assert!(matches!(refused(&o), CopterError::BadConstraint { name: "speed_mps", .. }));
    let mut o = base();
    o.fc.safety_distance_m = -1.0;
    assert!(matches!(refused(&o), CopterError::BadConstraint { name: "safety_distance_m", .. }));
    let mut o = base();
    o.path.clear();
    assert!(matches!(refused(&o), CopterError::EmptyRoverPath));
    let mut o = base();
    o.path.push(5);
    assert!(matches!(refused(&o), CopterError::RoverPathNotConnected { .. }));
    let mut o = base();
    o.path.push(1_000_000);
    assert!(matches!(refused(&o), CopterError::RoverPathCell { .. }));
    let mut o = base();
    o.fc.max_images = 9;
    assert!(matches!(refused(&o), CopterError::TooManyImages { requested: 9, capacity: 8 }));
    for (what, start) in [("copter start", true), ("copter goal", false)] {
        let mut o = base();
        if start {
            o.fc.start[0] = -3.0;
        } else {
            o.fc.goal[1] = 500.0;
        }
        assert!(matches!(refused(&o), CopterError::OutOfMap { what: w, .. } if w == what));
    }
    let mut o = base();
    o.fc.rover_start = [f64::NAN, 1.0];
    assert!(matches!(refused(&o), CopterError::OutOfMap { what: "rover start", .. }));
    let mut o = base();
    o.belief.pop();
    assert!(matches!(refused(&o), CopterError::SizeMismatch { what: "belief", .. }));
    let mut o = base();
    o.belief[o.path[3] as usize].var = 0.0;
    assert!(matches!(refused(&o), CopterError::BadBeliefCell { .. }));
    let mut o = base();
    let mut t = texture(&o.grid);
    t[o.path[2] as usize] = -1.0;
    o.texture = Some(t);
    assert!(matches!(refused(&o), CopterError::BadTexture { .. }));
    let o = base();
    let mut other =
        CopterPlanner::new(wtm_belief::Grid::new(41, 40, 0.5).expect("grid"), caps()).expect("planner");
    assert!(matches!(
        other.plan(&o.problem(), CopterSolverKind::Greedy, 0),
        Err(CopterError::GridMismatch { .. })
    ));
}

#[test]
fn capacities_are_enforced() {
    let o = small_problem(3, 2);
    assert!(matches!(
        CopterPlanner::new(o.grid, CopterCapacities { max_images: 17, ..caps() }),
        Err(CopterError::ImageCapacity(17))
    ));
    let small = |c: CopterCapacities| {
        let mut p = CopterPlanner::new(o.grid, c).expect("planner");
        p.plan(&o.problem(), CopterSolverKind::Exact, 0).map(|_| ())
    };
    assert!(matches!(
        small(CopterCapacities { max_candidates: 3, ..caps() }),
        Err(CopterError::TooManyCandidates { capacity: 3, .. })
    ));
    assert!(matches!(
        small(CopterCapacities { max_coverage_entries: 10, ..caps() }),
        Err(CopterError::TooManyCoverageEntries { capacity: 10, .. })
    ));
    assert!(matches!(
        small(CopterCapacities { max_path_cells: 5, ..caps() }),
        Err(CopterError::RoverPathTooLong { capacity: 5, .. })
    ));
    // The reported need is enough.
    let Err(CopterError::TooManyCandidates { needed, .. }) =
        small(CopterCapacities { max_candidates: 3, ..caps() })
    else {
        panic!("expected TooManyCandidates")
    };
    assert!(small(CopterCapacities { max_candidates: needed, ..caps() }).is_ok());
}

#[test]
fn nothing_feasible_gives_an_empty_plan() {
    let mut planner = CopterPlanner::new(small_problem(3, 2).grid, caps()).expect("planner");
    for solver in [
        CopterSolverKind::Exact,
        CopterSolverKind::Greedy,
        CopterSolverKind::Sampling,
        CopterSolverKind::Random,
    ] {
        // The safety disk covers the whole map: no candidate.
        let mut o = small_problem(3, 2);
        o.fc.safety_distance_m = 100.0;
        let plan = *planner.plan(&o.problem(), solver, 0).expect("valid problem");
        let want = if solver == CopterSolverKind::Random {
            PlanStatus::NoFeasiblePlan
        } else {
            PlanStatus::NoCandidates
        };
        assert_eq!(plan.status, want, "{solver:?}");
        assert!(plan.observations().is_empty() && plan.flight_path().is_empty());
        assert_eq!((plan.value, plan.flight_length_m), (0.0, 0.0));
        assert_eq!(plan.predicted_cost, plan.prior_cost);
        // No image requested.
        let o = small_problem(3, 0);
        let plan = *planner.plan(&o.problem(), solver, 0).expect("valid problem");
        assert_eq!(plan.status, PlanStatus::NoImagesRequested);
        assert!(plan.observations().is_empty());
    }
}
