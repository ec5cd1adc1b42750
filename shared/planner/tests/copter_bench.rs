//! Timings of the copter solvers on a realistic problem (the default scenario's geometry).
//! Ignored by default: run with
//! `cargo test -p wtm-planner --release --test copter_bench -- --ignored --nocapture`.
//! Nothing here asserts a time.

#[path = "copter_common.rs"]
mod common;

use common::*;
use std::time::Instant;
use wtm_belief::Grid;
use wtm_planner::copter::{
    CandidateLattice, CopterCapacities, CopterPlanner, CopterSolverKind, FlightConstraints, SolverOptions,
};

/// 800 x 800 at 0.2 m; rover (20,20) -> (140,140) m with a detour; copter (30,70,2) ->
/// (120,140,2); 90 s at 3 m/s, 5 s hover per image; Delta 10 m; 80 deg camera, 2..10 m.
pub fn realistic(n: usize, spacing_m: f64) -> Owned {
    let grid = Grid::new(800, 800, 0.2).expect("grid");
    let path = wiggly(&grid, (100, 100), (300, 420), (700, 700));
    Owned {
        grid,
        belief: belief(&grid, 3),
        texture: Some(texture(&grid)),
        path,
        cost: cost_model(),
        camera: camera(80.0, 4000),
        fc: FlightConstraints {
            max_images: n,
            flight_budget_s: 90.0,
            speed_mps: 3.0,
            hover_s_per_image: 5.0,
            altitude_min_m: 2.0,
            altitude_max_m: 10.0,
            safety_distance_m: 10.0,
            start: [30.0, 70.0, 2.0],
            goal: [120.0, 140.0, 2.0],
            rover_start: [20.1, 20.1],
        },
        lattice: CandidateLattice { spacing_m, altitudes_m: vec![2.0, 4.0, 6.0, 8.0, 10.0] },
        options: SolverOptions { sampling_iterations: 2000, ..SolverOptions::default() },
    }
}

#[test]
#[ignore = "timing run, prints figures"]
fn realistic_timings() {
    let caps = CopterCapacities {
        max_candidates: 16_384,
        max_coverage_entries: 4_000_000,
        max_images: 8,
        max_path_cells: 8192,
    };
    for spacing in [4.0, 2.0] {
        let o = realistic(1, spacing);
        let mut planner = CopterPlanner::new(o.grid, caps).expect("planner");
        let p0 = o.cost.evaluate_path(&o.grid, &o.belief, &o.path).expect("path");
        let length_m: f64 = o
            .path
            .windows(2)
            .map(|w| {
                let (a, b) = (o.grid.centre_of(w[0]), o.grid.centre_of(w[1]));
                ((a.0 - b.0).powi(2) + (a.1 - b.1).powi(2)).sqrt()
            })
            .sum();
        println!(
            "lattice {spacing} m: rover path {} cells ({length_m:.1} m), M {:.4}, V {:.4e}, J {:.4}",
            o.path.len(),
            p0.mean,
            p0.var,
            p0.j
        );
        for n in 1..=8 {
            let mut exact_value = f64::NAN;
            let o = realistic(n, spacing);
            for solver in [
                CopterSolverKind::Exact,
                CopterSolverKind::Greedy,
                CopterSolverKind::Sampling,
                CopterSolverKind::Random,
            ] {
                if solver == CopterSolverKind::Exact && n > 4 {
                    continue;
                }
                let t = Instant::now();
                let plan = *planner.plan(&o.problem(), solver, 1).expect("plan");
                let ms = t.elapsed().as_secs_f64() * 1e3;
                if solver == CopterSolverKind::Exact {
                    exact_value = plan.value;
                }
                let gap = if exact_value.is_finite() {
                    format!("{:6.3} %", 100.0 * (exact_value - plan.value) / exact_value)
                } else {
                    "   n/a".into()
                };
                println!(
                    "  n {n} {solver:8?} {ms:9.1} ms  cand {:5}  nodes {:9}  images {}  value {:.5} ({:.2} % of J)  gap {gap}  flight {:.1}/{:.1} m  optimal {}",
                    plan.candidates,
                    plan.nodes_explored,
                    plan.observations().len(),
                    plan.value,
                    100.0 * plan.value / plan.prior_cost.j,
                    plan.flight_length_m,
                    plan.max_flight_length_m,
                    plan.proven_optimal
                );
            }
        }
    }
}
