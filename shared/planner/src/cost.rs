//! The hyper-belief cost of a rover path (docs/model.md, "Pose belief and the hyper-belief
//! cost").
//!
//! A path is a sequence of 8-connected cells, start first. The grid edge that enters cell
//! `i` gives it its travel distance `d_i` (res or res * sqrt 2; the start cell gets 0) and
//! its heading; `t_i` is the cell's centre minus the start cell's centre. The per-cell
//! coefficient is `a_i = tr(W Ad(C_i) Sigma_unit Ad(C_i)^T)` and the terminal cost
//! `Omega = tr(W P0) + sum c_i m_i`, `c_i = d_i a_i`, is Gaussian with mean
//! `M = tr(W P0) + sum c_i mu_i` and variance
//!
//! `V = sum_i sum_j c_i c_j s_i s_j rho_ij + sum_i c_i^2 u_i^2`,
//!
//! the exact quadratic form over the path's cells under the belief's correlated errors
//! (`s` the correlated share of a cell's sd, `u^2 = var - s^2`, `rho` the Gaussian kernel of
//! length [`Correlation::length_m`]; see `wtm_belief`). The objective is its p-quantile
//! `J = M + z_p sqrt(V)`, a promise that `Omega <= J` with probability `p`.
//!
//! Two more measures are computed for every path:
//! - `V_plan = sum_i c_i^2 (s_i^2 kappa(d_i) + u_i^2)`, the additive approximation of `V`
//!   that the planners' graph searches optimise (`kappa(L) = 1 + 2 sum_k rho(k L)`, the
//!   correlation a cell shares with a straight run of cells spaced `L` on both sides of it:
//!   exact on such a run), and `J_plan = M + z_p sqrt(V_plan)`;
//! - the paper's own measure `J_paper = tr(W P0) + sum_i c_i (mu_i + z_p sqrt(var_i))`, the
//!   sum of per-cell quantiles (exact if every cell's error were the same draw).
//!
//! With correlation length 0 the cells are independent: `V = V_plan = sum c_i^2 var_i`.

use nalgebra::Matrix6;
use wtm_belief::{BeliefCell, Grid};
use wtm_geometry::{Mat6, TraceQuadratic};

/// The 8 grid moves `(dx, dy)`, counter-clockwise from east. Index `k` is the move's
/// direction id everywhere in the planner.
pub const MOVES: [(i32, i32); 8] = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)];

/// Whether move `k` is diagonal.
#[inline]
pub fn is_diagonal(k: usize) -> bool {
    k % 2 == 1
}

pub use wtm_common::{CORRELATION_REACH_LENGTHS, MAX_CORRELATION_REACH};

/// Why a cost model was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CostModelError {
    /// `p` not strictly between 0 and 1.
    #[error("quantile p = {0} must be strictly between 0 and 1")]
    BadQuantile(f64),
    /// A matrix has a non-finite entry or is not symmetric positive semi-definite.
    #[error("{name} must be a finite, symmetric, positive semi-definite 6x6 matrix")]
    BadMatrix {
        /// Which matrix.
        name: &'static str,
    },
    /// The correlation length is negative or not finite, or the resolution not positive.
    #[error(
        "correlation length {length_m} m on a grid of {resolution_m} m cells: the length must be finite \
         and >= 0, the resolution finite and > 0"
    )]
    BadCorrelation {
        /// The correlation length, metres.
        length_m: f64,
        /// The grid resolution, metres.
        resolution_m: f64,
    },
    /// A mid-traverse start's offset from the original start is not finite.
    #[error("offset ({x_m} m, {y_m} m) of a continued plan's start from the original start must be finite")]
    BadOffset {
        /// Offset along x, metres.
        x_m: f64,
        /// Offset along y, metres.
        y_m: f64,
    },
    /// The correlation reaches more cells than [`MAX_CORRELATION_REACH`].
    #[error(
        "correlation length {length_m} m reaches {reach} cells of {resolution_m} m (5 lengths), \
         more than the {max} the cost model supports"
    )]
    CorrelationTooLong {
        /// The correlation length, metres.
        length_m: f64,
        /// The grid resolution, metres.
        resolution_m: f64,
        /// Cells reached.
        reach: f64,
        /// [`MAX_CORRELATION_REACH`].
        max: usize,
    },
}

/// Mean, variances and quantiles of the terminal cost `Omega` of one path (module docs).
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PathCost {
    /// `M = tr(W P0) + sum c_i mu_i`.
    pub mean: f64,
    /// `V`, the exact quadratic form over the path's cells.
    pub var: f64,
    /// `V_plan`, the additive approximation the searches use.
    pub var_plan: f64,
    /// `J = M + z_p sqrt(V)`, the calibrated p-quantile.
    pub j: f64,
    /// `J_plan = M + z_p sqrt(V_plan)`, what the rover search minimises.
    pub j_plan: f64,
    /// `J_paper = tr(W P0) + sum c_i (mu_i + z_p sqrt(var_i))`, the paper's measure.
    pub paper_j: f64,
}

/// The additive part of a [`PathCost`]: everything but the exact `V`, in one pass over the
/// path. What the planners compare paths by.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct AdditiveCost {
    /// `M`.
    pub mean: f64,
    /// `V_plan`.
    pub var_plan: f64,
    /// `J_plan = M + z_p sqrt(V_plan)`.
    pub j_plan: f64,
    /// `J_paper`.
    pub paper_j: f64,
}

/// One position of a path for the exact variance: its cell and `c_i`, with the cell's
/// belief.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathTerm {
    /// Column.
    pub ix: u32,
    /// Row.
    pub iy: u32,
    /// `c_i = d_i a_i` (0 for the start).
    pub coef: f64,
    /// The cell's belief (its `var` and `corr_sd` are read).
    pub cell: BeliefCell,
}

/// The spatial correlation of the belief's errors: the Gaussian kernel
/// `rho(r) = exp(-r^2 / (2 l^2))` between cell centres, tabulated for one grid resolution.
///
/// On the grid `rho` factors by axis, `rho(dx, dy) = t[|dx|] t[|dy|]` with
/// `t[k] = exp(-(k res)^2 / (2 l^2))`, so the exact variance needs no `exp` per pair. Pairs
/// more than `reach = ceil(5 l / res)` cells apart along an axis are left out.
#[derive(Debug, Clone, PartialEq)]
pub struct Correlation {
    length_m: f64,
    resolution_m: f64,
    /// `t[k]` for `k = 0..=reach`.
    taps: Vec<f64>,
    /// `kappa - 1` for an orthogonal step (`L = res`) and a diagonal one (`L = res sqrt 2`).
    kappa_extra: [f64; 2],
}

impl Correlation {
    /// Independent cells (`l = 0`): `rho_ij = delta_ij`.
    pub fn independent() -> Self {
        Self { length_m: 0.0, resolution_m: 0.0, taps: vec![1.0], kappa_extra: [0.0; 2] }
    }

    /// The kernel of length `length_m` on cells of `resolution_m`.
    pub fn new(length_m: f64, resolution_m: f64) -> Result<Self, CostModelError> {
        if !(length_m.is_finite() && length_m >= 0.0 && resolution_m.is_finite() && resolution_m > 0.0) {
            return Err(CostModelError::BadCorrelation { length_m, resolution_m });
        }
        if length_m == 0.0 {
            return Ok(Self { resolution_m, ..Self::independent() });
        }
        let reach = (CORRELATION_REACH_LENGTHS * length_m / resolution_m).ceil();
        if reach > MAX_CORRELATION_REACH as f64 {
            return Err(CostModelError::CorrelationTooLong {
                length_m,
                resolution_m,
                reach,
                max: MAX_CORRELATION_REACH,
            });
        }
        let r = resolution_m / length_m;
        let taps: Vec<f64> = (0..=reach as usize).map(|k| (-0.5 * (k as f64 * r).powi(2)).exp()).collect();
        // kappa(L) - 1 = 2 sum_{k = 1..reach} rho(k L); rho(k res sqrt 2) = t[k]^2.
        let orthogonal = 2.0 * taps[1..].iter().sum::<f64>();
        let diagonal = 2.0 * taps[1..].iter().map(|t| t * t).sum::<f64>();
        Ok(Self { length_m, resolution_m, taps, kappa_extra: [orthogonal, diagonal] })
    }

    /// The correlation length `l`, metres (0: independent cells).
    pub fn length_m(&self) -> f64 {
        self.length_m
    }

    /// The grid resolution the kernel is tabulated for, metres (0 when independent).
    pub fn resolution_m(&self) -> f64 {
        self.resolution_m
    }

    /// Whether cells are independent (`l = 0`).
    pub fn is_independent(&self) -> bool {
        self.length_m == 0.0
    }

    /// Cells along an axis within which pairs are summed.
    pub fn reach(&self) -> usize {
        self.taps.len() - 1
    }

    /// `rho` between two cells `dx`, `dy` cells apart (0 beyond the reach).
    #[inline]
    pub fn rho(&self, dx: u32, dy: u32) -> f64 {
        match (self.taps.get(dx as usize), self.taps.get(dy as usize)) {
            (Some(a), Some(b)) => a * b,
            _ => 0.0,
        }
    }

    /// `kappa(d) - 1` of a cell entered by move `k`: 0 for independent cells.
    #[inline]
    pub fn kappa_extra(&self, k: usize) -> f64 {
        self.kappa_extra[k & 1]
    }

    /// `kappa - 1` for orthogonal and diagonal moves.
    #[inline]
    pub fn kappa_extras(&self) -> [f64; 2] {
        self.kappa_extra
    }
}

/// The cost model: `Sigma_unit`, `W`, `P0`, `p` and the belief's correlation, with the
/// per-heading quadratics of `a`.
#[derive(Debug, Clone, PartialEq)]
pub struct CostModel {
    quantile_p: f64,
    z_p: f64,
    sigma_unit: Mat6,
    weight: Mat6,
    p0: Mat6,
    trace_wp0: f64,
    /// `a(t)` for each of the 8 move headings.
    quadratics: [TraceQuadratic; 8],
    correlation: Correlation,
}

fn check_psd(m: &Mat6, name: &'static str) -> Result<(), CostModelError> {
    let finite = m.iter().all(|v| v.is_finite());
    let symmetric = (m - m.transpose()).abs().max() <= 1e-12 * m.abs().max().max(1.0);
    if !finite || !symmetric {
        return Err(CostModelError::BadMatrix { name });
    }
    let min_eig = m.symmetric_eigenvalues().min();
    if min_eig < -1e-12 * m.abs().max().max(1.0) {
        return Err(CostModelError::BadMatrix { name });
    }
    Ok(())
}

impl CostModel {
    /// Builds the model with independent cells (see [`with_correlation`](Self::with_correlation)).
    /// `weight` is `W` (identity: the paper's trace).
    pub fn new(quantile_p: f64, sigma_unit: Mat6, weight: Mat6, p0: Mat6) -> Result<Self, CostModelError> {
        if !(quantile_p > 0.0 && quantile_p < 1.0) {
            return Err(CostModelError::BadQuantile(quantile_p));
        }
        check_psd(&sigma_unit, "sigma_unit")?;
        check_psd(&weight, "weight")?;
        check_psd(&p0, "p0")?;
        let quadratics = std::array::from_fn(|k| {
            let (dx, dy) = MOVES[k];
            TraceQuadratic::new((dy as f64).atan2(dx as f64), &weight, &sigma_unit)
        });
        Ok(Self {
            quantile_p,
            z_p: normal_quantile(quantile_p),
            sigma_unit,
            weight,
            p0,
            trace_wp0: (weight * p0).trace(),
            quadratics,
            correlation: Correlation::independent(),
        })
    }

    /// The same model with the belief's errors correlated over `length_m` metres (the
    /// kernel tabulated for cells of `resolution_m`, the grid's). `length_m = 0` gives
    /// independent cells.
    pub fn with_correlation(mut self, length_m: f64, resolution_m: f64) -> Result<Self, CostModelError> {
        self.correlation = Correlation::new(length_m, resolution_m)?;
        Ok(self)
    }

    /// The same model for a plan that starts mid-traverse: at a cell whose centre lies
    /// `offset_m = (ox, oy)` metres from the centre of the traverse's original start cell,
    /// with the pose covariance `p_now` accumulated on the way there.
    ///
    /// The pose frame stays the original start's, so a cell's coefficient is still
    /// `a(t + o)` with `t` measured from the plan's first cell, as every planner measures
    /// it. Each heading's quadratic is shifted, `q'(t) = q(t + o)`, which is again a
    /// quadratic: `c0' = q(o)`, `c_x' = c_x + 2 c_xx ox + c_xy oy`,
    /// `c_y' = c_y + c_xy ox + 2 c_yy oy`, the quadratic terms unchanged (so `q'` stays
    /// convex and non-negative, and the rover planner's bounds, built from the quadratics,
    /// stay valid). `P0` becomes `p_now`. Everything else (p, `Sigma_unit`, W, the
    /// correlation) is kept. A path planned with the result, appended to the path driven so
    /// far, has the cost of the whole traverse.
    pub fn continued_from(&self, offset_m: (f64, f64), p_now: Mat6) -> Result<Self, CostModelError> {
        let (ox, oy) = offset_m;
        if !(ox.is_finite() && oy.is_finite()) {
            return Err(CostModelError::BadOffset { x_m: ox, y_m: oy });
        }
        check_psd(&p_now, "p0")?;
        let quadratics = self.quadratics.map(|q| {
            let [_, c1, c2, c3, c4, c5] = q.c;
            TraceQuadratic {
                c: [q.eval(ox, oy), c1 + 2.0 * c3 * ox + c4 * oy, c2 + c4 * ox + 2.0 * c5 * oy, c3, c4, c5],
            }
        });
        Ok(Self { p0: p_now, trace_wp0: (self.weight * p_now).trace(), quadratics, ..self.clone() })
    }

    /// The quantile `p`.
    pub fn quantile_p(&self) -> f64 {
        self.quantile_p
    }
    /// `z_p = Phi^{-1}(p)` of the standard normal.
    pub fn z_p(&self) -> f64 {
        self.z_p
    }
    /// `Sigma_unit`.
    pub fn sigma_unit(&self) -> &Matrix6<f64> {
        &self.sigma_unit
    }
    /// `W`.
    pub fn weight(&self) -> &Matrix6<f64> {
        &self.weight
    }
    /// `P0`.
    pub fn p0(&self) -> &Matrix6<f64> {
        &self.p0
    }
    /// `tr(W P0)`, the cost of not moving.
    pub fn trace_wp0(&self) -> f64 {
        self.trace_wp0
    }
    /// The quadratic `a(t)` for move heading `k` (see [`MOVES`]).
    pub fn quadratic(&self, k: usize) -> &TraceQuadratic {
        &self.quadratics[k]
    }
    /// The belief's spatial correlation.
    pub fn correlation(&self) -> &Correlation {
        &self.correlation
    }

    /// `J = M + z_p sqrt(V)`.
    #[inline]
    pub fn quantile(&self, mean: f64, var: f64) -> f64 {
        mean + self.z_p * var.max(0.0).sqrt()
    }

    /// `d a` of a cell entered by move `k`, at offset `(tx, ty)` metres from the start
    /// cell's centre, on a grid of resolution `res`.
    #[inline]
    pub fn step_coefficient(&self, k: usize, tx: f64, ty: f64, res: f64) -> f64 {
        let d = if is_diagonal(k) { res * std::f64::consts::SQRT_2 } else { res };
        d * self.quadratics[k].eval(tx, ty)
    }

    /// The planning variance of a cell entered by move `k`: `s^2 kappa(d) + u^2`, written
    /// `var + s^2 (kappa(d) - 1)` so that independent cells give `var` exactly.
    #[inline]
    pub fn plan_var(&self, cell: BeliefCell, k: usize) -> f64 {
        let s = cell.corr_sd as f64;
        cell.var as f64 + s * s * self.correlation.kappa_extra(k)
    }

    /// Calls `f(cell index, move k, d_i a_i)` for every cell of a path after the start, in
    /// order.
    ///
    /// Consecutive cells must be 8-neighbours; returns `Err(position)` of the first step
    /// that is not.
    pub fn for_each_move(
        &self,
        grid: &Grid,
        path: &[u32],
        mut f: impl FnMut(u32, usize, f64),
    ) -> Result<(), usize> {
        let Some(&start) = path.first() else { return Ok(()) };
        let (sx, sy) = grid.coords(start);
        let res = grid.resolution_m;
        for (pos, w) in path.windows(2).enumerate() {
            let k = step_move(grid, w[0], w[1]).ok_or(pos + 1)?;
            let (bx, by) = grid.coords(w[1]);
            let tx = (bx as f64 - sx as f64) * res;
            let ty = (by as f64 - sy as f64) * res;
            f(w[1], k, self.step_coefficient(k, tx, ty, res));
        }
        Ok(())
    }

    /// Calls `f(cell index, d_i a_i)` for every cell of a path after the start, in order
    /// (see [`for_each_move`](Self::for_each_move)).
    pub fn for_each_step(&self, grid: &Grid, path: &[u32], mut f: impl FnMut(u32, f64)) -> Result<(), usize> {
        self.for_each_move(grid, path, |i, _, c| f(i, c))
    }

    /// `M`, `V_plan`, `J_plan` and `J_paper` of a path, in one pass.
    ///
    /// Returns `Err(position)` of the first step that is not an 8-neighbour move.
    pub fn evaluate_additive(
        &self,
        grid: &Grid,
        cells: &[BeliefCell],
        path: &[u32],
    ) -> Result<AdditiveCost, usize> {
        let (mut mean, mut var_plan, mut paper) = (self.trace_wp0, 0.0, self.trace_wp0);
        let z = self.z_p;
        self.for_each_move(grid, path, |i, k, c| {
            let cell = cells[i as usize];
            mean += c * cell.mean as f64;
            var_plan += c * c * self.plan_var(cell, k);
            paper += c * (cell.mean as f64 + z * (cell.var as f64).sqrt());
        })?;
        Ok(AdditiveCost { mean, var_plan, j_plan: self.quantile(mean, var_plan), paper_j: paper })
    }

    /// The exact `V` of a path (module docs). For independent cells on a path that visits no
    /// cell twice it is `V_plan`, bit for bit.
    ///
    /// Returns `Err(position)` of the first step that is not an 8-neighbour move.
    pub fn path_variance(&self, grid: &Grid, cells: &[BeliefCell], path: &[u32]) -> Result<f64, usize> {
        if let Some(pos) = (1..path.len()).find(|&p| step_move(grid, path[p - 1], path[p]).is_none()) {
            return Err(pos);
        }
        let Some(&start) = path.first() else { return Ok(0.0) };
        let (sx, sy) = grid.coords(start);
        let res = grid.resolution_m;
        let term = |p: usize| {
            let (ix, iy) = grid.coords(path[p]);
            let coef = if p == 0 {
                0.0
            } else {
                // Checked above: every step is a move.
                let k = step_move(grid, path[p - 1], path[p]).unwrap_or(0);
                self.step_coefficient(k, (ix as f64 - sx as f64) * res, (iy as f64 - sy as f64) * res, res)
            };
            PathTerm { ix, iy, coef, cell: cells[path[p] as usize] }
        };
        Ok(self.correlated_variance(grid.resolution_m, path.len(), |p| grid.coords(path[p]), term))
    }

    /// `M`, `V`, `V_plan` and the three quantiles of a path, evaluated from the definitions.
    ///
    /// Returns `Err(position)` of the first step that is not an 8-neighbour move.
    pub fn evaluate_path(&self, grid: &Grid, cells: &[BeliefCell], path: &[u32]) -> Result<PathCost, usize> {
        let additive = self.evaluate_additive(grid, cells, path)?;
        Ok(self.with_exact_variance(additive, self.path_variance(grid, cells, path)?))
    }

    /// The full cost from the additive part and the exact `V`.
    #[inline]
    pub fn with_exact_variance(&self, a: AdditiveCost, var: f64) -> PathCost {
        PathCost {
            mean: a.mean,
            var,
            var_plan: a.var_plan,
            j: self.quantile(a.mean, var),
            j_plan: a.j_plan,
            paper_j: a.paper_j,
        }
    }

    /// The exact quadratic form `V = sum_i sum_j c_i c_j s_i s_j rho_ij + sum_i c_i^2 u_i^2`
    /// over `n` path positions, on a grid of resolution `res`. `coords(p)` is position
    /// `p`'s cell and `term(p)` its coefficient and belief (called only for positions
    /// within reach of another). A cell visited twice is one cell: its independent noise
    /// counts in both visits' cross term too.
    ///
    /// Each position's own term is `c_i^2 var_i` and the pairs' terms are added after it,
    /// so for independent cells on a path that visits no cell twice the sum is `V_plan`'s,
    /// in the same order, bit for bit.
    ///
    /// Allocation-free and `O(n (reach + log n))` for a path that does not wind back on
    /// itself: along a path each step changes the Chebyshev distance to a fixed cell by at
    /// most one, so from a position `D` cells away (`D > reach`) the next `D - reach - 1`
    /// positions are out of reach too and are skipped.
    ///
    /// The kernel is tabulated for [`Correlation::resolution_m`]; on a grid of another
    /// resolution each `rho` is computed directly (slower, same values).
    pub fn correlated_variance(
        &self,
        res: f64,
        n: usize,
        coords: impl Fn(usize) -> (u32, u32),
        term: impl Fn(usize) -> PathTerm,
    ) -> f64 {
        let corr = &self.correlation;
        let independent = corr.is_independent();
        let tabulated = independent || res == corr.resolution_m;
        let inv = if independent { 0.0 } else { res / corr.length_m };
        let reach = if tabulated {
            corr.reach() as u32
        } else {
            (CORRELATION_REACH_LENGTHS / inv).ceil().min(u32::MAX as f64) as u32
        };
        let rho = |dx: u32, dy: u32| {
            if tabulated {
                corr.rho(dx, dy)
            } else {
                (-0.5 * ((dx as f64 * inv).powi(2) + (dy as f64 * inv).powi(2))).exp()
            }
        };
        let mut var = 0.0;
        for i in 0..n {
            let ti = term(i);
            if ti.coef == 0.0 {
                continue;
            }
            var += ti.coef * ti.coef * ti.cell.var as f64;
            let (ai, ui) = (ti.coef * ti.cell.corr_sd as f64, ti.coef * ti.cell.independent_var().sqrt());
            let mut cross = 0.0;
            let mut j = i + 1;
            while j < n {
                let (jx, jy) = coords(j);
                let (dx, dy) = (jx.abs_diff(ti.ix), jy.abs_diff(ti.iy));
                let d = dx.max(dy);
                if d > reach {
                    j += (d - reach) as usize;
                    continue;
                }
                let tj = term(j);
                cross += ai * tj.coef * tj.cell.corr_sd as f64 * rho(dx, dy);
                if d == 0 {
                    cross += ui * tj.coef * tj.cell.independent_var().sqrt();
                }
                j += 1;
            }
            if cross != 0.0 {
                var += 2.0 * cross;
            }
        }
        var
    }
}

/// The move `k` from cell `a` to cell `b`, if they are 8-neighbours.
#[inline]
pub fn step_move(grid: &Grid, a: u32, b: u32) -> Option<usize> {
    let (ax, ay) = grid.coords(a);
    let (bx, by) = grid.coords(b);
    let (dx, dy) = (bx as i64 - ax as i64, by as i64 - ay as i64);
    MOVES.iter().position(|&(mx, my)| mx as i64 == dx && my as i64 == dy)
}

/// The standard normal quantile `Phi^{-1}(p)`, `0 < p < 1` (Wichura's AS 241, about 1e-16
/// relative accuracy).
pub fn normal_quantile(p: f64) -> f64 {
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        return q * poly(&A, r) / poly(&B, r);
    }
    let r = if q < 0.0 { p } else { 1.0 - p };
    let r = (-r.ln()).sqrt();
    let x = if r <= 5.0 {
        let r = r - 1.6;
        poly(&C, r) / poly(&D, r)
    } else {
        let r = r - 5.0;
        poly(&E, r) / poly(&F, r)
    };
    if q < 0.0 { -x } else { x }
}

fn poly(c: &[f64; 8], x: f64) -> f64 {
    c.iter().rev().fold(0.0, |acc, &k| acc * x + k)
}

#[allow(clippy::excessive_precision)] // AS 241's published coefficients, as printed
const A: [f64; 8] = [
    3.387_132_872_796_366_5,
    133.141_667_891_784_38,
    1_971.590_950_306_551_3,
    13_731.693_765_509_461,
    45_921.953_931_549_87,
    67_265.770_927_008_7,
    33_430.575_583_588_13,
    2_509.080_928_730_122_7,
];
#[allow(clippy::excessive_precision)] // AS 241's published coefficients, as printed
const B: [f64; 8] = [
    1.0,
    42.313_330_701_600_91,
    687.187_007_492_057_9,
    5_394.196_021_424_751,
    21_213.794_301_586_597,
    39_307.895_800_092_71,
    28_729.085_735_721_943,
    5_226.495_278_852_545,
];
#[allow(clippy::excessive_precision)] // AS 241's published coefficients, as printed
const C: [f64; 8] = [
    1.423_437_110_749_683_5,
    4.630_337_846_156_546,
    5.769_497_221_460_691,
    3.647_848_324_763_204_5,
    1.270_458_252_452_368_4,
    0.241_780_725_177_450_6,
    0.022_723_844_989_269_184,
    7.745_450_142_783_414e-4,
];
#[allow(clippy::excessive_precision)] // AS 241's published coefficients, as printed
const D: [f64; 8] = [
    1.0,
    2.053_191_626_637_759,
    1.676_384_830_183_803_8,
    0.689_767_334_985_1,
    0.148_103_976_427_480_08,
    0.015_198_666_563_616_457,
    5.475_938_084_995_345e-4,
    1.050_750_071_644_416_9e-9,
];
#[allow(clippy::excessive_precision)] // AS 241's published coefficients, as printed
const E: [f64; 8] = [
    6.657_904_643_501_103,
    5.463_784_911_164_114,
    1.784_826_539_917_291_3,
    0.296_560_571_828_504_9,
    0.026_532_189_526_576_124,
    0.001_242_660_947_388_078_4,
    2.711_555_568_743_487_6e-5,
    2.010_334_399_292_288_1e-7,
];
#[allow(clippy::excessive_precision)] // AS 241's published coefficients, as printed
const F: [f64; 8] = [
    1.0,
    0.599_832_206_555_888,
    0.136_929_880_922_735_8,
    0.014_875_361_290_850_615,
    7.868_691_311_456_133e-4,
    1.846_318_317_510_054_8e-5,
    1.421_511_758_316_446e-7,
    2.043_131_389_481_307_5e-15,
];

#[cfg(test)]
mod tests {
    use super::*;
    use wtm_geometry::{Pose, transport_covariance};

    #[test]
    fn normal_quantile_known_values() {
        for (p, z) in [
            (0.5, 0.0),
            (0.95, 1.644_853_626_951_472_2),
            (0.975, 1.959_963_984_540_054),
            (0.99, 2.326_347_874_040_841),
            (0.05, -1.644_853_626_951_472_2),
            (1e-10, -6.361_340_902_404_056),
        ] {
            assert!((normal_quantile(p) - z).abs() < 1e-12 * z.abs().max(1.0), "p {p}");
        }
    }

    fn model() -> CostModel {
        let mut s = Mat6::zeros();
        for i in 0..3 {
            s[(i, i)] = 1e-4;
            s[(i + 3, i + 3)] = 1e-6;
        }
        CostModel::new(0.95, s, Mat6::identity(), Mat6::identity() * 1e-3).expect("valid")
    }

    /// M, V, J of a path against a direct evaluation: 6x6 adjoint products per cell.
    #[test]
    fn path_cost_matches_direct_adjoint_evaluation() {
        let m = model();
        let grid = Grid::new(10, 10, 0.5).expect("valid");
        let cells: Vec<BeliefCell> = (0..100)
            .map(|i| BeliefCell::prior(0.5 + (i % 7) as f32 * 0.3, 0.01 + (i % 5) as f32 * 0.05))
            .collect();
        let path: Vec<u32> = [(2, 2), (3, 3), (4, 3), (4, 4), (3, 5), (2, 5), (1, 4), (1, 3)]
            .iter()
            .map(|&(x, y)| grid.index(x, y))
            .collect();
        let got = m.evaluate_path(&grid, &cells, &path).expect("8-connected");
        let (sx, sy) = grid.centre_of(path[0]);
        let (mut mean, mut var, mut paper) =
            ((m.weight() * m.p0()).trace(), 0.0, (m.weight() * m.p0()).trace());
        for w in path.windows(2) {
            let (ax, ay) = grid.centre_of(w[0]);
            let (bx, by) = grid.centre_of(w[1]);
            let d = ((bx - ax).powi(2) + (by - ay).powi(2)).sqrt();
            let pose = Pose::planar(bx - sx, by - sy, (by - ay).atan2(bx - ax));
            let a = (m.weight() * transport_covariance(&pose, m.sigma_unit())).trace();
            let c = cells[w[1] as usize];
            mean += d * a * c.mean as f64;
            var += (d * a).powi(2) * c.var as f64;
            paper += d * a * (c.mean as f64 + 1.644_853_626_951_472_2 * (c.var as f64).sqrt());
        }
        assert!((got.mean - mean).abs() < 1e-12 * mean);
        assert!((got.var - var).abs() < 1e-12 * var);
        // Independent cells: the planning variance is the exact one, bit for bit.
        assert_eq!(got.var.to_bits(), got.var_plan.to_bits());
        assert_eq!(got.j.to_bits(), got.j_plan.to_bits());
        assert!((got.paper_j - paper).abs() < 1e-12 * paper);
        assert!((got.j - (mean + 1.644_853_626_951_472_2 * var.sqrt())).abs() < 1e-12 * got.j);
        // A single-cell path costs tr(W P0) with no variance.
        let still = m.evaluate_path(&grid, &cells, &path[..1]).expect("trivial");
        assert_eq!((still.mean, still.var), (m.trace_wp0(), 0.0));
        // A jump is refused with its position.
        assert_eq!(m.evaluate_path(&grid, &cells, &[0, 5]), Err(1));
    }

    /// A path's cells with random beliefs whose correlated share is anything from 0 to
    /// the whole sd.
    fn random_cells(grid: &Grid, seed: u64) -> Vec<BeliefCell> {
        let mut state = seed;
        let mut next = move || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        (0..grid.cells())
            .map(|_| {
                let var = 0.01 + next();
                BeliefCell {
                    mean: 0.2 + 2.0 * next() as f32,
                    var: var as f32,
                    corr_sd: (var.sqrt() * next()) as f32,
                }
            })
            .collect()
    }

    /// The exact `V` against a brute-force double sum over every pair of path positions,
    /// with `rho` from `exp` and no reach: paths that wind, turn back along themselves and
    /// revisit a cell, for several correlation lengths. The skipped pairs (beyond 5 l) may
    /// differ by `rho(5 l) < 4e-6` of a pair's weight.
    #[test]
    fn exact_variance_matches_brute_force() {
        let grid = Grid::new(40, 30, 0.25).expect("valid");
        let cells = random_cells(&grid, 7);
        let winding: Vec<(u32, u32)> = (0..25)
            .map(|i| (2 + i, 3))
            .chain((0..12).map(|i| (26, 4 + i)))
            .chain((0..20).map(|i| (25 - i, 16 + i / 3)))
            // back down the first leg's row, beside it, then onto it: a revisit
            .chain((0..10).map(|i| (6 + i % 2, 21 - 2 * i)))
            .collect();
        let mut path: Vec<u32> = Vec::new();
        for &(x, y) in &winding {
            // Fill the gaps with single moves so the path stays 8-connected.
            if let Some(&last) = path.last() {
                let (mut cx, mut cy) = grid.coords(last);
                while (cx, cy) != (x, y) {
                    cx = (cx as i64 + (x as i64 - cx as i64).signum()) as u32;
                    cy = (cy as i64 + (y as i64 - cy as i64).signum()) as u32;
                    path.push(grid.index(cx, cy));
                }
            } else {
                path.push(grid.index(x, y));
            }
        }
        let mut seen = std::collections::HashSet::new();
        assert!(path.iter().any(|c| !seen.insert(*c)), "the test path must revisit a cell");
        for l in [0.0, 0.1, 0.4, 1.0, 3.0] {
            let m = model().with_correlation(l, grid.resolution_m).expect("valid");
            let got = m.evaluate_path(&grid, &cells, &path).expect("connected");
            // Brute force: Cov(e_a, e_b) = s_a s_b rho_ab + [a == b] u_a^2 over positions.
            let mut coefs = vec![0.0];
            m.for_each_step(&grid, &path, |_, c| coefs.push(c)).expect("connected");
            let mut brute = 0.0;
            for (p, &a) in path.iter().enumerate() {
                for (q, &b) in path.iter().enumerate() {
                    let (ca, cb) = (cells[a as usize], cells[b as usize]);
                    let (ax, ay) = grid.centre_of(a);
                    let (bx, by) = grid.centre_of(b);
                    let r2 = (ax - bx).powi(2) + (ay - by).powi(2);
                    let rho = if l == 0.0 { (a == b) as u8 as f64 } else { (-r2 / (2.0 * l * l)).exp() };
                    let mut cov = ca.corr_sd as f64 * cb.corr_sd as f64 * rho;
                    if a == b {
                        cov += ca.independent_var();
                    }
                    brute += coefs[p] * coefs[q] * cov;
                }
            }
            let tol = if l == 0.0 { 1e-12 } else { 1e-5 };
            assert!((got.var - brute).abs() <= tol * brute, "l = {l}: V {} vs brute force {brute}", got.var);
            assert!((got.j - m.quantile(got.mean, brute)).abs() <= tol * got.j);
        }
    }

    /// `V_plan` is exact on a straight run of cells with a constant `c s`, away from the
    /// run's ends: lengthening an orthogonal or diagonal run by `n` interior cells adds
    /// `n c^2 (s^2 kappa + u^2)` to the exact `V`, as it does to `V_plan`.
    #[test]
    fn plan_variance_is_exact_on_straight_runs() {
        let res = 0.2;
        let cell = BeliefCell { mean: 1.0, var: 0.3, corr_sd: 0.45 };
        for l in [0.15, 0.5, 1.5] {
            let m = model().with_correlation(l, res).expect("valid");
            for (k, step) in [(0usize, (1u32, 0u32)), (1, (1, 1))] {
                let coords = |p: usize| (5 + step.0 * p as u32, 5 + step.1 * p as u32);
                let term = |p: usize| {
                    let (ix, iy) = coords(p);
                    PathTerm { ix, iy, coef: 0.7, cell }
                };
                let v = |n: usize| m.correlated_variance(res, n, coords, term);
                let per_cell = 0.7f64 * 0.7 * m.plan_var(cell, k);
                let n = 400;
                let grown = v(2 * n) - v(n);
                assert!(
                    (grown - n as f64 * per_cell).abs() <= 1e-9 * grown,
                    "l = {l}, move {k}: V grew by {grown}, V_plan by {}",
                    n as f64 * per_cell
                );
                // And a correlated run's V is above the independent sum, far above it once
                // the kernel spans a few cells.
                let independent = n as f64 * 0.49 * cell.var as f64;
                let factor = if l >= 0.5 { 1.5 } else { 1.0 };
                assert!(v(n) > factor * independent, "l = {l}: V {} vs {independent}", v(n));
            }
        }
    }

    /// The kernel's table and `kappa` against their definitions, and bad lengths refused.
    #[test]
    fn correlation_kernel_matches_its_definition() {
        let c = Correlation::new(1.0, 0.2).expect("valid");
        assert_eq!(c.reach(), 25);
        for (dx, dy) in [(0u32, 0u32), (3, 4), (10, 0), (25, 25)] {
            let r2 = 0.04 * (dx * dx + dy * dy) as f64;
            assert!((c.rho(dx, dy) - (-r2 / 2.0).exp()).abs() < 1e-15);
        }
        assert_eq!(c.rho(26, 0), 0.0);
        let kappa =
            |step: f64| 1.0 + 2.0 * (1..=25).map(|k| (-(k as f64 * step).powi(2) / 2.0).exp()).sum::<f64>();
        assert!((1.0 + c.kappa_extra(0) - kappa(0.2)).abs() < 1e-12);
        assert!((1.0 + c.kappa_extra(1) - kappa(0.2 * std::f64::consts::SQRT_2)).abs() < 1e-12);
        // kappa(L) ~ sqrt(2 pi) l / L for L << l.
        assert!(((1.0 + c.kappa_extra(0)) / (2.0 * std::f64::consts::PI).sqrt() / 5.0 - 1.0).abs() < 1e-3);
        assert_eq!(Correlation::new(0.0, 0.2).expect("valid").kappa_extras(), [0.0, 0.0]);
        for (l, r) in [(-1.0, 0.2), (f64::NAN, 0.2), (1.0, 0.0), (f64::INFINITY, 0.2)] {
            assert!(Correlation::new(l, r).is_err(), "l {l}, res {r}");
        }
        assert!(matches!(Correlation::new(1000.0, 0.2), Err(CostModelError::CorrelationTooLong { .. })));
    }

    /// On a grid of another resolution than the table's, `rho` is computed directly: same
    /// `V` as a model tabulated for that grid.
    #[test]
    fn untabulated_resolution_gives_the_same_variance() {
        let grid = Grid::new(30, 30, 0.3).expect("valid");
        let cells = random_cells(&grid, 11);
        let path: Vec<u32> = (0..25).map(|i| grid.index(2 + i, 3 + i / 2)).collect();
        let tabulated = model().with_correlation(0.8, 0.3).expect("valid");
        let other = model().with_correlation(0.8, 0.2).expect("valid");
        let a = tabulated.path_variance(&grid, &cells, &path).expect("connected");
        let b = other.path_variance(&grid, &cells, &path).expect("connected");
        assert!((a - b).abs() <= 1e-12 * a, "{a} vs {b}");
    }

    #[test]
    fn bad_models_are_refused() {
        let s = Mat6::identity();
        assert!(CostModel::new(1.0, s, s, s).is_err());
        assert!(CostModel::new(0.0, s, s, s).is_err());
        assert!(CostModel::new(f64::NAN, s, s, s).is_err());
        assert!(CostModel::new(0.9, -s, s, s).is_err());
        let mut asym = s;
        asym[(0, 1)] = 0.5;
        assert!(CostModel::new(0.9, asym, s, s).is_err());
    }
}
