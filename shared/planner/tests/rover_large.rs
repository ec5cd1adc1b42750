//! (7) The rover planner on an 800 x 800 map with a realistic belief, and the no-allocation
//! promise of `plan` (both objectives; the quantile one is the hull search), checked after
//! one warm-up call with wtm_runtime's counting global allocator (thread probe). Debug and
//! release.

wtm_runtime::install_counting_allocator!();

mod rover_support;

use rover_support::{model, move_allowed, realistic_map};
use wtm_planner::rover::{RoverObjective, RoverPlanner};
use wtm_runtime::alloc::{AllocationProbe, counting_installed};

#[test]
fn full_map_solve_is_a_legal_path_and_allocates_nothing() {
    let (grid, cells, passable) = realistic_map(2024, 800);
    let m = model(0.95);
    let start = grid.index_at(20.0, 20.0).expect("in map");
    let goal = grid.index_at(140.0, 140.0).expect("in map");
    let mut planner = RoverPlanner::new(grid, 4 * 800);
    let mut surrogate_j = f64::NAN;
    assert!(counting_installed(), "the counting allocator is not the global allocator");
    for objective in [RoverObjective::Surrogate, RoverObjective::Quantile] {
        // Warm-up: the same call once, uncounted.
        planner.plan(&m, &cells, &passable, start, goal, objective).expect("reachable");
        let probe = AllocationProbe::thread();
        let sol = planner.plan(&m, &cells, &passable, start, goal, objective).expect("reachable");
        let n = probe.allocations();
        assert_eq!(n, 0, "{objective:?}: plan allocated {n} times");
        assert_eq!(sol.path.first(), Some(&start));
        assert_eq!(sol.path.last(), Some(&goal));
        for w in sol.path.windows(2) {
            let (a, b) = (grid.coords(w[0]), grid.coords(w[1]));
            let step = (b.0 as i32 - a.0 as i32, b.1 as i32 - a.1 as i32);
            assert!(move_allowed(&grid, &passable, a.0, a.1, step).is_some(), "illegal step {a:?} -> {b:?}");
        }
        // At least the Chebyshev distance, at most a generous detour.
        assert!(sol.path.len() > 600 && sol.path.len() < 2000, "{} cells", sol.path.len());
        assert!(sol.proven_optimal);
        match objective {
            RoverObjective::Surrogate => surrogate_j = sol.cost.j,
            RoverObjective::Quantile => {
                let s = sol.surrogate_cost.expect("reported");
                assert_eq!(s.j, surrogate_j);
                assert!(sol.cost.j <= s.j);
                eprintln!(
                    "800x800: J surrogate {:.6}, J quantile {:.6} ({:.3} % lower), {} probes",
                    s.j,
                    sol.cost.j,
                    100.0 * (s.j - sol.cost.j) / s.j,
                    sol.probes
                );
            }
        }
    }
}
