//! The goal-directed lower bound `h` of the A* search, exact (admissible and consistent),
//! so the first time the goal is settled its weight is the optimum, as in plain Dijkstra.
//!
//! Every step weight is `c (alpha_v + beta_v c)` with `c = d_k a_k(t_v) >= 0`, and
//! `alpha_v >= A`, `beta_v >= B >= 0` over the passable cells, so a step entering `v` by
//! move `k` weighs at least `f(d_k a_k(t_v))` with `f(c) = A c + B c^2`, increasing.
//! `a_k(t) = tr(W Ad S Ad^T) = |L^T (A0 + tx Ex + ty Ey) K|_F^2` (W = L L^T, S = K K^T) is a
//! convex quadratic in `t`, so its least value over any box of cells is computed exactly.
//!
//! Two consistent bounds, combined by `max` (which stays consistent):
//! - **Rings around the goal.** The `j`-th step before the goal enters a cell within
//!   Chebyshev distance `j` of the goal. With `g(r)` the least step weight over the box of
//!   Chebyshev radius `r` around the goal, a cell at Chebyshev distance `n` needs at least
//!   `G(n) = g(0) + ... + g(n-1)`. Consistency: a neighbour `v` of `u` has
//!   `n_u <= n_v + 1`, so `G(n_u) <= G(n_v) + g(n_v) <= G(n_v) + w(u, v)`. This is the
//!   bound that sees the growth of `a` with the distance from the start.
//! - **Octile.** With `L_o`, `L_d` the least orthogonal and diagonal step weights over the
//!   whole grid, any path covering `(dx, dy)` has `n_o + n_d >= max` and
//!   `n_o + 2 n_d >= dx + dy`; the least of `L_o n_o + L_d n_d` over that region is at one
//!   of its three vertices, and one step changes the constraints by at most one step's worth.
//!
//! Rounding: the bound is scaled by `1 - 1e-6`, which keeps it consistent and leaves a
//! slack of `1e-6` of a step weight to absorb the rounding of the sums (about `1e-16` of
//! the bound), so the search stays exact.

use wtm_belief::Grid;
use wtm_geometry::TraceQuadratic;

use crate::cost::CostModel;

/// Safety factor against rounding (see the module docs).
const SCALE: f64 = 1.0 - 1e-6;

/// Least value of the convex quadratic `q` over the box `[x0, x1] x [y0, y1]` (metres).
///
/// The least value is at the interior stationary point, if there is one inside, or on an
/// edge, where the quadratic is a 1-D convex parabola minimised in closed form.
#[cfg_attr(not(test), allow(dead_code))]
pub(crate) fn box_min(q: &TraceQuadratic, x0: f64, x1: f64, y0: f64, y1: f64) -> f64 {
    let [_, c1, c2, c3, c4, c5] = q.c;
    let mut best = f64::INFINITY;
    // Edges x = const: q = (c0 + c1 x + c3 x^2) + (c2 + c4 x) y + c5 y^2.
    for x in [x0, x1] {
        for y in [y0, y1] {
            best = best.min(q.eval(x, y));
        }
        if c5 > 0.0 {
            let y = (-(c2 + c4 * x) / (2.0 * c5)).clamp(y0, y1);
            best = best.min(q.eval(x, y));
        }
    }
    // Edges y = const.
    for y in [y0, y1] {
        if c3 > 0.0 {
            let x = (-(c1 + c4 * y) / (2.0 * c3)).clamp(x0, x1);
            best = best.min(q.eval(x, y));
        }
    }
    // Interior stationary point: [2 c3, c4; c4, 2 c5] (x, y) = -(c1, c2).
    let det = 4.0 * c3 * c5 - c4 * c4;
    if det > 0.0 {
        let x = (c4 * c2 - 2.0 * c5 * c1) / det;
        let y = (c4 * c1 - 2.0 * c3 * c2) / det;
        if (x0..=x1).contains(&x) && (y0..=y1).contains(&y) {
            best = best.min(q.eval(x, y));
        }
    }
    best.max(0.0)
}

/// The start-centred bound of the backward searches: a lower bound `s(v)` of the least
/// weight from the start to cell `v`, consistent for every edge `u -> v`.
///
/// Levels: `phi(v)` is the octile norm of `v - start` in cells (`max + (sqrt 2 - 1) min`
/// of `|dx|, |dy|`); one move changes it by at most its length in cells (1 or `sqrt 2`),
/// `d_k / res`, by the triangle inequality of the norm. With `m(s)` the least `a_k(t)` over
/// every heading and every point with `phi >= s`, entering `v` weighs at least
/// `f(d_k a_k(t_v)) >= (d_k / res) rho(phi_v)`, `rho(s) = A res m(s) + B res^2 m(s)^2`
/// (using `d_k >= res`). `rho` is non-decreasing (the set shrinks as `s` grows), so with
/// `H(phi) = integral_0^phi rho_hat`, `rho_hat` the step function `rho(floor(s))` (below
/// `rho`), `H(phi_v) - H(phi_u) <= (phi_v - phi_u) rho(phi_v) <= w(u, v)`: consistent,
/// and `H(0) = 0` at the start. `H` is piecewise linear, read from a prefix table.
///
/// `m(s)` in closed form: `a_k(t) = c0 + b . t + t^T Q t` with `Q` PSD is at least
/// `g(r) = c0 - |b| r + lambda_min(Q) r^2` on the circle `|t| = r`, and `phi >= s` implies
/// `|t| >= cos(pi / 8) s res` (the octile ball's inradius), so `m(s) >= min over r >=
/// r_s of g(r) = g(max(r_s, |b| / (2 lambda_min)))`, clamped at 0 (0 if `lambda_min = 0`).
/// Exact along the 8 move directions for the isotropic `Sigma` of the paper.
///
/// Rounding: scaled by `1 - 1e-6` (see the module docs).
#[derive(Debug, Clone)]
pub(crate) struct StartBound {
    /// `least_a[j] = m(j)` for the current plan (per-plan, weight independent).
    least_a: Vec<f64>,
    levels: usize,
    res: f64,
    /// Per probe: `sums[j] = (prefix, slope)` with `prefix = SCALE * (rho(0) + ... +
    /// rho(j - 1))` and `slope = SCALE * rho(j)`, side by side so an evaluation reads one
    /// cache line, not two (the table is read once per newly reached cell, and the search's
    /// per-cell arrays evict it between reads).
    sums: Vec<(f64, f64)>,
    start: (u32, u32),
}

const INRADIUS: f64 = 0.923_879_532_511_286_7; // cos(pi / 8)
const OCTILE: f64 = std::f64::consts::SQRT_2 - 1.0;

impl StartBound {
    pub(crate) fn new(grid: &Grid) -> Self {
        let levels = (grid.width.max(grid.height) as f64 * std::f64::consts::SQRT_2).ceil() as usize + 2;
        Self {
            least_a: vec![0.0; levels],
            levels,
            res: grid.resolution_m,
            sums: vec![(0.0, 0.0); levels],
            start: (0, 0),
        }
    }

    /// Fills the per-plan table `m(j)` for a plan from `start`.
    pub(crate) fn prepare_plan(&mut self, grid: &Grid, model: &CostModel, start: u32) {
        self.start = grid.coords(start);
        self.res = grid.resolution_m;
        let (sx, sy) = self.start;
        let (w, h) = (grid.width, grid.height);
        let (dx, dy) = (sx.max(w - 1 - sx) as f64, sy.max(h - 1 - sy) as f64);
        let max_phi = dx.max(dy) + OCTILE * dx.min(dy);
        self.levels = (max_phi.floor() as usize + 2).min(self.least_a.len());
        // Per heading: c0, |b|, lambda_min(Q).
        let shapes: [(f64, f64, f64); 8] = std::array::from_fn(|k| {
            let [c0, c1, c2, c3, c4, c5] = model.quadratic(k).c;
            let half_tr = 0.5 * (c3 + c5);
            let disc = (0.25 * (c3 - c5) * (c3 - c5) + 0.25 * c4 * c4).sqrt();
            (c0, (c1 * c1 + c2 * c2).sqrt(), (half_tr - disc).max(0.0))
        });
        for j in 0..self.levels {
            let r_s = INRADIUS * j as f64 * self.res;
            let mut m = f64::INFINITY;
            for &(c0, b, l) in &shapes {
                let g = if l > 0.0 {
                    let r = r_s.max(b / (2.0 * l));
                    c0 - b * r + l * r * r
                } else if b == 0.0 {
                    c0
                } else {
                    0.0
                };
                m = m.min(g);
            }
            self.least_a[j] = m.max(0.0);
        }
    }

    /// Fills the per-probe sums for weights bounded below by `A c + B c^2`.
    pub(crate) fn prepare(&mut self, lower: (f64, f64)) {
        let (a, b) = lower;
        let res = self.res;
        let mut sum = 0.0;
        for j in 0..self.levels {
            let m = self.least_a[j];
            let rho = a * res * m + b * res * res * m * m;
            self.sums[j] = (SCALE * sum, SCALE * rho);
            sum += rho;
        }
    }

    /// Copies another probe's sums (no allocation: same grid, same lengths).
    pub(crate) fn copy_from(&mut self, other: &StartBound) {
        self.least_a.copy_from_slice(&other.least_a);
        self.sums.copy_from_slice(&other.sums);
        self.levels = other.levels;
        self.res = other.res;
        self.start = other.start;
    }

    /// The bound at cell `(x, y)`.
    #[inline(always)]
    pub(crate) fn eval(&self, x: u32, y: u32) -> f64 {
        let dx = x.abs_diff(self.start.0);
        let dy = y.abs_diff(self.start.1);
        let (hi, lo) = if dx > dy { (dx, dy) } else { (dy, dx) };
        let phi = hi as f64 + OCTILE * lo as f64;
        // `phi < 2^32`, and f64 -> u32 is one conversion instruction on x86-64 (f64 ->
        // usize is a branchy sequence).
        let j = (phi as u32 as usize).min(self.levels - 1);
        let (prefix, slope) = self.sums[j];
        prefix + (phi - j as f64) * slope
    }
}
