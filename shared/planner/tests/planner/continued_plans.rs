//! Plans that start mid-traverse ([`CostModel::continued_from`]): the shifted quadratics
//! against the definition in the original start's frame, and the rover planner on them
//! against exhaustive search (so its A* bounds, built from the quadratics, stay exact for
//! shifted ones), with an anisotropic `Sigma` whose cross terms exercise every coefficient.

use crate::rover_support::{STEPS, move_allowed, random_cells};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wtm_belief::{BeliefCell, Grid};
use wtm_geometry::{Mat6, Pose, transport_covariance};
use wtm_planner::rover::{RoverObjective, RoverPlanner};
use wtm_planner::{CostModel, CostModelError};

/// A full (non-diagonal) `Sigma_unit` and a non-identity `W`.
fn anisotropic_model() -> CostModel {
    let l = Mat6::from_fn(|i, j| if j <= i { 1e-3 * (1.0 + (i + 2 * j) as f64 * 0.3) } else { 0.0 });
    let sigma = l * l.transpose() + Mat6::identity() * 1e-6;
    let mut w = Mat6::identity();
    w[(0, 0)] = 2.0;
    w[(5, 5)] = 0.5;
    CostModel::new(0.95, sigma, w, Mat6::identity() * 1e-4).expect("valid")
}

/// `d tr(W Ad(C) Sigma Ad(C)^T)` of entering `b` by `step`, `C` = (the move's heading, the
/// centre of `b` minus that of `s`, plus `origin`): the definition in the frame of a start
/// `origin` metres before `s`.
fn coefficient_at(
    m: &CostModel,
    grid: &Grid,
    s: (u32, u32),
    origin: (f64, f64),
    b: (u32, u32),
    step: (i32, i32),
) -> f64 {
    let r = grid.resolution_m;
    let tx = (b.0 as f64 - s.0 as f64) * r + origin.0;
    let ty = (b.1 as f64 - s.1 as f64) * r + origin.1;
    let yaw = (step.1 as f64).atan2(step.0 as f64);
    let d = r * ((step.0 * step.0 + step.1 * step.1) as f64).sqrt();
    d * (m.weight() * transport_covariance(&Pose::planar(tx, ty, yaw), m.sigma_unit())).trace()
}

/// The continued model's coefficients are the original model's at the shifted position,
/// for every heading and offsets near and far; its `tr(W P0)` is that of the covariance so
/// far; and a path's cost under it, added to the driven prefix's, is the whole path's.
#[test]
fn shifted_quadratics_match_the_original_frame() {
    let m = anisotropic_model();
    let grid = Grid::new(60, 50, 0.4).expect("grid");
    let p_now = Mat6::identity() * 3e-3;
    for offset in [(0.0, 0.0), (12.4, -3.2), (-150.0, 88.8), (0.4, 0.4)] {
        let c = m.continued_from(offset, p_now).expect("valid");
        assert!((c.trace_wp0() - (m.weight() * p_now).trace()).abs() < 1e-15);
        for (k, &(dx, dy)) in wtm_planner::MOVES.iter().enumerate() {
            for (tx, ty) in [(0.0, 0.0), (3.2, -1.6), (-40.0, 22.0)] {
                let want = m.step_coefficient(k, tx + offset.0, ty + offset.1, 0.4);
                let got = c.step_coefficient(k, tx, ty, 0.4);
                assert!(
                    (got - want).abs() <= 1e-10 * want.abs().max(1e-12),
                    "move ({dx}, {dy}) at ({tx}, {ty}): {got} vs {want}"
                );
            }
        }
    }
    // A whole path against its prefix plus the continued suffix: same M (cells are
    // independent here, so V adds up too).
    let cells: Vec<BeliefCell> = (0..grid.cells())
        .map(|i| BeliefCell::prior(0.4 + (i % 9) as f32 * 0.25, 0.02 + (i % 4) as f32 * 0.1))
        .collect();
    let path: Vec<u32> = (0..40).map(|i| grid.index(3 + i, 5 + i / 2)).collect();
    let split = 17;
    let whole = m.evaluate_path(&grid, &cells, &path).expect("connected");
    let prefix = m.evaluate_path(&grid, &cells, &path[..=split]).expect("connected");
    // The covariance after the prefix, driven on cells with their mean index.
    let (sx, sy) = grid.centre_of(path[0]);
    let mut p = *m.p0();
    for w in path[..=split].windows(2) {
        let (ax, ay) = grid.centre_of(w[0]);
        let (bx, by) = grid.centre_of(w[1]);
        let d = (bx - ax).hypot(by - ay);
        let pose = Pose::planar(bx - sx, by - sy, (by - ay).atan2(bx - ax));
        p += transport_covariance(&pose, m.sigma_unit()) * (d * cells[w[1] as usize].mean as f64);
    }
    let (cx, cy) = grid.centre_of(path[split]);
    let c = m.continued_from((cx - sx, cy - sy), p).expect("valid");
    let suffix = c.evaluate_path(&grid, &cells, &path[split..]).expect("connected");
    assert!((suffix.mean - whole.mean).abs() <= 1e-12 * whole.mean, "{} vs {}", suffix.mean, whole.mean);
    assert!((prefix.var + suffix.var - whole.var).abs() <= 1e-12 * whole.var);
    // Bad input is refused with the offending value.
    assert!(matches!(m.continued_from((f64::NAN, 0.0), p_now), Err(CostModelError::BadOffset { .. })));
    assert!(matches!(m.continued_from((0.0, 0.0), -p_now), Err(CostModelError::BadMatrix { name: "p0" })));
}

/// Every simple path from `start` to `goal`, as its (cell, coefficient) steps after the
/// start, with coefficients in the frame of a start `origin` metres before `start`.
fn all_simple_paths(
    m: &CostModel,
    grid: &Grid,
    passable: &[u8],
    start: u32,
    goal: u32,
    origin: (f64, f64),
) -> Vec<Vec<(u32, f64)>> {
    struct Dfs<'a> {
        m: &'a CostModel,
        grid: &'a Grid,
        passable: &'a [u8],
        goal: u32,
        start: (u32, u32),
        origin: (f64, f64),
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
                    let c = coefficient_at(self.m, self.grid, self.start, self.origin, (nx, ny), step);
                    self.stack.push((v, c));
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
        goal,
        start: grid.coords(start),
        origin,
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

/// The quantile path of a continued model equals the least `J_plan` over every simple path
/// (coefficients from the definition in the original frame), and the surrogate path the
/// least surrogate weight, on tiny maps with obstacles, offsets of up to ~100 m in every
/// direction and random beliefs (high-variance ones included).
#[test]
fn continued_plans_match_enumeration() {
    let base = anisotropic_model();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    let layouts: [Layout; 3] = [
        (4, 4, 0.5, &[(1, 2)], (0, 0), (3, 3)),
        (4, 4, 2.0, &[(2, 1), (1, 3)], (0, 3), (3, 0)),
        (5, 3, 1.0, &[(2, 1)], (0, 1), (4, 1)),
    ];
    let mut cases = 0;
    for (w, h, res, blocked, s, g) in layouts {
        let grid = Grid::new(w, h, res).expect("grid");
        let mut passable = vec![1u8; grid.cells()];
        for &(x, y) in blocked {
            passable[grid.index(x, y) as usize] = 0;
        }
        let (start, goal) = (grid.index(s.0, s.1), grid.index(g.0, g.1));
        let mut planner = RoverPlanner::new(grid, grid.cells());
        for trial in 0..24 {
            let origin = (rng.random_range(-100.0..100.0), rng.random_range(-100.0..100.0));
            let p_now = Mat6::identity() * rng.random_range(1e-4..1e-1);
            let m = base.continued_from(origin, p_now).expect("valid");
            let paths = all_simple_paths(&base, &grid, &passable, start, goal, origin);
            let var_max = if trial % 2 == 0 { 0.3 } else { 30.0 };
            let cells = random_cells(&mut rng, grid.cells(), var_max);
            let (mut best_j, mut best_surrogate) = (f64::INFINITY, f64::INFINITY);
            for p in &paths {
                let (mut mean, mut var, mut sur) = (m.trace_wp0(), 0.0, 0.0);
                for &(v, c) in p {
                    let cell = cells[v as usize];
                    mean += c * cell.mean as f64;
                    var += c * c * cell.var as f64;
                    sur += c * (cell.mean as f64 + m.z_p() * (cell.var as f64).sqrt());
                }
                best_j = best_j.min(mean + m.z_p() * var.sqrt());
                best_surrogate = best_surrogate.min(sur);
            }
            let q = planner
                .plan(&m, &cells, &passable, start, goal, RoverObjective::Quantile)
                .expect("reachable");
            assert!(q.proven_optimal);
            assert!(
                (q.cost.j - best_j).abs() <= 1e-9 * best_j,
                "{w}x{h} trial {trial}: {} vs {best_j}",
                q.cost.j
            );
            let sur = planner
                .plan(&m, &cells, &passable, start, goal, RoverObjective::Surrogate)
                .expect("reachable");
            let weight = sur.cost.paper_j - m.trace_wp0();
            assert!(
                (weight - best_surrogate).abs() <= 1e-9 * best_surrogate,
                "{w}x{h} trial {trial}: surrogate {weight} vs {best_surrogate}"
            );
            cases += 1;
        }
    }
    assert_eq!(cases, 72);
}
