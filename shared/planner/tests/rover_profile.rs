//! One 800 x 800 plan of each objective, for profiling under callgrind (not a check):
//! `valgrind --tool=callgrind <test binary> --ignored --nocapture`.

mod rover_support;

use rover_support::{model, realistic_map};
use wtm_planner::rover::{RoverObjective, RoverPlanner};

#[test]
#[ignore = "profiling aid"]
fn profile_one_plan() {
    let m = model(0.95);
    let (grid, cells, passable) = realistic_map(2024, 800);
    let start = grid.index_at(20.0, 20.0).expect("in map");
    let goal = grid.index_at(140.0, 140.0).expect("in map");
    let mut planner = RoverPlanner::new(grid, 4 * 800);
    let objective = match std::env::var("WTM_OBJECTIVE").as_deref() {
        Ok("quantile") => RoverObjective::Quantile,
        _ => RoverObjective::Surrogate,
    };
    let sol = planner.plan(&m, &cells, &passable, start, goal, objective).expect("plan");
    println!("probes {} settled {} J {}", sol.probes, sol.settled_cells, sol.cost.j);
}
