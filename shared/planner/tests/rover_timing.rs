//! Timing of the 800 x 800 rover solve. Not a check (no test asserts a time); run it with
//!
//! `cargo test --release -p wtm-planner --test rover_timing -- --ignored --nocapture`

mod rover_support;

use std::time::Instant;

use rover_support::{model, realistic_map};
use wtm_planner::rover::{RoverObjective, RoverPlanner};

#[test]
#[ignore = "timing; run in release with --ignored --nocapture"]
fn time_800x800_solve() {
    let m = model(0.95);
    let reps = 10;
    for seed in [2024u64, 7, 99] {
        let (grid, cells, passable) = realistic_map(seed, 800);
        let start = grid.index_at(20.0, 20.0).expect("in map");
        let goal = grid.index_at(140.0, 140.0).expect("in map");
        let mut planner = RoverPlanner::new(grid, 4 * 800);
        for objective in [RoverObjective::Surrogate, RoverObjective::Quantile] {
            // Warm-up (page faults of the fresh buffers).
            planner.plan(&m, &cells, &passable, start, goal, objective).expect("plan");
            let t = Instant::now();
            let mut probes = 0;
            let mut settled = 0;
            let mut j = (0.0, 0.0);
            for _ in 0..reps {
                let sol = planner.plan(&m, &cells, &passable, start, goal, objective).expect("plan");
                probes = sol.probes;
                settled = sol.settled_cells;
                j = (sol.cost.j, sol.surrogate_cost.map_or(sol.cost.j, |c| c.j));
            }
            let ms = t.elapsed().as_secs_f64() * 1e3 / reps as f64;
            println!(
                "seed {seed} {objective:?}: {ms:.2} ms per plan, {probes} probes ({:.2} ms per probe), \
                 {:.0} cells settled per probe, J {:.6} (surrogate {:.6})",
                ms / probes as f64,
                settled as f64 / probes as f64,
                j.0,
                j.1
            );
        }
    }
}
