//! The rover planner against exhaustive search on small grids: Bellman-Ford for the
//! surrogate, enumeration of every simple path for the exact quantile.

mod rover_support;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rover_support::{STEPS, direct_coefficient, direct_cost, model, move_allowed, random_cells};
use wtm_belief::{BeliefCell, Grid};
use wtm_planner::CostModel;
use wtm_planner::rover::{HullStop, RoverError, RoverObjective, RoverPlanner};

/// Bellman-Ford on the surrogate weight `c (mu + z sqrt(var))`; `None` if unreachable.
fn bellman_ford(
    m: &CostModel,
    grid: &Grid,
    cells: &[BeliefCell],
    passable: &[u8],
    start: u32,
    goal: u32,
) -> Option<f64> {
    let n = grid.cells();
    let s = grid.coords(start);
    let mut dist = vec![f64::INFINITY; n];
    dist[start as usize] = 0.0;
    for _ in 0..n {
        let mut changed = false;
        for u in 0..n as u32 {
            if !dist[u as usize].is_finite() {
                continue;
            }
            let (x, y) = grid.coords(u);
            for step in STEPS {
                if let Some((nx, ny)) = move_allowed(grid, passable, x, y, step) {
                    let v = grid.index(nx, ny) as usize;
                    let c = direct_coefficient(m, grid, s, (nx, ny), step);
                    let cell = cells[v];
                    let w = c * (cell.mean as f64 + m.z_p() * (cell.var as f64).sqrt());
                    if dist[u as usize] + w < dist[v] * (1.0 - 1e-15) {
                        dist[v] = dist[u as usize] + w;
                        changed = true;
                    }
                }
            }
        }
        if !changed {
            break;
        }
    }
    dist[goal as usize].is_finite().then_some(dist[goal as usize])
}

fn surrogate_weight(m: &CostModel, grid: &Grid, cells: &[BeliefCell], path: &[u32]) -> f64 {
    let s = grid.coords(path[0]);
    path.windows(2)
        .map(|w| {
            let (a, b) = (grid.coords(w[0]), grid.coords(w[1]));
            let step = (b.0 as i32 - a.0 as i32, b.1 as i32 - a.1 as i32);
            let cell = cells[w[1] as usize];
            direct_coefficient(m, grid, s, b, step) * (cell.mean as f64 + m.z_p() * (cell.var as f64).sqrt())
        })
        .sum()
}

fn assert_valid_path(grid: &Grid, passable: &[u8], path: &[u32], start: u32, goal: u32) {
    assert_eq!(path.first(), Some(&start));
    assert_eq!(path.last(), Some(&goal));
    for w in path.windows(2) {
        let (a, b) = (grid.coords(w[0]), grid.coords(w[1]));
        let step = (b.0 as i32 - a.0 as i32, b.1 as i32 - a.1 as i32);
        assert!(move_allowed(grid, passable, a.0, a.1, step).is_some(), "illegal step {a:?} -> {b:?}");
    }
}

/// (1) The surrogate Dijkstra's weight equals Bellman-Ford's on random 5x5..8x8 maps with
/// random keep-out cells; unreachable goals agree too. (3) J(quantile) <= J(surrogate).
#[test]
fn surrogate_matches_bellman_ford() {
    let m = model(0.95);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut reachable, mut unreachable) = (0, 0);
    for trial in 0..120 {
        let (w, h) = (rng.random_range(5..=8), rng.random_range(5..=8));
        let grid = Grid::new(w, h, rng.random_range(0.2..2.0)).expect("grid");
        let n = grid.cells();
        let cells = random_cells(&mut rng, n, 1.5);
        let passable: Vec<u8> = (0..n).map(|_| u8::from(rng.random_range(0.0..1.0) > 0.25)).collect();
        let (start, goal) = (rng.random_range(0..n as u32), rng.random_range(0..n as u32));
        if passable[start as usize] == 0 || passable[goal as usize] == 0 {
            continue;
        }
        let mut planner = RoverPlanner::new(grid, n);
        let expected = bellman_ford(&m, &grid, &cells, &passable, start, goal);
        match (planner.plan(&m, &cells, &passable, start, goal, RoverObjective::Surrogate), expected) {
            (Ok(sol), Some(best)) => {
                reachable += 1;
                assert_valid_path(&grid, &passable, sol.path, start, goal);
                let got = surrogate_weight(&m, &grid, &cells, sol.path);
                assert!((got - best).abs() <= 1e-9 * best.max(1e-12), "trial {trial}: {got} vs BF {best}");
                let (mean, var) = direct_cost(&m, &grid, &cells, sol.path);
                assert!(
                    (sol.cost.mean - mean).abs() <= 1e-9 * mean
                        && (sol.cost.var - var).abs() <= 1e-9 * var.max(1e-300)
                );
                let surrogate_j = sol.cost.j;
                let q = planner
                    .plan(&m, &cells, &passable, start, goal, RoverObjective::Quantile)
                    .expect("reachable");
                assert_valid_path(&grid, &passable, q.path, start, goal);
                assert!(
                    q.cost.j <= surrogate_j,
                    "trial {trial}: quantile {} above surrogate {surrogate_j}",
                    q.cost.j
                );
                assert_eq!(q.surrogate_cost.map(|c| c.j), Some(surrogate_j));
            }
            (Err(RoverError::Unreachable { .. }), None) => unreachable += 1,
            (got, expected) => panic!("trial {trial}: planner {got:?}, Bellman-Ford {expected:?}"),
        }
    }
    assert!(reachable > 40 && unreachable > 3, "{reachable} reachable, {unreachable} unreachable");
}

/// Every simple path from `start` to `goal` (8-connected, no corner cutting), as the list
/// of (cell, coefficient) steps after the start.
fn all_simple_paths(
    m: &CostModel,
    grid: &Grid,
    passable: &[u8],
    start: u32,
    goal: u32,
) -> Vec<Vec<(u32, f64)>> {
    struct Dfs<'a> {
        m: &'a CostModel,
        grid: &'a Grid,
        passable: &'a [u8],
        start: (u32, u32),
        goal: u32,
        visited: Vec<bool>,
        stack: Vec<(u32, f64)>,
        out: Vec<Vec<(u32, f64)>>,
    }
    impl Dfs<'_> {
        fn visit(&mut self, u: u32) {
            if u == self.goal {
                self.out.push(self.stack.clone());
                return;
            }
            let (x, y) = self.grid.coords(u);
            for step in STEPS {
                if let Some((nx, ny)) = move_allowed(self.grid, self.passable, x, y, step) {
                    let v = self.grid.index(nx, ny);
                    if self.visited[v as usize] {
                        continue;
                    }
                    self.visited[v as usize] = true;
                    self.stack.push((v, direct_coefficient(self.m, self.grid, self.start, (nx, ny), step)));
                    self.visit(v);
                    self.stack.pop();
                    self.visited[v as usize] = false;
                }
            }
        }
    }
    let mut dfs = Dfs {
        m,
        grid,
        passable,
        start: grid.coords(start),
        goal,
        visited: vec![false; grid.cells()],
        stack: Vec::new(),
        out: Vec::new(),
    };
    dfs.visited[start as usize] = true;
    dfs.visit(start);
    dfs.out
}

/// A tiny map: (width, height, resolution, keep-out cells, start, goal).
type Layout = (u32, u32, f64, &'static [(u32, u32)], (u32, u32), (u32, u32));

/// (2) The quantile path's J equals the least J over every simple path, on tiny maps with a
/// few obstacles and many random beliefs, high-variance ones included; for independent
/// cells (where `J_plan` is `J`).
#[test]
fn quantile_matches_enumeration_of_every_simple_path() {
    quantile_matches_enumeration(0.0, 5);
}

/// (2') The same with errors correlated over 1.7 cells: with [`HullStop::Exact`] the
/// quantile path's `J_plan` (the additive `V_plan = sum c^2 (var + s^2 (kappa(d) - 1))`,
/// `kappa` from its definition here) equals the least over every simple path, with
/// correlated shares of the sd drawn from none to all of it; with the default stop it is
/// within `J`'s departure from `J_plan` on the path found.
#[test]
fn plan_quantile_matches_enumeration_with_correlated_cells() {
    quantile_matches_enumeration(1.7, 6);
}

fn quantile_matches_enumeration(length_cells: f64, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let layouts: [Layout; 5] = [
        (4, 4, 0.5, &[], (0, 0), (3, 2)),
        (4, 4, 1.0, &[(1, 2)], (0, 0), (3, 3)),
        (4, 4, 3.0, &[(2, 1), (1, 3)], (0, 3), (3, 0)),
        (3, 5, 2.0, &[(1, 2)], (0, 0), (2, 4)),
        (5, 3, 5.0, &[(2, 1)], (0, 1), (4, 1)),
    ];
    let (mut differ, mut total) = (0, 0);
    for (w, h, res, blocked, s, g) in layouts {
        let grid = Grid::new(w, h, res).expect("grid");
        let l = length_cells * res;
        let m = model(0.95).with_correlation(l, res).expect("valid");
        // kappa(d) - 1 = 2 sum_{k = 1..reach} exp(-(k d)^2 / (2 l^2)), reach = ceil(5 l / res).
        let extra = |d: f64| {
            if l == 0.0 {
                return 0.0;
            }
            let reach = (5.0 * l / res).ceil() as usize;
            2.0 * (1..=reach).map(|k| (-(k as f64 * d).powi(2) / (2.0 * l * l)).exp()).sum::<f64>()
        };
        let (orthogonal, diagonal) = (extra(res), extra(res * std::f64::consts::SQRT_2));
        let mut passable = vec![1u8; grid.cells()];
        for &(x, y) in blocked {
            passable[grid.index(x, y) as usize] = 0;
        }
        let (start, goal) = (grid.index(s.0, s.1), grid.index(g.0, g.1));
        let paths = all_simple_paths(&m, &grid, &passable, start, goal);
        eprintln!("{w}x{h}: {} simple paths", paths.len());
        assert!(paths.len() > 50, "{w}x{h}: only {} paths", paths.len());
        let mut planner = RoverPlanner::new(grid, grid.cells()).with_hull_stop(HullStop::Exact);
        let mut default_stop = RoverPlanner::new(grid, grid.cells());
        for trial in 0..40 {
            // Half the beliefs with large variances, where V matters and the quantile path
            // leaves the surrogate's.
            let var_max = if trial % 2 == 0 { 0.3 } else { 30.0 };
            let mut cells = random_cells(&mut rng, grid.cells(), var_max);
            for c in &mut cells {
                c.corr_sd *= rng.random_range(0.0f32..1.0);
            }
            let trace = (m.weight() * m.p0()).trace();
            let best = paths
                .iter()
                .map(|p| {
                    let mut prev = start;
                    let (mean, var) = p.iter().fold((trace, 0.0), |(mm, vv), &(v, c)| {
                        let cell = cells[v as usize];
                        let (a, b) = (grid.coords(prev), grid.coords(v));
                        prev = v;
                        let e = if a.0 != b.0 && a.1 != b.1 { diagonal } else { orthogonal };
                        let s2 = cell.corr_sd as f64 * cell.corr_sd as f64;
                        (mm + c * cell.mean as f64, vv + c * c * (cell.var as f64 + s2 * e))
                    });
                    mean + m.z_p() * var.sqrt()
                })
                .fold(f64::INFINITY, f64::min);
            let sol = planner
                .plan(&m, &cells, &passable, start, goal, RoverObjective::Quantile)
                .expect("reachable");
            assert_valid_path(&grid, &passable, sol.path, start, goal);
            assert!(sol.proven_optimal);
            assert!(
                (sol.cost.j_plan - best).abs() <= 1e-9 * best,
                "{w}x{h} trial {trial}: {} vs enumeration {best}",
                sol.cost.j_plan
            );
            if l == 0.0 {
                assert_eq!(sol.cost.j, sol.cost.j_plan, "independent cells: J is J_plan");
            }
            let quick = default_stop
                .plan(&m, &cells, &passable, start, goal, RoverObjective::Quantile)
                .expect("reachable")
                .cost;
            let slack = (quick.j - quick.j_plan).abs() + 1e-9 * best;
            assert!(
                quick.j_plan <= best + slack,
                "{w}x{h} trial {trial}: {} vs {best} + {slack}",
                quick.j_plan
            );
            if l == 0.0 {
                assert_eq!(quick, sol.cost, "independent cells: the default stop is exact");
            }
            let surrogate = sol.surrogate_cost.expect("quantile reports the surrogate").j_plan;
            assert!(sol.cost.j_plan <= surrogate);
            total += 1;
            if sol.cost.j_plan < surrogate * (1.0 - 1e-9) {
                differ += 1;
            }
        }
    }
    assert!(differ >= 10, "only {differ} of {total} cases where the exact path beats the surrogate");
}
