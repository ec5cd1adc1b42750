//! No allocation after construction and one warm-up call: `CopterPlanner::plan` for every
//! solver and `predict_belief`, counted by wtm_runtime's counting global allocator with a
//! thread probe (other test threads do not disturb the count). Debug and release.

wtm_runtime::install_counting_allocator!();

#[path = "copter_common/mod.rs"]
mod common;

use common::*;
use wtm_planner::copter::{CopterPlanner, CopterSolverKind, predict_belief};
use wtm_runtime::alloc::{AllocationProbe, counting_installed};

#[test]
fn planning_allocates_nothing_after_construction() {
    assert!(counting_installed(), "the counting allocator is not the global allocator");
    let problems: Vec<Owned> = (0..4).map(|s| small_problem(s, 1 + s as usize * 2)).collect();
    let mut planner = CopterPlanner::new(problems[0].grid, caps()).expect("planner");
    let mut out = problems[0].belief.clone();
    for o in &problems {
        let p = o.problem();
        for solver in [
            CopterSolverKind::Exact,
            CopterSolverKind::Greedy,
            CopterSolverKind::Sampling,
            CopterSolverKind::Random,
        ] {
            // Warm-up: the same call once, uncounted.
            let obs = planner.plan(&p, solver, 7).expect("warm-up").observations().to_vec();
            predict_belief(&o.belief, o.texture.as_deref(), &o.grid, &o.camera, &obs, &mut out)
                .expect("warm-up");
            let probe = AllocationProbe::thread();
            let plan = planner.plan(&p, solver, 7).expect("plan");
            let solve_allocations = probe.allocations();
            let obs = plan.observations();
            let probe = AllocationProbe::thread();
            predict_belief(&o.belief, o.texture.as_deref(), &o.grid, &o.camera, obs, &mut out)
                .expect("predict");
            let predict_allocations = probe.allocations();
            assert_eq!(solve_allocations, 0, "{solver:?} solve allocated {solve_allocations} times");
            assert_eq!(
                predict_allocations, 0,
                "{solver:?} predictive update allocated {predict_allocations} times"
            );
        }
    }
}
