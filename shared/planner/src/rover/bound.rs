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

use crate::cost::{CostModel, is_diagonal};

/// Safety factor against rounding (see the module docs).
const SCALE: f64 = 1.0 - 1e-6;

/// Least value of the convex quadratic `q` over the box `[x0, x1] x [y0, y1]` (metres).
///
/// The least value is at the interior stationary point, if there is one inside, or on an
/// edge, where the quadratic is a 1-D convex parabola minimised in closed form.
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

/// A ring bound around a centre cell: per-plan tables (least `d_k a_k` per Chebyshev box
/// around the centre, `t` always relative to the start). Sized for the grid once;
/// `prepare_plan` and [`RingSums::prepare`] only overwrite.
///
/// Two uses (see the module docs for the goal-centred proof):
/// - centred on the **goal**, `shift = 0`: a bound on the weight *to* the goal (the `j`-th
///   step before the goal enters the box of radius `j - 1`);
/// - centred on the **start**, `shift = 1`: a bound on the weight *from* the start, for the
///   backward searches. The `j`-th step of any path from the start enters a cell within
///   Chebyshev distance `j` of the start, so a cell at distance `n` needs at least
///   `G(n) = g(1) + ... + g(n)`. Consistency for an edge `u -> v` (the direction a backward
///   search relaxes): `n_v <= n_u + 1` and `v` lies in the box of radius `n_u + 1`, so
///   `G(n_v) <= G(n_u) + g(n_u + 1) <= G(n_u) + w(u, v)`.
#[derive(Debug, Clone)]
pub(crate) struct RingBound {
    /// `least_c[r * 8 + k]`: least `d_k a_k(t)` over the cells within Chebyshev radius `r`
    /// of the centre (the whole grid for the last ring).
    least_c: Vec<f64>,
    /// Number of rings in use for the current plan.
    rings: usize,
    centre: (u32, u32),
}

/// The per-probe sums of a [`RingBound`]: what [`RingSums::eval`] reads.
#[derive(Debug, Clone)]
pub(crate) struct RingSums {
    /// `prefix[n] = SCALE * (g(shift) + ... + g(n - 1 + shift))`.
    prefix: Vec<f64>,
    /// Least orthogonal and diagonal step weights over the grid (scaled).
    step_orth: f64,
    step_diag: f64,
    centre: (u32, u32),
}

impl RingBound {
    pub(crate) fn new(grid: &Grid) -> Self {
        let rings = grid.width.max(grid.height) as usize;
        Self { least_c: vec![0.0; rings * 8], rings, centre: (0, 0) }
    }

    /// Fills the ring tables around `centre` for a plan from `start` (independent of the
    /// probe's weights).
    pub(crate) fn prepare_plan(&mut self, grid: &Grid, model: &CostModel, start: u32, centre: u32) {
        let (w, h) = (grid.width as i64, grid.height as i64);
        let res = grid.resolution_m;
        let (sx, sy) = grid.coords(start);
        self.centre = grid.coords(centre);
        let (gx, gy) = self.centre;
        let (sx, sy, gx, gy) = (sx as i64, sy as i64, gx as i64, gy as i64);
        // Rings beyond the farthest corner are never needed: n = max Chebyshev distance.
        let max_r = (gx.max(w - 1 - gx)).max(gy.max(h - 1 - gy)) as usize;
        self.rings = max_r + 1;
        for r in 0..self.rings {
            let ri = r as i64;
            let (x0, x1) = ((gx - ri).max(0), (gx + ri).min(w - 1));
            let (y0, y1) = ((gy - ri).max(0), (gy + ri).min(h - 1));
            let t = |i: i64, s: i64| (i as f64 - s as f64) * res;
            for k in 0..8 {
                let d = if is_diagonal(k) { res * std::f64::consts::SQRT_2 } else { res };
                let a = box_min(model.quadratic(k), t(x0, sx), t(x1, sx), t(y0, sy), t(y1, sy));
                self.least_c[r * 8 + k] = d * a;
            }
        }
    }
}

impl RingSums {
    pub(crate) fn new(grid: &Grid) -> Self {
        let rings = grid.width.max(grid.height) as usize;
        Self { prefix: vec![0.0; rings + 1], step_orth: 0.0, step_diag: 0.0, centre: (0, 0) }
    }

    /// Fills the per-probe sums for weights bounded below by `A c + B c^2` (`shift` 0 for a
    /// goal-centred ring bound, 1 for a start-centred one).
    pub(crate) fn prepare(&mut self, ring: &RingBound, lower: (f64, f64), shift: usize) {
        let (a, b) = lower;
        let f = |c: f64| c * (a + b * c);
        let g = |r: usize| {
            let r = r.min(ring.rings - 1);
            ring.least_c[r * 8..r * 8 + 8].iter().fold(f64::INFINITY, |m, &c| m.min(f(c)))
        };
        let mut sum = 0.0;
        self.prefix[0] = 0.0;
        for n in 1..=ring.rings {
            sum += g(n - 1 + shift);
            self.prefix[n] = SCALE * sum;
        }
        let last = &ring.least_c[(ring.rings - 1) * 8..ring.rings * 8];
        let (mut o, mut d) = (f64::INFINITY, f64::INFINITY);
        for (k, &c) in last.iter().enumerate() {
            if is_diagonal(k) {
                d = d.min(f(c));
            } else {
                o = o.min(f(c));
            }
        }
        self.step_orth = SCALE * o;
        self.step_diag = SCALE * d;
        self.centre = ring.centre;
    }

    /// Copies another probe's sums (no allocation: same grid, same lengths).
    pub(crate) fn copy_from(&mut self, other: &RingSums) {
        self.prefix.copy_from_slice(&other.prefix);
        self.step_orth = other.step_orth;
        self.step_diag = other.step_diag;
        self.centre = other.centre;
    }

    /// The bound at cell `(x, y)`.
    #[inline(always)]
    pub(crate) fn eval(&self, x: u32, y: u32) -> f64 {
        let dx = x.abs_diff(self.centre.0);
        let dy = y.abs_diff(self.centre.1);
        let (hi, lo) = if dx > dy { (dx, dy) } else { (dy, dx) };
        let (hi_f, lo_f) = (hi as f64, lo as f64);
        let (o, d) = (self.step_orth, self.step_diag);
        let octile = (o * (hi_f + lo_f)).min(o * (hi_f - lo_f) + d * lo_f).min(d * hi_f);
        octile.max(self.prefix[hi as usize])
    }
}
