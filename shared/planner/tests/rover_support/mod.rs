//! Shared helpers of the rover tests: a cost model, random small maps, a realistic large
//! map, and independent evaluations (direct 6x6 adjoint products, no `TraceQuadratic`).
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wtm_belief::{BeliefCell, Grid};
use wtm_geometry::{Mat6, Pose, transport_covariance};
use wtm_planner::CostModel;

/// Odometry error per metre: 2 cm/sqrt(m) in position, 1 mrad/sqrt(m) in rotation.
pub fn model(p: f64) -> CostModel {
    let mut s = Mat6::zeros();
    for i in 0..3 {
        s[(i, i)] = 4e-4;
        s[(i + 3, i + 3)] = 1e-6;
    }
    CostModel::new(p, s, Mat6::identity(), Mat6::identity() * 1e-3).expect("valid model")
}

/// The 8 moves in an order of this file's own (not the planner's).
pub const STEPS: [(i32, i32); 8] = [(0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (-1, -1), (1, -1), (-1, 1)];

/// `d a` of entering cell `(bx, by)` by `(dx, dy)` from start `(sx, sy)`, by the definition:
/// `d tr(W Ad(C) Sigma Ad(C)^T)` with `C` = (heading of the move, centre minus start centre).
pub fn direct_coefficient(m: &CostModel, grid: &Grid, s: (u32, u32), b: (u32, u32), step: (i32, i32)) -> f64 {
    let r = grid.resolution_m;
    let tx = (b.0 as f64 - s.0 as f64) * r;
    let ty = (b.1 as f64 - s.1 as f64) * r;
    let yaw = (step.1 as f64).atan2(step.0 as f64);
    let d = r * ((step.0 * step.0 + step.1 * step.1) as f64).sqrt();
    let a = (m.weight() * transport_covariance(&Pose::planar(tx, ty, yaw), m.sigma_unit())).trace();
    d * a
}

/// Whether the move from `(x, y)` by `step` is allowed: target in map and passable, and for a
/// diagonal both cells it passes beside passable.
pub fn move_allowed(grid: &Grid, passable: &[u8], x: u32, y: u32, step: (i32, i32)) -> Option<(u32, u32)> {
    let (nx, ny) = (x as i64 + step.0 as i64, y as i64 + step.1 as i64);
    if nx < 0 || ny < 0 || nx >= grid.width as i64 || ny >= grid.height as i64 {
        return None;
    }
    let open = |cx: i64, cy: i64| passable[(cy * grid.width as i64 + cx) as usize] != 0;
    if !open(nx, ny) {
        return None;
    }
    if step.0 != 0 && step.1 != 0 && !(open(nx, y as i64) && open(x as i64, ny)) {
        return None;
    }
    Some((nx as u32, ny as u32))
}

/// Direct `M`, `V` of a path (independent of `CostModel::evaluate_path`).
pub fn direct_cost(m: &CostModel, grid: &Grid, cells: &[BeliefCell], path: &[u32]) -> (f64, f64) {
    let s = grid.coords(path[0]);
    let (mut mean, mut var) = ((m.weight() * m.p0()).trace(), 0.0);
    for w in path.windows(2) {
        let a = grid.coords(w[0]);
        let b = grid.coords(w[1]);
        let step = (b.0 as i32 - a.0 as i32, b.1 as i32 - a.1 as i32);
        assert!(step.0.abs() <= 1 && step.1.abs() <= 1 && step != (0, 0), "not an 8-neighbour step");
        let c = direct_coefficient(m, grid, s, b, step);
        let cell = cells[w[1] as usize];
        mean += c * cell.mean as f64;
        var += c * c * cell.var as f64;
    }
    (mean, var)
}

/// A random belief: means in [0.2, 3], variances in [0, var_max].
pub fn random_cells(rng: &mut ChaCha8Rng, n: usize, var_max: f32) -> Vec<BeliefCell> {
    (0..n)
        .map(|_| BeliefCell::prior(rng.random_range(0.2f32..3.0), rng.random_range(0.0f32..var_max)))
        .collect()
}

/// A realistic 800 x 800, 0.2 m belief: smooth terrain classes (bedrock, regolith, rock
/// field, sand) from a sum of random plane waves, and impassable hazard disks.
pub fn realistic_map(seed: u64, size: u32) -> (Grid, Vec<BeliefCell>, Vec<u8>) {
    let grid = Grid::new(size, size, 0.2).expect("grid");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let waves: Vec<(f64, f64, f64, f64)> = (0..12)
        .map(|i| {
            let wavelength = 8.0 + 40.0 * (i as f64 / 11.0);
            let dir: f64 = rng.random_range(0.0..std::f64::consts::TAU);
            let k = std::f64::consts::TAU / wavelength;
            (
                k * dir.cos(),
                k * dir.sin(),
                rng.random_range(0.0..std::f64::consts::TAU),
                1.0 / (1.0 + i as f64 * 0.2),
            )
        })
        .collect();
    // About 25 hazards on 800 x 800, fewer on smaller maps (same density).
    let count = (25 * grid.cells() / 640_000).max(1);
    let hazards: Vec<(f64, f64, f64)> = (0..count)
        .map(|_| {
            (
                rng.random_range(0.0..size as f64 * 0.2),
                rng.random_range(0.0..size as f64 * 0.2),
                rng.random_range(1.0..6.0),
            )
        })
        .collect();
    let mut cells = Vec::with_capacity(grid.cells());
    let mut passable = Vec::with_capacity(grid.cells());
    for iy in 0..size {
        for ix in 0..size {
            let (x, y) = grid.centre(ix, iy);
            let f: f64 =
                waves.iter().map(|&(kx, ky, ph, amp)| amp * (kx * x + ky * y + ph).cos()).sum::<f64>() / 3.0;
            let jitter: f32 = rng.random_range(0.9..1.1);
            let (mean, var) = if f < -0.5 {
                (0.4, 0.01) // bedrock: feature-rich, confidently classified
            } else if f < 0.2 {
                (1.0, 0.05) // mixed regolith
            } else if f < 0.6 {
                (1.4, 0.3) // rock field
            } else {
                (2.2, 1.2) // sand ripples: feature-poor, uncertain from orbit
            };
            cells.push(BeliefCell::prior(mean * jitter, var * jitter));
            // The paper's start and goal, (20, 20) m and (140, 140) m on 800 x 800, scaled
            // to the map, are kept clear of hazards.
            let side = size as f64 * 0.2;
            let clear = [(side / 8.0, side / 8.0), (side * 7.0 / 8.0, side * 7.0 / 8.0)]
                .iter()
                .any(|&(cx, cy)| (x - cx).powi(2) + (y - cy).powi(2) < 9.0);
            let hazard =
                !clear && hazards.iter().any(|&(hx, hy, r)| (x - hx).powi(2) + (y - hy).powi(2) < r * r);
            passable.push(u8::from(!hazard));
        }
    }
    (grid, cells, passable)
}
