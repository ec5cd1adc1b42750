//! The copter solvers against exhaustive enumeration, against each other, and the
//! constraints of every plan they return.

#[path = "copter_common.rs"]
mod common;

use common::*;
use wtm_planner::copter::{CopterPlan, CopterPlanner, CopterSolverKind, PlanStatus, predict_belief};

const SOLVERS: [CopterSolverKind; 4] =
    [CopterSolverKind::Exact, CopterSolverKind::Greedy, CopterSolverKind::Sampling, CopterSolverKind::Random];

/// Every constraint of docs/model.md on a returned plan, checked from its output alone.
fn check_plan(o: &Owned, plan: &CopterPlan) {
    let obs = plan.observations();
    assert!(obs.len() <= o.fc.max_images);
    if obs.is_empty() {
        assert_ne!(plan.status, PlanStatus::Planned);
        assert!(plan.flight_path().is_empty());
        assert_eq!((plan.value, plan.flight_length_m), (0.0, 0.0));
        return;
    }
    assert_eq!(plan.status, PlanStatus::Planned);
    let fp = plan.flight_path();
    assert_eq!(fp.len(), obs.len() + 2);
    assert_eq!(fp[0], o.fc.start);
    assert_eq!(fp[fp.len() - 1], o.fc.goal);
    for (k, ob) in obs.iter().enumerate() {
        assert_eq!(fp[k + 1], [ob.x, ob.y, ob.z]);
        assert!(ob.z >= o.fc.altitude_min_m && ob.z <= o.fc.altitude_max_m);
    }
    let len: f64 = fp.windows(2).map(|w| dist(w[0], w[1])).sum();
    assert!((len - plan.flight_length_m).abs() < 1e-9, "{len} vs {}", plan.flight_length_m);
    assert!(len <= o.fc.max_flight_length_m(obs.len()) + 1e-9);
    for w in fp.windows(2) {
        let d = sampled_leg_distance(w[0], w[1], o.fc.rover_start);
        assert!(d > o.fc.safety_distance_m - 1e-6, "leg {w:?} passes {d} m from the rover start");
    }
    // The flight is the shortest safe order of its images.
    let pts: Vec<[f64; 3]> = fp[1..fp.len() - 1].to_vec();
    let best = brute_tour(o.fc.start, o.fc.goal, &pts, Some((o.fc.rover_start, o.fc.safety_distance_m)))
        .expect("a safe order exists");
    assert!((best - len).abs() < 1e-9);
    // The value is the drop of J evaluated on the predicted belief.
    let mut predicted = o.belief.clone();
    predict_belief(&o.belief, o.texture.as_deref(), &o.grid, &o.camera, obs, &mut predicted).expect("valid");
    let before = o.cost.evaluate_path(&o.grid, &o.belief, &o.path).expect("path");
    let after = o.cost.evaluate_path(&o.grid, &predicted, &o.path).expect("path");
    assert!((plan.prior_cost.j - before.j).abs() <= 1e-12 * before.j);
    let drop = before.j - after.j;
    assert!((plan.value - drop).abs() <= 1e-9 * before.j, "value {} vs J drop {drop}", plan.value);
    assert!((plan.predicted_cost.j - after.j).abs() <= 1e-9 * before.j);
    assert!((plan.predicted_cost.var - after.var).abs() <= 1e-9 * before.var);
}

/// The exact solver's optimum equals the best of all sets of at most n lattice points,
/// enumerated with an independent value, tour and safety computation.
#[test]
fn exact_equals_exhaustive_enumeration() {
    let mut planner = CopterPlanner::new(small_problem(0, 3).grid, caps()).expect("planner");
    let (mut binding, mut multi) = (0, 0);
    for seed in 0..12u64 {
        for n in 1..=3 {
            let o = small_problem(seed, n);
            let plan = *planner.plan(&o.problem(), CopterSolverKind::Exact, 0).expect("plan");
            check_plan(&o, &plan);
            assert!(plan.proven_optimal, "seed {seed} n {n}: {plan:?}");
            multi += usize::from(plan.observations().len() >= 2);
            eprintln!(
                "seed {seed} n {n}: {} candidates, {} images, R {:.3e}, {} nodes",
                plan.candidates,
                plan.observations().len(),
                plan.variance_reduction,
                plan.nodes_explored
            );
            let want = exhaustive_best(&o, n);
            let got = plan.variance_reduction;
            assert!(
                (got - want).abs() <= 1e-9 * want.max(1e-30),
                "seed {seed} n {n}: exact {got}, exhaustive {want}"
            );
            // Count problems where the constraints cut the unconstrained optimum, so the
            // check is not vacuous.
            let mut free = o;
            free.fc.flight_budget_s = 1e6;
            free.fc.safety_distance_m = 0.0;
            if exhaustive_best(&free, n) > want * (1.0 + 1e-9) {
                binding += 1;
            }
        }
    }
    assert!(binding >= 6, "only {binding} problems had binding constraints");
    assert!(multi >= 10, "only {multi} plans with several images");
}

/// exact >= greedy >= 0 and exact >= sampling, on the same problems; every plan is valid.
#[test]
fn exact_dominates_greedy_and_sampling() {
    let mut planner = CopterPlanner::new(small_problem(0, 3).grid, caps()).expect("planner");
    for seed in 20..30u64 {
        for n in [1, 2, 3, 5] {
            let o = small_problem(seed, n);
            let mut values = [0.0; 4];
            for (s, solver) in SOLVERS.iter().enumerate() {
                let plan = *planner.plan(&o.problem(), *solver, seed).expect("plan");
                assert_eq!(plan.solver, *solver);
                check_plan(&o, &plan);
                values[s] = plan.variance_reduction;
            }
            let [exact, greedy, sampling, _random] = values;
            let tol = 1e-9 * exact.max(1e-30);
            assert!(exact + tol >= greedy, "seed {seed} n {n}: exact {exact} < greedy {greedy}");
            assert!(greedy >= 0.0);
            assert!(exact + tol >= sampling, "seed {seed} n {n}: exact {exact} < sampling {sampling}");
        }
    }
}

/// More images never lower the exact optimum.
#[test]
fn exact_value_grows_with_images() {
    let mut planner = CopterPlanner::new(small_problem(0, 3).grid, caps()).expect("planner");
    for seed in 40..44u64 {
        let mut last = 0.0;
        for n in 0..=4 {
            let mut o = small_problem(seed, n);
            o.fc.hover_s_per_image = 0.0;
            let plan = *planner.plan(&o.problem(), CopterSolverKind::Exact, 0).expect("plan");
            assert!(plan.variance_reduction + 1e-12 >= last);
            last = plan.variance_reduction;
        }
    }
}

/// Same inputs and seed: the same plan, for every solver; the planner's buffers carry no
/// state from one call to the next.
#[test]
fn plans_are_deterministic() {
    let o = small_problem(7, 3);
    let other = small_problem(8, 2);
    let mut a = CopterPlanner::new(o.grid, caps()).expect("planner");
    let mut b = CopterPlanner::new(o.grid, caps()).expect("planner");
    for solver in SOLVERS {
        let first = *a.plan(&o.problem(), solver, 99).expect("plan");
        a.plan(&other.problem(), solver, 5).expect("plan");
        let again = *a.plan(&o.problem(), solver, 99).expect("plan");
        let fresh = *b.plan(&o.problem(), solver, 99).expect("plan");
        assert_eq!(first, again, "{solver:?}");
        assert_eq!(first, fresh, "{solver:?}");
    }
}

/// Safety: wherever the rover start is put, no leg of any plan comes within Delta of it.
#[test]
fn no_leg_enters_the_safety_disk() {
    let mut planner = CopterPlanner::new(small_problem(0, 3).grid, caps()).expect("planner");
    for seed in 50..56u64 {
        let mut o = small_problem(seed, 3);
        o.fc.flight_budget_s *= 3.0;
        o.fc.safety_distance_m = 6.0;
        // Put the rover between the copter's take-off and landing.
        o.fc.rover_start = [(o.fc.start[0] + o.fc.goal[0]) / 2.0, (o.fc.start[1] + o.fc.goal[1]) / 2.0];
        for solver in SOLVERS {
            let plan = *planner.plan(&o.problem(), solver, seed).expect("plan");
            check_plan(&o, &plan);
        }
    }
}
