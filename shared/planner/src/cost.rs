//! The hyper-belief cost of a rover path (MODEL.md, "Pose belief and the hyper-belief cost").
//!
//! A path is a sequence of 8-connected cells, start first. The grid edge that enters cell
//! `i` gives it its travel distance `d_i` (res or res * sqrt 2; the start cell gets 0) and
//! its heading; `t_i` is the cell's centre minus the start cell's centre. The per-cell
//! coefficient is `a_i = tr(W Ad(C_i) Sigma_unit Ad(C_i)^T)` and the terminal cost
//! `Omega = tr(W P0) + sum d_i a_i m_i` is Gaussian with mean `M` and variance `V`;
//! the objective is its p-quantile `J = M + z_p sqrt(V)`.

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
}

/// Mean, variance and p-quantile of the terminal cost `Omega` of one path.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize, serde::Deserialize)]
pub struct PathCost {
    /// `M = tr(W P0) + sum d_i a_i mu_i`.
    pub mean: f64,
    /// `V = sum (d_i a_i)^2 var_i`.
    pub var: f64,
    /// `J = M + z_p sqrt(V)`.
    pub j: f64,
}

/// The cost model: `Sigma_unit`, `W`, `P0` and `p`, with the per-heading quadratics of `a`.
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
    /// Builds the model. `weight` is `W` (identity: the paper's trace).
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
        })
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

    /// Calls `f(cell index, d_i a_i)` for every cell of a path after the start, in order.
    ///
    /// Consecutive cells must be 8-neighbours; returns `Err(position)` of the first step
    /// that is not.
    pub fn for_each_step(&self, grid: &Grid, path: &[u32], mut f: impl FnMut(u32, f64)) -> Result<(), usize> {
        let Some(&start) = path.first() else { return Ok(()) };
        let (sx, sy) = grid.coords(start);
        let res = grid.resolution_m;
        for (pos, w) in path.windows(2).enumerate() {
            let (ax, ay) = grid.coords(w[0]);
            let (bx, by) = grid.coords(w[1]);
            let (dx, dy) = (bx as i64 - ax as i64, by as i64 - ay as i64);
            let k = MOVES.iter().position(|&(mx, my)| mx as i64 == dx && my as i64 == dy).ok_or(pos + 1)?;
            let tx = (bx as f64 - sx as f64) * res;
            let ty = (by as f64 - sy as f64) * res;
            f(w[1], self.step_coefficient(k, tx, ty, res));
        }
        Ok(())
    }

    /// `M`, `V` and `J` of a path on a belief, evaluated directly from the definition.
    ///
    /// Returns `Err(position)` of the first step that is not an 8-neighbour move.
    pub fn evaluate_path(&self, grid: &Grid, cells: &[BeliefCell], path: &[u32]) -> Result<PathCost, usize> {
        let (mut mean, mut var) = (self.trace_wp0, 0.0);
        self.for_each_step(grid, path, |i, da| {
            let c = cells[i as usize];
            mean += da * c.mean as f64;
            var += da * da * c.var as f64;
        })?;
        Ok(PathCost { mean, var, j: self.quantile(mean, var) })
    }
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
            .map(|i| BeliefCell { mean: 0.5 + (i % 7) as f32 * 0.3, var: 0.01 + (i % 5) as f32 * 0.05 })
            .collect();
        let path: Vec<u32> = [(2, 2), (3, 3), (4, 3), (4, 4), (3, 5), (2, 5), (1, 4), (1, 3)]
            .iter()
            .map(|&(x, y)| grid.index(x, y))
            .collect();
        let got = m.evaluate_path(&grid, &cells, &path).expect("8-connected");
        let (sx, sy) = grid.centre_of(path[0]);
        let (mut mean, mut var) = ((m.weight() * m.p0()).trace(), 0.0);
        for w in path.windows(2) {
            let (ax, ay) = grid.centre_of(w[0]);
            let (bx, by) = grid.centre_of(w[1]);
            let d = ((bx - ax).powi(2) + (by - ay).powi(2)).sqrt();
            let pose = Pose::planar(bx - sx, by - sy, (by - ay).atan2(bx - ax));
            let a = (m.weight() * transport_covariance(&pose, m.sigma_unit())).trace();
            let c = cells[w[1] as usize];
            mean += d * a * c.mean as f64;
            var += (d * a).powi(2) * c.var as f64;
        }
        assert!((got.mean - mean).abs() < 1e-12 * mean);
        assert!((got.var - var).abs() < 1e-12 * var);
        assert!((got.j - (mean + 1.644_853_626_951_472_2 * var.sqrt())).abs() < 1e-12 * got.j);
        // A single-cell path costs tr(W P0) with no variance.
        let still = m.evaluate_path(&grid, &cells, &path[..1]).expect("trivial");
        assert_eq!((still.mean, still.var), (m.trace_wp0(), 0.0));
        // A jump is refused with its position.
        assert_eq!(m.evaluate_path(&grid, &cells, &[0, 5]), Err(1));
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
