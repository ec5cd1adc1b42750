//! Shared helpers of the copter tests (included with `#[path]`; as its own target it has no
//! tests).
#![allow(dead_code)]

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use wtm_belief::{BeliefCell, CameraModel, Grid, predicted_variance};
use wtm_geometry::Mat6;
use wtm_planner::CostModel;
use wtm_planner::copter::{
    CandidateLattice, CopterCapacities, CopterProblem, FlightConstraints, SolverOptions,
};

/// Odometry error of a few percent per metre, mostly from heading: the cost grows with the
/// distance from the start, as on a real rover.
pub fn cost_model() -> CostModel {
    let mut s = Mat6::zeros();
    for i in 0..3 {
        s[(i, i)] = 1e-4;
        s[(i + 3, i + 3)] = 1e-6;
    }
    CostModel::new(0.95, s, Mat6::identity(), Mat6::identity() * 1e-3).expect("valid model")
}

pub fn camera(fov_deg: f64, pixels: u32) -> CameraModel {
    CameraModel { name: "test".into(), fov_deg, pixels, w_ref: 0.005, gsd_ref_m: 0.002 }
}

/// An 8-connected staircase: diagonal while both coordinates differ, then straight.
pub fn staircase(grid: &Grid, from: (u32, u32), to: (u32, u32)) -> Vec<u32> {
    let (mut x, mut y) = from;
    let mut path = vec![grid.index(x, y)];
    while (x, y) != to {
        if x != to.0 {
            x = if x < to.0 { x + 1 } else { x - 1 };
        }
        if y != to.1 {
            y = if y < to.1 { y + 1 } else { y - 1 };
        }
        path.push(grid.index(x, y));
    }
    path
}

/// A wiggly path: a staircase with a detour, so it is not a straight line.
pub fn wiggly(grid: &Grid, a: (u32, u32), b: (u32, u32), c: (u32, u32)) -> Vec<u32> {
    let mut p = staircase(grid, a, b);
    p.extend_from_slice(&staircase(grid, b, c)[1..]);
    p
}

/// A spatially varied belief: smooth means, patchy variances.
pub fn belief(grid: &Grid, seed: u64) -> Vec<BeliefCell> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let (fx, fy, ph) = (rng.random_range(0.05..0.3), rng.random_range(0.05..0.3), rng.random_range(0.0..6.0));
    (0..grid.cells() as u32)
        .map(|i| {
            let (ix, iy) = grid.coords(i);
            let (x, y) = (ix as f64 * grid.resolution_m, iy as f64 * grid.resolution_m);
            let mean = 1.0 + 0.5 * (fx * x + ph).sin() * (fy * y).cos();
            let patch = ((x / 7.0).floor() + (y / 5.0).floor()) as i64 % 3;
            let var = [0.05, 0.2, 0.5][patch as usize] * (1.0 + 0.3 * (0.37 * x + 0.11 * y).sin());
            BeliefCell::prior(mean as f32, var as f32)
        })
        .collect()
}

pub fn texture(grid: &Grid) -> Vec<f32> {
    (0..grid.cells() as u32)
        .map(|i| {
            let (ix, iy) = grid.coords(i);
            1.0 + 0.8 * (((ix * 7 + iy * 13) % 10) as f32 / 10.0)
        })
        .collect()
}

pub fn options() -> SolverOptions {
    SolverOptions { sampling_iterations: 500, random_attempts: 200, ..SolverOptions::default() }
}

pub fn caps() -> CopterCapacities {
    CopterCapacities {
        max_candidates: 4096,
        max_coverage_entries: 400_000,
        max_images: 8,
        max_path_cells: 4096,
    }
}

/// Everything a problem borrows.
pub struct Owned {
    pub grid: Grid,
    pub belief: Vec<BeliefCell>,
    pub texture: Option<Vec<f32>>,
    pub path: Vec<u32>,
    pub cost: CostModel,
    pub camera: CameraModel,
    pub fc: FlightConstraints,
    pub lattice: CandidateLattice,
    pub options: SolverOptions,
}

impl Owned {
    pub fn problem(&self) -> CopterProblem<'_> {
        CopterProblem {
            grid: &self.grid,
            belief: &self.belief,
            texture: self.texture.as_deref(),
            rover_path: &self.path,
            cost: &self.cost,
            camera: &self.camera,
            constraints: &self.fc,
            lattice: &self.lattice,
            options: self.options,
        }
    }
}

/// A small random problem: a 40 x 40 grid at 0.5 m, a wiggly rover path, a 4 m lattice at
/// two altitudes, and a budget only a little above the straight flight, so that the length
/// limit and the safety disk both bind.
pub fn small_problem(seed: u64, n: usize) -> Owned {
    let grid = Grid::new(40, 40, 0.5).expect("grid");
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let a = (rng.random_range(2..8), rng.random_range(2..8));
    let b = (rng.random_range(10..30), rng.random_range(10..30));
    let c = (rng.random_range(32..38), rng.random_range(32..38));
    let path = wiggly(&grid, a, b, c);
    let (rx, ry) = grid.centre(a.0, a.1);
    let start: [f64; 3] = [rng.random_range(0.5..19.5), rng.random_range(12.0..19.5), 1.0];
    let goal = [rng.random_range(12.0..19.5), rng.random_range(0.5..19.5), 1.0];
    let direct = ((start[0] - goal[0]).powi(2) + (start[1] - goal[1]).powi(2)).sqrt();
    let slack = rng.random_range(5.0..40.0);
    let hover = 1.0;
    let fc = FlightConstraints {
        max_images: n,
        flight_budget_s: direct + slack + hover,
        speed_mps: 1.0,
        hover_s_per_image: hover,
        altitude_min_m: 1.5,
        altitude_max_m: 4.5,
        safety_distance_m: rng.random_range(1.0..5.0),
        start,
        goal,
        rover_start: [rx, ry],
    };
    Owned {
        grid,
        belief: belief(&grid, seed),
        texture: (seed % 2 == 1).then(|| texture(&grid)),
        path,
        cost: cost_model(),
        camera: camera(70.0, 1000),
        fc,
        lattice: CandidateLattice { spacing_m: 3.0, altitudes_m: vec![2.0, 3.0, 4.0] },
        options: options(),
    }
}

/// Every lattice point, `[x, y, z]` (the lattice definition, independent of the planner).
pub fn lattice_points(o: &Owned) -> Vec<[f64; 3]> {
    let (w, h) = o.grid.extent_m();
    let s = o.lattice.spacing_m;
    let mut out = Vec::new();
    for &z in &o.lattice.altitudes_m {
        let mut y = s / 2.0;
        while y < h {
            let mut x = s / 2.0;
            while x < w {
                out.push([x, y, z]);
                x += s;
            }
            y += s;
        }
    }
    out
}

pub fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Minimum horizontal distance from `c` to the segment `a-b`, by dense sampling plus the
/// ends (a check independent of the closed form).
pub fn sampled_leg_distance(a: [f64; 3], b: [f64; 3], c: [f64; 2]) -> f64 {
    let mut m = f64::INFINITY;
    for k in 0..=2000 {
        let t = k as f64 / 2000.0;
        let (x, y) = (a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1]));
        m = m.min(((x - c[0]).powi(2) + (y - c[1]).powi(2)).sqrt());
    }
    m
}

/// Closed-form point-segment distance (horizontal).
pub fn leg_distance(a: [f64; 3], b: [f64; 3], c: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 == 0.0 { 0.0 } else { (((c[0] - a[0]) * dx + (c[1] - a[1]) * dy) / l2).clamp(0.0, 1.0) };
    let (x, y) = (a[0] + t * dx, a[1] + t * dy);
    ((x - c[0]).powi(2) + (y - c[1]).powi(2)).sqrt()
}

/// Brute force over all orders: the shortest tour (with every leg farther than `delta`
/// from `rover` when given). Independent of the planner's tour code.
pub fn brute_tour(
    start: [f64; 3],
    goal: [f64; 3],
    pts: &[[f64; 3]],
    safety: Option<([f64; 2], f64)>,
) -> Option<f64> {
    fn rec(
        order: &mut Vec<usize>,
        used: &mut Vec<bool>,
        pts: &[[f64; 3]],
        start: [f64; 3],
        goal: [f64; 3],
        safety: Option<([f64; 2], f64)>,
        best: &mut Option<f64>,
    ) {
        if order.len() == pts.len() {
            let mut seq = vec![start];
            seq.extend(order.iter().map(|&i| pts[i]));
            seq.push(goal);
            let ok = safety.is_none_or(|(c, d)| seq.windows(2).all(|w| leg_distance(w[0], w[1], c) > d));
            if ok {
                let l: f64 = seq.windows(2).map(|w| dist(w[0], w[1])).sum();
                if best.is_none_or(|b| l < b) {
                    *best = Some(l);
                }
            }
            return;
        }
        for i in 0..pts.len() {
            if !used[i] {
                used[i] = true;
                order.push(i);
                rec(order, used, pts, start, goal, safety, best);
                order.pop();
                used[i] = false;
            }
        }
    }
    let mut best = None;
    rec(&mut Vec::new(), &mut vec![false; pts.len()], pts, start, goal, safety, &mut best);
    best
}

/// Per lattice point, the path positions it sees and the noise variance there (texture
/// included, rounded to f32 as a reading is): from the camera definitions, cell by cell.
pub fn direct_coverage(o: &Owned, points: &[[f64; 3]]) -> Vec<Vec<(usize, f32)>> {
    let half_tan = (o.camera.fov_deg.to_radians() / 2.0).tan();
    points
        .iter()
        .map(|p| {
            let half = p[2] * half_tan;
            let gsd = 2.0 * half / o.camera.pixels as f64;
            let w = o.camera.w_ref * (gsd / o.camera.gsd_ref_m).powi(2);
            o.path
                .iter()
                .enumerate()
                .filter_map(|(pos, &i)| {
                    let (cx, cy) = o.grid.centre_of(i);
                    let seen = (cx - p[0]).abs() <= half && (cy - p[1]).abs() <= half;
                    let tex = o.texture.as_ref().map_or(1.0, |t| t[i as usize] as f64);
                    seen.then_some((pos, (w * tex) as f32))
                })
                .collect()
        })
        .collect()
}

/// `(d_i a_i)^2` per path position (0 at the start).
pub fn path_coefficients(o: &Owned) -> Vec<f64> {
    let mut c = vec![0.0];
    o.cost.for_each_step(&o.grid, &o.path, |_, da| c.push(da * da)).expect("connected path");
    c
}

/// `R(S)`: per path cell, the most effective image (smallest w) counts.
pub fn direct_reduction(o: &Owned, coef: &[f64], cov: &[Vec<(usize, f32)>], set: &[usize]) -> f64 {
    let mut wmin = vec![f32::INFINITY; o.path.len()];
    for &k in set {
        for &(pos, w) in &cov[k] {
            wmin[pos] = wmin[pos].min(w);
        }
    }
    (0..o.path.len())
        .filter(|&p| wmin[p].is_finite())
        .map(|p| {
            let v = o.belief[o.path[p] as usize].var;
            coef[p] * (v as f64 - predicted_variance(v, wmin[p]) as f64)
        })
        .sum()
}

/// Exhaustive search: the largest `R` over all sets of at most `n` lattice points whose
/// shortest safe tour fits `l_max(|S|)`.
pub fn exhaustive_best(o: &Owned, n: usize) -> f64 {
    let points = lattice_points(o);
    let cov = direct_coverage(o, &points);
    let coef = path_coefficients(o);
    let useful: Vec<usize> = (0..points.len()).filter(|&k| !cov[k].is_empty()).collect();
    let safety = Some((o.fc.rover_start, o.fc.safety_distance_m));
    let mut best = 0.0f64;
    let mut set = Vec::new();
    fn rec(from: usize, set: &mut Vec<usize>, n: usize, useful: &[usize], f: &mut dyn FnMut(&[usize])) {
        if !set.is_empty() {
            f(set);
        }
        if set.len() == n {
            return;
        }
        for t in from..useful.len() {
            set.push(useful[t]);
            rec(t + 1, set, n, useful, f);
            set.pop();
        }
    }
    rec(0, &mut set, n, &useful, &mut |s: &[usize]| {
        let r = direct_reduction(o, &coef, &cov, s);
        if r <= best {
            return;
        }
        let pts: Vec<[f64; 3]> = s.iter().map(|&k| points[k]).collect();
        if let Some(l) = brute_tour(o.fc.start, o.fc.goal, &pts, safety)
            && l <= o.fc.max_flight_length_m(s.len())
        {
            best = r;
        }
    });
    best
}
