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

use wtm_belief::{BeliefCell, Grid};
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
    /// Per probe: the terrain lattice's potentials (see [`TerrainBlocks`]), scaled by
    /// `SCALE`, `(blocks_x + 1) x (blocks_y + 1)` block corners, row-major.
    potential: Vec<f64>,
    /// Corners per lattice row, `blocks_x + 1`.
    corners_x: usize,
    /// Whether this probe's bound includes the lattice ([`StartBound::prepare`]) or is the
    /// rings alone ([`StartBound::prepare_rings`]).
    lattice_on: bool,
}

const INRADIUS: f64 = 0.923_879_532_511_286_7; // cos(pi / 8)
const OCTILE: f64 = std::f64::consts::SQRT_2 - 1.0;

impl StartBound {
    pub(crate) fn new(grid: &Grid) -> Self {
        let levels = (grid.width.max(grid.height) as f64 * std::f64::consts::SQRT_2).ceil() as usize + 2;
        let (bx, by) = TerrainBlocks::blocks(grid);
        Self {
            least_a: vec![0.0; levels],
            levels,
            res: grid.resolution_m,
            sums: vec![(0.0, 0.0); levels],
            start: (0, 0),
            potential: vec![0.0; (bx + 1) * (by + 1)],
            corners_x: bx + 1,
            lattice_on: false,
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

    /// Fills the per-probe tables for weights bounded below by `A c + B c^2` over the
    /// whole grid (`lower`) and by `c (alpha + beta c)` with `(alpha, beta) =
    /// coefficients(least)` over each terrain block's neighbourhood, `least` the block's
    /// least mean and variance ([`TerrainBlocks`], prepared for this plan). `coefficients`
    /// must be non-decreasing in the mean and the variance (every weighting's is).
    pub(crate) fn prepare(
        &mut self,
        lower: (f64, f64),
        blocks: &mut TerrainBlocks,
        coefficients: impl Fn(BeliefCell) -> (f64, f64),
    ) {
        self.prepare_rings(lower);
        blocks.solve_lattice(self.res, coefficients, &mut self.potential);
        self.lattice_on = true;
    }

    /// Fills the per-probe tables of the ring bound alone (the terrain lattice off).
    ///
    /// For the hull's end probes: the forward hull probes read an end probe's exact
    /// weights where it settled a cell and `C - s(v)` elsewhere, so a tighter `s` both
    /// shrinks the exact region and lowers the rest. With the lattice on the end probes too,
    /// `wheretomap bench flight` counted 2.15e9 instructions in the hull search against
    /// 1.93e9 without it.
    pub(crate) fn prepare_rings(&mut self, lower: (f64, f64)) {
        self.lattice_on = false;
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
        // The hull's end probes, whose bounds are kept this way, run with the rings alone:
        // then the lattice's potentials are not read, and not copied.
        if other.lattice_on {
            self.potential.copy_from_slice(&other.potential);
        }
        self.corners_x = other.corners_x;
        self.lattice_on = other.lattice_on;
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
        let rings = prefix + (phi - j as f64) * slope;
        if self.lattice_on { rings.max(self.lattice(x, y)) } else { rings }
    }

    /// The terrain lattice's bound at cell `(x, y)`: the bilinear interpolation of its
    /// block's four corner potentials at the cell's centre.
    #[inline(always)]
    fn lattice(&self, x: u32, y: u32) -> f64 {
        let (bx, by) = ((x / BLOCK) as usize, (y / BLOCK) as usize);
        let fx = ((x % BLOCK) as f64 + 0.5) * (1.0 / BLOCK as f64);
        let fy = ((y % BLOCK) as f64 + 0.5) * (1.0 / BLOCK as f64);
        let p = by * self.corners_x + bx;
        let pot = &self.potential;
        let (p00, p10) = (pot[p], pot[p + 1]);
        let (p01, p11) = (pot[p + self.corners_x], pot[p + self.corners_x + 1]);
        let lo = p00 + fx * (p10 - p00);
        let hi = p01 + fx * (p11 - p01);
        lo + fy * (hi - lo)
    }

    /// The least step coefficient at octile level `phi` and beyond.
    fn least_a_at(&self, phi: f64) -> f64 {
        let j = (phi.max(0.0) as u32 as usize).min(self.levels - 1);
        self.least_a[j]
    }
}

/// Side of a terrain block, cells (a power of two, so the lattice lookup is shifts).
const BLOCK: u32 = 4;

/// The terrain lattice, the second start-centred bound of the backward searches. The ring
/// bound knows only the least belief value of the whole grid, so it prices every cell as
/// the cheapest bedrock; the lattice sees where the sand and rock fields are. On the
/// bench's 800 x 800 map the surrogate probe settles 157 377 cells with both bounds
/// against 248 687 with the rings alone (`wheretomap bench rover`).
///
/// **Construction.** The grid is cut into `B x B` blocks (`B` = [`BLOCK`]). Each block
/// `A` gets a density `kappa(A) = res m (alpha + res m beta)`: `(alpha, beta)` are the
/// weighting's coefficients of the least mean and the least variance over the passable
/// cells within one cell of `A`, and `m` is the ring table's least step coefficient
/// beyond the Euclidean distance from the start to those cells. The lattice of block
/// corners is searched (Dijkstra, 4-connected) from the start block's four corners, an
/// edge weighing `c B min(kappa)` of the (up to) two blocks beside it, `c = 1 / sqrt 2`.
/// The bound at a cell is the bilinear interpolation of its block's corner distances `D`
/// at the cell's centre.
///
/// **Consistent.** `D` is a shortest-path distance on an undirected graph, so the two
/// ends of a lattice edge differ by at most its weight. Inside block `A` the bilinear
/// interpolant's partial derivatives are weighted means of its edges' differences over
/// `B`, so `|dP/dx|` and `|dP/dy|` are at most `c kappa(A)`, and its derivative along a
/// move direction `e` is at most `c kappa(A) (|e_x| + |e_y|) <= kappa(A)` (equal on the
/// diagonals). The straight segment between the centres of a move `u -> v` lies in cells
/// `u` and `v`, so every block it crosses has `v` within one cell, and that block's
/// density is at most `v`'s least weight per cell of length: `res a_k(t_v) (alpha_v +
/// beta_v d_k a_k(t_v))`, since `a_k(t_v)` is at least `m` (the table is non-decreasing
/// in the radius and `v` is no nearer the start than the cells `m` was read for), the
/// coefficients are non-decreasing in the belief, and `d_k >= res`. Integrating along
/// the segment, `P(v) - P(u) <= (d_k / res)` times that, which is `w(u, v)`. `P = 0` at
/// the start (its block's corners are the sources), and the max of two consistent
/// bounds is consistent.
///
/// **Edge cases.** A block with no passable cell within one cell of it is never crossed,
/// so its density does not matter: it is infinite, and an edge between two such blocks is
/// left out. Corners the lattice search cannot reach belong only to such blocks or to
/// blocks no legal move joins to the start's side; they get `0` (a constant is
/// consistent among cells that no move joins to the rest).
///
/// **Cost.** Per plan, one pass over the belief; per probe, one Dijkstra over `(w / B +
/// 1) (h / B + 1)` corners (40 401 on 800 x 800). `B = 4` was measured best on the bench:
/// with `B = 2` the probe settles 131 232 cells but the lattice costs more than it
/// saves; with `B = 8` it settles 198 057.
#[derive(Debug, Clone)]
pub(crate) struct TerrainBlocks {
    blocks_x: usize,
    blocks_y: usize,
    /// Per plan, per block: the least mean and variance over the passable cells within one
    /// cell of it (`INFINITY` if there are none).
    least: Vec<BeliefCell>,
    /// Per plan, per block: a lower bound of the step coefficient over those cells.
    least_a: Vec<f64>,
    /// Per plan scratch: one cell row's least values per block.
    own: Vec<BeliefCell>,
    /// Per probe: each block's density `kappa`.
    density: Vec<f64>,
    /// The lattice search's heap, one `u128` per entry: the f64 distance's bits
    /// (order-preserving for distances >= 0) above the corner index, so entries compare in
    /// one integer comparison and in exact distance order. Capacity for every push it can
    /// make: each corner is expanded once (an entry is live only while its distance is the
    /// corner's), so at most four pushes per corner, plus the four sources.
    heap: std::collections::BinaryHeap<std::cmp::Reverse<u128>>,
    /// Per plan: the block of the start cell.
    start_block: (usize, usize),
}

impl TerrainBlocks {
    /// Blocks per row and per column of `grid`.
    fn blocks(grid: &Grid) -> (usize, usize) {
        (grid.width.div_ceil(BLOCK) as usize, grid.height.div_ceil(BLOCK) as usize)
    }

    pub(crate) fn new(grid: &Grid) -> Self {
        let (bx, by) = Self::blocks(grid);
        let n = bx * by;
        let inf = BeliefCell { mean: f32::INFINITY, var: f32::INFINITY };
        Self {
            blocks_x: bx,
            blocks_y: by,
            least: vec![inf; n],
            least_a: vec![0.0; n],
            own: vec![inf; bx],
            density: vec![0.0; n],
            heap: std::collections::BinaryHeap::with_capacity(4 * (bx + 1) * (by + 1) + 4),
            start_block: (0, 0),
        }
    }

    /// Per plan, first: forgets the last plan's least values (then [`add_row`](Self::add_row)
    /// for every row, then [`finish_plan`](Self::finish_plan)). The rows are fed by the
    /// planner's validation pass, so the belief is read from memory once per plan, not twice
    /// (on 800 x 800 a separate pass cost about as much as the validation itself, ~1 ms).
    pub(crate) fn begin_plan(&mut self) {
        self.least.fill(BeliefCell { mean: f32::INFINITY, var: f32::INFINITY });
    }

    /// Per plan: cell row `y` of the belief and the passability mask (`width` entries each).
    /// The values may still be invalid (the caller validates the same row and drops the
    /// plan, and with it these tables, if one is).
    #[inline]
    pub(crate) fn add_row(&mut self, y: usize, row: &[BeliefCell], mask: &[u8]) {
        let (bx, by) = (self.blocks_x, self.blocks_y);
        let inf = BeliefCell { mean: f32::INFINITY, var: f32::INFINITY };
        let w = row.len();
        let b = BLOCK as usize;
        let lo = |a: BeliefCell, b: BeliefCell| BeliefCell {
            // Selects, not f32::min, so the loops have no NaN branches.
            mean: if b.mean < a.mean { b.mean } else { a.mean },
            var: if b.var < a.var { b.var } else { a.var },
        };
        let row_ext = &mut self.own;
        let at = |x: usize| if mask[x] != 0 { row[x] } else { inf };
        // Per block of this row: the least values over its cells and the one cell beside
        // it on each side.
        for (i, (c, p)) in row.chunks(b).zip(mask.chunks(b)).enumerate() {
            let mut m = inf;
            for (c, &p) in c.iter().zip(p) {
                m = lo(m, if p != 0 { *c } else { inf });
            }
            if i > 0 {
                m = lo(m, at(i * b - 1));
            }
            if (i + 1) * b < w {
                m = lo(m, at((i + 1) * b));
            }
            row_ext[i] = m;
        }
        // The row belongs to its block row, and to the one above or below if it borders it.
        let own = y / b;
        let others = [
            Some(own),
            (y.is_multiple_of(b) && own > 0).then(|| own - 1),
            (y % b == b - 1 && own + 1 < by).then_some(own + 1),
        ];
        for r in others.into_iter().flatten() {
            for (l, &e) in self.least[r * bx..(r + 1) * bx].iter_mut().zip(row_ext.iter()) {
                *l = lo(*l, e);
            }
        }
    }

    /// Per plan, last: the blocks' step coefficients, for a plan whose ring tables `rings`
    /// are prepared ([`StartBound::prepare_plan`]), after every row was added.
    pub(crate) fn finish_plan(&mut self, grid: &Grid, rings: &StartBound) {
        let (bx, by) = (self.blocks_x, self.blocks_y);
        // The least step coefficient over the cells within one cell of the block, from the
        // start's offset to that rectangle.
        self.start_block = ((rings.start.0 / BLOCK) as usize, (rings.start.1 / BLOCK) as usize);
        let (sx, sy) = (rings.start.0 as i64, rings.start.1 as i64);
        let (w, h) = (grid.width as i64, grid.height as i64);
        let b = BLOCK as i64;
        for y in 0..by {
            let (y0, y1) = ((y as i64 * b - 1).max(0), ((y as i64 + 1) * b).min(h - 1));
            let dy = (y0 - sy).max(sy - y1).max(0) as f64;
            for x in 0..bx {
                let (x0, x1) = ((x as i64 * b - 1).max(0), ((x as i64 + 1) * b).min(w - 1));
                let dx = (x0 - sx).max(sx - x1).max(0) as f64;
                // Every point of the rectangle is at least `r` from the start, and level `j`
                // of the ring table holds the least coefficient beyond radius `INRADIUS j`.
                let r = (dx * dx + dy * dy).sqrt();
                self.least_a[y * bx + x] = rings.least_a_at(r / INRADIUS);
            }
        }
    }

    /// Per plan, all at once (tests): [`begin_plan`](Self::begin_plan), every row,
    /// [`finish_plan`](Self::finish_plan).
    #[cfg(test)]
    pub(crate) fn prepare_plan(
        &mut self,
        grid: &Grid,
        cells: &[BeliefCell],
        passable: &[u8],
        rings: &StartBound,
    ) {
        self.begin_plan();
        let w = grid.width as usize;
        for (y, (row, mask)) in cells.chunks_exact(w).zip(passable.chunks_exact(w)).enumerate() {
            self.add_row(y, row, mask);
        }
        self.finish_plan(grid, rings);
    }

    /// Per probe: the blocks' densities and the lattice search; writes the corner
    /// potentials (scaled by `SCALE`) into `potential`.
    fn solve_lattice(
        &mut self,
        res: f64,
        coefficients: impl Fn(BeliefCell) -> (f64, f64),
        potential: &mut [f64],
    ) {
        use std::cmp::Reverse;
        for ((d, &l), &a) in self.density.iter_mut().zip(&self.least).zip(&self.least_a) {
            *d = if l.mean.is_finite() {
                let (alpha, beta) = coefficients(l);
                res * a * (alpha + res * a * beta)
            } else {
                f64::INFINITY
            };
        }
        let (bx, by) = (self.blocks_x, self.blocks_y);
        let cx = bx + 1;
        potential.fill(f64::INFINITY);
        self.heap.clear();
        let density = &self.density;
        let block = |x: usize, y: usize| -> f64 {
            if x < bx && y < by { density[y * bx + x] } else { f64::INFINITY }
        };
        let edge = std::f64::consts::FRAC_1_SQRT_2 * BLOCK as f64;
        // An entry whose distance is not the corner's current one is stale.
        let entry = |d: f64, p: usize| (d.to_bits() as u128) << 32 | p as u128;
        let (sx, sy) = self.start_block;
        for (x, y) in [(sx, sy), (sx + 1, sy), (sx, sy + 1), (sx + 1, sy + 1)] {
            potential[y * cx + x] = 0.0;
            self.heap.push(Reverse(entry(0.0, y * cx + x)));
        }
        while let Some(Reverse(e)) = self.heap.pop() {
            let (p, d) = ((e & 0xffff_ffff) as usize, f64::from_bits((e >> 32) as u64));
            if d != potential[p] {
                continue;
            }
            let (x, y) = (p % cx, p / cx);
            // The blocks around corner (x, y): (x - 1, y - 1), (x, y - 1), (x - 1, y), (x, y)
            // (wrapping_sub makes "x - 1" of corner 0 out of range).
            let (xm, ym) = (x.wrapping_sub(1), y.wrapping_sub(1));
            let moves = [
                (x + 1 < cx, p + 1, block(x, ym).min(block(x, y))),
                (x > 0, p.wrapping_sub(1), block(xm, ym).min(block(xm, y))),
                (y < by, p + cx, block(xm, y).min(block(x, y))),
                (y > 0, p.wrapping_sub(cx), block(xm, ym).min(block(x, ym))),
            ];
            for (ok, q, k) in moves {
                if ok && k < f64::INFINITY {
                    let nd = d + edge * k;
                    if nd < potential[q] {
                        potential[q] = nd;
                        self.heap.push(Reverse(entry(nd, q)));
                    }
                }
            }
        }
        for p in potential.iter_mut() {
            *p = if *p < f64::INFINITY { SCALE * *p } else { 0.0 };
        }
    }
}
